"""On-policy distillation from a scripted teacher: the cross-entropy term added to the PPO loss.

The rollout records the teacher's action in every state the agent visited
(`storage.aux["teacher_action"]`); this term pulls the policy towards it with a weight that the
training loop anneals (`TeacherConfig.weight_at`). See `TeacherConfig` for the recipe.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from .agent import AgentOutput
from .ppo import AuxLoss, Minibatch
from .rollout import TEACHER_ACTION, RolloutStorage, masked_logits

NO_LABEL = -1  # a step the teacher does not label


class ClearOfPeople:
    """Labels only the states with nobody within `radius` metres of the robot (latest positions
    in the observation, surface gaps ignored): the teacher, which ignores people, shows the way
    in free space, and the reward alone decides what to do near people."""

    def __init__(self, teacher: Callable[[dict[str, np.ndarray], Any], Any], radius: float) -> None:
        self.teacher, self.radius = teacher, radius

    def __call__(self, obs: dict[str, np.ndarray], envs: Any) -> np.ndarray:
        actions = np.asarray(self.teacher(obs, envs), np.int64)
        latest = obs["humans"][:, :, -1]  # (B, M, 2), robot frame
        near = (np.hypot(latest[..., 0], latest[..., 1]) < self.radius) & (obs["humans_mask"] > 0)
        return np.where(near.any(1), NO_LABEL, actions)


class WhenLost:
    """Labels only the states in which the robot is lost: it has not come `margin` metres closer
    to the goal (geodesic) than its best of the episode for `patience` decisions. The teacher then
    shows the way back, and everywhere else the agent learns from the reward alone.

    `progress(envs)` gives (geodesic distance, decisions so far) per world; a world whose
    decision count did not grow has started a new episode."""

    def __init__(self, teacher: Callable[[dict[str, np.ndarray], Any], Any], patience: int,
                 progress: Callable[[Any], tuple[np.ndarray, np.ndarray]], margin: float = 0.1) -> None:
        self.teacher, self.patience, self.progress, self.margin = teacher, patience, progress, margin
        self.best: np.ndarray | None = None  # closest geodesic distance so far, per world
        self.best_at = np.zeros(0, np.int64)  # the decision at which it was reached
        self.last_step = np.zeros(0, np.int64)

    def lost(self, envs: Any) -> np.ndarray:
        """Update the per-world bests with the current state; True where the robot is lost."""
        geo, steps = self.progress(envs)
        geo, steps = np.asarray(geo, np.float64), np.asarray(steps, np.int64)
        if self.best is None or self.best.shape != geo.shape:
            self.best, self.best_at, self.last_step = geo.copy(), steps.copy(), steps.copy()
        fresh = steps <= self.last_step  # a new episode (or the first call)
        better = geo < self.best - self.margin
        reset = fresh | better
        self.best = np.where(reset, geo, self.best)
        self.best_at = np.where(reset, steps, self.best_at)
        self.last_step = steps
        return (steps - self.best_at) >= self.patience

    def __call__(self, obs: dict[str, np.ndarray], envs: Any) -> np.ndarray:
        lost = self.lost(envs)
        if not lost.any():  # most states: skip the teacher, which can be dear (lookahead)
            return np.full(lost.shape, NO_LABEL, np.int64)
        actions = np.asarray(self.teacher(obs, envs), np.int64)
        return np.where(lost, actions, NO_LABEL)


class TeacherLoss:
    """`weight` x mean negative log-likelihood of the teacher's actions under the policy.

    Steps without a label (`NO_LABEL`) are left out, and so are those whose teacher action the
    curriculum forbids (STOP in a no-STOP stage): the masked policy gives them no probability."""

    def __init__(self, weight: float, action_mask: torch.Tensor | None = None) -> None:
        self.weight = weight
        self.action_mask = action_mask
        self.nll: list[float] = []  # per minibatch, for logging

    def __call__(self, mb: Minibatch, out: AgentOutput) -> torch.Tensor:
        target = mb.aux[TEACHER_ACTION]
        labelled = target != NO_LABEL
        target = target.clamp(min=0)
        logp = torch.log_softmax(masked_logits(out.logits, self.action_mask), dim=-1)
        nll = -logp.gather(-1, target[..., None]).squeeze(-1)
        if self.action_mask is not None:
            labelled &= self.action_mask[target]
        nll = nll[labelled]
        mean = nll.mean() if nll.numel() else torch.zeros(())
        self.nll.append(float(mean.detach()))
        return self.weight * mean


def agreement(storage: RolloutStorage) -> float:
    """Share of labelled rollout steps in which the agent's (sampled) action was the teacher's."""
    target = storage.aux[TEACHER_ACTION]
    labelled = target != NO_LABEL
    if not labelled.any():
        return float("nan")
    return float((storage.actions == target)[labelled].float().mean())


def labelled_share(storage: RolloutStorage) -> float:
    return float((storage.aux[TEACHER_ACTION] != NO_LABEL).float().mean())


def combine(*losses: AuxLoss | None) -> AuxLoss | None:
    """One aux-loss hook out of several (the memory's and the teacher's); None if all are None."""
    active = [f for f in losses if f is not None]
    if not active:
        return None
    if len(active) == 1:
        return active[0]
    return lambda mb, out: sum((f(mb, out) for f in active), torch.zeros(()))
