"""Per-frame coverage metrics of a swarm of equal coverage discs, and the per-trial time helpers.

Holds the lens overlap fraction, the exact union area of discs (boundary-arc method, per disc,
so a cluster's union is a sum over its members), the per-frame metric record written to the
trial CSV (`METRIC_COLUMNS`), and time to one cluster / to a cluster that stays whole.

Every disc has the same radius r: the lens formula, the coverage test of an arc and the
coincident-disc rule below all rely on it. Unequal radii are not supported.

Compiled by `make compiled` (tools/compiled.py, simhost/firmware_path.HOST_MODULES) for the fast
path, as written: its plain-Python union of discs and metrics then runs as C, the same floats bit for bit (the C is
built with -ffp-contract=off; numpy's calls stay numpy's); tests/test_compiled.py reruns its tests
interpreted.

Imports numpy and `simhost.spatial` only. It must not import `tools` (the arrows run
tools -> simhost). The firmware keeps its own integer lens table; this module is float64 host
geometry and is never flashed.

Module above 400 lines: the exact union and the per-frame record each come twice, in numpy and
in plain Python for small swarms (which pays at the paper's 8 robots: see PYTHON_MAX), kept side
by side because the two must stay equal bit for bit.
"""

from __future__ import annotations

import math
from typing import Any, Final

import numpy as np

from simhost.spatial import close_pairs, components

__all__ = [
    "GOOD_OVERLAP",
    "METRIC_COLUMNS",
    "lens_area",
    "lens_fraction",
    "union_area_per_disc",
    "cluster_union",
    "largest_cluster_mask",
    "frame_metrics",
    "frame_metrics_from_pairs",
    "time_to_one_cluster",
    "time_to_stable_cluster",
]

GOOD_OVERLAP: float = 0.02
"""A pair is 'good' when its lens fraction is at most this (2% of one disc)."""

METRIC_COLUMNS: tuple[str, ...] = (
    "tick",
    "clusters",
    "largest",
    "union_largest",
    "union_all",
    "aabb_largest",
    "max_overlap",
    "pairs_over_2pct",
    "lcn_ratio",
)
"""CSV header order; frame_metrics returns every column but `tick`, which the caller adds."""

_TWO_PI = 2.0 * math.pi
#: Up to this many discs, `union_area_per_disc` and `frame_metrics_from_pairs` work in plain
#: Python (`union_area_lists`, `frame_metrics_lists`: bit for bit the same results as numpy's
#: path). Measured at 8 robots, the paper's size (CPU time, best of 9 over 1,204 frames of real
#: runs, 2-core Xeon, numpy 2.4): the union 19.1 us a call against 64.7 us in numpy, the frame's
#: metrics 36.2 against 60.0 us. Callers with arrays at that size: the training rewards
#: (`simhost.training.robot_rewards`, every recorded frame) and sensor frames of 21 to 48
#: robots; the 8-robot closed loop calls the list functions directly (see `simhost.sensors`).
PYTHON_MAX = 48


def _libm_trig() -> bool:
    """Whether numpy's float64 sin and cos give math.sin's and math.cos's bits: numpy 2.x calls
    the C library's sin and cos element by element (its SIMD float64 sin and cos are disabled,
    numpy PR 23925), as math does. Probed on 4,097 angles over [0, 2 pi] and its ends; a SIMD
    version (as numpy's arctan2 and arccos are here: 8-9% of random inputs differ from math's in
    the last bits) would differ on hundreds of them, and then numpy's stay in use."""
    t = np.linspace(0.0, _TWO_PI, 4097)
    t[1:-1] += np.sin(np.arange(4095.0)) * 1e-4  # off the grid, so the bits are not all tidy
    tl = t.tolist()
    return (np.sin(t).tolist() == [math.sin(v) for v in tl]) and (np.cos(t).tolist() == [math.cos(v) for v in tl])


