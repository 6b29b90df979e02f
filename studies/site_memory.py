"""Site memory: does a fleet learn a building's hidden hazards through its shared buffer?

The questions, each a command writing its result files under results/site_memory/:

  neighbours  Does retrieval find an entry's own place? A memory agent's fleet plays site
              deployments with a buffer per site; for every stored entry, its top-5 neighbours
              from other episodes under three retrievals: keys alone over all sites pooled, keys
              within the site's buffer, and the site buffer's near filter (2 m). The design is
              kept if >= 80% of the top-5 lie on the same site within 2 m.
  deploy      A fleet of robots on sites it has never seen, round by round (each robot one episode
              per round), online buffers empty at the start. Arms on the same episodes: shared
              buffer, own buffer per robot, context = 0, and the control fine-tune without
              memory; per round SR, human and glass collisions; shared and own against context = 0
              from round 3 on, memory seed s against seed s, with intervals over seeds and episodes.
  curators    After the fleet's first rounds on a site (a survey), a curator labels the entries
              stored near the site's active doors -1; the next round is played from the buffer as
              surveyed, curated, and curated then restored, on the same episodes.
  standard    Does the site-memory agent keep its control's skill on the standard sets (plain
              maps, no site facts, every episode on a new map)? The memory agent with an online
              buffer and with context = 0 against the control, seed s against seed s, paired on
              the same episodes of `id` and `ood`, with intervals over seeds and episodes.
  influence   Where on a site does the memory move the agent? The shared arm played again with
              every decision recorded: how often m_hat changes the greedy action, and the label
              of what the near query found, at the active doors and elsewhere, round by round.

    .venv/bin/python studies/site_memory.py neighbours --checkpoint checkpoints/memory_signal/seed1/model.pt
    .venv/bin/python studies/site_memory.py deploy --seeds 1,2,3 --deployments 6 --set site-ood
    .venv/bin/python studies/site_memory.py deploy --from-json results/site_memory/deploy-site-ood.json.gz
    .venv/bin/python studies/site_memory.py deploy --seeds 1,2,3 --deployments 6 --set site-ood --labels event \
        --reuse results/site_memory/deploy-site-ood.json.gz
    .venv/bin/python studies/site_memory.py curators --seeds 1,2,3 --deployments 6 --set site-ood
    .venv/bin/python studies/site_memory.py standard --seeds 1,2,3 --episodes 100
    .venv/bin/python studies/site_memory.py standard --from-json results/site_memory/standard.json.gz
    .venv/bin/python studies/site_memory.py influence --seeds 1,2,3 --deployments 6 --set site-ood --curate-doors \
        --against results/site_memory/deploy-site-ood.json.gz
"""

from __future__ import annotations

import gzip
import json
import platform
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from functools import partial
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import typer

from scorecard.cli.options import Labels
from scorecard.trainer.rundir import RunDir

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "site_memory"
MEMORY_RUN = str(RunDir("checkpoints/site_memory/seed{seed}").model)
CONTROL_RUN = str(RunDir("checkpoints/site_control/seed{seed}").model)
FROM_ROUND = 3

app = typer.Typer(add_completion=False, no_args_is_help=True, help=__doc__.split("\n\n")[0])


def _play_all(
    fn: Callable[[dict[str, Any]], dict[str, Any]], jobs: list[dict[str, Any]], workers: int
) -> dict[str, dict[str, Any]]:
    """`fn(job)` for every job in `workers` spawned processes: results by the job's label, each
    said with its wall time as it finishes."""
    results: dict[str, dict[str, Any]] = {}
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(fn, job): job["label"] for job in jobs}
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
            typer.echo(f"{futures[fut]}: {results[futures[fut]]['wall_s']:.0f} s")
    return results


def _run(job_dict: dict[str, Any]) -> dict[str, Any]:
    from scorecard.trainer.memory.site_deploy import SiteJob, run_site_job

    start = time.time()
    result = run_site_job(SiteJob.model_validate(job_dict))
    result["wall_s"] = time.time() - start
    return result


