"""Rollouts from Ray actors, on one machine or a cluster (`run.collector: ray`).

Each `RolloutWorker` actor holds its share of the worlds (`ppo.num_envs / run.ray.workers`),
a copy of the agent, the teacher and, in memory runs, a copy of the learner's buffer that comes
with the weights (memory/replica.py), from which it answers its rollout's queries. Like
the pipelined collector, the actors collect the next rollout with the weights of before the
current update while the learner updates: the policy lag is one update, never more (only one
rollout per actor is ever in flight), and it is logged (`perf/policy_lag`).

The learner broadcasts the weights (and the buffer's snapshot) once per update: one `ray.put`
each, whose reference every actor receives; Ray moves the bytes to each node once. An actor
that dies (its process killed, its node lost) is restarted by Ray (`run.ray.max_restarts`) and
the rollout it owed is collected again on the restarted actor, in fresh worlds;
`perf/actor_restarts` counts them.

With one worker, the rollout is the pipelined collector's, field by field (same worlds seed,
same sampling seed).
"""

from __future__ import annotations

import os
import time
import uuid
import warnings
from dataclasses import replace
from typing import Any

import torch

from .agent import Agent
from .cluster import connect, disconnect, import_ray, node_id, spread
from .collector import CollectsAhead, RolloutPlan, _Worlds, load_storage_payload, storage_payload
from .config import TrainConfig
from .envs import EnvFactory, SimulatorFactory, obs_dims, obs_layout, set_sim_threads
from .extension import Extension
from .memory.replica import BufferReplica, snapshot_of
from .rollout import RolloutStorage


def shard_plan(plan: RolloutPlan, index: int, workers: int) -> RolloutPlan:
    """The plan for one actor's worlds: its own seed (worker 0 of 1 keeps the plan's)."""
    return replace(plan, seed=plan.seed * workers + index)


class RolloutWorker:
    """One actor: its worlds, its copy of the agent, and (memory runs) a memory client."""

    def __init__(
        self,
        cfg_data: dict[str, Any],
        factory: EnvFactory,
        first: RolloutPlan,
        torch_seed: int,
        index: int,
        workers: int,
    ):
        cfg = TrainConfig.model_validate(cfg_data)
        torch.set_num_threads(cfg.run.torch_threads)
        if isinstance(factory, SimulatorFactory):  # as the trainer does for its own worlds
            set_sim_threads(cfg.run.sim_threads)
        self.index, self.workers = index, workers
        cfg.ppo.num_envs //= workers  # this actor's share of the worlds
        self.worlds = _Worlds(cfg, factory, shard_plan(first, index, workers))
        self.dims, self.layout = obs_dims(self.worlds.envs), obs_layout(self.worlds.envs)
        self.agent = Agent(cfg.agent, **self.dims, memory=cfg.memory)
        torch.manual_seed(torch_seed + index)  # the sampling noise of this actor's rollouts
        p = cfg.ppo
        self.storage = RolloutStorage(
            p.num_steps, p.num_envs, self.layout, cfg.agent.hidden_size, cfg.agent.extra_features, p.hidden_history
        )
        # Queries only, from a copy of the learner's buffer: the learner fills its own.
        self.replica = BufferReplica(self.agent, cfg, self.storage) if cfg.memory.enabled else None
        # A restarted actor (the first died) rebuilds its worlds with the seed of the rollout it
        # is asked for, rather than replaying the first rollout's episodes.
        with warnings.catch_warnings():  # Ray's own property reads a deprecated one
            warnings.simplefilter("ignore", DeprecationWarning)
            self.rebuild = import_ray().get_runtime_context().was_current_actor_reconstructed
        self.busy = False

    def describe(self) -> dict[str, Any]:
        return {
            "obs_dims": self.dims,
            "obs_layout": self.layout,
            "pid": os.getpid(),
            "node": node_id(),
            "busy": self.busy,
        }

    def collect(
        self, weights: dict[str, torch.Tensor], plan: RolloutPlan, snapshot: bytes | None = None
    ) -> tuple[dict[str, Any], list[dict[str, Any]], float, int]:
        self.busy = True
        try:
            self.agent.load_state_dict(weights)
            own = shard_plan(plan, self.index, self.workers)
            if self.rebuild:
                self.worlds._build(own)
                self.rebuild = False
            t0 = time.perf_counter()
            memory = None
            if self.replica is not None:
                assert snapshot is not None, "a memory run's rollout comes with its buffer"
                self.replica.load(snapshot)
                memory = self.replica.memory
            finished = self.worlds.collect(self.agent, self.storage, own, memory)
            return storage_payload(self.storage), finished, time.perf_counter() - t0, os.getpid()
        finally:
            self.busy = False

    def close(self) -> None:
        self.worlds.close()
        if self.replica is not None:
            self.replica.close()


