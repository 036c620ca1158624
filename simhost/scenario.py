"""Scenarios: what one simulated trial is, read from TOML, checked, with the paper's defaults.

A scenario file holds any subset of these keys (everything else is refused); the allowed range
of each number is given after the comment's "in" (integers a..b, numbers in intervals):

    seed = 0                      # trial seed: placement and every robot's rand(), in 0..2**63-1
    ticks = 10000                 # control ticks to run (TICK_HZ = 30 per second), in 1..10**9
    robots = 8                    # TR, in 1..100000 (and they must fit: half the free area)
    controller = "hrsf-hardcoded" # a name in firmware.CONTROLLERS
    coverage_radius_mm = 75       # r_c, whole mm (the firmware sees integer mm), in 1..8000
    robot_radius_mm = 10          # the robots' bodies, in [1, (shorter arena side - 2) / 2]

    [arena]
    width_mm = 900                # in [10, 16000]
    height_mm = 900               # in [10, 16000]

    [speeds]                      # drive() takes int16 mm/s and mrad/s: the upper bounds
    forward_mm_per_tick = 2.0     # V_MAX of Eq. 3 (and LRSF cruising), in (0, 1092.23]
    max_turn_rad_per_tick = 0.3   # the maximum turn rate, in (0, 1.09223]
    limit_mm_per_tick = 3.0       # the motors' top speed: drive() saturates here, in [forward, 1092.23]

    [field]                       # default: the controller's own (cone for HRSF, quadrants for LRSF)
    kind = "cone"                 # cone | quadrants | image | uniform
    resolution = 64               # cone: grid cells per side, in 1..2048
    image = "floor.png"           # image: grey-scale PNG, relative to the scenario file (at most
                                  # 2048 x 2048 pixels: simhost.field.MAX_IMAGE_PIXELS)
    value = 0.5                   # uniform: the value everywhere, in [0, 1]
    sampling = "bilinear"         # bilinear | nearest (default nearest for quadrants)

    [[obstacles]]                 # any number, static
    kind = "circle"               # circle: x_mm, y_mm, radius_mm
    x_mm = 450                    # the centre lies in the arena: x in [0, width], y in [0, height]
    y_mm = 450
    radius_mm = 40                # in (0, the arena's diagonal]
    [[obstacles]]
    kind = "box"                  # box: x_mm, y_mm (centre), width_mm, height_mm (each in (0, the
    ...                           # arena's diagonal]), angle_deg in [-360, 360]

    [radio]                       # the messages of hal.contract's send()/recv() (simhost.radio)
    loss = 0.0                    # probability that a message misses one receiver, seeded, in [0, 1]
    latency_ticks = 0             # extra ticks before delivery (0: the next tick), in 0..3000

    [params]                      # controller parameters, integers (firmware.params.Params.TUNABLE)
    wait_ticks = 600

    [learning]                    # the RL controllers
    learning_rate = 0.1           # alpha, in (0, 1] (firmware: numerator/256)
    discount = 0.9                # gamma, in [0, 1) (firmware: numerator/256)
    epsilon = 0.1                 # exploration, in [0, 1] (firmware: numerator/65536)
    decision_ticks = 60           # a decision epoch at least this often, in 1..10**6
    save_ticks = 3000             # write the Q-table to the store this often (0 = never), in 0..10**9
    frozen = false                # true: the table does not learn (it still explores: see greedy)
    greedy = false                # true: never explore, always a best action (TOML true/false only)
    qtable = "qtable.qt"          # optional: every robot boots from this table (relative to the file)
    qtable_sha256 = "..."         # optional: the table's SHA-256; another file is refused

Every number must be finite (TOML's nan and inf are refused) and every flag a TOML boolean.
A wrong key, a wrong type or an impossible value raises `ScenarioError` with one line that names
the key and what is allowed. `Scenario.to_toml()` writes the fully resolved scenario, which
`load_scenario` reads back to the same scenario ([radio] only when it differs from the perfect
radio, so that a scenario without one keeps its text and SHA-256).

Why one module of about 560 lines: most of it is the keys, their ranges and the one-line
refusal of each, kept next to the fields they check.

Must not import tools.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import tomli_w

from firmware import CONTROLLERS
from firmware.params import Params
from hal.contract import TICK_HZ
from hal.errors import InitError
from simhost.field import MAX_GRID_SIDE
from simhost.qtfile import QTableError, read_qt_bytes, sha256_hex
from simhost.world import BoxObstacle, CircleObstacle, Obstacle

MAX_ROBOTS = 100_000
#: Arena sides and r_c are bounded so that firmware integers stay small (pose fits int16, squared
#: distances and d << 15 stay under 2**30).
MAX_ARENA_MM = 16_000
MAX_COVERAGE_MM = 8_000
#: A scenario file is read whole: 1 MiB is thousands of obstacles, and refuses a wrong file early.
MAX_SCENARIO_BYTES = 2**20
FIELD_KINDS = ("cone", "quadrants", "image", "uniform")
SAMPLINGS = ("bilinear", "nearest")


class ScenarioError(InitError):
    """A scenario key is unknown, of the wrong type, or impossible."""


@dataclass(frozen=True)
class FieldSpec:
    kind: str = ""  # "" = the controller's own
    resolution: int = 64
    image: str = ""
    value: float = 0.5
    sampling: str = ""  # "" = the kind's default


@dataclass(frozen=True)
class Scenario:
    """One trial's set-up. Defaults are the paper's (ARCHITECTURE.md, "The simulated world")."""

    seed: int = 0
    ticks: int = 10_000
    robots: int = 8
    controller: str = "hrsf-hardcoded"
    coverage_radius_mm: int = 75
    robot_radius_mm: float = 10.0
    arena_width_mm: float = 900.0
    arena_height_mm: float = 900.0
    forward_mm_per_tick: float = 2.0
    max_turn_rad_per_tick: float = 0.3
    limit_mm_per_tick: float = 3.0
    field: FieldSpec = field(default_factory=FieldSpec)
    obstacles: tuple[Obstacle, ...] = ()
    params: tuple[tuple[str, int], ...] = ()
    learning_rate: float = 0.1
    discount: float = 0.9
    epsilon: float = 0.1
    decision_ticks: int = 60
    save_ticks: int = 3000
    frozen: bool = False
    greedy: bool = False
    #: The Q-table every robot boots from ("" = the controller's own), relative to base_dir, and
    #: its SHA-256 ("" = not checked). `lcn run` boots from it when --qtable is not given.
    qtable: str = ""
    qtable_sha256: str = ""
    #: [radio]: each (message, receiver) is lost with this probability; delivery this many
    #: ticks after the next one.
    radio_loss: float = 0.0
    radio_latency_ticks: int = 0
    #: Folder that relative paths (the field image) are resolved against.
    base_dir: str = "."

    # -- derived -----------------------------------------------------------------------

    @property
    def field_kind(self) -> str:
        return self.field.kind or CONTROLLERS[self.controller].FIELD

    @property
    def field_sampling(self) -> str:
        if self.field.sampling:
            return self.field.sampling
        return "nearest" if self.field_kind in ("quadrants", "uniform") else "bilinear"

    @property
    def image_path(self) -> Path:
        p = Path(self.field.image)
        return p if p.is_absolute() else Path(self.base_dir) / p

    @property
    def qtable_path(self) -> Path:
        p = Path(self.qtable)
        return p if p.is_absolute() else Path(self.base_dir) / p

    def with_overrides(self, **changes: Any) -> "Scenario":
        """A copy with some top-level keys changed (None values are ignored), then checked."""
        changes = {k: v for k, v in changes.items() if v is not None}
        out = replace(self, **changes)
        validate(out, "command line")
        return out

    def firmware_params(self, tau_floor: int) -> Params:
        """The controllers' integer boot parameters for this scenario."""
        p = Params()
        p.tr = self.robots
        p.r_c_mm = int(self.coverage_radius_mm)
        p.v_max_mm_s = int(round(self.forward_mm_per_tick * TICK_HZ))
        p.w_max_mrad_s = int(round(self.max_turn_rad_per_tick * 1000 * TICK_HZ))
        p.arena_w_mm = int(round(self.arena_width_mm))
        p.arena_h_mm = int(round(self.arena_height_mm))
        p.tau_floor = int(tau_floor)
        p.alpha_256 = max(1, int(round(self.learning_rate * 256)))
        p.gamma_256 = int(round(self.discount * 256))
        p.eps16 = int(round(self.epsilon * 65536))
        p.decision_ticks = self.decision_ticks
        p.save_ticks = self.save_ticks
        p.learn = 0 if self.frozen else 1
        p.greedy = 1 if self.greedy else 0
        for name, value in self.params:
            setattr(p, name, value)
        return p

    @property
    def v_limit_mm_s(self) -> int:
        return int(round(self.limit_mm_per_tick * TICK_HZ))

    @property
    def w_limit_mrad_s(self) -> int:
        return int(round(self.max_turn_rad_per_tick * 1000 * TICK_HZ))

    # -- TOML --------------------------------------------------------------------------

    def to_dict(self, base: str | Path | None = None) -> dict[str, Any]:
        """The fully resolved scenario as TOML-ready data (defaults made explicit).

        Paths (the field image, the Q-table) are written absolute, except those inside `base`,
        the folder the scenario is written to, which are written relative to it (a run folder
        that holds its table can be moved)."""
        fd: dict[str, Any] = {"kind": self.field_kind, "sampling": self.field_sampling}
        if self.field_kind == "cone":
            fd["resolution"] = self.field.resolution
        elif self.field_kind == "image":
            fd["image"] = _path_for(self.image_path, base)
        elif self.field_kind == "uniform":
            fd["value"] = self.field.value
        obstacles = []
        for ob in self.obstacles:
            if isinstance(ob, CircleObstacle):
                obstacles.append({"kind": "circle", "x_mm": ob.x_mm, "y_mm": ob.y_mm, "radius_mm": ob.radius_mm})
            else:
                obstacles.append(
                    {"kind": "box", "x_mm": ob.x_mm, "y_mm": ob.y_mm, "width_mm": ob.width_mm,
                     "height_mm": ob.height_mm, "angle_deg": ob.angle_deg}
                )
        defaults = Params()
        # tracker only when set (as [radio]): scenarios that do not set it keep their text and SHA-256
        params = {name: getattr(defaults, name) for name in Params.TUNABLE if name != "tracker"}
        params.update(dict(self.params))
        radio = {"loss": self.radio_loss, "latency_ticks": self.radio_latency_ticks}
        return {
            "seed": self.seed,
            "ticks": self.ticks,
            "robots": self.robots,
            "controller": self.controller,
            "coverage_radius_mm": self.coverage_radius_mm,
            "robot_radius_mm": self.robot_radius_mm,
            "arena": {"width_mm": self.arena_width_mm, "height_mm": self.arena_height_mm},
            "speeds": {
                "forward_mm_per_tick": self.forward_mm_per_tick,
                "max_turn_rad_per_tick": self.max_turn_rad_per_tick,
                "limit_mm_per_tick": self.limit_mm_per_tick,
            },
            "field": fd,
            "obstacles": obstacles,
            # only when set: scenarios without a radio table keep their text and SHA-256
            **({"radio": radio} if (self.radio_loss, self.radio_latency_ticks) != (0.0, 0) else {}),
            "params": params,
            "learning": {
                "learning_rate": self.learning_rate,
                "discount": self.discount,
                "epsilon": self.epsilon,
                "decision_ticks": self.decision_ticks,
                "save_ticks": self.save_ticks,
                "frozen": self.frozen,
                "greedy": self.greedy,
                # only when set: scenarios without a table stay as they were
                **({"qtable": _path_for(self.qtable_path, base)} if self.qtable else {}),
                **({"qtable_sha256": self.qtable_sha256} if self.qtable_sha256 else {}),
            },
        }

    def to_toml(self, base: str | Path | None = None) -> str:
        return dump_toml(self.to_dict(base))


