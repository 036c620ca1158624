"""Checksums for firmware and hosts alike: CRC-32 (zlib's) without big ints, and CRC-16/CCITT.

A 32-bit CRC held as one int would be a heap-allocated big int on a 32-bit MicroPython port
(small ints there have 31 bits), so the register is kept as two 16-bit halves. Used by the
Q-table blob (firmware.qtable) and the wire's segmented transfers (hal.xfer).

`crc16_ccitt` is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, no final xor;
the catalogue name is CRC-16/IBM-3740; check value 0x29B1 for b"123456789"), the CRC most UART
protocols of small robots call "CRC-16 CCITT". Used by the serial framing (hal.framing). It
works a nibble at a time from a 16-entry table: two lookups a byte, 32 bytes of table.

MicroPython-compatible: imports nothing; integers only; allocates nothing.
"""


def crc32_write(src, n, dst, pos):
    """Write the CRC-32 (zlib's) of src[0:n] as 4 little-endian bytes at dst[pos:pos+4]."""
    hi = 0xFFFF
    lo = 0xFFFF
    for i in range(n):
        lo ^= src[i]
        for _ in range(8):
            lsb = lo & 1
            lo = (lo >> 1) | ((hi & 1) << 15)
            hi >>= 1
            if lsb:
                hi ^= 0xEDB8
                lo ^= 0x8320
    hi ^= 0xFFFF
    lo ^= 0xFFFF
    dst[pos] = lo & 0xFF
    dst[pos + 1] = lo >> 8
    dst[pos + 2] = hi & 0xFF
    dst[pos + 3] = hi >> 8


CRC16_NIBBLE = (
    0x0000, 0x1021, 0x2042, 0x3063, 0x4084, 0x50A5, 0x60C6, 0x70E7,
    0x8108, 0x9129, 0xA14A, 0xB16B, 0xC18C, 0xD1AD, 0xE1CE, 0xF1EF,
)


def crc16_ccitt(src, start, n, crc=0xFFFF):
    """CRC-16/CCITT-FALSE of src[start:start+n], continuing from `crc` (0xFFFF to begin)."""
    table = CRC16_NIBBLE
    for i in range(start, start + n):
        b = src[i]
        crc = ((crc << 4) & 0xFFFF) ^ table[(crc >> 12) ^ (b >> 4)]
        crc = ((crc << 4) & 0xFFFF) ^ table[(crc >> 12) ^ (b & 0x0F)]
    return crc
