"""The types `make compiled` gives the compiled copies of the firmware (tools/compiled.py).

The firmware sources carry no annotations (MicroPython has no typing, and on a board every name
is RAM), so mypyc would see every argument, return value and `params` field as `object`: each
`+`, `<` or `>>` a generic Python operation on boxed ints, a new int object for every value
above 256. The copies declare what the firmware's rules already make true (integers only): the
arguments and return values named in SIGNATURES, every `params` argument as the compiled
`Params` (all int fields), `hal.compat.zeros` as an `array[int]`, and the HAL behind
`self.hal` as `Union[SimHal, AnyHal]`, where AnyHal (HAL_PROTOCOL, a Protocol of the copies'
type checks only) says which HAL calls return an int. With these, a robot-step's arithmetic is
C arithmetic on tagged ints, and a call to a helper is a native call with native int arguments.

What it changes at run time, and only in the compiled path: an argument or HAL result declared
int that is not an int (a test double's float, None) raises TypeError where the interpreted
firmware would have computed on; the firmware's rules forbid both, and a bool passes as the
int it is. Everything else gives the same values: mypyc's int is Python's (arbitrary precision,
floor division and modulo), which the golden traces (tests/test_golden_traces.py,
tests/test_compiled.py) check call for call.

A name here that the source no longer has, or an argument it lacks, stops the build with one
line (the table must follow the source); a function missing here stays untyped (correct, slower).

Host code; imports nothing of the project, and nothing imports it but tools/compiled.py.
"""

from __future__ import annotations

#: Per source file: function or Class.method -> its arguments' and return value's types
#: (arguments not named keep no annotation; "params" arguments are typed everywhere, below).
SIGNATURES: dict[str, dict[str, str]] = {
    # Compiled (firmware_path.HAL_MODULES): the bit loop's registers and counts are native ints,
    # src a Sequence[int] (bytes, bytearray, array or memoryview: whatever a caller holds), so that
    # `lo ^= src[i]` keeps lo an int and the bit loop runs on native ints (145 against 1,550 us
    # for 1,200 bytes interpreted; with src untyped the register became an object: 910 us).
    "hal/crc.py": {
        "crc32_write": '(src: "Sequence[int]", n: int, pos: int) -> None',
        "crc16_ccitt": '(src: "Sequence[int]", start: int, n: int, crc: int) -> int',
    },
    "firmware/backoff.py": {
        "Backoff.__init__": "(wiggle: int) -> None",
        "Backoff.nbytes": "() -> int",
        "Backoff.speed": "(f_max: int) -> int",
        "Backoff.stop": "() -> None",
    },
    "firmware/cluster_estimate.py": {
        "popcount8": "(b: int) -> int",
        "ClusterEstimate.__init__": "(epoch_ticks: int) -> None",
        "ClusterEstimate.nbytes": "() -> int",
        "ClusterEstimate.coverage_q10": "() -> int",
        "ClusterEstimate._turn_over": "(epoch: int, keep: int) -> None",
        "ClusterEstimate.step": "() -> int",
    },
    "firmware/coverage_estimate.py": {
        "CoverageEstimate.nbytes": "() -> int",
        "CoverageEstimate.tick": "() -> None",
        "CoverageEstimate.heard": "(sender: int) -> None",
        "CoverageEstimate.fill": "() -> int",
        "CoverageEstimate.coverage_q10": "() -> int",
    },
    "firmware/geometry.py": {
        "lens_frac": "(dist: int, r_c: int) -> int",
        "exp_q10": "(f_q14: int) -> int",
        "_atan_ratio": "(a: int, b: int) -> int",
        "atan2_mrad": "(dy: int, dx: int) -> int",
        "wrap_mrad": "(a: int) -> int",
    },
    "firmware/hrsf_hardcoded.py": {
        "HrsfHardcoded.nbytes": "() -> int",
        "HrsfHardcoded.step": "() -> None",
        "HrsfHardcoded._start": "(contact: int) -> None",
        "HrsfHardcoded._edge": "(contact: int) -> int",
        "HrsfHardcoded._turn": "(reversing: int) -> int",
    },
    "firmware/hrsf_pace.py": {
        "size_state": "(n: int, tr: int) -> int",
        "pace_reward": "(ticks: int, dt: int, n: int, tr: int, backoff: int, hold: int) -> int",
        "explore_hash": "(t: int, n: int, c: int) -> int",
        "HrsfPace.nbytes": "() -> int",
        "HrsfPace.step": "() -> None",
    },
    "firmware/hrsf_rl.py": {
        "overlap_state": "(n_neighbors: int, f_max: int) -> int",
        "HrsfRl.nbytes": "() -> int",
        "HrsfRl.step": "() -> None",
    },
    "firmware/learner.py": {
        "Learner.__init__": "(states: int, actions: int) -> None",
        "Learner.nbytes": "() -> int",
        "Learner.load": "() -> int",
        "Learner.due": "() -> int",
        "Learner.coverage": "(n: int) -> int",
        "Learner.decide": "(s: int, n: int, r: int) -> int",
        "Learner.save": "() -> None",
    },
    "firmware/lrsf_gather.py": {
        "gather_state": "(n: int, tr: int, q: int, restless: int) -> int",
        "gather_reward": "(n: int, tr: int, waiting: int, restless: int) -> int",
        "LrsfGather.nbytes": "() -> int",
        "LrsfGather.step": "() -> None",
    },
    "firmware/lrsf_hardcoded.py": {
        "LrsfHardcoded.nbytes": "() -> int",
        "LrsfHardcoded.step": "() -> None",
        "LrsfHardcoded._off_walls": "() -> int",
        "LrsfHardcoded._sidestep": "(contact: int) -> None",
        "LrsfHardcoded._resume": "() -> None",
    },
    "firmware/lrsf_rl.py": {
        "size_state": "(n: int, tr: int) -> int",
        "LrsfRl.nbytes": "() -> int",
        "LrsfRl.act": "(a: int, q: int) -> None",
        "LrsfRl.step": "() -> None",
    },
    "firmware/navigate.py": {
        "quadrant_of": "(a: int) -> int",
        "Navigator.nbytes": "() -> int",
        "Navigator.pick": "(q: int) -> None",
        "Navigator.read_pose": "() -> None",
        "Navigator.reached": "() -> int",
        "Navigator.steer": "(v_max: int) -> None",
    },
    "firmware/orbit.py": {
        "orbit_turn": "(a: int, b: int, c: int, tau: int, contact: int, w_max: int, w_gentle: int,"
                      " reversing: int) -> int",
        "Contour.nbytes": "() -> int",
        "Contour.read": "() -> int",
        "Contour.turn": "(reversing: int) -> int",
    },
    "firmware/overlap.py": {
        "Overlap.nbytes": "() -> int",
        "Overlap.read": "() -> int",
        "Overlap.too_much": "() -> int",
    },
    "firmware/qtable.py": {
        "blob_size": "(states: int, actions: int, name_len: int) -> int",
        "pack_blob": "(states: int, actions: int) -> int",
        "check_blob": "(n: int, states: int, actions: int) -> int",
        "unpack_values": "(count: int) -> None",
        "QTable.__init__": "(states: int, actions: int, alpha: int, gamma: int, eps16: int, learn: int,"
                           " greedy: int) -> None",
        "QTable.nbytes": "() -> int",
        "QTable.best_value": "(s: int) -> int",
        "QTable.greedy_action": "(s: int) -> int",
        "QTable.choose": "(s: int) -> int",
        "QTable.update": "(s: int, a: int, r: int, s2: int) -> None",
    },
    "firmware/reward.py": {
        "reward_q10": "(n: int, coverage_q10: int, tr: int) -> int",
        "estimate_coverage_q10": "(n: int, count: int, r_c: int, tr: int) -> int",
        "disc_share_q14": "(count: int, r_c: int) -> int",
    },
    # Type checks only (hal/ stays interpreted): the firmware's buffers hold ints.
    "hal/compat.py": {
        "zeros": '(code: str, n: int) -> "array[int]"',
    },
}