def _path_for(p: Path, base: str | Path | None) -> str:
    full = p.resolve()
    if base is not None:
        try:
            return str(full.relative_to(Path(base).resolve()))
        except ValueError:
            pass
    return str(full)


# -- reading ---------------------------------------------------------------------------

_TOP = {
    "seed": int, "ticks": int, "robots": int, "controller": str,
    "coverage_radius_mm": float, "robot_radius_mm": float,
    "arena": dict, "speeds": dict, "field": dict, "obstacles": list, "params": dict, "learning": dict,
    "radio": dict,
}
_RADIO = {"loss": float, "latency_ticks": int}
#: The most extra radio latency a scenario may ask for, ticks (100 s).
MAX_RADIO_LATENCY_TICKS = 3000
_ARENA = {"width_mm": float, "height_mm": float}
_SPEEDS = {"forward_mm_per_tick": float, "max_turn_rad_per_tick": float, "limit_mm_per_tick": float}
_FIELD = {"kind": str, "resolution": int, "image": str, "value": float, "sampling": str}
_CIRCLE = {"kind": str, "x_mm": float, "y_mm": float, "radius_mm": float}
_BOX = {"kind": str, "x_mm": float, "y_mm": float, "width_mm": float, "height_mm": float, "angle_deg": float}
_LEARNING = {"learning_rate": float, "discount": float, "epsilon": float, "decision_ticks": int,
             "save_ticks": int, "frozen": bool, "greedy": bool, "qtable": str, "qtable_sha256": str}
