"""An experiment's aggregates, figures and report.md, computed from its trial folders.

Per row: aggregate.csv (per recorded tick: mean and 90% CI half-width, Student t over trials, of
clusters, aabb_largest, union_largest, lcn_ratio) and summary.json (final values, time to one
cluster and to a stable cluster: mean, CI, how many trials got there). Figures (PNG, drawn by
tools.figures): for the built-in paper grid the analogues of the paper's Fig. 6 (LRSF: RL vs
hard-coded), Fig. 9 (HRSF) and Fig. 10 (all); for any other grid its LRSF, HRSF and all rows,
titled with its name (`figure_groups`); each row in its own colour with bands clipped to what
its metric can be (`_bounds`); snapshot strips of each row's first trial. report.md: every
parameter, each row's controller, field and starting table (with the SHA-256 its trials
recorded), a table per row, the paper's claims beside our numbers with a verdict each, and the
environment (tools.provenance). Every number comes from the trial files; none is typed in.

The experiment is read through `ExperimentLike` (what tools.experiment.Experiment offers, the
trial folders' layout included): this module does not import tools.experiment, which calls it.

Verdicts (VERDICT_RULE, printed in report.md): a claim is "reproduced" or "not reproduced" only
when 90% statistics decide it: two rows by Welch's t-test, a row against a range the paper states
by its one-sample Student-t interval (tools.stats). Otherwise it is "inconclusive". An experiment
that is not the paper's set-up (fewer than 10 trials, other ticks or robots, a custom grid) judges
nothing: "not judged: not the paper's set-up". Fewer than 3 values show a mean only, marked "n<3".

Learners against their twins (TWIN_RULE, printed in report.md when a row declares a role): a row
with `twin = LABEL` is judged against that (hard-coded) row by four criteria, (a) ended as one
cluster in at least as many trials, (b) mean union / bound >= 97%, (c) mean final max overlap <= 2%,
(d) a time to a stable cluster at least 25% shorter or a final AABB at least 10% larger, with the
90% intervals apart; a row with `ablation_of = LABEL` must be clearly worse than that trained row
(fewer one-cluster trials by Fisher's exact test, or its 90% interval wholly worse on the trained
row's winning metric). Each is a pass/fail line with its numbers; judged only on the test seeds
(tools.options.TEST_SEEDS) and 10,000 ticks, else "not judged" beside what it would be. The
section also says, per table, which seeds its training record (tools.sidecar) names, or that it has none.

Host code; must not import tools.experiment; must not be imported by simhost, firmware or hal.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from simhost.sim import build_field
from tools.figures import SMOOTH_FRACTION, Curve, over_time, row_colour, save, snapshots
from tools.provenance import markdown_lines, provenance
from tools.options import TEST_SEEDS
from tools.sidecar import SidecarError, ranges, read_seeds
from tools.train_files import sidecar_path
from tools.stats import LEVEL, MIN_INTERVAL_N, apart, fewer, mean_ci, shown_half, welch, within


class ExperimentLike(Protocol):
    """What the report reads of a tools.experiment.Experiment (named here, not imported: the
    experiment calls the report, never the other way round)."""

    name: str
    rows: list
    trials: int
    ticks: int
    first_seed: int
    builtin: bool

    def seeds(self) -> range: ...
    def scenario(self, row: Any, seed: int) -> Any: ...
    def trial_dir(self, out: Path, row: Any, seed: int) -> Path: ...
    def differences_from_paper(self) -> list[str]: ...


CURVES = ("clusters", "aabb_largest", "union_largest", "lcn_ratio")

#: The paper's claims (Alhafnawi et al., section 3), checked against our rows.
PAPER = {
    "lrsf_aabb_rl": 290_000,
    "lrsf_aabb_hc": 270_000,
    "hrsf_rl_one_cluster": 3_000,
}
#: "Around t = 3,000" read as this window either side.
ONE_CLUSTER_TOLERANCE = 1_000
NOT_JUDGED = "not judged: not the paper's set-up"
VERDICT_RULE = (
    f"A claim is **reproduced** or **not reproduced** only when {int(LEVEL * 100)}% statistics decide it. "
    f"Two rows are compared by Welch's t-test (unequal variances, two-sided, decided when p < "
    f"{1 - LEVEL:.2f}: the {int(LEVEL * 100)}% interval of the difference of the means excludes 0). "
    f"A row is compared with a range the paper states by its one-sample {int(LEVEL * 100)}% Student-t interval: "
    "wholly inside the range is reproduced, wholly outside is not. When the test does not decide (the intervals "
    "overlap the other row or the range's edge) the verdict is **inconclusive**. "
    f"A row with fewer than {MIN_INTERVAL_N} values decides nothing and shows its mean only (marked n<{MIN_INTERVAL_N}). "
    "Times (to one cluster, to a stable cluster) are over the trials that got there; a row that got there in fewer "
    "than half its trials does not have the property the claim names (not reproduced). "
    f"An experiment that differs from the paper's set-up (the built-in `paper` grid, at least 10 trials, "
    f"10,000 ticks, 8 robots) judges no claim: **{NOT_JUDGED}**."
)


#: The learners' targets (issue 14), judged by TWIN_RULE.
UNION_MIN = 0.97
OVERLAP_MAX = 0.02
TIME_SHORTER = 0.25
AABB_LARGER = 0.10
#: The evaluation's set-up: its verdicts count only on the test seeds, at this many ticks.
EVAL_TICKS = 10_000
NOT_EVAL = "not judged: not the evaluation's set-up"
_PCT = int(LEVEL * 100)
TWIN_RULE = (
    "A learner row (one that names its hard-coded `twin`) **passes** only when all four hold against that twin: "
    "(a) it ended as one cluster in at least as many trials; "
    f"(b) its mean final union of the largest cluster over the bound N pi r_c^2 is at least {UNION_MIN:.0%}; "
    f"(c) its mean final max overlap is at most {OVERLAP_MAX:.0%}; "
    f"(d) its mean time to a stable cluster is at least {TIME_SHORTER:.0%} shorter than the twin's, or its mean "
    f"final AABB at least {AABB_LARGER:.0%} larger, with the {_PCT}% intervals (one-sample Student t, each row's "
    "own) not overlapping. For (d) a trial that never got a stable cluster counts as the run's length (a lower "
    "bound on its time), so a row is never faster for failing more often. "
    "An ablation row (`ablation_of` a learner row: the same controller from a zero or a random table) is "
    "**clearly worse** when it ended as one cluster in fewer trials than the trained row by Fisher's exact test "
    f"(one-sided, p < {1 - LEVEL:.2f}), or its {_PCT}% interval lies wholly on the worse side of the trained "
    "row's on the trained row's winning metric: the (d) metric it beats its twin on (when it beats it on both or "
    "neither, the one with the larger relative gain), a longer time to a stable cluster or a smaller final AABB. "
    f"Fewer than {MIN_INTERVAL_N} values give no interval and decide nothing: a criterion that needs one fails. "
    f"The verdicts count only on the test seeds ({ranges(TEST_SEEDS)}) at {EVAL_TICKS:,} ticks; any other "
    f"experiment shows them as **{NOT_EVAL}**, beside what they would be."
)


def load_row(out: Path, row, exp: ExperimentLike) -> dict:
    """Every trial of a row: metric arrays [trials, T] over the recorded ticks, and summaries."""
    series: dict[str, list[np.ndarray]] = {c: [] for c in CURVES}
    summaries, ticks = [], None
    for seed in exp.seeds():
        d = exp.trial_dir(out, row, seed)
        with (d / "metrics.csv").open() as fh:
            rows = list(csv.DictReader(fh))
        t = np.array([int(r["tick"]) for r in rows])
        if ticks is None:
            ticks = t
        elif not np.array_equal(ticks, t):
            raise ValueError(f"{d}: recorded ticks differ from the row's first trial")
        for c in CURVES:
            series[c].append(np.array([float(r[c]) for r in rows]))
        summaries.append(json.loads((d / "summary.json").read_text()))
    return {"tick": ticks, "series": {c: np.stack(v) for c, v in series.items()}, "summaries": summaries}


def _stat(values) -> dict:
    """Mean, shown 90% half-width (NaN below MIN_INTERVAL_N), sd and n of one value per trial (NaN: not there)."""
    v = np.asarray(values, dtype=np.float64).reshape(-1, 1)
    m, h, n = mean_ci(v)
    ok = v[~np.isnan(v)]
    sd = float(np.std(ok, ddof=1)) if ok.size > 1 else float("nan")
    return {"mean": float(m[0]), "ci90": float(shown_half(h, n)[0]), "sd": sd, "n": int(n[0]),
            "values": [float(x) for x in v[:, 0]]}


def aggregate(out: Path, row, data: dict, trials: int) -> dict:
    """Write the row's aggregate.csv and summary.json; return the summary."""
    d = out / row.slug
    stats = {}
    for c in CURVES:
        m, h, n = mean_ci(data["series"][c])
        stats[c] = (m, shown_half(h, n), n)
    with (d / "aggregate.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["tick"] + [f"{c}_{k}" for c in CURVES for k in ("mean", "ci90")])
        for i, t in enumerate(data["tick"]):
            w.writerow([int(t)] + [f"{stats[c][k][i]:.6f}" for c in CURVES for k in (0, 1)])
    s = data["summaries"]
    nan = float("nan")
    summary = {
        "label": row.label,
        "controller": row.controller,
        "qtable": row.qtable,
        "trials": trials,
        "final": {c: _stat([x["final"][c] for x in s]) for c in ("clusters", "aabb_largest", "union_largest",
                                                                 "union_all", "lcn_ratio", "max_overlap")},
        "time_to_one_cluster": _stat([nan if x["time_to_one_cluster"] is None else x["time_to_one_cluster"] for x in s]),
        "time_to_stable_cluster": _stat([nan if x["time_to_stable_cluster"] is None else x["time_to_stable_cluster"]
                                         for x in s]),
        "ended_one_cluster": sum(1 for x in s if x["final"]["clusters"] == 1),
        "best_union_mm2": s[0]["best_union_mm2"],
        "provenance": provenance(),
    }
    (d / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=True) + "\n")
    return summary


