"""`scorecard train | eval | compare | outcomes | plot | table1 | reproduce | fleet`: the agent's
training and evaluation commands, mounted at the top level of the tree (src/scorecard/cli/main.py).

torch and the simulator are imported inside each command, so that mounting these costs
`scorecard --help` nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from scorecard.cli.models import DEMO_MEMORY_AGENT
from scorecard.cli.progress import ProgressFlag, episode_bar

DEFAULT_MODEL = Path("models/navigator/model.pt")  # the paper-faithful release (`scorecard models`)

app = typer.Typer(help="PPO-GRU navigation agent: training, evaluation, learning curves.",
                  no_args_is_help=True, pretty_exceptions_show_locals=False)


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
    cfg = load_config(config, overrides)
    res = run_training(cfg, resume=resume, show_progress=progress)
    typer.echo(f"{res.global_step} steps in {res.wall_time / 60:.1f} min -> {res.run_dir}")


RayAddress = typer.Option(None, "--ray", help="Run on Ray: the cluster's head host:port, "
                          "auto (RAY_ADDRESS or a cluster on this machine), or local (start "
                          "one here); see docs/cluster.md.")


def _connect_ray(address: str | None) -> bool:
    if address is None:
        return False
    from scorecard.trainer.cluster import connect

    return connect(None if address == "local" else address)


def _disconnect_ray(started: bool) -> None:
    if started:
        from scorecard.trainer.cluster import disconnect

        disconnect(started)


def _sharded_job(job: Any, workers: int) -> dict[str, Any]:
    """A memory agent's evaluation split by episode over Ray actors, merged in set order."""
    from scorecard.trainer.evaluate import summarize
    from scorecard.trainer.memory.evaluate import run_job
    from scorecard.trainer.ray_jobs import interleave, run_calls

    parts = run_calls(run_job, [(job.model_copy(update={"shard": (i, workers)}),) for i in range(workers)])
    records = interleave([p["records"] for p in parts])
    return {"job": job.model_dump(), "summary": summarize(records), "records": records,
            "memory": {"shards": [p["memory"] for p in parts]},
            "global_step": parts[0]["global_step"], "ray": {"workers": workers,
                                                            "nodes": [p["node"] for p in parts]}}


