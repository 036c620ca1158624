"""Tests of simhost.metrics against hand-computed cases and independent numeric integration.

The references never use the boundary-arc method under test: they are closed forms
(inclusion-exclusion, the Reuleaux triangle), a vertical-strip integration (exact union of
y-intervals per column, midpoint rule in x) or a plain pixel grid.

Above 400 lines: the hand-computed and integrated references sit beside the cases that use them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import simhost.metrics as m
from simhost.metrics import (
    GOOD_OVERLAP,
    METRIC_COLUMNS,
    cluster_union,
    frame_metrics,
    frame_metrics_from_pairs,
    frame_metrics_lists,
    largest_cluster_mask,
    lens_area,
    lens_fraction,
    time_to_one_cluster,
    time_to_stable_cluster,
    union_area_lists,
    union_area_per_disc,
)
from simhost.sensors import FrameBlock
from simhost.spatial import close_pairs, components

R = 10.0
DISC = math.pi * R * R


def _lens_by_hand(d: float, r: float) -> float:
    """The brief's formula, written out independently of lens_fraction."""
    if d >= 2 * r:
        return 0.0
    return 2 * r * r * math.acos(d / (2 * r)) - (d / 2) * math.sqrt(4 * r * r - d * d)


def _union(xy: np.ndarray, r: float = R) -> float:
    i, j, d = close_pairs(xy, 2 * r)
    return float(union_area_per_disc(xy, r, i, j, d).sum())


def _strip_union(xy: np.ndarray, r: float, nx: int) -> float:
    """Union area by vertical strips: per column the exact length of the union of the discs'
    y-intervals, integrated over x by the midpoint rule."""
    xy = np.asarray(xy, dtype=np.float64)
    x0 = xy[:, 0].min() - r
    h = (xy[:, 0].max() + r - x0) / nx
    ylo = xy[:, 1].min() - r
    span = xy[:, 1].max() + r - ylo
    first = np.clip(np.floor((xy[:, 0] - r - x0) / h).astype(np.int64), 0, nx - 1)
    count = np.clip(np.ceil((xy[:, 0] + r - x0) / h).astype(np.int64), 0, nx) - first
    disc = np.repeat(np.arange(xy.shape[0]), count)
    col = first[disc] + np.arange(disc.shape[0]) - np.repeat(np.cumsum(count) - count, count)
    dx = x0 + (col + 0.5) * h - xy[disc, 0]
    w2 = r * r - dx * dx
    inside = w2 > 0
    disc, col, half = disc[inside], col[inside], np.sqrt(w2[inside])
    # Columns stacked along one axis, 2 * span apart, so one running max serves every column.
    base = col * (2.0 * span) - ylo
    lo = xy[disc, 1] - half + base
    hi = xy[disc, 1] + half + base
    order = np.lexsort((lo, col))
    lo, hi = lo[order], hi[order]
    reach = np.maximum.accumulate(hi)
    prev = np.concatenate(([-np.inf], reach[:-1]))
    return float(np.maximum(hi - np.maximum(lo, prev), 0.0).sum() * h)


def _grid_union(xy: np.ndarray, r: float, n: int) -> float:
    """Union area on an n x n pixel grid: the covered share of pixel centres times the box."""
    x0, y0 = xy.min(axis=0) - r
    x1, y1 = xy.max(axis=0) + r
    xs = x0 + (np.arange(n) + 0.5) * (x1 - x0) / n
    ys = y0 + (np.arange(n) + 0.5) * (y1 - y0) / n
    gx, gy = np.meshgrid(xs, ys)
    hit = np.zeros(gx.shape, dtype=bool)
    for cx, cy in xy:
        hit |= (gx - cx) ** 2 + (gy - cy) ** 2 < r * r
    return float(hit.mean() * (x1 - x0) * (y1 - y0))


# --- lens fraction -------------------------------------------------------------------------


def test_lens_fraction_known_values() -> None:
    assert lens_fraction(0.0, R) == pytest.approx(1.0, abs=1e-15)
    # d = r: x = 1/2, acos = pi/3, x sqrt(1 - x^2) = sqrt(3)/4.
    assert lens_fraction(R, R) == pytest.approx(2 / 3 - math.sqrt(3) / (2 * math.pi), rel=1e-14)
    assert lens_fraction(2 * R, R) == 0.0
    assert lens_fraction(2.5 * R, R) == 0.0
    assert lens_fraction(100 * R, R) == 0.0


