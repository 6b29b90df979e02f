"""The vector env's prefetch helper (src/scorecard/simulator/prefetch.py): next episodes and their goal fields
come from another process, and a helper that fails or dies is an error that names it. That
prefetching changes no number is `test_traces.py`'s prefetched case; here, that the helper's
answers are what gets played, after a reset too."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest

import scorecard.simulator as sim
from scorecard.simulator import episodes
from scorecard.simulator.prefetch import EpisodePrefetcher
from scorecard.simulator.robot import STOP

CFG = sim.SimConfig(crowd={"rho_max": 0.1}, map_pool_size=3, map_size=(8.0, 10.0))


def _play(env: sim.CrowdNavVectorEnv, steps: int) -> list[dict]:
    """STOP-heavy random actions: most episodes end within a few decisions."""
    rng = np.random.default_rng(0)
    for _ in range(steps):
        acts = np.where(rng.random(env.num_envs) < 0.3, STOP, rng.integers(0, 29, env.num_envs))
        env.step(acts)
    return [r.to_dict() for r in env.records]


def _played_from_the_helper(
    env: sim.CrowdNavVectorEnv, steps: int, monkeypatch: pytest.MonkeyPatch
) -> tuple[list[dict], int]:
    """Records of `steps` steps after the helper has answered its first requests, and how
    many goal fields this process computed meanwhile."""
    env._prefetch.settle()
    computed: list[int] = []
    original = episodes.distance_field
    with monkeypatch.context() as patch:
        patch.setattr(episodes, "distance_field", lambda *a: computed.append(1) or original(*a))
        hits = env._prefetch.hits
        records = _play(env, steps)
        assert env._prefetch.hits >= hits + env.num_envs  # every world's second episode
    return records, len(computed)


def test_prefetched_episodes_come_from_the_helper_and_are_the_same(monkeypatch: pytest.MonkeyPatch) -> None:
    env = sim.make_vector_env(3, CFG, seed=11, prefetch=True)
    env.reset()
    got, computed = _played_from_the_helper(env, 20, monkeypatch)
    env.reset(seed=12)  # a new seed: what was prepared for seed 11 is dropped, not played
    again, _ = _played_from_the_helper(env, 20, monkeypatch)
    env.close()
    assert len(got) > 6 and len(again) > 6
    # Only the episodes the helper had not answered in time were computed here.
    assert computed < len(got)
    plain = sim.make_vector_env(3, CFG, seed=11)
    plain.reset()
    assert _play(plain, 20) == got
    plain.reset(seed=12)
    assert _play(plain, 20) == again
    plain.close()


def test_close_stops_the_helper_and_a_killed_helper_is_an_error() -> None:
    env = sim.make_vector_env(2, CFG, seed=3, prefetch=True)
    env.reset()
    helper = env._prefetch._proc
    os.kill(helper.pid, signal.SIGKILL)
    helper.wait(10)
    with pytest.raises(RuntimeError, match="prefetch helper exited"):
        _play(env, 40)
    env.close()
    env = sim.make_vector_env(2, CFG, seed=3, prefetch=True)
    env.reset()
    helper = env._prefetch._proc
    env.close()
    assert helper.poll() is not None


def test_a_failure_in_the_helper_is_raised_with_its_traceback(tmp_path) -> None:  # noqa: ANN001
    eps = sim.get_episode_set("id", 2)
    broken = eps[0].model_copy(update={"episode_id": "broken", "replay_file": str(tmp_path / "none.csv")})
    env = sim.make_vector_env(1, sim.SimConfig(), episodes=[eps[0], broken], prefetch=True)
    env.reset()
    env._prefetch.settle()
    with pytest.raises(RuntimeError, match="prefetch helper failed(.|\n)*none.csv"):
        for _ in range(600):
            env.step(np.full(1, STOP))
    env.close()


# A pool of large maps the helper has not built yet: building them keeps it busy long enough
# for what the tests send meanwhile to be waiting in its queue.
SLOW = sim.SimConfig(crowd={"rho_max": 0.1}, map_pool_size=2, map_size=(28.0, 30.0))


def test_the_helper_answers_the_lowest_rank_first_and_a_promoted_request_with_it() -> None:
    pf = EpisodePrefetcher(SLOW)
    try:
        pf.warm_training_maps()
        for key, rank in (("a", 1), ("b", 0), ("c", 1), ("d", 1)):
            pf.submit_draw(key, 5, 0, ord(key), rank=rank)
        pf.promote("d")
        tokens = {key: pf._tokens[key] for key in "abcd"}
        pf.settle()
        assert list(pf._answers) == [tokens[k] for k in "bdac"]
    finally:
        pf.close()


def test_a_take_waits_for_the_episode_the_helper_is_computing() -> None:
    pf = EpisodePrefetcher(SLOW)
    try:
        pf.submit_draw("next", 5, 0, 0)  # its map is built first: the answer takes a while
        while pf._working_on is None:
            pf._drain(timeout=0.01)
        got = pf.take("next")
        assert got is not None and (pf.hits, pf.waits, pf.misses) == (1, 1, 0)
        ep, distance = got
        assert ep == episodes.training_draw(SLOW, 5, 0, 0)
        field = episodes.goal_field(episodes.episode_map(ep, SLOW), ep.goal, SLOW.robot_radius)
        np.testing.assert_array_equal(distance, field.distance)
    finally:
        pf.close()