@app.command()
def neighbours(
    checkpoint: str = typer.Option(str(RunDir("checkpoints/memory_signal/seed1").model)),
    episode_set: str = typer.Option("site-ood", "--set"),
    deployments: int = 6,
    radius: float = 2.0,
    out: Path = OUT,
) -> None:
    """The neighbour measurement that decides the retrieval (the gate before training)."""
    from scorecard.studies.site_neighbours import site_neighbours

    job = {
        "checkpoint": checkpoint,
        "arm": "shared",
        "episode_set": episode_set,
        "deployments": deployments,
        "site_radius": radius,
        "keep_entries": True,
    }
    result = _run(job)
    found = site_neighbours(result["entries"], k=5, radius=radius)
    payload = {
        "command": "studies/site_memory.py neighbours " + f"--checkpoint {checkpoint} --set {episode_set} "
        f"--deployments {deployments} --radius {radius}",
        "job": job,
        "wall_s": result["wall_s"],
        "machine": platform.platform(),
        "neighbours": found,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "neighbours.json").write_text(json.dumps(payload, indent=1))
    (out / "neighbours.md").write_text(neighbours_markdown(payload))
    typer.echo(neighbours_markdown(payload))


def neighbours_markdown(payload: dict[str, Any]) -> str:
    n = payload["neighbours"]
    rows = [
        ("keys alone, every site in one buffer", n["pooled_keys"]),
        ("keys alone, a buffer per site", n["site_buffer_keys"]),
        (f"a buffer per site, near filter {n['radius']:g} m", n["site_buffer_near"]),
    ]
    lines = [
        f"# `{payload['command']}`",
        "",
        f"{n['entries']} entries of {n['sites']} sites; for each, its top-{n['k']} neighbours from other "
        f"episodes. Chance of a same-site entry lying within {n['radius']:g} m: "
        f"{n['chance_within_radius'] * 100:.1f}%.",
        "",
        f"| retrieval | on the same site | same site, within {n['radius']:g} m | neighbours found (mean) | "
        f"queries finding any | finding all {n['k']} |",
        "|---|---|---|---|---|---|",
    ]
    for name, m in rows:
        lines.append(
            f"| {name} | {m['same_site'] * 100:.1f}% | {m['same_site_within_radius'] * 100:.1f}% | "
            f"{m['mean_found']:.2f} | {m['found_any'] * 100:.1f}% | {m['found_k'] * 100:.1f}% |"
        )
    return "\n".join(lines) + "\n"


@app.command()
def deploy(
    seeds: str = "1,2,3",
    deployments: int = 6,
    episode_set: str = typer.Option("site-ood", "--set"),
    memory_run: str = MEMORY_RUN,
    control_run: str = CONTROL_RUN,
    radius: float = 2.0,
    workers: int = 2,
    arms: str = "shared,own,context0,control",
    out: Path = OUT,
    labels: Labels = typer.Option(
        "rule",
        help="Online labels of the arms that fill a buffer "
        "(shared, own); other than rule, the files are named "
        "deploy-<set>-<labels>.",
    ),
    from_json: Path | None = typer.Option(None, "--from-json", help="Report a saved run again."),
    reuse: list[Path] = typer.Option(
        [], help="Saved runs whose arm/seed runs of the same job are kept instead of played again (repeatable)."
    ),
) -> None:
    """The fleet's deployment on unseen sites, every arm and seed on the same episodes."""
    if from_json is not None:
        payload = json.loads(gzip.decompress(from_json.read_bytes()))
    else:
        seed_list = [int(s) for s in seeds.split(",")]
        jobs = [
            deploy_job(
                arm, s, episode_set, deployments, radius, labels, control_run if arm == "control" else memory_run
            )
            for s in seed_list
            for arm in arms.split(",")
        ]
        start = time.time()
        results: dict[str, dict[str, Any]] = {}
        for path in reuse:
            saved = json.loads(gzip.decompress(path.read_bytes()))["runs"]
            for job in jobs:
                run = saved.get(job["label"])
                if run is not None and same_job(run["job"], job):
                    results.setdefault(job["label"], run)
        todo = [job for job in jobs if job["label"] not in results]
        typer.echo(f"{len(jobs)} runs, {len(jobs) - len(todo)} kept from {', '.join(map(str, reuse)) or 'none'}")
        results |= _play_all(_run, todo, workers)
        payload = {
            "command": f"studies/site_memory.py deploy --seeds {seeds} --deployments {deployments} "
            f"--set {episode_set} --radius {radius} --arms {arms}"
            + (f" --labels {labels}" if labels != "rule" else "")
            + "".join(f" --reuse {Path(p).name}" for p in reuse),
            "kept": sorted(set(results) - {job["label"] for job in todo}),
            "memory_run": memory_run,
            "control_run": control_run,
            "seeds": seed_list,
            "episode_set": episode_set,
            "deployments": deployments,
            "radius": radius,
            "labels": labels,
            "arms": arms.split(","),
            "machine": platform.platform(),
            "wall_s": time.time() - start,
            "runs": {
                label: {"job": r["job"], "wall_s": r["wall_s"], "records": r["records"]}
                | ({"stored": stored_labels(r["entries"])} if r["job"]["keep_entries"] else {})
                for label, r in sorted(results.items())
            },
        }
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{deploy_stem(payload)}.json.gz").write_bytes(gzip.compress(json.dumps(payload).encode()))
    text = deploy_report(payload, out)
    (out / f"{deploy_stem(payload)}.md").write_text(text)
    typer.echo(text)


