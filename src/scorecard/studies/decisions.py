"""Decision states recorded while a memory agent plays, and its greedy choice on them again.

A decision state is what one decision read: h_{t-1} (after any episode-start reset), the
observation o_t, and the buffer entries its query retrieved. Replaying the states against a
buffer (`greedy_decisions`) asks the agent what it would do at the same states with the
buffer as it is now: the before/after of a curator's relabelling, on identical inputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from scorecard.client import MemoryClient
from scorecard.trainer.agent import Agent
from scorecard.trainer.memory.deploy import MemoryFeature, MemoryPolicy
from scorecard.trainer.memory.runtime import retrieve_pooled
from scorecard.trainer.rollout import obs_to_torch


@dataclass
class DecisionStates:
    h_in: torch.Tensor  # (N, H): h_{t-1} as the GRU read it
    obs: dict[str, torch.Tensor]  # (N, ...): o_t
    retrieved: np.ndarray  # (N, k): ids of the entries the query retrieved (-1: none)
    actions: np.ndarray  # (N,): the greedy action taken when recorded

    def __len__(self) -> int:
        return len(self.actions)

    def rows(self, index: np.ndarray) -> DecisionStates:
        return DecisionStates(
            self.h_in[index], {k: v[index] for k, v in self.obs.items()}, self.retrieved[index], self.actions[index]
        )


class RecordingPolicy(MemoryPolicy):
    """A MemoryPolicy (buffer read-only unless `online` is set) that keeps the decision state
    of every decision taken by a world that was playing an episode."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.hooks = MemoryFeature(self._retrieve_keeping_ids)  # as MemoryPolicy's, keeping the retrieved ids too
        self._ids = np.zeros((0, 0), np.int64)
        self._pending: tuple[torch.Tensor, dict[str, torch.Tensor], np.ndarray, np.ndarray] | None = None
        self._kept: list[tuple[torch.Tensor, dict[str, torch.Tensor], np.ndarray, np.ndarray]] = []

    def _retrieve_keeping_ids(self, h: torch.Tensor, obs: dict[str, torch.Tensor], t: int | None) -> torch.Tensor:
        assert self.client is not None and self.buffer is not None
        m_hat, r = retrieve_pooled(self.client, self.buffer, self.agent, h, obs)
        self._ids = r.ids if r.k else np.full((len(h), 1), -1, np.int64)
        return m_hat

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], episode_start: np.ndarray) -> np.ndarray:
        actions = super().act(obs, episode_start)
        self._pending = (
            self.last_h_in.clone(),
            {k: v.clone() for k, v in obs_to_torch(obs).items()},
            self._ids.copy(),
            np.asarray(actions).copy(),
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
        if self._pending is not None:
            h, obs, ids, actions = self._pending
            keep = torch.as_tensor(np.asarray(active, bool))
            self._kept.append((h[keep], {k: v[keep] for k, v in obs.items()}, ids[keep.numpy()], actions[keep.numpy()]))
            self._pending = None

    def states(self) -> DecisionStates:
        if not self._kept:
            raise ValueError("no decision was recorded")
        width = max(ids.shape[1] for _, _, ids, _ in self._kept)
        ids = [np.pad(i, ((0, 0), (0, width - i.shape[1])), constant_values=-1) for _, _, i, _ in self._kept]
        keys = self._kept[0][1].keys()
        return DecisionStates(
            torch.cat([h for h, _, _, _ in self._kept]),
            {k: torch.cat([o[k] for _, o, _, _ in self._kept]) for k in keys},
            np.concatenate(ids),
            np.concatenate([a for _, _, _, a in self._kept]),
        )


@torch.no_grad()
def greedy_decisions(
    agent: Agent, client: MemoryClient, buffer: str, states: DecisionStates, batch: int = 512
) -> tuple[np.ndarray, torch.Tensor]:
    """(greedy actions (N,), logits (N, A)) of the agent at the recorded states, m_hat read
    from `buffer` as it is now; the same batching every time, so equal buffers give equal
    logits bit for bit."""
    actions, logits = [], []
    for first in range(0, len(states), batch):
        h = states.h_in[first : first + batch]
        obs = {k: v[first : first + batch] for k, v in states.obs.items()}
        m_hat, _ = retrieve_pooled(client, buffer, agent, h, obs)
        out = agent.step(obs, h, torch.zeros(len(h), dtype=torch.bool), m_hat)
        actions.append(out.logits.argmax(-1).numpy())
        logits.append(out.logits)
    return np.concatenate(actions), torch.cat(logits)