#: math.sin and math.cos are numpy's, bit for bit (`_libm_trig`): the union of discs then takes
#: its sines and cosines from math, without building arrays.
LIBM_TRIG: Final = _libm_trig()
# Relative tolerance under which two cluster unions count as equal for tie-breaking: per-disc
# contributions are taken about the origin, so two congruent clusters in different places can
# differ in their last bits, and the tie must then go to the smaller robot index, not to noise.
_UNION_TIE_RTOL = 1e-9


def _coerce(xy, r, i, j, d):
    """The arrays of a frame's discs and close pairs, as the dtypes every function here expects."""
    return (np.asarray(xy, dtype=np.float64).reshape(-1, 2), float(r), np.asarray(i, dtype=np.int64),
            np.asarray(j, dtype=np.int64), np.asarray(d, dtype=np.float64))


def lens_fraction(d: np.ndarray | float, r: float) -> np.ndarray:
    """Overlap of two discs of radius r at centre distance d, as a fraction of one disc.

    lens area / (pi r^2), with lens area = 2 r^2 acos(d/2r) - (d/2) sqrt(4 r^2 - d^2):
    1 at d = 0, falling to 0 at d = 2r and staying 0 beyond. Vectorized over d.
    """
    d = np.asarray(d, dtype=np.float64)
    # Written in x = d/2r so the 1 at d = 0 and the 0 at d = 2r come out exact.
    # x >= 0 (or NaN, which both keep): clip's lower bound does nothing, and np.minimum is
    # the upper one without np.clip's Python-level wrapper
    x = np.minimum(np.abs(d) / (2.0 * float(r)), 1.0)
    return (2.0 / math.pi) * (np.arccos(x) - x * np.sqrt(1.0 - x * x))


def lens_area(d: np.ndarray | float, r: float) -> np.ndarray:
    """Area of the lens two discs of radius r make at centre distance d (0 for d >= 2r)."""
    return lens_fraction(d, r) * (math.pi * float(r) * float(r))


def union_area_per_disc(
    xy: np.ndarray, r: float, i: np.ndarray, j: np.ndarray, d: np.ndarray
) -> np.ndarray:
    """Each disc's share of the exact union area, float64 [N] (mm^2 for mm inputs).

    Green's theorem over the union's boundary: an arc [t1, t2] of disc c's circle that no other
    disc covers adds r^2/2 (t2 - t1) + r/2 [cx (sin t2 - sin t1) - cy (cos t2 - cos t1)].
    Summed over a connected component this is that component's union area (holes come out
    right, their arcs run the other way round); summed over all discs, the union of all.
    A single share is taken about the origin and can be negative; only sums mean anything.

    (i, j, d) are the close pairs from close_pairs(xy, 2 r); pairs with d >= 2 r are ignored.
    Coincident discs (d == 0): the higher index is fully covered (share 0) and covers nothing,
    since its circle is the lower one's and would otherwise count that boundary twice.

    Up to PYTHON_MAX discs the work is done in plain Python (see `_union_area_py`); the result
    is the same, bit for bit.
    """
    xy, r, i, j, d = _coerce(xy, r, i, j, d)
    if xy.shape[0] <= PYTHON_MAX:
        return _union_area_py(xy, r, i, j, d)
    return _union_area_np(xy, r, i, j, d)


