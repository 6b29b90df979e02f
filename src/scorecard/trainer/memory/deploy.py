"""The memory agent at evaluation / deployment time: a policy that reads a buffer through the
client SDK, optionally fills an online buffer as episodes end, and the episode loop for it.

Episodes are played by `scorecard.trainer.evaluate.play_episodes`, which hands every step's
outcome to `MemoryPolicy.observe`.

Buffer modes (what the agent retrieves from):
  trained   the buffer that shipped with the checkpoint, read-only
  online    an empty buffer, filled during evaluation (training-free adaptation)
  both      the trained buffer, with online entries added to it (FIFO evicts the old ones)
and `context = 0`: the memory agent with its memory feature zeroed (no buffer at all).
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from scorecard.client import MemoryClient

from ..agent import Agent
from ..evaluate import AgentPolicy
from ..rollout import Obs, RolloutHooks, episode_records, obs_to_torch
from .online import EpisodeTrace, OnlineConfig, select_online
from .runtime import ensure_buffer, heads_of, retrieve_pooled, site_positions
from .scene import SiteGeometry, observation_row, online_scenes

BufferMode = Literal["trained", "online", "both"]


@dataclass
class RequestLog:
    """What a policy asked of the memory: the seconds of each query (one per decision of all
    its worlds) and each store (one per stored episode), the entry ids the service acknowledged
    for each stored episode, how many stores it answered from their idempotency record (a
    replayed episode), and the wall clock (time.time) of the first request's start and the
    last request's end."""

    query_s: list[float] = field(default_factory=list)
    store_s: list[float] = field(default_factory=list)
    stored: dict[str, list[int]] = field(default_factory=dict)
    replayed: int = 0
    first_at: float | None = None
    last_at: float | None = None

    def add(self, kind: Literal["query", "store"], started: float, ended: float) -> None:
        """One request that ran from `started` to `ended` (time.perf_counter)."""
        (self.query_s if kind == "query" else self.store_s).append(ended - started)
        now = time.time()
        if self.first_at is None:
            self.first_at = now - (ended - started)
        self.last_at = now


QueryFn = Callable[[torch.Tensor, Obs, "int | None"], torch.Tensor]  # (h_prev, obs, t) -> m_hat


class MemoryFeature(RolloutHooks):
    """The memory's extra GRU input at deployment, through the same hook as in training
    (`RolloutHooks.extra`): m_hat_t from `query` (a retrieval from the buffer(s) a policy reads),
    each query's time kept in `requests` where one is given."""

    def __init__(self, query: QueryFn, requests: RequestLog | None = None) -> None:
        self.query, self.requests = query, requests

    def extra(self, h_prev: torch.Tensor, obs: Obs, t: int | None) -> torch.Tensor:
        started = time.perf_counter()
        m_hat = self.query(h_prev, obs, t)
        if self.requests is not None:
            self.requests.add("query", started, time.perf_counter())
        return m_hat


def open_eval_buffer(
    client: MemoryClient, agent: Agent, mode: BufferMode, trained_buffer: str | Path | None, name: str | None = None
) -> str:
    """Create the buffer an evaluation reads (and, online, writes); returns its name."""
    name = name or f"eval-{mode}-{uuid.uuid4().hex[:8]}"
    if mode in ("trained", "both"):
        if trained_buffer is None or not Path(trained_buffer).exists():
            raise FileNotFoundError(f"buffer mode {mode!r} needs the trained buffer file, not found: {trained_buffer}")
        client.import_buffer(trained_buffer, name=name, replace=True)
    else:
        existing = {b.name for b in client.list_buffers()}
        if name not in existing:
            ensure_buffer(client, name, agent)
    return name