#: Module-level names typed in the copies (`NAME = ...` becomes `NAME: "type" = ...`). CRC16_NIBBLE
#: as a tuple of any length: inferred as a 16-tuple, mypyc keeps it as a C struct and boxes it
#: again for every lookup with a computed index (crc16_ccitt: 585 us for 1,200 bytes, against
#: 226 interpreted and 33 typed so).
GLOBAL_TYPES: dict[str, dict[str, str]] = {
    "hal/crc.py": {"CRC16_NIBBLE": "Tuple[int, ...]"},
}

#: The imports the types of SIGNATURES and GLOBAL_TYPES need in a copy (added at its end, as the others).
TYPE_IMPORTS: dict[str, str] = {
    "hal/crc.py": "from typing import Sequence, Tuple",
}

#: Module-level tables (assigned in an if/else: arrays on CPython, in-place readers on MicroPython)
#: that the copies hold as Final lists of ints: a compiled module keeps a Final in a C static and
#: indexes a list natively, where it looked an ordinary global up in the module's dict and indexed
#: the array generically (a new int object for every entry above 256) at every lookup.
FINAL_LISTS: dict[str, tuple[str, ...]] = {
    "firmware/_tables.py": ("LENS", "EXP", "ATAN"),
}

#: The annotation of `params` in every firmware function that takes one (firmware.params.Params,
#: compiled: its fields are native ints).
PARAMS_TYPE = "Params"

#: Module of the type checks only (never imported at run time: the copies import it under
#: TYPE_CHECKING): what a HAL other than SimHal is to the compiled firmware. The calls whose
#: results the firmware uses return int; floor, pose, drive, led and store_write are object, since
#: their results are not used (a HAL may return None from them).
HAL_PROTOCOL_MODULE = "_compiled_hal"
HAL_PROTOCOL = '''"""Type checks only (tools/compiled_types.py): what the compiled firmware asks of any HAL."""

from typing import Any, Protocol


class AnyHal(Protocol):
    has_pose: Any
    has_tracker: Any
    has_radio: Any

    def floor(self, buf3: Any) -> object: ...
    def obstacle(self) -> int: ...
    def neighbors(self, buf: Any) -> int: ...
    def cluster_size(self) -> int: ...
    def cluster_coverage(self) -> int: ...
    def pose(self, buf3: Any) -> object: ...
    def ticks(self) -> int: ...
    def rand(self) -> int: ...
    def drive(self, v: Any, w: Any) -> object: ...
    def led(self, color: Any) -> object: ...
    def send(self, buf: Any, n: Any) -> int: ...
    def recv(self, buf: Any) -> int: ...
    def recv_from(self) -> int: ...
    def radio_id(self) -> int: ...
    def store_read(self, buf: Any) -> int: ...
    def store_write(self, buf: Any) -> object: ...
'''