def test_lens_fraction_near_tangent() -> None:
    # x = 1 - delta: f ~ (8 sqrt(2) / (3 pi)) delta^(3/2) (1 + O(delta)).
    delta = 1e-4
    d = 2 * R * (1 - delta)
    f = float(lens_fraction(d, R))
    assert f > 0.0
    assert f == pytest.approx(8 * math.sqrt(2) / (3 * math.pi) * delta**1.5, rel=1e-3)


def test_lens_fraction_two_percent_boundary() -> None:
    # The architecture's "good" rule: f <= 2% iff d >= 1.869 r (to the digits it gives).
    assert float(lens_fraction(1.869 * R, R)) == pytest.approx(0.02, abs=2e-4)
    assert float(lens_fraction(1.869 * R, R)) <= GOOD_OVERLAP
    assert float(lens_fraction(1.868 * R, R)) > GOOD_OVERLAP


def test_lens_fraction_vectorized_matches_formula() -> None:
    ds = np.array([[0.0, 0.3 * R, R], [1.5 * R, 1.99 * R, 3 * R]])
    f = lens_fraction(ds, R)
    assert f.shape == ds.shape
    expected = np.vectorize(lambda d: _lens_by_hand(d, R) / DISC)(ds)
    np.testing.assert_allclose(f, expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lens_area(ds, R), expected * DISC, rtol=1e-12, atol=1e-12)
    assert np.all(np.diff(f.ravel()) <= 0)  # monotone in d


# --- union area: closed forms -----------------------------------------------------------------


@pytest.mark.parametrize("k", [0.05, 0.5, 1.0, 1.5, 1.869, 1.999999, 2.0, 2.5])
def test_union_of_two_discs(k: float) -> None:
    d = k * R
    # Off-axis and off-origin so the arc split at angle 0 and the cx, cy terms are exercised.
    c = np.array([123.4, -56.7])
    u = np.array([math.cos(0.7), math.sin(0.7)])
    xy = np.array([c, c + d * u])
    assert _union(xy) == pytest.approx(2 * DISC - _lens_by_hand(d, R), rel=1e-12)


def test_union_of_two_discs_across_angle_zero() -> None:
    # The covered arc of disc 0 straddles angle 0 (the other centre lies along +x).
    xy = np.array([[0.0, 0.0], [12.0, 0.0]])
    contrib = union_area_per_disc(xy, R, *close_pairs(xy, 2 * R))
    assert contrib.sum() == pytest.approx(2 * DISC - _lens_by_hand(12.0, R), rel=1e-12)


def test_chain_of_three_collinear() -> None:
    d = 1.5 * R  # ends are 3 r apart: two lenses, no triple region
    xy = np.array([[0.0, 0.0], [d, 0.0], [2 * d, 0.0]]) + [40.0, 7.0]
    assert _union(xy) == pytest.approx(3 * DISC - 2 * _lens_by_hand(d, R), rel=1e-12)


def test_triangle_of_three_side_r_is_reuleaux() -> None:
    # Side r: each centre lies on the other two circles, the triple region is the Reuleaux
    # triangle (pi - sqrt 3) r^2 / 2, and inclusion-exclusion gives (3 pi / 2 + sqrt 3) r^2.
    xy = R * np.array([[0.0, 0.0], [1.0, 0.0], [0.5, math.sqrt(3) / 2]]) + [5.0, 9.0]
    exact = (1.5 * math.pi + math.sqrt(3)) * R * R
    assert _union(xy) == pytest.approx(exact, rel=1e-12)
    assert _strip_union(xy, R, 200_000) == pytest.approx(exact, rel=1e-4)  # the reference itself


def test_triangle_generic_against_integration() -> None:
    xy = np.array([[0.0, 0.0], [13.0, 2.0], [4.0, 11.0]])
    i, j, d = close_pairs(xy, 2 * R)
    assert i.shape[0] == 3  # mutually overlapping
    assert _union(xy) == pytest.approx(_strip_union(xy, R, 200_000), rel=1e-6)


def test_triangle_with_hole() -> None:
    # Side 1.9 r: pairwise overlaps but the centroid is 1.097 r from every centre, so a small
    # hole remains and no point lies in all three discs: the union is 3 discs - 3 lenses.
    s = 1.9 * R
    xy = s * np.array([[0.0, 0.0], [1.0, 0.0], [0.5, math.sqrt(3) / 2]])
    exact = 3 * DISC - 3 * _lens_by_hand(s, R)
    assert np.linalg.norm(xy - xy.mean(axis=0), axis=1).min() > R
    assert _union(xy) == pytest.approx(exact, rel=1e-12)


