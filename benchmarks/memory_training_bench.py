"""Memory-training throughput: the training loop of a memory recipe, inline against pipelined.

Each row trains the recipe (default `configs/memory_signal.yaml`, fine-tuned from
`models/navigator` as the shipped runs were) for a few updates in a fresh process, through
`scorecard.trainer.train.train` itself: the memory's queries in the rollout, the buffer fills,
the update with the memory heads, everything a memory run does. Times come from the run's own
scalars (`perf/sps`: the wall time of each iteration, rollout to the end of the update; the
first `--warmup` iterations and the last, whose update overlaps no rollout, are left out). Rows:

    inline     run.collector inline: rollout, then update, in one process
    pipeline   run.collector pipeline: the rollout in a worker process one update ahead, its
               queries answered from a copy of the learner's buffer (memory/replica.py)
    ref        inline on git revision `--ref` (checked out into a temporary worktree), for the
               throughput of an earlier revision on the same machine in the same run

The rows alternate within every repeat, so the machine's drift between repeats stays out of
the ratios, which are taken per repeat against the `inline` row (and the `ref` row).

    .venv/bin/python benchmarks/memory_training_bench.py --repeats 3 --ref 5df4d5b \\
        --json benchmarks/results/memory_training.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
from simulator_bench import _import_shim  # noqa: E402  (the same shim as the simulator bench)

ROWS = ("ref", "inline", "pipeline")


def child(args: argparse.Namespace) -> dict[str, Any]:
    """One training run in this process; per-iteration seconds and phase rates."""
    from scorecard.trainer.config import load_config
    from scorecard.trainer.scalars import read_scalars
    from scorecard.trainer.train import train

    cfg = load_config(args.recipe, [])
    rollout = cfg.ppo.num_envs * cfg.ppo.num_steps
    with tempfile.TemporaryDirectory() as run_dir:
        # One more iteration than timed: the last has no next rollout to overlap its update
        # with, which would flatter the pipelined row.
        overrides = [
            f"ppo.total_steps={rollout * (args.warmup + args.updates + 1)}",
            f"run.run_dir={run_dir}",
            "run.checkpoint_every=1000000000",
            f"run.collector={args.collector}",
            f"run.seed={args.seed}",
        ]
        if args.init_from:
            overrides.append(f"run.init_from={args.init_from}")
        if args.map_pool:
            overrides.append(f"env.sim.map_pool_size={args.map_pool}")
        cfg = load_config(args.recipe, overrides)
        train(cfg, show_progress=False)
        # The file name spelt out: the ref row's revision may predate scorecard.trainer.rundir.
        scalars = read_scalars(Path(run_dir) / "scalars.csv")
    timed = slice(args.warmup, args.warmup + args.updates)
    seconds = [rollout / v for v in scalars["perf/sps"][1][timed]]
    return {
        "seconds": seconds,
        "steps_per_rollout": rollout,
        "sps": rollout * len(seconds) / float(np.sum(seconds)),
        "rollout_sps": float(np.median(scalars["perf/sps_rollout"][1][timed])),
        "update_sps": float(np.median(scalars["perf/sps_update"][1][timed])),
    }


def run_row(args: argparse.Namespace, collector: str, pythonpath: str | None) -> dict[str, Any]:
    cmd = [
        sys.executable,
        __file__,
        "--child",
        "--collector",
        collector,
        "--recipe",
        str(args.recipe),
        "--updates",
        str(args.updates),
        "--warmup",
        str(args.warmup),
        "--seed",
        str(args.seed),
    ]
    if args.init_from:
        cmd += ["--init-from", str(args.init_from)]
    if args.map_pool:
        cmd += ["--map-pool", str(args.map_pool)]
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def summarize(runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Medians per row, and each row's ratio to `inline` (and to `ref`) of the same repeat."""
    out: dict[str, Any] = {}
    for name, rows in runs.items():
        sps = [r["sps"] for r in rows]
        entry = {
            "sps_median": float(np.median(sps)),
            "sps_min": float(np.min(sps)),
            "sps_max": float(np.max(sps)),
            "rollout_sps_median": float(np.median([r["rollout_sps"] for r in rows])),
            "update_sps_median": float(np.median([r["update_sps"] for r in rows])),
        }
        for base in ("inline", "ref"):
            if base in runs and base != name:
                ratios = [r["sps"] / b["sps"] for r, b in zip(rows, runs[base])]
                entry[f"over_{base}"] = ratios
                entry[f"over_{base}_median"] = float(np.median(ratios))
        out[name] = entry
    return out


