"""Eq. 1's back-off, shared by the hard-coded controllers (and the RL ones' reflex).

    v = -(e^{f_max} + U(0,1)) * V_UNIT

U is drawn once, when a back-off starts, and kept until it ends: the paper adds it so that two
overlapping robots move at different speeds, which a fresh draw every tick would average away.
Two robots that see the same overlap and both reverse may travel together, so the back-off is
judged over a window (`backoff_window_ticks`, 10): at the end of each window, if the overlap grew
over it, the direction flips. (Judging every tick makes robots jitter in place, pinned to walls.)
A robot pinned against a wall or another body sees the same overlap window after window: an
unchanged overlap with a contact sensor tripped counts as "grew" too, or it would stay stuck.

With `wiggle`, a back-off also turns slightly, at a rate drawn once per back-off (`w`, up to 1/16
of the maximum turn rate): a robot that backs off straight back and forth cannot part from one
that overlaps it side by side, facing the same way (pinned against a wall they stay stuck for
good). The LRSF controllers back off this way; HRSF robots steer by the orbit rules instead.

Integers only; `speed()` allocates nothing. Imports only hal and firmware.
"""

from firmware.geometry import exp_q10


class Backoff:
    """State of one robot's back-off: active flag, U, direction, window start and overlap."""

    def __init__(self, hal, params, wiggle=0):
        self.hal = hal
        self.params = params  # V_UNIT and the window, read when used (no attribute names of their own)
        # wiggle: also draw a slight turn rate per back-off, in [-w_max/16, w_max/16) (LRSF).
        self.wiggle = wiggle
        self.w_max = params.w_max_mrad_s
        self.w = 0
        self.active = 0
        self.u_q10 = 0  # U(0,1) in 1/1024
        self.direction = -1  # -1 backwards (the paper's), +1 after a flip
        self.t0 = 0
        self.f0 = 0

    def nbytes(self):
        return 8 * 4

    def speed(self, f_max):
        """Forward speed in mm/s (negative = backwards) for this tick of a back-off.

        :param f_max: the largest overlap fraction with a neighbour, Q14 (16384 = 1.0).
        """
        now = self.hal.ticks()
        if not self.active:
            self.active = 1
            if self.wiggle:
                self.w = ((self.hal.rand() * (self.w_max >> 3)) >> 16) - (self.w_max >> 4)
            self.u_q10 = self.hal.rand() >> 6
            self.direction = -1
            self.t0 = now
            self.f0 = f_max
        elif now - self.t0 >= self.params.backoff_window_ticks:
            if f_max > self.f0 or (f_max == self.f0 and self.hal.obstacle()):
                self.direction = -self.direction
            self.t0 = now
            self.f0 = f_max
        # (e^f in Q10 + U in Q10) * V_UNIT <= (2784 + 1023) * 1000: well inside 31 bits.
        mag = ((exp_q10(f_max) + self.u_q10) * self.params.v_unit_mm_s) >> 10
        return self.direction * mag

    def stop(self):
        """The overlap is fixed: the next back-off starts afresh (new U, backwards)."""
        self.active = 0
