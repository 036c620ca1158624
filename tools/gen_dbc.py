"""Generate hal/lcn.dbc, the CAN catalog as a DBC file, from hal.catalog's layout table (cantools).

    python -m tools.gen_dbc                         write hal/lcn.dbc
    python -m tools.gen_dbc --check                 exit 1 when hal/lcn.dbc is stale
    python -m tools.gen_dbc --nodes N --out FILE    every node's ids spelled out, for tools that
                                                    cannot mask ids (SavvyCAN...)

hal/lcn.dbc defines each per-node message once, at its base id (node 0); decoders load it with
``cantools.database.load_file("hal/lcn.dbc", frame_id_mask=0x780)`` so that any node's frame
decodes: ``db.get_message_by_frame_id(can_id).decode(data)``. (cantools applies the mask in
get_message_by_frame_id only; ``db.decode_message(can_id, data)`` needs ``can_id & 0x780``.)
candump output: ``candump can0 | python -m cantools decode -m 0x780 hal/lcn.dbc``. The expanded file (`--nodes N`) holds NMT, SYNC and, for nodes 1..N, SYNC_1 at 0x081 (a robot body's own), FLOOR_1 at 0x181,
FLOOR_2 at 0x182... and needs no mask.

XFER_TX and XFER_RX share one layout multiplexed on byte 0 (`cmd`); a DBC wants signal names
unique within a message, so each logical XFER message's signals carry its short name as a
prefix (`begin_kind`, `data_d0`, `ack_status`: `dbc_signal_name`). To encode one with cantools
give `cmd` and exactly the signals of that branch (cantools refuses the others).

`--check` compares the committed file with a fresh build by content (messages, ids, signals,
ranges, units, comments, choices, nodes), so another cantools version's formatting is no change.
Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Callable

import cantools
from cantools.database.can import Bus, Database, Message, Node, Signal
from cantools.database.conversion import BaseConversion

from hal import catalog, wire
from tools.options import Parser

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "hal" / "lcn.dbc"
#: The mask that makes hal/lcn.dbc's base-id messages decode every node's frames.
FRAME_ID_MASK = 0x780
PLANT = "PLANT"
NODE = "NODE"
#: The DBC messages of the XFER layout: (name, base id, sender).
XFER_MESSAGES = (("XFER_TX", wire.XFER_TX, NODE), ("XFER_RX", wire.XFER_RX, PLANT))

_ABOUT = (
    "lcn-swarm message catalog, generated from hal/wire.py by python -m tools.gen_dbc. "
    "11-bit ids: function base (code << 7) + node id 1..127; NMT is a broadcast at node 0, SYNC the plant's broadcast at node 0 or a robot body's own "
    "at its node id (lcn bridge --robot-ids: many robots on one line). "
)
_MASKED = (
    "Each per-node message is defined here at its base id (node 0): load this file with "
    "cantools.database.load_file('hal/lcn.dbc', frame_id_mask=0x780) so that any node's frame "
    "decodes through get_message_by_frame_id(id) (decode_message(id, data) does not apply the mask: "
    "give it id & 0x780), or decode candump output by python -m cantools decode -m 0x780 hal/lcn.dbc; "
    "for tools that cannot mask ids write a file with every node's ids by "
    "python -m tools.gen_dbc --nodes N --out FILE. "
)
_EXPANDED = (
    "Expanded by python -m tools.gen_dbc --nodes {n}: every per-node message is spelled out for "
    "nodes 1..{n} (FLOOR_3 at 0x183...), so no frame id mask is needed. "
)
_LAYOUT = (
    "All signals are little-endian integers, scale 1, offset 0; every message has a fixed length. "
    "XFER_TX (node to host) and XFER_RX (host to node) share one layout multiplexed on byte 0 (cmd)."
)
#: The DBC's network comment (CM_ "..."), for hal/lcn.dbc.
BUS_COMMENT = _ABOUT + _MASKED + _LAYOUT
NODE_COMMENTS = {
    PLANT: "The plant: simulator or test rig. Sends SYNC, the sensor frames and NMT; steps physics. "
           "A robot body driven by lcn bridge sends its own sensor frames and SYNC at 0x080 + its node id.",
    NODE: "A robot's firmware, one per node id 1..127: answers each SYNC with DRIVE.",
}


def is_xfer(msg: int) -> bool:
    return catalog.LAYOUT[msg][2] >= 0


def xfer_prefix(msg: int) -> str:
    """`begin` for M_XFER_BEGIN...: the cmd's choice name and the prefix of its signals."""
    return catalog.MESSAGE_NAMES[msg][len("XFER_"):].lower()


