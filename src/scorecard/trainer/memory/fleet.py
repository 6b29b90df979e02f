"""A fleet: several agents (simulated robots) sharing one online buffer.

Over HTTP every agent is its own process talking to one memory service (started here with
`memory="serve"`, or an existing one at http://host:port); with an embedded address the
agents are threads of this process sharing one in-process engine. Each agent plays its own
shard of the episode set, stores its episodes' scorecards in the shared buffer and reads what
every other agent stored.
"""

from __future__ import annotations

import time
import uuid
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import nullcontext
from multiprocessing import get_context
from typing import Any

from scorecard.client import MemoryClient, parse_address

from ..checkpoint import load_agent
from ..evaluate import markdown_table, summarize
from ..ray_jobs import run_calls
from .deploy import BufferMode, open_eval_buffer
from .evaluate import EvalJob, run_job, trained_buffer_of
from .online import OnlineConfig


def run_robots(jobs: list[EvalJob], address: str, client: MemoryClient, ray_actors: bool = False,
               pool: Executor | None = None, processes: bool = True) -> list[dict[str, Any]]:
    """Play the robots' jobs side by side, results in job order: over HTTP each robot is a
    process (or a Ray actor; with `processes=False` a thread with its own HTTP client),
    embedded they are threads sharing `client`'s engine. `pool`: a process pool to reuse (one
    spawn for several runs of the same robots)."""
    kind, _ = parse_address(address)
    if ray_actors:
        if kind != "http":
            raise ValueError(f"Ray actors cannot share the embedded buffer {address!r}: "
                             "use the memory service (serve or http://host:port)")
        return run_calls(run_job, [(job,) for job in jobs])
    if kind == "http" and processes:
        if pool is not None:
            return list(pool.map(run_job, jobs))
        with ProcessPoolExecutor(len(jobs), mp_context=get_context("spawn")) as own:
            return list(own.map(run_job, jobs))
    shared = client if kind != "http" else None  # embedded: one engine, so one client
    with ThreadPoolExecutor(len(jobs)) as threads:
        return list(threads.map(lambda j: run_job(j, shared), jobs))


def run_fleet(checkpoint: str, agents: int = 2, episodes: int = 40, episode_set: str = "ood",
              memory: str = "serve", mode: BufferMode = "online", labels: str = "rule",
              envs: int = 8, ray_actors: bool = False) -> dict[str, Any]:
    """Run `agents` agents on one shared buffer; per-agent and fleet metrics + buffer stats.
    `ray_actors`: each agent is an actor of the connected Ray cluster (HTTP memory only)."""
    from scorecard.client.local import local_service

    if agents < 1:
        raise ValueError("a fleet needs at least one agent")
    start = time.time()
    server = local_service() if memory == "serve" else nullcontext(memory)
    with server as address:
        agent, _, _ = load_agent(checkpoint)
        buffer = f"fleet-{mode}-{uuid.uuid4().hex[:8]}"
        with MemoryClient(address, actor="fleet") as mem:
            open_eval_buffer(mem, agent, mode, trained_buffer_of(checkpoint), name=buffer)
            jobs = [EvalJob(checkpoint=checkpoint, setting=mode, episode_set=episode_set,
                            episodes=episodes, envs=envs, memory=address, buffer=buffer,
                            online=OnlineConfig(labels=labels),  # type: ignore[arg-type]
                            agent_id=f"robot-{i}", shard=(i, agents)) for i in range(agents)]
            results = run_robots(jobs, address, mem, ray_actors)
            stats = mem.get_buffer(buffer)
            mem.delete_buffer(buffer)
    columns = {j.agent_id: r["summary"] for j, r in zip(jobs, results)}
    columns["fleet"] = summarize([rec for r in results for rec in r["records"]])
    return {"table": markdown_table(columns), "buffer": stats.model_dump(mode="json"),
            "address": address, "wall_s": time.time() - start,
            "per_agent_stored": {j.agent_id: r["memory"].get("online_stored", 0)
                                 for j, r in zip(jobs, results)},
            "nodes": {j.agent_id: r["node"] for j, r in zip(jobs, results) if "node" in r}}
