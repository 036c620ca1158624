"""`lcn replay FILE`: replay a `--record-io` recording under real MicroPython (or CPython).

    lcn run --controller lrsf-rl --ticks 2000 --record-io io.lcnr
    lcn replay io.lcnr              # MicroPython (WebAssembly), from mpy-cross bytecode, heap-locked
    lcn replay io.lcnr --cpython    # the same replay in this Python

Every robot's firmware is rebuilt from the recording's header (controller, Params) and fed the
recorded readings through hal.replay.ReplayHal; each drive(), led() and store_write() must equal
the recorded one. Under MicroPython every step() runs inside micropython.heap_lock(), so a step
that allocates fails with its robot and tick. Prints one line per robot and a summary; exit 0 when
every robot replayed equal, 1 when one diverged or allocated; 2 (one line) when the file is
missing, not a recording, or damaged: the header's counts and every robot's stream (known
events, each whole, ticks 0..T-1) are checked before anything is replayed, so a cut or damaged
file is never reported as a divergence.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from firmware import CONTROLLERS
from firmware.params import Params
from hal.errors import LcnError
from hal.replay import EVENT_NAMES, Recording, ReplayHal
from simhost.recording import check_stream
from tools.mprun import REPLAY_MAIN, compile_mpy, run_script


class ReplayError(LcnError):
    """A recording cannot be replayed (missing, not a recording, unknown controller)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="a recording from lcn run --record-io")
    p.add_argument("--cpython", action="store_true", help="replay in this Python instead of MicroPython")


def _header(path: Path) -> tuple[str, int, int]:
    if not path.is_file():
        raise ReplayError(f"recording {str(path)!r} does not exist")
    with path.open("rb") as f:
        try:
            rec = Recording(f)
            rec.apply_params(Params(), Params.FIELDS)
            for k in range(rec.robots):  # a damaged stream is said here, not replayed as a divergence
                check_stream(rec.stream(k), k, rec.ticks)
        except (ValueError, OSError, EOFError) as exc:
            raise ReplayError(f"{path}: {exc}") from exc
    if rec.controller not in CONTROLLERS:
        raise ReplayError(f"{path}: recorded controller {rec.controller!r} is not in firmware.CONTROLLERS")
    if rec.robots == 0:
        raise ReplayError(f"{path}: the recording holds no robots: nothing to replay (record one with lcn run "
                          "--record-io FILE)")
    return rec.controller, rec.robots, rec.ticks


def _replay_cpython(path: Path) -> list[dict[str, str]]:
    out = []
    with path.open("rb") as f:
        rec = Recording(f)
        for k in range(rec.robots):
            hal = ReplayHal(rec.stream(k))
            ctrl = CONTROLLERS[rec.controller](hal, rec.apply_params(Params(), Params.FIELDS))
            ticks = 0
            while hal.begin_tick() >= 0:
                ctrl.step()
                ticks += 1
            out.append({"robot": str(k), "ticks": str(ticks), "calls": str(hal.calls), "mismatch": str(hal.mismatch),
                        "code": str(hal.mismatch_code), "tick": str(hal.mismatch_tick), "call": str(hal.mismatch_call),
                        "done": str(hal.done())})
    return out


def _parse(line: str) -> dict[str, str]:
    return dict(kv.split("=", 1) for kv in line.split()[1:] if "=" in kv)


def main(args: argparse.Namespace) -> int:
    path = Path(args.file)
    controller, robots, ticks = _header(path)
    failures: list[str] = []
    if args.cpython:
        where = "CPython"
        results = _replay_cpython(path)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            compile_mpy(Path(tmp))
            res = run_script(REPLAY_MAIN.read_text() + "\nmain('/rec.lcnr', None)\n",
                             files={"/rec.lcnr": path.resolve()}, modules=Path(tmp))
        if res.returncode != 0:
            last = [ln for ln in res.stderr.splitlines() if ln.strip()][-1:]
            raise ReplayError(f"{path}: MicroPython failed: {last[0] if last else 'no output'}")
        version = res.lines("VERSION")[0].split(" ", 1)[1] if res.lines("VERSION") else "?"
        where = f"MicroPython ({version}) from mpy-cross bytecode, every step() heap-locked"
        results = [_parse(ln) for ln in res.lines("RESULT")]
        for ln in res.lines("MEMERR") + res.lines("ERROR"):
            info = _parse(ln)
            failures.append(f"robot {info.get('robot')}: step() at tick {info.get('tick')}: " +
                            ("allocated (MemoryError under heap_lock)" if ln.startswith("MEMERR") else ln.split(" ", 3)[-1]))
    calls = sum(int(r["calls"]) for r in results)
    if calls == 0 and not failures:
        raise ReplayError(f"{path}: the recording holds no actuator call ({robots} robot(s) x {ticks:,} ticks): "
                          "nothing was compared")
    for r in results:
        if r["mismatch"] != "0" or r["done"] != "1":
            what = EVENT_NAMES[int(r["code"])] if r["mismatch"] != "0" else "the end of the recording"
            when = "at boot (constructing the controller)" if int(r["tick"]) < 0 else f"at tick {int(r['tick']):,}"
            failures.append(f"robot {r['robot']}: diverged {when}, after {int(r['call']):,} actuator calls "
                            f"(expected {what})")
        else:
            print(f"robot {r['robot']}: {int(r['ticks']):,} ticks, {int(r['calls']):,} calls equal")
    for f in failures:
        print(f)
    verdict = "all equal" if not failures and len(results) == robots else f"{len(failures)} robot(s) failed"
    print(f"{controller}: {robots} robots x {ticks:,} ticks replayed under {where}: {calls:,} calls compared, {verdict}")
    return 0 if verdict == "all equal" else 1