_TYPE_WORDS = {int: "an integer", float: "a number", str: "a string", dict: "a table", list: "an array of tables",
               bool: "true or false"}


def load_scenario(path: str | Path | None = None) -> Scenario:
    """Read and check a scenario file; `None` gives the built-in default scenario."""
    if path is None:
        return Scenario()
    p = Path(path)
    where = str(p)
    if not p.is_file():
        raise ScenarioError(f"scenario {where!r} {'is a folder, not a file' if p.is_dir() else 'does not exist'}")
    size = p.stat().st_size
    if size > MAX_SCENARIO_BYTES:
        raise ScenarioError(f"scenario {where!r} holds {size:,} bytes, more than a scenario can need "
                            f"({MAX_SCENARIO_BYTES:,}); is it the right file?")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"scenario {where!r} is not valid TOML: {exc}") from exc
    return scenario_from_dict(data, where, base_dir=str(p.parent))


def scenario_from_dict(data: dict[str, Any], where: str = "scenario", base_dir: str = ".") -> Scenario:
    """Build and check a Scenario from parsed TOML data; `where` names the source in errors."""
    _check_keys(data, _TOP, "", where)
    kw: dict[str, Any] = {"base_dir": base_dir}
    for key in ("seed", "ticks", "robots", "controller", "coverage_radius_mm", "robot_radius_mm"):
        if key in data:
            kw[key] = data[key]
    arena = data.get("arena", {})
    _check_keys(arena, _ARENA, "arena.", where)
    if "width_mm" in arena:
        kw["arena_width_mm"] = float(arena["width_mm"])
    if "height_mm" in arena:
        kw["arena_height_mm"] = float(arena["height_mm"])
    speeds = data.get("speeds", {})
    _check_keys(speeds, _SPEEDS, "speeds.", where)
    for key, value in speeds.items():
        kw[key] = float(value)
    fd = data.get("field", {})
    _check_keys(fd, _FIELD, "field.", where)
    kw["field"] = FieldSpec(
        kind=fd.get("kind", ""),
        resolution=fd.get("resolution", 64),
        image=fd.get("image", ""),
        value=float(fd.get("value", 0.5)),
        sampling=fd.get("sampling", ""),
    )
    obstacles: list[Obstacle] = []
    for k, ob in enumerate(data.get("obstacles", [])):
        prefix = f"obstacles[{k}]."
        if not isinstance(ob, dict):
            raise ScenarioError(f"{where}: 'obstacles' must be an array of tables ([[obstacles]])")
        kind = ob.get("kind")
        if kind == "circle":
            _check_keys(ob, _CIRCLE, prefix, where, required=("x_mm", "y_mm", "radius_mm"))
            obstacles.append(CircleObstacle(float(ob["x_mm"]), float(ob["y_mm"]), float(ob["radius_mm"])))
        elif kind == "box":
            _check_keys(ob, _BOX, prefix, where, required=("x_mm", "y_mm", "width_mm", "height_mm"))
            obstacles.append(
                BoxObstacle(float(ob["x_mm"]), float(ob["y_mm"]), float(ob["width_mm"]),
                            float(ob["height_mm"]), float(ob.get("angle_deg", 0.0)))
            )
        else:
            raise ScenarioError(f"{where}: '{prefix}kind' must be \"circle\" or \"box\", got {kind!r}")
    kw["obstacles"] = tuple(obstacles)
    radio = data.get("radio", {})
    _check_keys(radio, _RADIO, "radio.", where)
    if "loss" in radio:
        kw["radio_loss"] = float(radio["loss"])
    if "latency_ticks" in radio:
        kw["radio_latency_ticks"] = radio["latency_ticks"]
    params = data.get("params", {})
    _check_keys(params, {name: int for name in Params.TUNABLE}, "params.", where)
    kw["params"] = tuple(sorted(params.items()))
    learning = data.get("learning", {})
    _check_keys(learning, _LEARNING, "learning.", where)
    for key, value in learning.items():
        kw[key] = float(value) if _LEARNING[key] is float else value
    if "coverage_radius_mm" in kw:
        r = kw["coverage_radius_mm"]
        if not math.isfinite(r) or r != int(r):
            raise ScenarioError(f"{where}: 'coverage_radius_mm' must be a whole number of mm (the firmware sees integer mm), got {r}")
        kw["coverage_radius_mm"] = int(r)
    if "robot_radius_mm" in kw:
        kw["robot_radius_mm"] = float(kw["robot_radius_mm"])
    sc = Scenario(**kw)
    validate(sc, where)
    return sc