# -- figures ---------------------------------------------------------------------------


def _bounds(sc) -> dict[str, tuple[float, float]]:
    """The values each plotted metric can take in scenario `sc` (a band never leaves them)."""
    arena = sc.arena_width_mm * sc.arena_height_mm
    return {"clusters": (1.0, float(sc.robots)), "aabb_largest": (0.0, arena),
            "union_largest": (0.0, sc.robots * math.pi * sc.coverage_radius_mm ** 2), "lcn_ratio": (0.0, 1.0)}


def _curves(exp: ExperimentLike, rows: list, data: dict[str, dict]) -> list[Curve]:
    """One Curve per row, coloured by the row's place in the experiment (the same in every figure)."""
    out = []
    for row in rows:
        colour, style = row_colour(exp.rows.index(row), bool(row.qtable))
        d = data[row.slug]
        out.append(Curve(row.label, colour, style, d["tick"], d["series"],
                         _bounds(exp.scenario(row, exp.first_seed))))
    return out


def figure_groups(exp: ExperimentLike) -> list[tuple[str, str, list]]:
    """(file name, title, rows) of each over-time figure. The built-in paper grid: the analogues of
    the paper's Figs. 6, 9 and 10; any other grid: its LRSF rows, its HRSF rows and all its rows,
    titled with its name (a group equal to another, or empty, is left out)."""
    lrsf = [r for r in exp.rows if r.controller.startswith("lrsf")]
    hrsf = [r for r in exp.rows if r.controller.startswith("hrsf")]
    if exp.builtin:
        groups = [("fig6_lrsf.png", f"{exp.name}: LRSF, RL vs hard-coded (analogue of the paper's Fig. 6)", lrsf),
                  ("fig9_hrsf.png", f"{exp.name}: HRSF, RL vs hard-coded (analogue of the paper's Fig. 9)", hrsf),
                  ("fig10_all.png", f"{exp.name}: all controllers (analogue of the paper's Fig. 10)", list(exp.rows))]
        return [g for g in groups if g[2]]
    out, seen = [], []
    for name, title, rows in (("lrsf.png", f"{exp.name}: LRSF rows", lrsf), ("hrsf.png", f"{exp.name}: HRSF rows", hrsf),
                              ("all.png", f"{exp.name}: all rows", list(exp.rows))):
        if rows and rows not in seen:
            out.append((name, title, rows))
            seen.append(rows)
    return out


