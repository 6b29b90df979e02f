"""Evaluate one agent in one memory setting on a fixed episode set.

Settings (the columns of the paper's Tables II-V):
  baseline   a checkpoint without memory (the control trained with the same budget)
  context0   the memory agent with its memory feature zeroed
  trained    the memory agent reading the buffer that shipped with its checkpoint
  online     the memory agent with an empty buffer filled during evaluation (no gradients)
  both       the trained buffer, with online entries added to it
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any, Literal

import torch
from pydantic import BaseModel, ConfigDict, Field

from scorecard.client import MemoryClient

from ..checkpoint import load_agent
from ..evaluate import AgentPolicy, play_episodes, summarize
from .deploy import MemoryPolicy, open_eval_buffer
from .online import OnlineConfig

Setting = Literal["baseline", "context0", "trained", "online", "both"]
TRAINED_BUFFER_FILE = "buffer.scorecard"


class EvalJob(BaseModel):
    """One evaluation: picklable, so a process pool can run many side by side."""

    model_config = ConfigDict(extra="forbid")

    checkpoint: str
    setting: Setting
    episode_set: str = "id"
    episodes: int = Field(200, ge=1)
    envs: int = Field(16, ge=1)
    set_seed: int = 0
    memory: str = Field("memory://", description="client address for the buffers")
    online: OnlineConfig = Field(default_factory=OnlineConfig)
    agent_id: str = "agent-0"
    label: str = ""
    buffer: str | None = Field(None, description="an existing buffer to use (a fleet's shared "
                               "one); None: a fresh buffer for this job, deleted after it")
    shard: tuple[int, int] = Field((0, 1), description="(i, n): play episodes i, i+n, ... only")
    order: Literal["set", "map_rounds"] = Field(
        "set", description="set: the set's order (a map's episodes side by side); map_rounds: one "
        "episode per map per round, so a map's earlier episodes end before its later ones start")
    step_period: float = Field(0.0, ge=0, description="every step takes at least this many "
                               "seconds: robots at a control period (0: as fast as the CPU)")
    request_log: bool = Field(False, description="also return the seconds of every memory query "
                              "and store, and the episodes stored (a fleet's load figures)")


def trained_buffer_of(checkpoint: str | Path) -> Path:
    return Path(checkpoint).parent / TRAINED_BUFFER_FILE


def run_job(job: EvalJob, client: MemoryClient | None = None,
            on_episode: Callable[[Any], None] | None = None) -> dict[str, Any]:
    """Play the job's episodes; returns summary (95% CIs), per-episode records, memory stats.

    `client` shares an open client (agents of one process); by default the job opens its own
    at `job.memory`. `on_episode` sees each EpisodeRecord as its episode ends."""
    from ..envs import by_map_rounds, get_episode_set, set_sim_threads, sim_config

    torch.set_num_threads(1)
    set_sim_threads(1)
    agent, cfg, ckpt = load_agent(job.checkpoint)
    sim_cfg = sim_config(cfg.env.sim)
    index, count = job.shard
    episodes = get_episode_set(job.episode_set, job.episodes, job.set_seed, sim_cfg)
    if job.order == "map_rounds":
        episodes = by_map_rounds(episodes)
    episodes = episodes[index::count]
    memory_stats: dict[str, Any] = {}
    if job.setting == "baseline":
        policy: AgentPolicy = AgentPolicy(agent, deterministic=True)
        records = play_episodes(policy, episodes, job.envs, sim_cfg, on_episode, job.step_period)
    elif job.setting == "context0":
        policy = MemoryPolicy(agent, None, None)
        records = play_episodes(policy, episodes, job.envs, sim_cfg, on_episode, job.step_period)
    else:
        own = client is None
        mem = MemoryClient(job.memory, actor=job.agent_id) if own else client
        assert mem is not None
        try:
            buffer = job.buffer or open_eval_buffer(mem, agent, job.setting,
                                                    trained_buffer_of(job.checkpoint))
            online = job.online if job.setting in ("online", "both") else None
            policy = MemoryPolicy(agent, mem, buffer, online=online, agent_id=job.agent_id)
            policy.maps = {e.episode_id: f"{e.map_family}-{e.map_seed}" for e in episodes}
            try:
                records = play_episodes(policy, episodes, job.envs, sim_cfg, on_episode,
                                        job.step_period)
                stats = mem.get_buffer(buffer)
                memory_stats = {"buffer_size": stats.size, "online_stored": policy.stored,
                                "queries": stats.queries_total}
                if job.request_log:
                    memory_stats["requests"] = asdict(policy.requests)
            finally:
                if job.buffer is None:
                    mem.delete_buffer(buffer)
        finally:
            if own:
                mem.close()
    dicts = [r.to_dict() for r in records]
    return {"job": job.model_dump(), "summary": summarize(dicts), "records": dicts,
            "memory": memory_stats, "global_step": ckpt.get("global_step")}