def test_ring_with_hole_exact_and_grid() -> None:
    k = 12
    c = 1.5 * R  # neighbour distance; next-nearest is > 2 r, so only k lenses
    ring = c / (2 * math.sin(math.pi / k))
    ang = 2 * math.pi * np.arange(k) / k
    xy = ring * np.c_[np.cos(ang), np.sin(ang)] + [300.0, 200.0]
    assert 2 * ring * math.sin(2 * math.pi / k) > 2 * R
    exact = k * DISC - k * _lens_by_hand(c, R)
    i, j, d = close_pairs(xy, 2 * R)
    assert i.shape[0] == k
    assert components(k, i, j).max() == 0  # one cluster around the hole
    assert _union(xy) == pytest.approx(exact, rel=1e-12)
    grid = _grid_union(xy, R, 1500)
    assert _union(xy) == pytest.approx(grid, rel=5e-3)
    # The hole is real and large: no disc reaches the ring's centre, and the disc of radius
    # ring - r it leaves open is over 10% of the union, so a method that saw only the outer
    # boundary (or counted the hole) would miss the exact value by far more than 0.5%.
    assert np.hypot(*(xy - xy.mean(axis=0)).T).min() > R
    assert math.pi * (ring - R) ** 2 > 0.1 * exact


def test_disc_fully_covered_by_neighbours_adds_nothing() -> None:
    # Six discs at distance r around a seventh cover it (but for its centre point).
    ang = 2 * math.pi * np.arange(6) / 6
    outer = R * np.c_[np.cos(ang), np.sin(ang)]
    xy = np.vstack(([0.0, 0.0], outer)) + [50.0, 50.0]
    contrib = union_area_per_disc(xy, R, *close_pairs(xy, 2 * R))
    assert contrib[0] == 0.0
    assert contrib.sum() == pytest.approx(_union(xy[1:]), rel=1e-12)
    assert contrib.sum() == pytest.approx(_strip_union(xy, R, 200_000), rel=1e-6)


def test_union_invariant_under_order_and_translation() -> None:
    rng = np.random.default_rng(5)
    xy = rng.uniform(0.0, 60.0, size=(25, 2))
    base = _union(xy)
    perm = rng.permutation(25)
    assert _union(xy[perm]) == pytest.approx(base, rel=1e-12)
    assert _union(xy + [850.0, -400.0]) == pytest.approx(base, rel=1e-11)
    assert base == pytest.approx(_strip_union(xy, R, 100_000), rel=1e-6)


# --- coincident discs -------------------------------------------------------------------------


def test_coincident_discs() -> None:
    xy = np.array([[0.0, 0.0], [0.0, 0.0], [15.0, 0.0]])
    i, j, d = close_pairs(xy, 2 * R)
    contrib = union_area_per_disc(xy, R, i, j, d)
    assert contrib[1] == 0.0  # the higher index of the coincident pair
    assert contrib.sum() == pytest.approx(2 * DISC - _lens_by_hand(15.0, R), rel=1e-12)
    m = frame_metrics(xy, R)
    assert m["max_overlap"] == 1.0
    assert m["pairs_over_2pct"] == 3
    assert m["clusters"] == 1 and m["largest"] == 3
    assert _union(np.zeros((3, 2)) + 4.0) == pytest.approx(DISC, rel=1e-12)


def test_coincident_higher_index_covers_nothing() -> None:
    # Disc 2 coincides with disc 0; disc 1 overlaps both. Counting disc 2 as a coverer too
    # would still give the same coverage, but counting its arcs would double the boundary.
    xy = np.array([[0.0, 0.0], [11.0, 3.0], [0.0, 0.0], [-30.0, 0.0]])
    contrib = union_area_per_disc(xy, R, *close_pairs(xy, 2 * R))
    assert contrib[2] == 0.0
    expected = 2 * DISC - _lens_by_hand(math.hypot(11.0, 3.0), R) + DISC
    assert contrib.sum() == pytest.approx(expected, rel=1e-12)


# --- frame metrics ----------------------------------------------------------------------------


