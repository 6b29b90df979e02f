"""Gradient clipping for a memory agent, and the per-part gradient norms that show whether
the memory heads learn at all.

The paper's recipe clips the whole agent's gradient to one norm (`ppo.max_grad_norm`). The
critic's gradient dominates that norm, so the clip shrinks the memory heads' much smaller
gradients with it, below Adam's eps. `memory.max_grad_norm` (off by default) clips the
memory's part on its own instead: the heads (f_c, f_m, f_v, E and the optional temperature and
input gain) together with the GRU's input columns that read m_hat; the rest of the agent keeps
the global clip, without them.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from ..agent import Agent

# Logged name -> parameter-name prefix inside the agent.
HEAD_PARTS = {
    "f_c": "memory.f_c.",
    "f_m": "memory.f_m.",
    "f_v": "memory.f_v.",
    "E": "memory.action_embedding.",
    "tau": "memory.log_tau",
    "input_gain": "memory.input_norm.",
}
MEMORY_COLUMNS = "gru_memory_columns"


def _norm(grads: list[torch.Tensor]) -> float:
    return math.sqrt(sum(float(g.pow(2).sum()) for g in grads))


def _memory_split(agent: Agent) -> tuple[dict[str, list[torch.Tensor]], list[torch.Tensor]]:
    """Gradients of the memory's parts by name, and of everything else (views, clip in place)."""
    extra = agent.cfg.extra_features
    parts: dict[str, list[torch.Tensor]] = {name: [] for name in HEAD_PARTS}
    parts[MEMORY_COLUMNS] = []
    rest: list[torch.Tensor] = []
    for name, p in agent.named_parameters():
        if p.grad is None:
            continue
        part = next((k for k, prefix in HEAD_PARTS.items() if name.startswith(prefix)), None)
        if part is not None:
            parts[part].append(p.grad)
        elif name == "gru.weight_ih_l0" and extra:
            parts[MEMORY_COLUMNS].append(p.grad[:, -extra:])
            rest.append(p.grad[:, :-extra])
        else:
            rest.append(p.grad)
    return {k: v for k, v in parts.items() if v}, rest


def _clip(grads: list[torch.Tensor], max_norm: float) -> tuple[float, float]:
    """Scale `grads` in place to a total norm of at most max_norm (as clip_grad_norm_ does)."""
    total = _norm(grads)
    coef = min(1.0, max_norm / (total + 1e-6))
    if coef < 1.0:
        for g in grads:
            g.mul_(coef)
    return total, coef


class MemoryGradClip:
    """The gradient clip of a memory agent (`TrainingMemory.clip_gradients` in the update):
    logs each part's gradient norm (before clipping) and the factor the clip applied to the
    memory's gradients."""

    def __init__(self, memory_max_norm: float | None = None):
        self.memory_max_norm = memory_max_norm

    def __call__(self, agent: Agent, max_norm: float) -> dict[str, float]:
        parts, rest = _memory_split(agent)
        stats = {f"memory/grad_norm/{k}": _norm(v) for k, v in parts.items()}
        if self.memory_max_norm is None:  # the paper's recipe: one clip over everything
            total = float(nn.utils.clip_grad_norm_(agent.parameters(), max_norm))
            stats["grad_norm"] = total
            stats["memory/clip_scale"] = min(1.0, max_norm / (total + 1e-6))
            return stats
        memory = [g for v in parts.values() for g in v]
        total_rest, _ = _clip(rest, max_norm)
        total_memory, coef = _clip(memory, self.memory_max_norm)
        stats["grad_norm"] = math.sqrt(total_rest**2 + total_memory**2)
        stats["memory/clip_scale"] = coef
        return stats
