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
from firmware.lrsf_hardcoded import LrsfHardcoded
from firmware.lrsf_rl import LrsfRl

CONTROLLERS = {
    LrsfHardcoded.NAME: LrsfHardcoded,
    HrsfHardcoded.NAME: HrsfHardcoded,
    LrsfRl.NAME: LrsfRl,
    HrsfRl.NAME: HrsfRl,
    HrsfPace.NAME: HrsfPace,
}
