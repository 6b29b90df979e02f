"""Evaluate one agent in one memory setting on a fixed episode set.

Settings (the columns of the paper's Tables II-V):
  baseline   a checkpoint without memory (the control trained with the same budget)
  context0   the memory agent with its memory feature zeroed
  trained    the memory agent reading the buffer that shipped with its checkpoint
  online     the memory agent with an empty buffer filled during evaluation (no gradients)
  both       the trained buffer, with online entries added to it

`evaluate` is the one evaluation of a checkpoint (`scorecard eval`): a memory agent in one of
these settings, a plain checkpoint through `scorecard.trainer.evaluate.evaluate_checkpoint`,
either on this machine or split by episode over Ray actors.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any, Literal

import torch
from pydantic import BaseModel, ConfigDict, Field

from scorecard.client import MemoryClient

from ..checkpoint import load_agent, load_checkpoint
from ..cluster import ray_session
from ..evaluate import (
    AgentPolicy,
    OnEpisode,
    evaluate_checkpoint,
    markdown_table,
    play_episodes,
    summarize,
    write_results,
)
from ..rundir import RunDir
from .deploy import MemoryPolicy, open_eval_buffer
from .online import Labeling, OnlineConfig

Setting = Literal["baseline", "context0", "trained", "online", "both"]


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
    buffer: str | None = Field(
        None,
        description="an existing buffer to use (a fleet's shared "
        "one); None: a fresh buffer for this job, deleted after it",
    )
    shard: tuple[int, int] = Field((0, 1), description="(i, n): play episodes i, i+n, ... only")
    order: Literal["set", "map_rounds"] = Field(
        "set",
        description="set: the set's order (a map's episodes side by side); map_rounds: one "
        "episode per map per round, so a map's earlier episodes end before its later ones start",
    )
    step_period: float = Field(
        0.0,
        ge=0,
        description="every step takes at least this many seconds: robots at a control period (0: as fast as the CPU)",
    )
    request_log: bool = Field(
        False,
        description="also return the seconds of every memory query "
        "and store, and the episodes stored (a fleet's load figures)",
    )


def trained_buffer_of(checkpoint: str | Path) -> Path:
    return RunDir.of(checkpoint).buffer


def run_job(
    job: EvalJob, client: MemoryClient | None = None, on_episode: Callable[[Any], None] | None = None
) -> dict[str, Any]:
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
            buffer = job.buffer or open_eval_buffer(mem, agent, job.setting, trained_buffer_of(job.checkpoint))
            online = job.online if job.setting in ("online", "both") else None
            policy = MemoryPolicy(agent, mem, buffer, online=online, agent_id=job.agent_id)
            policy.maps = {e.episode_id: f"{e.map_family}-{e.map_seed}" for e in episodes}
            try:
                records = play_episodes(policy, episodes, job.envs, sim_cfg, on_episode, job.step_period)
                stats = mem.get_buffer(buffer)
                memory_stats = {
                    "buffer_size": stats.size,
                    "online_stored": policy.stored,
                    "queries": stats.queries_total,
                }
                if job.request_log:
                    memory_stats["requests"] = asdict(policy.requests)
            finally:
                if job.buffer is None:
                    mem.delete_buffer(buffer)
        finally:
            if own:
                mem.close()
    dicts = [r.to_dict() for r in records]
    return {
        "job": job.model_dump(),
        "summary": summarize(dicts),
        "records": dicts,
        "memory": memory_stats,
        "global_step": ckpt.get("global_step"),
    }


def run_job_on_ray(job: EvalJob, workers: int) -> dict[str, Any]:
    """`run_job` split by episode over `workers` actors of the connected Ray cluster, its
    records merged back in set order; the memory stats of every shard."""
    from ..ray_jobs import interleave, run_calls

    parts = run_calls(run_job, [(job.model_copy(update={"shard": (i, workers)}),) for i in range(workers)])
    records = interleave([p["records"] for p in parts])
    return {
        "job": job.model_dump(),
        "summary": summarize(records),
        "records": records,
        "memory": {"shards": [p["memory"] for p in parts]},
        "global_step": parts[0]["global_step"],
        "ray": {"workers": workers, "nodes": [p["node"] for p in parts]},
    }


class EvalOptionError(ValueError):
    """An evaluation asked for what its checkpoint or its other options cannot do; `option` is
    the `evaluate` argument at fault."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(message)
        self.option = option


