"""Neighbour search and connected components for point sets (robot centres), host side.

Holds `close_pairs` (every unordered pair closer than a radius: all pairs checked directly for
a small swarm, a k-d tree beyond BRUTE_FORCE_MAX points) and `components` (canonical
connected-component labels of the graph those pairs make: a plain-Python union-find for a few
hundred edges, where scipy's sparse-matrix set-up costs a hundred times more, and
`scipy.sparse.csgraph.connected_components` beyond), and `int_list`: an int array as a list of
Python ints taken from one table of int objects, not made anew each tick. The world,
the sensors and the metrics all take their pair distances from `close_pairs`, so every caller
sees bit-identical values for the same positions.

Compiled by `make compiled` (tools/compiled.py, simhost/firmware_path.HOST_MODULES) for the fast
path, as written: its plain-Python union-find then runs as C, the same floats bit for bit (the C is
built with -ffp-contract=off; numpy's calls stay numpy's); tests/test_compiled.py reruns its tests
interpreted.

Imports numpy and scipy only. It must not import `tools` (the arrows run tools -> simhost), and it
has no need of `firmware` or `hal`: this is float geometry for the host, never flashed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["NeighbourList", "close_pairs", "components", "components_lists", "int_list", "int_objects", "pair_distances",
           "pairs_among"]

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


def pairs_among(xy: np.ndarray, radius: float, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The candidate pairs (a[m], b[m]) closer than `radius`, in the candidates' order: close_pairs'
    direct check (simhost.batch_sensors gives it the pairs within each of many arenas)."""
    x = xy[:, 0]
    y = xy[:, 1]
    dx = x[b] - x[a]
    dy = y[b] - y[a]
    # Squared distances (cheap) pick the candidates, with a margin far above their rounding;
    # hypot, the one distance the host uses, then decides "d < radius" for those alone.
    lim = radius * (1.0 + 1e-9)
    cand = np.flatnonzero(dx * dx + dy * dy < lim * lim)
    d = np.hypot(dx[cand], dy[cand])
    keep = d < radius
    cand = cand[keep]
    return a[cand], b[cand], d[keep]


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
        return pairs_among(xy, radius, a, b)
    # The tree measures distance its own way (and keeps d <= r); a pair whose hypot is below
    # the radius but whose tree distance rounds one ulp above it would be lost. Searching a
    # hair wider and then filtering on hypot makes "d < radius" the only rule that decides.
    search = radius * (1.0 + 1e-12) + 1e-300
    # here, not at import: half a second that small swarms never need (scipy has no type stubs here)
    from scipy.spatial import cKDTree  # type: ignore[import-untyped]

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


