"""A fleet: several agents (simulated robots) sharing one online buffer.

Over HTTP every agent is its own process talking to one memory service (started here with
`memory="serve"`, or an existing one at http://host:port); with an embedded address the
agents are threads of this process sharing one in-process engine. Each agent plays its own
shard of the episode set, stores its episodes' scorecards in the shared buffer and reads what
every other agent stored. With `buffers` > 1 the robots are split over that many buffers (one
per site: robot i fills buffer i mod n), which a sharded service spreads over its shards.

Every run reports the load the robots put on the memory (query and store latencies, stores
per second) and checks the buffers against what the robots say they stored: no episode stored
twice, none missing, also when a robot (a Ray actor) was killed and replayed its episodes.
"""

from __future__ import annotations

import time
import uuid
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import nullcontext
from multiprocessing import get_context
from typing import Any

import numpy as np

from scorecard.client import MemoryClient, parse_address

from ..checkpoint import load_agent
from ..evaluate import markdown_table, summarize
from ..ray_jobs import run_calls
from .deploy import BufferMode, open_eval_buffer
from .evaluate import EvalJob, run_job, trained_buffer_of
from .online import OnlineConfig


def run_robots(
    jobs: list[EvalJob],
    address: str,
    client: MemoryClient,
    ray_actors: bool = False,
    pool: Executor | None = None,
    processes: bool = True,
    cpus_per_robot: float = 1.0,
    actor_names: list[str] | None = None,
) -> list[dict[str, Any]]:
    """Play the robots' jobs side by side, results in job order: over HTTP each robot is a
    process (or a Ray actor, reserving `cpus_per_robot`, named `actor_names`; with
    `processes=False` a thread with its own HTTP client), embedded they are threads sharing
    `client`'s engine. `pool`: a process pool to reuse (one spawn for several runs of the same
    robots)."""
    kind, _ = parse_address(address)
    if ray_actors:
        if kind != "http":
            raise ValueError(
                f"Ray actors cannot share the embedded buffer {address!r}: "
                "use the memory service (serve or http://host:port)"
            )
        return run_calls(run_job, [(job,) for job in jobs], cpus=cpus_per_robot, names=actor_names)
    if kind == "http" and processes:
        if pool is not None:
            return list(pool.map(run_job, jobs))
        with ProcessPoolExecutor(len(jobs), mp_context=get_context("spawn")) as own:
            return list(own.map(run_job, jobs))
    shared = client if kind != "http" else None  # embedded: one engine, so one client
    with ThreadPoolExecutor(len(jobs)) as threads:
        return list(threads.map(lambda j: run_job(j, shared), jobs))


def run_fleet(
    checkpoint: str,
    agents: int = 2,
    episodes: int = 40,
    episode_set: str = "ood",
    memory: str = "serve",
    mode: BufferMode = "online",
    labels: str = "rule",
    envs: int = 8,
    ray_actors: bool = False,
    buffers: int = 1,
    step_period: float = 0.0,
    cpus_per_robot: float = 1.0,
    actor_prefix: str | None = None,
    buffer_prefix: str | None = None,
) -> dict[str, Any]:
    """Run `agents` agents on shared buffers (`buffers` of them, robot i on buffer i mod n);
    per-agent and fleet metrics, buffer stats, the memory's load and the buffers' check.
    `ray_actors`: each agent is an actor of the connected Ray cluster (HTTP memory only),
    reserving `cpus_per_robot` and named `{actor_prefix}-{i}` when a prefix is given;
    `step_period`: every step of a robot's worlds takes at least this many seconds;
    `buffer_prefix`: the buffers are named `{prefix}-{b}` (one buffer: the prefix itself), as a
    fleet names its sites, else `fleet-{mode}-{random}`. The buffers are deleted at the end."""
    from scorecard.client.local import local_service

    if agents < 1:
        raise ValueError("a fleet needs at least one agent")
    if not 1 <= buffers <= agents:
        raise ValueError(f"buffers must be between 1 and the {agents} agents, got {buffers}")
    start = time.time()
    server = local_service() if memory == "serve" else nullcontext(memory)
    with server as address:
        agent, _, _ = load_agent(checkpoint)
        tag = uuid.uuid4().hex[:8]
        prefix = buffer_prefix or f"fleet-{mode}-{tag}"
        names = [prefix + (f"-{b}" if buffers > 1 else "") for b in range(buffers)]
        with MemoryClient(address, actor="fleet") as mem:
            for name in names:
                open_eval_buffer(mem, agent, mode, trained_buffer_of(checkpoint), name=name)
            jobs = [
                EvalJob(
                    checkpoint=checkpoint,
                    setting=mode,
                    episode_set=episode_set,
                    episodes=episodes,
                    envs=envs,
                    memory=address,
                    buffer=names[i % buffers],
                    online=OnlineConfig(labels=labels),  # type: ignore[arg-type]
                    agent_id=f"robot-{i}",
                    shard=(i, agents),
                    step_period=step_period,
                    request_log=True,
                )
                for i in range(agents)
            ]
            actors = [f"{actor_prefix}-{i}" for i in range(agents)] if actor_prefix else None
            results = run_robots(jobs, address, mem, ray_actors, cpus_per_robot=cpus_per_robot, actor_names=actors)
            stats = [mem.get_buffer(name) for name in names]
            check = check_buffers(mem, names, jobs, results) if mode == "online" else None
            for name in names:
                mem.delete_buffer(name)
    columns = {j.agent_id: r["summary"] for j, r in zip(jobs, results)}
    columns["fleet"] = summarize([rec for r in results for rec in r["records"]])
    return {
        "table": markdown_table(columns),
        "buffer": stats[0].model_dump(mode="json"),
        "buffers": [b.model_dump(mode="json") for b in stats],
        "address": address,
        "wall_s": time.time() - start,
        "per_agent_stored": {j.agent_id: r["memory"].get("online_stored", 0) for j, r in zip(jobs, results)},
        "load": memory_load([r["memory"].get("requests") for r in results]),
        "check": check,
        "nodes": {j.agent_id: r["node"] for j, r in zip(jobs, results) if "node" in r},
    }


