"""Checksums for firmware and hosts alike: CRC-32 (zlib's) without big ints.

A 32-bit CRC held as one int would be a heap-allocated big int on a 32-bit MicroPython port
(small ints there have 31 bits), so the register is kept as two 16-bit halves. Used by the
Q-table blob (firmware.qtable) and the wire's segmented transfers (hal.xfer).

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