def _union_area_np(xy: np.ndarray, r: float, i: np.ndarray, j: np.ndarray, d: np.ndarray) -> np.ndarray:
    """union_area_per_disc in numpy, for any number of discs."""
    n = xy.shape[0]
    out = np.empty(n, dtype=np.float64)
    out.fill(math.pi * r * r)
    if n == 0:
        return out

    # (Methods rather than numpy's Python-level wrappers, and the pairs filtered only when a
    # pair is as far as 2r or coincident: a frame's pairs never are, and the filtering is a
    # dozen numpy calls of the hundred this takes, each a microsecond at a 512-robot record.)
    if not ((d < 2.0 * r).all() and (d != 0.0).all()):
        near = d < 2.0 * r
        i, j, d = i[near], j[near], d[near]
        hidden = np.zeros(n, dtype=bool)
        same = d == 0.0
        hidden[np.maximum(i[same], j[same])] = True
        live = ~same & ~hidden[i] & ~hidden[j]
        i, j, d = i[live], j[live], d[live]
        out[hidden] = 0.0
    if i.shape[0] == 0:
        return out

    # Each pair covers an arc of half-width alpha on both circles, centred on the direction of
    # the other centre; the two directions are computed separately so each is exact.
    dx = xy[j, 0] - xy[i, 0]
    dy = xy[j, 1] - xy[i, 1]
    alpha = np.arccos(np.clip(d / (2.0 * r), 0.0, 1.0))
    owner = np.concatenate((i, j))
    phi = np.mod(np.concatenate((np.arctan2(dy, dx), np.arctan2(-dy, -dx))), _TWO_PI)
    half = np.concatenate((alpha, alpha))
    lo = phi - half
    hi = phi + half

    # An arc crossing 0 (or 2 pi) becomes two pieces inside [0, 2 pi]; at most one end can cross
    # because alpha <= pi/2.
    under = lo < 0.0
    over = hi > _TWO_PI
    start = np.concatenate((np.maximum(lo, 0.0), lo[under] + _TWO_PI, np.zeros(int(over.sum()))))
    end = np.concatenate(
        (np.minimum(hi, _TWO_PI), np.full(int(under.sum()), _TWO_PI), hi[over] - _TWO_PI)
    )
    disc = np.concatenate((owner, owner[under], owner[over]))

    # Sort by (disc, start) through one float argsort and one argsort of unique int64 keys:
    # np.lexsort does the same job several times slower at tens of thousands of pieces.
    # Pieces with equal starts on one disc may come in either order; the arcs come out the same.
    m = start.shape[0]
    start_rank = np.empty(m, dtype=np.int64)
    start_rank[start.argsort()] = np.arange(m, dtype=np.int64)
    disc_m = disc * m
    order = (disc_m + start_rank).argsort()
    start, end, disc, disc_m = start[order], end[order], disc[order], disc_m[order]

    # Running maximum of the arc ends within each disc, in one global accumulate: the key
    # disc * m + (rank of end) is ordered by disc first, and as integers it stays exact, where
    # adding 10 * disc to a float angle would round away low bits at thousands of discs.
    end_order = end.argsort()
    end_rank = np.empty(m, dtype=np.int64)
    end_rank[end_order] = np.arange(m, dtype=np.int64)
    end_rank += disc_m
    key = np.maximum.accumulate(end_rank)
    key -= disc_m
    reach = end[end_order[key]]

    first = np.empty(m, dtype=bool)
    first[0] = True
    np.not_equal(disc[1:], disc[:-1], out=first[1:])
    last = np.empty(m, dtype=bool)
    last[-1] = True
    last[:-1] = first[1:]

    # Uncovered arcs: before a disc's first piece, between a piece and everything before it,
    # and after the furthest reach up to 2 pi.
    gap_before = np.empty(m, dtype=np.float64)
    gap_before[1:] = reach[:-1]
    gap_before[first] = 0.0
    open_mid = start > gap_before
    t1 = np.concatenate((gap_before[open_mid], reach[last]))
    t2 = np.concatenate((start[open_mid], np.full(int(last.sum()), _TWO_PI)))
    arc_disc = np.concatenate((disc[open_mid], disc[last]))
    keep = t2 > t1
    t1, t2, arc_disc = t1[keep], t2[keep], arc_disc[keep]

    cx = xy[arc_disc, 0]
    cy = xy[arc_disc, 1]
    share = 0.5 * r * r * (t2 - t1) + 0.5 * r * (
        cx * (np.sin(t2) - np.sin(t1)) - cy * (np.cos(t2) - np.cos(t1))
    )
    covered = np.zeros(n, dtype=bool)
    covered[disc] = True
    out[covered] = 0.0
    out += np.bincount(arc_disc, weights=share, minlength=n)
    return out


