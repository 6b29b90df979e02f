"""Per-episode navigation metrics (SR, SPL, SCT, collisions) and aggregates with 95% intervals.

SPL (Anderson et al. 2018): S * l / max(p, l), l = geodesic start distance, p = path length.
SCT (Yokoyama et al. 2021): S * T* / max(C, T*), C = completion time. Our T* is the fastest time
the robot's *kinematic limits* allow along the geodesic path: pivot in place at w_max to face the
first segment, straight segments at v_max, and each corner either as an arc at (v_max, w_max)
(radius v_max / w_max, cutting the corner) when both adjacent segments can hold the arc's tangents,
or as a pivot in place otherwise. It ignores acceleration, so it is a lower bound for the
second-order dynamics; SCT values are only comparable under the same T* definition.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np


@dataclass
class EpisodeRecord:
    episode_id: str
    success: bool
    spl: float
    sct: float
    human_collisions: int
    env_collisions: int
    path_length: float
    time_s: float
    steps: int
    min_person_distance: float
    geodesic_start_distance: float
    optimal_time_s: float
    final_geodesic_distance: float
    stopped: bool
    truncated: bool
    scenario: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EpisodeRecord:
        return cls(**d)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def spl(success: bool, shortest: float, path_length: float) -> float:
    if not success:
        return 0.0
    return float(shortest / max(path_length, shortest)) if shortest > 0 else 1.0


def sct(success: bool, optimal_time: float, completion_time: float) -> float:
    if not success:
        return 0.0
    return float(optimal_time / max(completion_time, optimal_time)) if optimal_time > 0 else 1.0


def fastest_time(path: np.ndarray, start_heading: float, v_max: float, w_max: float) -> float:
    """T*: pivot + straight segments at v_max + arcs (or pivots) at corners. See module doc."""
    path = np.asarray(path, float)
    seg = np.diff(path, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    keep = lengths > 1e-9
    seg, lengths = seg[keep], lengths[keep]
    if len(seg) == 0:
        return 0.0
    heads = np.arctan2(seg[:, 1], seg[:, 0])
    t = abs(_wrap(heads[0] - start_heading)) / w_max + lengths.sum() / v_max
    radius = v_max / w_max
    for j in range(1, len(seg)):
        phi = abs(_wrap(heads[j] - heads[j - 1]))
        tangent = radius * math.tan(phi / 2) if phi < math.pi - 1e-6 else math.inf
        if tangent <= 0.5 * min(lengths[j - 1], lengths[j]):
            t += phi / w_max - 2 * tangent / v_max  # arc at full speed replaces two tangent lengths
        else:
            t += phi / w_max  # pivot in place
    return float(t)


def wilson(successes: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a proportion (well behaved near 0 and 1)."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (centre - half, centre + half)


def t_interval(values: np.ndarray) -> tuple[float, float]:
    """Student-t 95% interval of the mean."""
    n = len(values)
    if n < 2:
        m = float(values.mean()) if n else float("nan")
        return (m, m)
    m, se = float(values.mean()), float(values.std(ddof=1) / math.sqrt(n))
    from scipy import stats  # here, not at import: it is most of a fresh process's import time

    h = float(stats.t.ppf(0.975, n - 1)) * se
    return (m - h, m + h)


AGGREGATED = (
    "spl",
    "sct",
    "human_collisions",
    "env_collisions",
    "path_length",
    "time_s",
    "min_person_distance",
    "geodesic_start_distance",
)


def aggregate(records: Iterable[EpisodeRecord]) -> dict[str, Any]:
    """Means with 95% CIs: Wilson for the success rate, Student-t for every other metric.

    min_person_distance ignores episodes without people (inf).
    """
    recs = list(records)
    n = len(recs)
    out: dict[str, Any] = {"n": n}
    s = sum(bool(r.success) for r in recs)
    out["success"] = {"mean": s / n if n else float("nan"), "ci95": wilson(s, n)}
    for key in AGGREGATED:
        v = np.array([float(getattr(r, key)) for r in recs])
        v = v[np.isfinite(v)]
        lo, hi = t_interval(v)
        if key != "min_person_distance":  # counts, lengths, times and ratios cannot go below 0
            lo = max(lo, 0.0) if np.isfinite(lo) else lo
        if key in ("spl", "sct"):  # nor can SPL and SCT exceed 1
            hi = min(hi, 1.0) if np.isfinite(hi) else hi
        out[key] = {"mean": float(v.mean()) if len(v) else float("nan"), "ci95": (lo, hi)}
    return out


PAIRED = ("success", "spl", "sct", "human_collisions", "env_collisions", "time_s")  # compared by default
# Every numeric field of a record can be paired (flags count as 0/1).
PAIRABLE = tuple(f.name for f in fields(EpisodeRecord) if f.type in ("bool", "int", "float"))


def paired_difference(
    a: Iterable[EpisodeRecord], b: Iterable[EpisodeRecord], key: str, resamples: int = 2000, seed: int = 0
) -> dict[str, Any]:
    """A metric of two policies on the *same* episodes: the mean of the per-episode differences
    a - b with a paired Student-t 95% interval, and the ratio of the means a / b with a paired
    bootstrap 95% interval (percentiles over `resamples` resamplings of the episodes, seeded).

    Pairing cancels what the episodes share (a long route, a crowded doorway), so the interval of
    the difference is much tighter than the two separate intervals suggest. `success` counts as
    0/1. Both lists must hold the same episode ids, each once.
    """
    return paired_difference_of_runs([a], b, key, resamples, seed)


def paired_difference_of_runs(
    runs: Sequence[Iterable[EpisodeRecord]], b: Iterable[EpisodeRecord], key: str, resamples: int = 2000, seed: int = 0
) -> dict[str, Any]:
    """`paired_difference` with the first policy's value per episode averaged over several runs
    of it (seeds of one recipe) on the same episodes: a recipe against a fixed policy. The
    interval is over episodes; it shrinks the runs' own noise by averaging, it does not model
    the spread between runs (look at each run on its own for that)."""
    b = list(b)
    if not runs:
        raise ValueError("no runs of the first policy to compare")
    pairs = [_pair(a, b, key) for a in runs]
    va, vb = np.mean([p[0] for p in pairs], axis=0), pairs[0][1]
    diff = va - vb
    ratio, ratio_ci = float("nan"), (float("nan"), float("nan"))
    if vb.sum() > 0:
        ratio = float(va.mean() / vb.mean())
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, len(va), size=(resamples, len(va)))
        den = vb[idx].mean(1)
        r = va[idx].mean(1)[den > 0] / den[den > 0]
        ratio_ci = (float(np.percentile(r, 2.5)), float(np.percentile(r, 97.5)))
    return {
        "metric": key,
        "n": len(va),
        "runs": len(runs),
        "a_mean": float(va.mean()),
        "b_mean": float(vb.mean()),
        "diff_mean": float(diff.mean()),
        "diff_ci95": t_interval(diff),
        "ratio": ratio,
        "ratio_ci95": ratio_ci,
    }


def _pair(
    a: Iterable[EpisodeRecord], b: Iterable[EpisodeRecord], key: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The metric of a and of b, and their success flags, in one episode order; checked: a known
    metric, the same episodes, each once, finite values."""
    if key not in PAIRABLE:
        raise ValueError(f"unknown metric {key!r}; expected one of {list(PAIRABLE)}")
    by_a = records_by_episode(a, "the first set of records")
    by_b = records_by_episode(b, "the second set of records")
    if by_a.keys() != by_b.keys():
        only_a, only_b = sorted(by_a.keys() - by_b.keys()), sorted(by_b.keys() - by_a.keys())
        raise ValueError(
            f"the two sets of records cover different episodes: {len(only_a)} only in the "
            f"first (e.g. {only_a[:3]}), {len(only_b)} only in the second (e.g. {only_b[:3]})"
        )
    if not by_a:
        raise ValueError("no episode records to compare")
    ids = sorted(by_a)
    success = [np.array([bool(by[i].success) for i in ids]) for by in (by_a, by_b)]
    return _values(by_a, ids, key), _values(by_b, ids, key), success[0], success[1]


