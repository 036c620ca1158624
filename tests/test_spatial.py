"""Tests of simhost.spatial: close pairs against brute force, canonical component labels."""

from __future__ import annotations

import numpy as np
import pytest

from simhost.spatial import close_pairs, components


def _brute_pairs(xy: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = xy.shape[0]
    i, j = np.triu_indices(n, k=1)
    d = np.hypot(xy[j, 0] - xy[i, 0], xy[j, 1] - xy[i, 1])
    keep = d < radius
    return i[keep], j[keep], d[keep]


def _union_find_labels(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in zip(i.tolist(), j.tolist()):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    roots = [find(a) for a in range(n)]
    canon: dict[int, int] = {}
    return np.array([canon.setdefault(root, len(canon)) for root in roots], dtype=np.int64)


def test_close_pairs_matches_brute_force() -> None:
    rng = np.random.default_rng(7)
    xy = rng.uniform(0.0, 300.0, size=(500, 2))
    i, j, d = close_pairs(xy, 20.0)
    bi, bj, bd = _brute_pairs(xy, 20.0)
    assert i.shape[0] > 100
    np.testing.assert_array_equal(i, bi)  # triu_indices is already in (i, j) order
    np.testing.assert_array_equal(j, bj)
    np.testing.assert_array_equal(d, bd)  # bit-identical, not just close
    assert i.dtype == np.int64 and j.dtype == np.int64 and d.dtype == np.float64
    assert np.all(i < j)


def test_close_pairs_is_strict_and_hypot_exact() -> None:
    xy = np.array([[0.0, 0.0], [3.0, 4.0], [100.0, 100.0]])
    i, j, d = close_pairs(xy, 5.0)
    assert i.shape[0] == 0  # d == radius is not close
    i, j, d = close_pairs(xy, np.nextafter(5.0, 6.0))
    assert i.tolist() == [0] and j.tolist() == [1] and d.tolist() == [5.0]


def test_close_pairs_edge_at_radius_by_hypot_not_tree() -> None:
    # Points whose hypot falls just below the radius: the rule is hypot < radius, exactly.
    rng = np.random.default_rng(3)
    a = rng.uniform(0, 10, size=(200, 2))
    ang = rng.uniform(0, 2 * np.pi, size=200)
    b = a + 7.0 * np.c_[np.cos(ang), np.sin(ang)]
    xy = np.empty((400, 2))
    xy[0::2], xy[1::2] = a, b
    for radius in (7.0, np.nextafter(7.0, 8.0), np.nextafter(7.0, 0.0)):
        i, j, d = close_pairs(xy, radius)
        bi, bj, bd = _brute_pairs(xy, radius)
        np.testing.assert_array_equal(np.c_[i, j], np.c_[bi, bj])


@pytest.mark.parametrize("xy", [np.zeros((0, 2)), np.array([[1.0, 2.0]])])
def test_close_pairs_fewer_than_two(xy: np.ndarray) -> None:
    i, j, d = close_pairs(xy, 10.0)
    assert i.shape == j.shape == d.shape == (0,)
    assert i.dtype == np.int64 and d.dtype == np.float64


def test_close_pairs_coincident_points() -> None:
    xy = np.array([[5.0, 5.0], [5.0, 5.0], [5.0, 5.0]])
    i, j, d = close_pairs(xy, 1.0)
    assert list(zip(i.tolist(), j.tolist())) == [(0, 1), (0, 2), (1, 2)]
    assert d.tolist() == [0.0, 0.0, 0.0]


def test_components_canonical_labels() -> None:
    # Edges given out of order; labels follow each component's smallest node.
    i = np.array([5, 3, 6])
    j = np.array([4, 1, 2])
    labels = components(7, i, j)
    assert labels.tolist() == [0, 1, 2, 1, 3, 3, 2]
    assert labels.dtype == np.int64
    none = np.array([], dtype=np.int64)
    assert components(3, none, none).tolist() == [0, 1, 2]
    assert components(0, np.array([]), np.array([])).shape == (0,)


def test_components_match_union_find() -> None:
    rng = np.random.default_rng(11)
    xy = rng.uniform(0.0, 400.0, size=(500, 2))
    i, j, _ = close_pairs(xy, 22.0)
    labels = components(500, i, j)
    expected = _union_find_labels(500, i, j)
    assert 1 < labels.max() < 499  # a non-trivial mix of clusters
    np.testing.assert_array_equal(labels, expected)
    # The same graph with shuffled edges gets the same labels.
    perm = rng.permutation(i.shape[0])
    np.testing.assert_array_equal(components(500, j[perm], i[perm]), expected)


def test_components_lists_and_both_paths_of_components_agree() -> None:
    import simhost.spatial as spatial

    rng = np.random.default_rng(11)
    for t in range(200):
        n = int(rng.integers(1, 400))
        xy = rng.uniform(0.0, 900.0 * np.sqrt(n / 8), size=(n, 2))
        if t % 3 == 0:
            xy[: n // 2] *= 0.2  # a dense clump: long chains, many edges
        i, j, _ = close_pairs(xy, 150.0)
        want = _union_find_labels(n, i, j)
        perm = rng.permutation(i.shape[0])
        assert spatial.components_lists(n, j[perm].tolist(), i[perm].tolist()) == want.tolist()
        old = spatial.PYTHON_EDGES_MAX
        try:
            for cap in (0, 10**9):  # always numpy, always Python
                spatial.PYTHON_EDGES_MAX = cap
                assert np.array_equal(components(n, i, j), want)
        finally:
            spatial.PYTHON_EDGES_MAX = old


@pytest.mark.parametrize("skin", [0.5, 10.0, 30.0, 200.0])
def test_neighbour_list_is_close_pairs_bit_for_bit_as_points_move(skin: float) -> None:
    from simhost.spatial import NeighbourList

    rng = np.random.default_rng(int(skin * 10))
    n = 600
    xy = rng.uniform(0.0, 900.0 * np.sqrt(n / 8), size=(n, 2))
    nl = NeighbourList(150.0, skin=skin)
    for t in range(80):
        step = (0.0, 1.0, 3.0, 25.0)[t % 4]  # still, small steps, a jump past skin / 2
        xy = xy + rng.normal(0.0, step, size=xy.shape)
        if t % 13 == 0:
            xy[: n // 3] *= 0.97  # a third of the swarm closes in
        want = close_pairs(xy, 150.0)
        got = nl.pairs(xy)
        for a, b in zip(want, got):
            assert a.dtype == b.dtype and np.array_equal(a, b)
    assert 1 < nl.searches < 80 or skin < 1.0  # it reused its candidates, and searched again
    assert [a.shape for a in nl.pairs(xy[:1])] == [(0,), (0,), (0,)]  # a new size: a new search


def test_int_list_is_tolist_from_one_table_of_ints():
    from simhost.spatial import int_list, int_objects

    values = np.array([0, 1, 256, 257, 1023, 300, 300], dtype=np.int64)
    got = int_list(values, 1024)
    assert got == values.tolist() and all(type(v) is int for v in got)
    # The ints are the table's own objects, the same each time: nothing made per call.
    assert got[5] is got[6] is int_list(np.array([300]), 1024)[0] is int_objects(1024)[300]
    # Past the table's end: the table grows (to a power of two), still the same ints.
    big = np.array([5000, 70000], dtype=np.int64)
    assert int_list(big, 70001) == [5000, 70000] and len(int_objects(70001)) >= 70001
    # A value past `top` that the table does not hold is refused, never wrapped.
    with pytest.raises(IndexError):
        int_list(np.array([len(int_objects(1))]), 1)
