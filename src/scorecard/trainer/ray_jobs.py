"""Evaluation shards, evaluation jobs and fleet robots as Ray actors (`scorecard eval --ray`,
`scorecard reproduce --ray`, `scorecard fleet --ray`).

An evaluation is split by episode: shard i of n plays episodes i, i+n, ... of the set, each on
its own actor (spread over the cluster's nodes), and the records are merged back into set
order. Deterministic actions make the sharded records those of one process (up to float
rounding: the simulator's batched kernels see other world batches). A fleet robot is an actor
that plays its shard against the shared buffer of one memory service.

Actors that die are restarted and their job runs again (`max_restarts`); a robot's online
stores carry idempotency keys per episode, so a replayed episode is not stored twice.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

from .cluster import import_ray, node_id, spread


class JobRunner:
    """One actor: plays one shard of an evaluation, or one robot of a fleet."""

    def records(self, checkpoint: str, episode_set: str, episodes: int, num_envs: int,
                deterministic: bool, seed: int, standard_set: bool, shard: tuple[int, int]
                ) -> dict[str, Any]:
        """Episode records (dicts) of shard (i, n) of a plain checkpoint's evaluation."""
        import torch

        from .checkpoint import load_agent
        from .envs import get_episode_set, set_sim_threads, sim_config
        from .evaluate import AgentPolicy, play_episodes

        torch.set_num_threads(1)
        set_sim_threads(1)
        agent, cfg, _ = load_agent(checkpoint)
        sim_cfg = sim_config(cfg.env.sim)
        index, count = shard
        chosen = get_episode_set(episode_set, episodes, 0, sim_cfg, standard_set)[index::count]
        policy = AgentPolicy(agent, deterministic, seed=seed)
        rows = [r.to_dict() for r in play_episodes(policy, chosen, num_envs, sim_cfg)]
        return {"records": rows, "node": node_id(), "pid": os.getpid()}

    def run_job(self, job: Any) -> dict[str, Any]:
        """A memory agent's EvalJob (a shard of an evaluation, or one robot of a fleet)."""
        from .memory.evaluate import run_job

        return run_job(job) | {"node": node_id(), "pid": os.getpid()}

    def run_indexed(self, index: int, job: Any) -> tuple[int, dict[str, Any]]:
        """`run_job`, tagged with the job's place in its list (results come back unordered)."""
        return index, self.run_job(job)


def runners(count: int, max_restarts: int = 1, cpus: float = 1.0,
            names: list[str] | None = None) -> list[Any]:
    """`count` JobRunner actors, spread over the nodes; a dead one restarts and reruns.
    `cpus`: what Ray reserves for each (below 1 for robots that mostly wait); `names`: Ray
    actor names (`ray.get_actor` finds them)."""
    ray = import_ray()
    if names is not None and len(names) != count:
        raise ValueError(f"{len(names)} names for {count} actors")
    options = {"num_cpus": cpus, "max_restarts": max_restarts, "max_task_retries": max_restarts,
               **spread()}
    runner = ray.remote(JobRunner)
    return [runner.options(**options, **({"name": names[i]} if names else {})).remote()
            for i in range(count)]


def release(actors: list[Any]) -> None:
    ray = import_ray()
    for actor in actors:
        ray.kill(actor, no_restart=True)


def interleave(shards: list[list[Any]]) -> list[Any]:
    """Shard i held items i, i+n, ...: back into one list in the original order."""
    n = len(shards)
    out: list[Any] = [None] * sum(len(s) for s in shards)
    for i, shard in enumerate(shards):
        out[i::n] = shard
    return out


def sharded_records(checkpoint: str, episode_set: str, episodes: int, num_envs: int,
                    deterministic: bool, seed: int, standard_set: bool, workers: int
                    ) -> tuple[list[dict[str, Any]], list[str]]:
    """A plain checkpoint's evaluation split over `workers` actors: records in set order, and
    the node each shard ran on."""
    ray = import_ray()
    actors = runners(workers)
    try:
        parts = ray.get([a.records.remote(checkpoint, episode_set, episodes, num_envs,
                                          deterministic, seed, standard_set, (i, workers))
                         for i, a in enumerate(actors)])
    finally:
        release(actors)
    return interleave([p["records"] for p in parts]), [p["node"] for p in parts]


def run_jobs(jobs: list[Any], cpus: float = 1.0, names: list[str] | None = None
             ) -> list[dict[str, Any]]:
    """Memory EvalJobs, one actor each (`cpus` and `names` as in `runners`), results in job
    order."""
    ray = import_ray()
    actors = runners(len(jobs), cpus=cpus, names=names)
    try:
        return ray.get([a.run_job.remote(j) for a, j in zip(actors, jobs)])
    finally:
        release(actors)


def pooled_jobs(jobs: list[Any], workers: int) -> Iterator[tuple[int, dict[str, Any]]]:
    """EvalJobs on a pool of `workers` actors (`scorecard reproduce --ray`): (index, result)
    pairs as jobs finish, so a caller can show progress; the actors are released at the end."""
    import_ray()  # a clear error without the `ray` extra
    from ray.util import ActorPool

    actors = runners(min(workers, len(jobs)))
    try:
        pool = ActorPool(actors)
        yield from pool.map_unordered(lambda actor, item: actor.run_indexed.remote(*item),
                                      list(enumerate(jobs)))
    finally:
        release(actors)