def deploy_job(
    arm: str, seed: int, episode_set: str, deployments: int, radius: float, labels: str, checkpoint: str
) -> dict[str, Any]:
    """One arm/seed run of `deploy` as a SiteJob's fields. The online labels are a field of the
    arms that fill a buffer only (which keep their entries, to count the labels they stored):
    context = 0 and the control store nothing, so their runs are the same job under any labels
    (and `--reuse` keeps them)."""
    job: dict[str, Any] = {
        "checkpoint": checkpoint.format(seed=seed),
        "arm": arm,
        "episode_set": episode_set,
        "deployments": deployments,
        "site_radius": radius,
        "label": f"{arm}/seed{seed}",
    }
    if arm in ("shared", "own"):
        job |= {"online": {"labels": labels}, "keep_entries": True}
    return job


def stored_labels(entries: list[dict[str, Any]]) -> dict[str, int]:
    """How many entries a run's buffers held at each site's end, and how many were labelled -1."""
    return {"entries": len(entries), "negative": sum(e["q"] < 0 for e in entries)}


def same_job(saved: dict[str, Any], job: dict[str, Any]) -> bool:
    """Whether a saved run (its SiteJob, dumped) played `job`: the same fields, the online
    labelling compared as whole configs (a saved dump holds every field, defaults included)."""
    from scorecard.trainer.memory.online import OnlineConfig

    if "online" in job and (
        saved.get("online") is None
        or OnlineConfig.model_validate(saved["online"]) != OnlineConfig.model_validate(job["online"])
    ):
        return False
    return all(saved.get(k) == v for k, v in job.items() if k != "online")


def deploy_stem(payload: dict[str, Any]) -> str:
    """deploy-<set>, or deploy-<set>-<labels> for online labels other than the rule."""
    labels = payload.get("labels", "rule")
    return f"deploy-{payload['episode_set']}" + (f"-{labels}" if labels != "rule" else "")


LABEL_TEXT = {
    "rule": "-1 for a human collision at t_n or a failed episode, +1 otherwise",
    "event": "-1 where the robot hit a person or the environment at the stored decision "
    "t_n - k or within {event_steps} steps after it, +1 otherwise, whatever the outcome",
    "value": "tanh(V_t)",
    "sign_return": "the episode's outcome, +1 or -1",
}


def label_text(payload: dict[str, Any]) -> str:
    """The online labelling of a run's buffer arms, in words, with its window as the jobs ran it."""
    from scorecard.trainer.memory.online import OnlineConfig

    online = [
        OnlineConfig.model_validate(run["job"]["online"])
        for run in payload["runs"].values()
        if run["job"]["arm"] in ("shared", "own")
    ]
    steps = sorted({c.event_steps for c in online})
    return LABEL_TEXT[payload["labels"]].format(event_steps=", ".join(map(str, steps)))


