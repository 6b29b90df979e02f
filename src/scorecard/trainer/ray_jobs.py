"""Work on Ray actors: evaluation shards, evaluation jobs and fleet robots (`scorecard eval --ray`,
`scorecard reproduce --ray`, `scorecard fleet run --ray`).

An actor runs the module-level function it is handed (Ray pickles such a function by reference,
module and name), so the caller says what runs: `evaluate.py` a shard of a plain checkpoint's
evaluation, the memory its `run_job`. This module imports neither of them: both sit above it.

An evaluation is split by episode: shard i of n plays episodes i, i+n, ... of the set, each on
its own actor (spread over the cluster's nodes), and the records are merged back into set
order (`interleave`). Deterministic actions make the sharded records those of one process (up
to float rounding: the simulator's batched kernels see other world batches). A fleet robot is
an actor that plays its shard against the shared buffer of one memory service.

Actors that die are restarted and their call runs again (`max_restarts`); a robot's online
stores carry idempotency keys per episode, so a replayed episode is not stored twice.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from typing import Any

from .cluster import import_ray, node_id, spread

Call = Callable[..., dict[str, Any]]  # a module-level function: what an actor runs


class JobRunner:
    """One actor: runs one call at a time (a shard of an evaluation, one robot of a fleet)."""

    def call(self, fn: Call, *args: Any) -> dict[str, Any]:
        """`fn(*args)`, tagged with the node and the process it ran in."""
        return fn(*args) | {"node": node_id(), "pid": os.getpid()}

    def call_indexed(self, index: int, fn: Call, *args: Any) -> tuple[int, dict[str, Any]]:
        """`call`, tagged with the call's place in its list (results come back unordered)."""
        return index, self.call(fn, *args)


def runners(count: int, max_restarts: int = 1, cpus: float = 1.0, names: list[str] | None = None) -> list[Any]:
    """`count` JobRunner actors, spread over the nodes; a dead one restarts and reruns.
    `cpus`: what Ray reserves for each (below 1 for robots that mostly wait); `names`: Ray
    actor names (`ray.get_actor` finds them)."""
    ray = import_ray()
    if names is not None and len(names) != count:
        raise ValueError(f"{len(names)} names for {count} actors")
    options = {"num_cpus": cpus, "max_restarts": max_restarts, "max_task_retries": max_restarts, **spread()}
    runner = ray.remote(JobRunner)
    return [runner.options(**options, **({"name": names[i]} if names else {})).remote() for i in range(count)]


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


def run_calls(
    fn: Call, calls: list[tuple[Any, ...]], cpus: float = 1.0, names: list[str] | None = None
) -> list[dict[str, Any]]:
    """`fn(*args)` for every `args` in `calls`, one actor each (`cpus` and `names` as in
    `runners`), results in call order."""
    ray = import_ray()
    actors = runners(len(calls), cpus=cpus, names=names)
    try:
        return ray.get([a.call.remote(fn, *args) for a, args in zip(actors, calls)])
    finally:
        release(actors)


def pooled_calls(fn: Call, calls: list[tuple[Any, ...]], workers: int) -> Iterator[tuple[int, dict[str, Any]]]:
    """`fn(*args)` for every `args` in `calls` on a pool of `workers` actors (`scorecard
    reproduce --ray`): (index, result) pairs as calls finish, so a caller can show progress;
    the actors are released at the end."""
    import_ray()  # a clear error without the `ray` extra
    from ray.util import ActorPool

    actors = runners(min(workers, len(calls)))
    try:
        pool = ActorPool(actors)
        yield from pool.map_unordered(
            lambda actor, item: actor.call_indexed.remote(item[0], fn, *item[1]), list(enumerate(calls))
        )
    finally:
        release(actors)
