"""Episode starts: the per-map goal cells and their kept fields, cached navigable masks."""

from __future__ import annotations

import numpy as np
import pytest

import scorecard.simulator as sim
from scorecard.simulator import episodes as episodes_module
from scorecard.simulator.episodes import episode_map, goal_cells, sample_episode


def test_goals_per_map_draws_goals_from_fixed_cells_and_computes_each_field_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    computed = []
    real = episodes_module.distance_field
    monkeypatch.setattr(
        episodes_module, "distance_field", lambda nav, goal, res: computed.append(tuple(goal)) or real(nav, goal, res)
    )
    cfg = sim.SimConfig(map_pool_size=1, goals_per_map=3, map_size=(10.0, 12.0))
    rng = np.random.default_rng(0)
    eps = [sample_episode(cfg, rng, f"e{k}") for k in range(30)]
    goals = {ep.goal for ep in eps}
    assert 1 < len(goals) <= 3
    assert len(computed) == len(set(computed)) == len(goals)  # one field per goal cell, ever
    lo, hi = cfg.geodesic_range
    assert all(lo <= ep.geodesic_distance <= hi for ep in eps)
    assert len({ep.start for ep in eps}) == 30  # starts stay free
    # Every world start after the first ones finds its goal field kept with the map.
    before = len(computed)
    vec = sim.make_vector_env(2, cfg, seed=3)
    vec.reset()
    for _ in range(60):
        vec.step(np.zeros(2, np.int64))  # STOP: a new episode every decision
    assert len(vec.records) >= 100 and len(computed) - before <= 3 - len(goals)


def test_goal_cells_are_fixed_per_map_and_named_sets_ignore_the_option() -> None:
    cfg = sim.SimConfig(goals_per_map=4)
    m = episode_map(sample_episode(cfg, np.random.default_rng(1), "x", map_seed=5), cfg)
    assert np.array_equal(goal_cells(m, cfg, 4), goal_cells(m, cfg, 4))
    assert len(set(goal_cells(m, cfg, 4).tolist())) == 4
    plain = sim.get_episode_set("id", 6, seed=3)
    pooled = sim.get_episode_set("id", 6, seed=3, cfg=cfg)
    assert [e.model_dump() for e in plain] == [e.model_dump() for e in pooled]


def test_navigable_mask_is_cached_read_only_and_follows_new_clearance() -> None:
    cfg = sim.SimConfig()
    m = episode_map(sample_episode(cfg, np.random.default_rng(2), "x", map_seed=7), cfg)
    nav = m.navigable(0.3)
    assert m.navigable(0.3) is nav and not nav.flags.writeable
    with pytest.raises(ValueError):
        nav[0, 0] = True
    m._clearance = m.clearance + 1.0  # a new clearance grid (as clutter placement makes)
    assert m.navigable(0.3) is not nav


def test_warm_goal_fields_computes_every_kept_field_ahead(monkeypatch: pytest.MonkeyPatch) -> None:
    from scorecard.simulator.episodes import warm_goal_fields

    cfg = sim.SimConfig(map_pool_size=2, goals_per_map=2, map_size=(10.0, 12.0))
    assert warm_goal_fields(sim.SimConfig()) == 0  # nothing to keep without goals_per_map
    assert warm_goal_fields(cfg) == 4
    assert warm_goal_fields(cfg) == 0
    computed = []
    monkeypatch.setattr(episodes_module, "distance_field", lambda *a: computed.append(a))
    rng = np.random.default_rng(4)
    for k in range(10):
        sample_episode(cfg, rng, f"e{k}")
    assert computed == []


def test_goal_fields_on_a_kept_mask_equal_fields_computed_from_scratch() -> None:
    """The extension of a field into walls is kept per read-only mask and per reachable region;
    it must give the very values a fresh distance transform gives, in either region of a map
    that a wall splits in two, in any order."""
    from scorecard.simulator.geodesic import distance_field

    nav = np.ones((40, 60), bool)
    nav[0, :] = nav[-1, :] = nav[:, 0] = nav[:, -1] = False
    nav[:, 30] = False  # two rooms: a goal reaches only its own
    nav[10:14, 8:20] = False
    kept = nav.copy()
    kept.flags.writeable = False
    goals = [np.array([1.23, 2.07]), np.array([4.51, 1.88]), np.array([0.62, 3.3]), np.array([5.2, 0.9])]
    for goal in goals + goals[::-1]:
        fresh = distance_field(nav.copy(), goal, 0.1).distance
        reused = distance_field(kept, goal, 0.1).distance
        np.testing.assert_array_equal(reused, fresh)
        cell = (int(goal[1] / 0.1), int(goal[0] / 0.1))
        assert fresh[cell] < 0.1  # the goal's own room is the marched one
