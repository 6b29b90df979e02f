"""The rollout's decisions, optionally through torch.compile (`run.compile_acting`).

Acting is one forward pass of the agent per step for all the rollout's worlds: a few hundred
small ops, whose per-op dispatch costs more than their arithmetic on a CPU. torch.compile
(inductor) fuses them into a handful of generated kernels: on 16 worlds the forward then takes
0.56x of the eager time (BENCHMARKS.md, "Trainer and Ray", has the figure and its command).

The compiled graph is built for one batch size, the rollout's worlds. Any other batch (the
bootstrap values of the few worlds a time limit cut) goes through the eager forward, so nothing
recompiles mid-run. Compiled and eager agree to float rounding (~1e-6 in the logits), not bit
for bit, so a run that compiles samples trajectories of its own (the same ones each time, on
the same machine).
The first call compiles: one to two minutes on 2 cores with a cold cache, some seconds once
inductor's on-disk cache holds the graph.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from .agent import Agent, AgentOutput

# (obs, h_prev, episode_start, extra) -> AgentOutput: Agent.step's signature
StepFn = Callable[[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, "torch.Tensor | None"], AgentOutput]


class CompiledActing:
    """`agent.step` compiled for batches of `batch` worlds, eager for any other batch.

    The agent's parameters enter the graph as inputs, so an optimizer step or a
    `load_state_dict` (both in place) needs no recompile."""

    def __init__(self, agent: Agent, batch: int):
        if batch < 1:
            raise ValueError(f"batch must be at least 1, got {batch}")
        self.agent, self.batch = agent, batch
        self._compiled = torch.compile(self._forward, dynamic=False)

    def _forward(
        self,
        obs: dict[str, torch.Tensor],
        h_prev: torch.Tensor,
        episode_start: torch.Tensor,
        extra: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        out = self.agent.step(obs, h_prev, episode_start, extra)
        return out.logits, out.value, out.hidden

    def __call__(
        self,
        obs: dict[str, torch.Tensor],
        h_prev: torch.Tensor,
        episode_start: torch.Tensor,
        extra: torch.Tensor | None = None,
    ) -> AgentOutput:
        if h_prev.shape[0] != self.batch:
            return self.agent.step(obs, h_prev, episode_start, extra)
        return AgentOutput(*self._compiled(obs, h_prev, episode_start, extra))


def acting_fn(agent: Agent, batch: int, compile_acting: bool) -> StepFn:
    """What a collector acts with: the compiled forward if asked, else `agent.step`."""
    return CompiledActing(agent, batch) if compile_acting else agent.step
