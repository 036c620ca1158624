"""A deliberately broken controller: it allocates a list in every step()."""

from firmware.hrsf_hardcoded import HrsfHardcoded


class BadList(HrsfHardcoded):
    NAME = "bad-list"

    def step(self):
        HrsfHardcoded.step(self)
        self.recent = [self.state, self.contour.tau]