@app.command("eval")
def eval_(
    checkpoint: Path = typer.Argument(DEFAULT_MODEL, exists=True,
                                      help="A checkpoint (model.pt); default: the paper-faithful release model."),
    episode_set: str = typer.Option("id", "--episode-set", "-e", help="Episode set: id, ood or nocrowd."),
    episodes: int | None = typer.Option(None, help="First N episodes of the set (default: 200)."),
    envs: int = typer.Option(8, help="Parallel worlds."),
    deterministic: bool = typer.Option(True, "--deterministic/--sample", help="Greedy or sampled actions."),
    seed: int = typer.Option(0, help="Seed of the sampled actions (--sample)."),
    set_seed: int = typer.Option(0, min=0, help="Seed of the episode set: 0 is the standard "
                                 "list of episodes, another seed draws another list of the set."),
    out: Path = typer.Option(Path("results/eval"), help="Output directory."),
    gifs: int = typer.Option(0, help="Render the first N episodes to GIF."),
    setting: str | None = typer.Option(None, help="Memory agents: context0, trained, online "
                                       "or both (default: trained)."),
    memory: str = typer.Option("memory://", "--memory", "-m", envvar="SCORECARD_MEMORY",
                               help="Memory address for the memory settings."),
    labels: str = typer.Option("rule", help="Online labels: rule, value or sign_return."),
    set_sampling: str = typer.Option("standard", help="standard: the benchmark's maps and "
                                     "start/goal pairs; config: the checkpoint's own sampling "
                                     "(e.g. its long-pairs curriculum)."),
    sim_threads: int = typer.Option(1, min=1, help="Simulator kernel threads; more than 1 "
                                    "only pays on an otherwise idle machine."),
    ray: str | None = RayAddress,
    workers: int = typer.Option(2, min=1, help="With --ray: actors the episodes are split over."),
    progress: bool = ProgressFlag,
) -> None:
    """Evaluate a checkpoint on a fixed episode set; JSON + markdown with 95% CIs."""
    if set_sampling not in ("standard", "config"):
        raise typer.BadParameter("choose standard or config", param_hint="--set-sampling")
    from scorecard.trainer.checkpoint import load_checkpoint
    from scorecard.trainer.evaluate import evaluate_checkpoint, markdown_table, write_results

    has_memory = bool(load_checkpoint(checkpoint)["config"].get("memory", {}).get("enabled"))
    if not has_memory and setting not in (None, "baseline"):
        raise typer.BadParameter("this checkpoint has no memory", param_hint="--setting")
    if has_memory and set_sampling != "standard":
        raise typer.BadParameter("memory agents are evaluated on the standard sets only",
                                 param_hint="--set-sampling")
    if ray is not None and has_memory and (setting or "trained") in ("online", "both"):
        raise typer.BadParameter("an online buffer is filled in episode order by one agent; "
                                 "split over actors it is a fleet (scorecard fleet --ray)",
                                 param_hint="--ray")
    if ray is not None and set_seed != 0 and not has_memory:
        raise typer.BadParameter("Ray shards play the standard episode list only",
                                 param_hint="--set-seed")
    started = _connect_ray(ray)
    try:
        # Ray actors hand their records back at the end: a bar only for episodes played here.
        with episode_bar(f"eval@{episode_set}", episodes or 200, progress and ray is None) as on_episode:
            if has_memory:
                from scorecard.trainer.memory.evaluate import EvalJob, run_job
                from scorecard.trainer.memory.online import OnlineConfig

                job = EvalJob(checkpoint=str(checkpoint), setting=setting or "trained",  # type: ignore[arg-type]
                              episode_set=episode_set, episodes=episodes or 200, envs=envs,
                              set_seed=set_seed, memory=memory, online=OnlineConfig(labels=labels))  # type: ignore[arg-type]
                res = (run_job(job, on_episode=on_episode) if ray is None
                       else _sharded_job(job, workers))
                name = f"{checkpoint.parent.name}@{episode_set}:{job.setting}"
                table = markdown_table({name: res["summary"]})
                write_results(out, f"{episode_set}-{job.setting}", res, table)
            else:
                table = evaluate_checkpoint(checkpoint, episode_set, episodes, envs, deterministic,
                                            seed, out, gifs, standard_set=set_sampling == "standard",
                                            sim_threads=sim_threads,
                                            ray_workers=workers if ray is not None else None,
                                            on_episode=on_episode, set_seed=set_seed)
    finally:
        _disconnect_ray(started)
    typer.echo(table)