def table(summary: dict[str, Any], ref: str | None) -> str:
    names = {"ref": f"inline at {ref}", "inline": "inline", "pipeline": "pipeline"}
    lines = [
        "| collector | steps/s median (min-max) | rollout steps/s | update steps/s | "
        "over inline, per repeat | over ref, per repeat |",
        "|---|---:|---:|---:|---|---|",
    ]
    for name, e in summary.items():
        ratios = [" / ".join(f"{x:.2f}x" for x in e.get(f"over_{b}", [])) or "-" for b in ("inline", "ref")]
        lines.append(
            f"| {names[name]} | {e['sps_median']:,.0f} ({e['sps_min']:,.0f}-"
            f"{e['sps_max']:,.0f}) | {e['rollout_sps_median']:,.0f} | "
            f"{e['update_sps_median']:,.0f} | {ratios[0]} | {ratios[1]} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--recipe", type=Path, default=ROOT / "configs" / "memory_signal.yaml")
    ap.add_argument(
        "--init-from",
        type=Path,
        default=ROOT / "models" / "navigator" / "model.pt",
        help="checkpoint the recipe fine-tunes from ('' for none)",
    )
    ap.add_argument("--updates", type=int, default=6, help="timed iterations per row")
    ap.add_argument(
        "--warmup", type=int, default=2, help="first iterations left out (map generation, first allocations)"
    )
    ap.add_argument(
        "--map-pool",
        type=int,
        default=16,
        help="env.sim.map_pool_size (0: the recipe's pool, most of whose maps a short run spends generating)",
    )
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--rows", default="inline,pipeline", help=f"comma-separated, from {', '.join(ROWS)}; --ref adds ref"
    )
    ap.add_argument("--ref", default=None, help="git revision of the ref row")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--collector", default="inline", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args)))
        return
    rows = args.rows.split(",")
    if args.ref and "ref" not in rows:
        rows.insert(0, "ref")
    if bad := [r for r in rows if r not in ROWS]:
        raise SystemExit(f"--rows: unknown {bad}; choose from {ROWS}")
    if "ref" in rows and not args.ref:
        raise SystemExit("--rows ref needs --ref REVISION")
    runs: dict[str, list[dict[str, Any]]] = {r: [] for r in rows}
    with tempfile.TemporaryDirectory() as tmp:
        shim = None
        if args.ref:
            tree = Path(tmp) / "tree"
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), args.ref],
                check=True,
                capture_output=True,
            )
            shim = Path(tmp) / "shim"
            _import_shim(tree, shim)
        try:
            for repeat in range(args.repeats):
                for name in rows:
                    collector = "inline" if name == "ref" else name
                    runs[name].append(run_row(args, collector, str(shim) if name == "ref" else None))
                print(
                    f"repeat {repeat + 1}/{args.repeats}: " + ", ".join(f"{n} {runs[n][-1]['sps']:,.0f}" for n in rows),
                    flush=True,
                )
        finally:
            if args.ref:
                subprocess.run(
                    ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(Path(tmp) / "tree")],
                    capture_output=True,
                )
    summary = summarize(runs)
    print(table(summary, args.ref))
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "command": " ".join(["python", *[Path(sys.argv[0]).as_posix(), *sys.argv[1:]]]),
                    "recipe": str(args.recipe.relative_to(ROOT)) if args.recipe.is_absolute() else str(args.recipe),
                    "revision": subprocess.run(
                        ["git", "-C", str(ROOT), "describe", "--always", "--dirty"], capture_output=True, text=True
                    ).stdout.strip(),
                    "ref": args.ref,
                    "repeats": args.repeats,
                    "cores": os.cpu_count(),
                    "load_1min_after": os.getloadavg()[0],
                    "runs": runs,
                    "summary": summary,
                    "table": table(summary, args.ref),
                },
                indent=1,
            )
            + "\n"
        )


if __name__ == "__main__":
    main()
