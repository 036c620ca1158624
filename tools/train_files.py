"""The files of an `lcn train` run beside its table NAME.qt: the checkpoint it resumes from, the
sidecar that says how the table was made, and the learning curve.

- ``NAME.checkpoint/state.json``: the run's configuration and everything done so far (episodes'
  rows, the current table, each evaluation's metrics and table), rewritten atomically after
  every round and every evaluation (`Checkpoint`). A run that finds it with the same
  configuration continues from it; with another, it is refused in one line (what differs, what to
  do). It is removed once every file of the finished run is written.
- ``NAME.train.json``: the sidecar (`sidecar_path`, `read_sidecar`): controller, scenario (its
  TOML and SHA-256), every training parameter and schedule, the training, evaluation and test
  seeds, the best evaluation and its metrics, the SHA-256 of NAME.qt and NAME-last.qt, and
  tools.provenance's record. `lcn qtable show` prints it.
- ``NAME.curve.csv`` and ``NAME.curve.png``: training reward per episode and the held-out
  metrics per evaluation, against episodes (`CURVE_COLUMNS`, `write_curve_png`).

JSON only (never pickle or eval); every file is written to a temporary name and renamed, so an
interruption never leaves half a file under the real name. Nothing here records a time or a
path of this machine beyond the scenario's own, so a resumed run writes the uninterrupted
run's bytes.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
from pathlib import Path
from typing import Any

from hal.errors import LcnError
from simhost.rounds import EVAL_METRICS

#: The checkpoint's format; a checkpoint of another format is refused, not guessed at.
CHECKPOINT_FORMAT = 1
#: The largest sidecar or checkpoint read (a run of 100,000 episodes writes about 10 MB).
MAX_JSON_BYTES = 64 * 1024 * 1024
CURVE_COLUMNS = ("episodes", "seed", "epsilon", "learning_rate", "train_reward",
                 *(f"eval_{m}" for m in EVAL_METRICS), "best")


class TrainFileError(LcnError):
    """A checkpoint or sidecar that cannot be read, or a checkpoint of another configuration."""


def checkpoint_dir(table: Path) -> Path:
    return table.with_name(f"{table.stem}.checkpoint")


def sidecar_path(table: Path) -> Path:
    """NAME.train.json for NAME.qt and for NAME-last.qt (one sidecar describes both)."""
    stem = table.stem
    if stem.endswith("-last") and not table.with_name(f"{stem}.train.json").exists():
        stem = stem.removesuffix("-last")
    return table.with_name(f"{stem}.train.json")


def curve_paths(table: Path) -> tuple[Path, Path]:
    return table.with_name(f"{table.stem}.curve.csv"), table.with_name(f"{table.stem}.curve.png")


def write_text(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8", newline="")
    tmp.replace(path)
    return path


def dump_json(data: Any) -> str:
    return json.dumps(data, indent=1, sort_keys=True, allow_nan=False) + "\n"


def read_json(path: Path, what: str) -> Any:
    try:
        size = path.stat().st_size
        if size > MAX_JSON_BYTES:
            raise TrainFileError(f"{path}: {size:,} bytes, more than a {what} holds ({MAX_JSON_BYTES:,}); "
                                 "it is not one")
        return json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise TrainFileError(f"{path}: not a readable {what} ({type(exc).__name__}: {exc})") from None


# -- the checkpoint ---------------------------------------------------------------------------


class Checkpoint:
    """A run's progress: `rows` (simhost.training.TRAINING_COLUMNS per episode), the current
    `table` (None before the first round), `evaluations` ({"episodes", metrics..., "table"})."""

    def __init__(self, folder: Path, config: dict[str, Any]) -> None:
        self.folder = folder
        self.config = config
        self.rows: list[list] = []
        self.table: list[int] | None = None
        self.evaluations: list[dict[str, Any]] = []

    @property
    def path(self) -> Path:
        return self.folder / "state.json"

    @property
    def episodes_done(self) -> int:
        return len(self.rows)

    @classmethod
    def open(cls, folder: Path, config: dict[str, Any]) -> tuple[Checkpoint, bool]:
        """The checkpoint in `folder` if there is one of this configuration (True: resumed), a
        fresh one if there is none; one line if the one there is of another configuration."""
        cp = cls(folder, config)
        if not cp.path.is_file():
            return cp, False
        data = read_json(cp.path, "lcn train checkpoint")
        if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
            raise TrainFileError(f"{cp.path}: a checkpoint of another format; delete {folder} to start again")
        diff = _first_difference(data.get("config", {}), config)
        if diff is not None:
            raise TrainFileError(f"{folder} holds an unfinished run with {diff}: rerun that command to finish it, "
                                 f"or delete {folder} to start this one (or give another --out)")
        rows, table, evaluations = data.get("rows"), data.get("table"), data.get("evaluations")
        if not (isinstance(rows, list) and all(isinstance(r, list) for r in rows) and isinstance(evaluations, list)
                and all(isinstance(e, dict) and "episodes" in e and "table" in e for e in evaluations)
                and (table is None or isinstance(table, list)) and (table is not None or not rows)):
            raise TrainFileError(f"{cp.path}: a damaged checkpoint (rows, table or evaluations missing or of the "
                                 f"wrong type); delete {folder} to start again")
        cp.rows, cp.table, cp.evaluations = rows, table, evaluations
        return cp, True

    def save(self) -> None:
        write_text(self.path, dump_json({"format": CHECKPOINT_FORMAT, "config": self.config, "rows": self.rows,
                                         "table": self.table, "evaluations": self.evaluations}))

    def remove(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def _first_difference(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> str | None:
    """'episodes 4 (this command: 6)' for the first key (in the new configuration's order, then
    the old one's extra keys) whose values differ."""
    for k in [*new, *(k for k in old if k not in new)]:
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            d = _first_difference(a, b, f"{prefix}{k}.")
            if d is not None:
                return d
        elif a != b:
            return f"{prefix}{k} {_short(a)} (this command: {_short(b)})"
    return None


def _short(v: Any) -> str:
    text = json.dumps(v)
    return text if len(text) <= 40 else text[:37] + "..."


# -- the sidecar ------------------------------------------------------------------------------


def read_sidecar(path: Path) -> dict[str, Any]:
    data = read_json(path, "training sidecar")
    if not isinstance(data, dict):
        raise TrainFileError(f"{path}: not a training sidecar (a JSON object)")
    return data


def format_sidecar(data: dict[str, Any], table_sha256: str) -> list[str]:
    """`lcn qtable show`'s lines for a sidecar: whether it describes this table (by SHA-256), then
    one line per entry (nested ones as compact JSON; the scenario's TOML by its SHA-256 only)."""
    tables = data.get("tables", {})
    which = [k for k, t in tables.items() if isinstance(t, dict) and t.get("sha256") == table_sha256]
    if which:
        lines = [f"  this is the {' and '.join(which)} table of that run"]
    else:
        lines = ["  the record does NOT describe this table (its SHA-256 is not one the record holds): the file was "
                 "changed or copied over after training"]
    for k, v in data.items():
        if k == "scenario_toml":
            continue
        if k == "provenance" and isinstance(v, dict):
            v = {key: v.get(key) for key in ("lcn", "git_commit", "git_dirty", "python", "numpy", "pymunk")}
        text = v if isinstance(v, str) else json.dumps(v, sort_keys=True)
        lines.append(f"  {k}: {text}")
    return lines


# -- the learning curve -----------------------------------------------------------------------


def curve_rows(rows: list[list], evaluations: list[dict[str, Any]], best: int | None,
               epsilons: list[float]) -> list[list]:
    """One row per episode (CURVE_COLUMNS); the evaluation columns where one was made after it."""
    by_episodes = {e["episodes"]: (k, e) for k, e in enumerate(evaluations)}
    out = []
    for i, r in enumerate(rows):
        done = i + 1
        cells = [done, r[2], epsilons[i], r[0], r[3]]
        k, ev = by_episodes.get(done, (None, None))
        cells += [ev[m] for m in EVAL_METRICS] if ev is not None else [None] * len(EVAL_METRICS)
        cells.append(1 if k is not None and k == best else 0 if k is not None else None)
        out.append(cells)
    return out


def curve_csv(rows: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CURVE_COLUMNS)
    for r in rows:
        w.writerow(["" if v is None else f"{v:.6f}" if isinstance(v, float) else v for v in r])
    return buf.getvalue()


def write_curve_png(path: Path, title: str, rows: list[list], ticks: int) -> Path:
    """Training reward per episode (top) and the held-out metrics per evaluation (bottom)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 6), layout="constrained")
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, sharex=True)
    x = [r[0] for r in rows]
    top.plot(x, [r[4] for r in rows], ".-", color="0.4", lw=0.8, ms=3, label="training reward (Eq. 2, per episode)")
    ev = [r for r in rows if r[5] is not None]
    k = len(CURVE_COLUMNS)
    col = {c: i for i, c in enumerate(CURVE_COLUMNS)}
    if ev:
        ex = [r[0] for r in ev]
        top.plot(ex, [r[col["eval_reward"]] for r in ev], "o-", color="C0", ms=4, label="held-out reward (Eq. 2)")
        for name, label, colour in (("eval_one_cluster", "ended as one cluster", "C2"),
                                    ("eval_union_over_bound", "union / bound", "C0"),
                                    ("eval_max_overlap", "final max overlap", "C3")):
            bottom.plot(ex, [r[col[name]] for r in ev], "o-", color=colour, ms=4, label=label)
        bottom.plot(ex, [r[col["eval_time_to_stable"]] / ticks for r in ev], "o--", color="C1", ms=4,
                    label=f"time to stable cluster / {ticks:,} ticks")
        for r in ev:
            if r[k - 1] == 1:
                for ax in (top, bottom):
                    ax.axvline(r[0], color="k", lw=0.8, ls=":")
                bottom.annotate("best", (r[0], 1.08), ha="center", fontsize=8)
        bottom.set_ylim(-0.05, 1.16)
    else:
        bottom.text(0.5, 0.5, "no held-out evaluation (--eval-every 0)", ha="center", va="center",
                    transform=bottom.transAxes)
    top.set_ylabel("mean reward")
    bottom.set_ylabel("held-out (mean over seeds)")
    bottom.set_xlabel("episodes trained")
    top.legend(fontsize=8, loc="best")
    if ev:
        bottom.legend(fontsize=8, loc="best")
    top.set_title(title, fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, format="png", metadata={"Software": None})
    tmp.replace(path)
    return path