def _union_area_py(xy: np.ndarray, r: float, i: np.ndarray, j: np.ndarray, d: np.ndarray) -> np.ndarray:
    """union_area_per_disc in plain Python for a few discs (see `union_area_lists`)."""
    return np.array(union_area_lists(xy[:, 0].tolist(), xy[:, 1].tolist(), r, i.tolist(), j.tolist(), d.tolist()),
                    dtype=np.float64)


def union_area_lists(
    xs: list[float], ys: list[float], r: float, i: list[int], j: list[int], d: list[float],
    arcs: tuple[list[float], list[float]] | None = None,
) -> list[float]:
    """union_area_per_disc for discs and close pairs held as Python lists, in plain Python:
    numpy's cost per call (some eighty calls) outweighs the work for a few discs.

    Kept because it pays at the paper's size: 17.1 us a call at 8 robots against 64.7 us for
    `_union_area_np` (CPU time, best of 9 over 1,204 frames of real runs, 2-core Xeon, numpy
    2.4); the closed loop of the RL controllers, which ask for the coverage every tick, runs
    1.16x (hrsf-rl) and 1.22x (lrsf-rl) slower with `_union_area_np` in its place (92.1 against
    106.9 us a tick, 108.6 against 132.3; the hard-coded ones, metrics only, 1.01-1.02x).

    The same floats as the numpy path, bit for bit: arccos and arctan2 still come from numpy,
    on arrays of the same values, sin and cos from math where they are numpy's (`LIBM_TRIG`),
    else from numpy; the wrap to [0, 2 pi) is numpy's mod written out for arctan2's range
    [-pi, pi] (fmod is the identity there: p, p + 2 pi below 0, +0.0 at a zero); the rest is
    +, -, *, / and comparisons in the same order, and the shares are summed per disc in the order np.bincount sums them (arc by arc:
    the uncovered gaps in order of their start, then the last one up to 2 pi).

    Disc by disc, without tuples, and with math's sin and cos, it took 3.7 us a call against
    9.3 us (sorted tuples of pieces, sin and cos of arrays; compiled, CPU time, best of 9 over
    6,769 coverage frames of the paper experiment's first 1,000 ticks, interleaved, 2-core Xeon).

    :param arcs: (phi, alpha) of the pairs as given, made for many frames at once
        (`simhost.sensors.FrameBlock.arcs`): phi each pair's direction from i to j, then from j to
        i (numpy's arctan2; wrapped to [0, 2 pi) here, as numpy's mod does it), alpha arccos(d /
        2r) clipped to 1, each what numpy gives here; used when every pair is live (d < 2r, none
        coincident), else computed here as without.
    """
    r = float(r)
    n = len(xs)
    out = [math.pi * r * r] * n
    two_r = 2.0 * r
    clean = True  # every pair live: none as far as 2r apart, none coincident
    for dd in d:
        if not dd < two_r or dd == 0.0:
            clean = False
            break
    if clean and arcs is not None:  # the angles are these pairs'
        phi = arcs[0]
        alpha = arcs[1]
        owner = i + j
    else:
        live = [(a, b, dd) for a, b, dd in zip(i, j, d) if dd < two_r]
        if any(dd == 0.0 for _, _, dd in live):
            hidden = [False] * n
            for a, b, dd in live:
                if dd == 0.0:
                    hidden[a if a > b else b] = True
            live = [(a, b, dd) for a, b, dd in live if dd != 0.0 and not hidden[a] and not hidden[b]]
            for k in range(n):
                if hidden[k]:
                    out[k] = 0.0
        if not live:
            return out
        dx: list[float] = []
        dy: list[float] = []
        q: list[float] = []
        owner = []
        other: list[int] = []
        for a, b, dd in live:
            dx.append(xs[b] - xs[a])
            dy.append(ys[b] - ys[a])
            v = dd / two_r
            q.append(0.0 if v < 0.0 else (1.0 if v > 1.0 else v))
            owner.append(a)
            other.append(b)
        # Both directions of every pair in one arctan2 call (negation is exact).
        phi = np.arctan2(np.array(dy + [-v for v in dy]), np.array(dx + [-v for v in dx])).tolist()
        alpha = np.arccos(np.array(q)).tolist()
        owner += other
    if not owner:
        return out

    # Disc by disc, its pieces sorted by start (an insertion sort: a disc has a few), then the
    # uncovered gaps between them: as numpy's sort by (disc, start) and its running reach.
    # Pieces with equal starts may come in any order: only the first of them can open a gap,
    # and the gap is the same. An arc over 0 (or 2 pi) is two pieces inside [0, 2 pi], as in
    # numpy (alpha <= pi/2: only one end can cross).
    two_pi = _TWO_PI
    half_count = len(alpha)
    arc_count = len(owner)
    st = [0.0] * (2 * arc_count)  # the pieces of the disc at hand, by start
    en = [0.0] * (2 * arc_count)
    t1: list[float] = []
    t2: list[float] = []
    arc_disc: list[int] = []
    covered = [False] * n
    for c in range(n):
        count = 0
        for k in range(arc_count):
            if owner[k] != c:
                continue
            p = phi[k]  # in [-pi, pi]: numpy's mod 2 pi is p, p + 2 pi below 0, and +0.0 at either zero
            if p < 0.0:
                p += two_pi
            elif p == 0.0:
                p = 0.0
            h = alpha[k if k < half_count else k - half_count]
            lo = p - h
            hi = p + h
            if lo < 0.0:
                count = _insert_piece(st, en, count, 0.0, hi if hi < two_pi else two_pi)
                count = _insert_piece(st, en, count, lo + two_pi, two_pi)
            elif hi > two_pi:
                count = _insert_piece(st, en, count, lo, two_pi)
                count = _insert_piece(st, en, count, 0.0, hi - two_pi)
            else:
                count = _insert_piece(st, en, count, lo, hi)
        if count == 0:
            continue
        covered[c] = True
        gap = 0.0
        reach = en[0]
        for m in range(count):
            start = st[m]
            if m > 0:
                gap = reach
                end = en[m]
                if end > reach:
                    reach = end
            if start > gap:
                t1.append(gap)
                t2.append(start)
                arc_disc.append(c)
        if two_pi > reach:
            t1.append(reach)
            t2.append(two_pi)
            arc_disc.append(c)

    # Each disc's shares in the order numpy's bincount sums them: its gaps by start, then the last.
    acc = [0.0] * n
    if arc_disc:
        m = len(t1)
        hr2 = 0.5 * r * r
        hr = 0.5 * r
        if LIBM_TRIG:  # numpy's sin and cos are these: no arrays
            for k in range(m):
                c = arc_disc[k]
                ta = t1[k]
                tb = t2[k]
                acc[c] += hr2 * (tb - ta) + hr * (xs[c] * (math.sin(tb) - math.sin(ta)) - ys[c] * (math.cos(tb) - math.cos(ta)))
        else:
            t = np.array(t1 + t2)
            sn = np.sin(t).tolist()
            cs = np.cos(t).tolist()
            for k in range(m):
                c = arc_disc[k]
                acc[c] += hr2 * (t2[k] - t1[k]) + hr * (xs[c] * (sn[m + k] - sn[k]) - ys[c] * (cs[m + k] - cs[k]))
    for k in range(n):
        out[k] = (0.0 if covered[k] else out[k]) + acc[k]
    return out


