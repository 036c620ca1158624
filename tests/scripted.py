"""A scripted HAL for controller tests: readings are set by the test, commands are recorded.

Only host-side tests import this; it follows the HAL contract (ints, caller-owned buffers).
"""

from __future__ import annotations

from firmware.params import Params
from hal.contract import Hal


def scripted_params(**kw) -> Params:
    """The controllers' default Params with a 400 tau_floor (the scripted cone readings' orbit)
    and each keyword set over them."""
    p = Params()
    p.tau_floor = 400
    for k, v in kw.items():
        setattr(p, k, v)
    return p


class ScriptedHal(Hal):
    has_pose = True
    has_tracker = True

    def __init__(self) -> None:
        self.floor_values = [500, 500, 500]
        self.obstacle_bits = 0
        self.neighbor_dists: list[int] = []
        self.cluster = 1
        self.coverage = 128
        self.pose_values = [100, 100, 0]
        self.tick = 0
        self.rand_values: list[int] = []
        self.rand_default = 32768
        self.drives: list[tuple[int, int]] = []
        self.leds: list[int] = []
        self.store = bytearray()

    # sensors
    def floor(self, buf3):
        buf3[0], buf3[1], buf3[2] = self.floor_values
        return 3

    def obstacle(self):
        return self.obstacle_bits

    def neighbors(self, buf):
        n = min(len(buf), len(self.neighbor_dists))
        for k in range(n):
            buf[k] = self.neighbor_dists[k]
        return n

    def cluster_size(self):
        return self.cluster

    def cluster_coverage(self):
        return self.coverage

    def pose(self, buf3):
        buf3[0], buf3[1], buf3[2] = self.pose_values
        return 3

    def ticks(self):
        return self.tick

    def rand(self):
        return self.rand_values.pop(0) if self.rand_values else self.rand_default

    # actuators
    def drive(self, v, w):
        assert type(v) is int and type(w) is int, (v, w)
        self.drives.append((v, w))

    def led(self, color):
        self.leds.append(color)

    def store_read(self, buf):
        n = min(len(buf), len(self.store))
        buf[:n] = self.store[:n]
        return n

    def store_write(self, buf):
        self.store[:] = bytes(buf)
        return len(buf)

    @property
    def last_drive(self) -> tuple[int, int]:
        return self.drives[-1]

    @property
    def last_led(self) -> int:
        return self.leds[-1]