class NeighbourList:
    """`close_pairs(xy, radius)` for positions that change a little at a time (a Verlet list).

    The candidates are the pairs closer than radius + skin at some reference positions, found
    by `close_pairs`; a call measures every pair among them afresh (the same hypot) and keeps
    those closer than radius. That is exactly close_pairs' answer while no point has moved more
    than skin / 2 from its reference position (two points then close in by less than skin); the
    call checks that, and searches again, from the new positions, when one has moved further.
    Robots move a few mm a tick, so at the default skin of 80 mm a search every twenty ticks or
    so replaces one every tick, and a tick measures a few candidates a robot.

    :param radius: the distance pairs must be under (strictly).
    :param skin: the extra margin of the candidates, same unit; larger means rarer searches
        and more candidates to measure.
    """

    def __init__(self, radius: float, skin: float = 80.0) -> None:
        self.radius = float(radius)
        self.skin = float(skin)
        self._ref: np.ndarray | None = None  # positions at the last search, as complex x + iy
        self._ci = _EMPTY_I
        self._cj = _EMPTY_I
        #: Searches made so far (for tests and benchmarks).
        self.searches = 0

    def pairs(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """close_pairs(xy, radius), bit for bit: (i, j, d) sorted by (i, j), i < j."""
        xy = np.ascontiguousarray(xy, dtype=np.float64).reshape(-1, 2)
        # Each point as one complex x + iy (a view, no copy): a gather or a difference of both
        # coordinates is then one numpy call, not two, and complex subtraction is the two real
        # subtractions, so the real and imaginary parts are exactly the dx and dy of close_pairs.
        z = xy.view(np.complex128).reshape(-1)
        ref = self._ref
        # Rebuild unless every point is within skin / 2 (less a rounding margin) of its
        # reference position; squared, so no sqrt of the rounding.
        half = 0.5 * self.skin - 1e-6 * (1.0 + self.radius + self.skin)
        if ref is None or ref.shape != z.shape or half <= 0.0:
            stale = True
        else:
            delta = z - ref
            q = delta.real * delta.real  # (not einsum: it wakes BLAS threads on the other cores)
            q += delta.imag * delta.imag
            # (methods, not np.max and np.flatnonzero below: numpy's Python wrappers of them
            # cost a microsecond a call, at a 512-robot tick's few dozen numpy calls)
            stale = not float(q.max(initial=0.0)) < half * half
        if stale:
            self._ref = z.copy()
            ci, cj, _ = close_pairs(xy, self.radius + self.skin)
            self._ci, self._cj = ci, cj
            self.searches += 1
        ci, cj = self._ci, self._cj
        if ci.shape[0] == 0:
            return _EMPTY_I.copy(), _EMPTY_I.copy(), _EMPTY_D.copy()
        dz = z.take(cj)
        dz -= z.take(ci)
        dx = dz.real
        dy = dz.imag
        lim = self.radius * (1.0 + 1e-9)
        q = dx * dx
        q += dy * dy
        cand = (q < lim * lim).nonzero()[0]
        near = dz.take(cand)
        d = np.hypot(near.real, near.imag)
        keep = d < self.radius
        cand = cand[keep]
        return ci.take(cand), cj.take(cand), d[keep]


#: Python's ints 0, 1, 2, ... as a numpy object array (grown by `int_objects`): a list made by
#: taking from it holds these very objects, where an int64 array's tolist makes a new int for
#: every value above 256 (CPython caches the small ones only), and the firmware's buffer store
#: of the next tick frees it. A 512-robot tick made and freed some 2,500 of them: the sensor frame's
#: floor readings (0..1023), range E's start offsets and the pairs' robot indices, and the
#: union-find's parents.
_INT_OBJECTS: list[Any] = [np.array(list(range(1024)), dtype=object)]


def int_objects(top: int) -> Any:
    """The object array of ints 0..k - 1 for some k >= top (made once, doubled when short)."""
    table = _INT_OBJECTS[0]
    if len(table) < top:
        size = len(table)
        while size < top:
            size *= 2
        table = np.array(list(range(size)), dtype=object)
        _INT_OBJECTS[0] = table
    return table


def int_list(values: np.ndarray, top: int) -> list[Any]:
    """`values.tolist()` for int values in 0..top - 1 (an index past the table raises; numpy's
    take would count a negative one from the end, and no caller has one: readings, offsets and
    indices), the ints taken from `int_objects` instead of made: 13.4 against 19.2 us for 1,536
    floor readings (CPU time, best of 7 x 3,000, made and freed), and no frees at the firmware's
    stores."""
    return int_objects(top).take(values).tolist()


#: Up to this many edges `components` runs the plain-Python union-find (`components_lists`);
#: beyond, scipy's connected_components. Measured (CPU time, best of 5-7, 2-core Xeon, numpy
#: 2.4, scipy 1.17): at 8 robots (about 5 edges) the union-find takes 1.2 us a call, scipy
#: 130 us (its sparse-matrix set-up) and the numpy hooking this replaced 17.6 us; with that
#: hooking in its place the closed loop at 8 robots ran 1.21-1.31x slower (hrsf-hardcoded 85.6
#: against 105.1 us a tick). At 182 edges 0.04 ms against scipy's 0.14, at 1,047 edges 0.14
#: against 0.17, at 15,640 edges 2.5 ms against 0.55.
PYTHON_EDGES_MAX = 512


def components_lists(n: int, i: list[int], j: list[int]) -> list[int]:
    """`components` for edges held as Python lists, by union-find: every root is hooked under
    the smaller root, so each root is its component's smallest node, and labels come out
    numbered in order of it, as `components` numbers them. The plain-Python twin of scipy's
    connected_components: it pays for small swarms (see PYTHON_EDGES_MAX)."""
    # (past 257 nodes from the int table: list(range(n)) would make a new int for each node above 256)
    parent: list[int] = list(range(n)) if n <= 257 else int_objects(n)[:n].tolist()
    for a, b in zip(i, j):
        while parent[a] != a:
            a = parent[a]
        while parent[b] != b:
            b = parent[b]
        if a < b:
            parent[b] = a
        elif b < a:
            parent[a] = b
    labels = [0] * n
    count = 0
    for k in range(n):
        root = parent[k]
        if root == k:
            labels[k] = count
            count += 1
        else:
            while parent[root] != root:
                root = parent[root]
            labels[k] = labels[root]
    return labels


def components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Connected-component label per node, int64 [n], for the undirected edges (i, j).

    Labels are canonical: 0, 1, 2, ... in order of each component's smallest node index, so the
    same graph always gets the same labels whatever order its edges came in. Up to
    PYTHON_EDGES_MAX edges by `components_lists`, beyond by
    `scipy.sparse.csgraph.connected_components`, renumbered canonically.
    """
    n = int(n)
    if n <= 0:
        return _EMPTY_I.copy()
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    if i.shape[0] == 0:
        return np.arange(n, dtype=np.int64)
    if i.shape[0] <= PYTHON_EDGES_MAX:
        return np.array(components_lists(n, i.tolist(), j.tolist()), dtype=np.int64)
    # here, not at import: small swarms never need scipy.sparse
    from scipy.sparse import coo_array  # type: ignore[import-untyped]
    from scipy.sparse.csgraph import connected_components  # type: ignore[import-untyped]

    graph = coo_array((np.ones(i.shape[0], dtype=np.int8), (i, j)), shape=(n, n))
    count, labels = connected_components(graph, directed=False)
    # scipy numbers components as its search meets them, which its documentation does not
    # promise to be by smallest node: renumber by each component's smallest node.
    low = np.full(count, n, dtype=np.int64)
    np.minimum.at(low, labels, np.arange(n, dtype=np.int64))
    rank = np.empty(count, dtype=np.int64)
    rank[np.argsort(low)] = np.arange(count, dtype=np.int64)
    return rank[labels]