def _insert_piece(st: list[float], en: list[float], count: int, start: float, end: float) -> int:
    """Put the piece [start, end] into st, en (the first `count` sorted by start); the new count."""
    k = count
    while k > 0 and st[k - 1] > start:
        st[k] = st[k - 1]
        en[k] = en[k - 1]
        k -= 1
    st[k] = start
    en[k] = end
    return count + 1


def cluster_union(labels: np.ndarray, contrib: np.ndarray) -> np.ndarray:
    """Union area per cluster label, float64 [labels.max() + 1], from union_area_per_disc."""
    labels = np.asarray(labels, dtype=np.int64)
    if labels.shape[0] == 0:
        return np.zeros(0, dtype=np.float64)
    weights = np.asarray(contrib, dtype=np.float64)
    return np.bincount(labels, weights=weights, minlength=int(labels.max()) + 1)


def largest_cluster_label(labels: np.ndarray, contrib: np.ndarray) -> int:
    """The largest cluster's label: most robots, then larger union, then smallest robot index.

    Unions within a relative 1e-9 of each other count as equal (see _UNION_TIE_RTOL). Returns -1
    for an empty swarm.
    """
    labels = np.asarray(labels, dtype=np.int64)
    if labels.shape[0] == 0:
        return -1
    return _largest_label(labels, cluster_union(labels, contrib))