STANDARD_ARMS = {"online": ("memory", "online"), "context0": ("memory", "context0"), "control": ("control", "baseline")}


def _evaluate(job_dict: dict[str, Any]) -> dict[str, Any]:
    from scorecard.trainer.memory.evaluate import EvalJob, run_job

    start = time.time()
    result = run_job(EvalJob.model_validate(job_dict))
    return {"job": result["job"], "records": result["records"], "wall_s": time.time() - start}


@app.command()
def standard(
    seeds: str = "1,2,3",
    episodes: int = 100,
    sets: str = "id,ood",
    envs: int = 8,
    memory_run: str = MEMORY_RUN,
    control_run: str = CONTROL_RUN,
    workers: int = 2,
    out: Path = OUT,
    from_json: Path | None = typer.Option(None, "--from-json", help="Report a saved run again."),
) -> None:
    """The site-memory agent against its control on the standard sets, paired by episode."""
    if from_json is not None:
        payload = json.loads(gzip.decompress(from_json.read_bytes()))
    else:
        seed_list = [int(x) for x in seeds.split(",")]
        jobs = [
            {
                "checkpoint": (memory_run if run == "memory" else control_run).format(seed=seed),
                "setting": setting,
                "episode_set": name,
                "episodes": episodes,
                "envs": envs,
                "label": f"{name}/{arm}/seed{seed}",
            }
            for name in sets.split(",")
            for seed in seed_list
            for arm, (run, setting) in STANDARD_ARMS.items()
        ]
        start = time.time()
        results = _play_all(_evaluate, jobs, workers)
        payload = {
            "command": f"studies/site_memory.py standard --seeds {seeds} --episodes {episodes} "
            f"--sets {sets} --envs {envs}",
            "memory_run": memory_run,
            "control_run": control_run,
            "seeds": seed_list,
            "sets": sets.split(","),
            "episodes": episodes,
            "machine": platform.platform(),
            "wall_s": time.time() - start,
            "runs": dict(sorted(results.items())),
        }
        out.mkdir(parents=True, exist_ok=True)
        (out / "standard.json.gz").write_bytes(gzip.compress(json.dumps(payload).encode()))
    text = standard_report(payload)
    out.mkdir(parents=True, exist_ok=True)
    (out / "standard.md").write_text(text)
    typer.echo(text)


def standard_report(payload: dict[str, Any]) -> str:
    from scorecard.trainer.envs import records_from_dicts
    from scorecard.trainer.stats import format_seed_level, seed_level_difference

    runs = payload["runs"]
    lines = [
        "# Site memory on the standard sets",
        "",
        f"`{payload['command']}`: {payload['memory_run']} against {payload['control_run']}, "
        f"seed s against seed s, {payload['episodes']} episodes of each set, deterministic "
        "actions. Differences over (seed, episode) pairs with the stratified bootstrap 95% "
        "interval (rliable), and per seed with its paired t interval.",
        "",
    ]

    def records(name: str, arm: str) -> dict[int, list[Any]]:
        return {seed: records_from_dicts(runs[f"{name}/{arm}/seed{seed}"]["records"]) for seed in payload["seeds"]}

    for name in payload["sets"]:
        control = records(name, "control")
        for arm in ("online", "context0"):
            rows = [
                seed_level_difference(records(name, arm), control, key)
                for key in ("success", "human_collisions", "env_collisions", "spl")
            ]
            lines += [f"## {name}: {arm} minus control", "", format_seed_level(rows), ""]
    return "\n".join(lines)


