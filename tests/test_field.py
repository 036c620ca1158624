"""Scalar fields: the cone, the quadrants, images, sampling and the wall-band floor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from simhost.field import Field, FieldImageError


def test_cone_is_one_at_the_centre_and_falls_linearly_to_the_corners():
    f = Field.cone(900, 900, resolution=900)  # 1 mm cells: cell centres are near every point
    d_max = math.hypot(450, 450)
    assert f.value(np.array([450.0]), np.array([450.0]))[0] == pytest.approx(1.0, abs=2e-3)
    for x, y in ((450, 100), (100, 100), (800, 450), (0.5, 0.5)):
        want = 1.0 - math.hypot(x - 450, y - 450) / d_max
        assert f.value(np.array([x]), np.array([y]))[0] == pytest.approx(want, abs=2e-3)


def test_cone_default_grid_is_64_by_64_and_any_resolution_works():
    assert Field.cone(900, 900).grid.shape == (64, 64)
    assert Field.cone(900, 600, resolution=17).grid.shape == (17, 17)


def test_readings_are_10_bit_integers():
    f = Field.cone(900, 900)
    r = f.reading(np.array([450.0, 0.0, 900.0]), np.array([450.0, 0.0, 900.0]))
    assert r.dtype == np.int64
    assert r[0] > 1000 and 0 <= r[1] <= 20 and 0 <= r[2] <= 20


def test_quadrant_readings_identify_the_quadrant():
    f = Field.quadrants(900, 900)
    points = {1: (100, 100), 2: (800, 100), 3: (800, 800), 4: (100, 800)}
    for q, (x, y) in points.items():
        a = int(f.reading(np.array([x]), np.array([y]))[0])
        assert a * 4 // 1024 + 1 == q
    # Nearest sampling keeps the boundary sharp: one mm either side of x = 450.
    left = f.reading(np.array([449.0]), np.array([100.0]))[0]
    right = f.reading(np.array([451.0]), np.array([100.0]))[0]
    assert left * 4 // 1024 + 1 == 1 and right * 4 // 1024 + 1 == 2


def test_bilinear_interpolates_between_cell_centres_and_nearest_does_not():
    grid = np.array([[0.0, 1.0]])
    smooth = Field(grid, 200, 100, "bilinear")
    sharp = Field(grid, 200, 100, "nearest")
    x = np.array([50.0, 100.0, 125.0, 150.0])
    y = np.full(4, 50.0)
    assert smooth.value(x, y) == pytest.approx([0.0, 0.5, 0.75, 1.0])
    assert sharp.value(x, y) == pytest.approx([0.0, 1.0, 1.0, 1.0])


def test_image_field_maps_black_to_0_white_to_1_with_row_0_at_the_top(tmp_path):
    img = np.zeros((2, 2), dtype=np.uint8)
    img[0, 1] = 255  # top right white
    img[1, 0] = 128
    p = tmp_path / "floor.png"
    Image.fromarray(img, mode="L").save(p)
    f = Field.image(p, 900, 900, sampling="nearest")
    assert f.reading(np.array([800.0]), np.array([100.0]))[0] == 1023
    assert f.reading(np.array([100.0]), np.array([100.0]))[0] == 0
    assert f.reading(np.array([100.0]), np.array([800.0]))[0] == round(128 / 255 * 1023)


def test_image_field_refuses_missing_and_unreadable_files(tmp_path):
    with pytest.raises(FieldImageError, match="does not exist"):
        Field.image(tmp_path / "nope.png", 900, 900)
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png at all")
    with pytest.raises(FieldImageError, match="not a readable image"):
        Field.image(bad, 900, 900)


def test_wall_band_max_of_the_cone_is_the_contour_r_c_from_the_walls():
    f = Field.cone(900, 900, resolution=256)
    want = round((1.0 - 375.0 / math.hypot(450, 450)) * 1023)
    assert abs(f.wall_band_max(75.0) - want) <= 3
    assert f.wall_band_max(75.0) > f.wall_band_max(20.0)  # a wider margin is a higher contour


@pytest.mark.parametrize("shape,sampling", [((64, 64), "bilinear"), ((37, 53), "bilinear"), ((37, 53), "nearest"),
                                            ((2, 2), "nearest"), ((1, 7), "bilinear"), ((7, 1), "bilinear"),
                                            ((1, 1), "bilinear")])
def test_plain_python_readings_are_numpys_bit_for_bit(shape, sampling):
    rng = np.random.default_rng(sum(shape))
    f = Field(rng.random(shape), 900, 600, sampling)
    x = rng.uniform(-50, 950, 3000)
    y = rng.uniform(-50, 650, 3000)
    x[:200] = np.round(x[:200])  # on and around cell edges and centres
    y[:200] = np.round(y[:200])
    want = f.reading(x, y).tolist()
    assert f.readings(x.tolist(), y.tolist()) == want
    # Around centres: the points x + d cos, y + d sin, as the floor sensors make them.
    c, s = np.cos(x), np.sin(x)
    cx, cy = x - 20.0 * c, y - 20.0 * s
    around = f.readings_around(cx.tolist(), cy.tolist(), c.tolist(), s.tolist(), 20.0)
    assert around == f.reading(cx + 20.0 * c, cy + 20.0 * s).tolist()


def test_wall_band_max_samples_only_the_band_and_finds_the_same_maximum():
    """The maximum over the wall band, from its four strips, equals the one over the whole grid
    restricted to the band (the brute force, kept here as the reference)."""
    rng = np.random.default_rng(4)

    def brute(f, margin, step=2.0):
        gx, gy = np.meshgrid(np.arange(0.0, f.width_mm + step / 2, step), np.arange(0.0, f.height_mm + step / 2, step))
        band = np.minimum.reduce([gx, f.width_mm - gx, gy, f.height_mm - gy]) <= margin
        return int(f.reading(gx[band], gy[band]).max()) if band.any() else 0

    for f in (Field.cone(900, 900), Field(rng.random((20, 30)), 333.3, 1200.0), Field.quadrants(900, 600)):
        for margin in (0.0, 1.0, 75.0, 200.0, 5000.0):
            assert f.wall_band_max(margin) == brute(f, margin)


def test_wall_band_max_is_remembered_only_for_the_same_grid_arena_sampling_and_margin():
    """Each trial builds its own Field of the same grid: the second asks the cache, and any
    change the answer depends on (one cell of the grid, the arena, the sampling, the margin)
    is sampled anew, the same integer as a field that was never cached."""
    import simhost.field as field_mod

    rng = np.random.default_rng(7)
    grid = rng.random((16, 16)) * 0.5
    first = Field(grid, 900, 900).wall_band_max(75.0)
    assert Field(grid.copy(), 900, 900).wall_band_max(75.0) == first
    hot = grid.copy()
    hot[0, 8] = 1.0  # a cell on the top wall: the band's maximum rises
    variants = [(Field(hot, 900, 900), 75.0), (Field(grid, 600, 900), 75.0), (Field(grid, 900, 900, "nearest"), 75.0),
                (Field(grid, 900, 900), 20.0)]
    got = [f.wall_band_max(m) for f, m in variants]
    assert got[0] > first
    field_mod._BAND_MAX.clear()  # every answer again, sampled
    assert [f.wall_band_max(m) for f, m in variants] == got
    assert Field(grid, 900, 900).wall_band_max(75.0) == first