def _largest_label(labels: np.ndarray, union: np.ndarray) -> int:
    """`largest_cluster_label` given the union per label (`cluster_union`), labels non-empty."""
    n = labels.shape[0]
    k = union.shape[0]
    size = np.bincount(labels, minlength=k)
    low = np.full(k, n, dtype=np.int64)
    np.minimum.at(low, labels, np.arange(n, dtype=np.int64))
    best = size == size.max()
    top = union[best].max()
    best &= union >= top - _UNION_TIE_RTOL * abs(top)
    candidates = best.nonzero()[0]
    return int(candidates[low[candidates].argmin()])


def largest_cluster_mask(labels: np.ndarray, contrib: np.ndarray) -> np.ndarray:
    """Bool [N]: the robots of the largest cluster (ties as in largest_cluster_label)."""
    labels = np.asarray(labels, dtype=np.int64)
    return labels == largest_cluster_label(labels, contrib)


def frame_metrics_from_pairs(
    xy: np.ndarray,
    r: float,
    i: np.ndarray,
    j: np.ndarray,
    d: np.ndarray,
    *,
    labels: np.ndarray | None = None,
    contrib: np.ndarray | None = None,
) -> dict[str, Any]:
    """frame_metrics for callers that already hold the close pairs (d < 2 r) of this frame.

    labels (from components) and contrib (from union_area_per_disc) may be passed too, when the
    tracker has computed them this tick; they must belong to the same xy, r and pairs.
    """
    xy, r, i, j, d = _coerce(xy, r, i, j, d)
    n = xy.shape[0]
    if n <= PYTHON_MAX:
        return _frame_metrics_py(xy, r, i, j, d, labels, contrib)
    return _frame_metrics_np(xy, r, i, j, d, labels, contrib)


def _frame_metrics_np(xy, r, i, j, d, labels, contrib) -> dict[str, Any]:
    n = xy.shape[0]
    near = d < 2.0 * r
    if not near.all():
        i, j, d = i[near], j[near], d[near]
    if n == 0:
        return _empty_metrics()
    if labels is None:
        labels = components(n, i, j)
    if contrib is None:
        contrib = union_area_per_disc(xy, r, i, j, d)
    labels = np.asarray(labels, dtype=np.int64)
    union = cluster_union(labels, contrib)
    best = _largest_label(labels, union)
    mask = labels == best
    members = xy[mask]
    span = members.max(axis=0) - members.min(axis=0) + 2.0 * r
    frac = lens_fraction(d, r)
    union_largest = float(union[best])
    return {
        "clusters": int(union.shape[0]),
        "largest": int(mask.sum()),
        "union_largest": union_largest,
        "union_all": float(union.sum()),
        "aabb_largest": float(span[0] * span[1]),
        "max_overlap": float(frac.max()) if frac.shape[0] else 0.0,
        "pairs_over_2pct": int(np.count_nonzero(frac > GOOD_OVERLAP)),
        "lcn_ratio": union_largest / (n * math.pi * r * r),
    }


