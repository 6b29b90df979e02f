"""Comparisons that count training seeds: a paired difference of two recipes, seed s of one
against seed s of the other on the same episodes, with an interval over seeds *and* episodes.

An interval over the pooled episodes of three seeds (`paired_difference` on seed-matched records)
says how sure we are about *these three runs*; it says little about a fourth. Here the per-episode
differences form a (seeds, episodes) matrix and the mean difference gets a stratified bootstrap
interval, as rliable computes it (`StratifiedBootstrap` with `task_bootstrap`): each resample
draws the episodes with replacement and, for every drawn episode, a seed with replacement. The
per-seed means come with it, each with its own paired Student-t interval over episodes, so a
reader sees how much the seeds disagree.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from .envs import records_by_episode

DEFAULT_RESAMPLES = 2000


def _value(record: Any, key: str) -> float:
    value = getattr(record, key)
    return float(bool(value)) if isinstance(value, bool) else float(value)


def difference_matrix(
    a: Mapping[int, Sequence[Any]], b: Mapping[int, Sequence[Any]], key: str
) -> tuple[list[int], list[str], np.ndarray]:
    """(seeds, episode ids, D) with D[s, e] = a's key minus b's key for seed s on episode e.

    Records are the simulator's `EpisodeRecord`s (anything with `episode_id` and the metric as an
    attribute; `success` counts as 0/1). Checked: at least one seed in both, every seed of both on
    the same episodes, each once, finite values."""
    seeds = sorted(set(a) & set(b))
    if not seeds:
        raise ValueError(f"no seed in both recipes (first: {sorted(a)}, second: {sorted(b)})")
    ids: list[str] | None = None
    rows = []
    for s in seeds:
        by_a = records_by_episode(a[s], f"seed {s} of the first recipe's records")
        by_b = records_by_episode(b[s], f"seed {s} of the second recipe's records")
        if by_a.keys() != by_b.keys():
            raise ValueError(f"seed {s}: the two recipes' records cover different episodes")
        seed_ids = sorted(by_a)
        if not seed_ids:
            raise ValueError(f"seed {s}: no episode records")
        if ids is None:
            ids = seed_ids
        elif seed_ids != ids:
            raise ValueError(
                f"seed {s} was evaluated on other episodes than seed {seeds[0]}: a seed-level "
                "interval needs every seed on the same episodes"
            )
        rows.append([_value(by_a[i], key) - _value(by_b[i], key) for i in ids])
    matrix = np.asarray(rows, np.float64)
    if not np.isfinite(matrix).all():
        raise ValueError(f"metric {key!r} is not finite in every episode")
    assert ids is not None
    return seeds, ids, matrix


@contextmanager
def _numpy_global_seed(seed: int) -> Iterator[None]:
    """rliable's stratified resampling draws its indices from numpy's global generator (whatever
    random state it is handed): seed that generator for the call and put its state back after."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def stratified_interval(matrix: np.ndarray, resamples: int = DEFAULT_RESAMPLES, seed: int = 0) -> tuple[float, float]:
    """95% percentile interval of the mean of a (seeds, episodes) matrix by rliable's stratified
    bootstrap over episodes and, within each episode, seeds."""
    from rliable import library as rly

    if matrix.ndim != 2 or matrix.size == 0:
        raise ValueError(f"expected a non-empty (seeds, episodes) matrix, got shape {matrix.shape}")
    with _numpy_global_seed(seed):
        _, intervals = rly.get_interval_estimates(
            {"d": matrix}, lambda scores: np.array([scores.mean()]), reps=resamples, task_bootstrap=True
        )
    lo, hi = intervals["d"][:, 0]
    return float(lo), float(hi)


def _t_interval(values: np.ndarray) -> tuple[float, float]:
    n = len(values)
    m = float(values.mean())
    if n < 2:
        return (m, m)
    from scipy import stats

    h = float(stats.t.ppf(0.975, n - 1)) * float(values.std(ddof=1)) / math.sqrt(n)
    return (m - h, m + h)


def seed_level_difference(
    a: Mapping[int, Sequence[Any]],
    b: Mapping[int, Sequence[Any]],
    key: str,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> dict[str, Any]:
    """Mean of a - b over seeds and episodes with its stratified bootstrap 95% interval, and each
    seed's mean difference with its paired t interval over episodes."""
    seeds, ids, matrix = difference_matrix(a, b, key)
    per_seed = [
        {"seed": s, "diff_mean": float(row.mean()), "diff_ci95": _t_interval(row)} for s, row in zip(seeds, matrix)
    ]
    return {
        "metric": key,
        "seeds": seeds,
        "episodes": len(ids),
        "diff_mean": float(matrix.mean()),
        "diff_ci95": stratified_interval(matrix, resamples, seed),
        "per_seed": per_seed,
    }


def format_seed_level(rows: list[dict[str, Any]]) -> str:
    """Markdown table of `seed_level_difference` rows (rates as %, counts as they are)."""
    lines = [
        "| metric | seeds x episodes | difference [95% CI over seeds and episodes] | per seed [paired t 95% CI] |",
        "|---|---|---|---|",
    ]
    for row in rows:
        scale = 100.0 if row["metric"] in ("success", "spl", "sct") else 1.0
        lo, hi = row["diff_ci95"]
        seeds = "; ".join(
            f"{p['seed']}: {p['diff_mean'] * scale:+.2f} [{p['diff_ci95'][0] * scale:+.2f}, "
            f"{p['diff_ci95'][1] * scale:+.2f}]"
            for p in row["per_seed"]
        )
        lines.append(
            f"| {row['metric']} | {len(row['seeds'])} x {row['episodes']} | "
            f"{row['diff_mean'] * scale:+.2f} [{lo * scale:+.2f}, {hi * scale:+.2f}] | {seeds} |"
        )
    return "\n".join(lines)
