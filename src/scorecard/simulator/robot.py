"""Differential-drive robot: the 29-action table and the identified second-order velocity model."""

from __future__ import annotations

import numpy as np

from . import kernels

LINEAR = np.array([0.0, 0.332, 0.664, 0.996])
ANGULAR = np.array([0.0, 0.971, -0.971, 1.943, -1.943, 2.914, -2.914])
NUM_ACTIONS = 29
STOP = 0  # (0, 0): "I am at the goal", ends the episode
WAIT = 28  # duplicate (0, 0): "let people pass"

# (29, 2) table of (v, w) commands; index = 7 * i_v + i_w, plus the WAIT duplicate at 28.
ACTIONS = np.concatenate([np.stack(np.meshgrid(LINEAR, ANGULAR, indexing="ij"), -1).reshape(-1, 2), [[0.0, 0.0]]])

# Janny et al. (2025) identified model, per channel [v, w]: accelerating / braking constants.
ZETA = 0.7
T_ACC = np.array([0.26, 0.28])
T_BRK = np.array([0.24, 0.27])
SAT_ACC = np.array([2.058, 5.082])
SAT_BRK = np.array([1.845, 3.37])


def action_to_command(actions: np.ndarray) -> np.ndarray:
    """(N,) action indices -> (N, 2) [v, w] commands."""
    return ACTIONS[np.asarray(actions, dtype=np.int64)]


def second_order_step(
    cmd: np.ndarray, vel: np.ndarray, acc: np.ndarray, dt: float, v_max: float, w_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """One model step for (N, 2) [v, w] channels; returns new (vel, acc).

    err = cmd - vel; accelerating = err*vel >= 0; jerk = err/T^2 - (2 zeta / T) acc;
    acc = clip(acc + dt jerk, -sat, sat); vel = clip(vel + dt acc).
    """
    err = cmd - vel
    accelerating = err * vel >= 0.0
    T = np.where(accelerating, T_ACC, T_BRK)
    sat = np.where(accelerating, SAT_ACC, SAT_BRK)
    jerk = err / (T * T) - (2.0 * ZETA / T) * acc
    acc = np.clip(acc + dt * jerk, -sat, sat)
    vel = vel + dt * acc
    vel[:, 0] = np.clip(vel[:, 0], 0.0, v_max)
    vel[:, 1] = np.clip(vel[:, 1], -w_max, w_max)
    return vel, acc


def velocity_profile(
    cmd: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    substeps: int,
    dt: float,
    v_max: float,
    w_max: float,
    instant: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocities for every model step of one decision: (substeps, N, 2), plus final (vel, acc).

    The drive's velocity state does not depend on contacts (a blocked robot keeps commanding its
    wheels), so the whole decision's profile is computed before the physics loop.
    """
    out = np.empty((substeps,) + vel.shape)
    if instant:
        out[:] = cmd
        return out, cmd.copy(), np.zeros_like(acc)
    if kernels.HAVE_NUMBA:
        vel, acc = np.array(vel, np.float64), np.array(acc, np.float64)
        kernels.drive_profile_kernel(
            np.asarray(cmd, np.float64), vel, acc, substeps, dt, v_max, w_max, ZETA, T_ACC, T_BRK, SAT_ACC, SAT_BRK, out
        )
        return out, vel, acc
    for k in range(substeps):
        vel, acc = second_order_step(cmd, vel, acc, dt, v_max, w_max)
        out[k] = vel
    return out, vel, acc


def heading_profile(theta: np.ndarray, prof: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Integrate a velocity profile (S, N, 2) from headings theta (N,): headings after each model
    step (S, N), and the planar velocity (S, N, 2) at each step's midpoint heading."""
    th = theta[None] + dt * np.cumsum(prof[..., 1], 0)
    th_mid = th - 0.5 * dt * prof[..., 1]
    return th, prof[..., 0:1] * np.stack([np.cos(th_mid), np.sin(th_mid)], -1)
