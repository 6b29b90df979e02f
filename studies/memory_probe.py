"""Memory probe study: which departures from the paper's memory recipe let the memory
carry information that the policy uses?

For every variant (the probe recipe, configs/memory_probe.yaml, with some --set overrides) and
seed: train a probe agent with the project's trainer, then score it on fresh probe instances
(src/scorecard/studies/probe.py): hit rate of the decisions that can pay with the memory (1 = optimal
return), with m_hat zeroed (context = 0; chance = 1 / choices), and with the buffer's labels
shuffled by a curator; plus the usage diagnostics (input share, greedy actions changed by
m_hat, alpha entropy). Scored on the embedded backend, and for seed 1 of every variant also over
a real `scorecard serve` (uvicorn) on loopback.

    .venv/bin/python studies/memory_probe.py                                  # every variant, seeds 1-3
    .venv/bin/python studies/memory_probe.py --variants paper,signed --seeds 1 --instances 8
    .venv/bin/python studies/memory_probe.py --variants probe_agent --seeds 1 --ship models/memory-probe

Prints a markdown table and writes results/memory_probe/memory_probe.json (every seed's scores).
Training runs go to runs/memory_probe/VARIANT-seedN; `--ship DIR` copies the first variant's
first seed to DIR (the checkpoint the test suite evaluates).
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scorecard.studies.probe import evaluate_probe, probe_config, train_probe
from scorecard.trainer.checkpoint import git_revision, load_agent
from scorecard.trainer.rundir import RunDir

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "results" / "memory_probe" / "memory_probe.json"

# Each variant: the probe recipe plus these overrides. `paper` is the recipe with every
# departure off (the paper's hidden-state query); then each departure alone; then the query of
# Table IV's "all obs" ablation and the departures on top of it. `probe_agent` is the
# combination the test suite's shipped probe agent is trained with.
SIGNED = ["memory.signed_action=true"]
ORTH = ["memory.orth_coef=1.0"]
OBS = ["memory.query=obs"]
VARIANTS: dict[str, list[str]] = {
    "probe_agent": OBS + SIGNED + ORTH,
    "paper": [],
    "input_norm": ["memory.input_norm=true"],
    "separate_clip": ["memory.max_grad_norm=0.5"],
    "tau_0.1": ["memory.tau=0.1"],
    "learn_tau": ["memory.learn_tau=true"],
    "signed": SIGNED,
    "signed+orth_1": SIGNED + ORTH,
    "obs": OBS,
    "obs+signed": OBS + SIGNED,
    "obs+signed+orth_1+separate_clip": OBS + SIGNED + ORTH + ["memory.max_grad_norm=0.5"],
    "obs+signed+orth_1+input_norm": OBS + SIGNED + ORTH + ["memory.input_norm=true"],
    # The probe agent's recipe with its rollouts from the pipelined worker, whose queries read
    # a copy of the learner's buffer one update behind (src/scorecard/trainer/memory/replica.py)
    "probe_agent_pipelined": OBS + SIGNED + ORTH + ["run.collector=pipeline"],
}


def run_one(
    name: str, overrides: list[str], seed: int, instances: int, http: str | None, run_root: Path
) -> dict[str, Any]:
    """Train one probe agent and score it (a worker's job)."""
    run_dir = run_root / f"{name}-seed{seed}"
    cfg = probe_config(overrides + [f"run.seed={seed}", f"run.run_dir={run_dir}"])
    t0 = time.time()
    torch.set_num_threads(cfg.run.torch_threads)
    train_probe(cfg)
    train_s = time.time() - t0
    agent, cfg, _ = load_agent(RunDir(run_dir).model)
    modes = ("memory", "context0", "shuffled")
    t1 = time.time()
    scores = {"embedded": evaluate_probe(agent, cfg, instances=instances, modes=modes)}
    if http is not None:
        scores["http"] = evaluate_probe(agent, cfg, address=http, instances=instances, modes=modes)
    return {
        "variant": name,
        "overrides": overrides,
        "seed": seed,
        "train_s": round(train_s, 1),
        "eval_s": round(time.time() - t1, 1),
        "scores": scores,
        "run_dir": str(run_dir),
    }


def summarise(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| variant | seeds | memory | context = 0 | labels shuffled | input share | "
        "greedy actions changed by m_hat | alpha entropy | over HTTP (seed 1) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == name]
        emb = [r["scores"]["embedded"] for r in mine]

        def cell(mode: str) -> str:
            values = [s[mode]["mean"] for s in emb]
            per_seed = ", ".join(f"{v:.2f}" for v in values)
            return f"{np.mean(values):.3f} ({per_seed})"

        usage = lambda k: np.mean([s["usage"][k] for s in emb])  # noqa: E731
        http = [r["scores"]["http"]["memory"]["mean"] for r in mine if "http" in r["scores"]]
        lines.append(
            f"| {name} | {len(mine)} | {cell('memory')} | {cell('context0')} | "
            f"{cell('shuffled')} | {100 * usage('input_share'):.1f}% | "
            f"{100 * usage('greedy_action_changed'):.1f}% | "
            f"{usage('alpha_entropy'):.2f} | "
            f"{f'{http[0]:.3f}' if http else 'n.a.'} |"
        )
    return "\n".join(lines) + "\n"


def _previous(args: argparse.Namespace) -> dict[str, Any]:
    """The invocations and runs of the results file to add to (`--append`), else none."""
    if not args.append or not args.out.exists():
        return {"invocations": [], "runs": []}
    data = json.loads(args.out.read_text())
    if "invocations" not in data:  # a file of one invocation, before runs named theirs
        runs = data.pop("runs")
        data.pop("table", None)
        for row in runs:
            row["invocation"] = 0
        return {"invocations": [data], "runs": runs}
    return data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated names")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--instances", type=int, default=16, help="fresh probe instances per score")
    ap.add_argument("--no-http", action="store_true", help="skip the scores over HTTP")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--ship", type=Path, default=None, help="keep the first run here")
    ap.add_argument("--append", action="store_true", help="add these runs to the results file instead of replacing it")
    ap.add_argument("--jobs", type=int, default=1, help="runs side by side (one core each)")
    ap.add_argument(
        "--runs",
        type=Path,
        default=Path("runs/memory_probe"),
        help="where the training runs go (relative: their configs name no machine)",
    )
    args = ap.parse_args()
    names = [n.strip() for n in args.variants.split(",") if n.strip()]
    unknown = sorted(set(names) - set(VARIANTS))
    if unknown:
        sys.exit(f"unknown variants {unknown}; known: {sorted(VARIANTS)}")
    seeds = [int(s) for s in args.seeds.split(",")]
    from scorecard.client.local import local_service

    start = time.time()
    jobs = [(name, VARIANTS[name], seed) for name in names for seed in seeds]
    with local_service() as url, ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
        futures = [
            pool.submit(
                run_one,
                name,
                overrides,
                seed,
                args.instances,
                None if args.no_http or seed != seeds[0] else url,
                args.runs,
            )
            for name, overrides, seed in jobs
        ]
        rows = []
        for future in futures:  # in job order
            row = future.result()
            emb = row["scores"]["embedded"]
            print(
                f"{row['variant']} seed {row['seed']}: memory {emb['memory']['mean']:.3f}, "
                f"context0 {emb['context0']['mean']:.3f}, shuffled "
                f"{emb['shuffled']['mean']:.3f} (train {row['train_s']:.0f} s)",
                flush=True,
            )
            if args.ship is not None and not rows:
                shutil.rmtree(args.ship, ignore_errors=True)
                shutil.copytree(
                    row["run_dir"], args.ship, ignore=shutil.ignore_patterns(RunDir.LAST, RunDir.RESUME_BUFFER)
                )
            row.pop("run_dir")
            rows.append(row)
    command = "python studies/memory_probe.py " + " ".join(sys.argv[1:])
    invocation = {
        "command": command.strip(),
        "git_revision": git_revision(ROOT),
        "machine": f"{platform.machine()}, {platform.python_version()}, torch {torch.__version__}",
        "wall_min": round((time.time() - start) / 60, 1),
    }
    previous = _previous(args)
    for row in rows:
        row["invocation"] = len(previous["invocations"])  # which command made it
    invocations = previous["invocations"] + [invocation]
    rows = previous["runs"] + rows
    rows.sort(key=lambda r: (list(VARIANTS).index(r["variant"]), r["seed"]))
    table = summarise(rows)
    print("\n" + table)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"invocations": invocations, "table": table, "runs": rows}, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
