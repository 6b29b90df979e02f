"""The report of a site evaluation: per round and arm, success rate, human and glass collisions
with 95% intervals; the memory arms against context = 0 from a round on, paired on the same
episodes, with an interval over training seeds and episodes (src/scorecard/trainer/stats.py); a learning-curve
figure.

Records are `run_site_job`'s: each an episode record with its `site`, `round` (1 = the fleet's
first visit) and `robot`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

ARM_LABELS = {
    "shared": "shared buffer",
    "own": "own buffer per robot",
    "context0": "context = 0",
    "control": "control (no memory)",
}
ROUND_METRICS = ("success", "human_collisions", "glass_collisions")


def glass_collisions(record: dict[str, Any]) -> float:
    return float((record.get("extra") or {}).get("glass_collisions", 0))


def _metric(record: dict[str, Any], key: str) -> float:
    if key == "glass_collisions":
        return glass_collisions(record)
    return float(bool(record[key])) if key == "success" else float(record[key])


def per_round(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per round: n, SR with a Wilson interval, mean human and glass collisions with t intervals."""
    from scorecard.trainer.envs import t_interval, wilson

    rounds = sorted({int(r["round"]) for r in records})
    out = []
    for rnd in rounds:
        part = [r for r in records if int(r["round"]) == rnd]
        wins = sum(bool(r["success"]) for r in part)
        row: dict[str, Any] = {
            "round": rnd,
            "n": len(part),
            "success": {"mean": wins / len(part), "ci95": wilson(wins, len(part))},
        }
        for key in ("human_collisions", "glass_collisions"):
            v = np.array([_metric(r, key) for r in part])
            row[key] = {"mean": float(v.mean()), "ci95": t_interval(v)}
        out.append(row)
    return out


def _as_records(rows: list[dict[str, Any]]) -> list[Any]:
    """Episode records for pairing, with glass collisions as a field of their own."""
    from types import SimpleNamespace

    return [
        SimpleNamespace(
            episode_id=r["episode_id"],
            success=bool(r["success"]),
            human_collisions=float(r["human_collisions"]),
            glass_collisions=glass_collisions(r),
            spl=float(r["spl"]),
        )
        for r in rows
    ]


def from_round(rows: list[dict[str, Any]], first: int) -> list[dict[str, Any]]:
    return [r for r in rows if int(r["round"]) >= first]


def seed_level_pairs(
    by_arm: dict[str, dict[int, list[dict[str, Any]]]],
    a: str,
    b: str,
    first_round: int,
    metrics: tuple[str, ...] = ROUND_METRICS,
) -> list[dict[str, Any]]:
    """a - b from `first_round` on, memory seed s of a against seed s of b, on the same episodes:
    the stratified (seed, episode) interval and each seed's own difference; plus the ratio of
    the means a / b (pooled) for collisions."""
    from scorecard.trainer.stats import seed_level_difference

    seeds = sorted(set(by_arm[a]) & set(by_arm[b]))
    ra = {s: _as_records(from_round(by_arm[a][s], first_round)) for s in seeds}
    rb = {s: _as_records(from_round(by_arm[b][s], first_round)) for s in seeds}
    rows = []
    for key in metrics:
        row = seed_level_difference(ra, rb, key)
        mean_b = np.mean([getattr(x, key) for s in seeds for x in rb[s]])
        mean_a = np.mean([getattr(x, key) for s in seeds for x in ra[s]])
        row["a_mean"], row["b_mean"] = float(mean_a), float(mean_b)
        row["relative"] = float(mean_a / mean_b - 1.0) if mean_b > 0 else float("nan")
        rows.append(row)
    return rows


def rounds_to_reach(curve: list[dict[str, Any]], target: float) -> int | None:
    """The first round whose success rate reaches `target` (None: never)."""
    for point in curve:
        if point["success"]["mean"] >= target:
            return int(point["round"])
    return None


def round_slope(rows: list[dict[str, Any]], key: str = "success") -> dict[str, Any]:
    """Least-squares slope of the metric against the round over every episode, with a t 95%
    interval: does an arm change over rounds (one that cannot adapt should not)?"""
    from scipy import stats

    x = np.array([float(r["round"]) for r in rows])
    y = np.array([_metric(r, key) for r in rows])
    fit = stats.linregress(x, y)
    h = float(stats.t.ppf(0.975, len(x) - 2)) * float(fit.stderr)
    return {"metric": key, "slope": float(fit.slope), "ci95": (float(fit.slope) - h, float(fit.slope) + h)}


def markdown_rounds(curves: dict[str, list[dict[str, Any]]]) -> str:
    """One table: a row per round, per arm SR % / HC / glass (mean [95% CI])."""
    arms = list(curves)
    head = "| round | " + " | ".join(f"{ARM_LABELS.get(a, a)}: SR % / HC / glass" for a in arms) + " |"
    lines = [head, "|---|" + "---|" * len(arms)]
    rounds = sorted({p["round"] for c in curves.values() for p in c})
    for rnd in rounds:
        cells = []
        for a in arms:
            p = next((q for q in curves[a] if q["round"] == rnd), None)
            if p is None:
                cells.append("-")
                continue
            s, h, g = p["success"], p["human_collisions"], p["glass_collisions"]
            cells.append(
                f"{s['mean'] * 100:.1f} [{s['ci95'][0] * 100:.1f}, {s['ci95'][1] * 100:.1f}] / "
                f"{h['mean']:.2f} [{h['ci95'][0]:.2f}, {h['ci95'][1]:.2f}] / {g['mean']:.2f}"
            )
        lines.append(f"| {rnd} (n {p['n'] if p else '-'}) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_rounds(curves: dict[str, list[dict[str, Any]]], out: str | Path, title: str) -> Path:
    """SR and human collisions against the round, one line per arm, 95% bands."""
    from scorecard.trainer.plots import headless_pyplot, save_figure

    plt = headless_pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for arm, curve in curves.items():
        x = [p["round"] for p in curve]
        for ax, key, scale in ((axes[0], "success", 100.0), (axes[1], "human_collisions", 1.0)):
            mean = np.array([p[key]["mean"] for p in curve]) * scale
            lo = np.array([p[key]["ci95"][0] for p in curve]) * scale
            hi = np.array([p[key]["ci95"][1] for p in curve]) * scale
            ax.plot(x, mean, marker="o", label=ARM_LABELS.get(arm, arm))
            ax.fill_between(x, lo, hi, alpha=0.12)
    axes[0].set_ylabel("success rate (%)")
    axes[1].set_ylabel("human collisions per episode")
    for ax in axes:
        ax.set_xlabel("round (each robot's visit to the site)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, out, dpi=110)
