"""Does a fleet gain from sharing its online buffer? Three arms on the same episode list:

  shared   N robots filling and reading one online buffer on the memory service (a fleet)
  own      the same N robots, each filling and reading a buffer of its own
  none     no online memory: the same robots, reading the buffer the other arms start from and
           never writing to it

Every arm plays the same episodes with the same robots (robot i plays episodes i, i + N, ...),
so the arms differ only in which online entries a robot can read. That makes the control the
arms' starting buffer, read-only: for `online` (the paper's online buffer, starting empty) an
empty buffer, which gives m_hat = 0 exactly, i.e. context = 0; for `both` the checkpoint's
trained buffer. Another control can be asked for (`control`), at the price of that pairing.

The shared arm's robots run side by side, so what one reads from another depends on timing:
that arm is not bit-reproducible; the other two are.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack, nullcontext
from multiprocessing import get_context
from typing import Any, Literal

from scorecard.client import MemoryClient, parse_address
from scorecard.trainer.checkpoint import git_revision, load_agent
from scorecard.trainer.evaluate import markdown_table, summarize
from scorecard.trainer.memory.deploy import BufferMode, open_eval_buffer
from scorecard.trainer.memory.evaluate import EvalJob, trained_buffer_of
from scorecard.trainer.memory.fleet import run_robots
from scorecard.trainer.memory.online import OnlineConfig

from .fleet_report import ARM_LABELS, learning_curve, paired_rows

Control = Literal["context0", "trained"]
ARMS = ("shared", "own", "none")


def default_control(mode: BufferMode) -> Control:
    """The arms' starting buffer, read-only (see the module)."""
    return "context0" if mode == "online" else "trained"


def fleet_jobs(
    arm: str,
    checkpoint: str,
    robots: int,
    episodes: int,
    episode_set: str,
    address: str,
    mode: BufferMode,
    online: OnlineConfig,
    envs: int,
    control: Control,
    shared_buffer: str | None = None,
) -> list[EvalJob]:
    """One job per robot for an arm; every arm gives robot i the same shard (i, robots)."""
    common: dict[str, Any] = dict(
        checkpoint=checkpoint, episode_set=episode_set, episodes=episodes, envs=envs, memory=address, online=online
    )
    if arm == "shared":
        extra: dict[str, Any] = {"setting": mode, "buffer": shared_buffer}
    elif arm == "own":
        extra = {"setting": mode, "buffer": None}  # each job opens (and deletes) its own buffer
    elif arm == "none":
        extra = {"setting": control, "buffer": None}
    else:
        raise ValueError(f"unknown arm {arm!r}; expected one of {ARMS}")
    return [EvalJob(**common, **extra, agent_id=f"robot-{i}", shard=(i, robots), label=arm) for i in range(robots)]


def merge_shards(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The robots' records (robot i: episodes i, i + N, ...) back in set order."""
    from scorecard.trainer.ray_jobs import interleave

    return interleave([r["records"] for r in results])


def run_fleet_compare(
    checkpoint: str,
    robots: int = 2,
    episodes: int = 40,
    episode_set: str = "ood",
    memory: str = "serve",
    mode: BufferMode = "online",
    labels: str = "rule",
    envs: int = 8,
    block: int | None = None,
    control: Control | None = None,
    arms: tuple[str, ...] = ARMS,
    ray_actors: bool = False,
    processes: bool = True,
    on_arm: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Play every arm in turn on one memory service; the payload holds the set-up, per-arm
    summaries and records, the learning curve (blocks of `block` episodes, default
    robots * envs: one round of every robot's worlds), the paired differences, buffer stats.
    Over HTTP each robot is a process; `processes=False` makes them threads of this process,
    each with its own HTTP client (cheaper to start, slower to run). `on_arm(arm)` is called as
    each arm ends (a progress bar)."""
    from scorecard.client.local import local_service

    if robots < 1:
        raise ValueError("a fleet needs at least one robot")
    if episodes < robots:
        raise ValueError(f"{episodes} episodes cannot give each of {robots} robots one")
    unknown = set(arms) - set(ARMS)
    if unknown or not arms:
        raise ValueError(f"unknown arms {sorted(unknown)}; expected some of {ARMS}")
    control = control or default_control(mode)
    block = block or robots * envs
    online = OnlineConfig(labels=labels)  # type: ignore[arg-type]
    start = time.time()
    with ExitStack() as stack:
        address = stack.enter_context(local_service() if memory == "serve" else nullcontext(memory))
        kind, _ = parse_address(address)
        pool = None
        if kind == "http" and processes and not ray_actors:  # one spawn of the robots' processes for all arms
            pool = stack.enter_context(ProcessPoolExecutor(robots, mp_context=get_context("spawn")))
        agent, _, _ = load_agent(checkpoint)
        mem = stack.enter_context(MemoryClient(address, actor="fleet-compare"))
        records: dict[str, list[dict[str, Any]]] = {}
        memory_stats: dict[str, Any] = {}
        wall: dict[str, float] = {}
        for arm in arms:
            t0 = time.time()
            shared = None
            if arm == "shared":
                shared = open_eval_buffer(
                    mem, agent, mode, trained_buffer_of(checkpoint), name=f"fleet-{mode}-{uuid.uuid4().hex[:8]}"
                )
            jobs = fleet_jobs(
                arm, checkpoint, robots, episodes, episode_set, address, mode, online, envs, control, shared
            )
            try:
                results = run_robots(jobs, address, mem, ray_actors, pool, processes)
                if shared is not None:
                    memory_stats[arm] = {"buffer": mem.get_buffer(shared).model_dump(mode="json")}
            finally:
                if shared is not None:
                    mem.delete_buffer(shared)
            records[arm] = merge_shards(results)
            memory_stats.setdefault(arm, {})["robots"] = {j.agent_id: r["memory"] for j, r in zip(jobs, results)}
            wall[arm] = time.time() - t0
            if on_arm is not None:
                on_arm(arm)
    ids = {arm: [r["episode_id"] for r in recs] for arm, recs in records.items()}
    first = next(iter(ids.values()))
    if any(v != first for v in ids.values()):  # the pairing rests on it: never report without
        raise RuntimeError("the arms played different episode lists")
    summaries = {ARM_LABELS[a]: summarize(r) for a, r in records.items()}
    return {
        "setup": {
            "checkpoint": checkpoint,
            "robots": robots,
            "episodes": episodes,
            "episode_set": episode_set,
            "envs": envs,
            "buffer_mode": mode,
            "labels": labels,
            "control": control,
            "block": block,
            "memory_kind": kind,
            "arms": list(arms),
            "ray_actors": ray_actors,
            "processes": processes,
            "revision": git_revision(),
        },
        "episode_ids": first,
        "summary": summaries,
        "table": markdown_table(summaries),
        "curve": {a: learning_curve(r, block) for a, r in records.items()},
        "paired": paired_rows(records),
        "memory": memory_stats,
        "records": records,
        "wall_s": {"arms": wall, "total": time.time() - start},
    }
