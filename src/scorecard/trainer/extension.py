"""The one extension point of the training loop: what a plug-in adds to a rollout, to the
update on it and to the run around them. The memory (`memory/runtime.py`, `TrainingMemory`)
and the teacher (`teacher.py`: `TeacherLabels` in the rollout, `Distillation` in the update)
are extensions; a run without either has the empty `Extensions()`.

One iteration of `train.py`, with the hooks in the order they are called:

    collect_rollout      extra(h_{t-1}, o_t, t)       GRU extra input of every decision
                         observe(t, o_t, envs, storage)  per step, before the worlds step
    after_rollout(storage, step, action_mask)        the acting policy is still the agent's
    storage.set_advantages(gamma, lambda)           GAE (gae.py)
    after_gae(storage)                               the advantages are there
    (collector.start_next: a memory run's worker is sent off on the next rollout)
    before_update(storage, action_mask)              the weights are still those of after_rollout
    ppo_update           update_extra(mb)             the extra input again, differentiably
                         aux_loss(mb, out)            added to the PPO loss
                         clip_gradients(agent, max_norm)  instead of the one global clip
    scalars(storage)                                 logged with the update's losses
    after_update(storage)

and once per run: `attach(storage)` before the first rollout, `save(run_dir)` beside every
`last.pt`, `finish(run_dir)` after `model.pt`. Every hook does nothing by default.

The rollout hooks (`RolloutHooks`, declared in `rollout.py`) run where the worlds are: in this
process with the inline collector; a pipelined worker or a Ray actor builds its own (the
teacher's labels; an actor also the memory's queries), since what they need (the worlds, a
client of the memory service) lives there. The update hooks (`UpdateHooks`, `ppo.py`) and the
others run in the learner.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch

from .agent import Agent, AgentOutput
from .ppo import Minibatch, UpdateHooks
from .rollout import Obs, RolloutHooks, RolloutStorage


class Extension(RolloutHooks, UpdateHooks):
    """Subclass and override what the plug-in needs (module docstring for when each runs)."""

    def attach(self, storage: RolloutStorage) -> None:
        """Once, before the first rollout: allocate the per-step tensors the plug-in keeps in
        `storage.aux` (PPO cuts them into sequences with everything else)."""

    def after_rollout(self, storage: RolloutStorage, step: int, action_mask: torch.Tensor | None) -> None:
        """The rollout that starts at env step `step` is in; the agent still has the weights
        that collected it (in a pipelined run, those of one update later)."""

    def after_gae(self, storage: RolloutStorage) -> None:
        """`storage.advantages` and `storage.returns` are set; the update comes next. What a
        pipelined worker's next rollout needs (the memory's stores) goes here: it waits for it."""

    def before_update(self, storage: RolloutStorage, action_mask: torch.Tensor | None) -> None:
        """Last before the update, once a pipelined worker is off on the next rollout: work on
        the rollout that nothing collected next depends on (the memory's usage figures) goes
        here, where it overlaps that rollout. The weights are those of `after_rollout`."""

    def scalars(self, storage: RolloutStorage) -> dict[str, float]:
        """What to log for this iteration, full tag names (`memory/size`)."""
        return {}

    def after_update(self, storage: RolloutStorage) -> None:
        """The update is done and its scalars taken."""

    def save(self, run_dir: Path) -> None:
        """Beside every `last.pt`: what a resumed run needs."""

    def finish(self, run_dir: Path) -> None:
        """After the final `model.pt`: what ships beside it; release what the plug-in holds."""


class Extensions(Extension):
    """Several extensions as one, called in order. Nested ones are flattened.

    The extra inputs of those that give one are concatenated in order (the GRU's
    `extra_features` is their total size); the aux losses are summed; at most one may clip the
    gradients."""

    def __init__(self, parts: Iterable[Extension] = ()) -> None:
        self.parts: list[Extension] = []
        for part in parts:
            self.parts.extend(part.parts if isinstance(part, Extensions) else [part])
        clippers = [p for p in self.parts if type(p).clip_gradients is not UpdateHooks.clip_gradients]
        if len(clippers) > 1:
            raise ValueError(f"more than one extension clips the gradients: {clippers}")

    def rollout_parts(self) -> list[Extension]:
        """The parts with rollout hooks of their own (`extra` or `observe` overridden): what a
        collector whose worlds are in another process must build there, or refuse."""
        return [
            p
            for p in self.parts
            if type(p).extra is not RolloutHooks.extra or type(p).observe is not RolloutHooks.observe
        ]

    @staticmethod
    def _joined(extras: list[torch.Tensor | None]) -> torch.Tensor | None:
        given = [x for x in extras if x is not None]
        if not given:
            return None
        return given[0] if len(given) == 1 else torch.cat(given, dim=-1)

    def attach(self, storage: RolloutStorage) -> None:
        for p in self.parts:
            p.attach(storage)

    def extra(self, h_prev: torch.Tensor, obs: Obs, t: int | None) -> torch.Tensor | None:
        return self._joined([p.extra(h_prev, obs, t) for p in self.parts])

    def observe(self, t: int, obs: Obs, envs: Any, storage: RolloutStorage) -> None:
        for p in self.parts:
            p.observe(t, obs, envs, storage)

    def after_rollout(self, storage: RolloutStorage, step: int, action_mask: torch.Tensor | None) -> None:
        for p in self.parts:
            p.after_rollout(storage, step, action_mask)

    def after_gae(self, storage: RolloutStorage) -> None:
        for p in self.parts:
            p.after_gae(storage)

    def before_update(self, storage: RolloutStorage, action_mask: torch.Tensor | None) -> None:
        for p in self.parts:
            p.before_update(storage, action_mask)

    def update_extra(self, mb: Minibatch) -> torch.Tensor | None:
        return self._joined([p.update_extra(mb) for p in self.parts])

    def aux_loss(self, mb: Minibatch, out: AgentOutput) -> torch.Tensor | None:
        total: torch.Tensor | None = None
        for p in self.parts:
            loss = p.aux_loss(mb, out)
            if loss is not None:
                total = loss if total is None else total + loss
        return total

    def clip_gradients(self, agent: Agent, max_norm: float) -> dict[str, float] | None:
        for p in self.parts:
            stats = p.clip_gradients(agent, max_norm)
            if stats is not None:
                return stats
        return None

    def scalars(self, storage: RolloutStorage) -> dict[str, float]:
        out: dict[str, float] = {}
        for p in self.parts:
            out.update(p.scalars(storage))
        return out

    def after_update(self, storage: RolloutStorage) -> None:
        for p in self.parts:
            p.after_update(storage)

    def save(self, run_dir: Path) -> None:
        for p in self.parts:
            p.save(run_dir)

    def finish(self, run_dir: Path) -> None:
        for p in self.parts:
            p.finish(run_dir)
