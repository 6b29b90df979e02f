"""The training loop, top to bottom: envs -> agent -> [rollout -> GAE -> PPO update -> log]*.

What the memory and the teacher add to it comes through one extension point
(src/scorecard/trainer/extension.py): `open_extensions` builds what the config turns on, and the
loop calls its hooks at every stage; a run with neither has the empty `Extensions()`.

Everything a run writes goes to `run.run_dir`, a run folder (src/scorecard/trainer/rundir.py):
config.yaml + meta.json (resolved config, git revision, seed, command), scalars.csv, last.pt
(resume), model.pt (weights only, final), and whatever the extensions ship beside them (a memory
run's buffers).
"""

from __future__ import annotations

import random
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from scorecard.client import MemoryClient

from .agent import Agent
from .checkpoint import load_checkpoint, save_checkpoint, write_run_metadata
from .collector import Collector, InlineCollector, PipelinedCollector, RolloutPlan, plan_at
from .config import TrainConfig
from .curriculum import Curriculum
from .envs import EnvFactory, SimulatorFactory, set_sim_threads, training_factory, training_sim_overrides
from .extension import Extension, Extensions
from .memory.runtime import (
    TrainingMemory,
    training_memory,
    training_memory_buffer,
)
from .ppo import ppo_update
from .progress import TrainProgress
from .rollout import RolloutStorage
from .rundir import RunDir
from .scalars import ScalarLogger
from .teacher import Distillation


@dataclass
class TrainResult:
    run_dir: Path
    global_step: int
    episodes: list[dict[str, float]]  # every finished training episode, in order
    wall_time: float


def load_pretrained(agent: Agent, state: dict[str, torch.Tensor], column_gain: float = 0.0) -> None:
    """Load weights for fine-tuning. A GRU input grown by extra (memory) features keeps the
    pretrained columns; the new ones start at `column_gain` times the fresh agent's orthogonal
    init (0: at zero, so the agent starts out unchanged)."""
    own = agent.state_dict()
    for name, value in state.items():
        if name not in own:
            continue
        if own[name].shape == value.shape:
            own[name] = value
        elif name == "gru.weight_ih_l0" and own[name].shape[1] > value.shape[1]:
            grown = own[name] * column_gain  # a new tensor
            grown[:, : value.shape[1]] = value
            own[name] = grown
        else:
            raise ValueError(f"cannot load {name}: {tuple(value.shape)} vs {tuple(own[name].shape)}")
    agent.load_state_dict(own)


def check_factory_rewards(factory: EnvFactory, cfg: TrainConfig) -> None:
    """The failed-STOP penalty is a reward term of the simulator's, set in the worlds the
    trainer builds: a factory given from outside must carry it itself, or the run would train
    without it unknowingly."""
    wanted = training_sim_overrides(cfg.env)
    terms = {k: v for k, v in wanted.items() if k not in cfg.env.sim}
    if not terms:
        return
    has = factory.overrides if isinstance(factory, SimulatorFactory) else {}
    if any(has.get(k) != v for k, v in terms.items()):
        raise ValueError(
            f"env.failed_stop_penalty* {terms} are the simulator's reward terms: build the "
            "factory as SimulatorFactory(training_sim_overrides(cfg.env)), or pass none"
        )


def param_groups(agent: Agent, cfg: TrainConfig) -> list[dict]:
    """One Adam group for the agent, one for the memory heads (their own learning rate);
    `initial_lr` is what the linear annealing scales."""
    lr = cfg.ppo.learning_rate
    memory = [p for n, p in agent.named_parameters() if n.startswith("memory.")]
    rest = [p for n, p in agent.named_parameters() if not n.startswith("memory.")]
    groups = [{"params": rest, "lr": lr, "initial_lr": lr}]
    if memory:
        mlr = cfg.memory.learning_rate or lr
        group = {"params": memory, "lr": mlr, "initial_lr": mlr}
        if cfg.memory.adam_eps is not None:
            group["eps"] = cfg.memory.adam_eps
        groups.append(group)
    return groups


def open_training_memory(agent: Agent, cfg: TrainConfig, run_dir: Path, resume: bool) -> TrainingMemory:
    """The run's buffer through the client SDK (`training_memory_buffer`). A resumed run gets
    its last exported buffer back."""
    client = MemoryClient(cfg.memory.address)
    name = training_memory_buffer(cfg)
    saved = RunDir(run_dir).resume_buffer
    if resume and saved.exists():
        client.import_buffer(saved, name=name, replace=True)
    elif name in {b.name for b in client.list_buffers()}:
        client.delete_buffer(name)  # a fresh run starts from an empty buffer
    return training_memory(agent, cfg, client)


