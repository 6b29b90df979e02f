"""Coming back to a map: training blocks on fresh maps (`map_repeat`), sets played in map rounds."""

from __future__ import annotations

import numpy as np
import pytest

import scorecard.simulator as sim
from scorecard.simulator.episodes import EVAL_SEED_BASE, FRESH_MAP_SEED_BASE, training_draw

SMALL = dict(crowd={"rho_max": 0.1}, map_size=(8.0, 10.0))


def test_map_repeat_plays_blocks_of_episodes_on_fresh_maps() -> None:
    cfg = sim.SimConfig(map_repeat=3, **SMALL)
    eps = [training_draw(cfg, 7, 2, k) for k in range(9)]
    maps = [e.map_seed for e in eps]
    assert maps[0] == maps[1] == maps[2] != maps[3] == maps[4] == maps[5] != maps[6]
    assert len(set(maps)) == 3 and min(maps) >= FRESH_MAP_SEED_BASE  # neither pool nor sets
    assert len({(e.start, e.goal) for e in eps}) == 9  # new start and goal every episode
    # Another world or another seed gets other maps; the draw stays a function of its key.
    assert training_draw(cfg, 7, 3, 0).map_seed not in maps
    assert training_draw(cfg, 8, 2, 0).map_seed not in maps
    assert training_draw(cfg, 7, 2, 4) == eps[4]
    # Without the option, maps come from the pool.
    pooled = sim.SimConfig(map_pool_size=4, **SMALL)
    assert {training_draw(pooled, 7, 2, k).map_seed for k in range(20)} <= set(range(4))


def test_map_repeat_reaches_the_vector_env() -> None:
    cfg = sim.SimConfig(map_repeat=2, **SMALL)
    env = sim.make_vector_env(2, cfg, seed=5)
    env.reset()
    played: dict[int, list[int]] = {0: [env.world.episodes[0].map_seed], 1: [env.world.episodes[1].map_seed]}
    for _ in range(11):  # 12 episodes a world
        env.step(np.zeros(2, np.int64))  # STOP: a new episode every decision
        for i in (0, 1):
            played[i].append(env.world.episodes[i].map_seed)
    for seeds in played.values():  # episodes (0, 1), (2, 3), ... of a world share a map
        assert all(s >= FRESH_MAP_SEED_BASE for s in seeds)
        assert seeds[0::2] == seeds[1::2] and len(set(seeds)) == len(seeds) // 2


def test_map_rounds_puts_each_maps_episodes_in_rounds() -> None:
    episodes = sim.get_episode_set("ood", 12, 0)  # 5 per map: maps of 5, 5 and 2 episodes
    rounds = sim.by_map_rounds(episodes)
    assert sorted(e.episode_id for e in rounds) == sorted(e.episode_id for e in episodes)
    assert [e.episode_id[-2:] for e in rounds] == [
        "00",
        "05",
        "10",
        "01",
        "06",
        "11",
        "02",
        "07",
        "03",
        "08",
        "04",
        "09",
    ]
    maps = [e.map_seed for e in rounds]
    assert maps[:3] == [EVAL_SEED_BASE, EVAL_SEED_BASE + 1, EVAL_SEED_BASE + 2]
    assert sim.by_map_rounds([]) == []


def test_eval_job_names_a_wrong_order() -> None:
    from pydantic import ValidationError

    from scorecard.trainer.memory.evaluate import EvalJob

    assert EvalJob(checkpoint="x", setting="online", order="map_rounds").order == "map_rounds"
    with pytest.raises(ValidationError, match="order"):
        EvalJob(checkpoint="x", setting="online", order="by_map")
