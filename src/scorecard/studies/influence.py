"""How much does the memory move the policy? A diagnostic for reading null results.

For a memory agent on a fixed episode set with its trained buffer, at every decision: the
policy with m_hat_t against the same step with m_hat_t zeroed (same h_{t-1}, same o_t): the KL
divergence between the two action distributions, how often the greedy action changes, the
input share ||W_mem m_hat|| / ||W_obs x|| at the GRU input, the entropy and top weight of the
service's alpha, and the size of the GRU's memory input weights next to its observation input
weights. The heads' gradient norms are training quantities: the last ones the run logged
(`memory/grad_norm/*` in its scalars.csv), where it logged them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from scorecard.client import MemoryClient
from scorecard.trainer.checkpoint import load_agent
from scorecard.trainer.evaluate import play_episodes
from scorecard.trainer.memory.deploy import MemoryFeature, MemoryPolicy, open_eval_buffer
from scorecard.trainer.memory.evaluate import trained_buffer_of
from scorecard.trainer.memory.runtime import retrieve_pooled
from scorecard.trainer.memory.usage import alpha_stats, decision_usage
from scorecard.trainer.rollout import obs_to_torch
from scorecard.trainer.rundir import RunDir
from scorecard.trainer.scalars import read_scalars


class InfluencePolicy(MemoryPolicy):
    """A MemoryPolicy that records, at every decision, how m_hat moved it (see the module)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.kl: list[np.ndarray] = []
        self.flips: list[np.ndarray] = []
        self.m_norm: list[np.ndarray] = []
        self.share: list[np.ndarray] = []
        self.alpha: list[dict[str, float]] = []
        self._step: tuple[np.ndarray, ...] | None = None
        self._weights = torch.zeros(0, 0)
        self.hooks = MemoryFeature(self._retrieve_keeping_weights)  # as MemoryPolicy's, keeping the service's alpha too

    def _retrieve_keeping_weights(self, h: torch.Tensor, obs: dict[str, torch.Tensor], t: int | None) -> torch.Tensor:
        assert self.client is not None and self.buffer is not None
        m_hat, r = retrieve_pooled(self.client, self.buffer, self.agent, h, obs)
        self._weights = torch.as_tensor(r.weights)
        return m_hat

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], episode_start: np.ndarray) -> np.ndarray:
        actions = super().act(obs, episode_start)
        assert self.last is not None and self.last_extra is not None
        d = decision_usage(self.agent, obs_to_torch(obs), self.last_h_in, self.last_extra)
        self._step = (
            d["kl"].numpy(),
            d["action_changed"].numpy(),
            self.last_extra.norm(dim=-1).numpy(),
            d["input_share"].numpy(),
            self._weights.numpy(),
        )
        return actions

    def observe(
        self,
        reward: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        infos: dict[str, Any],
        active: np.ndarray,
    ) -> None:
        super().observe(reward, terminated, truncated, infos, active)
        if self._step is not None:  # count the decisions of worlds still playing an episode
            for out, values in zip((self.kl, self.flips, self.m_norm, self.share), self._step):
                out.append(values[active])
            w = torch.as_tensor(self._step[4][active])
            if w.numel():
                self.alpha.append(alpha_stats(w, torch.ones_like(w, dtype=torch.bool)))

    def summary(self) -> dict[str, float]:
        """Means over the recorded decisions."""
        kl, flips = np.concatenate(self.kl), np.concatenate(self.flips)
        return {
            "decisions": float(len(kl)),
            "mean_kl": float(kl.mean()),
            "p90_kl": float(np.percentile(kl, 90)),
            "greedy_action_changed": float(flips.mean()),
            "input_share": float(np.concatenate(self.share).mean()),
            "alpha_entropy": float(np.mean([a["alpha_entropy"] for a in self.alpha])) if self.alpha else 0.0,
            "top_alpha": float(np.mean([a["top_alpha"] for a in self.alpha])) if self.alpha else 0.0,
            "mean_m_hat_norm": float(np.concatenate(self.m_norm).mean()),
        }


def last_grad_norms(run_dir: str | Path) -> dict[str, float]:
    """The last `memory/grad_norm/*` values a training run logged (empty if it logged none)."""
    path = RunDir(run_dir).scalars
    if not path.exists():
        return {}
    return {
        tag.removeprefix("memory/grad_norm/"): values[-1]
        for tag, (_, values) in read_scalars(path).items()
        if tag.startswith("memory/grad_norm/")
    }


def memory_influence(checkpoint: str, episode_set: str = "id", episodes: int = 50, envs: int = 16) -> dict[str, float]:
    from scorecard.trainer.envs import get_episode_set, set_sim_threads, sim_config

    torch.set_num_threads(1)
    set_sim_threads(1)
    agent, cfg, _ = load_agent(checkpoint)
    sim_cfg = sim_config(cfg.env.sim)
    w = agent.gru.weight_ih_l0.detach()
    extra = cfg.agent.extra_features
    with MemoryClient("memory://") as client:
        buffer = open_eval_buffer(client, agent, "trained", trained_buffer_of(checkpoint))
        policy = InfluencePolicy(agent, client, buffer)
        play_episodes(policy, get_episode_set(episode_set, episodes, 0, sim_cfg), envs, sim_cfg)
    out = policy.summary()
    out.update(
        {
            "gru_memory_column_norm": float(w[:, -extra:].norm(dim=0).mean()),
            "gru_observation_column_norm": float(w[:, :-extra].norm(dim=0).mean()),
            "input_scale": float(cfg.memory.input_scale),
        }
    )
    out.update({f"grad_norm/{k}": v for k, v in last_grad_norms(Path(checkpoint).parent).items()})
    return out
