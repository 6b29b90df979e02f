"""`scorecard reproduce`: the paper's tables from the shipped checkpoints, mounted at the top
level of the tree (src/scorecard/cli/main.py). The study is `scorecard.studies.reproduce`,
imported inside the command."""

from __future__ import annotations

from pathlib import Path

import typer

from scorecard.cli.options import RayAddress, ReproduceMode, ServeMemory

app = typer.Typer(
    help="The paper's tables from the shipped checkpoints.", no_args_is_help=True, pretty_exceptions_show_locals=False
)


@app.command()
def reproduce(
    mode: ReproduceMode = typer.Option("quick", help="quick (README demo, minutes) or full (all tables)."),
    memory: str = ServeMemory,
    episodes: int | None = typer.Option(None, help="Episodes per seed and column (default: quick 100, full 500)."),
    seeds: str | None = typer.Option(None, help="Comma-separated seeds (default: quick 1, full 1,2,3)."),
    workers: int = typer.Option(2, min=1, help="Evaluation processes (or, with --ray, actors) side by side."),
    out: Path | None = typer.Option(None, help="Output directory (default: results/<mode>)."),
    checkpoints: Path = typer.Option(Path("checkpoints"), help="Where the shipped runs are."),
    progress: bool = typer.Option(True, help="Live progress bar."),
    tables: str | None = typer.Option(
        None, help="Comma-separated table names, only these (table2, table3, table4, table5, table2_boost, ...)."
    ),
    ray: str | None = RayAddress,
    resume: bool = typer.Option(
        False,
        help="Keep the results of evaluations that an earlier "
        "run left in the output directory (same job, same settings).",
    ),
    set_seed: int = typer.Option(
        0,
        min=0,
        help="Which list of the named sets' episodes: 0 the standard one, another seed other episodes on other maps.",
    ),
) -> None:
    """The paper's Tables II-V and the latency figure on our simulator, from the shipped
    checkpoints and trained buffers: markdown, JSON and PNG under results/<mode>/. With --ray
    the evaluations run on the cluster's actors (--workers of them; --memory memory:// or a
    service every node reaches)."""
    from scorecard.studies.reproduce import check_table_names, reproduce as run
    from scorecard.trainer.cluster import ray_session

    names = tuple(t.strip() for t in tables.split(",")) if tables else None
    try:
        check_table_names(names or ())
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--tables") from exc
    seed_tuple = tuple(int(x) for x in seeds.split(",")) if seeds else None
    if ray is not None and memory == "serve":
        raise typer.BadParameter(
            "a service started here listens on loopback only, out of the "
            "other nodes' reach: use memory:// or a service's http:// "
            "address",
            param_hint="--memory",
        )
    with ray_session(ray) as on_ray:
        texts = run(
            mode,
            out,
            memory,
            episodes,
            seed_tuple,
            workers,
            checkpoints,
            progress,
            echo=typer.echo,
            tables=names,
            on_ray=on_ray,
            resume=resume,
            set_seed=set_seed,
        )
    for text in texts.values():
        typer.echo(text)
