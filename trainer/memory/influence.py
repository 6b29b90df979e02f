"""How much does the memory move the policy? A diagnostic for reading null results.

For a memory agent on a fixed episode set with its trained buffer, at every decision: the
policy with m_hat_t against the same step with m_hat_t zeroed (same h_{t-1}, same o_t): the KL
divergence between the two action distributions, how often the greedy action changes, and the
size of the GRU's memory input weights next to its observation input weights.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from scorecard.client import MemoryClient

from ..checkpoint import load_agent
from ..evaluate import play_episodes
from ..rollout import obs_to_torch
from .deploy import MemoryPolicy, open_eval_buffer
from .evaluate import trained_buffer_of


class _Probe(MemoryPolicy):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.kl: list[np.ndarray] = []
        self.flips: list[np.ndarray] = []
        self.m_norm: list[np.ndarray] = []
        self._step: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], episode_start: np.ndarray) -> np.ndarray:
        actions = super().act(obs, episode_start)
        assert self.last is not None and self.last_extra is not None
        o = obs_to_torch(obs)
        start = torch.as_tensor(episode_start, dtype=torch.bool)
        with_memory = self.last.logits
        without = self.agent.step(o, self.last_h_in, start, None).logits
        p, q = torch.log_softmax(with_memory, -1), torch.log_softmax(without, -1)
        self._step = ((p.exp() * (p - q)).sum(-1).numpy(),
                      (with_memory.argmax(-1) != without.argmax(-1)).numpy(),
                      self.last_extra.norm(dim=-1).numpy())
        return actions

    def observe(self, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                infos: dict[str, Any], active: np.ndarray) -> None:
        super().observe(reward, terminated, truncated, infos, active)
        if self._step is not None:  # count the decisions of worlds still playing an episode
            for out, values in zip((self.kl, self.flips, self.m_norm), self._step):
                out.append(values[active])


def memory_influence(checkpoint: str, episode_set: str = "id", episodes: int = 50,
                     envs: int = 16) -> dict[str, float]:
    from scorecard.simulator import get_episode_set

    from ..envs import set_sim_threads, sim_config

    torch.set_num_threads(1)
    set_sim_threads(1)
    agent, cfg, _ = load_agent(checkpoint)
    sim_cfg = sim_config(cfg.env.sim)
    w = agent.gru.weight_ih_l0.detach()
    extra = cfg.agent.extra_features
    with MemoryClient("memory://") as client:
        buffer = open_eval_buffer(client, agent, "trained", trained_buffer_of(checkpoint))
        probe = _Probe(agent, client, buffer)
        play_episodes(probe, get_episode_set(episode_set, episodes, 0, sim_cfg), envs, sim_cfg)
    kl, flips = np.concatenate(probe.kl), np.concatenate(probe.flips)
    return {"decisions": float(len(kl)), "mean_kl": float(kl.mean()),
            "p90_kl": float(np.percentile(kl, 90)), "greedy_action_changed": float(flips.mean()),
            "mean_m_hat_norm": float(np.concatenate(probe.m_norm).mean()),
            "gru_memory_column_norm": float(w[:, -extra:].norm(dim=0).mean()),
            "gru_observation_column_norm": float(w[:, :-extra].norm(dim=0).mean()),
            "input_scale": float(cfg.memory.input_scale)}