def snapshot_strip(path: Path, exp: ExperimentLike, row, out: Path, ticks: list[int]) -> Path:
    seed = exp.first_seed
    trace = np.load(exp.trial_dir(out, row, seed) / "trace.npz")
    sc = exp.scenario(row, seed)
    return save(snapshots(trace, sc, build_field(sc), row.label, seed, ticks), path)


# -- the report ------------------------------------------------------------------------


def _fmt(stat: dict, digits: int = 0, scale: float = 1.0, unit: str = "") -> str:
    """"mean ± half-width" (unit after each), or "mean (n<3)" below MIN_INTERVAL_N values, "-" without any."""
    if stat["n"] == 0 or math.isnan(stat["mean"]):
        return "-"
    body = f"{stat['mean'] * scale:,.{digits}f}{unit}"
    if stat["n"] < MIN_INTERVAL_N:
        return body + f" (n<{MIN_INTERVAL_N})"
    h = stat["ci90"] * scale
    return body + (f" ± {h:,.{digits}f}{unit}" if not math.isnan(h) else "")


def _verdict(sign: int, judged: bool, against: str = "") -> str:
    """+1 reproduced, -1 not reproduced, 0 inconclusive; `against` names what decided a refusal."""
    if not judged:
        return NOT_JUDGED
    if sign > 0:
        return "reproduced"
    if sign < 0:
        return "not reproduced" + (f" ({against})" if against else "")
    return "inconclusive"


