"""Where rollouts come from: the worlds in this process, or a worker process one update ahead.

`InlineCollector` steps the worlds in the training process: collect, then update, one after
the other, so one core does all the work. `PipelinedCollector` (`run.pipeline: true`) moves
the worlds, a copy of the agent and the teacher into a worker process that collects the next
rollout with the weights of before the current update, while the training process updates:
the rollout and the update overlap on two cores. The price is a policy lag of one update, which
PPO's ratio against the stored behaviour log-probabilities already accounts for (the rollout
keeps the log-probs, values and hidden states of the policy that acted).

Both take a `RolloutPlan` per rollout: what the curriculum and the teacher schedule say at the
step the rollout starts, and the learner's extensions (src/scorecard/trainer/extension.py), whose
rollout hooks run where the worlds are: the inline collector runs them; the worker runs those
it builds itself (the teacher's labels, from the worlds it holds; the memory's queries, over a
copy of the learner's buffer that comes with the weights: memory/replica.py).
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any, Protocol

import torch

from .acting import StepFn, acting_fn
from .agent import Agent
from .config import TrainConfig
from .envs import (
    EnvFactory,
    SimulatorFactory,
    Teacher,
    goal_progress,
    make_teacher,
    obs_dims,
    obs_layout,
    set_sim_threads,
)
from .extension import Extension, Extensions
from .memory.replica import BufferReplica, snapshot_of
from .memory.runtime import TrainingMemory
from .rollout import RolloutState, RolloutStorage, collect_rollout
from .teacher import ClearOfPeople, TeacherLabels, WhenLost


@dataclass(frozen=True)
class RolloutPlan:
    """What one rollout is collected under, fixed at the step it starts."""

    rho: float | None  # curriculum density; a change means new worlds
    allow_stop: bool  # False in stages that forbid STOP (the update masks it too)
    teacher_weight: float  # 0: the teacher is not asked (an annealed-out teacher costs nothing)
    seed: int  # seeds the new worlds when rho changes

    def action_mask(self, num_actions: int, stop_action: int) -> torch.Tensor | None:
        if self.allow_stop:
            return None
        mask = torch.ones(num_actions, dtype=torch.bool)
        mask[stop_action] = False
        return mask


def plan_at(cfg: TrainConfig, curriculum: Any, step: int) -> RolloutPlan:
    return RolloutPlan(
        curriculum.rho_max_at(step), curriculum.allow_stop_at(step), cfg.teacher.weight_at(step), cfg.run.seed + step
    )


def build_teacher(cfg: TrainConfig, envs: Any) -> Teacher | None:
    """The configured teacher for these envs (None when off)."""
    if cfg.teacher.kind == "none":
        return None
    teacher = make_teacher(cfg.teacher.kind, envs)
    if cfg.teacher.clear_radius is not None:
        teacher = ClearOfPeople(teacher, cfg.teacher.clear_radius)
    if cfg.teacher.lost_after is not None:
        teacher = WhenLost(teacher, cfg.teacher.lost_after, goal_progress)
    return teacher


class _Worlds:
    """The vector env, its carried-over rollout state and its teacher, rebuilt on a new rho."""

    def __init__(self, cfg: TrainConfig, factory: EnvFactory, plan: RolloutPlan):
        self.cfg, self.factory = cfg, factory
        self.envs: Any = None
        self.rho: float | None = None
        self._act: StepFn | None = None
        self._act_agent: Agent | None = None
        self._build(plan)

    def _build(self, plan: RolloutPlan) -> None:
        if self.envs is not None:
            self.envs.close()
        self.rho = plan.rho
        self.envs = self.factory(self.cfg.ppo.num_envs, plan.rho, plan.seed)
        self.obs, _ = self.envs.reset(seed=plan.seed)
        self.state: RolloutState | None = None  # set on first use: it needs the agent
        self.teacher = build_teacher(self.cfg, self.envs)  # it caches the old worlds' paths

    def collect(
        self, agent: Agent, storage: RolloutStorage, plan: RolloutPlan, extension: Extension | None = None
    ) -> list[dict[str, Any]]:
        """One rollout with `extension`'s rollout hooks and, while the plan gives the teacher
        a weight, the teacher's labels."""
        if plan.rho != self.rho:  # every episode restarts in the new worlds (h reset)
            self._build(plan)
        if self.state is None:
            self.state = RolloutState.initial(self.obs, agent)
        a = self.cfg.agent
        hooks = Extensions([] if extension is None else [extension])
        if self.teacher is not None and plan.teacher_weight > 0:
            hooks = Extensions([hooks, TeacherLabels(self.teacher)])
        self.state, finished = collect_rollout(
            self.envs,
            agent,
            storage,
            self.state,
            extension=hooks,
            action_mask=plan.action_mask(a.num_actions, a.stop_action),
            act=self._acting(agent),
        )
        return finished

    def _acting(self, agent: Agent) -> StepFn:
        # Built once per agent (one compile per process); a rebuild on a new rho keeps it,
        # since the number of worlds stays.
        if self._act is None or self._act_agent is not agent:
            self._act = acting_fn(agent, self.cfg.ppo.num_envs, self.cfg.run.compile_acting)
            self._act_agent = agent
        return self._act

    def close(self) -> None:
        self.envs.close()