def deploy_report(payload: dict[str, Any], out: Path) -> str:
    from scorecard.studies.site_report import (
        ARM_LABELS,
        markdown_rounds,
        per_round,
        plot_rounds,
        round_slope,
        rounds_to_reach,
        seed_level_pairs,
    )
    from scorecard.trainer.stats import format_seed_level

    by_arm: dict[str, dict[int, list[dict[str, Any]]]] = {}
    for label, run in payload["runs"].items():  # labels are "<arm>/seed<seed>"
        arm, seed = label.split("/seed")
        by_arm.setdefault(arm, {})[int(seed)] = run["records"]
    pooled = {arm: [r for s in sorted(runs) for r in runs[s]] for arm, runs in by_arm.items()}
    curves = {arm: per_round(rows) for arm, rows in pooled.items()}
    name, stem = payload["episode_set"], deploy_stem(payload)
    labels = payload.get("labels", "rule")
    plot_rounds(
        curves,
        out / f"{stem}.png",
        f"{name}: {payload['deployments']} sites x seeds {payload['seeds']}, fleet of 4, online buffers "
        "empty at the start" + (f", {labels} labels" if "labels" in payload else ""),
    )
    lines = [
        f"# `{payload['command']}`",
        "",
        f"Memory agents `{payload['memory_run']}`, controls `{payload['control_run']}`, seeds "
        f"{payload['seeds']}; {payload['deployments']} sites of `{name}`, each a fleet of 4 robots over "
        f"its rounds (round r: every robot's r-th episode there); retrieval within {payload['radius']:g} m "
        "on a buffer per site"
        + (f"; online labels `{labels}`: {label_text(payload)}" if "labels" in payload else "")
        + f". The runs took {sum(r['wall_s'] for r in payload['runs'].values()) / 60:.1f} min "
        "of one worker each. Cells: mean [95% CI] over the pooled episodes of every seed.",
        "",
        markdown_rounds(curves),
        "",
        f"![learning curve]({stem}.png)",
        "",
    ]
    stored = {
        arm: [
            run["stored"] for label, run in payload["runs"].items() if label.startswith(f"{arm}/") and "stored" in run
        ]
        for arm in ("shared", "own")
    }
    for arm, counts in stored.items():
        if counts:
            n, neg = sum(c["entries"] for c in counts), sum(c["negative"] for c in counts)
            lines.append(
                f"- {ARM_LABELS[arm]}: {neg} of the {n} entries its buffers held at the sites' ends "
                f"labelled -1 ({neg / max(n, 1) * 100:.1f}%)"
            )
    if any(stored.values()):
        lines.append("")
    for arm in ("shared", "own"):
        if arm in by_arm and "context0" in by_arm:
            rows = seed_level_pairs(by_arm, arm, "context0", FROM_ROUND)
            rel = "; ".join(f"{r['metric']}: {r['relative'] * 100:+.1f}%" for r in rows if r["metric"] != "success")
            lines += [
                f"{ARM_LABELS[arm]} minus context = 0, rounds {FROM_ROUND} on (seed s against seed s, "
                "same episodes; relative change of the means: " + rel + "):",
                "",
                format_seed_level(rows),
                "",
            ]
    if "control" in by_arm and "context0" in by_arm:
        rows = seed_level_pairs(by_arm, "context0", "control", 1)
        lines += ["context = 0 minus control, every round:", "", format_seed_level(rows), ""]
    if "shared" in curves and "own" in curves:
        target = curves["own"][-1]["success"]["mean"]
        reach = rounds_to_reach(curves["shared"], target)
        lines += [
            f"Own buffers' last-round SR: {target * 100:.1f}%; the shared buffer first reaches it in round "
            f"{reach if reach is not None else 'none'} of {len(curves['own'])}.",
            "",
        ]
    for arm in pooled:
        s = round_slope(pooled[arm])
        lines.append(
            f"- {ARM_LABELS.get(arm, arm)}: SR slope over rounds {s['slope'] * 100:+.2f} points per round "
            f"[{s['ci95'][0] * 100:+.2f}, {s['ci95'][1] * 100:+.2f}]"
        )
    return "\n".join(lines) + "\n"