def merge_payloads(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """The actors' rollouts side by side: worlds along the env axis, in actor order."""
    if len(parts) == 1:
        return parts[0]
    out: dict[str, Any] = {}
    for key, first in parts[0].items():
        if isinstance(first, dict):
            out[key] = {k: torch.cat([p[key][k] for p in parts], 1) for k in first}
        else:  # (T, B, ...) and (history, B, ...) along dim 1; next_value (B,) along dim 0
            out[key] = torch.cat([p[key] for p in parts], 0 if first.dim() == 1 else 1)
    return out


class RayCollector(CollectsAhead):
    """Rollouts from `run.ray.workers` Ray actors, one update ahead (module docstring).

    Same contract as `PipelinedCollector.collect(agent, storage, plan, next_plan)`."""

    start_timeout = 300.0  # s for the actors to start, import torch and build their worlds

    def __init__(self, cfg: TrainConfig, factory: EnvFactory, first: RolloutPlan, torch_seed: int):
        ray = import_ray()
        rc = cfg.run.ray
        self._started_ray = connect(rc.address)
        self.workers, self.max_restarts = rc.workers, rc.max_restarts
        # Named (rollout-<run>-<i>, listed by `ray list actors`); max_concurrency 2 lets
        # `describe` answer while a rollout runs.
        remote = ray.remote(RolloutWorker)
        tag = uuid.uuid4().hex[:8]
        data = cfg.model_dump(mode="json")
        self.actors = [
            remote.options(
                name=f"rollout-{tag}-{i}",
                num_cpus=rc.cpus_per_worker,
                max_restarts=rc.max_restarts,
                max_task_retries=rc.max_restarts,
                max_concurrency=2,
                **spread(),
            ).remote(data, factory, first, torch_seed, i, rc.workers)
            for i in range(rc.workers)
        ]
        try:
            info = ray.get([a.describe.remote() for a in self.actors], timeout=self.start_timeout)
        except BaseException:
            self.close()
            raise
        self.obs_dims, self.obs_layout = info[0]["obs_dims"], info[0]["obs_layout"]
        self.pids = [i["pid"] for i in info]
        self.nodes = [i["node"] for i in info]
        self._pending: RolloutPlan | None = None
        self._memory_run = cfg.memory.enabled
        self._refs: list[Any] = []
        self._sent_at = 0  # updates the weights of the rollout in flight had seen
        self._calls = 0  # collect() calls so far = updates the learner has made
        self.rollout_seconds = 0.0  # the slowest actor's own time for the last rollout
        self.wait_seconds = 0.0  # how long the learner waited for it
        self.broadcast_seconds = 0.0
        self.policy_lag = 0
        self.restarts = 0

    def _send(self, agent: Agent, plan: RolloutPlan, held: bool = False) -> None:
        ray = import_ray()
        t0 = time.perf_counter()
        weights = ray.put(agent.state_dict())  # once per update, shared by every actor
        snapshot = None if self._memory is None else ray.put(snapshot_of(self._memory))
        self.broadcast_seconds = time.perf_counter() - t0
        self._refs = [a.collect.remote(weights, plan, snapshot) for a in self.actors]
        # The updates these weights have seen: every collect so far, but a held request goes
        # after collect counted the update that follows it and before that update runs.
        self._pending, self._sent_at = plan, self._calls - 1 if held else self._calls

    def collect(
        self,
        agent: Agent,
        storage: RolloutStorage,
        plan: RolloutPlan,
        next_plan: RolloutPlan | None = None,
        extension: Extension | None = None,
    ) -> list[dict[str, Any]]:
        """`extension`'s rollout hooks are run by the actors' own copies: the memory's queries
        (`TrainingMemory`, over a copy of its buffer) and the teacher's labels; any other
        rollout hook is refused."""
        self._open(agent, extension, self._memory_run, "run.collector ray")
        ray = import_ray()
        if self._pending is None:
            self._send(agent, plan)
        if self._pending != plan:
            raise RuntimeError(f"the actors are collecting {self._pending}, asked for {plan}")
        t0 = time.perf_counter()
        try:
            results = ray.get(self._refs)
        except ray.exceptions.RayActorError as exc:
            raise RuntimeError(
                f"a rollout actor died more often than run.ray.max_restarts={self.max_restarts} allows: {exc}"
            ) from exc
        self.wait_seconds = time.perf_counter() - t0
        self._pending, self._refs = None, []
        payloads, finished = [r[0] for r in results], [e for r in results for e in r[1]]
        self.rollout_seconds = max(r[2] for r in results)
        for i, r in enumerate(results):
            if r[3] != self.pids[i]:  # the rollout came from a restarted actor
                self.restarts += 1
                self.pids[i] = r[3]
        self.policy_lag = self._calls - self._sent_at
        load_storage_payload(storage, merge_payloads(payloads))
        self._ahead(agent, next_plan)  # with the weights of before the update that follows
        self._calls += 1
        return finished

    def stats(self) -> dict[str, float]:
        return {
            "perf/broadcast_s": self.broadcast_seconds,
            "perf/wait_s": self.wait_seconds,
            "perf/actor_restarts": float(self.restarts),
        }

    def close(self) -> None:
        ray = import_ray()
        for actor in getattr(self, "actors", []):  # a rollout still in flight is dropped
            ray.kill(actor, no_restart=True)
        self.actors = []
        disconnect(self._started_ray)