class Collector(Protocol):
    """Where the training loop's rollouts come from (inline, pipelined, Ray actors)."""

    obs_dims: dict[str, Any]
    obs_layout: dict[str, Any]
    rollout_seconds: float
    policy_lag: int  # updates between the weights that collected the last rollout and now

    def collect(
        self,
        agent: Agent,
        storage: RolloutStorage,
        plan: RolloutPlan,
        next_plan: RolloutPlan | None = None,
        extension: Extension | None = None,
    ) -> list[dict[str, Any]]: ...

    def start_next(self, agent: Agent) -> None:
        """Called once the learner has stored the rollout's entries (after GAE), before its
        update: a collector that collects ahead and holds back a memory run's next request
        sends it now, so that the buffer copy it carries holds those entries."""

    def stats(self) -> dict[str, float]: ...

    def close(self) -> None: ...


class InlineCollector:
    """Rollouts in the training process, with the agent being trained."""

    policy_lag = 0

    def __init__(self, cfg: TrainConfig, factory: EnvFactory, first: RolloutPlan):
        self.worlds = _Worlds(cfg, factory, first)
        self.obs_dims = obs_dims(self.worlds.envs)
        self.obs_layout = obs_layout(self.worlds.envs)
        self.rollout_seconds = 0.0  # of the last collect

    def collect(
        self,
        agent: Agent,
        storage: RolloutStorage,
        plan: RolloutPlan,
        next_plan: RolloutPlan | None = None,
        extension: Extension | None = None,
    ) -> list[dict[str, Any]]:
        t0 = time.perf_counter()
        finished = self.worlds.collect(agent, storage, plan, extension)
        self.rollout_seconds = time.perf_counter() - t0
        return finished

    def start_next(self, agent: Agent) -> None:
        """Nothing is collected ahead."""

    def stats(self) -> dict[str, float]:
        return {}

    def close(self) -> None:
        self.worlds.close()


# Storage fields a rollout writes; the worker sends them, the trainer takes them over.
_STORAGE_FIELDS = (
    "actions",
    "logprobs",
    "rewards",
    "terminated",
    "truncated",
    "dones",
    "successes",
    "goal_distances",
    "episode_starts",
    "episode_step",
    "values",
    "final_values",
    "hiddens_in",
    "hiddens",
    "extras",
    "next_value",
    "hidden_history",
    "action_history",
)


def storage_payload(storage: RolloutStorage) -> dict[str, Any]:
    out: dict[str, Any] = {k: getattr(storage, k) for k in _STORAGE_FIELDS}
    out["obs"], out["aux"] = dict(storage.obs), dict(storage.aux)
    return out


def load_storage_payload(storage: RolloutStorage, payload: dict[str, Any]) -> None:
    for k in _STORAGE_FIELDS:
        setattr(storage, k, payload[k])
    storage.obs, storage.aux = payload["obs"], payload["aux"]


def rollout_memory(extension: Extension | None, memory_run: bool, collector: str) -> TrainingMemory | None:
    """The learner's `TrainingMemory` among `extension`'s rollout parts, whose buffer a worker
    copies (None in a run without memory). `collector` (its config option) refuses any other
    rollout hook, which its worker could not build."""
    parts = [] if extension is None else Extensions([extension]).rollout_parts()
    memories = [p for p in parts if isinstance(p, TrainingMemory)]
    if others := [p for p in parts if not isinstance(p, TrainingMemory)]:
        raise ValueError(f"{collector} collects without the rollout hooks of {others}")
    if bool(memories) != memory_run or len(memories) > 1:
        raise ValueError(
            f"{collector}: the workers were built with memory.enabled={memory_run}, "
            f"but the extensions hold {len(memories)} training memories"
        )
    return memories[0] if memories else None


