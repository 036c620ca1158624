"""One sensor computation over K arenas of n robots each: K `SensorFrame`s, each the frame the
arena's own `SensorModel.frame` would build, bit for bit.

The arenas share their geometry and field (`simhost.batch` groups only such trials), so every
array operation of the single-arena numpy frame runs once over all K n robots: cosines and
sines, the floor readings, the contact bits, the neighbour search (every pair strictly within
an arena: blocks of robot indices, never across), range E (and the cluster labels of
numpy-style frames). Every float is computed by the same operation on the same operands as in
`simhost.sensors` (np.hypot of the same differences, the field's own `reading`, the same
comparisons), so the integers the HAL serves are those of a trial stepped alone; `tests/test_batch.py` checks the frames and the runs.

Each arena's frame then takes its part of the results in the style the single trial uses at
its size: up to `SensorModel.python_max` robots a plain-Python frame (lists of positions, pairs
and labels, which its metrics and coverage read; each per-robot list a slice of one list for
the batch), beyond a numpy one (pairs and labels as arrays). Cluster labels are global,
canonical over all K n robots (`simhost.spatial.components`, whose union-find is
`components_lists`), so arena k's run from the label of its robot 0, shifted to start at 0,
which is what the arena alone gets. For plain-Python frames range E and the labels are plain
loops over the batch's pairs (`_range_e`, `_clusters`: C when compiled), not numpy sorts: at
the paper's 8 robots an arena has a few pairs, and some twenty numpy calls a tick cost more
than the loops (frames() of recorded paper batches: 149 -> 130 us a tick of 15 arenas, CPU
time, best of 5, 3 interleaved rounds).

The frames built together share a `simhost.sensors.FrameBlock` (a copy of the positions and the
pairs): the first of them asked for Position F, or for the union's arc angles (the RL coverage,
the recorded metrics), computes every arena's in one numpy pass, the same integers and floats.

A plain-Python arena standing still (its x, y and heading the very bits of its last frame's)
gets that frame again, as its trial alone does (`SensorModel.still_frame` on the same
`sensors.pose_key`, laid out for all arenas in one buffer a tick); only the arenas that moved
are computed, together, or each alone (`SensorModel.frame`) when fewer than BATCH_FRAME_MIN
moved. In the paper's batches of 15 (ten hard-coded trials, which halt once whole, and five RL
ones), about 40% of the arena-ticks are still.

Must not import tools or firmware.
"""

from __future__ import annotations

import numpy as np

from simhost.sensors import (
    _FLOOR_ANGLES, _INT16_SORT_MAX, UINT16_MAX, FrameBlock, SensorFrame, SensorModel,
)
from simhost.spatial import BRUTE_FORCE_MAX, components, components_lists, pairs_among


#: With fewer arenas than this moving in a tick, each builds its own plain-Python frame: the
#: batched frame's fixed cost (some forty numpy calls, about 65 us) outweighs its gain per arena
#: (about 28 us alone against 7 batched at 8 robots; CPU time, best of 3 x 1,000 frames of real
#: positions: 1 arena 71 us batched against 27 alone, 2 72 against 55, 3 83 against 86).
BATCH_FRAME_MIN = 3


