"""Scenarios: what one simulated trial is, read from TOML, checked, with the paper's defaults.

A scenario file holds any subset of these keys (everything else is refused):

    seed = 0                      # trial seed: placement and every robot's rand()
    ticks = 10000                 # control ticks to run (TICK_HZ = 30 per second)
    robots = 8                    # TR
    controller = "hrsf-hardcoded" # a name in firmware.CONTROLLERS
    coverage_radius_mm = 75       # r_c, whole mm (the firmware sees integer mm)
    robot_radius_mm = 10          # the robots' bodies

    [arena]
    width_mm = 900
    height_mm = 900

    [speeds]
    forward_mm_per_tick = 2.0     # V_MAX of Eq. 3 (and LRSF cruising)
    max_turn_rad_per_tick = 0.3   # the maximum turn rate
    limit_mm_per_tick = 3.0       # the motors' top speed: drive() saturates here

    [field]                       # default: the controller's own (cone for HRSF, quadrants for LRSF)
    kind = "cone"                 # cone | quadrants | image | uniform
    resolution = 64               # cone: grid cells per side
    image = "floor.png"           # image: grey-scale PNG, relative to the scenario file
    value = 0.5                   # uniform: the value everywhere, 0..1
    sampling = "bilinear"         # bilinear | nearest (default nearest for quadrants)

    [[obstacles]]                 # any number, static
    kind = "circle"               # circle: x_mm, y_mm, radius_mm
    x_mm = 450
    y_mm = 450
    radius_mm = 40
    [[obstacles]]
    kind = "box"                  # box: x_mm, y_mm (centre), width_mm, height_mm, angle_deg
    ...

    [params]                      # controller parameters, integers (firmware.params.Params.TUNABLE)
    wait_ticks = 600

    [learning]                    # the RL controllers
    learning_rate = 0.1           # alpha, 0 < alpha <= 1 (firmware: numerator/256)
    discount = 0.9                # gamma, 0 <= gamma < 1 (firmware: numerator/256)
    epsilon = 0.1                 # exploration, 0..1 (firmware: numerator/65536)
    decision_ticks = 60           # a decision epoch at least this often
    save_ticks = 3000             # write the Q-table to the store this often (0 = never)
    frozen = false                # true: the table does not learn (it still explores: see greedy)
    greedy = false                # true: never explore, always a best action

A wrong key, a wrong type or an impossible value raises `ScenarioError` with one line that names
the key and what is allowed. `Scenario.to_toml()` writes the fully resolved scenario, which
`load_scenario` reads back to the same scenario.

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

from firmware import CONTROLLERS
from firmware.params import Params
from hal.contract import TICK_HZ
from hal.errors import InitError
from simhost.world import BoxObstacle, CircleObstacle, Obstacle

MAX_ROBOTS = 100_000
#: Arena sides and r_c are bounded so that firmware integers stay small (pose fits int16, squared
#: distances and d << 15 stay under 2**30).
MAX_ARENA_MM = 16_000
MAX_COVERAGE_MM = 8_000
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

    def to_dict(self) -> dict[str, Any]:
        """The fully resolved scenario as TOML-ready data (defaults made explicit)."""
        fd: dict[str, Any] = {"kind": self.field_kind, "sampling": self.field_sampling}
        if self.field_kind == "cone":
            fd["resolution"] = self.field.resolution
        elif self.field_kind == "image":
            fd["image"] = str(self.image_path.resolve())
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
        params = {name: getattr(defaults, name) for name in Params.TUNABLE}
        params.update(dict(self.params))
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
            "params": params,
            "learning": {
                "learning_rate": self.learning_rate,
                "discount": self.discount,
                "epsilon": self.epsilon,
                "decision_ticks": self.decision_ticks,
                "save_ticks": self.save_ticks,
                "frozen": self.frozen,
                "greedy": self.greedy,
            },
        }

    def to_toml(self) -> str:
        return dump_toml(self.to_dict())


# -- reading ---------------------------------------------------------------------------

_TOP = {
    "seed": int, "ticks": int, "robots": int, "controller": str,
    "coverage_radius_mm": float, "robot_radius_mm": float,
    "arena": dict, "speeds": dict, "field": dict, "obstacles": list, "params": dict, "learning": dict,
}
_ARENA = {"width_mm": float, "height_mm": float}
_SPEEDS = {"forward_mm_per_tick": float, "max_turn_rad_per_tick": float, "limit_mm_per_tick": float}
_FIELD = {"kind": str, "resolution": int, "image": str, "value": float, "sampling": str}
_CIRCLE = {"kind": str, "x_mm": float, "y_mm": float, "radius_mm": float}
_BOX = {"kind": str, "x_mm": float, "y_mm": float, "width_mm": float, "height_mm": float, "angle_deg": float}
_LEARNING = {"learning_rate": float, "discount": float, "epsilon": float, "decision_ticks": int,
             "save_ticks": int, "frozen": bool, "greedy": bool}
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


def validate(sc: Scenario, where: str = "scenario") -> None:
    """Refuse impossible values with one line naming the key and the allowed range."""
    names = ", ".join(CONTROLLERS)
    _need(isinstance(sc.controller, str) and sc.controller in CONTROLLERS, where,
          f"'controller' must be one of {names}; got {sc.controller!r}")
    _need(type(sc.seed) is int and 0 <= sc.seed < 2**63, where, f"'seed' must be an integer 0..2**63-1, got {sc.seed!r}")
    _need(type(sc.ticks) is int and 1 <= sc.ticks <= 10**9, where, f"'ticks' must be an integer 1..10**9, got {sc.ticks!r}")
    _need(type(sc.robots) is int and 1 <= sc.robots <= MAX_ROBOTS, where,
          f"'robots' must be an integer 1..{MAX_ROBOTS}, got {sc.robots!r}")
    _need(0 < sc.arena_width_mm <= MAX_ARENA_MM and 0 < sc.arena_height_mm <= MAX_ARENA_MM, where,
          f"'arena.width_mm' and 'arena.height_mm' must be in (0, {MAX_ARENA_MM}] mm, "
          f"got {sc.arena_width_mm} x {sc.arena_height_mm}")
    _need(sc.robot_radius_mm > 0, where, f"'robot_radius_mm' must be > 0, got {sc.robot_radius_mm}")
    _need(type(sc.coverage_radius_mm) is int and 1 <= sc.coverage_radius_mm <= MAX_COVERAGE_MM, where,
          f"'coverage_radius_mm' must be a whole number of mm, 1..{MAX_COVERAGE_MM}, got {sc.coverage_radius_mm!r}")
    _need(sc.forward_mm_per_tick > 0, where, f"'speeds.forward_mm_per_tick' must be > 0, got {sc.forward_mm_per_tick}")
    _need(sc.max_turn_rad_per_tick > 0, where, f"'speeds.max_turn_rad_per_tick' must be > 0, got {sc.max_turn_rad_per_tick}")
    _need(sc.limit_mm_per_tick >= sc.forward_mm_per_tick, where,
          f"'speeds.limit_mm_per_tick' ({sc.limit_mm_per_tick}) must be >= 'speeds.forward_mm_per_tick' "
          f"({sc.forward_mm_per_tick})")
    _need(sc.limit_mm_per_tick * TICK_HZ <= 32767 and sc.max_turn_rad_per_tick * 1000 * TICK_HZ <= 32767, where,
          "speeds must fit drive()'s int16 (limit_mm_per_tick <= 1092, max_turn_rad_per_tick <= 1.09)")
    side = 2.0 * sc.robot_radius_mm
    _need(sc.arena_width_mm > side + 2 and sc.arena_height_mm > side + 2, where,
          f"the arena ({sc.arena_width_mm} x {sc.arena_height_mm} mm) is too small for one robot of radius "
          f"{sc.robot_radius_mm} mm")
    f = sc.field
    _need(f.kind in ("",) + FIELD_KINDS, where, f"'field.kind' must be one of {', '.join(FIELD_KINDS)}; got {f.kind!r}")
    _need(f.sampling in ("",) + SAMPLINGS, where,
          f"'field.sampling' must be one of {', '.join(SAMPLINGS)}; got {f.sampling!r}")
    _need(type(f.resolution) is int and 1 <= f.resolution <= 4096, where,
          f"'field.resolution' must be an integer 1..4096, got {f.resolution!r}")
    _need(0.0 <= f.value <= 1.0, where, f"'field.value' must be in 0..1, got {f.value}")
    if sc.field_kind == "image":
        _need(bool(f.image), where, "'field.image' is needed when field.kind = \"image\"")
        _need(sc.image_path.is_file(), where, f"'field.image': {str(sc.image_path)!r} does not exist")
    for k, ob in enumerate(sc.obstacles):
        if isinstance(ob, CircleObstacle):
            _need(ob.radius_mm > 0, where, f"'obstacles[{k}].radius_mm' must be > 0, got {ob.radius_mm}")
        else:
            _need(ob.width_mm > 0 and ob.height_mm > 0, where,
                  f"'obstacles[{k}].width_mm' and 'height_mm' must be > 0, got {ob.width_mm} x {ob.height_mm}")
            _need(math.isfinite(ob.angle_deg), where, f"'obstacles[{k}].angle_deg' must be finite, got {ob.angle_deg}")
        _need(0 <= ob.x_mm <= sc.arena_width_mm and 0 <= ob.y_mm <= sc.arena_height_mm, where,
              f"'obstacles[{k}]' centre ({ob.x_mm}, {ob.y_mm}) lies outside the "
              f"{sc.arena_width_mm} x {sc.arena_height_mm} mm arena")
    _need(0.0 < sc.learning_rate <= 1.0, where, f"'learning.learning_rate' must be in (0, 1], got {sc.learning_rate}")
    _need(0.0 <= sc.discount < 1.0, where, f"'learning.discount' must be in [0, 1), got {sc.discount}")
    _need(0.0 <= sc.epsilon <= 1.0, where, f"'learning.epsilon' must be in [0, 1], got {sc.epsilon}")
    _need(type(sc.decision_ticks) is int and 1 <= sc.decision_ticks <= 10**6, where,
          f"'learning.decision_ticks' must be an integer 1..1000000, got {sc.decision_ticks!r}")
    _need(type(sc.save_ticks) is int and 0 <= sc.save_ticks <= 10**9, where,
          f"'learning.save_ticks' must be an integer 0..10**9 (0 = never), got {sc.save_ticks!r}")
    _need(type(sc.frozen) is bool, where, f"'learning.frozen' must be true or false, got {sc.frozen!r}")
    _need(type(sc.greedy) is bool, where, f"'learning.greedy' must be true or false, got {sc.greedy!r}")
    for name, value in sc.params:
        lo, hi = Params.TUNABLE[name]
        _need(lo <= value <= hi, where, f"'params.{name}' must be {lo}..{hi}, got {value}")
    # Robots that cannot fit: random placement needs room; refuse beyond half the free area.
    free = sc.arena_width_mm * sc.arena_height_mm - sum(_obstacle_area(o) for o in sc.obstacles)
    need = sc.robots * (side + 1.0) ** 2
    _need(need <= 0.5 * free, where,
          f"'robots': {sc.robots} robots of radius {sc.robot_radius_mm} mm do not fit in a "
          f"{sc.arena_width_mm:g} x {sc.arena_height_mm:g} mm arena (at most {int(0.5 * free / (side + 1.0) ** 2)} "
          "can be placed at random); use fewer robots or a larger arena")


def _obstacle_area(ob: Obstacle) -> float:
    if isinstance(ob, CircleObstacle):
        return math.pi * ob.radius_mm**2
    return ob.width_mm * ob.height_mm


# -- writing ---------------------------------------------------------------------------


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_toml(data: dict[str, Any]) -> str:
    """Write the scenario's shape of TOML: scalars, then tables, then arrays of tables."""
    lines: list[str] = []
    tables: list[tuple[str, dict]] = []
    arrays: list[tuple[str, list]] = []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        elif isinstance(value, list):
            arrays.append((key, value))
        else:
            lines.append(f"{key} = {_toml_value(value)}")
    for key, table in tables:
        lines.append("")
        lines.append(f"[{key}]")
        for k, v in table.items():
            lines.append(f"{k} = {_toml_value(v)}")
    for key, items in arrays:
        for item in items:
            lines.append("")
            lines.append(f"[[{key}]]")
            for k, v in item.items():
                lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"

