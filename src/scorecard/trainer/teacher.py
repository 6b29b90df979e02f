"""On-policy distillation from a scripted teacher, as two extensions of the training loop
(src/scorecard/trainer/extension.py):

  rollout  `TeacherLabels`: the teacher's action in every state the agent visits goes to
           `storage.aux["teacher_action"]` (the agent's own actions drive the worlds). It is
           built with the worlds, where they are (the trainer, a pipelined worker, a Ray
           actor): the scripted teacher reads their privileged state.
  update   `Distillation`: the cross-entropy to those labels (`TeacherLoss`) is added to the
           PPO loss with the weight the schedule gives the rollout's step
           (`TeacherConfig.weight_at`, annealed); logged as `teacher/...`.

See `TeacherConfig` for the recipe.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from .agent import AgentOutput
from .config import TeacherConfig
from .extension import Extension
from .ppo import Minibatch
from .rollout import Obs, RolloutStorage, masked_logits

TEACHER_ACTION = "teacher_action"  # storage.aux key of the teacher's labels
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

    def __init__(
        self,
        teacher: Callable[[dict[str, np.ndarray], Any], Any],
        patience: int,
        progress: Callable[[Any], tuple[np.ndarray, np.ndarray]],
        margin: float = 0.1,
    ) -> None:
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


class TeacherLabels(Extension):
    """The teacher in the rollout: `teacher(obs, envs)` is asked for its action in every state
    the agent acts in, before the worlds step; the answers go to `storage.aux["teacher_action"]`."""

    def __init__(self, teacher: Callable[[dict[str, np.ndarray], Any], Any]) -> None:
        self.teacher = teacher

    def observe(self, t: int, obs: Obs, envs: Any, storage: RolloutStorage) -> None:
        labels = storage.aux.get(TEACHER_ACTION)
        if labels is None:
            labels = storage.aux[TEACHER_ACTION] = torch.zeros(storage.num_steps, storage.num_envs, dtype=torch.long)
        taught = self.teacher({k: v.numpy() for k, v in obs.items()}, envs)
        labels[t] = torch.as_tensor(np.asarray(taught, np.int64))


class Distillation(Extension):
    """The teacher in the update: `TeacherLoss` at `cfg.weight_at(step)` of the rollout's step,
    under the rollout's action mask. At weight 0 (no teacher, or annealed out) it adds and logs
    nothing, and the collectors do not ask the teacher either (`RolloutPlan.teacher_weight`)."""

    def __init__(self, cfg: TeacherConfig) -> None:
        self.cfg = cfg
        self.loss: TeacherLoss | None = None  # this iteration's

    def after_rollout(self, storage: RolloutStorage, step: int, action_mask: torch.Tensor | None) -> None:
        weight = self.cfg.weight_at(step)
        self.loss = TeacherLoss(weight, action_mask) if weight > 0 else None

    def aux_loss(self, mb: Minibatch, out: AgentOutput) -> torch.Tensor | None:
        return None if self.loss is None else self.loss(mb, out)

    def scalars(self, storage: RolloutStorage) -> dict[str, float]:
        if self.loss is None:
            return {}
        return {
            "teacher/weight": self.loss.weight,
            "teacher/nll": float(np.mean(self.loss.nll)),
            "teacher/agreement": agreement(storage),
            "teacher/labelled": labelled_share(storage),
        }
