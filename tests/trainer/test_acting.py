"""The compiled acting forward (`run.compile_acting`): the eager forward's numbers to float
rounding, the same decisions in a rollout, eager for other batch sizes, and the current
weights after an in-place update."""

import pytest
import torch

from scorecard.trainer.acting import CompiledActing, acting_fn
from scorecard.trainer.agent import Agent
from scorecard.trainer.collector import InlineCollector, RolloutPlan
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.fake_env import FakeFactory
from scorecard.trainer.rollout import RolloutStorage, obs_to_torch

SMALL_AGENT = {"hidden_size": 32, "scan_features": 32, "human_dim": 16, "human_features": 16}
PLAN = RolloutPlan(rho=None, allow_stop=True, teacher_weight=0.0, seed=5)


def _cfg(tmp_path, compile_acting: bool) -> TrainConfig:
    return TrainConfig.model_validate({
        "agent": SMALL_AGENT, "ppo": {"num_envs": 4, "num_steps": 16},
        "run": {"run_dir": str(tmp_path / "run"), "compile_acting": compile_acting}})


def _rollout(cfg: TrainConfig) -> RolloutStorage:
    collector = InlineCollector(cfg, FakeFactory(8), PLAN)
    torch.manual_seed(0)
    agent = Agent(cfg.agent, **collector.obs_dims)
    storage = RolloutStorage(cfg.ppo.num_steps, cfg.ppo.num_envs, collector.obs_layout,
                             cfg.agent.hidden_size, 0, cfg.ppo.hidden_history)
    torch.manual_seed(11)  # the same sampling noise for both
    collector.collect(agent, storage, PLAN)
    collector.close()
    return storage


def test_compiled_rollout_takes_the_eager_rollouts_decisions(tmp_path):
    eager, compiled = _rollout(_cfg(tmp_path, False)), _rollout(_cfg(tmp_path, True))
    torch.testing.assert_close(compiled.actions, eager.actions, rtol=0, atol=0)
    for name in ("logprobs", "values", "hiddens", "next_value"):
        torch.testing.assert_close(getattr(compiled, name), getattr(eager, name),
                                   rtol=1e-4, atol=1e-5, msg=name)
    assert not torch.equal(eager.values, torch.zeros_like(eager.values))


def test_compiled_forward_follows_the_weights_and_leaves_other_batches_eager():
    cfg = TrainConfig.model_validate({"agent": SMALL_AGENT})
    envs = FakeFactory(8)(4, None, 0)
    obs, _ = envs.reset(seed=0)
    envs.close()
    torch.manual_seed(0)
    agent = Agent(cfg.agent, trace_len=obs["humans"].shape[-2])
    o = obs_to_torch(obs)
    h = torch.randn(4, cfg.agent.hidden_size)
    start = torch.tensor([True, False, False, True])
    act = CompiledActing(agent, batch=4)  # the rollout test's graph
    with torch.inference_mode():
        for _ in range(2):  # the second pass: after the weights changed in place
            got, want = act(o, h, start), agent.step(o, h, start)
            for name in ("logits", "value", "hidden"):
                torch.testing.assert_close(getattr(got, name), getattr(want, name),
                                           rtol=1e-4, atol=1e-5, msg=name)
            for p in agent.parameters():
                p.mul_(0.5)
        # Three worlds, not four: the eager forward itself, bit for bit.
        part = {k: v[:3] for k, v in o.items()}
        got, want = act(part, h[:3], start[:3]), agent.step(part, h[:3], start[:3])
        assert torch.equal(got.logits, want.logits) and torch.equal(got.hidden, want.hidden)


def test_acting_is_the_agents_step_unless_compiled():
    agent = Agent(TrainConfig.model_validate({"agent": SMALL_AGENT}).agent)
    assert acting_fn(agent, 4, False) == agent.step
    assert isinstance(acting_fn(agent, 4, True), CompiledActing)
    with pytest.raises(ValueError, match="batch"):
        CompiledActing(agent, 0)