def test_frame_metrics_disjoint_groups() -> None:
    chain = np.array([[0.0, 0.0], [15.0, 0.0], [30.0, 0.0]])
    pair = np.array([[200.0, 0.0], [200.0, 18.0]])
    lone = np.array([[-300.0, 100.0]])
    xy = np.vstack((pair, lone, chain))  # the largest group is not first
    m = frame_metrics(xy, R)
    u_chain = 3 * DISC - 2 * _lens_by_hand(15.0, R)
    u_pair = 2 * DISC - _lens_by_hand(18.0, R)
    assert list(m) == list(METRIC_COLUMNS[1:])
    assert m["clusters"] == 3
    assert m["largest"] == 3
    assert m["union_largest"] == pytest.approx(u_chain, rel=1e-12)
    assert m["union_all"] == pytest.approx(u_chain + u_pair + DISC, rel=1e-12)
    assert m["aabb_largest"] == pytest.approx((30.0 + 2 * R) * (2 * R))
    assert m["max_overlap"] == pytest.approx(_lens_by_hand(15.0, R) / DISC, rel=1e-12)
    # 15 mm pairs overlap ~25%, the 18 mm pair ~8.5%: all three pairs are over 2%.
    assert m["pairs_over_2pct"] == 3
    assert m["lcn_ratio"] == pytest.approx(u_chain / (6 * DISC), rel=1e-12)
    for key in ("clusters", "largest", "pairs_over_2pct"):
        assert type(m[key]) is int
    for key in ("union_largest", "union_all", "aabb_largest", "max_overlap", "lcn_ratio"):
        assert type(m[key]) is float


def test_frame_metrics_aabb_by_hand() -> None:
    xy = np.array([[0.0, 0.0], [15.0, 0.0], [15.0, 10.0]])
    m = frame_metrics(xy, R)
    assert m["clusters"] == 1
    assert m["aabb_largest"] == pytest.approx((15.0 + 20.0) * (10.0 + 20.0))  # 1050 mm^2


def test_frame_metrics_good_spacing_counts_no_bad_pairs() -> None:
    xy = np.array([[0.0, 0.0], [1.9 * R, 0.0], [3.8 * R, 0.0]])  # f(1.9 r) ~ 1.3%
    m = frame_metrics(xy, R)
    assert m["clusters"] == 1
    assert 0.0 < m["max_overlap"] < GOOD_OVERLAP
    assert m["pairs_over_2pct"] == 0


def test_frame_metrics_single_and_empty() -> None:
    m = frame_metrics(np.array([[3.0, 4.0]]), R)
    assert m == {
        "clusters": 1, "largest": 1, "union_largest": pytest.approx(DISC),
        "union_all": pytest.approx(DISC), "aabb_largest": pytest.approx(4 * R * R),
        "max_overlap": 0.0, "pairs_over_2pct": 0, "lcn_ratio": pytest.approx(1.0),
    }
    e = frame_metrics(np.zeros((0, 2)), R)
    assert e["clusters"] == 0 and e["largest"] == 0 and e["union_all"] == 0.0


def test_frame_metrics_from_pairs_matches_and_accepts_precomputed() -> None:
    rng = np.random.default_rng(9)
    xy = rng.uniform(0.0, 150.0, size=(60, 2))
    i, j, d = close_pairs(xy, 2 * R)
    labels = components(60, i, j)
    contrib = union_area_per_disc(xy, R, i, j, d)
    a = frame_metrics(xy, R)
    assert frame_metrics_from_pairs(xy, R, i, j, d) == a
    assert frame_metrics_from_pairs(xy, R, i, j, d, labels=labels, contrib=contrib) == a
    # Pairs at d >= 2 r handed in by a caller with a wider search change nothing.
    wi, wj, wd = close_pairs(xy, 3 * R)
    assert frame_metrics_from_pairs(xy, R, wi, wj, wd) == a


# --- largest cluster tie-breaking -------------------------------------------------------------


def test_largest_prefers_size_over_union() -> None:
    tight = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5]])  # 3 robots, union ~ one disc
    loose = np.array([[100.0, 0.0], [119.0, 0.0]])  # 2 robots, union ~ two discs
    xy = np.vstack((loose, tight))
    i, j, d = close_pairs(xy, 2 * R)
    labels = components(5, i, j)
    contrib = union_area_per_disc(xy, R, i, j, d)
    assert cluster_union(labels, contrib)[0] > cluster_union(labels, contrib)[1]
    assert largest_cluster_mask(labels, contrib).tolist() == [False, False, True, True, True]


def test_largest_tie_on_size_goes_to_larger_union() -> None:
    xy = np.array([[0.0, 0.0], [15.0, 0.0], [100.0, 0.0], [119.0, 0.0]])
    m = frame_metrics(xy, R)
    i, j, d = close_pairs(xy, 2 * R)
    labels = components(4, i, j)
    contrib = union_area_per_disc(xy, R, i, j, d)
    assert largest_cluster_mask(labels, contrib).tolist() == [False, False, True, True]
    assert m["union_largest"] == pytest.approx(2 * DISC - _lens_by_hand(19.0, R), rel=1e-12)
    assert m["aabb_largest"] == pytest.approx((19.0 + 2 * R) * (2 * R))


