"""Learning curves from scalars.csv to PNG (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .rundir import RunDir
from .scalars import read_scalars

DEFAULT_TAGS = (
    "train/return",
    "train/success",
    "train/spl",
    "train/human_collisions",
    "train/env_collisions",
    "curriculum/rho_max",
    "loss/entropy",
    "loss/explained_variance",
    "loss/approx_kl",
    "perf/sps",
)


def smooth(values: list[float], window: int) -> np.ndarray:
    v = np.asarray(values, float)
    if window <= 1 or len(v) < window:
        return v
    kernel = np.ones(window) / window
    head = np.cumsum(v[: window - 1]) / np.arange(1, window)  # no lag-free edge: partial means
    return np.concatenate([head, np.convolve(v, kernel, mode="valid")])


def headless_pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend: figures are files, never windows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, out: str | Path, dpi: int = 100) -> Path:
    """Lay out, write (creating the folder) and close a figure."""
    plt = headless_pyplot()
    fig.tight_layout()
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_runs(
    run_dirs: list[str | Path], out: str | Path, tags: tuple[str, ...] = DEFAULT_TAGS, window: int = 5
) -> Path:
    plt = headless_pyplot()
    data = {str(d): read_scalars(RunDir(d).scalars) for d in run_dirs}
    present = [t for t in tags if any(t in s for s in data.values())]
    cols = 2 if len(present) > 1 else 1
    rows = max(1, (len(present) + cols - 1) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 2.8 * rows), squeeze=False)
    for ax, tag in zip(axes.flat, present):
        for name, scalars in data.items():
            if tag in scalars:
                steps, values = scalars[tag]
                ax.plot(steps, smooth(values, window), label=Path(name).name)
        ax.set_title(tag)
        ax.set_xlabel("env steps")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(present) :]:
        ax.axis("off")
    if len(data) > 1:
        axes.flat[0].legend()
    return save_figure(fig, out, dpi=100)