def _values(by_id: dict[str, EpisodeRecord], ids: list[str], key: str) -> np.ndarray:
    values = np.array([float(getattr(by_id[i], key)) for i in ids], dtype=np.float64)
    if not np.isfinite(values).all():
        raise ValueError(f"metric {key!r} is not finite in every episode (min_person_distance without people?)")
    return values


def records_by_episode(records: Iterable[Any], which: str) -> dict[str, Any]:
    """Records (anything with an `episode_id`) by their episode id, each episode once; `which`
    names the records in the error ("the first set of records")."""
    out: dict[str, Any] = {}
    for r in records:
        if r.episode_id in out:
            raise ValueError(f"episode {r.episode_id!r} appears twice in {which}")
        out[r.episode_id] = r
    return out


JOINT_OUTCOMES = ("both succeed", "only the first fails", "only the second fails", "both fail")


def paired_by_outcome(a: Iterable[EpisodeRecord], b: Iterable[EpisodeRecord], key: str) -> list[dict[str, Any]]:
    """Where a paired difference comes from: the episodes split by which of the two policies
    succeeded, with each group's means and its share of the total difference a - b.

    An agent that gets lost runs the whole decision budget among people, so its failures can hold
    most of its extra contacts; this tells that apart from touching people more often on the way.
    """
    va, vb, sa, sb = _pair(a, b, key)
    groups = dict(zip(JOINT_OUTCOMES, (sa & sb, ~sa & sb, sa & ~sb, ~sa & ~sb)))
    total = float((va - vb).sum())
    rows = []
    for name, mask in groups.items():
        n = int(mask.sum())
        diff = float((va[mask] - vb[mask]).sum())
        rows.append(
            {
                "group": name,
                "n": n,
                "a_mean": float(va[mask].mean()) if n else float("nan"),
                "b_mean": float(vb[mask].mean()) if n else float("nan"),
                "diff_sum": diff,
                "share": diff / total if total else float("nan"),
            }
        )
    return rows


