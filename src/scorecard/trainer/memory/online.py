"""Training-free online adaptation (paper, "Deployment phase: Online Selection and Labeling").

During evaluation episodes, with no gradient step: when an episode ends, its steps are scored
by a surprise heuristic, the top p% are stored in the online buffer, labelled by one of three
strategies. The scoring and labelling use only what a deployed robot knows (its critic, its
own collisions, whether the episode ended at the goal), never the simulator's training reward
(the trace keeps it only for the curator's scene snapshot). `sign_return` is the sign of the episode's return under the
paper's deployment reward r' (+1 at the last step on success, -1 otherwise), the reward sparse
GAE scores with: +1 for a success, -1 for an episode that ended anywhere else or timed out.

`event` (beyond the paper) labels an entry by what followed its own decision rather than by
how the episode ended: an entry stores the state, action and (on a site) position of step
t_n - k, so it is -1 when one of the robot's own contacts (a person, or the environment: a
glass pane the LiDAR missed, a wall) came at that decision's step or within `event_steps`
steps after it, and +1 elsewhere, in a failed episode too. A failed episode's label then sits
where its contacts were, and the labels, signs of the action histogram, say which action at
which place went wrong. The window is short (2 steps, 0.67 s at 3 Hz: within 0.67 m of the
stored position at the robot's top speed) rather than the lookahead k: in the site sets' crowds
a contact with a person starts at about one step in eight, so a window of k + 1 = 7 steps
would hold one for most entries wherever they were stored, as the rule's failed episodes do.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from .selection import sparse_gae, top_fraction, value_surprise

Scoring = Literal["sparse_gae", "value_td"]
Labeling = Literal["rule", "value", "sign_return", "event"]


class OnlineConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    scoring: Scoring = Field(
        "sparse_gae", description="sparse_gae: GAE with r' = +-1 at the end only; value_td: |V_{t+1} - V_t|"
    )
    labels: Labeling = Field(
        "rule",
        description="rule: -1 for a human collision at t_n or a "
        "failed episode, +1 otherwise (the paper's choice); value: tanh(V_t); "
        "sign_return: sgn of the episode's return under the deployment "
        "reward r' (+1 on success, -1 otherwise): the terminal outcome alone; "
        "event: -1 if the robot hit a person or the environment at the "
        "stored decision t_n - k or within event_steps steps after it, +1 "
        "otherwise",
    )
    event_steps: int = Field(
        2,
        ge=0,
        description="event labels: how many steps after the stored "
        "decision (step t_n - k) a contact still marks its entry (k: the "
        "window up to t_n)",
    )
    top_p: float = Field(0.05, gt=0, le=1)
    lookahead: int = Field(6, ge=0, description="k, as in training")
    gamma: float = 0.99
    gae_lambda: float = 0.95


@dataclass
class EpisodeTrace:
    """What one world's robot remembers of its current episode, step by step."""

    states: list[torch.Tensor] = field(default_factory=list)  # entry state of step t (h_t)
    actions: list[int] = field(default_factory=list)
    values: list[float] = field(default_factory=list)
    human_collision: list[bool] = field(default_factory=list)
    env_collision: list[bool] = field(default_factory=list)  # the robot's bumper: walls, glass
    # kept for scene snapshots only (labels never read the dense training reward): step t's
    # reward and observation (views)
    rewards: list[float] = field(default_factory=list)
    observations: list[dict[str, np.ndarray]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.actions)


@dataclass
class OnlineEntries:
    states: torch.Tensor  # (n, D): state of step t_n - k
    actions: np.ndarray  # (n,): action of step t_n - k
    q: np.ndarray  # (n,)
    steps: np.ndarray  # (n,): t_n
    collided: np.ndarray  # (n,): human collision at t_n
    back: np.ndarray  # (n,): t_n - k, clamped to the episode's first step
    advantages: np.ndarray  # (n,): the sparse-GAE advantage at t_n, or V_{t+1} - V_t (value_td)


def label(trace: EpisodeTrace, picks: np.ndarray, success: bool, cfg: OnlineConfig) -> np.ndarray:
    how = cfg.labels
    if how == "rule":
        bad = np.asarray(trace.human_collision)[picks] | (not success)
        return np.where(bad, -1.0, 1.0)
    if how == "value":
        return np.tanh(np.asarray(trace.values)[picks])
    if how == "event":
        hit = contact_within(trace, stored_steps(picks, cfg.lookahead), cfg.event_steps)
        return np.where(hit, -1.0, 1.0)
    # sgn(R) with R the return of r': the outcome of the episode, the same for all its steps.
    return np.full(len(picks), 1.0 if success else -1.0)


def stored_steps(picks: np.ndarray, lookahead: int) -> np.ndarray:
    """t_n - k of each pick, clamped to the episode's first step: the step an entry stores."""
    return np.maximum(picks - lookahead, 0)


def contact_within(trace: EpisodeTrace, starts: np.ndarray, window: int) -> np.ndarray:
    """Whether the robot hit a person or the environment at any step of [s, s + window], for
    each s of `starts` (a contact at step t is the outcome of step t's action)."""
    contact = np.asarray(trace.human_collision, bool)
    if len(trace.env_collision):
        contact = contact | np.asarray(trace.env_collision, bool)
    # A contact count up to each step: a window holds one iff the count grows across it.
    upto = np.concatenate([[0], np.cumsum(contact)])
    ends = np.minimum(np.asarray(starts) + window + 1, len(contact))
    return upto[ends] > upto[starts]


def select_online(trace: EpisodeTrace, success: bool, terminated: bool, cfg: OnlineConfig) -> OnlineEntries | None:
    """Score a finished episode, keep the top p% of its steps, build their entries."""
    n = len(trace)
    if n == 0:
        return None
    values = torch.tensor(trace.values)
    if cfg.scoring == "sparse_gae":
        signed = sparse_gae(values, success, terminated, cfg.gamma, cfg.gae_lambda)
        scores = signed.abs()
    else:
        scores = value_surprise(values, terminated)
        signed = torch.cat([values[1:], values[-1:] * (0.0 if terminated else 1.0)]) - values
    (picks,) = top_fraction(scores, cfg.top_p)
    picks = picks.numpy()
    back = stored_steps(picks, cfg.lookahead)
    states = torch.stack(trace.states)[torch.as_tensor(back)]
    return OnlineEntries(
        states=states,
        actions=np.asarray(trace.actions)[back],
        q=label(trace, picks, success, cfg),
        steps=picks,
        collided=np.asarray(trace.human_collision)[picks],
        back=back,
        advantages=signed.numpy()[picks],
    )
