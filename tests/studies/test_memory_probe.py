"""The memory probe: a task in which only the scorecard memory holds the answer.

The release probe agent (models/memory-probe/, made by the command in its meta.json) must
solve fresh probe instances end to end: the training path fills a buffer through the client
SDK and the service engine, the deployment path reads m_hat from the service's pooled
features into the GRU, and the greedy action must be right. With m_hat zeroed (context = 0),
or with the buffer's labels shuffled by a curator, it must fall back to chance.
"""

from pathlib import Path

import numpy as np
import pytest
import torch

from scorecard.studies.probe import evaluate_probe, probe_config, train_probe
from scorecard.studies.probe_env import ProbeConfig, draw_maps, make_probe_vector_env
from scorecard.trainer.checkpoint import load_agent

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "models" / "memory-probe" / "model.pt"


def test_probe_env_pays_the_hidden_answer_and_shows_only_the_map():
    cfg = ProbeConfig(num_maps=4, episode_len=4, block_steps=8)
    envs = make_probe_vector_env(6, cfg, instance=7, seed=3)
    maps = draw_maps(7, 0, cfg)
    assert sorted(maps.answers.tolist()) == [0, 0, 1, 1]  # balanced: no action beats chance
    obs, info = envs.reset(seed=3)
    world_maps = info["map"]
    np.testing.assert_array_equal(obs["scan"], maps.scans[world_maps])
    right = maps.answers[world_maps]
    total = np.zeros(6)
    for t in range(4):
        obs, reward, term, trunc, infos = envs.step(right if t % 2 else 1 - right)
        total += reward
        assert not trunc.any() and term.all() == (t == 3)
        if t == 0:
            assert (reward == 0).all()  # the look pays nothing
        # The observation never changes within an episode and never shows the answer.
        np.testing.assert_array_equal(obs["prev_action"], 0)
        if t < 3:
            np.testing.assert_array_equal(obs["scan"], maps.scans[world_maps])
    assert (total == 1).all()  # steps 1 and 3 played the answer (+1), step 2 not (-1), the look 0
    episode = infos["final_info"]["episode"]
    np.testing.assert_allclose(episode["hit_rate"], 2 / 3)
    # A new block brings new maps and new answers; an evaluation instance keeps its own.
    later = draw_maps(7, 1, cfg)
    assert not np.allclose(later.scans, maps.scans)
    np.testing.assert_array_equal(envs.current.scans, maps.scans)  # 4 of the block's 8 steps
    for _ in range(4):
        obs, *_ = envs.step(np.zeros(6, np.int64))
    np.testing.assert_array_equal(envs.current.scans, later.scans)
    assert {tuple(s) for s in obs["scan"]} <= {tuple(s) for s in later.scans}
    fixed = make_probe_vector_env(2, cfg.model_copy(update={"block_steps": None}), 7)
    for _ in range(12):
        fixed.step(np.zeros(2, np.int64))
    np.testing.assert_array_equal(fixed.current.scans, maps.scans)
    with pytest.raises(ValueError, match="multiple of episode_len"):
        ProbeConfig(episode_len=8, block_steps=12)
    with pytest.raises(ValueError, match="num_choices"):
        ProbeConfig(num_choices=3, num_actions=2)


@pytest.fixture(scope="module")
def shipped():
    agent, cfg, ckpt = load_agent(SHIPPED)
    return agent, cfg, ckpt


def test_shipped_probe_agent_solves_the_probe_only_through_its_memory(shipped):
    agent, cfg, _ = shipped
    torch.set_num_threads(1)
    res = evaluate_probe(agent, cfg, instances=8, modes=("memory", "context0", "shuffled"))
    chance = res["chance"]  # returns as a fraction of the optimal return: chance is 0
    # At least 90% of the optimal return, on instances no training step saw.
    assert res["memory"]["mean"] >= 0.9, res["memory"]
    # Without the memory, or with the labels scrambled, nothing tells the maps' answers apart:
    # both score chance as the model card defines it (0 of the optimal return, a hit rate of
    # 1 / num_choices), within 0.2 of the optimal return (a hit rate of chance +- 0.1). An agent
    # that still read its answers through the scrambled labels would score near 1 (or near -1
    # had it learnt the labels' sign backwards).
    assert chance == 0.0 and res["chance_hit_rate"] == 0.5
    for mode in ("context0", "shuffled"):
        assert abs(res[mode]["mean"] - chance) < 0.2, (mode, res[mode])
        assert abs(res[mode]["hit_rate"] - res["chance_hit_rate"]) < 0.1, (mode, res[mode])
    assert res["usage"]["input_share"] > 0.1  # m_hat drives the GRU next to the observations
    assert res["stored_mean"] > 0


def test_probe_training_still_moves_the_memory_path(shipped, tmp_path):
    from scorecard.trainer.scalars import read_scalars

    agent, cfg, _ = shipped
    steps = 4 * cfg.ppo.num_envs * cfg.ppo.num_steps  # four updates of the shipped recipe
    run = tmp_path / "run"
    tuned = probe_config(
        [f"run.init_from={SHIPPED}", f"run.run_dir={run}", f"ppo.total_steps={steps}"],
        path=SHIPPED.parent / "config.yaml",
    )
    train_probe(tuned)
    moved, _, _ = load_agent(run / "model.pt")
    before = dict(agent.memory.named_parameters())
    changed = [n for n, p in moved.memory.named_parameters() if not torch.equal(p, before[n])]
    assert {"f_c.0.weight", "f_m.weight", "action_embedding.weight"} <= set(changed)
    scalars = read_scalars(run / "scalars.csv")
    # The first update's rollout ran on an empty buffer (m_hat = 0); the later ones not.
    for part in ("f_c", "f_m", "E", "gru_memory_columns"):
        assert all(v > 0 for v in scalars[f"memory/grad_norm/{part}"][1][1:]), part
    # Four more updates keep what the shipped agent learnt.
    res = evaluate_probe(moved, tuned, instances=4, modes=("memory",))
    assert res["memory"]["mean"] >= 0.85, res["memory"]