def dbc_signal_name(msg: int, i: int) -> str:
    """The DBC name of logical message `msg`'s i-th signal (XFER ones are prefixed)."""
    name = catalog.SIGNAL_NAMES[msg][i]
    return f"{xfer_prefix(msg)}_{name}" if is_xfer(msg) else name


def dbc_message_names(msg: int) -> tuple[str, ...]:
    """The DBC messages (node 0 names) that carry logical message `msg`."""
    return tuple(n for n, _, _ in XFER_MESSAGES) if is_xfer(msg) else (catalog.MESSAGE_NAMES[msg],)


def to_dbc_dict(msg: int, values) -> dict[str, int]:
    """cantools' encode input for logical message `msg` (cmd included for XFER ones)."""
    d = {"cmd": catalog.LAYOUT[msg][2]} if is_xfer(msg) else {}
    d.update((dbc_signal_name(msg, i), int(v)) for i, v in enumerate(values[:len(catalog.SIGNAL_NAMES[msg])]))
    return d


def _conversion(choices) -> BaseConversion | None:
    if not choices:
        return None
    return BaseConversion.factory(scale=1, offset=0, choices=dict(choices), is_float=False)


def _signal(sig: tuple, name: str, receiver: str, mux: int | None = None) -> Signal:
    off, size, signed, lo, hi, _name, unit, comment, choices = sig
    return Signal(name, start=8 * off, length=8 * size, byte_order="little_endian", is_signed=bool(signed),
                  conversion=_conversion(choices), minimum=lo, maximum=hi, unit=unit or None,
                  comment=comment, receivers=[receiver],
                  multiplexer_ids=None if mux is None else [mux],
                  multiplexer_signal=None if mux is None else "cmd")


def _plain_message(msg: int, frame_id: int, name: str) -> Message:
    base, dlc, _cmd, sender, comment, sigs = catalog.LAYOUT[msg]
    receiver = NODE if sender == PLANT else PLANT
    signals = [_signal(s, s[5], receiver) for s in sigs]
    return Message(frame_id, name, dlc, signals, comment=comment, senders=[sender], sort_signals=None)


def _xfer_message(frame_id: int, name: str, sender: str) -> Message:
    receiver = NODE if sender == PLANT else PLANT
    xfers = [m for m in range(wire.MESSAGE_COUNT) if is_xfer(m)]
    cmds = tuple((catalog.LAYOUT[m][2], xfer_prefix(m)) for m in xfers)
    signals = [Signal("cmd", start=0, length=8, byte_order="little_endian", is_signed=False,
                      conversion=_conversion(cmds), minimum=min(c for c, _ in cmds),
                      maximum=max(c for c, _ in cmds), comment="transfer command (multiplexer)",
                      receivers=[receiver], is_multiplexer=True)]
    for m in xfers:
        signals += [_signal(s, dbc_signal_name(m, i), receiver, mux=catalog.LAYOUT[m][2])
                    for i, s in enumerate(catalog.LAYOUT[m][5])]
    comment = " ".join(["Segmented transfer, " + ("node to host." if sender == NODE else "host to node.")]
                       + [f"cmd {catalog.LAYOUT[m][2]} ({xfer_prefix(m)}): {catalog.LAYOUT[m][4]}" for m in xfers])
    return Message(frame_id, name, catalog.LAYOUT[xfers[0]][1], signals, comment=comment, senders=[sender],
                   sort_signals=None)


def _catalog() -> list[tuple[int, str, Callable[[int, str], Message]]]:
    """Every DBC message as (base id, name, make(frame_id, name)), in id order."""
    out = [(wire.base_of(m), catalog.MESSAGE_NAMES[m], functools.partial(_plain_message, m))
           for m in range(wire.MESSAGE_COUNT) if not is_xfer(m)]
    out += [(base, name, functools.partial(_xfer_message, sender=sender)) for name, base, sender in XFER_MESSAGES]
    return sorted(out, key=lambda entry: entry[0])


