"""A deliberately broken controller: it imports typing, which MicroPython does not have."""

from typing import List  # noqa: F401

from firmware.hrsf_hardcoded import HrsfHardcoded


class BadTyping(HrsfHardcoded):
    NAME = "bad-typing"