def open_extensions(agent: Agent, cfg: TrainConfig, run_dir: Path, resume: bool) -> Extensions:
    """What the config adds to rollout and update, in this order: the memory
    (`memory.enabled`), then the teacher's loss (`teacher.kind`; its labels are the
    collectors', built with the worlds)."""
    parts: list[Extension] = []
    if cfg.memory.enabled:
        parts.append(open_training_memory(agent, cfg, run_dir, resume))
    if cfg.teacher.kind != "none":
        parts.append(Distillation(cfg.teacher))
    return Extensions(parts)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def _window_stats(window: deque) -> dict[str, float]:
    """Means over the recent episodes of every numeric, finite metric."""
    values: dict[str, list[float]] = {}
    for ep in window:
        for k, v in ep.items():
            if isinstance(v, (int, float)) and np.isfinite(v):
                values.setdefault(k, []).append(float(v))
    return {f"train/{k}": float(np.mean(v)) for k, v in values.items()}


def train(
    cfg: TrainConfig,
    env_factory: EnvFactory | None = None,
    resume: bool = False,
    show_progress: bool = True,
    extensions: Sequence[Extension] = (),
) -> TrainResult:
    """Train as `cfg` says. `extensions`: plug-ins beyond those the config turns on
    (`open_extensions`), called after them (src/scorecard/trainer/extension.py)."""
    torch.set_num_threads(cfg.run.torch_threads)
    seed_everything(cfg.run.seed)
    run = RunDir(cfg.run.run_dir)
    run_dir = run.path
    if env_factory is None:
        set_sim_threads(cfg.run.sim_threads)
        env_factory = training_factory(cfg)
    else:
        check_factory_rewards(env_factory, cfg)
    curriculum = Curriculum(cfg.env.curriculum)
    p = cfg.ppo

    # --- resume or start ---------------------------------------------------------------------
    global_step, ckpt = 0, None
    if resume and run.last.exists():
        ckpt = load_checkpoint(run.last)
        global_step = int(ckpt["global_step"])
    write_run_metadata(run_dir, cfg, {"resumed_from_step": global_step} if ckpt else None)

    plan = plan_at(cfg, curriculum, global_step)
    collector = make_collector(cfg, env_factory, plan, torch_seed=cfg.run.seed + global_step + 1)
    dims = collector.obs_dims
    agent = Agent(cfg.agent, **dims, memory=cfg.memory)
    optimizer = torch.optim.Adam(param_groups(agent, cfg), lr=p.learning_rate, eps=1e-5)
    if ckpt is not None:
        # Weights, optimizer moments and torch RNG come back; the worlds restart with a seed
        # derived from the step, so a resumed run is equivalent, not bit-identical.
        agent.load_state_dict(ckpt["agent"])
        optimizer.load_state_dict(ckpt["optimizer"])
        if "rng" in ckpt:
            torch.set_rng_state(ckpt["rng"])
    elif cfg.run.init_from:
        load_pretrained(agent, load_checkpoint(cfg.run.init_from)["agent"], cfg.memory.column_gain)

    storage = RolloutStorage(
        p.num_steps, p.num_envs, collector.obs_layout, cfg.agent.hidden_size, cfg.agent.extra_features, p.hidden_history
    )
    extension = Extensions([open_extensions(agent, cfg, run_dir, resume=ckpt is not None), *extensions])
    extension.attach(storage)
    logger = ScalarLogger(run_dir, append=ckpt is not None)
    window: deque = deque(maxlen=100)
    episodes: list[dict[str, float]] = []
    next_ckpt = (global_step // cfg.run.checkpoint_every + 1) * cfg.run.checkpoint_every
    start_time = time.time()
    ckpt_extra = {"obs_dims": dims}

    progress = TrainProgress(p.total_steps, global_step, enabled=show_progress)
    loop = _Loop(cfg, curriculum, collector, agent, optimizer, storage, extension, logger, progress, window, episodes)
    try:
        with progress:
            while global_step < p.total_steps:
                global_step = _iteration(loop, global_step)
                if global_step >= next_ckpt or global_step >= p.total_steps:
                    save_checkpoint(run.last, agent, cfg, global_step, optimizer, ckpt_extra)
                    extension.save(run_dir)
                    next_ckpt += cfg.run.checkpoint_every
    finally:
        collector.close()

    save_checkpoint(run.model, agent, cfg, global_step, extra=ckpt_extra)
    extension.finish(run_dir)  # a memory run: buffer.scorecard, keyed with the final f_c
    logger.close()
    return TrainResult(run_dir, global_step, episodes, time.time() - start_time)


def make_collector(cfg: TrainConfig, factory: EnvFactory, plan: RolloutPlan, torch_seed: int) -> Collector:
    """The collector `run.collector` names (src/scorecard/trainer/collector.py,
    src/scorecard/trainer/ray_collector.py)."""
    kind = cfg.run.collector_kind
    if kind == "pipeline":
        return PipelinedCollector(cfg, factory, plan, torch_seed=torch_seed)
    if kind == "ray":
        from .ray_collector import RayCollector

        return RayCollector(cfg, factory, plan, torch_seed=torch_seed)
    return InlineCollector(cfg, factory, plan)


@dataclass
class _Loop:
    """What every iteration of the training loop reads or appends to."""

    cfg: TrainConfig
    curriculum: Curriculum
    collector: Collector
    agent: Agent
    optimizer: torch.optim.Optimizer
    storage: RolloutStorage
    extension: Extension
    logger: ScalarLogger
    progress: TrainProgress
    window: deque
    episodes: list[dict[str, float]]


def _iteration(loop: _Loop, global_step: int) -> int:
    """One rollout and one PPO update on it; returns the new global step.

    The data path, with what the extensions add (the memory's part in brackets): rollout
    [query f_c(h_{t-1}) -> top-K entries -> m_hat_t -> GRU input] -> GAE -> [top p% by |A| ->
    store] -> PPO update [m_hat recomputed over the same entries, with gradients; L_orth] -> log."""
    cfg, curriculum, collector, agent, optimizer, storage, extension = (
        loop.cfg,
        loop.curriculum,
        loop.collector,
        loop.agent,
        loop.optimizer,
        loop.storage,
        loop.extension,
    )
    p = cfg.ppo
    steps_per_rollout = p.num_steps * p.num_envs
    if p.anneal_lr:
        frac = 1.0 - global_step / p.total_steps
        for group in optimizer.param_groups:
            group["lr"] = frac * group["initial_lr"]
    plan = plan_at(cfg, curriculum, global_step)
    after = global_step + steps_per_rollout
    next_plan = plan_at(cfg, curriculum, after) if after < p.total_steps else None
    mask = plan.action_mask(cfg.agent.num_actions, cfg.agent.stop_action)

    t0 = time.perf_counter()
    finished = collector.collect(agent, storage, plan, next_plan, extension=extension)
    extension.after_rollout(storage, global_step, mask)  # before the update: the acting policy
    t1 = time.perf_counter()
    storage.set_advantages(p.gamma, p.gae_lambda)
    extension.after_gae(storage)  # the memory: select the top p% by |A| and store them
    collector.start_next(agent)  # a memory run's worker: off on the next rollout, with them
    extension.before_update(storage, mask)  # overlaps that rollout
    stats = ppo_update(agent, optimizer, storage, p, extension=extension, action_mask=mask)
    extension_scalars = extension.scalars(storage)
    extension.after_update(storage)
    t2 = time.perf_counter()
    global_step += steps_per_rollout

    loop.window.extend(finished)
    loop.episodes.extend(finished)
    # The memory's gradient norms come back from the update already named memory/...
    scalars = {k if k.startswith("memory/") else f"loss/{k}": v for k, v in stats.items()}
    scalars.update(_window_stats(loop.window))
    scalars.update(extension_scalars)  # memory/..., teacher/...
    scalars.update(
        {
            # In a pipelined run the rollout is the worker's own time; it overlaps the update, and
            # perf/sps (wall time of the whole iteration) is what the run achieves.
            "perf/sps_rollout": steps_per_rollout / max(collector.rollout_seconds, 1e-9),
            "perf/sps_update": steps_per_rollout / (t2 - t1),
            "perf/sps": steps_per_rollout / (t2 - t0),
            "perf/policy_lag": float(collector.policy_lag),  # updates behind the weights updated
            "curriculum/rho_max": -1.0 if plan.rho is None else plan.rho,
            "curriculum/allow_stop": float(mask is None),
            "charts/learning_rate": optimizer.param_groups[0]["lr"],
            "charts/episodes": len(loop.episodes),
        }
    )
    scalars.update(collector.stats())
    loop.logger.log(global_step, scalars)
    loop.progress.update(global_step, scalars)
    return global_step
