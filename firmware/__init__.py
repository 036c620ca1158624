"""firmware: the controllers, written once for every host.

`CONTROLLERS` maps a controller's name to its class; a host constructs one per robot as
`cls(hal, params)` (params: `firmware.params.Params`) and calls `step()` once per tick. Each
class also declares `FIELD` (the scalar field it expects: "cone" or "quadrants") and
`STATE_NAMES` (what its integer `state` attribute means). Learning controllers also declare
`RL_STATES` and `RL_ACTIONS` (names of their Q-table's rows and columns) and keep a
`learner` (`firmware.learner.Learner`).

MicroPython-compatible, integer-only, no allocation inside step(): see ARCHITECTURE.md.
Imports only hal and firmware.
"""

from firmware.hrsf_hardcoded import HrsfHardcoded
from firmware.hrsf_pace import HrsfPace
from firmware.hrsf_rl import HrsfRl
from firmware.lrsf_gather import LrsfGather
from firmware.lrsf_hardcoded import LrsfHardcoded
from firmware.lrsf_rl import LrsfRl

CONTROLLERS = {
    LrsfHardcoded.NAME: LrsfHardcoded,
    HrsfHardcoded.NAME: HrsfHardcoded,
    LrsfRl.NAME: LrsfRl,
    HrsfRl.NAME: HrsfRl,
    LrsfGather.NAME: LrsfGather,
    HrsfPace.NAME: HrsfPace,
}

# Host metadata of lrsf-gather-rl, set here because a board never imports this file: its 20 state
# names (index firmware.lrsf_gather.gather_state's) would be 900 B of the bundle's heap budget.
setattr(LrsfGather, "RL_STATES", tuple(z + q + w for z in ("alone", "n=2", "n<=TR/2", "n<TR", "n=TR")
                                        for q in (" Q2-4", " Q1") for w in ("", " restless")))
