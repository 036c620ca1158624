"""Neighbour search and connected components for point sets (robot centres), host side.

Holds `close_pairs` (every unordered pair closer than a radius: all pairs checked directly for
a small swarm, a k-d tree beyond BRUTE_FORCE_MAX points) and `components` (canonical
connected-component labels of the graph those pairs make, by vectorized hooking and pointer
jumping: O(log n) rounds of numpy work, no per-node Python loop and no sparse-matrix set-up,
which cost more than the search itself at eight robots). The world,
the sensors and the metrics all take their pair distances from `close_pairs`, so every caller
sees bit-identical values for the same positions.

Imports numpy and scipy only. It must not import `tools` (the arrows run tools -> simhost), and it
has no need of `firmware` or `hal`: this is float geometry for the host, never flashed.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["close_pairs", "components", "pair_distances"]

_EMPTY_I = np.empty(0, dtype=np.int64)
_EMPTY_D = np.empty(0, dtype=np.float64)

#: Up to this many points every pair is checked directly (faster than building a tree).
BRUTE_FORCE_MAX = 96
_TRIU: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every pair i < j of n points, sorted by (i, j); cached per n."""
    got = _TRIU.get(n)
    if got is None:
        a, b = np.triu_indices(n, k=1)
        got = (a.astype(np.int64), b.astype(np.int64))
        _TRIU[n] = got
    return got


def pair_distances(xy: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Centre distances of pairs (i, j), computed the one way the whole host computes them."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.hypot(xy[j, 0] - xy[i, 0], xy[j, 1] - xy[i, 1])


def close_pairs(xy: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All unordered pairs i < j with centre distance strictly below `radius`.

    xy: [N, 2] float64 centres. Returns (i, j, d): int64, int64, float64, sorted by (i, j).
    d is exactly np.hypot(x[j] - x[i], y[j] - y[i]).
    """
    xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
    n = xy.shape[0]
    radius = float(radius)
    if n < 2 or not radius > 0.0:
        return _EMPTY_I.copy(), _EMPTY_I.copy(), _EMPTY_D.copy()
    if n <= BRUTE_FORCE_MAX:
        a, b = _all_pairs(n)
        d = pair_distances(xy, a, b)
        keep = d < radius
        return a[keep], b[keep], d[keep]
    # The tree measures distance its own way (and keeps d <= r); a pair whose hypot is below
    # the radius but whose tree distance rounds one ulp above it would be lost. Searching a
    # hair wider and then filtering on hypot makes "d < radius" the only rule that decides.
    search = radius * (1.0 + 1e-12) + 1e-300
    pairs = cKDTree(xy).query_pairs(search, output_type="ndarray")
    if pairs.shape[0] == 0:
        return _EMPTY_I.copy(), _EMPTY_I.copy(), _EMPTY_D.copy()
    i = pairs[:, 0].astype(np.int64, copy=False)
    j = pairs[:, 1].astype(np.int64, copy=False)
    # query_pairs promises i < j, but not any order of the pairs: it depends on the tree.
    d = pair_distances(xy, i, j)
    keep = d < radius
    i, j, d = i[keep], j[keep], d[keep]
    # Unique int64 keys sort the same under any algorithm, and several times faster than lexsort.
    order = np.argsort(i * n + j)
    return i[order], j[order], d[order]


def components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Connected-component label per node, int64 [n], for the undirected edges (i, j).

    Labels are canonical: 0, 1, 2, ... in order of each component's smallest node index, so the
    same graph always gets the same labels whatever order its edges came in.
    """
    n = int(n)
    if n <= 0:
        return _EMPTY_I.copy()
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    root = np.arange(n, dtype=np.int64)
    if i.shape[0] == 0:
        return root
    # Hook the larger root of every edge under the smaller one, then jump pointers until every
    # node points at its root; repeat until no edge joins two roots. Roots only ever decrease,
    # so each component ends at its smallest node index.
    while True:
        ri, rj = root[i], root[j]
        split = ri != rj
        if not split.any():
            break
        lo = np.minimum(ri[split], rj[split])
        hi = np.maximum(ri[split], rj[split])
        np.minimum.at(root, hi, lo)
        while True:
            up = root[root]
            if np.array_equal(up, root):
                break
            root = up
    # Canonical labels: components numbered in order of their smallest node (= their root).
    is_root = root == np.arange(n, dtype=np.int64)
    rank = np.cumsum(is_root) - 1
    return rank[root]
