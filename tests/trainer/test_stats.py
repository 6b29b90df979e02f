"""Seed-level comparisons (src/scorecard/trainer/stats.py): the (seed, episode) matrix, rliable's stratified
bootstrap against a reference written here, and the checks on the records."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from scorecard.trainer.stats import difference_matrix, format_seed_level, seed_level_difference, stratified_interval


@dataclass
class Rec:
    episode_id: str
    success: bool
    human_collisions: float = 0.0


def runs(values: dict[int, list[float]], key: str = "human_collisions") -> dict[int, list[Rec]]:
    return {s: [Rec(f"ep{i}", True, **{key: v}) for i, v in enumerate(vals)] for s, vals in values.items()}


def test_matrix_is_seed_by_episode_differences():
    a = runs({1: [3.0, 1.0], 2: [0.0, 2.0]})
    b = runs({1: [1.0, 1.0], 2: [1.0, 0.0], 3: [5.0, 5.0]})  # seed 3 has no partner: left out
    seeds, ids, m = difference_matrix(a, b, "human_collisions")
    assert seeds == [1, 2] and ids == ["ep0", "ep1"]
    np.testing.assert_array_equal(m, [[2.0, 0.0], [-1.0, 2.0]])


def test_success_counts_as_zero_one():
    a = {1: [Rec("e", True)]}
    b = {1: [Rec("e", False)]}
    assert difference_matrix(a, b, "success")[2].tolist() == [[1.0]]


@pytest.mark.parametrize(
    "a, b, message",
    [
        (runs({1: [1.0]}), runs({2: [1.0]}), "no seed in both"),
        (runs({1: [1.0, 2.0]}), runs({1: [1.0]}), "different episodes"),
        (runs({1: [1.0], 2: [1.0, 2.0]}), runs({1: [1.0], 2: [1.0, 2.0]}), "other episodes than seed 1"),
        ({1: [Rec("e", True), Rec("e", True)]}, {1: [Rec("e", True)]}, "appears twice in seed 1 of the first"),
        (runs({1: [float("nan")]}), runs({1: [1.0]}), "not finite"),
    ],
)
def test_bad_records_are_refused(a, b, message):
    with pytest.raises(ValueError, match=message):
        difference_matrix(a, b, "human_collisions")


def test_constant_differences_give_a_point_interval():
    lo, hi = stratified_interval(np.full((3, 20), 0.25))
    assert lo == pytest.approx(0.25) and hi == pytest.approx(0.25)


def reference_interval(m: np.ndarray, reps: int, rng: np.random.Generator) -> tuple[float, float]:
    """Episodes drawn with replacement, then a seed drawn for every drawn episode's cell."""
    s, e = m.shape
    means = []
    for _ in range(reps):
        cols = rng.integers(0, e, e)
        rows = rng.integers(0, s, (s, e))
        means.append(m[rows, cols[None, :]].mean())
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def test_interval_matches_a_stratified_bootstrap_over_seeds_and_episodes():
    rng = np.random.default_rng(3)
    # Seeds that disagree: seed effects +0.4, 0, -0.2 on top of episode noise.
    m = rng.normal(0.0, 1.0, (3, 60)) + np.array([[0.4], [0.0], [-0.2]])
    lo, hi = stratified_interval(m, resamples=4000)
    ref_lo, ref_hi = reference_interval(m, 4000, rng)
    assert lo < m.mean() < hi
    assert lo == pytest.approx(ref_lo, abs=0.04) and hi == pytest.approx(ref_hi, abs=0.04)


def test_seeded_and_leaves_numpy_global_state_alone():
    m = np.random.default_rng(0).normal(0, 1, (2, 30))
    np.random.seed(123)
    expected_next = np.random.random()
    np.random.seed(123)
    first = stratified_interval(m, resamples=500, seed=7)
    assert np.random.random() == expected_next
    assert stratified_interval(m, resamples=500, seed=7) == first
    assert stratified_interval(m, resamples=500, seed=8) != first


def test_seed_level_difference_reports_each_seed():
    a = runs({1: [2.0, 2.0, 2.0], 2: [0.0, 1.0, 2.0]})
    b = runs({1: [1.0, 1.0, 1.0], 2: [1.0, 1.0, 1.0]})
    row = seed_level_difference(a, b, "human_collisions", resamples=500)
    assert row["seeds"] == [1, 2] and row["episodes"] == 3
    assert row["diff_mean"] == pytest.approx(0.5)
    assert [p["diff_mean"] for p in row["per_seed"]] == pytest.approx([1.0, 0.0])
    assert row["per_seed"][0]["diff_ci95"] == pytest.approx((1.0, 1.0))
    lo, hi = row["per_seed"][1]["diff_ci95"]
    assert lo < 0.0 < hi
    table = format_seed_level([row])
    assert "| human_collisions | 2 x 3 | +0.50 [" in table and "1: +1.00 [+1.00, +1.00]" in table
