"""`scorecard eval | compare | outcomes | table1`: evaluate checkpoints on the fixed episode sets
and compare results, mounted at the top level of the tree (src/scorecard/cli/main.py).

The evaluation itself is the trainer's (`scorecard.trainer.memory.evaluate.evaluate`); torch and
the simulator are imported inside each command, so that mounting these costs `scorecard --help`
nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from scorecard.cli.models import DEFAULT_CHECKPOINT
from scorecard.cli.options import EpisodeSet, Labels, RayAddress, SetSampling, Setting
from scorecard.cli.progress import ProgressFlag, episode_bar

app = typer.Typer(
    help="Evaluation of checkpoints and comparison of results.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
)


@app.command("eval")
def eval_(
    checkpoint: Path = typer.Argument(
        DEFAULT_CHECKPOINT, exists=True, help="A checkpoint (model.pt); default: the paper-faithful release model."
    ),
    episode_set: EpisodeSet = typer.Option("id", "--episode-set", "-e", help="Episode set."),
    episodes: int | None = typer.Option(None, help="First N episodes of the set (default: 200)."),
    envs: int = typer.Option(8, help="Parallel worlds."),
    deterministic: bool = typer.Option(True, "--deterministic/--sample", help="Greedy or sampled actions."),
    seed: int = typer.Option(0, help="Seed of the sampled actions (--sample)."),
    set_seed: int = typer.Option(
        0,
        min=0,
        help="Seed of the episode set: 0 is the standard list of episodes, another seed draws another list of the set.",
    ),
    out: Path = typer.Option(Path("results/eval"), help="Output directory."),
    gifs: int = typer.Option(0, help="Render the first N episodes to GIF."),
    setting: Setting | None = typer.Option(
        None, help="Memory agents: the memory setting (default: trained); a plain checkpoint plays baseline."
    ),
    memory: str = typer.Option(
        "memory://", "--memory", "-m", envvar="SCORECARD_MEMORY", help="Memory address for the memory settings."
    ),
    labels: Labels = typer.Option("rule", help="Online labels."),
    set_sampling: SetSampling = typer.Option(
        "standard",
        help="standard: the benchmark's maps and "
        "start/goal pairs; config: the checkpoint's own sampling "
        "(e.g. its long-pairs curriculum).",
    ),
    sim_threads: int = typer.Option(
        1, min=1, help="Simulator kernel threads; more than 1 only pays on an otherwise idle machine."
    ),
    ray: str | None = RayAddress,
    workers: int = typer.Option(2, min=1, help="With --ray: actors the episodes are split over."),
    progress: bool = ProgressFlag,
) -> None:
    """Evaluate a checkpoint on a fixed episode set; JSON + markdown with 95% CIs."""
    from scorecard.trainer.memory.evaluate import EvalOptionError, evaluate

    try:
        # Ray actors hand their records back at the end: a bar only for episodes played here.
        with episode_bar(f"eval@{episode_set}", episodes or 200, progress and ray is None) as on_episode:
            table = evaluate(
                checkpoint,
                episode_set,
                episodes,
                envs,
                deterministic,
                seed,
                set_seed,
                out,
                gifs,
                setting,
                memory,
                labels,
                standard_set=set_sampling == "standard",
                sim_threads=sim_threads,
                ray=ray,
                workers=workers,
                on_episode=on_episode,
            )
    except EvalOptionError as exc:
        raise typer.BadParameter(str(exc), param_hint="--" + exc.option.replace("_", "-")) from exc
    typer.echo(table)


@app.command()
def outcomes(
    results: list[Path] = typer.Argument(
        ..., exists=True, dir_okay=False, help="JSON files written by `scorecard eval`."
    ),
) -> None:
    """How the episodes of evaluation results ended: success, STOP away from the goal, time-out."""
    from scorecard.simulator.metrics import format_outcomes
    from scorecard.trainer.evaluate import count_outcomes

    for path in results:
        typer.echo(f"{path}: {format_outcomes(count_outcomes(_read_results(path, 'RESULTS')['records']))}")


@app.command()
def compare(
    first: Path = typer.Argument(..., exists=True, dir_okay=False, help="Results JSON with per-episode records."),
    second: Path = typer.Argument(..., exists=True, dir_okay=False, help="Results JSON on the same episodes."),
    metric: list[str] = typer.Option(
        [],
        "--metric",
        help="Metrics to compare: any numeric field of the "
        "records, e.g. steps (default: success, spl, sct, human_collisions, "
        "env_collisions, time_s).",
    ),
    resamples: int = typer.Option(2000, min=100, help="Bootstrap resamples for the ratio's interval."),
    names: str = typer.Option(
        "", help="Column names FIRST,SECOND (default: the baseline's name or the checkpoint's folder)."
    ),
    by_outcome: bool = typer.Option(False, help="Also split each metric's difference by which of the two succeeded."),
    also: list[Path] = typer.Option(
        [],
        "--also",
        exists=True,
        dir_okay=False,
        help="More runs of FIRST's recipe (other seeds) on the same episodes: "
        "FIRST's value per episode becomes the mean over all its files.",
    ),
) -> None:
    """Two policies on the same episodes, paired: FIRST - SECOND per episode with a 95% t interval,
    and FIRST / SECOND of the means with a bootstrap 95% interval. Takes `scorecard eval` output or
    `scorecard sim baselines --records-dir` files."""
    from scorecard.simulator.metrics import (
        PAIRED,
        format_by_outcome,
        format_paired,
        paired_by_outcome,
        paired_difference_of_runs,
    )
    from scorecard.trainer.evaluate import episode_records

    if also and by_outcome:
        raise typer.BadParameter(
            "--by-outcome splits by which policy succeeded, and a mean over runs "
            "has no single outcome per episode: compare one run at a time",
            param_hint="--by-outcome",
        )
    pa, pb = _read_results(first, "FIRST"), _read_results(second, "SECOND")
    labels = [n.strip() for n in names.split(",")] if names else [_label(pa, first), _label(pb, second)]
    if len(labels) != 2 or not all(labels):
        raise typer.BadParameter(f"expected two comma-separated names, got {names!r}", param_hint="--names")
    if also and not names:
        labels[0] = f"{labels[0]} (mean of {len(also) + 1} runs)"
    a, b = episode_records(pa["records"]), episode_records(pb["records"])
    runs = [a] + [episode_records(_read_results(p, "--also")["records"]) for p in also]
    keys = metric or list(PAIRED)
    try:
        rows = [paired_difference_of_runs(runs, b, key, resamples=resamples) for key in keys]
        splits = [paired_by_outcome(a, b, key) for key in keys] if by_outcome else []
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from exc
    typer.echo(format_paired(rows, *labels))
    for key, split in zip(keys, splits):
        typer.echo("\n" + format_by_outcome(split, key, *labels))


def _label(payload: dict[str, Any], path: Path) -> str:
    """A column name for a results file: the baseline's name, the folder of the checkpoint that
    the results sit under (RUN/results/seedK/id.json), or the checkpoint's folder when evaluated."""
    from scorecard.trainer.rundir import RunDir

    if isinstance(payload.get("policy"), str):
        return payload["policy"]
    for run in path.resolve().parents[1:3]:  # copied runs keep a stale checkpoint path
        if RunDir(run).model.exists():
            return run.name
    if isinstance(payload.get("checkpoint"), str):
        return Path(payload["checkpoint"]).parent.name or path.stem
    return path.stem