def _empty_metrics() -> dict[str, Any]:
    return {
        "clusters": 0, "largest": 0, "union_largest": 0.0, "union_all": 0.0,
        "aabb_largest": 0.0, "max_overlap": 0.0, "pairs_over_2pct": 0, "lcn_ratio": 0.0,
    }


def _frame_metrics_py(xy, r, i, j, d, labels, contrib) -> dict[str, Any]:
    """frame_metrics_from_pairs in plain Python for a few discs (see `frame_metrics_lists`)."""
    n = xy.shape[0]
    if n == 0:
        return _empty_metrics()
    near = d < 2.0 * r
    if not near.all():
        i, j, d = i[near], j[near], d[near]
    if labels is None:
        labels = components(n, i, j)
    return frame_metrics_lists(
        xy[:, 0].tolist(), xy[:, 1].tolist(), r, i.tolist(), j.tolist(), d.tolist(),
        np.asarray(labels, dtype=np.int64).tolist(),
        None if contrib is None else np.asarray(contrib, dtype=np.float64).tolist(),
    )


def frame_metrics_lists(
    xs: list[float],
    ys: list[float],
    r: float,
    i: list[int],
    j: list[int],
    d: list[float],
    labels: list[int],
    contrib: list[float] | None = None,
    arcs: tuple[list[float], list[float]] | None = None,
) -> dict[str, Any]:
    """frame_metrics_from_pairs for a frame held as Python lists (a small swarm's sensor
    frame): centres xs, ys, the close pairs (i, j, d) with d < 2 r, cluster labels, and the
    union shares if already computed. The same values bit for bit: sums per cluster in robot
    order (as np.bincount), the total as numpy's pairwise sum adds it (`_numpy_sum`), the lens
    fractions through numpy's arccos (sqrt is correctly rounded everywhere).

    Kept because it pays at the paper's size: 36.2 us a call at 8 robots against 60.0 us for
    `_frame_metrics_np` (CPU time, best of 9 over 1,204 frames, 2-core Xeon, numpy 2.4); with
    the numpy one in its place the closed loop (metrics every 10 ticks, as `lcn run`) runs
    1.07-1.09x slower (86.0 against 93.7 us a tick, hrsf-hardcoded). In plain loops, with the
    total summed without an array, it took 2.4 us a call against 5.8 given the union's shares,
    5.3 against 8.6 us with them to compute (compiled, CPU time, best of 9 over the 6,016
    recorded frames of the paper experiment's first 1,000 ticks, interleaved).

    `arcs`: as `union_area_lists` takes it (the pairs' half-angles are also the lens arccos)."""
    r = float(r)
    n = len(xs)
    if n == 0:
        return _empty_metrics()
    two_r = 2.0 * r
    far = False
    for dd in d:
        if dd >= two_r:
            far = True
            break
    if far:
        keep = [m for m, dd in enumerate(d) if dd < two_r]
        i = [i[m] for m in keep]
        j = [j[m] for m in keep]
        d = [d[m] for m in keep]
        arcs = None  # (made for every pair)
    con = union_area_lists(xs, ys, r, i, j, d, arcs) if contrib is None else contrib
    # Plain loops (no generators, no bound math.sqrt): compiled, each is C; max and min as
    # Python's (the first of equal values, compared with > and <).
    k = max(labels) + 1
    union = [0.0] * k
    size = [0] * k
    low = [n] * k
    for m in range(n):
        c = labels[m]
        union[c] += con[m]
        size[c] += 1
        if m < low[c]:
            low[c] = m
    # The largest cluster: most robots, then the larger union (within _UNION_TIE_RTOL), then
    # the smallest robot index (largest_cluster_label).
    big = max(size)
    top = 0.0
    seen = False
    for c in range(k):
        if size[c] == big and (not seen or union[c] > top):
            top = union[c]
            seen = True
    floor_ = top - _UNION_TIE_RTOL * abs(top)
    best = -1
    for c in range(k):
        if size[c] == big and union[c] >= floor_ and (best < 0 or low[c] < low[best]):
            best = c
    x_lo = x_hi = xs[low[best]]
    y_lo = y_hi = ys[low[best]]
    for m in range(low[best] + 1, n):
        if labels[m] == best:
            v = xs[m]
            if v > x_hi:
                x_hi = v
            if v < x_lo:
                x_lo = v
            v = ys[m]
            if v > y_hi:
                y_hi = v
            if v < y_lo:
                y_lo = v
    span_x = x_hi - x_lo + 2.0 * r
    span_y = y_hi - y_lo + 2.0 * r
    max_overlap = 0.0
    over = 0
    if d:
        # lens_fraction, term by term.
        q: list[float] = []
        for dd in d:
            v = abs(dd) / (2.0 * r)
            q.append(v if v < 1.0 else 1.0)
        # (d >= 0: alpha's arccos of the same clipped d / 2r)
        acos = arcs[1] if arcs is not None else np.arccos(np.array(q)).tolist()
        c2pi = 2.0 / math.pi
        for m in range(len(q)):
            v = q[m]
            f = c2pi * (acos[m] - v * math.sqrt(1.0 - v * v))
            if m == 0 or f > max_overlap:
                max_overlap = f
            if f > GOOD_OVERLAP:
                over += 1
    union_largest = union[best]
    return {
        "clusters": k,
        "largest": size[best],
        "union_largest": union_largest,
        "union_all": _numpy_sum(union),
        "aabb_largest": span_x * span_y,
        "max_overlap": max_overlap,
        "pairs_over_2pct": over,
        "lcn_ratio": union_largest / (n * math.pi * r * r),
    }