class MemoryPolicy(AgentPolicy):
    """AgentPolicy whose extra GRU input is m_hat_t from a buffer (or zero: context = 0).

    With `online` set, each world keeps a trace of its episode and, when the episode ends,
    the top p% of its steps go into `buffer` (`observe` is called after every env step)."""

    def __init__(
        self,
        agent: Agent,
        client: MemoryClient | None,
        buffer: str | None,
        deterministic: bool = True,
        seed: int = 0,
        online: OnlineConfig | None = None,
        agent_id: str = "agent-0",
        robots: list[tuple[str, str]] | None = None,
    ):
        """`robots`: (buffer, agent id) of each world, where the worlds are robots that read and
        fill buffers of their own (a fleet whose robots keep apart); None: every world reads and
        fills `buffer` as `agent_id`."""
        heads_of(agent)
        self.client, self.buffer, self.online, self.agent_id = client, buffer, online, agent_id
        self.robots = robots
        self.requests = RequestLog()
        query: QueryFn | None = None  # m_hat from the buffer(s) it reads; none: context = 0
        if client is not None and robots is not None:
            query = self._retrieve_per_robot
        elif client is not None and buffer is not None:
            query = self._retrieve_shared
        super().__init__(
            agent, deterministic, seed=seed, hooks=MemoryFeature(query, self.requests) if query is not None else None
        )
        self.traces: list[EpisodeTrace] = []
        self.stored = 0
        self.episodes_seen = 0
        self.maps: dict[str, str] = {}  # episode id -> map name, for the scene snapshots
        self.sites: dict[str, SiteGeometry] = {}  # map name -> its doors and glass, for the scenes

    def reset(self, num_envs: int) -> None:
        super().reset(num_envs)
        if self.robots is not None and len(self.robots) != num_envs:
            raise ValueError(f"{len(self.robots)} robots' buffers for {num_envs} worlds")
        self.traces = [EpisodeTrace() for _ in range(num_envs)]

    def _retrieve_shared(self, h_prev: torch.Tensor, obs: Obs, t: int | None) -> torch.Tensor:
        """m_hat of every world from `buffer`."""
        assert self.client is not None and self.buffer is not None
        return retrieve_pooled(self.client, self.buffer, self.agent, h_prev, obs)[0]

    def _retrieve_per_robot(self, h_prev: torch.Tensor, obs: dict[str, torch.Tensor], t: int | None) -> torch.Tensor:
        """m_hat of each world from its robot's buffer: one query per buffer, for its worlds."""
        assert self.client is not None and self.robots is not None
        worlds_of: dict[str, list[int]] = {}
        for i, (buffer, _) in enumerate(self.robots):
            worlds_of.setdefault(buffer, []).append(i)
        if len(worlds_of) == 1:
            return retrieve_pooled(self.client, self.robots[0][0], self.agent, h_prev, obs)[0]
        out: torch.Tensor | None = None
        for buffer, worlds in worlds_of.items():
            idx = torch.as_tensor(worlds)
            m_hat = retrieve_pooled(
                self.client, buffer, self.agent, h_prev.index_select(-2, idx), {k: v[idx] for k, v in obs.items()}
            )[0]
            if out is None:
                out = m_hat.new_zeros((len(self.robots), m_hat.shape[-1]))
            out[idx] = m_hat
        assert out is not None
        return out

    def _robot(self, i: int) -> tuple[str, str]:
        """(buffer, agent id) of world i."""
        if self.robots is not None:
            return self.robots[i]
        assert self.buffer is not None
        return self.buffer, self.agent_id

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], episode_start: np.ndarray) -> np.ndarray:
        actions = super().act(obs, episode_start)
        if self.online is not None:
            assert self.last is not None
            if self.agent.memory.cfg.query == "hidden":  # type: ignore[union-attr]
                states = self.last.hidden
            else:
                states = self.agent.query_features(self.last_h_in, obs_to_torch(obs))
            for i, trace in enumerate(self.traces):
                trace.states.append(states[i].clone())
                trace.actions.append(int(actions[i]))
                trace.values.append(float(self.last.value[i]))
                trace.observations.append(observation_row(obs, i))
        return actions

    def observe(
        self,
        reward: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        infos: dict[str, Any],
        active: np.ndarray,
    ) -> None:
        """After env.step: extend the traces; at an episode end, store its online entries."""
        if self.online is None:
            return
        hc = np.asarray(infos.get("collision_human", np.zeros(len(reward), bool)), bool)
        ec = np.asarray(infos.get("collision_env", np.zeros(len(reward), bool)), bool)
        success = np.asarray(infos.get("success", np.zeros(len(reward), bool)), bool)
        ended = np.asarray(terminated, bool) | np.asarray(truncated, bool)
        records = dict(zip(np.flatnonzero(ended).tolist(), episode_records(infos, ended))) if ended.any() else {}
        for i, trace in enumerate(self.traces):
            if not active[i]:
                continue
            trace.human_collision.append(bool(hc[i]))
            trace.env_collision.append(bool(ec[i]))
            trace.rewards.append(float(reward[i]))
            if terminated[i] or truncated[i]:
                self._store(trace, bool(success[i]), bool(terminated[i]), records.get(i, {}), *self._robot(i))
                self.traces[i] = EpisodeTrace()
                self.episodes_seen += 1

    def _store(
        self,
        trace: EpisodeTrace,
        success: bool,
        terminated: bool,
        record: dict[str, Any] | None,
        buffer: str,
        agent_id: str,
    ) -> None:
        assert self.online is not None and self.client is not None
        picked = select_online(trace, success, terminated, self.online)
        if picked is None:
            return
        heads = heads_of(self.agent)
        with torch.no_grad():
            keys = heads.project(picked.states).numpy()
        sim_episode = _text((record or {}).get("episode_id"))
        # Named by the set's episode where there is one: a restarted robot that replays its
        # episodes may end them in another order, and must still store each of them once.
        episode = f"{agent_id}-{sim_episode}" if sim_episode else f"{agent_id}-ep{self.episodes_seen}"
        scenes = online_scenes(
            trace,
            picked.back,
            picked.steps,
            picked.q,
            picked.advantages,
            success,
            terminated,
            episode=sim_episode,
            map_name=self.maps.get(sim_episode or ""),
            agent=agent_id,
            site=self.sites.get(self.maps.get(sim_episode or "", "")),
        )
        positions = None
        if heads.cfg.site_radius is not None:  # where each entry's state was taken, step t_n - k
            positions = site_positions(
                {"site_pose": np.stack([trace.observations[t]["site_pose"] for t in picked.back.tolist()])}
            )
        started = time.perf_counter()
        ack = self.client.store(
            buffer,
            keys,
            picked.actions,
            picked.q,
            sources="online",
            agent_ids=agent_id,
            episode_ids=episode,
            steps=picked.steps,
            states=picked.states.numpy(),
            positions=positions,
            metas=[
                {"success": success, "human_collision": bool(c), **scene} for c, scene in zip(picked.collided, scenes)
            ],
            idempotency_key=f"{episode}-online",
        )  # a replayed episode (restarted robot) stores once
        self.requests.add("store", started, time.perf_counter())
        self.requests.stored[episode] = list(ack.ids)
        self.requests.replayed += int(ack.replayed)
        self.stored += len(picked.q)


def _text(value: Any) -> str | None:
    return None if value is None or value == "" else str(value)