def test_largest_tie_on_size_and_union_goes_to_smallest_index() -> None:
    # Two congruent pairs far apart (their unions may differ in the last bits), interleaved so
    # the cluster holding robot 0 is labelled 0, and a second layout where it comes second.
    off = np.array([[0.0, 0.0], [17.3, 4.1]])
    a = off + [0.1, 0.2]
    b = off + [987.654, 321.987]
    for xy, want in (
        (np.array([a[0], b[0], a[1], b[1]]), [True, False, True, False]),
        (np.array([b[0], a[0], b[1], a[1]]), [True, False, True, False]),
    ):
        i, j, d = close_pairs(xy, 2 * R)
        labels = components(4, i, j)
        contrib = union_area_per_disc(xy, R, i, j, d)
        assert largest_cluster_mask(labels, contrib).tolist() == want
        aabb = frame_metrics(xy, R)["aabb_largest"]
        assert aabb == pytest.approx((17.3 + 2 * R) * (4.1 + 2 * R))


def test_cluster_union_sums_contributions() -> None:
    labels = np.array([0, 1, 0, 2])
    contrib = np.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(cluster_union(labels, contrib), [4.0, 2.0, 4.0])
    assert cluster_union(np.zeros(0, dtype=np.int64), np.zeros(0)).shape == (0,)


# --- time helpers -----------------------------------------------------------------------------


def test_time_helpers() -> None:
    ticks = np.array([0, 10, 20, 30, 40])
    assert time_to_one_cluster(ticks, np.array([3, 1, 2, 1, 1])) == 10
    assert time_to_stable_cluster(ticks, np.array([3, 1, 2, 1, 1])) == 30
    # Never one cluster.
    assert time_to_one_cluster(ticks, np.array([3, 2, 2, 2, 2])) is None
    assert time_to_stable_cluster(ticks, np.array([3, 2, 2, 2, 2])) is None
    # One cluster that breaks before the end.
    assert time_to_one_cluster(ticks, np.array([2, 1, 1, 1, 2])) == 10
    assert time_to_stable_cluster(ticks, np.array([2, 1, 1, 1, 2])) is None
    # One cluster from the first record on.
    assert time_to_stable_cluster(ticks, np.ones(5, dtype=int)) == 0
    assert time_to_stable_cluster(ticks, np.array([2, 2, 2, 2, 1])) == 40
    assert time_to_one_cluster(np.array([], dtype=int), np.array([], dtype=int)) is None
    assert time_to_stable_cluster(np.array([], dtype=int), np.array([], dtype=int)) is None
    assert type(time_to_one_cluster(ticks, np.array([3, 1, 2, 1, 1]))) is int


# --- at scale ---------------------------------------------------------------------------------


def test_4096_random_discs_against_strip_integration() -> None:
    rng = np.random.default_rng(2024)
    n = 4096
    side = 1300.0  # about three neighbours a robot: many clusters, many overlaps
    xy = rng.uniform(0.0, side, size=(n, 2))
    i, j, d = close_pairs(xy, 2 * R)
    labels = components(n, i, j)
    contrib = union_area_per_disc(xy, R, i, j, d)
    m = frame_metrics_from_pairs(xy, R, i, j, d, labels=labels, contrib=contrib)
    assert m["union_all"] == pytest.approx(_strip_union(xy, R, 20_000), rel=1e-5)
    mask = largest_cluster_mask(labels, contrib)
    assert m["largest"] == int(mask.sum()) > 10
    assert m["union_largest"] == pytest.approx(_strip_union(xy[mask], R, 20_000), rel=1e-5)
    # Every cluster's union is at most its member count of discs and at least one disc.
    union = cluster_union(labels, contrib)
    size = np.bincount(labels)
    assert np.all(union <= size * DISC * (1 + 1e-12))
    assert np.all(union >= DISC * (1 - 1e-12))


