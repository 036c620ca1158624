"""A HIL run stopped by a link-level error keeps what it recorded before it, marked incomplete;
a run stopped by a broken invariant keeps nothing (tests/test_world_batch.py)."""

from __future__ import annotations

import csv
import json

import pytest

from simhost.plant import BusPlant
from tools.cli import main as lcn

pytestmark = pytest.mark.hil


def test_a_reading_out_of_its_frame_writes_the_ticks_before_it_marked_incomplete(tmp_path, capsys, monkeypatch):
    real = BusPlant.sense

    def sense(self):
        frame = real(self)
        if self.clock.tick == 25:
            _, y, h = frame.pose[3]
            frame.pose[3] = (70000, y, h)
        return frame

    monkeypatch.setattr(BusPlant, "sense", sense)
    out = tmp_path / "o"
    rc = lcn(["run", "--host", "can", "--ticks", "60", "--no-png", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0 and err[-1].startswith("lcn run: error: tick 25: the POSE frame for robot 3")
    assert any(line.startswith("lcn run: wrote the 3 frame(s) recorded before the error (ticks 0..20; ") for line in err)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["incomplete"].startswith("stopped at tick 20: tick 25: the POSE frame for robot 3")
    assert "provenance" in summary
    with (out / "metrics.csv").open() as fh:
        assert [int(r["tick"]) for r in csv.DictReader(fh)] == [0, 10, 20]
    assert not (out / "final.png").exists()
