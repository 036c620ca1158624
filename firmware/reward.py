"""Eq. 2's reward in integers, and a tracker-free estimate of my cluster's coverage.

    R = n / TR + U_n / (TR pi r_c^2) - 1        (Q10: 1024 = 1.0; range about -1 .. +1)

n = cluster_size() and the coverage term U_n / (TR pi r_c^2) = cluster_coverage() come from the
arena tracker, which knows every robot's position and computes the union exactly.

A robot without a tracker's coverage (a swarm without an overhead camera) can estimate it from
its own range sensor: assuming every member of my cluster overlaps its neighbours as I overlap
mine, and no three discs share a point, inclusion-exclusion gives
    U_n ~= n pi r_c^2 (1 - S / 2),   S = sum of my overlap fractions (each lens is shared by two),
so the coverage term is n (1 - S/2) / TR. It is exact for a ring of equally spaced robots, and
close for chains (the two ends overlap half as much as the middle); tests compare it with the
exact union. `Params.coverage_estimate = 1` makes the RL controllers use it. My disc's share,
`disc_share_q14`, is also what `firmware.coverage_estimate` sends to the cluster (tracker = 0).

Integers only, no allocation. Imports only hal and firmware.
"""

from firmware.geometry import FRAC_ONE, lens_frac
from hal.contract import COVERAGE_ONE


def reward_q10(n, coverage_q10, tr):
    """Eq. 2 in Q10 from cluster size n (1..TR) and coverage (0..1024)."""
    return n * COVERAGE_ONE // tr + coverage_q10 - COVERAGE_ONE


def estimate_coverage_q10(n, dist, count, r_c, tr):
    """Tracker-free estimate of cluster_coverage() (0..1024) from my neighbour distances.

    :param dist: my neighbours' distances (mm), `count` of them (sensor E's buffer).
    """
    per = disc_share_q14(dist, count, r_c)
    q = n * (per >> 4) // tr  # Q14 -> Q10; n <= TR keeps this <= 1024
    return q if q < COVERAGE_ONE else COVERAGE_ONE


def disc_share_q14(dist, count, r_c):
    """My disc's share of the union (Q14, 0..FRAC_ONE): a whole disc less half of each lens I
    share with a neighbour (each lens is counted by both discs), never below 0.

    Summed over a cluster whose discs never overlap three at a point this is the exact union
    (inclusion-exclusion); where three overlap it is low (the estimate's bias when bunched).
    """
    s = 0
    for k in range(count):
        s += lens_frac(dist[k], r_c)
    per = FRAC_ONE - (s >> 1)
    return per if per > 0 else 0
