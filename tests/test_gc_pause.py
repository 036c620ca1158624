"""simhost.gc_pause: a run freezes the built world for the collector and leaves the caller's gc as it was."""

from __future__ import annotations

import gc

import pytest

from hal.palette import LED_RED
from simhost.gc_pause import frozen_gc
from simhost.scenario import Scenario
from simhost.sim import Simulation


class _Watch:
    """Drives in a circle and notes, at every step, how many objects the collector has frozen."""

    NAME = "watch"
    FIELD = "cone"
    STATE_NAMES = ("ok",)
    seen: list[int] = []

    def __init__(self, hal, params):
        self.hal = hal
        self.state = 0

    def step(self):
        _Watch.seen.append(gc.get_freeze_count())
        self.hal.drive(30, 100)
        self.hal.led(LED_RED)


@pytest.fixture
def caller_gc():
    """A caller's own thresholds, given back to the session afterwards whatever the test did."""
    was = gc.get_threshold(), gc.isenabled()
    gc.set_threshold(1234, 5, 6)
    yield
    gc.unfreeze()
    gc.set_threshold(*was[0])
    gc.enable() if was[1] else gc.disable()


def _run():
    _Watch.seen = []
    return Simulation(Scenario(ticks=20, seed=1), controller_cls=_Watch).run(record_every=10)


def test_a_run_freezes_the_world_and_restores_the_callers_gc(caller_gc):
    assert gc.get_freeze_count() == 0
    _run()
    assert min(_Watch.seen) > 1000  # the world's objects were frozen while the robots ran
    assert gc.get_freeze_count() == 0  # ... and are back in the oldest generation after it
    assert gc.get_threshold() == (1234, 5, 6) and gc.isenabled()


def test_a_caller_with_the_collector_off_keeps_it_off(caller_gc):
    gc.disable()
    _run()
    assert max(_Watch.seen) == 0 and not gc.isenabled() and gc.get_threshold() == (1234, 5, 6)


def test_a_callers_own_frozen_objects_stay_frozen(caller_gc):
    gc.freeze()
    frozen = gc.get_freeze_count()
    _run()
    # Not unfrozen (the count only drops by the few frozen objects freed since), nor frozen more.
    assert max(_Watch.seen) <= frozen and gc.get_freeze_count() > 0.9 * frozen and gc.isenabled()


def test_the_callers_gc_comes_back_after_an_exception(caller_gc):
    with pytest.raises(RuntimeError), frozen_gc() as froze:
        assert froze and gc.get_freeze_count() > 0
        gc.set_threshold(1, 1, 1)  # what a run might do to it
        gc.disable()
        raise RuntimeError("the run broke")
    assert gc.get_freeze_count() == 0 and gc.isenabled() and gc.get_threshold() == (1234, 5, 6)
