"""`scorecard train | eval | plot | table1` (mounted at the top level by `scorecard.cli`)."""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(help="PPO-GRU navigation agent: training, evaluation, learning curves.",
                  no_args_is_help=True, pretty_exceptions_show_locals=False)


@app.command()
def train(
    config: Path = typer.Argument(..., exists=True, help="YAML or TOML training config"),
    set_: list[str] = typer.Option([], "--set", help="override, e.g. --set ppo.total_steps=1e5"),
    run_dir: str | None = typer.Option(None, help="output directory (overrides run.run_dir)"),
    seed: int | None = typer.Option(None, help="overrides run.seed"),
    resume: bool = typer.Option(False, help="continue from RUN_DIR/last.pt if present"),
    init_from: str | None = typer.Option(None, help="fine-tune from this checkpoint's weights"),
    progress: bool = typer.Option(True, help="live progress bar"),
) -> None:
    """Train the agent; writes config, meta, scalars.csv, last.pt and model.pt to the run dir."""
    from .config import load_config
    from .train import train as run_training

    overrides = list(set_)
    if run_dir is not None:
        overrides.append(f"run.run_dir={run_dir}")
    if seed is not None:
        overrides.append(f"run.seed={seed}")
    if init_from is not None:
        overrides.append(f"run.init_from={init_from}")
    cfg = load_config(config, overrides)
    res = run_training(cfg, resume=resume, show_progress=progress)
    typer.echo(f"{res.global_step} steps in {res.wall_time / 60:.1f} min -> {res.run_dir}")


@app.command("eval")
def eval_(
    checkpoint: Path = typer.Argument(..., exists=True),
    episode_set: str = typer.Option("id", "--episode-set", "-e", help="id, ood or nocrowd"),
    episodes: int | None = typer.Option(None, help="first N episodes of the set (default all)"),
    envs: int = typer.Option(8, help="parallel worlds"),
    deterministic: bool = typer.Option(True, "--deterministic/--sample", help="greedy or sampled"),
    seed: int = typer.Option(0),
    out: Path = typer.Option(Path("results/eval"), help="output directory"),
    gifs: int = typer.Option(0, help="render the first N episodes to GIF"),
) -> None:
    """Evaluate a checkpoint on a fixed episode set; JSON + markdown with 95% CIs."""
    from .evaluate import evaluate_checkpoint

    table = evaluate_checkpoint(checkpoint, episode_set, episodes, envs, deterministic, seed,
                                out, gifs)
    typer.echo(table)


@app.command()
def plot(
    run_dirs: list[Path] = typer.Argument(..., help="one or more run directories"),
    out: Path = typer.Option(Path("learning_curves.png")),
    window: int = typer.Option(5, help="moving-average window (updates)"),
) -> None:
    """Draw learning curves (return, SR, collisions, losses) from scalars.csv to PNG."""
    from .plots import plot_runs

    typer.echo(str(plot_runs(list(run_dirs), out, window=window)))


@app.command()
def table1(
    checkpoint: Path = typer.Argument(..., exists=True),
    episodes: int | None = typer.Option(None, help="first N episodes of each set"),
    envs: int = typer.Option(8),
    seed: int = typer.Option(0),
    out: Path = typer.Option(Path("results/table1")),
    baseline: bool = typer.Option(True, help="add the scripted geodesic follower for scale"),
) -> None:
    """Paper Table I: the crowd-trained baseline evaluated without and with crowd."""
    from .evaluate import table_one

    typer.echo(table_one(checkpoint, episodes, envs, seed, out, baseline))


if __name__ == "__main__":
    app()