def _check_keys(
    table: Any, schema: dict[str, type], prefix: str, where: str, required: tuple[str, ...] = ()
) -> None:
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: '{prefix.rstrip('.')}' must be a table")
    for key, value in table.items():
        if key not in schema:
            allowed = ", ".join(sorted(schema))
            raise ScenarioError(f"{where}: unknown key '{prefix}{key}'; allowed here: {allowed}")
        want = schema[key]
        ok = isinstance(value, want) and (want is bool or not isinstance(value, bool))
        if want is float:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not ok:
            raise ScenarioError(
                f"{where}: '{prefix}{key}' must be {_TYPE_WORDS[want]}, got {value!r} ({type(value).__name__})"
            )
    for key in required:
        if key not in table:
            raise ScenarioError(f"{where}: '{prefix}{key}' is missing")


def _need(ok: bool, where: str, message: str) -> None:
    if not ok:
        raise ScenarioError(f"{where}: {message}")


#: Limits of drive()'s int16 arguments (mm/s and mrad/s at TICK_HZ), as per-tick speeds.
MAX_SPEED_MM_PER_TICK = 32767 / TICK_HZ
MAX_TURN_RAD_PER_TICK = 32767 / (1000 * TICK_HZ)
#: Below a millimetre a robot is finer than the integer mm its firmware sees (and pymunk's
#: moment of a circle underflows to 0 near 1e-160 mm).
MIN_ROBOT_RADIUS_MM = 1.0
MIN_ARENA_MM = 10.0

