"""A `dask scheduler` and `dask worker` processes on 127.0.0.1, started by a test (as README: More
than one machine), and the environment of a worker that reports another numpy: what
tests/test_cluster.py and tests/test_train_parallel.py run `--scheduler` against. The fixtures
that start them live in tests/conftest.py.

Only host-side tests import this; it imports no project code (the processes run the venv's `dask`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

DASK = str(Path(sys.executable).with_name("dask"))


class DaskProcesses:
    """A `dask scheduler` on 127.0.0.1 (a free port, chosen by the OS) and its workers."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.file = tmp / "scheduler.json"
        self.procs: list[subprocess.Popen] = []
        self.workers: dict[str, subprocess.Popen] = {}
        self.scheduler = self._start([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                      # its HTTP routes (health, metrics) on a free port, not 8787:
                                      # a LocalCluster started beside it would warn of a taken port
                                      "--dashboard-address", "127.0.0.1:0",
                                      "--scheduler-file", str(self.file)], "scheduler")
        deadline = time.monotonic() + 60
        while not self.file.is_file() or not self.file.read_text().strip():
            assert time.monotonic() < deadline and self.scheduler.poll() is None, (tmp / "scheduler.log").read_text()
            time.sleep(0.1)
        self.address = json.loads(self.file.read_text())["address"]

    def _start(self, cmd: list[str], log: str, env: dict | None = None) -> subprocess.Popen:
        fh = open(self.tmp / f"{log}.log", "w")
        p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=self.tmp)
        fh.close()
        self.procs.append(p)
        return p

    def worker(self, name: str, env: dict | None = None) -> subprocess.Popen:
        # No nanny: a killed worker stays dead, so its task must be rerun by another one.
        p = self._start([DASK, "worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                         "--name", name, "--host", "127.0.0.1"], name, env)
        self.workers[name] = p
        return p

    def wait_for(self, n: int) -> None:
        """Until the scheduler has `n` workers (60 s at most)."""
        from distributed import Client

        with Client(self.address, timeout=30) as client:
            client.wait_for_workers(n, timeout=60)

    def close(self) -> None:
        # The workers first, while their scheduler still answers: a worker stopped together with
        # it can hang in its own close (10 s, then killed) racing the scheduler's.
        workers = [p for p in self.procs if p is not self.scheduler]
        for group in (workers, [self.scheduler]):
            for p in group:
                if p.poll() is None:
                    p.terminate()
            for p in group:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()

def old_numpy_env(tmp: Path) -> dict[str, str]:
    """The environment of a process that reports numpy 0.0.1: a distribution's metadata on its
    path, found before site-packages' (what `importlib.metadata`, and so tools.provenance, reads)."""
    info = tmp / "fake-site" / "numpy-0.0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: numpy\nVersion: 0.0.1\n")
    return {**os.environ, "PYTHONPATH": str(info.parent)}