@app.command()
def curators(
    seeds: str = "1,2,3",
    deployments: int = 6,
    episode_set: str = typer.Option("site-ood", "--set"),
    memory_run: str = MEMORY_RUN,
    radius: float = 2.0,
    door_radius: float = 2.0,
    survey_rounds: int = 2,
    workers: int = 2,
    out: Path = OUT,
) -> None:
    """Curators label the entries at a site's active doors before the fleet's next round."""
    seed_list = [int(s) for s in seeds.split(",")]
    start = time.time()
    results: dict[int, dict[str, Any]] = {}
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        futures = {
            pool.submit(
                _curate,
                {
                    "checkpoint": memory_run.format(seed=s),
                    "arm": "shared",
                    "episode_set": episode_set,
                    "deployments": deployments,
                    "site_radius": radius,
                },
                door_radius,
                survey_rounds,
            ): s
            for s in seed_list
        }
        for fut in as_completed(futures):
            results[futures[fut]] = fut.result()
    payload = {
        "command": f"studies/site_memory.py curators --seeds {seeds} --deployments {deployments} "
        f"--set {episode_set} --radius {radius} --door-radius {door_radius} --survey-rounds {survey_rounds}",
        "memory_run": memory_run,
        "seeds": seed_list,
        "wall_s": time.time() - start,
        "machine": platform.platform(),
        "runs": {str(s): results[s] for s in sorted(results)},
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / f"curators-{episode_set}.json.gz").write_bytes(gzip.compress(json.dumps(payload).encode()))
    text = curators_report(payload)
    (out / f"curators-{episode_set}.md").write_text(text)
    typer.echo(text)


def _curate(job_dict: dict[str, Any], door_radius: float, survey_rounds: int) -> dict[str, Any]:
    from scorecard.studies.site_curators import run_curator_job
    from scorecard.trainer.memory.site_deploy import SiteJob

    return run_curator_job(SiteJob.model_validate(job_dict), door_radius, survey_rounds)


def curators_report(payload: dict[str, Any]) -> str:
    from scorecard.studies.site_report import seed_level_pairs
    from scorecard.trainer.stats import format_seed_level

    by_arm: dict[str, dict[int, list[dict[str, Any]]]] = {}
    labelled = 0
    for seed, run in payload["runs"].items():
        labelled += sum(run["labelled"].values())
        for rec in run["records"]:
            by_arm.setdefault(rec["arm"], {}).setdefault(int(seed), []).append(rec)
    lines = [
        f"# `{payload['command']}`",
        "",
        f"Memory agents `{payload['memory_run']}`, seeds {payload['seeds']}; on every site the fleet's first "
        "rounds fill the buffer, then its next round is played from three copies of it. Entries labelled "
        f"-1 by the curator: {labelled} over all seeds and sites. Wall time {payload['wall_s'] / 60:.1f} min.",
        "",
    ]
    for a, b in (("curated", "surveyed"), ("restored", "surveyed")):
        rows = seed_level_pairs(by_arm, a, b, 1)
        lines += [f"{a} minus {b}, the fleet's arrival round:", "", format_seed_level(rows), ""]
    return "\n".join(lines) + "\n"


@app.command()
def influence(
    seeds: str = "1,2,3",
    deployments: int = 6,
    episode_set: str = typer.Option("site-ood", "--set"),
    memory_run: str = MEMORY_RUN,
    radius: float = 2.0,
    door_radius: float = 2.0,
    workers: int = 2,
    labels: Labels = typer.Option(
        "rule", help="The shared buffer's online labels; other than rule, the files are named influence-<set>-<labels>."
    ),
    curate_doors: bool = typer.Option(
        False, help="A curator labels the entries at the active doors -1 after every round (files: ...-curated)."
    ),
    against: Path | None = typer.Option(
        None,
        exists=True,
        dir_okay=False,
        help="A saved `deploy` run of the same sites: this run against its context = 0 and shared arms, paired.",
    ),
    from_json: Path | None = typer.Option(None, "--from-json", help="Report a saved run again."),
    out: Path = OUT,
) -> None:
    """Where the memory moves the shared arm's decisions: at the active doors or elsewhere."""
    if from_json is not None:
        payload = json.loads(from_json.read_text())
    else:
        if against is not None and not against.resolve().is_relative_to(ROOT):
            raise typer.BadParameter(
                "a saved deployment in this repository (results/site_memory/...)", param_hint="--against"
            )
        seed_list = [int(s) for s in seeds.split(",")]
        jobs = [
            {
                "checkpoint": memory_run.format(seed=s),
                "arm": "shared",
                "episode_set": episode_set,
                "deployments": deployments,
                "site_radius": radius,
                "online": {"labels": labels},
                "label": str(s),
            }
            for s in seed_list
        ]
        start = time.time()
        results = _play_all(partial(_influence, door_radius=door_radius, curate_doors=curate_doors), jobs, workers)
        payload = {
            "command": f"studies/site_memory.py influence --seeds {seeds} --deployments {deployments} "
            f"--set {episode_set} --radius {radius} --door-radius {door_radius} --labels {labels}"
            + (" --curate-doors" if curate_doors else "")
            + (f" --against {_relative(against)}" if against else ""),
            "labels": labels,
            "against": None if against is None else _relative(against),
            "memory_run": memory_run,
            "seeds": seed_list,
            "wall_s": time.time() - start,
            "machine": platform.platform(),
            "runs": {label: results[label] for label in sorted(results)},
        }
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{influence_stem(payload)}.json").write_text(json.dumps(payload, indent=1))
    text = influence_report(payload)
    if from_json is None:
        (out / f"{influence_stem(payload)}.md").write_text(text)
    typer.echo(text)