_Limit = Any  # a number, or a function of the scenario (for bounds set by other keys)

#: Every numeric key and its allowed range, checked in this order (a bound may depend on a key
#: above it): (key in the file, Scenario attribute, integer?, low, high, which ends are
#: included, unit, what the key is). Obstacles are checked by `_obstacle_ranges`, params by
#: Params.TUNABLE. nan fails every comparison, so each row also refuses nan and inf.
_RANGES: tuple[tuple[str, str, bool, _Limit, _Limit, str, str, str], ...] = (
    ("seed", "seed", True, 0, 2**63 - 1, "[]", "", "the trial seed"),
    ("ticks", "ticks", True, 1, 10**9, "[]", "", "control ticks to run"),
    ("robots", "robots", True, 1, MAX_ROBOTS, "[]", "", "TR, the robots in the swarm"),
    ("coverage_radius_mm", "coverage_radius_mm", True, 1, MAX_COVERAGE_MM, "[]", " mm",
     "r_c, whole mm: the firmware's integers stay small"),
    ("arena.width_mm", "arena_width_mm", False, MIN_ARENA_MM, MAX_ARENA_MM, "[]", " mm",
     "room for a robot; pose fits the firmware's int16"),
    ("arena.height_mm", "arena_height_mm", False, MIN_ARENA_MM, MAX_ARENA_MM, "[]", " mm",
     "room for a robot; pose fits the firmware's int16"),
    ("robot_radius_mm", "robot_radius_mm", False, MIN_ROBOT_RADIUS_MM,
     lambda sc: (min(sc.arena_width_mm, sc.arena_height_mm) - 2.0) / 2.0, "[]", " mm",
     "the robots' bodies; the firmware sees whole mm, and one robot must fit in the arena"),
    ("speeds.forward_mm_per_tick", "forward_mm_per_tick", False, 0, MAX_SPEED_MM_PER_TICK, "(]", " mm/tick",
     "V_MAX; drive() takes int16 mm/s"),
    ("speeds.limit_mm_per_tick", "limit_mm_per_tick", False, lambda sc: sc.forward_mm_per_tick,
     MAX_SPEED_MM_PER_TICK, "[]", " mm/tick",
     "the motors' top speed: at least speeds.forward_mm_per_tick, and drive() takes int16 mm/s"),
    ("speeds.max_turn_rad_per_tick", "max_turn_rad_per_tick", False, 0, MAX_TURN_RAD_PER_TICK, "(]", " rad/tick",
     "drive() takes int16 mrad/s"),
    ("field.resolution", "field.resolution", True, 1, MAX_GRID_SIDE, "[]", "", "cone grid cells per side"),
    ("field.value", "field.value", False, 0.0, 1.0, "[]", "", "a uniform field's value"),
    ("learning.learning_rate", "learning_rate", False, 0.0, 1.0, "(]", "", "alpha"),
    ("learning.discount", "discount", False, 0.0, 1.0, "[)", "", "gamma, below 1"),
    ("learning.epsilon", "epsilon", False, 0.0, 1.0, "[]", "", "the exploration probability"),
    ("learning.decision_ticks", "decision_ticks", True, 1, 10**6, "[]", "", "a decision epoch at least this often"),
    ("learning.save_ticks", "save_ticks", True, 0, 10**9, "[]", "", "0 = never save"),
    ("radio.loss", "radio_loss", False, 0.0, 1.0, "[]", "", "the probability that a message misses one receiver"),
    ("radio.latency_ticks", "radio_latency_ticks", True, 0, MAX_RADIO_LATENCY_TICKS, "[]", " ticks",
     "extra ticks before a message is delivered"),
)


