"""Typed training configuration, validated by pydantic and read from YAML or TOML.

One `TrainConfig` holds everything a run needs; the resolved copy is written beside every
checkpoint so a run can be reproduced (or resumed) from its own directory.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator


class _Strict(BaseModel):
    # Typos in config files must fail loudly, not be silently ignored.
    model_config = ConfigDict(extra="forbid")


class AgentConfig(_Strict):
    """Sizes of the PPO-GRU agent (paper, "A memory-augmented RL agent")."""

    hidden_size: int = Field(192, ge=8, description="GRU hidden state size d")
    scan_channels: tuple[int, int, int] = (16, 32, 32)
    scan_features: int = 128
    scan_max_range: float = Field(8.0, gt=0, description="ranges are divided by this and clipped")
    goal_features: int = 32
    odom_features: int = 32
    action_embed: int = 16
    human_dim: int = Field(32, description="token width of the human encoder")
    human_heads: int = 2
    human_features: int = 64
    extra_features: int = Field(0, ge=0, description="size of the optional extra GRU input (memory)")
    num_actions: int = 29
    stop_action: int = 0
    stop_logit_init: float = Field(
        -2.0, description="initial actor bias of STOP: a random policy ends episodes rarely "
        "(p ~ 0.5%/step instead of 1/29), so early episodes explore and resets stay cheap")


class PPOConfig(_Strict):
    """PPO hyperparameters. Defaults follow Habitat DD-PPO where the paper is silent."""

    num_envs: int = Field(16, ge=1)
    num_steps: int = Field(128, ge=2, description="rollout length per env")
    total_steps: int = Field(2_000_000, ge=1, description="env steps over all envs")
    learning_rate: float = 2.5e-4
    anneal_lr: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95
    update_epochs: int = 2
    num_minibatches: int = Field(2, ge=1, description="minibatches over environments")
    bptt_len: int | None = Field(
        None, description="truncated-BPTT chunk length; None replays the whole rollout"
    )
    norm_adv: bool = True
    clip_coef: float = 0.2
    clip_vloss: bool = True
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    hidden_history: int = Field(8, ge=1, description="hidden states kept across rollouts (h_{t-k})")

    @model_validator(mode="after")
    def _divisible(self) -> "PPOConfig":
        if self.num_envs % self.num_minibatches:
            raise ValueError("num_envs must be divisible by num_minibatches")
        if self.bptt_len is not None and self.num_steps % self.bptt_len:
            raise ValueError("num_steps must be divisible by bptt_len")
        return self


class StageConfig(_Strict):
    """One curriculum stage: `steps` env steps with rho_max ramped linearly start -> end.

    rho_max = 0 means no crowd at all (the paper's pre-training on an empty world).
    """

    name: str
    steps: int = Field(ge=1)
    rho_max: float = Field(ge=0)
    rho_max_end: float | None = Field(None, ge=0, description="ramp target; None keeps rho_max")
    allow_stop: bool = Field(
        True, description="False masks the STOP action: a navigator warm-up in which a fresh "
        "policy cannot learn to end every episode at once (see trainer/README.md)")


class EnvConfig(_Strict):
    """Simulator settings: `sim` is passed to the simulator's SimConfig (validated there)."""

    sim: dict[str, Any] = Field(default_factory=dict)
    curriculum: list[StageConfig] = Field(default_factory=list)
    failed_stop_penalty: float = Field(
        0.0, ge=0, description="training-only shaping: subtracted from the reward when STOP "
        "ends an episode without success (not in the paper's reward; see trainer/README.md)")


class RunConfig(_Strict):
    seed: int = 1
    torch_threads: int = Field(1, ge=1, description="2 shared cores: 1 thread avoids contention")
    run_dir: str = "runs/baseline"
    checkpoint_every: int = Field(100_000, description="env steps between checkpoints")
    init_from: str | None = Field(None, description="checkpoint to fine-tune from (weights only)")
    eval_episodes: int = Field(0, description="episodes of the `id` set after training (0: none)")


class TrainConfig(_Strict):
    agent: AgentConfig = Field(default_factory=AgentConfig)
    ppo: PPOConfig = Field(default_factory=PPOConfig)
    env: EnvConfig = Field(default_factory=EnvConfig)
    run: RunConfig = Field(default_factory=RunConfig)


def load_config(path: str | Path | None, overrides: list[str] | None = None) -> TrainConfig:
    """Read a YAML/TOML file (or defaults) and apply `section.key=value` overrides."""
    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        text = p.read_text()
        data = tomllib.loads(text) if p.suffix == ".toml" else (yaml.safe_load(text) or {})
    for item in overrides or []:
        key, _, raw = item.partition("=")
        if not _:
            raise ValueError(f"override {item!r} is not key=value")
        node = data
        *parents, leaf = key.strip().split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = yaml.safe_load(raw)  # "3" -> 3, "true" -> True, "[1,2]" -> list
    return TrainConfig.model_validate(data)


def dump_config(cfg: TrainConfig, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))