def _beats_all(a: dict, others: list[dict], key, sign: int = 1) -> tuple[int, str]:
    """Is `a` decided better than every row of `others` (sign +1: larger is better, -1: smaller)?

    +1 better than each; -1 some row decided better than `a` (named); 0 otherwise."""
    results = [(sign * welch(key(a), key(b)), b) for b in others]
    worse = [b["label"] for r, b in results if r < 0]
    if worse:
        return -1, ("decided better: " + ", ".join(worse))
    return (1 if all(r > 0 for r, _ in results) else 0), ""


def _claims(summaries: dict[str, dict], judged: bool = True) -> list[tuple[str, str, str]]:
    """(claim, our numbers, verdict) for each of the paper's claims that our rows can test (rule: VERDICT_RULE)."""
    by_ctrl: dict[str, list[dict]] = {}
    for s in summaries.values():
        by_ctrl.setdefault(s["controller"], []).append(s)
    rows = list(summaries.values())
    out = []
    aabb = lambda s: s["final"]["aabb_largest"]  # noqa: E731
    for rl in by_ctrl.get("lrsf-rl", []):
        for hc in by_ctrl.get("lrsf-hardcoded", []):
            out.append((f"LRSF coverage: RL (about {PAPER['lrsf_aabb_rl']:,}) beats hard-coded (about "
                        f"{PAPER['lrsf_aabb_hc']:,}) [{rl['label']} vs {hc['label']}] (Welch, final AABB)",
                        f"final AABB {_fmt(aabb(rl))} vs {_fmt(aabb(hc))} mm²",
                        _verdict(welch(aabb(rl), aabb(hc)), judged)))
    stable = lambda s: s["time_to_stable_cluster"]  # noqa: E731
    candidates = [s for s in rows if stable(s)["n"] * 2 >= s["trials"] and stable(s)["n"] > 0]
    nums = "; ".join(f"{s['label']} {_fmt(stable(s))} ({stable(s)['n']}/{s['trials']})"
                     for s in sorted(rows, key=lambda s: (stable(s)["n"] == 0, stable(s)["mean"])))
    for a in by_ctrl.get("lrsf-rl", []) if any(s["controller"] != "lrsf-rl" for s in rows) else []:
        claim = (f"RL-LRSF is the fastest to a stable cluster [{a['label']}] (Welch against every other "
                 "controller's row stable in at least half its trials)")
        if a not in candidates:
            out.append((claim, nums, _verdict(-1, judged, f"stable in {stable(a)['n']}/{a['trials']} trials")))
            continue
        others = [b for b in candidates if b["controller"] != "lrsf-rl"]
        sign, why = _beats_all(a, others, stable, sign=-1)
        out.append((claim, nums, _verdict(sign, judged, why)))
    nums = "; ".join(f"{s['label']} {_fmt(aabb(s))}" for s in sorted(rows, key=lambda s: aabb(s)["mean"], reverse=True))
    others = [b for b in rows if b["controller"] != "hrsf-rl"]
    for a in by_ctrl.get("hrsf-rl", []) if others else []:  # largest of what: needs another controller's row
        sign, why = _beats_all(a, others, aabb)
        out.append((f"RL-HRSF gives the largest coverage [{a['label']}] (final AABB, Welch against every other "
                    "controller's row)", nums, _verdict(sign, judged, why)))
    lo = PAPER["hrsf_rl_one_cluster"] - ONE_CLUSTER_TOLERANCE
    hi = PAPER["hrsf_rl_one_cluster"] + ONE_CLUSTER_TOLERANCE
    for s in by_ctrl.get("hrsf-rl", []):
        t = s["time_to_one_cluster"]
        if t["n"] * 2 < s["trials"]:
            sign, why = -1, f"one cluster in {t['n']}/{s['trials']} trials"
        else:
            sign, why = within(t, lo, hi), f"interval outside {lo:,}..{hi:,}"
        out.append((f"RL-HRSF forms one cluster around t = {PAPER['hrsf_rl_one_cluster']:,} [{s['label']}] "
                    f"(the 90% interval of the time, in at least half the trials, within {lo:,}..{hi:,})",
                    f"time to one cluster {_fmt(t)} ({t['n']}/{s['trials']} trials)",
                    _verdict(sign, judged, why)))
    return out