def _bound(limit: _Limit, sc: Scenario) -> float:
    return limit(sc) if callable(limit) else limit


def _interval(lo: float, hi: float, integer: bool, ends: str) -> str:
    if integer:
        return f"{lo}..{hi}" if hi < 2**62 else f"{lo}..2**63-1"
    return f"{ends[0]}{_end(lo)}, {_end(hi)}{ends[1]}"


def _end(x: float) -> str:
    """A range's end as typed: 3600000, not :g's 3.6e+06; 0.0625 as it is."""
    return str(int(x)) if x == int(x) and abs(x) < 1e15 else f"{x:g}"


def check_range(where: str, key: str, value: Any, lo: float, hi: float, integer: bool = False,
                ends: str = "[]", unit: str = "", what: str = "") -> None:
    """Refuse a value outside lo..hi (`ends`: "[]", "(]" or "[)"), not finite, or of the wrong
    kind, in one line: the key, the range, what the key is, the value, what to do."""
    if integer:
        ok = type(value) is int and lo <= value <= hi
    else:
        ok = (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
              and (lo < value if ends[0] == "(" else lo <= value) and (value < hi if ends[1] == ")" else value <= hi))
    if not ok:
        kind = "an integer" if integer else "a finite number"
        raise ScenarioError(f"{where}: '{key}' must be {kind} in {_interval(lo, hi, integer, ends)}{unit} "
                            f"({what}), got {value!r}; set it within that range")