def memory_load(logs: list[dict[str, Any] | None]) -> dict[str, Any] | None:
    """The robots' request logs (RequestLog as dicts) as the fleet's load on the memory: query
    and store latency percentiles (ms) over every robot's requests (a query request carries
    one row per world of the robot; a store request one episode's entries), and requests per
    second over the span from the first request to the last."""
    present = [log for log in logs if log]
    if not present:
        return None
    # Each robot's own rate over its own span, summed: the fleet's rate while all of them play
    # (the span of the whole run also holds the tail where the last robots play alone).
    own = [
        (len(log["query_s"]), len(log["store_s"]), log["last_at"] - log["first_at"])
        for log in present
        if log["first_at"] is not None and log["last_at"] > log["first_at"]
    ]
    query = np.asarray([s for log in present for s in log["query_s"]]) * 1e3
    store = np.asarray([s for log in present for s in log["store_s"]]) * 1e3
    firsts = [log["first_at"] for log in present if log["first_at"] is not None]
    lasts = [log["last_at"] for log in present if log["last_at"] is not None]
    span = max(lasts) - min(firsts) if firsts else 0.0

    def pct(values: np.ndarray, q: float) -> float | None:
        return float(np.percentile(values, q)) if len(values) else None

    return {
        "robots": len(present),
        "query_requests": int(len(query)),
        "store_requests": int(len(store)),
        "query_ms_p50": pct(query, 50),
        "query_ms_p99": pct(query, 99),
        "store_ms_p50": pct(store, 50),
        "store_ms_p99": pct(store, 99),
        "span_s": span,
        "query_requests_per_s": len(query) / span if span else None,
        "store_requests_per_s": len(store) / span if span else None,
        "fleet_query_requests_per_s": sum(q / t for q, _, t in own),
        "fleet_store_requests_per_s": sum(n / t for _, n, t in own),
    }


def check_buffers(
    mem: MemoryClient, names: list[str], jobs: list[EvalJob], results: list[dict[str, Any]]
) -> dict[str, Any]:
    """The online buffers against the robots' own account, the entry ids the service
    acknowledged for each episode a robot's (last, complete) run stored: an acknowledged entry
    not in its buffer is missing, an entry there that no robot was acknowledged for is
    unexpected (an episode stored twice would leave such entries), and an episode whose
    entries are not exactly its acknowledged ones counts among the mismatched. FIFO evictions
    would show as missing, so the evicted count is given too (0 for the check to be exact)."""
    acked: dict[str, dict[str, list[int]]] = {name: {} for name in names}
    replayed = 0
    for job, result in zip(jobs, results):
        assert job.buffer is not None
        log = result["memory"].get("requests", {})
        acked[job.buffer].update(log.get("stored", {}))
        replayed += log.get("replayed", 0)
    missing = unexpected = mismatched = entries = evicted = 0
    for name in names:
        by_episode: dict[str | None, set[int]] = {}
        for row in mem.iter_entries(name):
            by_episode.setdefault(row.episode_id, set()).add(row.id)
            entries += 1
        expected = {ep: set(ids) for ep, ids in acked[name].items()}
        known = set().union(*expected.values()) if expected else set()
        present = set().union(*by_episode.values()) if by_episode else set()
        missing += len(known - present)
        unexpected += len(present - known)
        mismatched += sum(by_episode.get(ep, set()) != ids for ep, ids in expected.items())
        stats = mem.get_buffer(name)
        evicted += max(stats.inserted_total - stats.size, 0)
    return {
        "entries": entries,
        "episodes_stored": sum(len(v) for v in acked.values()),
        "stores_replayed": replayed,
        "entries_missing": missing,
        "entries_unexpected": unexpected,
        "episodes_mismatched": mismatched,
        "entries_evicted": evicted,
    }
