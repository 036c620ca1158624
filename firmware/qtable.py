"""Tabular Q-learning in integers, and the Q-table's persistent blob.

`QTable`: states x actions values in one `array('h')`, scale 1024 = 1.0 (Q10), saturated to
int16 explicitly (CPython's array raises on overflow, MicroPython's wraps: never rely on either).
The update is the textbook one in fixed point:

    Q(s, a) += alpha * (r + gamma * max_a' Q(s', a') - Q(s, a))

with r in Q10, alpha and gamma as numerator/256 and round-half-up shifts; epsilon-greedy choice
with epsilon as numerator/65536 (compared with one `hal.rand()`), ties between best actions broken
uniformly at random. `learn = 0` freezes the table; `greedy = 1` never explores (evaluation).

Blob (what `store_write` holds and what a host `.qt` file contains), little-endian:

    offset  size  field
    0       4     magic b"LCNQ"
    4       1     format version (1)
    5       1     states
    6       1     actions
    7       1     name length L (1..32)
    8       L     controller name, ASCII (e.g. "hrsf-rl")
    8+L     2     scale (1024)
    10+L    2*S*A values, int16, row-major (state by state)
    ...     4     CRC-32 (IEEE, as zlib.crc32) over every byte before it

`check_blob` refuses a truncated, corrupted, wrong-version, wrong-shape or wrong-controller blob
with an error code (0 when valid; simhost.qtfile's BLOB_ERRORS says what each means); nothing is
loaded unless every check passes.
CRC-32 is computed in two 16-bit halves, so no intermediate leaves 31 bits (a 32-bit CRC as one
int would be a heap-allocated big int on a 32-bit MicroPython board).

`pack_blob` and `QTable.choose/update` allocate nothing; `check_blob` (a boot-time call) allocates
its 4-byte CRC scratch.
The codes and sizes are `_`-prefixed const()s: on a board a public module constant is a name in
RAM and a dict entry, a `_` const() is compiled in. CPython keeps them as module attributes, which
simhost.qtfile re-exports under public names (BLOB_OK, BLOB_HEADER, NAME_MAX, SCALE...): this is
their one definition.
Imports only array, hal and firmware.
"""


from hal.compat import const, zeros
from hal.crc import crc32_write  # noqa: F401  (re-exported: hosts and tests check blobs with it)

_SCALE = const(1024)
_Q_MAX = const(32767)
_Q_MIN = const(-32768)
_BLOB_VERSION = const(1)
_BLOB_HEADER = const(8)  # magic, version, states, actions, name length
_NAME_MAX = const(32)
_MAGIC0 = const(0x4C)  # "L"
_MAGIC1 = const(0x43)  # "C"
_MAGIC2 = const(0x4E)  # "N"
_MAGIC3 = const(0x51)  # "Q"

_BLOB_OK = const(0)
_BLOB_TRUNCATED = const(1)
_BLOB_MAGIC = const(2)
_BLOB_VERSION_MISMATCH = const(3)
_BLOB_CRC = const(4)
_BLOB_SHAPE = const(5)
_BLOB_NAME = const(6)
_BLOB_SCALE = const(7)


def blob_size(states, actions, name_len):
    """Bytes of a blob for a states x actions table and a name of name_len bytes."""
    return _BLOB_HEADER + name_len + 2 + 2 * states * actions + 4


def pack_blob(buf, name, states, actions, values):
    """Write a blob into the caller's bytearray; return its length.

    :param name: the controller's name as bytes (ASCII, 1..32 bytes).
    :param values: the table, an array('h') of states * actions.
    """
    L = len(name)
    buf[0] = _MAGIC0
    buf[1] = _MAGIC1
    buf[2] = _MAGIC2
    buf[3] = _MAGIC3
    buf[4] = _BLOB_VERSION
    buf[5] = states
    buf[6] = actions
    buf[7] = L
    for k in range(L):
        buf[_BLOB_HEADER + k] = name[k]
    p = _BLOB_HEADER + L
    buf[p] = _SCALE & 0xFF
    buf[p + 1] = _SCALE >> 8
    p += 2
    for k in range(states * actions):
        v = values[k]
        buf[p] = v & 0xFF
        buf[p + 1] = (v >> 8) & 0xFF
        p += 2
    crc32_write(buf, p, buf, p)
    return p + 4


