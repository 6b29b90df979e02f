"""The compiled acting forward (`run.compile_acting`): the eager rollout's decisions and the
eager forward's numbers to float rounding, the current weights after an in-place update, and
the eager forward itself for other batch sizes.

Compiling the agent takes 1-2 min on 2 cores with a cold cache, so the tests that compile
are `slow` (run them with `pytest -m slow tests/trainer/test_acting.py`); the dispatch that
needs no compile is in the default suite."""

import pytest
import torch
from helpers import SMALL_AGENT
from torch._dynamo.utils import counters

from scorecard.trainer.acting import CompiledActing, acting_fn
from scorecard.trainer.agent import Agent
from scorecard.trainer.collector import InlineCollector, RolloutPlan
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.fake_env import FakeFactory
from scorecard.trainer.rollout import RolloutStorage, obs_to_torch

PLAN = RolloutPlan(rho=None, allow_stop=True, teacher_weight=0.0, seed=5)
WORLDS = 4


def _cfg(tmp_path, compile_acting: bool) -> TrainConfig:
    return TrainConfig.model_validate(
        {
            "agent": SMALL_AGENT,
            "ppo": {"num_envs": WORLDS, "num_steps": 16},
            "run": {"run_dir": str(tmp_path / "run"), "compile_acting": compile_acting},
        }
    )


def _rollout(cfg: TrainConfig) -> RolloutStorage:
    collector = InlineCollector(cfg, FakeFactory(8), PLAN)
    torch.manual_seed(0)
    agent = Agent(cfg.agent, **collector.obs_dims)
    storage = RolloutStorage(
        cfg.ppo.num_steps, cfg.ppo.num_envs, collector.obs_layout, cfg.agent.hidden_size, 0, cfg.ppo.hidden_history
    )
    torch.manual_seed(11)  # the same sampling noise for both
    collector.collect(agent, storage, PLAN)
    collector.close()
    return storage


def _inputs():
    envs = FakeFactory(8)(WORLDS, None, 0)
    obs, _ = envs.reset(seed=0)
    envs.close()
    torch.manual_seed(0)
    agent = Agent(TrainConfig.model_validate({"agent": SMALL_AGENT}).agent, trace_len=obs["humans"].shape[-2])
    h = torch.randn(WORLDS, agent.hidden_size)
    return agent, obs_to_torch(obs), h, torch.tensor([True, False, False, True])


@pytest.mark.slow
def test_compiled_rollout_takes_the_eager_rollouts_decisions(tmp_path):
    eager, compiled = _rollout(_cfg(tmp_path, False)), _rollout(_cfg(tmp_path, True))
    torch.testing.assert_close(compiled.actions, eager.actions, rtol=0, atol=0)
    for name in ("logprobs", "values", "hiddens", "next_value"):
        torch.testing.assert_close(getattr(compiled, name), getattr(eager, name), rtol=1e-4, atol=1e-5, msg=name)
    assert not torch.equal(eager.values, torch.zeros_like(eager.values))
    again = _rollout(_cfg(tmp_path, True))  # a compiled run repeats itself bit for bit
    for name in ("actions", "logprobs", "values", "hiddens", "next_value"):
        torch.testing.assert_close(getattr(again, name), getattr(compiled, name), rtol=0, atol=0, msg=name)


@pytest.mark.slow
def test_compiled_forward_follows_the_weights_changed_in_place():
    agent, o, h, start = _inputs()
    act = CompiledActing(agent, batch=WORLDS)  # the rollout test's graph (cached after it)
    graphs = []
    with torch.inference_mode():
        for _ in range(2):  # the second pass: after the weights changed in place
            got, want = act(o, h, start), agent.step(o, h, start)
            for name in ("logits", "value", "hidden"):
                torch.testing.assert_close(getattr(got, name), getattr(want, name), rtol=1e-4, atol=1e-5, msg=name)
            graphs.append(counters["stats"]["unique_graphs"])
            for p in agent.parameters():
                p.mul_(0.5)
    assert graphs[0] >= 1 and graphs[1] == graphs[0]  # the new weights: no recompile


def test_other_batch_sizes_take_the_eager_forward():
    agent, o, h, start = _inputs()
    act = CompiledActing(agent, batch=WORLDS)  # compiles on its first batch of WORLDS only
    part = {k: v[:3] for k, v in o.items()}
    with torch.inference_mode():
        got, want = act(part, h[:3], start[:3]), agent.step(part, h[:3], start[:3])
    assert torch.equal(got.logits, want.logits) and torch.equal(got.hidden, want.hidden)


def test_acting_is_the_agents_step_unless_compiled():
    agent = Agent(TrainConfig.model_validate({"agent": SMALL_AGENT}).agent)
    assert acting_fn(agent, 4, False) == agent.step
    assert isinstance(acting_fn(agent, 4, True), CompiledActing)
    with pytest.raises(ValueError, match="batch"):
        CompiledActing(agent, 0)