def test_plain_python_and_numpy_metrics_are_the_same_bit_for_bit() -> None:
    """Up to PYTHON_MAX discs the union and the frame metrics are computed in plain Python;
    they must equal the numpy path's to the last bit, coincident discs and wrapping arcs too."""
    rng = np.random.default_rng(2)
    for t in range(150):
        n = int(rng.integers(1, m.PYTHON_MAX + 2))
        xy = rng.uniform(0.0, float(rng.choice([200.0, 400.0, 900.0])), size=(n, 2))
        if n > 2 and t % 5 == 0:
            xy[1] = xy[0]
            xy[2] = np.round(xy[2] / 10.0) * 10.0
        if t % 7 == 0:
            xy = np.round(xy / 25.0) * 25.0  # equal distances, equal arc ends
        i, j, d = close_pairs(xy, 2 * 75.0)
        a = m._union_area_np(xy, 75.0, i, j, d)
        b = m._union_area_py(xy, 75.0, i, j, d)
        assert np.array_equal(a.view(np.int64), b.view(np.int64))
        want = m._frame_metrics_np(xy, 75.0, i, j, d, None, None)
        got = m._frame_metrics_py(xy, 75.0, i, j, d, None, None)
        assert repr(got) == repr(want) and [type(v) for v in got.values()] == [type(v) for v in want.values()]


def test_arc_angles_made_for_a_batch_give_each_frame_s_union_and_metrics_bit_for_bit():
    # simhost.sensors.FrameBlock computes the arc angles of several arenas' pairs in one numpy
    # call; union_area_lists and frame_metrics_lists given them must equal their own, arena by
    # arena (crowded arenas: many overlapping discs; one with no pairs at all).
    rng = np.random.default_rng(11)
    n, r = 8, 75.0
    arenas = [rng.uniform(100.0, 400.0, (n, 2)) for _ in range(4)] + [np.arange(2 * n, dtype=float).reshape(n, 2) * 500]
    pairs = [close_pairs(xy, 2 * r) for xy in arenas]
    i = np.concatenate([p[0] + k * n for k, p in enumerate(pairs)])
    j = np.concatenate([p[1] + k * n for k, p in enumerate(pairs)])
    d = np.concatenate([p[2] for p in pairs])
    bounds = np.cumsum([0] + [len(p[0]) for p in pairs]).tolist()
    block = FrameBlock(np.concatenate(arenas), np.zeros(len(arenas) * n), n, (i, j, d), bounds)
    for k, (xy, (pi, pj, pd)) in enumerate(zip(arenas, pairs)):
        xs, ys = xy[:, 0].tolist(), xy[:, 1].tolist()
        args = (xs, ys, r, pi.tolist(), pj.tolist(), pd.tolist())
        arcs = block.arcs(k, r)
        own = union_area_lists(*args)
        assert np.array(union_area_lists(*args, arcs)).tobytes() == np.array(own).tobytes()
        labels = components(n, pi, pj).tolist()
        assert frame_metrics_lists(*args, labels, None, arcs) == frame_metrics_lists(*args, labels)
    assert sum(len(p[0]) for p in pairs[:4]) > 20 and len(pairs[4][0]) == 0


def test_numpy_sum_is_numpy_s_own_bit_for_bit() -> None:
    # frame_metrics_lists' union_all: numpy's pairwise sum without the array (plain below 8
    # values, eight running sums up to 128, numpy itself beyond), signed zeros included.
    rng = np.random.default_rng(3)
    for n in range(140):
        for t in range(12):
            v = rng.random(n) * 10.0 ** rng.uniform(-3.0, 6.0, n) * rng.choice([-1.0, 1.0], n)
            if t == 0:
                v[:] = -0.0
            vals = v.tolist()
            assert repr(m._numpy_sum(vals)) == repr(float(np.array(vals).sum())), (n, t)


def test_union_with_numpy_s_sines_is_the_same(monkeypatch: pytest.MonkeyPatch) -> None:
    # union_area_lists takes sin and cos from math where they are numpy's (LIBM_TRIG), else
    # from numpy arrays: the same shares either way (interpreted; a compiled module keeps its
    # constant, and this compares the path it has against itself).
    rng = np.random.default_rng(8)
    frames = []
    for _ in range(60):
        xy = rng.uniform(0.0, 300.0, (8, 2))
        i, j, d = close_pairs(xy, 2 * 75.0)
        frames.append((xy[:, 0].tolist(), xy[:, 1].tolist(), 75.0, i.tolist(), j.tolist(), d.tolist()))
    fast = [union_area_lists(*f) for f in frames]
    monkeypatch.setattr(m, "LIBM_TRIG", False)
    assert [np.array(union_area_lists(*f)).tobytes() for f in frames] == [np.array(u).tobytes() for u in fast]
    assert sum(len(f[3]) for f in frames) > 100