def write_report(exp, out: Path, snapshot_ticks: list[int], wall_s: float, jobs: int, ran: int, total: int,
                 redone: int = 0) -> list[Path]:
    data = {row.slug: load_row(out, row, exp) for row in exp.rows}
    summaries = {row.slug: aggregate(out, row, data[row.slug], exp.trials) for row in exp.rows}
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    paths: list[Path] = []
    for name, title, rows in figure_groups(exp):
        paths.append(save(over_time(title, _curves(exp, rows, data), exp.trials), figs / name))
    for row in exp.rows:
        paths.append(snapshot_strip(figs / f"snapshots-{row.slug}.png", exp, row, out, snapshot_ticks))
    paths.append(_write_markdown(exp, out, summaries, paths, wall_s, jobs, ran, total, redone))
    return paths


def _shared_toml(sc, seed: int) -> str:
    """`sc`'s TOML without what differs between rows (controller, [field]) and with its seed as a placeholder."""
    out, skip = [], False
    for line in sc.to_toml().rstrip().splitlines():
        if line.startswith("["):
            skip = line.strip() == "[field]"
        if skip or line.startswith("controller = "):
            continue
        out.append("seed = <trial seed>" if line == f"seed = {seed}" else line)
    return "\n".join(out).replace("\n\n\n", "\n\n")


def _field_of(sc) -> str:
    """The field a row's robots read, in words: kind, grid, sampling."""
    kind, sampling = sc.field_kind, sc.field_sampling
    if kind == "cone":
        return f"cone, {sc.field.resolution} x {sc.field.resolution} cells, {sampling}"
    if kind == "image":
        return f"image `{Path(sc.field.image).name}`, {sampling}"
    if kind == "uniform":
        return f"uniform {sc.field.value:g}"
    return f"{kind}, {sampling}"


def _table_sha(trial: Path) -> str:
    """The SHA-256 of the table a trial's robots booted from (its trial.json), "" without one."""
    try:
        return json.loads((trial / "trial.json").read_text()).get("qtable_sha256") or ""
    except (OSError, ValueError, AttributeError):
        return ""


