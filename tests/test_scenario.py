"""Scenarios: the paper's defaults, reading every section of a TOML file, the round trip through
`to_toml()`, and one clear line naming the key for every refusal.

Above 400 lines: one refusal test per kind of key, as many as the scenario has sections.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from firmware import CONTROLLERS
from firmware.params import Params
from hal.errors import InitError, LcnError
from simhost.scenario import Scenario, ScenarioError, load_scenario
from simhost.world import BoxObstacle, CircleObstacle

FULL = """\
seed = 7
ticks = 1234
robots = 12
controller = "lrsf-hardcoded"
coverage_radius_mm = 60
robot_radius_mm = 12.5

[arena]
width_mm = 1200
height_mm = 800.5

[speeds]
forward_mm_per_tick = 1.5
max_turn_rad_per_tick = 0.25
limit_mm_per_tick = 2.5

[field]
kind = "cone"
resolution = 32
sampling = "nearest"

[[obstacles]]
kind = "circle"
x_mm = 300
y_mm = 400
radius_mm = 40

[[obstacles]]
kind = "box"
x_mm = 900.0
y_mm = 200.0
width_mm = 100
height_mm = 50
angle_deg = 30

[params]
wait_ticks = 300
v_unit_mm_s = 20
"""


def write(tmp_path: Path, text: str, name: str = "scenario.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


def refusal(tmp_path: Path, text: str) -> str:
    """Load `text` as a scenario, expect ScenarioError, return its message (checked one line)."""
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, text))
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.strip(), "empty message"
    return msg


# -- defaults --------------------------------------------------------------------------------


def test_defaults_are_the_papers_setup():
    sc = load_scenario(None)
    assert sc == Scenario()
    assert sc.robots == 8
    assert (sc.arena_width_mm, sc.arena_height_mm) == (900.0, 900.0)
    assert sc.controller == "hrsf-hardcoded"
    assert sc.ticks == 10_000
    assert sc.seed == 0
    assert sc.coverage_radius_mm == 75 and type(sc.coverage_radius_mm) is int
    assert sc.obstacles == ()
    assert sc.field_kind == "cone"
    assert sc.field_sampling == "bilinear"
    d = sc.to_dict()
    assert d["field"]["kind"] == "cone"
    # tracker only when set (so that older scenarios keep their text and SHA-256)
    assert d["params"] == {name: getattr(Params(), name) for name in Params.TUNABLE if name != "tracker"}


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_field_kind_follows_the_controller(name):
    sc = load_scenario(None).with_overrides(controller=name)
    want = {"hrsf": "cone", "lrsf": "quadrants"}[name.split("-")[0]]
    assert sc.field_kind == want
    assert sc.to_dict()["field"]["kind"] == want
    # quadrant boundaries stay sharp by default
    assert sc.field_sampling == ("nearest" if want == "quadrants" else "bilinear")


def test_both_paper_controllers_are_registered():
    assert {"hrsf-hardcoded", "lrsf-hardcoded"} <= set(CONTROLLERS)


# -- a full file -----------------------------------------------------------------------------


def test_full_file_loads_every_section(tmp_path):
    sc = load_scenario(write(tmp_path, FULL))
    assert sc.seed == 7
    assert sc.ticks == 1234
    assert sc.robots == 12
    assert sc.controller == "lrsf-hardcoded"
    assert sc.coverage_radius_mm == 60 and type(sc.coverage_radius_mm) is int
    assert sc.robot_radius_mm == 12.5
    assert sc.arena_width_mm == 1200.0 and isinstance(sc.arena_width_mm, float)
    assert sc.arena_height_mm == 800.5
    assert sc.forward_mm_per_tick == 1.5
    assert sc.max_turn_rad_per_tick == 0.25
    assert sc.limit_mm_per_tick == 2.5
    # an explicit field overrides the controller's own (LRSF would be quadrants)
    assert sc.field_kind == "cone"
    assert sc.field.resolution == 32
    assert sc.field_sampling == "nearest"
    assert sc.obstacles == (
        CircleObstacle(300.0, 400.0, 40.0),
        BoxObstacle(900.0, 200.0, 100.0, 50.0, 30.0),
    )
    assert dict(sc.params) == {"wait_ticks": 300, "v_unit_mm_s": 20}
    # the params reach the firmware, with the scenario's geometry and speeds
    p = sc.firmware_params(tau_floor=5)
    assert p.wait_ticks == 300 and p.v_unit_mm_s == 20
    assert p.tr == 12 and p.r_c_mm == 60
    assert p.arena_w_mm == 1200 and p.arena_h_mm == 800  # round(800.5) is banker's 800
    assert p.v_max_mm_s == 45  # 1.5 mm/tick x 30 Hz
    assert p.leave_ticks == Params().leave_ticks  # untouched default
    assert sc.v_limit_mm_s == 75


def test_box_angle_is_optional(tmp_path):
    sc = load_scenario(write(tmp_path, """\
        [[obstacles]]
        kind = "box"
        x_mm = 100
        y_mm = 100
        width_mm = 20
        height_mm = 30
        """))
    assert sc.obstacles == (BoxObstacle(100.0, 100.0, 20.0, 30.0, 0.0),)


def test_whole_float_coverage_radius_is_an_int(tmp_path):
    sc = load_scenario(write(tmp_path, "coverage_radius_mm = 80.0\n"))
    assert sc.coverage_radius_mm == 80 and type(sc.coverage_radius_mm) is int


def test_empty_file_is_the_default(tmp_path):
    sc = load_scenario(write(tmp_path, ""))
    assert sc.to_dict() == Scenario().to_dict()


# -- round trip ------------------------------------------------------------------------------


def roundtrip(sc: Scenario, tmp_path: Path) -> Scenario:
    p = tmp_path / "resolved.toml"
    p.write_text(sc.to_toml(), encoding="utf-8")
    return load_scenario(p)


def test_round_trip_default(tmp_path):
    sc = Scenario()
    back = roundtrip(sc, tmp_path)
    assert back.to_dict() == sc.to_dict()
    # a second trip is a fixed point, byte for byte
    assert roundtrip(back, tmp_path).to_toml() == back.to_toml()


def test_strings_with_any_character_round_trip(tmp_path):
    # A field image in a folder whose name holds a tab, a newline, a control character, quotes,
    # a backslash and non-ASCII letters: written as valid TOML, read back as the same path.
    import tomllib

    from simhost.scenario import dump_toml

    odd = 'a\tb\nc\x01 "q" \\ é'
    assert tomllib.loads(dump_toml({"name": odd, "field": {"image": odd}})) == {"name": odd, "field": {"image": odd}}
    folder = tmp_path / "fl\toor \"x\" é"
    folder.mkdir()
    Image.new("L", (4, 4), 128).save(folder / "f.png")
    sc = load_scenario(write(tmp_path, f'[field]\nkind = "image"\nimage = {json.dumps(str(folder / "f.png"))}\n'))
    assert roundtrip(sc, tmp_path).image_path == sc.image_path


def test_round_trip_customised(tmp_path):
    sc = load_scenario(write(tmp_path, FULL))
    back = roundtrip(sc, tmp_path)
    assert back.to_dict() == sc.to_dict()
    assert back.obstacles == sc.obstacles
    assert len(back.to_dict()["obstacles"]) == 2
    assert back.to_dict()["params"]["wait_ticks"] == 300
    assert back.field_kind == "cone" and back.field.resolution == 32


def test_round_trip_uniform_field_and_overrides(tmp_path):
    sc = load_scenario(write(tmp_path, """\
        [field]
        kind = "uniform"
        value = 0.25
        """)).with_overrides(robots=20, seed=99, coverage_radius_mm=50, controller="lrsf-hardcoded")
    back = roundtrip(sc, tmp_path)
    assert back.to_dict() == sc.to_dict()
    assert back.field_kind == "uniform" and back.field.value == 0.25
    assert (back.robots, back.seed, back.coverage_radius_mm, back.controller) == (20, 99, 50, "lrsf-hardcoded")


def test_radio_round_trips_and_is_written_only_when_set(tmp_path):
    assert "[radio]" not in Scenario().to_toml()  # a scenario without one keeps its text and SHA-256
    sc = load_scenario(write(tmp_path, "[radio]\nloss = 0.1\nlatency_ticks = 2\n"))
    assert (sc.radio_loss, sc.radio_latency_ticks) == (0.1, 2)
    back = roundtrip(sc, tmp_path)
    assert (back.radio_loss, back.radio_latency_ticks) == (0.1, 2)
    assert "[radio]" in back.to_toml()


# -- refusals --------------------------------------------------------------------------------


def test_unknown_top_level_key_lists_allowed(tmp_path):
    msg = refusal(tmp_path, "robotz = 8\n")
    assert "'robotz'" in msg
    for key in ("seed", "ticks", "robots", "controller", "coverage_radius_mm", "arena", "obstacles", "params"):
        assert key in msg


@pytest.mark.parametrize(
    "text, key",
    [
        ("[arena]\nwidth = 900\n", "arena.width"),
        ("[speeds]\nforward = 2.0\n", "speeds.forward"),
        ("[field]\ncolour = 1\n", "field.colour"),
        ("[params]\nwait = 10\n", "params.wait"),
        ("[[obstacles]]\nkind = \"circle\"\nx_mm = 1\ny_mm = 1\nradius_mm = 5\nr = 5\n", "obstacles[0].r"),
        ("[[obstacles]]\nkind = \"box\"\nx_mm = 1\ny_mm = 1\nwidth_mm = 5\nheight_mm = 5\nradius_mm = 5\n",
         "obstacles[0].radius_mm"),
        ("[radio]\nlatency = 1\n", "radio.latency"),
    ],
)
def test_unknown_key_in_a_table(tmp_path, text, key):
    msg = refusal(tmp_path, text)
    assert f"'{key}'" in msg
    assert "unknown" in msg


def test_unknown_param_lists_the_tunables(tmp_path):
    msg = refusal(tmp_path, "[params]\nwait = 10\n")
    for name in Params.TUNABLE:
        assert name in msg


@pytest.mark.parametrize(
    "text, key",
    [
        ('robots = "8"\n', "robots"),
        ("robots = 8.5\n", "robots"),
        ("robots = true\n", "robots"),
        ('coverage_radius_mm = "x"\n', "coverage_radius_mm"),
        ("arena = 5\n", "arena"),
        ('[arena]\nwidth_mm = "wide"\n', "arena.width_mm"),
        ("[params]\nwait_ticks = 1.5\n", "params.wait_ticks"),
        ("[params]\nwait_ticks = false\n", "params.wait_ticks"),
        ("obstacles = 5\n", "obstacles"),
        ('controller = 3\n', "controller"),
        ('[radio]\nloss = "some"\n', "radio.loss"),
        ("[radio]\nlatency_ticks = 1.5\n", "radio.latency_ticks"),
    ],
)
def test_wrong_type(tmp_path, text, key):
    msg = refusal(tmp_path, text)
    assert f"'{key}'" in msg
    assert "must be" in msg


@pytest.mark.parametrize(
    "text, key",
    [
        ("coverage_radius_mm = 75.5\n", "coverage_radius_mm"),
        ("coverage_radius_mm = -5\n", "coverage_radius_mm"),
        ("coverage_radius_mm = 0\n", "coverage_radius_mm"),
        ("robot_radius_mm = 0\n", "robot_radius_mm"),
        ("robot_radius_mm = -1.5\n", "robot_radius_mm"),
        ("robots = 0\n", "robots"),
        ("robots = -3\n", "robots"),
        ("ticks = 0\n", "ticks"),
        ("seed = -1\n", "seed"),
        ("[arena]\nwidth_mm = -900\n", "arena.width_mm"),
        ("[speeds]\nforward_mm_per_tick = 0\n", "speeds.forward_mm_per_tick"),
        ("[speeds]\nforward_mm_per_tick = 5.0\n", "speeds.limit_mm_per_tick"),
        ("[field]\nvalue = 1.5\nkind = \"uniform\"\n", "field.value"),
        ("[field]\nresolution = 0\n", "field.resolution"),
        ("[field]\nsampling = \"cubic\"\n", "field.sampling"),
        ("[[obstacles]]\nkind = \"circle\"\nx_mm = 100\ny_mm = 100\nradius_mm = -4\n", "obstacles[0].radius_mm"),
        ("[[obstacles]]\nkind = \"box\"\nx_mm = 100\ny_mm = 100\nwidth_mm = 0\nheight_mm = 4\n",
         "obstacles[0].width_mm"),
        ("[[obstacles]]\nkind = \"circle\"\nx_mm = 100\ny_mm = 100\n", "obstacles[0].radius_mm"),
        # non-finite numbers (TOML has nan and inf) are refused, not crashed on
        ("coverage_radius_mm = nan\n", "coverage_radius_mm"),
        ("coverage_radius_mm = inf\n", "coverage_radius_mm"),
        ("robot_radius_mm = nan\n", "robot_radius_mm"),
        ("[arena]\nwidth_mm = inf\n", "arena.width_mm"),
        ("[field]\nvalue = nan\nkind = \"uniform\"\n", "field.value"),
        ("[[obstacles]]\nkind = \"circle\"\nx_mm = nan\ny_mm = 100\nradius_mm = 4\n", "obstacles[0].x_mm"),
        ("[[obstacles]]\nkind = \"box\"\nx_mm = 100\ny_mm = 100\nwidth_mm = 4\nheight_mm = 4\nangle_deg = nan\n",
         "obstacles[0].angle_deg"),
        ("[radio]\nloss = 1.5\n", "radio.loss"),
        ("[radio]\nloss = -0.1\n", "radio.loss"),
        ("[radio]\nloss = nan\n", "radio.loss"),
        ("[radio]\nlatency_ticks = -1\n", "radio.latency_ticks"),
        ("[radio]\nlatency_ticks = 3001\n", "radio.latency_ticks"),
    ],
)
def test_impossible_value(tmp_path, text, key):
    msg = refusal(tmp_path, text)
    assert f"'{key}'" in msg


def test_robots_that_cannot_fit(tmp_path):
    msg = refusal(tmp_path, "robots = 5000\n[arena]\nwidth_mm = 100\nheight_mm = 100\n")
    assert "'robots'" in msg
    assert "5000" in msg
    # the same count fits a large arena
    assert load_scenario(write(tmp_path, "robots = 5000\n[arena]\nwidth_mm = 8000\nheight_mm = 8000\n")).robots == 5000


def test_unknown_controller_lists_the_valid_names(tmp_path):
    msg = refusal(tmp_path, 'controller = "hrsf-magic"\n')
    assert "'controller'" in msg
    assert "hrsf-magic" in msg
    for name in CONTROLLERS:
        assert name in msg


def test_unknown_field_kind(tmp_path):
    msg = refusal(tmp_path, '[field]\nkind = "stripes"\n')
    assert "'field.kind'" in msg
    assert "stripes" in msg
    for kind in ("cone", "quadrants", "image", "uniform"):
        assert kind in msg


def test_image_field_missing_file(tmp_path):
    msg = refusal(tmp_path, '[field]\nkind = "image"\nimage = "nope.png"\n')
    assert "'field.image'" in msg
    assert "nope.png" in msg


def test_image_field_without_image(tmp_path):
    msg = refusal(tmp_path, '[field]\nkind = "image"\n')
    assert "'field.image'" in msg


def test_image_that_is_not_an_image_fails_at_build(tmp_path):
    from simhost.field import FieldImageError
    from simhost.sim import Simulation

    (tmp_path / "floor.png").write_text("this is not a PNG\n", encoding="utf-8")
    sc = load_scenario(write(tmp_path, '[field]\nkind = "image"\nimage = "floor.png"\n'))  # the file exists
    with pytest.raises(FieldImageError) as info:
        Simulation(sc)
    assert isinstance(info.value, InitError) and isinstance(info.value, LcnError)
    msg = str(info.value)
    assert "\n" not in msg
    assert "floor.png" in msg
    assert "not a readable image" in msg


def test_obstacle_outside_the_arena(tmp_path):
    msg = refusal(tmp_path, '[[obstacles]]\nkind = "circle"\nx_mm = 1000\ny_mm = 100\nradius_mm = 10\n')
    assert "'obstacles[0].x_mm'" in msg
    assert "[0, 900] mm (the centre lies in the arena), got 1000" in msg


def test_second_obstacle_is_named_by_index(tmp_path):
    msg = refusal(tmp_path, """\
        [[obstacles]]
        kind = "circle"
        x_mm = 100
        y_mm = 100
        radius_mm = 10
        [[obstacles]]
        kind = "box"
        x_mm = 100
        y_mm = -5
        width_mm = 10
        height_mm = 10
        """)
    assert "'obstacles[1].y_mm'" in msg


@pytest.mark.parametrize("kind_line", ['kind = "triangle"', ""])
def test_obstacle_of_unknown_kind(tmp_path, kind_line):
    msg = refusal(tmp_path, f"[[obstacles]]\n{kind_line}\nx_mm = 100\ny_mm = 100\nradius_mm = 10\n")
    assert "'obstacles[0].kind'" in msg
    assert "circle" in msg and "box" in msg


@pytest.mark.parametrize("name", sorted(Params.TUNABLE))
def test_params_out_of_range(tmp_path, name):
    lo, hi = Params.TUNABLE[name]
    msg = refusal(tmp_path, f"[params]\n{name} = {hi + 1}\n")
    assert f"'params.{name}'" in msg
    assert f"{lo}..{hi}" in msg
    msg = refusal(tmp_path, f"[params]\n{name} = {lo - 1}\n")
    assert f"'params.{name}'" in msg
    # the bounds themselves are accepted
    assert dict(load_scenario(write(tmp_path, f"[params]\n{name} = {hi}\n")).params) == {name: hi}


def test_invalid_toml(tmp_path):
    msg = refusal(tmp_path, "robots = = 8\n[arena\n")
    assert "not valid TOML" in msg
    assert "scenario.toml" in msg


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path / "absent.toml")
    msg = str(info.value)
    assert "\n" not in msg
    assert "absent.toml" in msg and "does not exist" in msg


def test_scenario_error_is_an_init_error():
    assert issubclass(ScenarioError, InitError) and issubclass(ScenarioError, LcnError)


# -- command-line overrides ------------------------------------------------------------------


def test_overrides_apply_and_ignore_none():
    sc = Scenario().with_overrides(robots=16, ticks=None, seed=4)
    assert (sc.robots, sc.ticks, sc.seed) == (16, 10_000, 4)


@pytest.mark.parametrize(
    "changes, key",
    [
        ({"robots": -1}, "robots"),
        ({"robots": 0}, "robots"),
        ({"ticks": 0}, "ticks"),
        ({"seed": -2}, "seed"),
        ({"coverage_radius_mm": 0}, "coverage_radius_mm"),
        ({"controller": "nope"}, "controller"),
        ({"robots": 100_000}, "robots"),  # cannot fit in 900 x 900
    ],
)
def test_overrides_are_validated(changes, key):
    with pytest.raises(ScenarioError) as info:
        Scenario().with_overrides(**changes)
    msg = str(info.value)
    assert "\n" not in msg
    assert f"'{key}'" in msg
    assert "command line" in msg


# -- image fields ----------------------------------------------------------------------------


def test_image_field_relative_to_the_scenario_folder(tmp_path, monkeypatch):
    from PIL import Image

    from simhost.sim import build_field

    folder = tmp_path / "scen"
    (folder / "img").mkdir(parents=True)
    grey = np.zeros((20, 40), dtype=np.uint8)
    grey[:, 20:] = 255  # left half black, right half white
    Image.fromarray(grey, mode="L").save(folder / "img" / "floor.png")
    path = write(folder, '[field]\nkind = "image"\nimage = "img/floor.png"\nsampling = "nearest"\n')
    # from another working folder, where a cwd-relative path would not exist
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    sc = load_scenario(path)
    assert sc.field_kind == "image"
    assert sc.image_path.resolve() == (folder / "img" / "floor.png").resolve()
    assert sc.to_dict()["field"]["image"] == str((folder / "img" / "floor.png").resolve())
    f = build_field(sc)
    assert f.grid.shape == (20, 40)
    r = f.reading(np.array([100.0, 800.0]), np.array([450.0, 450.0]))
    assert r.tolist() == [0, 1023]
    # the resolved scenario names the image absolutely, so it loads from any folder
    back = roundtrip(sc, tmp_path / "elsewhere")
    assert back.to_dict() == sc.to_dict()


@pytest.mark.parametrize("key", ["frozen", "greedy"])
def test_learning_switches_are_refused_for_a_controller_that_does_not_learn(tmp_path, key):
    """As --frozen and --greedy are: a hard-coded controller would ignore them without a word."""
    msg = refusal(tmp_path, f'controller = "hrsf-hardcoded"\n[learning]\n{key} = true\n')
    assert f"'learning.{key} = true' is for the learning controllers" in msg and "hrsf-hardcoded does not learn" in msg
    assert getattr(load_scenario(write(tmp_path, f'controller = "hrsf-rl"\n[learning]\n{key} = true\n')), key)
    assert not getattr(load_scenario(write(tmp_path, f'controller = "lrsf-hardcoded"\n[learning]\n{key} = false\n')), key)
