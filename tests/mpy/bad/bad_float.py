"""A deliberately broken controller: a float in step() (a board without an FPU pays dearly)."""

from firmware.hrsf_hardcoded import HrsfHardcoded


class BadFloat(HrsfHardcoded):
    NAME = "bad-float"

    def step(self):
        HrsfHardcoded.step(self)
        self.gain = self.tr * 0.5
