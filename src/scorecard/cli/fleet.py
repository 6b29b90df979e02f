"""`scorecard fleet run | compare | pool`: robots sharing online buffers on the memory service
(docs/cluster.md, docs/fleet-and-curators.md).

`run` plays one fleet (the trainer's `run_fleet`), `compare` plays the same robots on the same
episodes with a shared buffer, one buffer each and no online memory (the study
`scorecard.studies.fleet_compare`), and `pool` pools saved comparisons without playing anything.
The trainer and the studies are imported inside each command.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from scorecard.cli.models import DEFAULT_MEMORY_AGENT
from scorecard.cli.options import Control, EpisodeSet, FleetBufferMode, Labels, RayAddress, ServeMemory
from scorecard.cli.progress import ProgressFlag, episode_bar

app = typer.Typer(
    help="Fleets of robots sharing online buffers: run one, compare sharing, pool comparisons.",
    no_args_is_help=True,
    pretty_exceptions_show_locals=False,
)

Checkpoint = typer.Argument(DEFAULT_MEMORY_AGENT, exists=True, help="A memory agent's checkpoint.")
Agents = typer.Option(2, min=1, help="Agents (robots) sharing one buffer.")
Episodes = typer.Option(40, min=1, help="Episodes in all, split across the agents.")
FleetSet = typer.Option("ood", "--episode-set", "-e", help="Episode set.")
BufferMode = typer.Option("online", help="online (start empty) or both (start from the checkpoint's trained buffer).")
OnlineLabels = typer.Option("rule", help="Online labels.")
Envs = typer.Option(8, help="Parallel worlds per agent.")
ResultsDir = typer.Option(Path("results/fleet_compare"), help="Where the report's .json, .md and .png go.")


def _check_shared(memory: str, ray: str | None) -> None:
    if ray is not None and not memory.startswith(("serve", "http://", "https://")):
        raise typer.BadParameter(
            "Ray actors share a buffer over HTTP only: serve or http://host:port", param_hint="--memory"
        )


@app.command()
def run(
    checkpoint: Path = Checkpoint,
    agents: int = Agents,
    episodes: int = Episodes,
    episode_set: EpisodeSet = FleetSet,
    memory: str = ServeMemory,
    buffer_mode: FleetBufferMode = BufferMode,
    labels: Labels = OnlineLabels,
    envs: int = Envs,
    buffers: int = typer.Option(
        1, min=1, help="Shared buffers the robots are split over (one per site: robot i fills buffer i mod n)."
    ),
    step_period: float = typer.Option(
        0.0,
        min=0.0,
        help="Every step of a robot's worlds takes at least this many seconds (robots at a control period).",
    ),
    cpus_per_robot: float = typer.Option(
        1.0, min=0.01, help="With --ray: CPUs Ray reserves per robot (below 1 for robots that mostly wait)."
    ),
    buffer_prefix: str | None = typer.Option(
        None,
        help="Name the shared buffers PREFIX-0 .. "
        "PREFIX-(n-1) (one buffer: PREFIX), as sites are "
        "named; default: fleet-MODE-<random>. Deleted at "
        "the end.",
    ),
    save: Path | None = typer.Option(
        None,
        dir_okay=False,
        help="Also write the run's figures (metrics table, buffers, memory load, buffers' check) to this JSON file.",
    ),
    ray: str | None = RayAddress,
) -> None:
    """Several agents filling and reading shared online buffers; per-agent and fleet metrics,
    the memory's load and the buffers' check. With --ray every agent is a Ray actor; they reach
    the buffer over HTTP."""
    from scorecard.trainer.cluster import ray_session
    from scorecard.trainer.memory.fleet import run_fleet

    _check_shared(memory, ray)
    if buffers > agents:
        raise typer.BadParameter(f"{buffers} buffers for {agents} agents", param_hint="--buffers")
    with ray_session(ray) as on_ray:
        res = run_fleet(
            str(checkpoint),
            agents,
            episodes,
            episode_set,
            memory,
            buffer_mode,
            labels,
            envs,
            ray_actors=on_ray,
            buffers=buffers,
            step_period=step_period,
            cpus_per_robot=cpus_per_robot,
            buffer_prefix=buffer_prefix,
        )
    typer.echo(f"fleet of {agents} on {res['address']}, {res['wall_s']:.0f} s\n")
    typer.echo(res["table"])
    for b in res["buffers"]:
        typer.echo(
            f"buffer {b['name']}: {b['size']} entries, {b['inserted_total']} inserted, "
            f"{b['queries_total']} queries; by agent: {b['by_agent']}"
        )
    typer.echo(fleet_load_lines(res["load"], res["check"]))
    if save is not None:
        import json

        setup = {
            "checkpoint": str(checkpoint),
            "agents": agents,
            "episodes": episodes,
            "episode_set": episode_set,
            "buffer_mode": buffer_mode,
            "labels": labels,
            "envs": envs,
            "buffers": buffers,
            "step_period": step_period,
            "cpus_per_robot": cpus_per_robot,
            "buffer_prefix": buffer_prefix,
            "ray": ray,
        }
        save.parent.mkdir(parents=True, exist_ok=True)
        save.write_text(json.dumps({"setup": setup} | res, indent=1))
        typer.echo(f"-> {save}")


def fleet_load_lines(load: dict[str, Any] | None, check: dict[str, Any] | None) -> str:
    """The fleet's load on the memory and the buffers' check, as `scorecard fleet run` prints them."""
    lines = []
    if load:
        lines.append(
            f"memory load: {load['query_requests']} queries, p50 "
            f"{load['query_ms_p50']:.1f} ms, p99 {load['query_ms_p99']:.1f} ms; "
            f"{load['store_requests']} stores"
            + (
                f", p50 {load['store_ms_p50']:.1f} ms, p99 {load['store_ms_p99']:.1f} ms"
                if load["store_requests"]
                else ""
            )
            + (
                f"; {load['query_requests_per_s']:.0f} queries/s, "
                f"{load['store_requests_per_s']:.2f} stores/s over {load['span_s']:.0f} s"
                f" ({load['fleet_query_requests_per_s']:.0f} queries/s, "
                f"{load['fleet_store_requests_per_s']:.2f} stores/s while all play)"
                if load["span_s"]
                else ""
            )
        )
    if check:
        lines.append(
            f"buffers checked: {check['entries']} entries of {check['episodes_stored']} "
            f"stored episodes ({check['stores_replayed']} stores replayed); entries "
            f"{check['entries_missing']} missing, {check['entries_unexpected']} "
            f"unexpected, {check['entries_evicted']} evicted (FIFO); "
            f"{check['episodes_mismatched']} episodes mismatched"
        )
    return "\n".join(lines)


@app.command("compare")
def compare_arms(
    checkpoint: Path = Checkpoint,
    agents: int = Agents,
    episodes: int = Episodes,
    episode_set: EpisodeSet = FleetSet,
    memory: str = ServeMemory,
    buffer_mode: FleetBufferMode = BufferMode,
    labels: Labels = OnlineLabels,
    envs: int = Envs,
    block: int | None = typer.Option(None, min=1, help="Episodes per point of the curve (default agents x envs)."),
    control: Control | None = typer.Option(
        None,
        help="The no-online-memory arm (default: the "
        "buffer the other arms start from, read-only: context0 "
        "for online, trained for both).",
    ),
    out: Path = ResultsDir,
    json_: bool = typer.Option(
        False, "--json", help="Print the JSON summary (set-up, curve, paired differences) instead of markdown."
    ),
    ray: str | None = RayAddress,
    progress: bool = ProgressFlag,
) -> None:
    """The same robots on the same episodes three times: one shared buffer, one buffer per robot
    and no online memory; a learning curve against the episode index and paired differences
    (docs/fleet-and-curators.md). Writes fleet_compare.json, .md and .png in --out."""
    from scorecard.studies.fleet_compare import run_fleet_compare
    from scorecard.studies.fleet_report import report_markdown, write_report
    from scorecard.trainer.cluster import ray_session

    _check_shared(memory, ray)
    if episodes < agents:
        raise typer.BadParameter(
            f"{episodes} episodes cannot give each of {agents} agents one", param_hint="--episodes"
        )
    with ray_session(ray) as on_ray, episode_bar("fleet arms (shared, own, none)", 3, progress) as on_arm:
        payload = run_fleet_compare(
            str(checkpoint),
            agents,
            episodes,
            episode_set,
            memory,
            buffer_mode,
            labels,
            envs,
            block,
            control,
            ray_actors=on_ray,
            on_arm=on_arm,
        )
    paths = write_report(payload, out)
    if json_:
        import json

        brief = {k: payload[k] for k in ("setup", "curve", "paired", "summary", "wall_s")}
        typer.echo(json.dumps(brief, indent=1))
    else:
        typer.echo(report_markdown(payload))
        typer.echo(f"-> {paths['json']}, {paths['md']}, {paths['png']}")


@app.command()
def pool(
    runs: list[Path] = typer.Argument(
        ...,
        exists=True,
        dir_okay=False,
        help="Saved `fleet compare` runs of several checkpoints (seeds) on "
        "the same episodes: their fleet_compare.json or .json.gz.",
    ),
    out: Path = ResultsDir,
) -> None:
    """Pool saved comparisons over seeds without playing anything: pairs within each run, every
    run's episodes of a block in one point of the curve; writes fleet_compare_pooled.json, .md
    and .png in --out."""
    from scorecard.studies.fleet_report import load_payload, pool_payloads, report_markdown, write_report

    try:
        payload = pool_payloads([load_payload(p) for p in runs], [str(p) for p in runs])
    except (ValueError, OSError) as exc:  # not a comparison, not JSON, a broken gzip
        raise typer.BadParameter(str(exc), param_hint="RUNS") from exc
    written = write_report(payload, out, name="fleet_compare_pooled")
    typer.echo(report_markdown(payload))
    typer.echo(f"-> {written['json']}, {written['md']}, {written['png']}")
