"""Q-table files (`.qt`): the firmware's persistent blob, read and written by host tools.

A `.qt` file is byte for byte what a learning controller keeps in its non-volatile store
(`firmware.qtable` documents the format: magic, version, shape, controller name, scale, int16
values, CRC-32). The checks are the firmware's own (`check_blob`), so the host refuses exactly
what a robot would refuse; the refusal becomes a `QTableError` that names the file and the fault.
Nothing is ever loaded with pickle or eval.

A file is refused by its size before it is read: states and actions are one byte each in the
header and the name at most NAME_MAX bytes, so no valid table is longer than `MAX_QT_BYTES`
(blob_size(255, 255, NAME_MAX) = 130,096 bytes); `read_qt_bytes` is the one reader.

Must not import tools.
"""

from __future__ import annotations

import hashlib
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware import qtable as _qtable
from firmware.qtable import blob_size, check_blob, pack_blob, unpack_values
from hal.errors import LcnError

# The blob's codes and sizes under public names: firmware.qtable defines them once, as `_` const()s
# (on a board a public constant is a name in RAM; CPython keeps the `_` names as module attributes).
SCALE: int = _qtable._SCALE
BLOB_HEADER: int = _qtable._BLOB_HEADER
NAME_MAX: int = _qtable._NAME_MAX
BLOB_OK: int = _qtable._BLOB_OK
BLOB_TRUNCATED: int = _qtable._BLOB_TRUNCATED
BLOB_MAGIC: int = _qtable._BLOB_MAGIC
BLOB_VERSION_MISMATCH: int = _qtable._BLOB_VERSION_MISMATCH
BLOB_CRC: int = _qtable._BLOB_CRC
BLOB_SHAPE: int = _qtable._BLOB_SHAPE
BLOB_NAME: int = _qtable._BLOB_NAME
BLOB_SCALE: int = _qtable._BLOB_SCALE
#: What each of check_blob's codes means (index = code), for the host's one-line refusals.
BLOB_ERRORS = (
    "ok",
    "truncated (its length does not match its header)",
    "not a Q-table (bad magic)",
    "unsupported format version",
    "corrupted (CRC-32 mismatch)",
    "wrong shape for this controller",
    "made for another controller",
    "unsupported scale",
)


#: The longest blob the format can describe (one-byte shape fields, the longest name).
MAX_QT_BYTES = blob_size(255, 255, NAME_MAX)


class QTableError(LcnError):
    """A Q-table file or blob is missing, broken, or made for another controller."""


@dataclass(frozen=True)
class QTableFile:
    """A decoded Q-table: its controller, shape and values (Q10 ints, scale 1024)."""

    controller: str
    states: int
    actions: int
    values: tuple[int, ...]

    def as_array(self) -> np.ndarray:
        """[states, actions] values as decimals (1.0 = 1024)."""
        return np.array(self.values, dtype=np.float64).reshape(self.states, self.actions) / SCALE

    def blob(self) -> bytes:
        return encode_blob(self.controller, self.states, self.actions, self.values)


def encode_blob(controller: str, states: int, actions: int, values) -> bytes:
    """The firmware blob for a table (values: states * actions ints in int16 range)."""
    name = controller.encode("ascii")
    if not 1 <= len(name) <= NAME_MAX:
        raise QTableError(f"controller name {controller!r} must be 1..{NAME_MAX} ASCII characters")
    vals = array("h", [int(v) for v in values])
    if len(vals) != states * actions:
        raise QTableError(f"a {states} x {actions} table needs {states * actions} values, got {len(vals)}")
    buf = bytearray(blob_size(states, actions, len(name)))
    n = pack_blob(buf, name, states, actions, vals)
    return bytes(buf[:n])


def decode_blob(data: bytes, where: str, controller: str = "", states: int = 0, actions: int = 0) -> QTableFile:
    """Check and decode a blob; `controller`, `states`, `actions` are expectations (empty/0: any)."""
    buf = bytearray(data)
    err = check_blob(buf, len(buf), controller.encode("ascii"), states, actions)
    if err != BLOB_OK:
        detail = ""
        if err in (BLOB_SHAPE, BLOB_NAME) and len(buf) >= BLOB_HEADER:  # shape or name: say what it is
            got = bytes(buf[BLOB_HEADER:BLOB_HEADER + buf[7]]).decode("ascii", "replace")
            detail = f" (it holds a {buf[5]} x {buf[6]} table for {got!r}"
            detail += f"; {controller!r} needs {states} x {actions})" if controller else ")"
        raise QTableError(f"{where}: Q-table refused: {BLOB_ERRORS[err]}{detail}")
    s, a, L = buf[5], buf[6], buf[7]
    vals = array("h", [0] * (s * a))
    unpack_values(buf, vals, s * a)
    name = bytes(buf[BLOB_HEADER:BLOB_HEADER + L]).decode("ascii", "replace")
    return QTableFile(name, s, a, tuple(vals))


def read_qt_bytes(path: str | Path) -> bytes:
    """A .qt file's bytes, refused by its size (os.stat) before anything is read."""
    p = Path(path)
    if not p.is_file():
        raise QTableError(f"Q-table file {str(p)!r} {'is a folder' if p.is_dir() else 'does not exist'}")
    size = p.stat().st_size
    if size > MAX_QT_BYTES:
        raise QTableError(f"Q-table file {str(p)!r} holds {size:,} bytes, more than any table can ({MAX_QT_BYTES:,}: "
                          "255 x 255 int16 values and a 32-byte name); it is not a .qt file")
    with p.open("rb") as fh:
        data = fh.read(MAX_QT_BYTES + 1)  # the file may have grown since the stat
    if len(data) > MAX_QT_BYTES:
        raise QTableError(f"Q-table file {str(p)!r} grew past {MAX_QT_BYTES:,} bytes while it was read")
    return data


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def read_qt(path: str | Path, controller: str = "", states: int = 0, actions: int = 0) -> QTableFile:
    return decode_blob(read_qt_bytes(path), str(path), controller, states, actions)


def write_qt(path: str | Path, table: QTableFile) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_bytes(table.blob())
    tmp.replace(p)  # never leave a half-written table under the real name
    return p


def format_table(t: QTableFile, state_names=(), action_names=()) -> str:
    """Text for `lcn qtable show`: values as decimals, the greedy action per state."""
    states = list(state_names) if len(state_names) == t.states else [f"s{k}" for k in range(t.states)]
    actions = list(action_names) if len(action_names) == t.actions else [f"a{k}" for k in range(t.actions)]
    q = t.as_array()
    w0 = max(len(s) for s in states + ["state"])
    widths = [max(7, len(a)) for a in actions]
    lines = [f"{t.controller}: {t.states} states x {t.actions} actions, scale {SCALE} = 1.0, "
             f"{2 * t.states * t.actions} bytes of values"]
    lines.append("  ".join(["state".ljust(w0)] + [a.rjust(w) for a, w in zip(actions, widths)] + ["greedy"]))
    for k in range(t.states):
        row = q[k]
        best = np.flatnonzero(row == row.max())
        greedy = "/".join(actions[b] for b in best) if len(best) < t.actions else "(all equal)"
        cells = [f"{v:+.3f}".rjust(w) for v, w in zip(row, widths)]
        lines.append("  ".join([states[k].ljust(w0)] + cells + [greedy]))
    return "\n".join(lines)
