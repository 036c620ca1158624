"""`lcn run --can-log FILE`: every frame of a HIL run, stamped in simulated bus time.

`CanLog` writes through python-can's writers, in the format of the file's suffix (.log candump,
.asc, .blf); a frame's stamp is its tick / TICK_HZ plus the transmission times, at `bitrate`, of
the frames before it in that tick.

Must not import tools.
"""

from __future__ import annotations

from pathlib import Path

from hal.contract import TICK_HZ
from hal.errors import InitError
from simhost.transport import FOREIGN_ID


class CanLog:
    """Frames stamped in simulated bus time, written through python-can's writers."""

    def __init__(self, path: Path, bitrate: int) -> None:
        import can

        self.path = Path(path)
        if self.path.suffix.lower() not in (".log", ".asc", ".blf"):
            raise InitError(f"--can-log {str(self.path)!r}: the suffix picks the format: .log (candump), .asc or .blf")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._can = can
        self.writer = can.Logger(str(self.path))
        self.bitrate = bitrate
        self.tick = 0
        self.offset_s = 0.0

    def start_tick(self, tick: int) -> None:
        self.tick = tick
        self.offset_s = 0.0

    def write(self, can_id: int, data: bytes, rx: bool, bits: int) -> None:
        stamp = self.tick / TICK_HZ + self.offset_s
        self.offset_s += bits / self.bitrate
        msg = self._can.Message(timestamp=stamp, arbitration_id=can_id & 0x1FFFFFFF, data=data,
                                is_extended_id=bool(can_id & FOREIGN_ID), is_rx=rx, channel="can0", check=False)
        self.writer.on_message_received(msg)

    def close(self) -> None:
        self.writer.stop()
