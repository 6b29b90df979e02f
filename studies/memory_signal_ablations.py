"""Navigation ablation rows of the memory agent's departures from the paper's recipe.

configs/memory_signal.yaml departs from configs/memory.yaml in five memory.* options (its header
lists them). Each row here is that recipe with one departure turned back off, fine-tuned from
models/navigator on seed 1 exactly as the headline agents, then evaluated on the first EPISODES
`id` episodes (set seed 0) with its trained buffer (context = m_hat) and with m_hat zeroed
(context = 0), plus the influence diagnostics on the first 30 (how often m_hat changes the
greedy action, its input share at the GRU). Every row is paired on the same episodes against
the full recipe (checkpoints/memory_signal/seed1) and against its own context = 0.

    .venv/bin/python studies/memory_signal_ablations.py --train          # train missing rows first
    .venv/bin/python studies/memory_signal_ablations.py --rows query,signed_action,input_norm

The ablation runs go to runs/memory_signal_ablations/VARIANT/seed1 (35-39 minutes each with two
trainings at once on 2 cores); they are not shipped (the tracked tree's size limit), each row's
training command is in the JSON. The input_norm row is the shipped checkpoints/memory_signal_no_norm/seed1. Writes
results/memory_signal_ablations/memory_signal_ablations.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from _training import train_missing  # studies/, shared with the other studies that train
from scorecard.trainer.rundir import RunDir

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "memory_signal_ablations" / "memory_signal_ablations"
RUNS = Path("runs/memory_signal_ablations")
FULL = str(RunDir("checkpoints/memory_signal/seed1").model)
INIT = str(RunDir("models/navigator").model)

# Each row: the departure turned off, as `scorecard train --set` overrides (the paper's value).
VARIANTS: dict[str, list[str]] = {
    "query: hidden (paper)": ["memory.query=hidden"],
    "signed_action: false (paper)": ["memory.signed_action=false"],
    "orth_coef: 0.01 (paper)": ["memory.orth_coef=0.01"],
    "column_gain: 0 (paper)": ["memory.column_gain=0"],
}
SHIPPED = {"input_norm: false (paper)": str(RunDir("checkpoints/memory_signal_no_norm/seed1").model)}
PAIRED_KEYS = ("success", "human_collisions", "spl")


def slug(name: str) -> str:
    return name.split(":")[0].strip()


def train_command(name: str) -> list[str]:
    cmd = [
        "scorecard",
        "train",
        "configs/memory_signal.yaml",
        "--init-from",
        INIT,
        "--seed",
        "1",
        "--run-dir",
        str(RUNS / slug(name) / "seed1"),
        "--no-progress",
    ]
    for override in VARIANTS[name]:
        cmd += ["--set", override]
    return cmd


def checkpoint_of(name: str) -> str:
    return SHIPPED.get(name) or str(RunDir(RUNS / slug(name) / "seed1").model)


def evaluate_row(checkpoint: str, episodes: int, influence_episodes: int) -> dict[str, Any]:
    """Context = m_hat and context = 0 on the same `id` episodes, and the influence."""
    from scorecard.studies.influence import memory_influence
    from scorecard.trainer.memory.evaluate import EvalJob, run_job

    out: dict[str, Any] = {"checkpoint": checkpoint}
    for setting in ("trained", "context0"):
        res = run_job(EvalJob(checkpoint=checkpoint, setting=setting, episode_set="id", episodes=episodes))
        out[setting] = {"summary": res["summary"], "records": res["records"]}
    out["influence"] = memory_influence(checkpoint, episodes=influence_episodes)
    return out


def paired(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> dict[str, Any]:
    from scorecard.trainer.envs import paired_difference
    from scorecard.trainer.evaluate import episode_records

    ra, rb = episode_records(a), episode_records(b)
    return {key: paired_difference(ra, rb, key) for key in PAIRED_KEYS}


def _pct(d: dict[str, Any], scale: float = 100.0) -> str:
    lo, hi = d["diff_ci95"]
    return f"{scale * d['diff_mean']:+.2f} [{scale * lo:+.2f}, {scale * hi:+.2f}]"


def markdown(rows: dict[str, dict[str, Any]], episodes: int, influence_episodes: int) -> str:
    lines = [
        f"First {episodes} `id` episodes (set seed 0), seed 1 of every row, deterministic "
        "actions; paired differences in SR points with 95% t intervals; the last two "
        f"columns on the first {influence_episodes} of them.\n",
        "| row | SR m_hat | SR context = 0 | m_hat - full recipe | m_hat - context = 0 | "
        "greedy actions changed by m_hat | input share |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name, r in rows.items():
        inf = r["influence"]
        vs_full = _pct(r["paired_vs_full"]["success"]) if "paired_vs_full" in r else "-"
        lines.append(
            f"| {name} | {100 * r['trained']['summary']['success']['mean']:.1f} | "
            f"{100 * r['context0']['summary']['success']['mean']:.1f} | {vs_full} | "
            f"{_pct(r['paired_vs_context0']['success'])} | "
            f"{100 * inf['greedy_action_changed']:.2f}% | {100 * inf['input_share']:.2f}% |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train", action="store_true", help="train the rows whose run is missing")
    ap.add_argument("--rows", default=None, help="comma-separated row slugs (default: all)")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--influence-episodes", type=int, default=30)
    ap.add_argument("--jobs", type=int, default=2, help="trainings / evaluations side by side")
    ap.add_argument("--out", default=str(OUT), help="writes OUT.json and OUT.md")
    args = ap.parse_args()

    names = ["all departures (configs/memory_signal.yaml)", *VARIANTS, *SHIPPED]
    if args.rows:
        keep = set(args.rows.split(","))
        names = [names[0]] + [n for n in names[1:] if slug(n) in keep]
    if args.train:
        train_missing(
            [(train_command(n), checkpoint_of(n), RUNS / f"{slug(n)}.log") for n in names if n in VARIANTS], args.jobs
        )
    ckpts = {n: FULL if n == names[0] else checkpoint_of(n) for n in names}
    missing = [c for c in ckpts.values() if not Path(c).exists()]
    if missing:
        raise SystemExit(f"missing checkpoints {missing}: run with --train")

    t0 = time.time()
    with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
        futures = {n: pool.submit(evaluate_row, c, args.episodes, args.influence_episodes) for n, c in ckpts.items()}
        rows = {n: f.result() for n, f in futures.items()}
    full = rows[names[0]]["trained"]["records"]
    for name, r in rows.items():
        r["overrides"] = VARIANTS.get(name, [])
        r["train_command"] = " ".join(train_command(name)) if name in VARIANTS else "shipped: see its meta.json"
        r["paired_vs_context0"] = paired(r["trained"]["records"], r["context0"]["records"])
        if name != names[0]:
            r["paired_vs_full"] = paired(r["trained"]["records"], full)
    md = markdown(rows, args.episodes, args.influence_episodes)
    print(md)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".md").write_text(md)
    out.with_suffix(".json").write_text(
        json.dumps(
            {
                "command": " ".join(["python", *sys.argv]),
                "episodes": args.episodes,
                "influence_episodes": args.influence_episodes,
                "machine": platform.machine(),
                "wall_s": time.time() - t0,
                "rows": rows,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