def _percent(share: float) -> str:
    if math.isnan(share):
        return "n/a"
    text = f"{share:.0%}"
    return "0%" if text == "-0%" else text


def format_by_outcome(rows: list[dict[str, Any]], key: str, a_name: str, b_name: str) -> str:
    """Markdown table of `paired_by_outcome` rows."""
    lines = [
        f"| {key}: episodes where | n | {a_name} | {b_name} | sum of differences | share |",
        "|---|---|---|---|---|---|",
    ]
    for row in rows:
        if not row["n"]:
            lines.append(f"| {row['group']} | 0 | - | - | - | - |")
            continue
        lines.append(
            f"| {row['group']} | {row['n']} | {row['a_mean']:.2f} | {row['b_mean']:.2f} | "
            f"{row['diff_sum']:+.1f} | {_percent(row['share'])} |"
        )
    return "\n".join(lines)


def format_paired(rows: list[dict[str, Any]], a_name: str, b_name: str) -> str:
    """Markdown table of `paired_difference` rows (rates and ratios as %, counts as they are)."""
    lines = [
        f"| metric | n | {a_name} | {b_name} | difference [95% CI] | ratio [95% CI] |",
        "|---|---|---|---|---|---|",
    ]
    for row in rows:
        scale = 100.0 if row["metric"] in ("success", "spl", "sct") else 1.0
        lo, hi = row["diff_ci95"]
        rlo, rhi = row["ratio_ci95"]
        lines.append(
            f"| {row['metric']} | {row['n']} | {row['a_mean'] * scale:.2f} | {row['b_mean'] * scale:.2f} | "
            f"{row['diff_mean'] * scale:+.2f} [{lo * scale:+.2f}, {hi * scale:+.2f}] | "
            f"{row['ratio']:.3f} [{rlo:.3f}, {rhi:.3f}] |"
        )
    return "\n".join(lines)


# The two table layouts of `aggregate` results, both "mean [95% CI]" per cell: `format_table`, a
# row per run (`scorecard sim baselines`), and `format_columns`, a row per metric and a column
# per run (the paper's tables: `scorecard eval`, `table1`, `reproduce`, `fleet`).