@app.command()
def outcomes(
    results: list[Path] = typer.Argument(..., exists=True, dir_okay=False,
                                         help="JSON files written by `scorecard eval`."),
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
    metric: list[str] = typer.Option([], "--metric", help="Metrics to compare: any numeric field of the "
                                     "records, e.g. steps (default: success, spl, sct, human_collisions, "
                                     "env_collisions, time_s)."),
    resamples: int = typer.Option(2000, min=100, help="Bootstrap resamples for the ratio's interval."),
    names: str = typer.Option("", help="Column names FIRST,SECOND (default: the baseline's name or the "
                              "checkpoint's folder)."),
    by_outcome: bool = typer.Option(False, help="Also split each metric's difference by which of the two "
                                    "succeeded."),
    also: list[Path] = typer.Option([], "--also", exists=True, dir_okay=False,
                                    help="More runs of FIRST's recipe (other seeds) on the same episodes: "
                                    "FIRST's value per episode becomes the mean over all its files."),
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
        raise typer.BadParameter("--by-outcome splits by which policy succeeded, and a mean over runs "
                                 "has no single outcome per episode: compare one run at a time",
                                 param_hint="--by-outcome")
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


def _label(payload: dict, path: Path) -> str:
    """A column name for a results file: the baseline's name, the folder of the checkpoint that
    the results sit under (RUN/results/seedK/id.json), or the checkpoint's folder when evaluated."""
    if isinstance(payload.get("policy"), str):
        return payload["policy"]
    for run in path.resolve().parents[1:3]:  # copied runs keep a stale checkpoint path
        if (run / "model.pt").exists():
            return run.name
    if isinstance(payload.get("checkpoint"), str):
        return Path(payload["checkpoint"]).parent.name or path.stem
    return path.stem


def _read_results(path: Path, hint: str) -> dict:
    """A results JSON with per-episode records, or a BadParameter that says what is wrong."""
    import json

    try:
        payload = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise typer.BadParameter(f"{path} is not JSON: {exc}", param_hint=hint) from exc
    if not isinstance(payload, dict) or not isinstance(payload.get("records"), list):
        raise typer.BadParameter(f"{path} has no per-episode records (not `scorecard eval` or "
                                 "`scorecard sim baselines --records-dir` output)", param_hint=hint)
    return payload


@app.command()
def plot(
    run_dirs: list[Path] = typer.Argument(..., help="One or more run directories."),
    out: Path = typer.Option(Path("learning_curves.png"), help="PNG to write."),
    window: int = typer.Option(5, help="Moving-average window (updates)."),
) -> None:
    """Draw learning curves (return, SR, collisions, losses) from scalars.csv to PNG."""
    from scorecard.trainer.plots import plot_runs

    typer.echo(str(plot_runs(list(run_dirs), out, window=window)))


@app.command()
def table1(
    checkpoint: Path = typer.Argument(DEFAULT_MODEL, exists=True,
                                      help="A checkpoint (model.pt); default: the paper-faithful release model."),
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


MemoryAddress = typer.Option("serve", "--memory", "-m", envvar="SCORECARD_MEMORY",
                             help="Memory address: serve (start a local memory service), "
                             "http://host:port, embedded:PATH or memory://.")


@app.command()
def reproduce(
    mode: str = typer.Option("quick", help="quick (README demo, minutes) or full (all tables)."),
    memory: str = MemoryAddress,
    episodes: int | None = typer.Option(None, help="Episodes per seed and column "
                                        "(default: quick 100, full 500)."),
    seeds: str | None = typer.Option(None, help="Comma-separated seeds (default: quick 1, full 1,2,3)."),
    workers: int = typer.Option(2, min=1, help="Evaluation processes (or, with --ray, actors) "
                                "side by side."),
    out: Path | None = typer.Option(None, help="Output directory (default: results/<mode>)."),
    checkpoints: Path = typer.Option(Path("checkpoints"), help="Where the shipped runs are."),
    progress: bool = typer.Option(True, help="Live progress bar."),
    tables: str | None = typer.Option(None, help="Comma-separated table names, only these "
                                      "(table2, table3, table4, table5, table2_boost, ...)."),
    ray: str | None = RayAddress,
    resume: bool = typer.Option(False, help="Keep the results of evaluations that an earlier "
                                "run left in the output directory (same job, same settings)."),
    set_seed: int = typer.Option(0, min=0, help="Which list of the named sets' episodes: 0 the "
                                 "standard one, another seed other episodes on other maps."),
) -> None:
    """The paper's Tables II-V and the latency figure on our simulator, from the shipped
    checkpoints and trained buffers: markdown, JSON and PNG under results/<mode>/. With --ray
    the evaluations run on the cluster's actors (--workers of them; --memory memory:// or a
    service every node reaches)."""
    from scorecard.studies.reproduce import MODES, check_table_names, reproduce as run

    if mode not in MODES:
        raise typer.BadParameter(f"mode must be one of {sorted(MODES)}", param_hint="--mode")
    names = tuple(t.strip() for t in tables.split(",")) if tables else None
    try:
        check_table_names(names or ())
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--tables") from exc
    seed_tuple = tuple(int(x) for x in seeds.split(",")) if seeds else None
    if ray is not None and memory == "serve":
        raise typer.BadParameter("a service started here listens on loopback only, out of the "
                                 "other nodes' reach: use memory:// or a service's http:// "
                                 "address", param_hint="--memory")
    started = _connect_ray(ray)
    try:
        texts = run(mode, out, memory, episodes, seed_tuple, workers, checkpoints, progress,
                    echo=typer.echo, tables=names, on_ray=ray is not None, resume=resume, set_seed=set_seed)
    finally:
        _disconnect_ray(started)
    for text in texts.values():
        typer.echo(text)


@app.command()
def fleet(
    checkpoint: Path = typer.Argument(DEMO_MEMORY_AGENT, exists=True,
                                      help="A memory agent's checkpoint."),
    agents: int = typer.Option(2, min=1, help="Agents (robots) sharing one buffer."),
    episodes: int = typer.Option(40, min=1, help="Episodes in all, split across the agents."),
    episode_set: str = typer.Option("ood", "--episode-set", "-e", help="Episode set: id, ood or nocrowd."),
    memory: str = MemoryAddress,
    buffer_mode: str = typer.Option("online", help="online (start empty) or both (start from "
                                    "the checkpoint's trained buffer)."),
    labels: str = typer.Option("rule", help="Online labels: rule, value or sign_return."),
    envs: int = typer.Option(8, help="Parallel worlds per agent."),
    buffers: int = typer.Option(1, min=1, help="Shared buffers the robots are split over (one "
                                "per site: robot i fills buffer i mod n)."),
    step_period: float = typer.Option(0.0, min=0.0, help="Every step of a robot's worlds takes "
                                      "at least this many seconds (robots at a control period)."),
    cpus_per_robot: float = typer.Option(1.0, min=0.01, help="with --ray: CPUs Ray reserves per "
                                         "robot (below 1 for robots that mostly wait)."),
    buffer_prefix: str | None = typer.Option(None, help="Name the shared buffers PREFIX-0 .. "
                                             "PREFIX-(n-1) (one buffer: PREFIX), as sites are "
                                             "named; default: fleet-MODE-<random>. Deleted at "
                                             "the end."),
    save: Path | None = typer.Option(None, dir_okay=False, help="Also write the run's figures "
                                     "(metrics table, buffers, memory load, buffers' check) "
                                     "to this JSON file."),
    ray: str | None = RayAddress,
    compare: bool = typer.Option(False, "--compare", help="compare, on the same episodes, the "
                                 "shared buffer, one buffer per robot and no online memory: a "
                                 "learning curve against the episode index, and paired differences"),
    block: int | None = typer.Option(None, min=1, help="with --compare: episodes per point of the "
                                     "curve (default agents x envs)"),
    control: str | None = typer.Option(None, help="with --compare: the no-online-memory arm, "
                                       "context0 or trained (default: the buffer the other arms "
                                       "start from, read-only: context0 for online, trained for both)"),
    out: Path = typer.Option(Path("results/fleet_compare"), help="with --compare: where "
                             "fleet_compare.json, .md and .png go"),
    json_: bool = typer.Option(False, "--json", help="with --compare: print the JSON summary "
                               "(set-up, curve, paired differences) instead of markdown"),
    pool: list[Path] | None = typer.Option(None, "--pool", exists=True, dir_okay=False,
                                           help="instead of running: pool saved --compare runs "
                                           "of several checkpoints (seeds) on the same episodes, "
                                           "their fleet_compare.json or .json.gz, once per run; "
                                           "writes fleet_compare_pooled.json, .md and .png in --out"),
    progress: bool = ProgressFlag,
) -> None:
    """Several agents filling and reading one online buffer; per-agent and fleet metrics.
    With --ray every agent is a Ray actor; they reach the buffer over HTTP. With --compare,
    the same robots also play the same episodes each with its own buffer and without online
    memory (see docs/fleet-and-curators.md); --pool pools such comparisons over seeds."""
    if pool:
        if compare or ray is not None or block is not None or control is not None or json_:
            raise typer.BadParameter("--pool runs nothing: it takes no --compare, --ray, "
                                     "--block, --control or --json", param_hint="--pool")
        _pool_fleet_comparisons(pool, out)
        return
    from scorecard.trainer.memory.fleet import run_fleet

    if buffer_mode not in ("online", "both"):
        raise typer.BadParameter("online or both", param_hint="--buffer-mode")
    if ray is not None and not memory.startswith(("serve", "http://", "https://")):
        raise typer.BadParameter("Ray actors share a buffer over HTTP only: serve or "
                                 "http://host:port", param_hint="--memory")
    if control not in (None, "context0", "trained"):
        raise typer.BadParameter("context0 or trained", param_hint="--control")
    if not compare and (block is not None or control is not None or json_):
        raise typer.BadParameter("--block, --control and --json go with --compare")
    if compare and (buffers != 1 or step_period or save is not None or buffer_prefix):
        raise typer.BadParameter("--buffers, --step-period, --buffer-prefix and --save run a fleet, not a "
                                 "--compare (which writes its files in --out)")
    if buffers > agents:
        raise typer.BadParameter(f"{buffers} buffers for {agents} agents", param_hint="--buffers")
    if compare and episodes < agents:
        raise typer.BadParameter(f"{episodes} episodes cannot give each of {agents} agents one",
                                 param_hint="--episodes")
    started = _connect_ray(ray)
    try:
        if compare:
            from scorecard.studies.fleet_compare import run_fleet_compare
            from scorecard.studies.fleet_report import report_markdown, write_report

            with episode_bar("fleet arms (shared, own, none)", 3, progress) as on_arm:
                payload = run_fleet_compare(str(checkpoint), agents, episodes, episode_set, memory,
                                            buffer_mode, labels, envs, block, control,  # type: ignore[arg-type]
                                            ray_actors=ray is not None, on_arm=on_arm)
            paths = write_report(payload, out)
            if json_:
                import json

                brief = {k: payload[k] for k in ("setup", "curve", "paired", "summary", "wall_s")}
                typer.echo(json.dumps(brief, indent=1))
            else:
                typer.echo(report_markdown(payload))
                typer.echo(f"-> {paths['json']}, {paths['md']}, {paths['png']}")
            return
        res = run_fleet(str(checkpoint), agents, episodes, episode_set, memory, buffer_mode,  # type: ignore[arg-type]
                        labels, envs, ray_actors=ray is not None, buffers=buffers,
                        step_period=step_period, cpus_per_robot=cpus_per_robot,
                        buffer_prefix=buffer_prefix)
    finally:
        _disconnect_ray(started)
    typer.echo(f"fleet of {agents} on {res['address']}, {res['wall_s']:.0f} s\n")
    typer.echo(res["table"])
    for b in res["buffers"]:
        typer.echo(f"buffer {b['name']}: {b['size']} entries, {b['inserted_total']} inserted, "
                   f"{b['queries_total']} queries; by agent: {b['by_agent']}")
    typer.echo(fleet_load_lines(res["load"], res["check"]))
    if save is not None:
        import json

        setup = {"checkpoint": str(checkpoint), "agents": agents, "episodes": episodes,
                 "episode_set": episode_set, "buffer_mode": buffer_mode, "labels": labels,
                 "envs": envs, "buffers": buffers, "step_period": step_period,
                 "cpus_per_robot": cpus_per_robot, "buffer_prefix": buffer_prefix, "ray": ray}
        save.parent.mkdir(parents=True, exist_ok=True)
        save.write_text(json.dumps({"setup": setup} | res, indent=1))
        typer.echo(f"-> {save}")


def fleet_load_lines(load: dict | None, check: dict | None) -> str:
    """The fleet's load on the memory and the buffers' check, as `scorecard fleet` prints them."""
    lines = []
    if load:
        lines.append(f"memory load: {load['query_requests']} queries, p50 "
                     f"{load['query_ms_p50']:.1f} ms, p99 {load['query_ms_p99']:.1f} ms; "
                     f"{load['store_requests']} stores"
                     + (f", p50 {load['store_ms_p50']:.1f} ms, p99 {load['store_ms_p99']:.1f} ms"
                        if load["store_requests"] else "")
                     + (f"; {load['query_requests_per_s']:.0f} queries/s, "
                        f"{load['store_requests_per_s']:.2f} stores/s over {load['span_s']:.0f} s"
                        f" ({load['fleet_query_requests_per_s']:.0f} queries/s, "
                        f"{load['fleet_store_requests_per_s']:.2f} stores/s while all play)"
                        if load["span_s"] else ""))
    if check:
        lines.append(f"buffers checked: {check['entries']} entries of {check['episodes_stored']} "
                     f"stored episodes ({check['stores_replayed']} stores replayed); entries "
                     f"{check['entries_missing']} missing, {check['entries_unexpected']} "
                     f"unexpected, {check['entries_evicted']} evicted (FIFO); "
                     f"{check['episodes_mismatched']} episodes mismatched")
    return "\n".join(lines)


def _pool_fleet_comparisons(paths: list[Path], out: Path) -> None:
    from scorecard.studies.fleet_report import load_payload, pool_payloads, report_markdown, write_report

    try:
        payload = pool_payloads([load_payload(p) for p in paths], [str(p) for p in paths])
    except (ValueError, OSError) as exc:  # not a comparison, not JSON, a broken gzip
        raise typer.BadParameter(str(exc), param_hint="--pool") from exc
    written = write_report(payload, out, name="fleet_compare_pooled")
    typer.echo(report_markdown(payload))
    typer.echo(f"-> {written['json']}, {written['md']}, {written['png']}")


@app.command("curate-effect")
def curate_effect(
    checkpoint: Path = typer.Argument(DEMO_MEMORY_AGENT, exists=True,
                                      help="A memory agent's checkpoint, with its trained buffer."),
    episode_set: str = typer.Option("id", "--episode-set", "-e", help="Episode set: id, ood or nocrowd."),
    episodes: int = typer.Option(16, min=1, help="episodes recorded, and played again relabelled"),
    envs: int = typer.Option(8, min=1, help="parallel worlds"),
    memory: str = MemoryAddress,
    near: float = typer.Option(1.0, help="the situation: nearest observed person within this "
                               "distance (m, centre to centre)"),
    select: str = typer.Option("retrieved", help="retrieved: the entries the situation's queries "
                               "retrieved; scene: the entries whose own scene has a person that near"),
    q: float = typer.Option(-1.0, help="the curator's label for them, in [-1, 1]"),
    replay_restored: bool = typer.Option(True, help="play the episodes once more after restoring"),
    out: Path = typer.Option(Path("results/curate_effect"), help="where curate_effect.json and .md go"),
    json_: bool = typer.Option(False, "--json", help="print the JSON payload (without the "
                               "per-episode records) instead of markdown"),
) -> None:
    """A curator relabels (q = -1 by default) the entries retrieved passing close to people, through
    the service's relabel call; the agent's greedy choices at the same states before and after
    (how often, which direction), the same episodes replayed, then the labels restored (the
    choices must come back exactly). JSON + markdown with 95% intervals."""
    import json

    from scorecard.studies.curate_effect import curate_effect as run, curate_markdown
    from scorecard.trainer.evaluate import write_results

    if select not in ("retrieved", "scene"):
        raise typer.BadParameter("retrieved or scene", param_hint="--select")
    if not -1.0 <= q <= 1.0:
        raise typer.BadParameter(f"a label lies in [-1, 1], got {q}", param_hint="--q")
    if near <= 0:
        raise typer.BadParameter(f"a distance in metres above 0, got {near}", param_hint="--near")
    payload = run(str(checkpoint), episode_set, episodes, envs, memory, near, select, q,  # type: ignore[arg-type]
                  replay_restored)
    text = curate_markdown(payload)
    write_results(out, "curate_effect", payload, text)
    brief = {k: v for k, v in payload.items() if k != "records"}  # the records stay in the file
    typer.echo(json.dumps(brief, indent=1) if json_ else text)


if __name__ == "__main__":
    app()