class CollectsAhead:
    """The requests of a collector that collects one rollout ahead (the pipelined worker, the
    Ray actors). Without memory, `collect` sends the next request as it hands a rollout back.
    In a memory run it holds the request until `start_next`, once the learner has stored the
    rollout's entries, so that the snapshot of the buffer the request carries holds them."""

    _memory: TrainingMemory | None = None  # the learner's, whose buffer the workers copy
    _held: RolloutPlan | None = None  # a memory run's next plan, for start_next

    def _send(self, agent: Agent, plan: RolloutPlan, held: bool = False) -> None:
        """Send the workers off on `plan` with the agent's weights (and the buffer's snapshot);
        `held`: sent by start_next, after collect handed the rollout back."""
        raise NotImplementedError

    def _open(self, agent: Agent, extension: Extension | None, memory_run: bool, collector: str) -> None:
        """At the start of `collect`: the learner's memory among `extension`'s parts, and a held
        request that start_next never sent goes now, with the weights of now."""
        self._memory = rollout_memory(extension, memory_run, collector)
        if self._held is not None:
            plan, self._held = self._held, None
            self._send(agent, plan)

    def _ahead(self, agent: Agent, next_plan: RolloutPlan | None) -> None:
        """At the end of `collect`: the request for `next_plan`, sent or held (a memory run)."""
        if next_plan is not None and self._memory is None:
            self._send(agent, next_plan)
        elif next_plan is not None:
            self._held = next_plan

    def start_next(self, agent: Agent) -> None:
        """Send a memory run's held request (Collector.start_next)."""
        if self._held is not None:
            plan, self._held = self._held, None
            self._send(agent, plan, held=True)