def format_table(results: dict[str, dict[str, Any]]) -> str:
    """Markdown table: rows = runs, columns = SR/SPL/SCT (%), HC, EC (mean [CI])."""
    cols = [
        ("success", "SR %", 100),
        ("spl", "SPL %", 100),
        ("sct", "SCT %", 100),
        ("human_collisions", "HC", 1),
        ("env_collisions", "EC", 1),
    ]
    lines = ["| run | n | " + " | ".join(c[1] for c in cols) + " |", "|---|---|" + "---|" * len(cols)]
    for name, agg in results.items():
        cells = []
        for key, _, scale in cols:
            m, (lo, hi) = agg[key]["mean"], agg[key]["ci95"]
            cells.append(
                f"{m * scale:.1f} [{lo * scale:.1f}, {hi * scale:.1f}]"
                if scale == 100
                else f"{m:.2f} [{lo:.2f}, {hi:.2f}]"
            )
        lines.append(f"| {name} | {agg['n']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# Rows of the paper's tables: (record key, label, scale, "higher is better").
COLUMN_METRICS = (
    ("success", "SR (%)", 100.0, True),
    ("spl", "SPL (%)", 100.0, True),
    ("sct", "SCT (%)", 100.0, True),
    ("human_collisions", "#HC", 1.0, False),
    ("env_collisions", "#EC", 1.0, False),
)


def format_columns(columns: dict[str, dict[str, Any]], blank: dict[str, set[str]] | None = None) -> str:
    """Paper-style markdown table: one row per metric, one column per evaluated setting, each
    cell "mean [95% CI]". `blank` names metrics printed "n.a." per column (#HC without crowd)."""
    blank = blank or {}
    names = list(columns)
    lines = ["| metric | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for key, label, scale, better in COLUMN_METRICS:
        cells = []
        for name in names:
            s = columns[name].get(key)
            if s is None or key in blank.get(name, set()):
                cells.append("n.a.")
            else:
                lo, hi = s["ci95"]
                cells.append(f"{s['mean'] * scale:.2f} [{lo * scale:.2f}, {hi * scale:.2f}]")
        arrow = "↑" if better else "↓"
        lines.append(f"| {label} {arrow} | " + " | ".join(cells) + " |")
    lines.append("| episodes | " + " | ".join(str(columns[n]["n"]) for n in names) + " |")
    return "\n".join(lines) + "\n"


def format_evaluation(name: str, summary: dict[str, Any], ends: dict[str, Any], crowd: bool = True) -> str:
    """`scorecard eval`'s text: the column table of one run (#HC "n.a." on a set without crowd)
    and the paragraph of how its episodes ended (`format_outcomes`)."""
    table = format_columns({name: summary}, blank=None if crowd else {name: {"human_collisions"}})
    return table + "\n" + format_outcomes(ends) + "\n"


def records_from_dicts(rows: Iterable[dict[str, Any]]) -> list[EpisodeRecord]:
    """JSON episode records back as EpisodeRecords (keys a record does not have are dropped)."""
    known = {f.name for f in fields(EpisodeRecord)}
    return [EpisodeRecord.from_dict({k: v for k, v in r.items() if k in known}) for r in rows]


def outcomes(records: Iterable[EpisodeRecord]) -> dict[str, Any]:
    """How episodes ended: success, a STOP away from the goal, or the decision budget running out.

    Failure modes tell apart an agent that gives up (early STOP far from the goal) from one that
    gets lost (time-out with little geodesic progress), which SR alone cannot.
    """
    recs = list(records)
    successes = sum(bool(r.success) for r in recs)
    failed_stop = [r for r in recs if not r.success and r.stopped]
    timed_out = [r for r in recs if not r.success and not r.stopped and r.truncated]

    def median(values: list[float]) -> float:
        return float(np.median(values)) if values else float("nan")

    def contact_rate(group: list[EpisodeRecord]) -> float:
        """Human contacts per 100 decisions over a group (its decisions pooled)."""
        decisions = sum(r.steps for r in group)
        return 100.0 * sum(r.human_collisions for r in group) / decisions if decisions else float("nan")

    contacts = sum(r.human_collisions for r in recs)
    return {
        "n": len(recs),
        "success": successes,
        "failed_stop": len(failed_stop),
        "failed_stop_median_distance_m": median([r.final_geodesic_distance for r in failed_stop]),
        "failed_stop_median_steps": median([r.steps for r in failed_stop]),
        "timed_out": len(timed_out),
        "timed_out_median_progress_m": median(
            [r.geodesic_start_distance - r.final_geodesic_distance for r in timed_out]
        ),
        "timed_out_median_start_distance_m": median([r.geodesic_start_distance for r in timed_out]),
        "timed_out_median_path_m": median([r.path_length for r in timed_out]),
        "other_failures": len(recs) - successes - len(failed_stop) - len(timed_out),
        # #HC per episode mixes how often the robot touches people with how long it is among
        # them; a lost episode runs the whole budget. These split the two.
        "human_contacts_per_100_decisions": contact_rate(recs),
        "human_contacts_per_100_decisions_success": contact_rate([r for r in recs if r.success]),
        "human_contacts_share_timed_out": (
            sum(r.human_collisions for r in timed_out) / contacts if contacts else float("nan")
        ),
    }


def format_outcomes(o: dict[str, Any]) -> str:
    """One markdown paragraph for `outcomes` (medians only for outcomes that happened)."""
    n = max(o["n"], 1)
    stops = f"{o['failed_stop']} STOP away from the goal"
    if o["failed_stop"]:
        stops += (
            f" (median {o['failed_stop_median_distance_m']:.1f} m left, after "
            f"{o['failed_stop_median_steps']:.0f} decisions)"
        )
    timeouts = f"{o['timed_out']} out of decisions"
    if o["timed_out"]:
        timeouts += (
            f" (median progress {o['timed_out_median_progress_m']:.1f} m of "
            f"{o['timed_out_median_start_distance_m']:.1f} m, along {o['timed_out_median_path_m']:.1f} m "
            "of path)"
        )
    text = (
        f"How the {o['n']} episodes ended: {o['success']} success ({o['success'] / n:.1%}); {stops}; "
        f"{timeouts}; {o['other_failures']} ended otherwise (a collision, with `end_on_collision`)."
    )
    share = o.get("human_contacts_share_timed_out", float("nan"))
    if not math.isnan(share):  # there were contacts with people
        text += (
            f" Human contacts per 100 decisions: {o['human_contacts_per_100_decisions']:.1f} overall, "
            f"{o['human_contacts_per_100_decisions_success']:.1f} in successes; "
            f"{share:.0%} of them in time-outs."
        )
    return text