def _obstacle_ranges(sc: Scenario, k: int, ob: Obstacle) -> list[tuple[str, Any, float, float, str, str]]:
    """(key, value, low, high, ends included, what) of one obstacle: the centre in the arena, sizes
    positive and at most the arena's diagonal (a larger one covers the whole arena anyway)."""
    diag = math.hypot(sc.arena_width_mm, sc.arena_height_mm)
    p = f"obstacles[{k}]."
    rows = [(p + "x_mm", ob.x_mm, 0.0, sc.arena_width_mm, "[]", "the centre lies in the arena"),
            (p + "y_mm", ob.y_mm, 0.0, sc.arena_height_mm, "[]", "the centre lies in the arena")]
    if isinstance(ob, CircleObstacle):
        rows.append((p + "radius_mm", ob.radius_mm, 0.0, diag, "(]", "at most the arena's diagonal"))
    else:
        rows += [(p + "width_mm", ob.width_mm, 0.0, diag, "(]", "at most the arena's diagonal"),
                 (p + "height_mm", ob.height_mm, 0.0, diag, "(]", "at most the arena's diagonal"),
                 (p + "angle_deg", ob.angle_deg, -360.0, 360.0, "[]", "degrees")]
    return rows


def _attr(sc: Scenario, name: str) -> Any:
    obj: Any = sc
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def validate(sc: Scenario, where: str = "scenario") -> None:
    """Refuse impossible values with one line naming the key, the value and the allowed range."""
    names = ", ".join(CONTROLLERS)
    _need(isinstance(sc.controller, str) and sc.controller in CONTROLLERS, where,
          f"'controller' must be one of {names}; got {sc.controller!r}")
    for key, attr, integer, lo, hi, ends, unit, what in _RANGES:
        check_range(where, key, _attr(sc, attr), _bound(lo, sc), _bound(hi, sc), integer, ends, unit, what)
    for name in ("frozen", "greedy"):
        value = getattr(sc, name)
        _need(type(value) is bool, where, f"'learning.{name}' must be true or false, got {value!r}")
        # As the commands refuse --frozen and --greedy: a hard-coded controller would ignore it silently.
        _need(not value or sc.controller not in CONTROLLERS or hasattr(CONTROLLERS[sc.controller], "RL_ACTIONS"),
              where, f"'learning.{name} = true' is for the learning controllers; {sc.controller} does not learn: "
              f"drop it or pick a learning controller")
    f = sc.field
    _need(f.kind in ("",) + FIELD_KINDS, where, f"'field.kind' must be one of {', '.join(FIELD_KINDS)}; got {f.kind!r}")
    _need(f.sampling in ("",) + SAMPLINGS, where,
          f"'field.sampling' must be one of {', '.join(SAMPLINGS)}; got {f.sampling!r}")
    if sc.field_kind == "image":
        _need(bool(f.image), where, "'field.image' is needed when field.kind = \"image\"")
        _need(sc.image_path.is_file(), where, f"'field.image': {str(sc.image_path)!r} does not exist")
    for k, ob in enumerate(sc.obstacles):
        for key, value, lo, hi, ends, what in _obstacle_ranges(sc, k, ob):
            check_range(where, key, value, lo, hi, ends=ends, unit=" mm" if key.endswith("_mm") else "", what=what)
    for name, value in sc.params:
        lo, hi = Params.TUNABLE[name]
        _need(type(value) is int and lo <= value <= hi, where, f"'params.{name}' must be {lo}..{hi}, got {value!r}")
    _check_qtable(sc, where)
    # Robots that cannot fit: random placement needs room; refuse beyond half the free area.
    side = 2.0 * sc.robot_radius_mm
    free = sc.arena_width_mm * sc.arena_height_mm - sum(_obstacle_area(o) for o in sc.obstacles)
    need = sc.robots * (side + 1.0) ** 2
    _need(need <= 0.5 * free, where,
          f"'robots': {sc.robots} robots of radius {sc.robot_radius_mm} mm do not fit in a "
          f"{sc.arena_width_mm:g} x {sc.arena_height_mm:g} mm arena (at most {max(0, int(0.5 * free / (side + 1.0) ** 2))} "
          "can be placed at random); use fewer robots or a larger arena")


