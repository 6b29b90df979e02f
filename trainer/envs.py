"""The one place the trainer touches the simulator: build vector envs for a given crowd density.

An `EnvFactory` is any callable (num_envs, rho_max, seed) -> gymnasium VectorEnv with autoreset
mode SAME_STEP; tests pass a fake one, training uses `SimulatorFactory`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

EnvFactory = Callable[[int, float | None, int], Any]


def sim_config(overrides: dict[str, Any], rho_max: float | None = None) -> Any:
    """The simulator's SimConfig from config-file overrides, with the curriculum's rho_max."""
    from scorecard.simulator import SimConfig  # imported lazily: the trainer's tests do not need it

    cfg = SimConfig.model_validate(overrides)
    if rho_max is not None:
        cfg = cfg.with_overrides(crowd={"rho_max": float(rho_max)})
    return cfg


class SimulatorFactory:
    """Vector envs of the project's simulator (one process, batched worlds)."""

    def __init__(self, overrides: dict[str, Any]):
        self.overrides = overrides

    def __call__(self, num_envs: int, rho_max: float | None, seed: int) -> Any:
        from scorecard.simulator import make_vector_env

        return make_vector_env(num_envs, sim_config(self.overrides, rho_max), seed=seed)


def set_sim_threads(threads: int) -> None:
    """Bound the simulator's numba thread pool (no-op without numba)."""
    from scorecard.simulator import kernels

    kernels.set_threads(threads)


def obs_dims(envs: Any) -> dict[str, Any]:
    """Agent sizes that depend on the observation space (beams, human trace length, and whether
    the simulator hands out its privileged route hint)."""
    space = envs.single_observation_space
    dims: dict[str, Any] = {"num_beams": int(space["scan"].shape[-1]),
                            "trace_len": int(space["humans"].shape[-2])}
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
        raise TypeError(f"goal progress needs the simulator's vector env (it reads env.world); "
                        f"got {type(envs).__name__}")
    return envs.world.geo_prev.copy(), envs.world.steps.copy()


def make_teacher(kind: str, envs: Any) -> Teacher:
    """The simulator's privileged scripted policy as a teacher; it reads the batched world, so
    the envs must be the simulator's own vector env."""
    from scorecard.simulator.baselines import BASELINES

    if kind not in BASELINES:
        raise ValueError(f"unknown teacher {kind!r}; expected one of {sorted(BASELINES)}")
    if not hasattr(envs, "world"):
        raise TypeError(f"teacher {kind!r} needs the simulator's vector env (it reads env.world); "
                        f"got {type(envs).__name__}")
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
    return {"decision_dt": cfg.decision_dt, "commands": ACTIONS.copy(), "lidar_angle_min": float(angles[0]),
            "lidar_fov": float((angles[1] - angles[0]) * cfg.lidar_beams), "lidar_range": cfg.lidar_max_range,
            "robot_radius": cfg.robot_radius, "person_radius": float(sum(cfg.person_radius) / 2)}
