"""The Q-learning loop shared by the RL controllers: decision epochs, the update, persistence.

At a decision epoch the learner takes the reward of the state it reached (Eq. 2, `reward.py`;
its coverage term from the tracker, or with tracker = 0 from `coverage_estimate.py`),
updates Q(previous state, previous action) towards it, and chooses the next action
epsilon-greedily (`qtable.py`). The controller says when an epoch is due (a state change, a
target reached, or `decision_ticks` since the last one).

Persistence: at boot the learner reads the store; a valid blob for this controller and shape is
loaded, anything else (empty, truncated, corrupted, wrong shape, another controller's) is
refused, `load_error` keeps the reason (check_blob's code, 0 when loaded, simhost.qtfile's
BLOB_ERRORS says what each means; -1 for an empty store) and the
default table (all zeros: every action equally good, ties broken at random) is kept. While
learning, the table is written back every `save_ticks` ticks (0 = never), from a blob buffer
allocated at boot: `step()` never allocates.

Imports only hal and firmware.
"""

from firmware.qtable import QTable, blob_size, check_blob, pack_blob, unpack_values
from firmware.reward import estimate_coverage_q10, reward_q10
from hal.compat import const

#: load_error of an empty store (a `_` const: hosts and tests read it as learner._LOAD_EMPTY on CPython).
_LOAD_EMPTY = const(-1)
#: decide()'s reward argument when the controller gives none: Eq. 2 is computed (outside Q10's range).
_EQ2 = const(-32768)


class Learner:
    """One robot's Q-table and its learning state."""

    def __init__(self, hal, params, name, states, actions, est=None):
        # 12 attributes (a 13th grows a MicroPython instance's table from 12 to 17 slots): the
        # parameters read only at decisions (r_c_mm, decision_ticks, save_ticks, coverage_estimate)
        # stay in `params`.
        self.hal = hal
        self.params = params
        self.tr = params.tr
        self.q = QTable(hal, states, actions, params.alpha_256, params.gamma_256, params.eps16,
                        params.learn, params.greedy)
        self.name = name.encode()
        self.blob = bytearray(blob_size(states, actions, len(self.name)))
        #: tracker = 0: the controller's ClusterEstimate, whose payload is a CoverageEstimate.
        self.est = est
        self.s = -1
        self.a = -1
        self.next_decision = 0
        self.last_save = 0
        self.load_error = self.load()

    def nbytes(self):
        return self.q.nbytes() + len(self.blob) + 6 * 4

    def load(self):
        """Load the table from the store; return 0 (loaded), _LOAD_EMPTY or check_blob's refusal code."""
        n = self.hal.store_read(self.blob)
        if n == 0:
            return _LOAD_EMPTY
        q = self.q
        err = check_blob(self.blob, n, self.name, q.states, q.actions)
        if err == 0:  # valid (qtable's _BLOB_OK: a `_` const is not importable on a board)
            unpack_values(self.blob, q.values, q.states * q.actions)
        return err

    def due(self):
        """1 when `decision_ticks` have passed since the last decision."""
        return 1 if self.hal.ticks() >= self.next_decision else 0

    def coverage(self, n, overlap):
        """My cluster's coverage term: the local estimate (coverage_estimate = 1), the shares
        heard over the radio (tracker = 0), or the tracker's exact union."""
        if self.params.coverage_estimate:
            return estimate_coverage_q10(n, overlap.dist, overlap.n, self.params.r_c_mm, self.tr)
        if self.est is not None:
            return self.est.coverage_q10()
        return self.hal.cluster_coverage()

    def decide(self, s, n, overlap, r=_EQ2):
        """A decision epoch in state s: reward, update, choose. Return the new action.

        :param r: the reward (Q10) of the state reached, when the controller computes its own;
            by default Eq. 2 from n and the coverage (`reward_q10`)."""
        if r == _EQ2:
            r = reward_q10(n, self.coverage(n, overlap), self.tr)
        q = self.q
        if self.a >= 0:
            q.update(self.s, self.a, r, s)
        self.s = s
        self.a = q.choose(s)
        now = self.hal.ticks()
        p = self.params
        self.next_decision = now + p.decision_ticks
        if q.learn and p.save_ticks and now - self.last_save >= p.save_ticks:
            self.save()
        return self.a

    def save(self):
        """Write the table to the store."""
        q = self.q
        pack_blob(self.blob, self.name, q.states, q.actions, q.values)
        self.hal.store_write(self.blob)
        self.last_save = self.hal.ticks()
