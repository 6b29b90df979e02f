"""`scorecard curate-effect`: does a curator's relabel change the agent's behaviour? Mounted at
the top level of the tree (src/scorecard/cli/main.py); the study is
`scorecard.studies.curate_effect`, imported inside the command."""

from __future__ import annotations

from pathlib import Path

import typer

from scorecard.cli.models import DEFAULT_MEMORY_AGENT
from scorecard.cli.options import CurateSelect, EpisodeSet, ServeMemory

app = typer.Typer(
    help="A curator's relabels and the agent's behaviour.", no_args_is_help=True, pretty_exceptions_show_locals=False
)


@app.command("curate-effect")
def curate_effect(
    checkpoint: Path = typer.Argument(
        DEFAULT_MEMORY_AGENT, exists=True, help="A memory agent's checkpoint, with its trained buffer."
    ),
    episode_set: EpisodeSet = typer.Option("id", "--episode-set", "-e", help="Episode set."),
    episodes: int = typer.Option(16, min=1, help="episodes recorded, and played again relabelled"),
    envs: int = typer.Option(8, min=1, help="parallel worlds"),
    memory: str = ServeMemory,
    near: float = typer.Option(
        1.0, help="the situation: nearest observed person within this distance (m, centre to centre)"
    ),
    select: CurateSelect = typer.Option(
        "retrieved",
        help="retrieved: the entries the situation's "
        "queries retrieved; scene: the entries whose own scene has "
        "a person that near",
    ),
    q: float = typer.Option(-1.0, help="the curator's label for them, in [-1, 1]"),
    replay_restored: bool = typer.Option(True, help="play the episodes once more after restoring"),
    out: Path = typer.Option(Path("results/curate_effect"), help="where curate_effect.json and .md go"),
    json_: bool = typer.Option(
        False, "--json", help="print the JSON payload (without the per-episode records) instead of markdown"
    ),
) -> None:
    """A curator relabels (q = -1 by default) the entries retrieved passing close to people, through
    the service's relabel call; the agent's greedy choices at the same states before and after
    (how often, which direction), the same episodes replayed, then the labels restored (the
    choices must come back exactly). JSON + markdown with 95% intervals."""
    import json

    from scorecard.studies.curate_effect import curate_effect as run, curate_markdown
    from scorecard.trainer.evaluate import write_results

    if not -1.0 <= q <= 1.0:
        raise typer.BadParameter(f"a label lies in [-1, 1], got {q}", param_hint="--q")
    if near <= 0:
        raise typer.BadParameter(f"a distance in metres above 0, got {near}", param_hint="--near")
    payload = run(str(checkpoint), episode_set, episodes, envs, memory, near, select, q, replay_restored)
    text = curate_markdown(payload)
    write_results(out, "curate_effect", payload, text)
    brief = {k: v for k, v in payload.items() if k != "records"}  # the records stay in the file
    typer.echo(json.dumps(brief, indent=1) if json_ else text)
