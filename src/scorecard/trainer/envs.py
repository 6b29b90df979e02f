"""The one place the trainer touches the simulator (tests/test_layout.py keeps it so): vector
envs for a given crowd density, the sensor layout, the privileged teachers, and the simulator's
episode sets, metrics and renderer re-exported for the rest of the trainer.

An `EnvFactory` is any callable (num_envs, rho_max, seed) -> gymnasium VectorEnv with autoreset
mode SAME_STEP; tests pass a fake one, training uses `SimulatorFactory`.

The simulator is imported on first use (pymunk, gymnasium, scipy): the trainer's tests on fake
envs, and the processes that never build a world, do without it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from .config import EnvConfig, TrainConfig

if TYPE_CHECKING:
    from scorecard.simulator.baselines import GeodesicFollower
    from scorecard.simulator.episodes import (
        SITE_ROBOTS,
        SITE_ROUNDS,
        SITE_SETS,
        by_map_rounds,
        deployments,
        episode_map,
        get_episode_set,
    )
    from scorecard.simulator.metrics import (
        EpisodeRecord,
        aggregate,
        format_columns,
        format_evaluation,
        outcomes,
        records_by_episode,
        records_from_dicts,
    )
    from scorecard.simulator.render import render_world, write_animation
    from scorecard.simulator.vector_env import make_vector_env, run_episodes

__all__ = [
    # built here
    "EnvFactory",
    "SimulatorFactory",
    "Teacher",
    "goal_progress",
    "make_teacher",
    "obs_dims",
    "obs_layout",
    "sensor_layout",
    "set_sim_threads",
    "sim_config",
    "training_factory",
    "training_sim_overrides",
    # the simulator's own, re-exported
    "EpisodeRecord",
    "GeodesicFollower",
    "aggregate",
    "by_map_rounds",
    "format_columns",
    "format_evaluation",
    "get_episode_set",
    "deployments",
    "episode_map",
    "SITE_ROBOTS",
    "SITE_ROUNDS",
    "SITE_SETS",
    "format_paired",
    "make_vector_env",
    "outcomes",
    "paired_difference",
    "records_by_episode",
    "records_from_dicts",
    "render_world",
    "run_episodes",
    "t_interval",
    "wilson",
    "write_animation",
    "STOP",
]

# Re-exported name -> the simulator module that defines it (imported on first access).
_FROM_SIMULATOR = {
    "GeodesicFollower": "baselines",
    "get_episode_set": "episodes",
    "by_map_rounds": "episodes",
    "deployments": "episodes",
    "episode_map": "episodes",
    "SITE_ROBOTS": "episodes",
    "SITE_ROUNDS": "episodes",
    "SITE_SETS": "episodes",
    "EpisodeRecord": "metrics",
    "aggregate": "metrics",
    "format_columns": "metrics",
    "format_evaluation": "metrics",
    "outcomes": "metrics",
    "records_by_episode": "metrics",
    "records_from_dicts": "metrics",
    "format_paired": "metrics",
    "paired_difference": "metrics",
    "t_interval": "metrics",
    "wilson": "metrics",
    "STOP": "robot",
    "render_world": "render",
    "write_animation": "render",
    "make_vector_env": "vector_env",
    "run_episodes": "vector_env",
}


def __getattr__(name: str) -> Any:
    module = _FROM_SIMULATOR.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"scorecard.simulator.{module}"), name)
    globals()[name] = value  # later lookups skip this hook
    return value


EnvFactory = Callable[[int, float | None, int], Any]


def training_sim_overrides(env: EnvConfig) -> dict[str, Any]:
    """The simulator overrides of the worlds a run trains in: `env.sim` plus the training-only
    reward terms of the trainer's config (env.failed_stop_penalty, env.failed_stop_penalty_per_m),
    which the simulator's reward applies. Evaluation builds its worlds from `env.sim` alone, so
    it plays the paper's reward. Terms at 0 are left out (the simulator's default)."""
    terms = {"failed_stop_penalty": env.failed_stop_penalty, "failed_stop_penalty_per_m": env.failed_stop_penalty_per_m}
    return {**env.sim, **{name: float(value) for name, value in terms.items() if value}}


def training_factory(cfg: TrainConfig) -> SimulatorFactory:
    """The factory of the worlds a run trains in: its simulator overrides with the training-only
    terms, the prefetch helper (run.sim_prefetch) and the step pacing (env.step_period_s)."""
    return SimulatorFactory(training_sim_overrides(cfg.env), cfg.run.sim_prefetch, cfg.env.step_period_s)


def sim_config(overrides: dict[str, Any], rho_max: float | None = None) -> Any:
    """The simulator's SimConfig from config-file overrides, with the curriculum's rho_max."""
    from scorecard.simulator import SimConfig  # imported lazily: the trainer's tests do not need it

    cfg = SimConfig.model_validate(overrides)
    if rho_max is not None:
        cfg = cfg.with_overrides(crowd={"rho_max": float(rho_max)})
    return cfg


class SimulatorFactory:
    """Vector envs of the project's simulator (one process, batched worlds); `prefetch`: each
    world's next episode is prepared in a helper process (the simulator's prefetch option)."""

    def __init__(self, overrides: dict[str, Any], prefetch: bool = False, step_period: float = 0.0):
        self.overrides = overrides
        self.prefetch = prefetch
        self.step_period = step_period  # env.step_period_s: a floor on each step's wall time

    def __call__(self, num_envs: int, rho_max: float | None, seed: int) -> Any:
        from scorecard.simulator import make_vector_env

        return make_vector_env(
            num_envs,
            sim_config(self.overrides, rho_max),
            seed=seed,
            prefetch=self.prefetch,
            step_period=self.step_period,
        )


def set_sim_threads(threads: int) -> None:
    """Bound the simulator's numba thread pool (no-op without numba)."""
    from scorecard.simulator import kernels

    kernels.set_threads(threads)