def build_database(nodes: int = 0) -> Database:
    """The catalog as a cantools Database: at base ids (nodes = 0) or for nodes 1..`nodes`."""
    if not 0 <= nodes <= wire.NODE_MAX:
        raise ValueError(f"--nodes must be 0..{wire.NODE_MAX}, got {nodes}")
    messages = []
    for base, name, make in _catalog():
        if nodes == 0 or base == wire.NMT:  # the broadcast has no node id
            messages.append(make(base, name))
        elif base == wire.SYNC:  # the plant's broadcast, and each robot body's own (lcn bridge)
            messages += [make(base, name)] + [make(base + k, f"{name}_{k}") for k in range(1, nodes + 1)]
        else:
            messages += [make(base + k, f"{name}_{k}") for k in range(1, nodes + 1)]
    comment = BUS_COMMENT if nodes == 0 else _ABOUT + _EXPANDED.format(n=nodes) + _LAYOUT
    return Database(messages=messages, nodes=[Node(n, comment=c) for n, c in NODE_COMMENTS.items()],
                    buses=[Bus("lcn", comment=comment)], sort_signals=None)


def dbc_text(nodes: int = 0) -> str:
    """The DBC file's text, with LF line ends (cantools writes CRLF)."""
    return build_database(nodes).as_dbc_string(sort_signals=None, sort_attribute_signals=None).replace("\r\n", "\n")


def _content(db) -> list:
    """What --check compares: everything in the catalog, independent of the file's formatting."""
    def num(x):
        return None if x is None else float(x)

    def choices(s):
        return None if not s.choices else sorted((int(k), str(v)) for k, v in s.choices.items())

    def text(c):
        return None if c is None else str(c)

    out = [("bus", sorted(text(b.comment) for b in db.buses)),
           ("nodes", sorted((n.name, text(n.comment)) for n in db.nodes))]
    for msg in sorted(db.messages, key=lambda m: m.frame_id):
        out.append((msg.frame_id, msg.name, msg.length, tuple(msg.senders), text(msg.comment),
                    msg.is_extended_frame))
        for s in sorted(msg.signals, key=lambda s: s.name):
            out.append((msg.name, s.name, s.start, s.length, s.byte_order, s.is_signed, num(s.scale),
                        num(s.offset), num(s.minimum), num(s.maximum), s.unit or None, text(s.comment),
                        choices(s), s.is_multiplexer, tuple(s.multiplexer_ids or ()), s.multiplexer_signal,
                        tuple(s.receivers)))
    return out


def stale(path: Path = OUTPUT, nodes: int = 0) -> str:
    """'' when `path` holds the current catalog (expanded for `nodes`); else one line saying why not."""
    if not path.is_file():
        return f"{path} is missing"
    try:
        on_disk = cantools.database.load_file(str(path), database_format="dbc")
    except (cantools.database.UnsupportedDatabaseFormatError, OSError, ValueError) as exc:
        return f"{path} does not load: {exc}"
    have, want = _content(on_disk), _content(build_database(nodes))
    if have == want:
        return ""
    for a, b in zip(have, want):
        if a != b:
            return f"{path} is stale: has {a!r}, hal/wire.py says {b!r}"
    return f"{path} is stale: {len(have)} entries, hal/wire.py gives {len(want)}"


def main(argv: list[str] | None = None) -> int:
    ap = Parser(prog="python -m tools.gen_dbc", description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true",
                    help="exit 1 when hal/lcn.dbc (or --out, for --nodes) is not what this would write")
    ap.add_argument("--nodes", type=int, default=0, metavar="N",
                    help="spell out every per-node message for nodes 1..N (needs --out)")
    ap.add_argument("--out", type=Path, default=None, help=f"file to write (default {OUTPUT.relative_to(ROOT)})")
    args = ap.parse_args(argv)
    if args.check:
        why = stale(args.out or OUTPUT, args.nodes)
        if why:
            again = f" --nodes {args.nodes} --out {args.out}" if args.nodes else ""
            print(f"{why}: run python -m tools.gen_dbc{again}", file=sys.stderr)
            return 1
        print(f"{(args.out or OUTPUT)} is current")
        return 0
    if args.nodes and args.out is None:
        ap.error("--nodes writes an expanded file: give it --out FILE (hal/lcn.dbc stays at base ids)")
    try:
        text = dbc_text(args.nodes)
    except ValueError as exc:
        ap.error(str(exc))
    out = args.out or OUTPUT
    out.write_text(text, encoding="ascii", newline="\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