def results_table(rows: list[dict]) -> list[str]:
    """The results table's lines (header included) for these rows' summaries, with 90% intervals."""
    L = ["| row | final clusters | ended as one cluster | final AABB (mm²) | final union, largest (mm²) | "
         "union / bound | LCN ratio | final max overlap | time to one cluster | reached | time to stable | stable |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in rows:
        f = s["final"]
        t1, ts = s["time_to_one_cluster"], s["time_to_stable_cluster"]
        L.append(f"| {s['label']} | {_fmt(f['clusters'], 2)} | {s['ended_one_cluster']}/{s['trials']} | "
                 f"{_fmt(f['aabb_largest'])} | {_fmt(f['union_largest'])} | "
                 f"{_fmt(f['union_largest'], 1, 100 / s['best_union_mm2'], '%')} | {_fmt(f['lcn_ratio'], 3)} | "
                 f"{_fmt(f['max_overlap'], 1, 100, '%')} | {_fmt(t1)} | {t1['n']}/{s['trials']} | {_fmt(ts)} | "
                 f"{ts['n']}/{s['trials']} |")
    return L


# -- learners against their twins (TWIN_RULE) ------------------------------------------------


def censored_time(s: dict, ticks: int) -> dict:
    """A row's time to a stable cluster over all its trials, a trial that never got there counted as `ticks`."""
    return _stat([ticks if math.isnan(v) else v for v in s["time_to_stable_cluster"]["values"]])


def _union_ratio(s: dict) -> float:
    return s["final"]["union_largest"]["mean"] / s["best_union_mm2"]


def _gains(learner: dict, twin: dict, ticks: int) -> dict[str, tuple[bool, float, str]]:
    """(d)'s two ways, each (passed, relative gain, numbers): "time" (to a stable cluster) and "aabb"."""
    tl, tt = censored_time(learner, ticks), censored_time(twin, ticks)
    al, at = learner["final"]["aabb_largest"], twin["final"]["aabb_largest"]
    t_gain = 1.0 - tl["mean"] / tt["mean"] if tt["mean"] > 0 else float("nan")
    a_gain = al["mean"] / at["mean"] - 1.0 if at["mean"] > 0 else float("nan")
    t_ok = t_gain >= TIME_SHORTER and apart(tl, tt) < 0
    a_ok = a_gain >= AABB_LARGER and apart(al, at) > 0
    return {"time": (bool(t_ok), t_gain, f"time to stable (never = {ticks:,}) {_fmt(tl)} vs {_fmt(tt)}, "
                     + _relative(t_gain, "shorter", "longer") + ("" if apart(tl, tt) else ", intervals overlap")),
            "aabb": (bool(a_ok), a_gain, f"final AABB {_fmt(al)} vs {_fmt(at)} mm², "
                     + _relative(a_gain, "larger", "smaller") + ("" if apart(al, at) else ", intervals overlap"))}


def _relative(gain: float, better: str, worse: str) -> str:
    if math.isnan(gain):
        return "no relative change (the twin's mean is 0)"
    return f"{100 * abs(gain):.1f}% {better if gain >= 0 else worse}"


def twin_checks(learner: dict, twin: dict, ticks: int) -> list[tuple[str, bool, str]]:
    """TWIN_RULE's (a)-(d) for a learner row's summary against its twin's: (criterion, passed, numbers)."""
    kl, kt = learner["ended_one_cluster"], twin["ended_one_cluster"]
    ul = _union_ratio(learner)
    ol = learner["final"]["max_overlap"]["mean"]
    d = _gains(learner, twin, ticks)
    return [
        ("(a) ended as one cluster >= twin", kl >= kt, f"{kl}/{learner['trials']} vs {kt}/{twin['trials']}"),
        (f"(b) mean union / bound >= {UNION_MIN:.0%}", bool(ul >= UNION_MIN),
         f"{_fmt(learner['final']['union_largest'], 1, 100 / learner['best_union_mm2'], '%')}"),
        (f"(c) mean final max overlap <= {OVERLAP_MAX:.0%}", bool(ol <= OVERLAP_MAX),
         f"{_fmt(learner['final']['max_overlap'], 2, 100, '%')}"),
        (f"(d) {TIME_SHORTER:.0%} faster to stable or {AABB_LARGER:.0%} larger AABB, intervals apart",
         d["time"][0] or d["aabb"][0], f"{d['time'][2]}; {d['aabb'][2]}"),
    ]


def winning_metric(trained: dict, twin: dict, ticks: int) -> str:
    """The (d) metric a trained row beats its twin on ("time" or "aabb"); on both or neither, the larger gain."""
    d = _gains(trained, twin, ticks)
    if d["time"][0] != d["aabb"][0]:
        return "time" if d["time"][0] else "aabb"
    gt, ga = d["time"][1], d["aabb"][1]
    return "aabb" if math.isnan(gt) or (not math.isnan(ga) and ga > gt) else "time"


def ablation_check(ablation: dict, trained: dict, twin: dict, ticks: int) -> tuple[bool, str]:
    """Is an ablation row clearly worse than its trained row (TWIN_RULE)? (passed, numbers)."""
    ka, kt = ablation["ended_one_cluster"], trained["ended_one_cluster"]
    by_fisher, p = fewer(ka, ablation["trials"], kt, trained["trials"])
    metric = winning_metric(trained, twin, ticks)
    if metric == "time":
        a, t = censored_time(ablation, ticks), censored_time(trained, ticks)
        worse = apart(a, t) > 0
        nums = f"time to stable (never = {ticks:,}) {_fmt(a)} vs {_fmt(t)}"
    else:
        a, t = ablation["final"]["aabb_largest"], trained["final"]["aabb_largest"]
        worse = apart(a, t) < 0
        nums = f"final AABB {_fmt(a)} vs {_fmt(t)} mm²"
    return by_fisher or worse, (f"one cluster {ka}/{ablation['trials']} vs {kt}/{trained['trials']} (Fisher p = "
                                f"{p:.3f}); winning metric: {nums}" + ("" if worse else ", intervals overlap"))


def _table_lines(exp: ExperimentLike) -> list[str]:
    """Per learner rows' table: the seeds its training record names, or that it has none; then the
    ablation rows' tables (made by lcn qtable, never trained)."""
    trained: dict[str, list[str]] = {}
    ablations: dict[str, list[str]] = {}
    for row in exp.rows:
        if row.qtable and (row.twin or row.ablation_of):
            (ablations if row.ablation_of else trained).setdefault(row.qtable, []).append(row.label)
    L = []
    for table, labels in trained.items():
        name, rows = Path(table).name, ", ".join(f"`{x}`" for x in labels)
        try:
            rec = read_seeds(table)
        except SidecarError as exc:  # the experiment refused it before running; a report written later says so
            L.append(f"- `{name}` (rows {rows}): {exc}")
            continue
        if rec is None:
            L.append(f"- `{name}` (rows {rows}) has no training record ({sidecar_path(Path(table)).name}) beside "
                     "it: the seeds it was trained on are not recorded, so this report cannot show they differ "
                     "from these.")
        else:
            L.append(f"- `{name}` (rows {rows}) was trained on seeds {ranges(rec.training)} and evaluated on "
                     f"{ranges(rec.evaluation)} (its `{rec.path.name}`); none is a seed of this experiment.")
    if ablations:
        L.append("- ablation tables, made by `lcn qtable zero|random` and never trained: " + "; ".join(
            f"`{Path(t).name}` ({', '.join(f'`{x}`' for x in labels)})" for t, labels in ablations.items()))
    return L


def twins_section(exp: ExperimentLike, summaries: dict[str, dict]) -> list[str]:
    """report.md's "Learners against their twins": the rule, the seeds, a verdict per criterion, the rows' table."""
    by_label = {row.label: summaries[row.slug] for row in exp.rows}
    seeds = exp.seeds()
    on_test = list(seeds) == list(TEST_SEEDS)
    judged = on_test and exp.ticks == EVAL_TICKS
    L = ["", "## Learners against their twins", "", "THE RULE. " + TWIN_RULE, ""]
    L.append(f"Seeds: this experiment ran seeds {ranges(seeds)} ({exp.trials} trial(s) per row), "
             + ("the test seeds." if on_test else f"not the test seeds ({ranges(TEST_SEEDS)})."))
    L += ["", "The tables must have been trained and evaluated on other seeds:", ""] + (_table_lines(exp) or
                                                                                    ["- (no row boots from a table)"])
    if not judged:
        why = [] if on_test else [f"seeds {ranges(seeds)}, not {ranges(TEST_SEEDS)}"]
        why += [] if exp.ticks == EVAL_TICKS else [f"{exp.ticks:,} ticks, not {EVAL_TICKS:,}"]
        L += ["", f"This experiment is not the evaluation's set-up ({'; '.join(why)}): no verdict counts."]
    L += ["", "| row | against | criterion | numbers | verdict |", "|---|---|---|---|---|"]

    def verdict(ok: bool) -> str:
        word = "pass" if ok else "fail"
        return f"**{word}**" if judged else f"{NOT_EVAL} (at these numbers: {word})"

    shown: list[str] = []
    for row in exp.rows:
        if not row.twin:
            continue
        s, t = by_label[row.label], by_label[row.twin]
        checks = twin_checks(s, t, exp.ticks)
        for name, ok, nums in checks:
            L.append(f"| {row.label} | {row.twin} | {name} | {nums} | {verdict(ok)} |")
        L.append(f"| {row.label} | {row.twin} | all of (a)-(d) | "
                 f"{sum(ok for _, ok, _ in checks)} of 4 pass | {verdict(all(ok for _, ok, _ in checks))} |")
        shown += [x for x in (row.label, row.twin) if x not in shown]
    for row in exp.rows:
        if not row.ablation_of:
            continue
        trained = by_label[row.ablation_of]
        twin_label = next(r.twin for r in exp.rows if r.label == row.ablation_of)
        ok, nums = ablation_check(by_label[row.label], trained, by_label[twin_label], exp.ticks)
        L.append(f"| {row.label} | {row.ablation_of} | clearly worse than the trained row | {nums} | {verdict(ok)} |")
        shown += [x for x in (row.label, row.ablation_of) if x not in shown]
    L += ["", f"These rows ({_PCT}% intervals, Student t over trials; times over the trials that got there):", ""]
    L += results_table([by_label[row.label] for row in exp.rows if row.label in shown])
    return L


def _write_markdown(exp, out: Path, summaries: dict, figures: list[Path], wall_s: float, jobs: int, ran: int,
                    total: int, redone: int = 0) -> Path:
    sc0 = exp.scenario(exp.rows[0], exp.first_seed)
    best = next(iter(summaries.values()))["best_union_mm2"]
    L = [f"# Experiment `{exp.name}`", ""]
    L += [f"{len(exp.rows)} rows x {exp.trials} trials (seeds {exp.first_seed}..{exp.first_seed + exp.trials - 1}) x "
          f"{exp.ticks:,} ticks; this invocation ran {ran} of {total} trials in {wall_s:.1f} s with {jobs} job(s) "
          f"(the others were complete already, made for the same scenario, Q-table and record_every)"
          + (f"; {redone} of the {ran} were redone because their folder held a trial made for another scenario, "
             "Q-table or record_every" if redone else "")
          + f". Means are over trials; ± is the half-width of the "
          f"{int(LEVEL * 100)}% confidence interval (Student t, n - 1 degrees of freedom); fewer than "
          f"{MIN_INTERVAL_N} values show the mean only (n<{MIN_INTERVAL_N}).", ""]
    L += ["## Set-up", "", f"Every row runs this scenario (the resolved `scenario.toml` of row `{exp.rows[0].label}`, "
          "first trial, without its controller and field) with the controller, field, starting table and options "
          "of the table below; each trial's own `scenario.toml` has every value:", "", "```toml",
          _shared_toml(sc0, exp.first_seed), "```", ""]
    L += ["| row | controller | field | starts from | table SHA-256 | options |", "|---|---|---|---|---|---|"]
    for row in exp.rows:
        start = f"`{Path(row.qtable).name}` (trained by lcn train)" if row.qtable else (
            "default (zero) table, learning online" if row.learns else "-")
        opts = ", ".join(f"{k} = {v}" for k, v in row.overrides) or "-"
        sha = _table_sha(exp.trial_dir(out, row, exp.first_seed))
        L.append(f"| {row.label} | {row.controller} | {_field_of(exp.scenario(row, exp.first_seed))} | {start} | "
                 f"{f'`{sha}`' if sha else '-'} | {opts} |")
    L += ["", "## Results", "",
          f"Physical bound on the union area: N pi r_c^2 = {best:,.0f} mm² (discs that touch nobody).", ""]
    L += results_table([summaries[row.slug] for row in exp.rows])
    differences = exp.differences_from_paper()
    L += ["", "## The paper's claims", "", "How a verdict is decided: " + VERDICT_RULE, ""]
    if differences:
        L += ["This experiment is not the paper's set-up (" + "; ".join(differences) + "), so no claim is judged; "
              "the numbers are shown for reference.", ""]
    L += ["| claim (paper) | ours | verdict |", "|---|---|---|"]
    claims = _claims(summaries, judged=not differences)
    for claim, nums, verdict in claims:
        L.append(f"| {claim} | {nums} | **{verdict}** |")
    if not claims:
        L.append("| (none of the paper's claims can be tested with these rows) | | |")
    if any(row.twin or row.ablation_of for row in exp.rows):
        L += twins_section(exp, summaries)
    L += ["", "## Figures", "", "Over time: clusters (top) and the AABB coverage of the largest cluster (bottom), seconds on "
          f"the top axis (30 ticks = 1 s). Thick lines: the mean over trials of each trial's series smoothed by a "
          f"centred moving average over {100 * SMOOTH_FRACTION:g}% of the run (final values in the tables above are "
          f"not smoothed); shaded: the {int(LEVEL * 100)}% confidence band (Student t), clipped to the values a metric "
          f"can take, none below {MIN_INTERVAL_N} trials. Each row has its own colour; rows that boot from a table "
          "are dashed. Snapshots: each row's first trial at the recorded frames nearest the `--snapshots` ticks, "
          "robots in their LED colours (legend below each strip), coverage discs of radius r_c.", ""]
    for p in figures:
        L.append(f"![{p.stem}](figures/{p.name})")
    L += ["", "Per row: `<row>/aggregate.csv` (per tick mean and CI) and `<row>/summary.json`; per trial: "
          "`<row>/trial-<seed>/` with the `lcn run` outputs and `trial.json` (what it was made from).", ""]
    L += ["## Environment", "", "This report was written with:", ""] + markdown_lines() + [""]
    path = out / "report.md"
    path.write_text("\n".join(L) + "\n", encoding="utf-8")
    return path