def _check_qtable(sc: Scenario, where: str) -> None:
    """`learning.qtable` names a readable table for a learning controller; `learning.qtable_sha256`,
    when given, is the SHA-256 of exactly that file (a rerun boots from the same bytes)."""
    if not sc.qtable:
        _need(not sc.qtable_sha256, where, "'learning.qtable_sha256' needs 'learning.qtable'")
        return
    _need(hasattr(CONTROLLERS[sc.controller], "RL_ACTIONS"), where,
          f"'learning.qtable' needs a learning controller, not {sc.controller!r}")
    try:
        data = read_qt_bytes(sc.qtable_path)
    except QTableError as exc:
        raise ScenarioError(f"{where}: 'learning.qtable': {exc}") from exc
    if sc.qtable_sha256:
        got = sha256_hex(data)
        _need(got == sc.qtable_sha256.lower(), where,
              f"'learning.qtable': {str(sc.qtable_path)!r} has SHA-256 {got[:16]}..., not the "
              f"{sc.qtable_sha256[:16]}... 'learning.qtable_sha256' records; restore that table or remove the hash")


def _obstacle_area(ob: Obstacle) -> float:
    if isinstance(ob, CircleObstacle):
        return math.pi * ob.radius_mm**2
    return ob.width_mm * ob.height_mm


# -- writing ---------------------------------------------------------------------------


def dump_toml(data: dict[str, Any]) -> str:
    """TOML text of scenario-shaped data, written by tomli-w (every string escaped as TOML
    requires, floats as repr, inf and nan by name).

    The keys are put in the order scenario files have always had: scalars, then tables, then
    arrays of tables, and an empty array is left out (the loader's default is none), so the same
    scenario keeps the same text and the same SHA-256 as before."""
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    arrays = {k: v for k, v in data.items() if isinstance(v, list)}
    scalars = {k: v for k, v in data.items() if k not in tables and k not in arrays}
    return tomli_w.dumps({**scalars, **tables, **{k: v for k, v in arrays.items() if v}})