def _read_results(path: Path, hint: str) -> dict[str, Any]:
    """A results JSON with per-episode records, or a BadParameter that says what is wrong."""
    import json

    try:
        payload = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise typer.BadParameter(f"{path} is not JSON: {exc}", param_hint=hint) from exc
    if not isinstance(payload, dict) or not isinstance(payload.get("records"), list):
        raise typer.BadParameter(
            f"{path} has no per-episode records (not `scorecard eval` or "
            "`scorecard sim baselines --records-dir` output)",
            param_hint=hint,
        )
    return payload


@app.command()
def table1(
    checkpoint: Path = typer.Argument(
        DEFAULT_CHECKPOINT, exists=True, help="A checkpoint (model.pt); default: the paper-faithful release model."
    ),
    episodes: int | None = typer.Option(None, help="First N episodes of each set (default: 200)."),
    envs: int = typer.Option(8, help="Parallel worlds."),
    seed: int = typer.Option(0, help="Seed of the agent's action sampling."),
    out: Path = typer.Option(Path("results/table1"), help="Output directory."),
    baseline: bool = typer.Option(True, help="Add the scripted geodesic follower for scale."),
    progress: bool = ProgressFlag,
) -> None:
    """Paper Table I: the crowd-trained baseline evaluated without and with crowd."""
    from scorecard.trainer.evaluate import table_one

    columns = 4 if baseline else 2
    with episode_bar("table1", (episodes or 200) * columns, progress) as on_episode:
        table = table_one(checkpoint, episodes, envs, seed, out, baseline, on_episode=on_episode)
    typer.echo(table)
