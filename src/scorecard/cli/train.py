"""`scorecard train | plot`: train the agent and draw its learning curves, mounted at the top level
of the tree (src/scorecard/cli/main.py).

torch and the trainer are imported inside each command, so that mounting these costs
`scorecard --help` nothing.
"""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(
    help="PPO-GRU navigation agent: training and learning curves.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
)


@app.command()
def train(
    config: Path = typer.Argument(..., exists=True, help="YAML or TOML training config."),
    set_: list[str] = typer.Option([], "--set", help="Override a config field, e.g. --set ppo.total_steps=1e5."),
    run_dir: str | None = typer.Option(None, help="Output directory (overrides run.run_dir)."),
    seed: int | None = typer.Option(None, help="Overrides run.seed."),
    resume: bool = typer.Option(False, help="Continue from RUN_DIR/last.pt if present."),
    init_from: str | None = typer.Option(None, help="Fine-tune from this checkpoint's weights."),
    progress: bool = typer.Option(True, help="Live progress bar."),
) -> None:
    """Train the agent; writes config, meta, scalars.csv, last.pt and model.pt to the run dir."""
    from scorecard.trainer.config import load_config
    from scorecard.trainer.train import train as run_training

    overrides = list(set_)
    if run_dir is not None:
        overrides.append(f"run.run_dir={run_dir}")
    if seed is not None:
        overrides.append(f"run.seed={seed}")
    if init_from is not None:
        overrides.append(f"run.init_from={init_from}")
    res = run_training(load_config(config, overrides), resume=resume, show_progress=progress)
    typer.echo(f"{res.global_step} steps in {res.wall_time / 60:.1f} min -> {res.run_dir}")


@app.command()
def plot(
    run_dirs: list[Path] = typer.Argument(..., help="One or more run directories."),
    out: Path = typer.Option(Path("learning_curves.png"), help="PNG to write."),
    window: int = typer.Option(5, help="Moving-average window (updates)."),
) -> None:
    """Draw learning curves (return, SR, collisions, losses) from scalars.csv to PNG."""
    from scorecard.trainer.plots import plot_runs

    typer.echo(str(plot_runs(list(run_dirs), out, window=window)))