def check_blob(buf, n, name, states, actions):
    """Error code (_BLOB_OK = 0 when valid) of the first n bytes of buf for this controller.

    :param name: the expected controller name as bytes; pass b"" to accept any name.
    :param states, actions: the expected shape; pass 0 to accept any.
    """
    if n < _BLOB_HEADER:
        return _BLOB_TRUNCATED
    if buf[0] != _MAGIC0 or buf[1] != _MAGIC1 or buf[2] != _MAGIC2 or buf[3] != _MAGIC3:
        return _BLOB_MAGIC
    if buf[4] != _BLOB_VERSION:
        return _BLOB_VERSION_MISMATCH
    s = buf[5]
    a = buf[6]
    L = buf[7]
    if L < 1 or L > _NAME_MAX:
        return _BLOB_TRUNCATED
    # Name and shape first (a store may hold a longer blob than this controller reads): "made for
    # another controller" is the useful answer; the CRC then vouches for every byte.
    if len(name) and n >= _BLOB_HEADER + L:
        if L != len(name):
            return _BLOB_NAME
        for k in range(L):
            if buf[_BLOB_HEADER + k] != name[k]:
                return _BLOB_NAME
    if (states and s != states) or (actions and a != actions) or s * a == 0:
        return _BLOB_SHAPE
    size = blob_size(s, a, L)
    if n < size:
        return _BLOB_TRUNCATED
    crc_at = size - 4
    crc = bytearray(4)  # boot-time check: this is its one allocation
    crc32_write(buf, crc_at, crc, 0)
    if crc[0] != buf[crc_at] or crc[1] != buf[crc_at + 1] or crc[2] != buf[crc_at + 2] or crc[3] != buf[crc_at + 3]:
        return _BLOB_CRC
    if n != size:
        return _BLOB_TRUNCATED  # trailing bytes: not this format
    p = _BLOB_HEADER + L
    if buf[p] | (buf[p + 1] << 8) != _SCALE:
        return _BLOB_SCALE
    return _BLOB_OK


def unpack_values(buf, values, count):
    """Copy `count` int16 values from a blob that passed check_blob into `values`."""
    p = _BLOB_HEADER + buf[7] + 2  # past the header, the name and the scale
    for k in range(count):
        v = buf[p] | (buf[p + 1] << 8)
        values[k] = v - 65536 if v > 32767 else v
        p += 2


class QTable:
    """A states x actions Q-table learning from one robot's HAL.

    :param alpha, gamma: learning rate and discount, numerator/256 (0..256).
    :param eps16: exploration probability, numerator/65536.
    """

    def __init__(self, hal, states, actions, alpha, gamma, eps16, learn=1, greedy=0):
        self.hal = hal
        self.states = states
        self.actions = actions
        self.values = zeros("h", states * actions)
        self.alpha = alpha
        self.gamma = gamma
        self.eps16 = eps16
        self.learn = learn
        self.greedy = greedy

    def nbytes(self):
        """Bytes of the table itself (int16 per value)."""
        return 2 * self.states * self.actions

    def best_value(self, s):
        """max_a Q(s, a)."""
        vals = self.values
        base = s * self.actions
        best = vals[base]
        for k in range(1, self.actions):
            v = vals[base + k]
            if v > best:
                best = v
        return best

    def greedy_action(self, s):
        """An action of highest value in state s, ties broken uniformly at random."""
        vals = self.values
        base = s * self.actions
        best = self.best_value(s)
        ties = 0
        for k in range(self.actions):
            if vals[base + k] == best:
                ties += 1
        pick = (self.hal.rand() * ties) >> 16 if ties > 1 else 0
        for k in range(self.actions):
            if vals[base + k] == best:
                if pick == 0:
                    return k
                pick -= 1
        return 0

    def choose(self, s):
        """Epsilon-greedy action in state s (greedy only when `greedy` is set)."""
        if not self.greedy and self.eps16 > 0 and self.hal.rand() < self.eps16:
            return (self.hal.rand() * self.actions) >> 16
        return self.greedy_action(s)

    def update(self, s, a, r, s2):
        """One Q-learning step for (s, a) -> reward r (Q10) -> s2. No-op when frozen.

        Widths: gamma * maxQ <= 256 * 32768 = 2**23; alpha * delta <= 256 * 2**17 = 2**25.
        """
        if not self.learn:
            return
        k = s * self.actions + a
        q = self.values[k]
        target = r + ((self.gamma * self.best_value(s2) + 128) >> 8)
        q += (self.alpha * (target - q) + 128) >> 8
        if q > _Q_MAX:
            q = _Q_MAX
        elif q < _Q_MIN:
            q = _Q_MIN
        self.values[k] = q