def obs_dims(envs: Any) -> dict[str, Any]:
    """Agent sizes that depend on the observation space (beams, human trace length, and whether
    the simulator hands out its privileged route hint)."""
    space = envs.single_observation_space
    dims: dict[str, Any] = {"num_beams": int(space["scan"].shape[-1]), "trace_len": int(space["humans"].shape[-2])}
    if "route" in space.spaces:  # absent: checkpoints of before the hint load unchanged
        dims["route_hint"] = True
    return dims


def obs_layout(envs: Any) -> dict[str, tuple[tuple[int, ...], Any]]:
    """(shape, torch dtype) per observation key, for preallocating rollout storage."""
    import numpy as np
    import torch

    out = {}
    for key, sp in envs.single_observation_space.spaces.items():
        if sp.shape == () or np.issubdtype(sp.dtype, np.integer):
            out[key] = (tuple(sp.shape), torch.long)
        else:
            out[key] = (tuple(sp.shape), torch.float32)
    return out


# (observations as numpy arrays, the vector env) -> the teacher's action per world
Teacher = Callable[[dict[str, Any], Any], Any]


def goal_progress(envs: Any) -> tuple[Any, Any]:
    """Privileged, per world: the geodesic distance to the goal in the current state and the
    decisions taken so far in the episode (0 right after a reset). For teachers only."""
    if not hasattr(envs, "world"):
        raise TypeError(
            f"goal progress needs the simulator's vector env (it reads env.world); got {type(envs).__name__}"
        )
    return envs.world.geo_prev.copy(), envs.world.steps.copy()


def make_teacher(kind: str, envs: Any) -> Teacher:
    """The simulator's privileged scripted policy as a teacher; it reads the batched world, so
    the envs must be the simulator's own vector env."""
    from scorecard.simulator.baselines import BASELINES

    if kind not in BASELINES:
        raise ValueError(f"unknown teacher {kind!r}; expected one of {sorted(BASELINES)}")
    if not hasattr(envs, "world"):
        raise TypeError(
            f"teacher {kind!r} needs the simulator's vector env (it reads env.world); got {type(envs).__name__}"
        )
    return BASELINES[kind]()


def sensor_layout(overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """What turns the simulator's observations into a scene in metres and seconds: the decision
    period, the (v, omega) every action commands, the LiDAR's first beam angle, the angle its
    beams span evenly, its range, and the radii of the robot and of a person (memory scene
    snapshots)."""
    from scorecard.simulator.lidar import beam_angles
    from scorecard.simulator.robot import ACTIONS

    cfg = sim_config(overrides or {})
    angles = beam_angles(cfg.lidar_beams)
    return {
        "decision_dt": cfg.decision_dt,
        "commands": ACTIONS.copy(),
        "lidar_angle_min": float(angles[0]),
        "lidar_fov": float((angles[1] - angles[0]) * cfg.lidar_beams),
        "lidar_range": cfg.lidar_max_range,
        "robot_radius": cfg.robot_radius,
        "person_radius": float(sum(cfg.person_radius) / 2),
    }
