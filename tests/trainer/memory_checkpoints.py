"""A tiny untrained memory agent saved as a checkpoint, for tests that play real episodes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

TINY_AGENT = {"hidden_size": 16, "scan_features": 16, "human_dim": 8, "human_features": 8}


def tiny_memory_checkpoint(tmp_path: Path, agent: dict[str, Any] | None = None,
                           sim: dict[str, Any] | None = None) -> Path:
    """Save an untrained memory agent (`agent` sizes, `sim` overrides) under tmp_path/mem/.

    Its STOP logit is pushed down so that episodes run long enough to score and store online
    entries.
    """
    from scorecard.simulator import make_vector_env
    from scorecard.trainer.agent import Agent
    from scorecard.trainer.checkpoint import save_checkpoint
    from scorecard.trainer.config import TrainConfig
    from scorecard.trainer.envs import obs_dims, sim_config

    sim = sim or {}
    cfg = TrainConfig.model_validate({"agent": agent or TINY_AGENT, "env": {"sim": sim},
                                      "memory": {"enabled": True, "proj_dim": 8, "feature_dim": 6}})
    dims = obs_dims(make_vector_env(1, sim_config(sim)))
    torch.manual_seed(0)
    model = Agent(cfg.agent, **dims, memory=cfg.memory)
    with torch.no_grad():
        model.actor.bias[0] = -10.0
    return save_checkpoint(tmp_path / "mem" / "model.pt", model, cfg, 0, extra={"obs_dims": dims})
