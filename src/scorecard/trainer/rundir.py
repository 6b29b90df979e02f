"""A run folder: every file `scorecard train` writes to `run.run_dir`, and what the shipped runs
(checkpoints/, models/) hold beside it. Readers and writers name a file through `RunDir`, so
the names live here only.

    model.pt                weights and resolved config, final (what ships)
    last.pt                 weights, optimizer and RNG for --resume
    config.yaml, meta.json  the resolved config; git revision, seed, command
    source.diff             the uncommitted changes to src/, configs/ and pyproject.toml when
                            the run started from a tree that had some (revision "-dirty")
    scalars.csv             the training curves (step, wall_time, tag, value)
    buffer.scorecard        a memory run's trained buffer, keyed with the final f_c (ships)
    last_buffer.scorecard   a memory run's buffer beside last.pt, for --resume
    results/                evaluations: seedK/<set>.json, table1.json, <block>.json
    README.md               a release model's card (models/NAME/)
    learning_curves.png     `scorecard plot` of scalars.csv
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar


@dataclass(frozen=True)
class RunDir:
    """The files of one run folder, by what they hold."""

    path: Path

    MODEL: ClassVar[str] = "model.pt"
    LAST: ClassVar[str] = "last.pt"
    CONFIG: ClassVar[str] = "config.yaml"
    META: ClassVar[str] = "meta.json"
    SOURCE_DIFF: ClassVar[str] = "source.diff"
    SCALARS: ClassVar[str] = "scalars.csv"
    BUFFER: ClassVar[str] = "buffer.scorecard"
    RESUME_BUFFER: ClassVar[str] = "last_buffer.scorecard"
    RESULTS: ClassVar[str] = "results"
    CARD: ClassVar[str] = "README.md"
    CURVES: ClassVar[str] = "learning_curves.png"
    # What a finished run ships: the weights and how they were made (a memory run adds BUFFER,
    # a run that logged adds SCALARS).
    SHIPPED: ClassVar[tuple[str, ...]] = (MODEL, CONFIG, META)

    def __init__(self, path: str | Path) -> None:
        object.__setattr__(self, "path", Path(path))

    @classmethod
    def of(cls, checkpoint: str | Path) -> RunDir:
        """The run folder a checkpoint (model.pt or last.pt) sits in."""
        return cls(Path(checkpoint).parent)

    @property
    def model(self) -> Path:
        return self.path / self.MODEL

    @property
    def last(self) -> Path:
        return self.path / self.LAST

    @property
    def config(self) -> Path:
        return self.path / self.CONFIG

    @property
    def meta(self) -> Path:
        return self.path / self.META

    @property
    def source_diff(self) -> Path:
        return self.path / self.SOURCE_DIFF

    @property
    def scalars(self) -> Path:
        return self.path / self.SCALARS

    @property
    def buffer(self) -> Path:
        return self.path / self.BUFFER

    @property
    def resume_buffer(self) -> Path:
        return self.path / self.RESUME_BUFFER

    @property
    def results(self) -> Path:
        return self.path / self.RESULTS

    @property
    def card(self) -> Path:
        return self.path / self.CARD

    @property
    def curves(self) -> Path:
        return self.path / self.CURVES

    def set_results(self, set_seed: int) -> Path:
        """Where `scorecard eval ... --set-seed K` results of this run go: results/seedK/."""
        return self.results / f"seed{set_seed}"

    def __str__(self) -> str:
        return str(self.path)
