"""Scalar logging as CSV in long format (step, wall_time, tag, value): the TensorBoard layout
without the dependency; `scorecard plot` draws it to PNG."""

from __future__ import annotations

import csv
import time
from pathlib import Path

from .rundir import RunDir


class ScalarLogger:
    def __init__(self, run_dir: str | Path, filename: str = RunDir.SCALARS, append: bool = False):
        """`append`: a resumed run continues the file; a fresh run in a used folder starts it
        anew rather than mixing its curve into the last run's."""
        self.path = Path(run_dir) / filename
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not (append and self.path.exists())
        self._file = self.path.open("a" if append else "w", newline="")
        self._writer = csv.writer(self._file)
        if new:
            self._writer.writerow(["step", "wall_time", "tag", "value"])
        self._t0 = time.time()

    def log(self, step: int, scalars: dict[str, float]) -> None:
        now = round(time.time(), 3)
        for tag, value in scalars.items():
            self._writer.writerow([step, now, tag, f"{float(value):.6g}"])
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def read_scalars(path: str | Path) -> dict[str, tuple[list[int], list[float]]]:
    """tag -> (steps, values), in file order."""
    out: dict[str, tuple[list[int], list[float]]] = {}
    with Path(path).open() as f:
        for row in csv.DictReader(f):
            steps, values = out.setdefault(row["tag"], ([], []))
            steps.append(int(row["step"]))
            values.append(float(row["value"]))
    return out