def is_memory_agent(checkpoint: str | Path) -> bool:
    return bool(load_checkpoint(checkpoint)["config"].get("memory", {}).get("enabled"))


def check_evaluation(
    has_memory: bool, setting: Setting | None, standard_set: bool, on_ray: bool, set_seed: int
) -> None:
    """Refuse, before anything plays, an evaluation that cannot run as asked."""
    if not has_memory and setting not in (None, "baseline"):
        raise EvalOptionError("setting", "this checkpoint has no memory")
    if has_memory and not standard_set:
        raise EvalOptionError("set_sampling", "memory agents are evaluated on the standard sets only")
    if on_ray and has_memory and (setting or "trained") in ("online", "both"):
        raise EvalOptionError(
            "ray",
            "an online buffer is filled in episode order by one agent; split "
            "over actors it is a fleet (scorecard fleet run --ray)",
        )
    if on_ray and set_seed != 0 and not has_memory:
        raise EvalOptionError("set_seed", "Ray shards play the standard episode list only")


def evaluate(
    checkpoint: str | Path,
    episode_set: str = "id",
    episodes: int | None = None,
    envs: int = 8,
    deterministic: bool = True,
    seed: int = 0,
    set_seed: int = 0,
    out_dir: str | Path = "results/eval",
    gifs: int = 0,
    setting: Setting | None = None,
    memory: str = "memory://",
    labels: Labeling = "rule",
    standard_set: bool = True,
    sim_threads: int = 1,
    ray: str | None = None,
    workers: int = 2,
    on_episode: OnEpisode | None = None,
) -> str:
    """Evaluate a checkpoint on the first `episodes` (200) of a fixed set; writes JSON (summary,
    per-episode records) and markdown under `out_dir` and returns the markdown table.

    A memory agent plays in `setting` (default trained) against `memory`, with `labels` for
    online entries: `<set>-<setting>.json`. A plain checkpoint plays greedy (or, not
    `deterministic`, sampled with `seed`) actions, on the standard set or (not `standard_set`)
    one drawn from its own start/goal sampling, with `gifs` episodes rendered: `<set>.json`.
    `set_seed` draws another list of episodes of the set (0: the standard list). `ray` (a
    `--ray` address: local, auto or host:port) splits the episodes over `workers` actors.
    Raises EvalOptionError, before anything plays, for what cannot run as asked."""
    has_memory = is_memory_agent(checkpoint)
    check_evaluation(has_memory, setting, standard_set, ray is not None, set_seed)
    with ray_session(ray) as on_ray:
        if not has_memory:
            return evaluate_checkpoint(
                checkpoint,
                episode_set,
                episodes,
                envs,
                deterministic,
                seed,
                out_dir,
                gifs,
                standard_set=standard_set,
                sim_threads=sim_threads,
                ray_workers=workers if on_ray else None,
                on_episode=on_episode,
                set_seed=set_seed,
            )
        job = EvalJob(
            checkpoint=str(checkpoint),
            setting=setting or "trained",
            episode_set=episode_set,
            episodes=episodes or 200,
            envs=envs,
            set_seed=set_seed,
            memory=memory,
            online=OnlineConfig(labels=labels),
        )
        res = run_job_on_ray(job, workers) if on_ray else run_job(job, on_episode=on_episode)
    table = markdown_table({f"{Path(checkpoint).parent.name}@{episode_set}:{job.setting}": res["summary"]})
    write_results(out_dir, f"{episode_set}-{job.setting}", res, table)
    return table
