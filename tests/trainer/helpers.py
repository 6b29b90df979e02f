"""What the trainer tests share: the small agent sizes, random observations, a small memory
agent, and a tiny untrained memory agent saved as a checkpoint for tests that play real episodes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from scorecard.trainer.agent import Agent
from scorecard.trainer.config import AgentConfig, MemoryConfig

# Agent sizes small enough for a test to train in seconds on one core.
SMALL_AGENT = {"hidden_size": 32, "scan_features": 32, "human_dim": 16, "human_features": 16}
TINY_AGENT = {"hidden_size": 16, "scan_features": 16, "human_dim": 8, "human_features": 8}
# A memory small enough for TINY_AGENT's short trainings, every head learning (tau too).
TINY_MEMORY = {
    "enabled": True,
    "capacity": 32,
    "top_p": 0.1,
    "proj_dim": 8,
    "feature_dim": 6,
    "top_k": 3,
    "max_grad_norm": 1.0,
    "learn_tau": True,
}


def fake_obs(*lead: int, people: int = 8) -> dict[str, torch.Tensor]:
    """Random observations of the simulator's layout with leading dims `lead` and `people` of
    the 8 person slots present."""
    mask = torch.zeros(*lead, 8)
    mask[..., :people] = 1
    return {
        "scan": torch.rand(*lead, 72) * 8,
        "goal": torch.randn(*lead, 3).abs(),
        "odom": torch.randn(*lead, 4),
        "prev_action": torch.randint(0, 29, lead),
        "humans": torch.randn(*lead, 8, 4, 2),
        "humans_mask": mask,
    }


def memory_agent(**memory: Any) -> Agent:
    """A TINY_AGENT with the scorecard memory (small heads, 6 extra GRU inputs), seeded."""
    torch.manual_seed(0)
    mem = MemoryConfig(enabled=True, proj_dim=8, proj_hidden=16, feature_dim=6, **memory)
    return Agent(AgentConfig(**TINY_AGENT, extra_features=6), memory=mem)


def tiny_memory_checkpoint(
    tmp_path: Path, agent: dict[str, Any] | None = None, sim: dict[str, Any] | None = None
) -> Path:
    """Save an untrained memory agent (`agent` sizes, `sim` overrides) under tmp_path/mem/.

    Its STOP logit is pushed down so that episodes run long enough to score and store online
    entries.
    """
    from scorecard.simulator import make_vector_env
    from scorecard.trainer.checkpoint import save_checkpoint
    from scorecard.trainer.config import TrainConfig
    from scorecard.trainer.envs import obs_dims, sim_config

    sim = sim or {}
    cfg = TrainConfig.model_validate(
        {
            "agent": agent or TINY_AGENT,
            "env": {"sim": sim},
            "memory": {"enabled": True, "proj_dim": 8, "feature_dim": 6},
        }
    )
    dims = obs_dims(make_vector_env(1, sim_config(sim)))
    torch.manual_seed(0)
    model = Agent(cfg.agent, **dims, memory=cfg.memory)
    with torch.no_grad():
        model.actor.bias[0] = -10.0
    return save_checkpoint(tmp_path / "mem" / "model.pt", model, cfg, 0, extra={"obs_dims": dims})


def store_random_entries(memory, n: int, seed: int) -> None:
    """n entries of random states in a `TrainingMemory`'s buffer, keyed with its own f_c."""
    gen = torch.Generator().manual_seed(seed)
    states = torch.randn(n, memory.heads.query_dim, generator=gen)
    with torch.no_grad():
        keys = memory.heads.project(states)
    actions = torch.randint(0, memory.heads.num_actions, (n,), generator=gen)
    q = torch.rand(n, generator=gen) * 2 - 1
    memory.client.store(memory.buffer, keys.numpy(), actions.numpy(), q.double().numpy(), states=states.numpy())