def _block_pairs(k: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every pair i < j inside each of k blocks of n indices, sorted by (i, j)."""
    a, b = np.triu_indices(n, k=1)
    off = (np.arange(k, dtype=np.int64) * n)[:, None]
    return (a[None, :] + off).ravel(), (b[None, :] + off).ravel()


def _range_e(n: int, count: int, il: list[int], jl: list[int], dl: list[float]) -> tuple[list[int], list[int], list[int], list[int]]:
    """Range E of `count` arenas of n robots from their close pairs (indices into all of them,
    each pair within an arena, sorted by (i, j)): nb_dist of every arena one after another,
    nb_start (within its arena's part), nb_count, and each arena's part of nb_dist
    [bounds[k], bounds[k + 1]); each arena's what `SensorModel._neighbors` makes. A robot's
    distances floored to whole mm, nearest first: flooring keeps their order and equal distances
    floor to equal integers, so the integers sorted (by insertion: a robot has a few) are its
    list whatever the order of ties (by index, there). Plain loops over ints: C when compiled,
    one call for the batch instead of some twenty numpy calls."""
    total = count * n
    nb_count = [0] * total
    for p in range(len(il)):
        a = il[p]
        b = jl[p]
        nb_count[a] = nb_count[a] + 1
        nb_count[b] = nb_count[b] + 1
    nb_start = [0] * total  # within the arena
    at = [0] * total  # where the robot's next entry goes in nb_dist
    bounds = [0] * (count + 1)
    pos = 0
    r = 0
    for k in range(count):
        base = pos
        for _ in range(n):
            nb_start[r] = pos - base
            at[r] = pos
            pos += nb_count[r]
            r += 1
        bounds[k + 1] = pos
    nb_dist = [0] * pos
    cap: int = UINT16_MAX
    for p in range(len(il)):
        q = int(dl[p])  # d >= 0: truncation is the floor
        if q > cap:
            q = cap
        # The pair's two ends, i then j, each inserted into its robot's run: written out twice,
        # since a loop over (i, j) would build a tuple a pair in this compiled hot loop.
        a = il[p]
        lo = bounds[a // n] + nb_start[a]
        e = at[a]
        at[a] = e + 1
        while e > lo and nb_dist[e - 1] > q:
            nb_dist[e] = nb_dist[e - 1]
            e -= 1
        nb_dist[e] = q
        b = jl[p]
        lo = bounds[b // n] + nb_start[b]
        e = at[b]
        at[b] = e + 1
        while e > lo and nb_dist[e - 1] > q:
            nb_dist[e] = nb_dist[e - 1]
            e -= 1
        nb_dist[e] = q
    return nb_dist, nb_start, nb_count, bounds


def _clusters(n: int, count: int, il: list[int], jl: list[int]) -> tuple[list[int], list[int]]:
    """Each robot's cluster label within its arena and its cluster's size, for `count` arenas of
    n robots (pairs as in `_range_e`): `components_lists` over them all, whose labels are
    canonical (numbered in order of each cluster's smallest robot), so arena k's are its own
    canonical labels (`sensors.clusters_py`'s, alone) shifted by the label of its robot 0."""
    total = count * n
    labels = components_lists(total, il, jl)
    sizes = [0] * total
    for lab in labels:
        sizes[lab] = sizes[lab] + 1
    size = [0] * total
    local = [0] * total
    r = 0
    for _ in range(count):
        base = labels[r]
        for _ in range(n):
            lab = labels[r]
            local[r] = lab - base
            size[r] = sizes[lab]
            r += 1
    return local, size


class BatchSensors:
    """Frames for K arenas of `n` robots, one `SensorModel` each (equal geometry and field)."""

    def __init__(self, models: list[SensorModel], n: int) -> None:
        self.models = list(models)
        self.k = len(self.models)
        self.n = int(n)
        m = self.models[0]
        self.model = m
        self.py_style = self.n <= m.python_max
        self.reach = 2.0 * m.robot_radius_mm + m.contact_range_mm  # (SensorModel._obstacle's)
        self._brute = self.n <= BRUTE_FORCE_MAX
        if self._brute:
            # Every arena's pairs in one block after another: the first m arenas' pairs are the
            # first m blocks, whichever arenas those m are this tick.
            self._a, self._b = _block_pairs(self.k, self.n)
            self._per_arena = len(self._a) // self.k if self.k else 0
        self._first = np.arange(self.k, dtype=np.int64) * self.n  # each arena's robot 0
        self._arena = np.repeat(np.arange(self.k, dtype=np.int64), self.n)  # each robot's arena
        self._rows = np.arange(self.k * self.n, dtype=np.int64).reshape(self.k, self.n)
        # Every arena's pose_key in one row of one buffer: x, y robot by robot, then the headings.
        keys = np.zeros((self.k, 3 * self.n), dtype=np.float64)
        self._key_xy = keys[:, : 2 * self.n].reshape(self.k, self.n, 2)
        self._key_h = keys[:, 2 * self.n :]
        self._key_rows = list(keys)

    def pairs(self, xy: np.ndarray, models: list[SensorModel] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Close pairs (d < 2 r_c; indices into `xy`, i < j, sorted) strictly within each arena of
        `xy` (the arenas of `models`, default all, in blocks of n robots): close_pairs' direct
        check over every arena's own pairs, or each arena's own search."""
        radius = 2.0 * self.model.r_c
        models = self.models if models is None else models
        n = self.n
        if self._brute:
            c = len(models) * self._per_arena
            return pairs_among(xy, radius, self._a[:c], self._b[:c])
        out_i, out_j, out_d = [], [], []
        for q, model in enumerate(models):
            s = q * n
            i, j, d = model.pairs(xy[s : s + n])
            out_i.append(i + s)
            out_j.append(j + s)
            out_d.append(d)
        return np.concatenate(out_i), np.concatenate(out_j), np.concatenate(out_d)

    def _contacts(self, xy, cos, sin, i, j, d, models: list[SensorModel]) -> np.ndarray:
        """Contact bits D of every robot: `SensorModel._obstacle` over all arenas at once (it is
        vectorized per robot and takes the pairs it is given, all within arenas), or arena by
        arena where its contact reach exceeds 2 r_c and it searches pairs of its own."""
        m = self.model
        if self.reach <= 2.0 * m.r_c:
            return m._obstacle(xy, cos, sin, i, j, d)
        n = self.n
        return np.concatenate([model._obstacle(xy[s : s + n], cos[s : s + n], sin[s : s + n], i, j, d)
                               for model, s in zip(models, range(0, len(models) * n, n))])

    def frames(self, xy: np.ndarray, heading: np.ndarray) -> list[SensorFrame]:
        """The K frames for robots at `xy` [K n, 2] with `heading` [K n], arena by arena.

        With plain-Python frames, an arena whose x, y and heading have the bits of its last
        frame's gets that frame again (`SensorModel.still_frame`, as its trial alone does); the
        others are computed together, or each alone when fewer than BATCH_FRAME_MIN moved."""
        if not self.py_style:
            return self._build(self.models, xy, heading)
        k_, n = self.k, self.n
        np.copyto(self._key_xy, xy.reshape(k_, n, 2))
        np.copyto(self._key_h, heading.reshape(k_, n))
        out: list = [None] * k_
        moving: list[int] = []
        keys = []
        models = self.models
        for k, (model, row) in enumerate(zip(models, self._key_rows)):
            key = row.tobytes()  # pose_key(xy[s:e], heading[s:e]): the same bytes
            still = model.still_frame(key)
            if still is None:
                moving.append(k)
                keys.append(key)
            else:
                out[k] = still
        if not moving:
            return out
        if len(moving) < BATCH_FRAME_MIN:
            for k in moving:
                s = k * n
                out[k] = models[k].frame(xy[s : s + n], heading[s : s + n])
            return out
        if len(moving) == k_:
            built = self._build(models, xy, heading)
        else:
            rows = self._rows[moving].ravel()
            built = self._build([models[k] for k in moving], xy[rows], heading[rows])
        for k, key, f in zip(moving, keys, built):
            models[k].keep_frame(key, f)
            out[k] = f
        return out

    def _frames_py(self, models: list[SensorModel], xy: np.ndarray, heading: np.ndarray, floor: list,
                   obstacle: list, i: np.ndarray, j: np.ndarray, d: np.ndarray) -> list[SensorFrame]:
        """The plain-Python frames of `_build`, from the batch's readings and close pairs: range E
        (`_range_e`) and the clusters (`_clusters`) by plain loops over the batch's pairs, C when
        compiled, instead of numpy's per-call cost; each arena's pairs in local indices, the
        lists its metrics and coverage read."""
        n = self.n
        count = len(models)
        il: list[int] = i.tolist()
        jl: list[int] = j.tolist()
        dl: list[float] = d.tolist()
        xs = xy[:, 0].reshape(count, n).tolist()
        ys = xy[:, 1].reshape(count, n).tolist()
        nb_dist, nb_start, nb_count, edges = _range_e(n, count, il, jl, dl)
        labels, sizes = _clusters(n, count, il, jl)
        views = list(xy.reshape(count, n, 2))  # each arena's xy[s:e], in one call
        bounds = [0] * (count + 1)  # each arena's pairs: [bounds[k], bounds[k + 1]), filled below
        # Position F and the union's arc angles of them all, when first asked.
        block = FrameBlock(xy.copy(), heading.copy(), n, (i, j, d), bounds)
        out: list[SensorFrame] = []
        new = SensorFrame.__new__
        m = len(il)
        p = 0
        for k, model in enumerate(models):
            s = k * n
            e = s + n
            p0 = p
            pi: list[int] = []
            pj: list[int] = []
            while p < m and il[p] < e:  # (pairs sorted by i: arena after arena)
                pi.append(il[p] - s)
                pj.append(jl[p] - s)
                p += 1
            bounds[k + 1] = p
            f = new(SensorFrame)  # every slot set below (SensorFrame.__init__'s, for this frame)
            f._model = model
            f.xy = views[k]
            f.floor = floor[3 * s : 3 * e]
            f.obstacle = obstacle[k]
            f.nb_dist = nb_dist[edges[k] : edges[k + 1]]
            f.nb_start = nb_start[s:e]
            f.nb_count = nb_count[s:e]
            f._label_list = labels[s:e]
            f.cluster_size = sizes[s:e]
            f._labels = None
            f._pose = None
            f._pose_src = (block, k)
            f._xy_lists = (xs[k], ys[k])
            f._pairs = None
            f._pair_lists = (pi, pj, dl[p0:p])
            f._coverage = None
            f.contrib = None
            f._metrics = None
            out.append(f)
        return out

    def _build(self, models: list[SensorModel], xy: np.ndarray, heading: np.ndarray) -> list[SensorFrame]:
        """The frames of the arenas of `models`, whose robots are `xy`, `heading` in blocks of n."""
        m = self.model
        n = self.n
        count = len(models)
        total = count * n
        ang = heading[:, None] + _FLOOR_ANGLES
        cos = np.cos(ang)
        sin = np.sin(ang)
        rd = m._floor_readings(xy, cos, sin)
        floor = rd.ravel().tolist()
        i, j, d = self.pairs(xy, models)
        obstacle = self._contacts(xy, cos[:, 1:3], sin[:, 1:3], i, j, d, models).reshape(count, n).tolist()
        if self.py_style:
            return self._frames_py(models, xy, heading, floor, obstacle, i, j, d)
        first = self._first[:count]
        arena = self._arena[:total]

        # Range E, as SensorModel._neighbors with sorted pairs: by robot, nearest first, ties by index.
        dd = np.concatenate([d, d])
        src = np.concatenate([j, i])
        o = np.argsort(dd, kind="stable")
        by = src[o]
        if total <= _INT16_SORT_MAX:  # a radix sort: the same order (SensorModel._neighbors)
            by = by.astype(np.int16)
        order = o[np.argsort(by, kind="stable")]
        counts = np.bincount(src, minlength=total)
        starts = np.cumsum(counts) - counts
        near = dd[order]
        if 2.0 * m.r_c > UINT16_MAX:
            np.minimum(near, UINT16_MAX, out=near)
        nb_dist = near.astype(np.int64).tolist()
        arena_start = starts[first]  # each arena's first entry in nb_dist
        nb_start = (starts - arena_start[arena]).reshape(count, n).tolist()
        nb_count = counts.reshape(count, n).tolist()
        edge_bounds = np.append(arena_start, len(nb_dist)).tolist()

        # Each arena's pairs, in local indices.
        pair_bounds = np.searchsorted(i, np.append(first, total)).tolist()
        # Position F and the union's arc angles of them all, when first asked.
        block = FrameBlock(xy.copy(), heading.copy(), n, (i, j, d), pair_bounds)
        off = arena[i] * n
        li = i - off
        lj = j - off
        out = []
        new = SensorFrame.__new__
        labels = components(total, i, j)
        sizes = np.bincount(labels, minlength=1)
        cluster_size = sizes[labels].reshape(count, n).tolist()
        local = labels - labels[first][arena]
        for k, model in enumerate(models):
            s = k * n
            e = s + n
            p0, p1 = pair_bounds[k], pair_bounds[k + 1]
            f = new(SensorFrame)
            f._model = model
            f.xy = xy[s:e]
            f.floor = floor[3 * s : 3 * e]
            f.obstacle = obstacle[k]
            f.nb_dist = nb_dist[edge_bounds[k] : edge_bounds[k + 1]]
            f.nb_start = nb_start[k]
            f.nb_count = nb_count[k]
            f.cluster_size = cluster_size[k]
            f._labels = local[s:e]
            f._label_list = None
            f._pose = None
            f._pose_src = (block, k)
            f._xy_lists = None
            f._pairs = (li[p0:p1], lj[p0:p1], d[p0:p1])
            f._pair_lists = None
            f._coverage = None
            f.contrib = None
            f._metrics = None
            out.append(f)
        return out