def _numpy_sum(v: list[float]) -> float:
    """np.array(v).sum(), bit for bit, without the array: numpy's pairwise sum of a float64
    array (plain up to 7 values, else eight running sums added as a tree, then the rest) added
    to its identity 0.0; numpy itself past 128 values, where its blocks begin."""
    n = len(v)
    if n > 128:
        return float(np.array(v).sum())
    if n < 8:
        s = 0.0
        for x in v:
            s += x
        return s
    r0, r1, r2, r3, r4, r5, r6, r7 = v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]
    k = 8
    while k + 8 <= n:
        r0 += v[k]
        r1 += v[k + 1]
        r2 += v[k + 2]
        r3 += v[k + 3]
        r4 += v[k + 4]
        r5 += v[k + 5]
        r6 += v[k + 6]
        r7 += v[k + 7]
        k += 8
    s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while k < n:
        s += v[k]
        k += 1
    return 0.0 + s


def frame_metrics(xy: np.ndarray, r: float) -> dict[str, Any]:
    """One frame's metrics for discs of radius r at centres xy ([N, 2]); keys as METRIC_COLUMNS
    without `tick`, values python int / float. Clusters are connected components, edge iff
    d < 2 r."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    i, j, d = close_pairs(xy, 2.0 * float(r))
    return frame_metrics_from_pairs(xy, r, i, j, d)


def time_to_one_cluster(ticks: np.ndarray, clusters: np.ndarray) -> int | None:
    """First recorded tick at which the swarm is one cluster; None if it never is."""
    ticks = np.asarray(ticks)
    hit = np.flatnonzero(np.asarray(clusters) == 1)
    return int(ticks[hit[0]]) if hit.shape[0] else None


def time_to_stable_cluster(ticks: np.ndarray, clusters: np.ndarray) -> int | None:
    """First recorded tick from which the swarm is one cluster at every record to the end;
    None if the last record is not one cluster."""
    ticks = np.asarray(ticks)
    clusters = np.asarray(clusters)
    if clusters.shape[0] == 0 or clusters[-1] != 1:
        return None
    broken = np.flatnonzero(clusters != 1)
    return int(ticks[broken[-1] + 1]) if broken.shape[0] else int(ticks[0])
