"""Which steps become scorecards, and with which label (paper, "Construction of Causal
Episodic Entries"). Pure tensor functions, so tests can check them on hand-made rollouts."""

from __future__ import annotations

import math

import torch


def saturated_q(values: torch.Tensor, advantages: torch.Tensor) -> torch.Tensor:
    """Q_bar_t = tanh(V_t + A_t): the GAE Q estimate squashed into [-1, 1]."""
    return torch.tanh(values + advantages)


def top_fraction(scores: torch.Tensor, p: float, valid: torch.Tensor | None = None) -> tuple[torch.Tensor, ...]:
    """Indices (one tensor per dim of `scores`) of the ceil(p * n) largest scores, largest first.

    n counts the valid entries only; ties keep index order (stable), so the choice is
    deterministic. Training scores with |A|, online filling with |V_{t+1} - V_t| or sparse GAE."""
    flat = scores.reshape(-1).float()
    if valid is not None:
        flat = torch.where(valid.reshape(-1), flat, torch.full_like(flat, float("-inf")))
        n = int(valid.sum())
    else:
        n = flat.numel()
    count = min(n, max(1, math.ceil(p * n))) if n else 0
    order = torch.sort(flat, descending=True, stable=True).indices[:count]
    return torch.unravel_index(order, scores.shape)


def sparse_gae(
    values: torch.Tensor, success: bool, terminated: bool, gamma: float = 0.99, lam: float = 0.95
) -> torch.Tensor:
    """GAE over one finished episode with the deployment reward r': 0 everywhere except the
    last step, +1 if the episode succeeded and -1 otherwise (paper, "Online Selection").

    values (T,) are the critic's V_t; after the last step the future is 0 on termination and
    V_T itself (the best estimate there is) on a time-out."""
    steps = values.shape[0]
    rewards = torch.zeros(steps)
    rewards[-1] = 1.0 if success else -1.0
    next_values = torch.cat([values[1:], values[-1:] * (0.0 if terminated else 1.0)])
    deltas = rewards + gamma * next_values - values
    adv = torch.zeros(steps)
    running = torch.zeros(())
    for t in range(steps - 1, -1, -1):
        running = deltas[t] + gamma * lam * running
        adv[t] = running
    return adv


def value_surprise(values: torch.Tensor, terminated: bool) -> torch.Tensor:
    """|V_{t+1} - V_t| with no reward (the critic-only heuristic); after a termination the
    next value is 0, after a time-out the last step scores 0."""
    next_values = torch.cat([values[1:], values[-1:] * (0.0 if terminated else 1.0)])
    return (next_values - values).abs()
