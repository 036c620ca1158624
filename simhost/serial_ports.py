"""Opening a pyserial port: `open_port(url, baudrate)`, with a one-line `InitError` and a hint.

Anything `serial.serial_for_url` takes (/dev/ttyUSB0, COM3, a pty path, loop://,
socket://HOST:PORT, rfc2217://HOST:PORT, ...), opened non-blocking with a 2 s write timeout. A
port that cannot open says why and what to try (no such port, no permission, busy, nobody
listening); `why_cut(exc)` words a failed read or write. pyserial is imported when a port opens.

Must not import tools.
"""

from __future__ import annotations

import errno

from hal.errors import InitError


def _pyserial():
    import serial

    return serial


#: pyserial's words for a port that went away, and ours.
_GONE = (("readiness to read but returned no data", "the device is gone (no data where data was announced)"),
         ("socket disconnected", "the peer closed the connection"),
         ("input/output error", "I/O error"))


def why_cut(exc: BaseException) -> str:
    """What a failed read or write on a port says, in our words where pyserial's are obscure."""
    text = (str(exc) or type(exc).__name__).strip()
    low = text.lower()
    for words, ours in _GONE:
        if words in low:
            return ours
    return text


def _hint(url: str, exc: BaseException) -> str:
    text = str(exc)
    low = text.lower()
    if "://" in url and ("invalid url" in low or "not supported" in low or "expected" in low):
        return ("pyserial takes a device path (/dev/ttyUSB0, COM3), loop://, socket://HOST:PORT, "
                "rfc2217://HOST:PORT, spy://PORT, ...")
    code = getattr(exc, "errno", None)
    if code == errno.ENOENT or "no such file" in low:
        return "no such port: is the robot plugged in? `python -m serial.tools.list_ports` lists the ports"
    if code == errno.EACCES or "permission denied" in low:
        return "no permission: add yourself to the dialout group (`sudo usermod -aG dialout $USER`, log in again)"
    if code == errno.EBUSY or "busy" in low:
        return "another program has the port open (a serial monitor? ModemManager?)"
    if url.startswith(("socket://", "rfc2217://")):
        return "is the other end listening there (lcn serial-pair, a robot's TCP bridge, ser2net)?"
    return "check the port's name and that it is a serial port"


def open_port(url: str, baudrate: int = 1_000_000, **kw):
    """pyserial's port for `url`, non-blocking; InitError in one line with a hint if it cannot open."""
    serial = _pyserial()
    if not isinstance(baudrate, int) or baudrate <= 0:
        raise InitError(f"serial {url}: the baud rate must be a positive integer, got {baudrate!r}")
    options = {"write_timeout": 2.0, **kw}
    try:
        return serial.serial_for_url(url, baudrate=baudrate, timeout=0, **options)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise InitError(f"serial {url}: cannot open: {str(exc).strip()}; {_hint(url, exc)}") from exc