def influence_stem(payload: dict[str, Any]) -> str:
    """influence-<set>, with -<labels> for online labels other than the rule and -curated with
    the door curator."""
    job = next(iter(payload["runs"].values()))["job"]
    labels = job["online"]["labels"]
    curated = next(iter(payload["runs"].values())).get("curate_doors", False)
    return (
        f"influence-{job['episode_set']}" + ("" if labels == "rule" else f"-{labels}") + ("-curated" if curated else "")
    )


def _relative(path: Path) -> str:
    """A path in the repository as the repository names it (no machine's folders in a result file)."""
    return str(path.resolve().relative_to(ROOT))


def _influence(job_dict: dict[str, Any], door_radius: float, curate_doors: bool) -> dict[str, Any]:
    from scorecard.studies.site_influence import run_site_influence
    from scorecard.trainer.memory.site_deploy import SiteJob

    start = time.time()
    result = run_site_influence(SiteJob.model_validate(job_dict), door_radius, curate_doors)
    result["wall_s"] = time.time() - start
    return result


def influence_report(payload: dict[str, Any]) -> str:
    from scorecard.studies.site_influence import influence_table

    rows = {int(s): run["rows"] for s, run in payload["runs"].items()}
    last = max(r["round"] for rs in rows.values() for r in rs)
    groups = [g for g in ([1], list(range(2, FROM_ROUND)), list(range(FROM_ROUND, last + 1))) if g and g[0] <= last]
    run = next(iter(payload["runs"].values()))
    sites = sorted({r["site"] for r in run["rows"]})
    return "\n".join(
        [
            f"# `{payload['command']}`",
            "",
            f"Memory agents `{payload['memory_run']}`, seeds {payload['seeds']}; the shared arm on "
            f"{len(sites)} sites of `{run['job']['episode_set']}` per seed (4 robots, a buffer per site, "
            f"retrieval within {run['job']['site_radius']:g} m, online labels `{run['job']['online']['labels']}`), "
            "every decision recorded. Zone `door`: within "
            f"{run['door_radius']:g} m of an active blind door. Changed: the greedy action with m_hat "
            "against the same step with m_hat = 0. The label columns are over the queries that found an "
            f"entry. Wall time {payload['wall_s'] / 60:.1f} min.",
            "",
            influence_table(rows, groups),
            "",
            *curated_text(payload),
            *against_text(payload),
        ]
    )


def curated_text(payload: dict[str, Any]) -> list[str]:
    counts = {s: sum(run.get("curated", {}).values()) for s, run in payload["runs"].items()}
    if not any(run.get("curate_doors") for run in payload["runs"].values()):
        return []
    per_seed = "; ".join(f"{s}: {n}" for s, n in sorted(counts.items()))
    return [
        "After every round a curator labelled -1 each entry stored within "
        f"{next(iter(payload['runs'].values()))['door_radius']:g} m of an active door: {per_seed} entries "
        "over the seed's sites.",
        "",
    ]


