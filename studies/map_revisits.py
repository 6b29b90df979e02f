"""Does online memory help a robot that comes back to the same map?

The named sets hold 5 episodes per map, at consecutive positions, so a batch of worlds plays a
map's episodes side by side and an online buffer rarely holds an earlier episode of the map an
episode starts on. Here every set is played in map rounds (`EvalJob.order = "map_rounds"`:
round r holds every map's r-th episode), so a map's later episodes start after its earlier ones
have ended and been stored. The robot sees no map; what it met on earlier visits is the only
thing that can tell it where a route goes.

Two recipes, each a memory agent and its control trained as long without memory:
  pool maps    the headline agents (configs/memory_signal.yaml and configs/continue_baseline.yaml
               from models/navigator): training maps drawn from a pool of 256, episode by episode
  map repeats  the same two fine-tunes with `env.sim.map_repeat=5`: each training world plays 5
               episodes on a map, then a fresh map no other block uses, so remembering a map's
               earlier episodes can pay and learning the maps into the weights cannot

Arms, per recipe, seed and set, on the same episodes: the control; the memory agent with
context = 0; the memory agent with an online buffer (empty at the start, filled as episodes end,
no gradient step) in map rounds; the same in the set's order. Paired differences are pooled over
seeds (memory seed s against control seed s). `--neighbours` also asks whether the buffer's keys
put a map's states together (`same_map_neighbours` of the first seed's online jobs on the first
set, measured on their buffers as they end).

    .venv/bin/python studies/map_revisits.py --train --seeds 1          # train missing runs first
    .venv/bin/python studies/map_revisits.py --seeds 1 --episodes 200 --sets ood,id
    .venv/bin/python studies/map_revisits.py --seeds 1,2 --reuse results/map_revisits/map_revisits.json.gz
    .venv/bin/python studies/map_revisits.py --seeds 1,2 --neighbours --reuse results/map_revisits/map_revisits.json.gz
    .venv/bin/python studies/map_revisits.py --seeds 1,2 --neighbours \
        --from-json results/map_revisits/map_revisits.json.gz

Every result names the command that played it (`played_by`), so a file built in stages with
`--reuse` says which stage played what; `--from-json` plays nothing and writes the tables and the
paired differences again from a file's results (each checked against its records).

The map-repeat runs go to runs/map_repeat/{memory,control}/seedS (not shipped: the tracked tree's
size limit; their training commands are in the JSON). Writes results/map_revisits/map_revisits.md and
.json.gz (every job's summary and per-episode records, to 4 decimals; the paired differences are
computed before rounding).
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from _training import train_missing
from scorecard.trainer.rundir import RunDir

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "map_revisits" / "map_revisits"
INIT = str(RunDir("models/navigator").model)
RUNS = Path("runs/map_repeat")
REPEAT = 5
RECIPES = ("pool maps", "map repeats")
ARMS = ("control", "context0", "online", "online, set order")
# (a, b): a - b, per episode.
PAIRS = (("online", "control"), ("online", "context0"), ("online", "online, set order"), ("context0", "control"))
PAIRED_KEYS = ("success", "human_collisions", "spl")


def checkpoints(recipe: str, seed: int) -> tuple[str, str]:
    """(memory agent, control) of a recipe and seed."""
    if recipe == "pool maps":
        return (
            str(RunDir(f"checkpoints/memory_signal/seed{seed}").model),
            str(RunDir(f"checkpoints/continue_teacher/seed{seed}").model),
        )
    return (str(RunDir(RUNS / "memory" / f"seed{seed}").model), str(RunDir(RUNS / "control" / f"seed{seed}").model))


def train_command(kind: str, seed: int) -> list[str]:
    """A map-repeat run: kind 'memory' or 'control'."""
    config = "configs/memory_signal.yaml" if kind == "memory" else "configs/continue_baseline.yaml"
    return [
        "scorecard",
        "train",
        config,
        "--init-from",
        INIT,
        "--seed",
        str(seed),
        "--set",
        f"env.sim.map_repeat={REPEAT}",
        "--run-dir",
        str(RUNS / kind / f"seed{seed}"),
        "--no-progress",
    ]


def job_of(recipe: str, seed: int, arm: str, episode_set: str, episodes: int) -> Any:
    from scorecard.trainer.memory.evaluate import EvalJob

    memory, control = checkpoints(recipe, seed)
    setting = {"control": "baseline", "context0": "context0"}.get(arm, "online")
    return EvalJob(
        checkpoint=control if arm == "control" else memory,
        setting=setting,
        episode_set=episode_set,
        episodes=episodes,
        order="set" if arm == "online, set order" else "map_rounds",
        label=f"{recipe} | seed {seed} | {episode_set} | {arm}",
    )


def run(job: Any, neighbours: bool = False) -> dict[str, Any]:
    """One evaluation; `neighbours` (an online job): its buffer is kept until the end and
    `same_map_neighbours` measured on what it holds."""
    from scorecard.trainer.memory.evaluate import run_job

    found: dict[str, Any] = {}
    if neighbours:
        from scorecard.client import MemoryClient
        from scorecard.trainer.checkpoint import load_agent
        from scorecard.trainer.memory.deploy import open_eval_buffer

        with MemoryClient("memory://") as mem:
            name = open_eval_buffer(mem, load_agent(job.checkpoint)[0], "online", None)
            res = run_job(job.model_copy(update={"buffer": name}), client=mem)
            found["same_map_neighbours"] = same_map_neighbours(list(mem.iter_entries(name)))
    else:
        res = run_job(job)
    return {
        "job": job.model_dump(),
        "summary": res["summary"],
        "records": res["records"],
        "memory": res["memory"],
        **found,
    }


def same_map_neighbours(entries: list[Any], k: int = 5) -> dict[str, Any]:
    """Does the buffer's key space put a map's states together? For every entry of an online
    buffer (the last FIFO capacity's worth), its k most cosine-similar entries from other
    episodes, as a query there would retrieve them: the share of them on the entry's own map,
    against the share of other-episode entries on that map (a retrieval blind to the map)."""
    import numpy as np

    keys = np.array([e.key for e in entries], np.float64)
    keys /= np.maximum(np.linalg.norm(keys, axis=1, keepdims=True), 1e-12)
    maps = np.array([e.meta["scene"]["map"] for e in entries])
    episode_of = np.array([e.meta["scene"]["episode"] for e in entries])
    same_episode = episode_of[:, None] == episode_of[None, :]
    same_map = (maps[:, None] == maps[None, :]) & ~same_episode
    sims = np.where(same_episode, -np.inf, keys @ keys.T)
    top = np.argsort(-sims, axis=1)[:, :k]
    hit = np.take_along_axis(same_map, top, axis=1).mean(1)
    chance = same_map.sum(1) / np.maximum((~same_episode).sum(1), 1)
    return {
        "entries": len(entries),
        "maps": int(len(set(maps))),
        "k": k,
        "same_map_top_k": float(hit.mean()),
        "same_map_chance": float(chance.mean()),
    }


TRAINING_SCALARS = (
    "train/success",
    "train/human_collisions",
    "memory/action_change_rate",
    "memory/top_alpha",
    "memory/input_share",
)


def training_tail(run_dir: Path, last_steps: int = 100_000) -> dict[str, float] | None:
    """Means of a run's logged scalars over its last `last_steps` environment steps (the
    rollouts' success, how much m_hat moved the policy) and its wall time in minutes; None
    where the run is not here."""
    path = RunDir(run_dir).scalars
    if not path.exists():
        return None
    with path.open() as f:
        every = list(csv.DictReader(f))
    rows = [r for r in every if r["tag"] in TRAINING_SCALARS]
    end = max(int(r["step"]) for r in rows)
    # From the first logged update to the last: the run's wall time, less its start-up.
    out: dict[str, float] = {"wall_min": (float(every[-1]["wall_time"]) - float(every[0]["wall_time"])) / 60}
    for tag in TRAINING_SCALARS:
        vals = [float(r["value"]) for r in rows if r["tag"] == tag and int(r["step"]) > end - last_steps]
        if vals:
            out[tag] = sum(vals) / len(vals)
    return out


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return round(value, 4)
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


def kept_results(path: Path, jobs: list[Any]) -> dict[str, dict[str, Any]]:
    """Results in an earlier output of the jobs in `jobs` (same label, same job settings)."""
    from scorecard.trainer.memory.evaluate import EvalJob

    raw = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
    earlier = json.loads(raw)["results"]
    return {
        j.label: earlier[j.label]
        for j in jobs
        if j.label in earlier and EvalJob.model_validate(earlier[j.label]["job"]) == j
    }


def check_summaries(results: dict[str, dict[str, Any]]) -> None:
    """Each kept result's summary is its records' (SR and human collisions, which rounding the
    records leaves exact): a file to rebuild from holds what the evaluations wrote."""
    from scorecard.trainer.evaluate import summarize

    for label, res in results.items():
        again = summarize(res["records"])
        for key in ("success", "human_collisions"):
            if abs(again[key]["mean"] - res["summary"][key]["mean"]) > 1e-9:
                raise SystemExit(
                    f"{label}: its summary's {key} ({res['summary'][key]['mean']}) is not its "
                    f"records' ({again[key]['mean']})"
                )


def paired(
    results: dict[str, dict[str, Any]], recipe: str, episode_set: str, seeds: list[int], a: str, b: str
) -> dict[str, Any]:
    """a - b over every seed's episodes (seed s against seed s)."""
    from scorecard.trainer.envs import paired_difference
    from scorecard.trainer.evaluate import seed_matched_records

    def pooled(arm: str) -> list[Any]:
        return seed_matched_records(
            {s: results[f"{recipe} | seed {s} | {episode_set} | {arm}"]["records"] for s in seeds}
        )

    ra, rb = pooled(a), pooled(b)
    return {key: paired_difference(ra, rb, key) for key in PAIRED_KEYS}


def _diff(d: dict[str, Any], scale: float) -> str:
    lo, hi = d["diff_ci95"]
    return f"{scale * d['diff_mean']:+.2f} [{scale * lo:+.2f}, {scale * hi:+.2f}]"


def markdown(
    results: dict[str, dict[str, Any]],
    pairs: dict[str, Any],
    recipes: list[str],
    sets: list[str],
    seeds: list[int],
    episodes: int,
) -> str:
    lines = [
        f"First {episodes} episodes of each set (set seed 0, 5 per map), played in map "
        f"rounds unless said; seeds {seeds} of each recipe, deterministic actions; online "
        "buffers start empty. SR in %, human collisions (HC) per episode, mean over the "
        "pooled episodes; paired differences with 95% t intervals.\n",
        "| recipe | set | "
        + " | ".join(f"SR {a}" for a in ARMS)
        + " | "
        + " | ".join(f"{a} - {b} (SR)" for a, b in PAIRS)
        + " | online - control (HC) |",
        "|---|---|" + "---:|" * (len(ARMS) + len(PAIRS) + 1),
    ]
    for recipe in recipes:
        for episode_set in sets:
            sr = []
            for arm in ARMS:
                vals = [
                    results[f"{recipe} | seed {s} | {episode_set} | {arm}"]["summary"]["success"]["mean"] for s in seeds
                ]
                sr.append(f"{100 * sum(vals) / len(vals):.1f}")
            block = pairs[f"{recipe} | {episode_set}"]
            diffs = [_diff(block[f"{a} - {b}"]["success"], 100) for a, b in PAIRS]
            hc = _diff(block["online - control"]["human_collisions"], 1)
            lines.append(f"| {recipe} | {episode_set} | " + " | ".join(sr + diffs + [hc]) + " |")
    return "\n".join(lines) + "\n"


def neighbours_markdown(probed: dict[str, dict[str, Any]]) -> str:
    """`probed`: recipe -> the result of its online job that measured `same_map_neighbours`."""
    lines = [
        "\nThe online buffer's key space (online arm in map rounds, the entries left at the end, "
        "memory agent of the first seed): share of each entry's top K keys from other episodes "
        "that lie on its own map, against the share of other-episode entries on that map.\n",
        "| recipe | set | entries | maps | K | same map in the top K | same map by chance |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for recipe, res in probed.items():
        n = res["same_map_neighbours"]
        lines.append(
            f"| {recipe} | {res['job']['episode_set']} | {n['entries']} | {n['maps']} | {n['k']} | "
            f"{100 * n['same_map_top_k']:.1f}% | {100 * n['same_map_chance']:.1f}% |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", action="store_true", help="train the map-repeat runs that are missing")
    ap.add_argument("--seeds", default="1", help="comma-separated training seeds")
    ap.add_argument("--recipes", default=",".join(RECIPES), help=f"comma-separated, of {RECIPES}")
    ap.add_argument("--sets", default="ood,id", help="comma-separated named sets")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--jobs", type=int, default=2, help="trainings / evaluations side by side")
    ap.add_argument("--out", default=str(OUT), help="writes OUT.json.gz and OUT.md")
    ap.add_argument(
        "--neighbours",
        action="store_true",
        help="also measure how often a buffer "
        "entry's nearest keys lie on its own map (the first seed's memory agents, first set)",
    )
    ap.add_argument(
        "--reuse",
        default=None,
        help="an earlier OUT.json.gz: keep its results of jobs "
        "asked for again, identical in every setting, instead of playing them again",
    )
    ap.add_argument(
        "--from-json",
        default=None,
        metavar="PATH",
        help="an earlier OUT.json.gz: write OUT.md "
        "and OUT.json.gz again from its results of the jobs asked for, playing nothing (every "
        "job must be there)",
    )
    args = ap.parse_args()
    if args.from_json and (args.reuse or args.train):
        raise SystemExit("--from-json plays nothing: it takes neither --reuse nor --train")

    seeds = [int(s) for s in args.seeds.split(",")]
    recipes = args.recipes.split(",")
    sets = args.sets.split(",")
    unknown = sorted(set(recipes) - set(RECIPES))
    if unknown:
        raise SystemExit(f"unknown recipe(s) {unknown}; choose from {RECIPES}")
    if args.train and "map repeats" in recipes:
        train_missing(
            [
                (train_command(kind, s), checkpoints("map repeats", s)[i], RUNS / f"{kind}_seed{s}.log")
                for s in seeds
                for i, kind in enumerate(("memory", "control"))
            ],
            args.jobs,
        )
    missing = [c for r in recipes for s in seeds for c in checkpoints(r, s) if not Path(c).exists()]
    if missing and not args.from_json:
        raise SystemExit(f"missing checkpoints {missing}: run with --train")

    t0 = time.time()
    jobs = [job_of(r, s, arm, e, args.episodes) for r in recipes for s in seeds for e in sets for arm in ARMS]
    # --neighbours: measured on the online buffer of the first seed and set, as that job plays.
    probed = {f"{r} | seed {seeds[0]} | {sets[0]} | online": r for r in recipes} if args.neighbours else {}
    earlier = args.from_json or args.reuse
    results = kept_results(Path(earlier), jobs) if earlier else {}
    results = {label: res for label, res in results.items() if label not in probed or "same_map_neighbours" in res}
    kept = len(results)
    todo = [j for j in jobs if j.label not in results]
    if args.from_json and todo:
        raise SystemExit(
            f"{args.from_json} lacks {len(todo)} of the jobs asked for (or holds them with other "
            f"settings, or without the --neighbours measure): {[j.label for j in todo[:4]]}"
        )
    if args.from_json:
        check_summaries(results)
    command = " ".join(["python", *sys.argv])
    print(f"{len(jobs)} evaluations, {kept} kept from {earlier}", flush=True)
    with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(run, j, j.label in probed): j.label for j in todo}
        for future in as_completed(futures):
            # Each result names the command that played it: a file built in stages (--reuse)
            # says which stage played what.
            results[futures[future]] = future.result() | {"played_by": command}
            print(
                f"[{len(results)}/{len(jobs)} {time.time() - t0:.0f} s] {futures[future]}: SR "
                f"{100 * results[futures[future]]['summary']['success']['mean']:.1f}",
                flush=True,
            )
    pairs = {
        f"{r} | {e}": {f"{a} - {b}": paired(results, r, e, seeds, a, b) for a, b in PAIRS}
        for r in recipes
        for e in sets
    }
    md = markdown(results, pairs, recipes, sets, seeds, args.episodes)
    if probed:
        md += neighbours_markdown({r: results[label] for label, r in probed.items()})
    print(md)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".md").write_text(md)
    for res in results.values():  # per-episode figures to 4 decimals: the file stays small
        res["records"] = _rounded(res["records"])
    payload = {
        "command": command,
        "episodes": args.episodes,
        "seeds": seeds,
        "sets": sets,
        "recipes": recipes,
        "machine": platform.machine(),
        "wall_s": time.time() - t0,
        "kept": kept,
        "kept_from": earlier,
        "played": len(todo),
        "train_commands": {
            f"{k} seed {s}": " ".join(train_command(k, s)) for s in seeds for k in ("memory", "control")
        },
        "training_last_100k_steps": {
            f"{k} seed {s}": tail
            for s in seeds
            for k in ("memory", "control")
            if (tail := training_tail(RUNS / k / f"seed{s}")) is not None
        },
        "paired": pairs,
        "results": results,
    }
    out.with_suffix(".json.gz").write_bytes(gzip.compress(json.dumps(payload, separators=(",", ":")).encode(), 9))


if __name__ == "__main__":
    main()
