"""A Q-table's training record, NAME.train.json beside NAME.qt (written by `lcn train`): the seeds
it was trained and evaluated on, and the check that an experiment never tests a table on them.

Read as JSON only (never pickle or eval). The seeds are read from the keys `training_seeds` (or
`train_seeds`) and `eval_seeds` (or `evaluation_seeds`), each a list of integers or a string of
ranges ("1000-1019,1030"; "" for none), as lcn train writes them. A sidecar that exists but is
not JSON, or says nothing readable about its seeds, is refused: it cannot show that the table was
never shown the test seeds.

Host code; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hal.errors import InitError, LcnError
from tools.options import parse_seeds, seeds_text
from tools.train_files import sidecar_path

_KEYS = {"training": ("training_seeds", "train_seeds"), "evaluation": ("eval_seeds", "evaluation_seeds")}


class SidecarError(LcnError):
    """A table's NAME.train.json is unreadable, or records seeds an experiment tests it on."""


@dataclass(frozen=True)
class TrainingSeeds:
    """The seeds a table's sidecar records (each sorted, without repeats)."""

    path: Path
    training: tuple[int, ...]
    evaluation: tuple[int, ...]


def _seeds(value: Any, where: str) -> tuple[int, ...]:
    if isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        return tuple(sorted(set(value)))
    if isinstance(value, str):
        if not value.strip():  # lcn train writes "" for no evaluation seeds
            return ()
        try:
            return tuple(sorted(parse_seeds(value, where)))
        except InitError:
            pass
    raise SidecarError(f"{where} must be a list of integer seeds or ranges like \"1000-1019\", got {value!r}")


def read_seeds(table: str | Path) -> TrainingSeeds | None:
    """The seeds the sidecar of `table` records; None when the table has no sidecar."""
    path = sidecar_path(Path(table))
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise SidecarError(f"training record {str(path)!r} is not readable JSON ({exc}); fix or remove it") from None
    if not isinstance(data, dict):
        raise SidecarError(f"training record {str(path)!r} must hold a JSON object, got {type(data).__name__}")
    found: dict[str, tuple[int, ...]] = {}
    for what, keys in _KEYS.items():
        key = next((k for k in keys if k in data), None)
        if key is None:
            raise SidecarError(f"training record {str(path)!r} names no {what} seeds ({' or '.join(keys)}); it cannot "
                               "show the table was never shown the test seeds")
        found[what] = _seeds(data[key], f"{str(path)!r}: {key!r}")
    return TrainingSeeds(path, found["training"], found["evaluation"])


def ranges(seeds: tuple[int, ...] | range) -> str:
    """Seeds as ranges, "100-129" or "1000-1019,1030" (tools.options.seeds_text), "none" for none."""
    return seeds_text(sorted(set(seeds))) or "none"


def check_disjoint(rec: TrainingSeeds, seeds: range, row: str) -> None:
    """One line when the experiment's seeds meet the table's training or evaluation seeds."""
    for what, used in (("training", rec.training), ("evaluation", rec.evaluation)):
        both = sorted(set(used) & set(seeds))
        if both:
            verb = "trained" if what == "training" else "evaluated"
            raise SidecarError(f"row {row!r}: its table was {verb} on seeds "
                               f"{ranges(tuple(both))} (recorded in {str(rec.path)!r}), which this experiment tests on "
                               f"({ranges(seeds)}); test on other seeds (first_seed) or train on other seeds")
