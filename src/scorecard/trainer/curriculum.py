"""Crowd-density curriculum (paper: rho_max raised from 0.05 to 0.2 people/m^2, per-episode
density ~ U[0, rho_max]), optionally preceded by a stage without crowd (rho_max = 0).

Stages run back to back; inside a stage rho_max ramps linearly from `rho_max` to `rho_max_end`.
The density only changes at rollout boundaries and is quantised to `resolution` so the
simulator is reconfigured a handful of times, not at every update.
"""

from __future__ import annotations

from .config import StageConfig


class Curriculum:
    def __init__(self, stages: list[StageConfig], resolution: float = 0.025):
        self.stages = stages
        self.resolution = resolution
        self.bounds: list[int] = []
        total = 0
        for s in stages:
            total += s.steps
            self.bounds.append(total)

    @property
    def total_steps(self) -> int:
        return self.bounds[-1] if self.bounds else 0

    def stage_at(self, step: int) -> tuple[int, StageConfig] | None:
        """Index and stage active at env step `step` (the last stage holds after the end)."""
        if not self.stages:
            return None
        for i, end in enumerate(self.bounds):
            if step < end:
                return i, self.stages[i]
        return len(self.stages) - 1, self.stages[-1]

    def rho_max_at(self, step: int) -> float | None:
        found = self.stage_at(step)
        if found is None:
            return None
        i, stage = found
        if stage.rho_max_end is None:
            return stage.rho_max
        begin = self.bounds[i] - stage.steps
        frac = min(1.0, max(0.0, (step - begin) / stage.steps))
        rho = stage.rho_max + frac * (stage.rho_max_end - stage.rho_max)
        # Round to the grid, staying inside the stage's range.
        lo, hi = sorted((stage.rho_max, stage.rho_max_end))
        q = round(rho / self.resolution) * self.resolution
        return round(min(hi, max(lo, q)), 6)

    def allow_stop_at(self, step: int) -> bool:
        found = self.stage_at(step)
        return True if found is None else found[1].allow_stop
