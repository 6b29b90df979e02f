"""The failed-STOP penalty is a reward term of the simulator's: the trainer passes its config
through, and the agent learns from the same rewards as when the trainer added the penalty to
its rollouts itself (the old function is kept below to compare against)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from helpers import TINY_AGENT

from scorecard.trainer.agent import Agent
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.envs import SimulatorFactory, obs_dims, obs_layout, sim_config, training_sim_overrides
from scorecard.trainer.fake_env import make_fake_vector_env
from scorecard.trainer.rollout import RolloutState, RolloutStorage, collect_rollout
from scorecard.trainer.train import train

ROOT = Path(__file__).resolve().parents[2]
SMALL_SIM = {"max_steps": 40, "map_size": [8.0, 10.0], "geodesic_range": [2.0, 5.0], "crowd": {"density": 0.2}}
STOPPING_AGENT = {**TINY_AGENT, "stop_logit_init": 2.0}  # STOP often: many failed STOPs in a short rollout


def old_apply_failed_stop_penalty(storage: RolloutStorage, penalty: float, per_metre: float = 0.0) -> None:
    """src/scorecard/trainer/train.py before the penalty moved into the simulator's reward, verbatim."""
    if penalty or per_metre:
        failed = (storage.terminated & ~storage.successes).float()
        storage.rewards -= failed * (penalty + per_metre * storage.goal_distances)


def _rollout(cfg: TrainConfig, overrides: dict, seed: int) -> tuple[RolloutStorage, list[dict]]:
    envs = SimulatorFactory(overrides)(4, None, seed)
    storage = RolloutStorage(48, 4, obs_layout(envs), cfg.agent.hidden_size)
    obs, _ = envs.reset(seed=seed)
    torch.manual_seed(seed)  # the same weights and the same sampling noise for both
    agent = Agent(cfg.agent, **obs_dims(envs))
    state = RolloutState.initial(obs, agent)
    _, finished = collect_rollout(envs, agent, storage, state)
    return storage, finished


@pytest.mark.parametrize("sim", [SMALL_SIM, {**SMALL_SIM, "end_on_collision": True}], ids=["stop", "end_on_collision"])
def test_the_simulator_penalty_gives_the_rewards_the_trainer_gave(sim: dict) -> None:
    cfg = TrainConfig.model_validate(
        {"agent": STOPPING_AGENT, "env": {"sim": sim, "failed_stop_penalty": 2.0, "failed_stop_penalty_per_m": 1.0}}
    )
    for seed in (1, 2):
        old, old_episodes = _rollout(cfg, cfg.env.sim, seed)
        new, new_episodes = _rollout(cfg, training_sim_overrides(cfg.env), seed)
        for name in ("actions", "terminated", "truncated", "successes", "goal_distances"):
            assert torch.equal(getattr(old, name), getattr(new, name)), name  # the same steps
        failed = old.terminated & ~old.successes
        assert failed.sum() >= 3, "the rollout should hold failed STOPs to compare"
        rewards_before = old.rewards.clone()
        old_apply_failed_stop_penalty(old, cfg.env.failed_stop_penalty, cfg.env.failed_stop_penalty_per_m)
        assert not torch.equal(old.rewards, rewards_before)
        # Equal up to float32 rounding (the simulator adds the term in float64 before the cast).
        torch.testing.assert_close(new.rewards, old.rewards, rtol=0, atol=1e-5)
        assert torch.equal(new.rewards[~failed], rewards_before[~failed])
        # Logged returns stay the task's, as when the trainer added the penalty after logging.
        assert [e["episode_id"] for e in new_episodes] == [e["episode_id"] for e in old_episodes]
        np.testing.assert_allclose(
            [e["return"] for e in new_episodes], [e["return"] for e in old_episodes], rtol=0, atol=1e-4
        )


def test_the_penalty_shapes_training_worlds_only() -> None:
    env = {"sim": SMALL_SIM, "failed_stop_penalty": 2.0, "failed_stop_penalty_per_m": 0.5}
    cfg = TrainConfig.model_validate({"env": env})
    trained = sim_config(training_sim_overrides(cfg.env))
    assert (trained.failed_stop_penalty, trained.failed_stop_penalty_per_m) == (2.0, 0.5)
    evaluated = sim_config(cfg.env.sim)  # what evaluation plays
    assert (evaluated.failed_stop_penalty, evaluated.failed_stop_penalty_per_m) == (0.0, 0.0)
    assert training_sim_overrides(TrainConfig().env) == {}  # off: the overrides are as before
    with pytest.raises(ValueError, match="env.failed_stop_penalty, not env.sim.failed_stop_penalty"):
        TrainConfig.model_validate({"env": {"sim": {"failed_stop_penalty": 1.0}}})


def test_shipped_configs_with_the_penalty_still_load() -> None:
    raw = yaml.safe_load((ROOT / "checkpoints" / "memory" / "seed1" / "config.yaml").read_text())
    assert raw["env"]["failed_stop_penalty"] == 2.0
    cfg = TrainConfig.model_validate(raw)
    trained = sim_config(training_sim_overrides(cfg.env))
    assert (trained.failed_stop_penalty, trained.failed_stop_penalty_per_m) == (2.0, 1.0)


def test_a_factory_from_outside_must_carry_the_penalty(tmp_path: Path) -> None:
    cfg = TrainConfig.model_validate(
        {"agent": STOPPING_AGENT, "env": {"failed_stop_penalty": 2.0}, "run": {"run_dir": str(tmp_path / "run")}}
    )
    with pytest.raises(ValueError, match="simulator's reward terms"):
        train(cfg, lambda n, rho, seed: make_fake_vector_env(n, 16, seed), show_progress=False)
    with pytest.raises(ValueError, match="simulator's reward terms"):
        train(cfg, SimulatorFactory(cfg.env.sim), show_progress=False)
    assert not (tmp_path / "run").exists()  # refused before it wrote anything