def _put(conn: Connection, obj: Any) -> None:
    # Plain pickle, by value: Connection.send would use torch's shared-memory reductions,
    # which need a multiprocessing parent to hand out file descriptors.
    conn.send_bytes(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def _get(conn: Connection) -> Any:
    return pickle.loads(conn.recv_bytes())


def _worker_main(
    recv: Connection, send: Connection, cfg: TrainConfig, factory: EnvFactory, first: RolloutPlan, torch_seed: int
) -> None:
    """The worker's loop: (weights, plan) in, (storage, episodes, seconds) out."""
    try:
        torch.set_num_threads(cfg.run.torch_threads)
        if isinstance(factory, SimulatorFactory):  # as the trainer does for its own worlds
            set_sim_threads(cfg.run.sim_threads)
        worlds = _Worlds(cfg, factory, first)
        dims, layout = obs_dims(worlds.envs), obs_layout(worlds.envs)
        agent = Agent(cfg.agent, **dims, memory=cfg.memory)  # its weights come with each request
        torch.manual_seed(torch_seed)  # the sampling noise of the worker's rollouts
        p = cfg.ppo
        storage = RolloutStorage(
            p.num_steps, p.num_envs, layout, cfg.agent.hidden_size, cfg.agent.extra_features, p.hidden_history
        )
        replica = BufferReplica(agent, cfg, storage) if cfg.memory.enabled else None
        _put(send, ("ready", dims, layout))
        while True:
            msg = _get(recv)
            if msg is None:
                break
            weights, plan, snapshot = msg
            agent.load_state_dict(weights)
            t0 = time.perf_counter()
            if replica is not None:
                replica.load(snapshot)
            finished = worlds.collect(agent, storage, plan, None if replica is None else replica.memory)
            seconds = time.perf_counter() - t0
            _put(send, ("rollout", storage_payload(storage), finished, seconds))
        worlds.close()
        if replica is not None:
            replica.close()
    except Exception:  # noqa: BLE001 - everything goes back to the trainer, which raises it
        try:
            _put(send, ("error", traceback.format_exc()))
        except OSError:  # the trainer is gone
            pass
    finally:
        send.close()
        recv.close()


class PipelinedCollector(CollectsAhead):
    """Rollouts from a worker process, collected one update ahead (module docstring).

    `collect(agent, storage, plan, next_plan)` hands back the rollout of `plan`, collected with
    the weights the agent had one call earlier (on the first call, its current weights), and
    sends the worker off on `next_plan` with the agent's current weights. `next_plan` None: the
    last rollout of the run, nothing more is collected. In a memory run the request for
    `next_plan` waits for `start_next` (the learner's stores) and carries a snapshot of the
    learner's buffer (memory/replica.py).
    """

    start_timeout = 300.0  # s for the worker to import torch and the simulator and build worlds

    def __init__(self, cfg: TrainConfig, factory: EnvFactory, first: RolloutPlan, torch_seed: int):
        try:
            pickle.dumps(factory)
        except Exception as exc:
            raise TypeError(
                f"run.pipeline needs an env factory that pickles (a module-level "
                f"class or function, not a lambda); {factory!r}: {exc}"
            ) from exc
        # A fresh interpreter (`python -m scorecard.trainer.collector`), not multiprocessing's
        # spawn: that re-imports the caller's __main__, which breaks scripts without a
        # `__main__` guard; and no fork of a process that holds torch and numba threads.
        child_reads, parent_writes = os.pipe()
        parent_reads, child_writes = os.pipe()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "scorecard.trainer.collector", str(child_reads), str(child_writes)],
            pass_fds=(child_reads, child_writes),
        )
        os.close(child_reads)
        os.close(child_writes)
        self._recv_conn = Connection(parent_reads, writable=False)
        self._send_conn = Connection(parent_writes, readable=False)
        _put(self._send_conn, (cfg.model_dump(mode="json"), factory, first, torch_seed))
        self._memory_run = cfg.memory.enabled
        self._pending: RolloutPlan | None = None
        self._sent_before = False  # a rollout was already handed back: the next one lags
        self.rollout_seconds = 0.0  # the worker's own time for the rollout last handed back
        self.wait_seconds = 0.0  # how long the trainer waited for it
        self.policy_lag = 0  # 1 from the second rollout on
        try:
            _, self.obs_dims, self.obs_layout = self._receive("ready", self.start_timeout)
        except BaseException:
            self._proc.kill()
            self._proc.wait(5.0)
            self.close()
            raise

    def _receive(self, kind: str, timeout: float | None = None) -> tuple:
        if timeout is not None and not self._recv_conn.poll(timeout):
            raise TimeoutError(f"rollout worker sent nothing in {timeout:.0f} s")
        try:
            msg = _get(self._recv_conn)
        except EOFError as exc:
            raise RuntimeError(f"rollout worker exited (code {self._proc.poll()})") from exc
        if msg[0] == "error":
            raise RuntimeError(f"rollout worker failed:\n{msg[1]}")
        if msg[0] != kind:
            raise RuntimeError(f"rollout worker sent {msg[0]!r}, expected {kind!r}")
        return msg

    def _send(self, agent: Agent, plan: RolloutPlan, held: bool = False) -> None:
        snapshot = None if self._memory is None else snapshot_of(self._memory)
        _put(self._send_conn, (agent.state_dict(), plan, snapshot))  # pickled by value
        self._pending = plan

    def collect(
        self,
        agent: Agent,
        storage: RolloutStorage,
        plan: RolloutPlan,
        next_plan: RolloutPlan | None = None,
        extension: Extension | None = None,
    ) -> list[dict[str, Any]]:
        """`extension`'s rollout hooks are not run here: the worker builds the teacher's labels
        and the memory's queries itself (`TrainingMemory`, over a copy of its buffer), and
        refuses any other rollout hook."""
        self._open(agent, extension, self._memory_run, "run.pipeline")
        if self._pending is None:
            self._send(agent, plan)
        if self._pending != plan:
            raise RuntimeError(f"the worker is collecting {self._pending}, asked for {plan}")
        t0 = time.perf_counter()
        _, payload, finished, self.rollout_seconds = self._receive("rollout")
        self.wait_seconds = time.perf_counter() - t0
        self.policy_lag = int(self._sent_before)
        self._pending, self._sent_before = None, True
        load_storage_payload(storage, payload)
        self._ahead(agent, next_plan)
        return finished

    def stats(self) -> dict[str, float]:
        return {"perf/wait_s": self.wait_seconds}

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                if self._pending is not None:  # let it finish the rollout nobody will read
                    if self._recv_conn.poll(60.0):
                        _get(self._recv_conn)
                _put(self._send_conn, None)
                self._proc.wait(30.0)
            except (OSError, EOFError, subprocess.TimeoutExpired):
                self._proc.kill()
                self._proc.wait(5.0)
        self._send_conn.close()
        self._recv_conn.close()


def _worker_entry(read_fd: int, write_fd: int) -> None:
    # Ctrl-C reaches the whole process group: the trainer handles it and shuts the worker down
    # through the pipe (PipelinedCollector.close), so the worker does not die mid-message.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    recv = Connection(read_fd, writable=False)
    send = Connection(write_fd, readable=False)
    try:
        cfg_data, factory, first, torch_seed = _get(recv)
    except EOFError:
        return
    _worker_main(recv, send, TrainConfig.model_validate(cfg_data), factory, first, torch_seed)


if __name__ == "__main__":
    # Run the package's copy of this module, so that what crosses the pipe pickles by its
    # package name on both sides.
    from scorecard.trainer.collector import _worker_entry as entry

    entry(int(sys.argv[1]), int(sys.argv[2]))