def against_text(payload: dict[str, Any]) -> list[str]:
    """This run against the context = 0 and shared arms of the saved deployment it names, from
    round FROM_ROUND on, memory seed s against seed s on the same episodes."""
    from scorecard.studies.site_report import seed_level_pairs
    from scorecard.trainer.stats import format_seed_level

    if not payload.get("against"):
        return []
    deployed = json.loads(gzip.decompress((ROOT / payload["against"]).read_bytes()))
    deploy_runs, labels = deployed["runs"], deployed.get("labels", "rule")
    seeds = [int(s) for s in payload["runs"]]
    by_arm = {"this run": {int(s): run["records"] for s, run in payload["runs"].items()}}
    for arm in ("context0", "shared"):
        by_arm[arm] = {s: deploy_runs[f"{arm}/seed{s}"]["records"] for s in seeds if f"{arm}/seed{s}" in deploy_runs}
    out = []
    for arm, name in (("context0", "context = 0"), ("shared", f"the shared buffer (labels `{labels}`)")):
        if by_arm[arm]:
            pairs = seed_level_pairs(by_arm, "this run", arm, FROM_ROUND)
            out += [
                f"This run minus {name} of `{payload['against']}`, rounds {FROM_ROUND} on "
                "(seed s against seed s, same episodes):",
                "",
                format_seed_level(pairs),
                "",
            ]
    return out


@app.command()
def ship(
    seed: int = typer.Option(..., help="The memory seed to release."),
    deploy_json: Path = typer.Option(OUT / "deploy-site-ood.json.gz", exists=True, dir_okay=False),
    memory_run: str = MEMORY_RUN,
    to: Path = ROOT / "models" / "site-memory",
) -> None:
    """Write a site-memory seed's release figures to the release folder's results/site.json: its
    own deployment figures (rounds 3 on) read from a saved `deploy` run, what its model card
    states. The weights stay in the seed's run folder, which the card names as `weights`."""
    payload = json.loads(gzip.decompress(deploy_json.read_bytes()))
    run = RunDir.of(ROOT / memory_run.format(seed=seed))
    if not run.model.is_file():
        raise typer.BadParameter(f"no {run.model}", param_hint="--seed / --memory-run")
    summary = release_figures(payload, seed)
    RunDir(to).results.mkdir(parents=True, exist_ok=True)
    (RunDir(to).results / "site.json").write_text(json.dumps(summary, indent=1))
    typer.echo(json.dumps(summary, indent=1))


def release_figures(payload: dict[str, Any], seed: int) -> dict[str, Any]:
    """One seed's arms from round FROM_ROUND on: SR, human and glass collisions per episode, and
    its memory arms against context = 0 and the control, paired on the same episodes."""
    from scorecard.simulator.metrics import paired_difference
    from scorecard.studies.site_report import _as_records, from_round, glass_collisions

    arms = {
        run["job"]["arm"]: from_round(run["records"], FROM_ROUND)
        for label, run in payload["runs"].items()
        if label.endswith(f"/seed{seed}")
    }
    figures: dict[str, Any] = {
        "seed": seed,
        "episode_set": payload["episode_set"],
        "deployments": payload["deployments"],
        "from_round": FROM_ROUND,
        "command": payload["command"],
        "arms": {},
        "paired": {},
    }
    for arm, rows in sorted(arms.items()):
        figures["arms"][arm] = {
            "n": len(rows),
            "success": sum(bool(r["success"]) for r in rows) / len(rows),
            "human_collisions": sum(float(r["human_collisions"]) for r in rows) / len(rows),
            "glass_collisions": sum(glass_collisions(r) for r in rows) / len(rows),
        }
    for a, b in (("shared", "context0"), ("shared", "control"), ("own", "context0")):
        if a in arms and b in arms:
            figures["paired"][f"{a}-{b}"] = {
                key: {
                    k: paired_difference(_as_records(arms[a]), _as_records(arms[b]), key)[k]
                    for k in ("diff_mean", "diff_ci95")
                }
                for key in ("success", "human_collisions")
            }
    return figures


if __name__ == "__main__":
    app()
