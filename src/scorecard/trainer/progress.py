"""Live training progress (rich): steps, SPS, and the running return / success rate."""

from __future__ import annotations

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


class TrainProgress:
    def __init__(self, total: int, start: int = 0, enabled: bool = True):
        self.enabled = enabled
        self._progress = Progress(
            TextColumn("[bold]train"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            TextColumn("{task.fields[info]}"),
            disable=not enabled,
        )
        self._task = self._progress.add_task("train", total=total, completed=start, info="")

    def __enter__(self) -> TrainProgress:
        self._progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._progress.__exit__(*exc)

    def update(self, step: int, scalars: dict[str, float]) -> None:
        def fmt(key: str, label: str, scale: float = 1.0, digits: int = 2) -> str:
            return f"{label} {scalars[key] * scale:.{digits}f}" if key in scalars else ""

        info = "  ".join(
            x
            for x in (
                fmt("train/return", "R"),
                fmt("train/success", "SR", 100, 1),
                fmt("train/human_collisions", "HC"),
                fmt("curriculum/rho_max", "rho"),
                fmt("perf/sps", "sps", digits=0),
            )
            if x
        )
        self._progress.update(self._task, completed=step, info=info)
