"""The trainer's environment limit, side by side with an earlier revision of the simulator.

The limit is `trainer_bench.py`'s "environment alone" row: 16 worlds on 16 cached maps, uniform
random actions, one kernel thread, rho_max 0.1. This runs that row on the simulator of git
revision REF (checked out into a temporary worktree and imported through a shim, as
simulator_bench.py --ref does) and on the current one: as it is, with the episode prefetch
helper (`run.sim_prefetch`), and with `goals_per_map`; alternating, one process per measurement.

    .venv/bin/python benchmarks/env_limit_bench.py --ref bbfac50 --repeats 3 \
        --json benchmarks/results/env_limit.json
    .venv/bin/python benchmarks/env_limit_bench.py --from-json benchmarks/results/env_limit.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from simulator_bench import _import_shim  # noqa: E402  (the same shim as the simulator bench)


def env_row(pythonpath: str | None, goals_per_map: int | None, map_pool: int, prefetch: bool = False) -> float:
    """Steps/s of trainer_bench.py's environment-alone row in a fresh process."""
    with tempfile.NamedTemporaryFile(suffix=".json") as out:
        cmd = [
            sys.executable,
            str(HERE / "trainer_bench.py"),
            "--map-pool",
            str(map_pool),
            "--order",
            "env",
            "--skip-sb3",
            "--json",
            out.name,
        ]
        if goals_per_map:
            cmd += ["--goals-per-map", str(goals_per_map)]
        if prefetch:
            cmd.append("--prefetch")
        env = dict(os.environ)
        if pythonpath:
            env["PYTHONPATH"] = pythonpath
        subprocess.run(cmd, env=env, check=True, capture_output=True, text=True)
        rows = json.loads(Path(out.name).read_text())["results"]
    return float(next(r["env_sps"] for r in rows if "env_sps" in r))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ref", help="git revision of the earlier simulator (required to measure)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--map-pool", type=int, default=16)
    ap.add_argument("--goals-per-map", type=int, default=16)
    ap.add_argument("--json", default=None)
    ap.add_argument(
        "--from-json",
        default=None,
        metavar="PATH",
        help="print the table of a run saved with --json, measuring nothing",
    )
    args = ap.parse_args()
    if args.from_json:
        print(table(json.loads(Path(args.from_json).read_text())))
        return
    if not args.ref:
        ap.error("--ref is required to measure")

    root = HERE.parent
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(
            ["git", "-C", str(root), "worktree", "add", "--detach", str(tree), args.ref],
            check=True,
            capture_output=True,
        )
        try:
            _import_shim(tree, Path(tmp) / "shim")
            variants = {
                args.ref: (str(Path(tmp) / "shim"), None, False),
                "current": (None, None, False),
                "current, prefetch": (None, None, True),
                f"current, goals_per_map {args.goals_per_map}": (None, args.goals_per_map, False),
            }
            runs: dict[str, list[float]] = {v: [] for v in variants}
            for r in range(args.repeats):
                for name, (path, goals, prefetch) in variants.items():
                    runs[name].append(env_row(path, goals, args.map_pool, prefetch))
                print(f"repeat {r + 1}/{args.repeats} done", file=sys.stderr, flush=True)
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], capture_output=True)
    data = {
        "command": " ".join(["python", *sys.argv]),
        "ref": args.ref,
        "map_pool": args.map_pool,
        "load_after": os.getloadavg()[0],
        "runs": runs,
    }
    if args.json:  # first: a run's figures outlive a failure to print them
        Path(args.json).write_text(json.dumps(data, indent=1))
    print(table(data))


def table(data: dict) -> str:
    """Steps/s per repeat and their median for each simulator, over the ref's median."""
    runs, ref = data["runs"], float(np.median(data["runs"][data["ref"]]))
    lines = [f"| simulator | steps/s per repeat | median | / {data['ref']} |", "|---|---|---:|---:|"]
    for name, values in runs.items():
        med = float(np.median(values))
        lines.append(f"| {name} | {', '.join(f'{v:,.0f}' for v in values)} | {med:,.0f} | {med / ref:.2f}x |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
