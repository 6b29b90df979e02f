"""Generalised Advantage Estimation with time-limit truncation handled correctly.

    delta_t = r_t + gamma * V_{t+1} * (1 - term_t) - V_t
    A_t     = delta_t + gamma * lambda * (1 - done_t) * A_{t+1}

where, on a truncated step (time limit), V_{t+1} is the critic's value of the *final*
observation of the episode (the state the agent was cut off in), not 0 and not the value of the
next episode's first observation. Treating a time-out as termination would make large false
advantages, and the memory stores the steps of largest |A|.
"""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,  # (T, B)
    values: torch.Tensor,  # (T, B)  V(o_t)
    terminated: torch.Tensor,  # (T, B)  episode ended by the agent (STOP): no future
    truncated: torch.Tensor,  # (T, B)  episode cut by the step budget: bootstrap
    final_values: torch.Tensor,  # (T, B)  V(final obs) where truncated, ignored elsewhere
    next_value: torch.Tensor,  # (B,)    V(o_T), the obs after the rollout
    gamma: float = 0.99,
    gae_lambda: float = 0.95,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Return (advantages, returns), each (T, B); returns = advantages + values."""
    steps = rewards.shape[0]
    term = terminated.float()
    trunc = truncated.float() * (1.0 - term)  # terminated wins if both are set
    done = torch.clamp(term + trunc, max=1.0)
    advantages = torch.zeros_like(rewards)
    last_adv = torch.zeros_like(next_value)
    for t in reversed(range(steps)):
        v_next = next_value if t == steps - 1 else values[t + 1]
        # Within an episode bootstrap from V_{t+1}; at a time-out from V(final obs); at STOP 0.
        v_next = (1.0 - done[t]) * v_next + trunc[t] * final_values[t]
        delta = rewards[t] + gamma * v_next - values[t]
        last_adv = delta + gamma * gae_lambda * (1.0 - done[t]) * last_adv
        advantages[t] = last_adv
    return advantages, advantages + values
