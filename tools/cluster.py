"""Trials on a Dask cluster (`lcn experiment --scheduler ADDRESS|local:N`): the back-end beside the
local process pool of tools/experiment.py.

    with Cluster.connect("tcp://10.0.0.5:8786", timeout_s=30) as c:   # or "local:2"
        c.check_workers()                      # every worker runs this environment, or one line
        for result in c.map_unordered(fn, items, init=..., on_ticks=...):
            ...                                # the client stores what the workers return

What it guarantees, whatever the function:
- every worker's environment equals this machine's (`fingerprint`: lcn, the git commit, Python,
  the libraries tools.provenance records, Chipmunk, and Dask's own packages), checked for every
  worker before the first task is sent, and again by each task where it runs (a worker that
  joins later is refused the same way): a mismatch is `ClusterError`, one line;
- a worker that dies mid-task has its task rerun on another one (Dask's scheduler does that;
  after `distributed.scheduler.allowed-failures` deaths of the same task it is given up, one
  line), and each task's result reaches the caller exactly once;
- tasks report their progress as events (`tick_counter`), which the caller's `on_ticks` sees
  as {task: ticks so far}: a rerun task starts its count again instead of adding to it.

`distributed` is imported only here and only when a cluster is asked for: the default local
pool never loads it. One worker thread per worker process is what a trial wants (pure Python
under the GIL): `local:N` starts N processes of one thread each, and `dask worker` should be
started with `--nthreads 1` (README: More than one machine).

Host code; imports tools.provenance only (never tools.experiment: the task's function is an
argument); must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import logging
import re
import threading
import time
import uuid
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import CancelledError
from functools import lru_cache
from importlib import metadata
from typing import Any

from hal.errors import LcnError

#: What --scheduler accepts (besides local:N).
SCHEMES = ("tcp", "tls")
#: The most worker processes local:N starts.
MAX_LOCAL_WORKERS = 256
#: Dask's packages whose versions must match too (they pickle and unpickle the tasks).
DASK_PACKAGES = ("dask", "distributed", "cloudpickle", "msgpack")
#: The topic the tasks' progress events go under.
TOPIC = "lcn-ticks"
#: A task reports its ticks at most this often (seconds): a few events a second for the bar.
EVENT_EVERY_S = 0.5
_ADDRESS = re.compile(r"^(?P<scheme>[a-z]+)://(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9._-]+):(?P<port>\d{1,5})$")


class ClusterError(LcnError):
    """A --scheduler that is malformed or unreachable, a worker of another environment, or a
    cluster that lost the task (its workers died too often, or the scheduler went away)."""


def parse_scheduler(text: str) -> tuple[str, int | str]:
    """("local", N) for local:N, ("remote", address) for tcp://HOST:PORT or tls://HOST:PORT, or
    one line saying what --scheduler takes."""
    usage = ("--scheduler takes tcp://HOST:PORT (a running `dask scheduler`), tls://HOST:PORT, or local:N "
             f"(N worker processes on this machine, 1..{MAX_LOCAL_WORKERS})")
    if text.startswith("local:"):
        n = text.removeprefix("local:")
        if not n.isdigit() or not 1 <= int(n) <= MAX_LOCAL_WORKERS:
            raise ClusterError(f"{usage}; got {text!r}")
        return "local", int(n)
    m = _ADDRESS.match(text)
    if m is None or m["scheme"] not in SCHEMES or not 1 <= int(m["port"]) <= 65535:
        raise ClusterError(f"{usage}; got {text!r}")
    return "remote", text


# -- the environment --------------------------------------------------------------------------


def fingerprint() -> dict[str, str | None]:
    """What this process's results are made with, as the workers' must be: tools.provenance's
    record less what does not change a number (git_dirty, the MicroPython of the tests, which
    firmware path runs: the compiled and interpreted paths give the same traces bit for bit,
    tests/test_compiled.py), plus Dask's own packages. Read once per process (every task
    checks it: a few milliseconds of metadata look-ups each time otherwise)."""
    return dict(_fingerprint())


@lru_cache(maxsize=1)
def _fingerprint() -> dict[str, str | None]:
    from tools.provenance import provenance

    p = provenance()
    out = {k: p[k] for k in p if k not in ("git_dirty", "micropython", "firmware")}
    for name in DASK_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def differences(want: dict[str, str | None], have: dict[str, str | None]) -> list[str]:
    """'numpy 2.3.5 (here 2.3.4)' for each entry that differs; a git commit counts only where
    both sides know theirs (an installed wheel has none)."""
    out = []
    for k in sorted(set(want) | set(have)):
        a, b = want.get(k), have.get(k)
        if k == "git_commit" and (a is None or b is None):
            continue
        if a != b:
            out.append(f"{k} {b} (here {a})")
    return out


def refusal(worker: str, diff: list[str]) -> str:
    more = f" and {len(diff) - 1} more difference(s)" if len(diff) > 1 else ""
    return (f"worker {worker} runs {diff[0]}{more}: install the same lock there (make install from the same commit) "
            "or stop that worker; no trial was run on it")


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "?"


class _EventCounter:
    """The tick counter a task's trials add to (as the pool's shared multiprocessing.Value):
    it sends its running total as an event under TOPIC, at most every EVENT_EVERY_S."""

    def __init__(self, key: str) -> None:
        from distributed import get_worker

        self._worker = get_worker()
        self._key = key
        self._lock = threading.Lock()
        self._value = 0
        self._sent = 0.0

    def get_lock(self) -> threading.Lock:
        return self._lock

    @property
    def value(self) -> int:
        return self._value

    @value.setter
    def value(self, v: int) -> None:
        self._value = v
        now = time.monotonic()
        if now - self._sent >= EVENT_EVERY_S:
            self._sent = now
            self._worker.log_event(TOPIC, [self._key, int(v)])


def _task(fn: Callable[[Any], Any], item: Any, want: dict[str, str | None],
          init: Callable[[Any], None] | None, key: str) -> Any:
    """What a worker runs: refuse to run in another environment, then fn(item) with the tick
    counter installed through `init` (as the pool's initializer installs its counter)."""
    diff = differences(want, fingerprint())
    if diff:
        raise ClusterError(refusal(_worker_address(), diff))
    if init is not None:
        init(_EventCounter(key))
    try:
        return fn(item)
    finally:
        if init is not None:
            init(None)


# -- the client ----------------------------------------------------------------------------------


class Cluster:
    """A connected Dask client (and the LocalCluster it started, for local:N)."""

    def __init__(self, client: Any, local: Any, spec: str) -> None:
        self.client = client
        self._local = local
        #: What the user asked for: an address, or local:N.
        self.spec = spec

    @classmethod
    def connect(cls, spec: str, timeout_s: float) -> Cluster:
        """Connect to the scheduler at `spec` (or start local:N) and wait up to `timeout_s` for
        its first worker; one line if it cannot."""
        kind, where = parse_scheduler(spec)
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - a core dependency
            raise ClusterError(f"--scheduler needs the distributed package ({exc}); run make install") from None
        local = None
        with warnings.catch_warnings():
            # Dask's own multi-line version table: fingerprint() is compared instead, in one line.
            warnings.filterwarnings("ignore", message=".*[Mm]ismatched versions.*")
            try:
                if kind == "local":
                    import dask

                    # Dask's statistical profiler samples every worker thread's stack 100 times a
                    # second: 4-7% more worker CPU per trial here (lcn bench), for a dashboard
                    # nobody sees. (`dask worker` started by hand: README, More than one machine.)
                    with dask.config.set({"distributed.worker.profile.enabled": False}):
                        local = LocalCluster(n_workers=int(where), threads_per_worker=1, processes=True,
                                             dashboard_address=None, silence_logs=logging.CRITICAL)
                    client = Client(local, timeout=timeout_s)
                else:
                    client = Client(str(where), timeout=timeout_s)
            except (OSError, TimeoutError) as exc:
                if local is not None:
                    local.close()
                raise ClusterError(f"--scheduler {spec}: no Dask scheduler answered within {timeout_s:g} s "
                                   f"({type(exc).__name__}); start one with `dask scheduler` or check the address "
                                   "and the firewall") from None
        self = cls(client, local, spec)
        try:
            client.wait_for_workers(1, timeout=timeout_s)
        except (OSError, TimeoutError):
            self.close()
            raise ClusterError(f"--scheduler {spec}: the scheduler has no worker after {timeout_s:g} s; start "
                               f"some with `dask worker {spec} --nthreads 1`") from None
        return self

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        # Closing races Dask's own streams: a CommClosedError traceback logged on the way out
        # says nothing about the trials (stored or not already), so it is not shown.
        log = logging.getLogger("distributed")
        level = log.level
        log.setLevel(logging.CRITICAL)
        try:
            self.client.close()
            if self._local is not None:
                self._local.close()
        finally:
            log.setLevel(level)

    def slots(self) -> int:
        """Worker threads in the cluster now (what the batches are planned for)."""
        return max(1, sum(self.client.nthreads().values()))

    def workers(self) -> int:
        return len(self.client.nthreads())

    def check_workers(self) -> dict[str, str | None]:
        """Every worker's fingerprint equals this machine's, or ClusterError naming the first
        that differs. Returns this machine's fingerprint (what each task checks again)."""
        want = fingerprint()
        try:
            theirs = self.client.run(fingerprint)
        except (OSError, TimeoutError) as exc:
            raise ClusterError(f"--scheduler {self.spec}: a worker did not answer ({type(exc).__name__}: {exc})") from None
        for worker, have in sorted(theirs.items()):
            diff = differences(want, have)
            if diff:
                raise ClusterError(refusal(worker, diff))
        return want

    def map_unordered(self, fn: Callable[[Any], Any], items: list[Any], want: dict[str, str | None],
                      init: Callable[[Any], None] | None = None,
                      on_ticks: Callable[[dict[str, int]], None] | None = None) -> Iterator[Any]:
        """fn(item) for every item on the cluster; the results as they finish, each once.

        `init(counter)`: installed in the worker before fn runs (see _task); `on_ticks`: called
        from Dask's event thread with {task key: ticks so far} whenever a task reports."""
        from distributed import as_completed
        from distributed.scheduler import KilledWorker

        run = uuid.uuid4().hex[:8]
        keys = [f"lcn-{run}-{i}" for i in range(len(items))]
        ticks: dict[str, int] = {}  # the running tasks' latest counts
        finished: set[str] = set()  # a late event of a finished task must not count it again
        lock = threading.Lock()  # the handler runs on Dask's event thread
        if on_ticks is not None:
            def handler(event: tuple[float, Any]) -> None:
                key, value = event[1]
                with lock:
                    if not str(key).startswith(f"lcn-{run}-") or key in finished:
                        return
                    ticks[key] = int(value)
                    now = dict(ticks)
                on_ticks(now)

            self.client.subscribe_topic(TOPIC, handler)
        futures = [self.client.submit(_task, fn, item, want, init, key, key=key, pure=False, retries=0)
                   for item, key in zip(items, keys)]
        try:
            for fut in as_completed(futures):
                try:
                    result = fut.result()
                except KilledWorker as exc:
                    raise ClusterError(f"--scheduler {self.spec}: a task's workers died "
                                       f"{exc.args[0] if exc.args else ''} too often (distributed.scheduler."
                                       "allowed-failures); the trials stored so far are kept: run again to resume")\
                        from None
                except CancelledError:
                    raise ClusterError(f"--scheduler {self.spec}: the cluster cancelled the trials (scheduler "
                                       "restarted or gone); the trials stored so far are kept: run again to resume")\
                        from None
                except Exception as exc:
                    if fut.status == "error":  # the task's own error (a trial's): the caller's to report
                        raise
                    if not isinstance(exc, (OSError, TimeoutError)):
                        raise
                    raise ClusterError(f"--scheduler {self.spec}: lost the scheduler ({type(exc).__name__}); the "
                                       "trials stored so far are kept: run again to resume") from None
                with lock:
                    finished.add(fut.key)
                    ticks.pop(fut.key, None)
                yield result
        finally:
            for fut in futures:
                fut.cancel()
            if on_ticks is not None:
                self.client.unsubscribe_topic(TOPIC)
