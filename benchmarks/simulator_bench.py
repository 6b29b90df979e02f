"""Simulator throughput and where its time goes, optionally against another revision in one run.

Each scenario steps a vector env with a random policy and reports aggregate decision steps/s
(median over repeats), the cost of an episode start per world (median and p99), and a breakdown
of the time into stages. "random-28" draws among the 28 non-STOP actions (episodes run to the
step budget); "random-29" includes STOP, so episodes last ~29 decisions and episode starts
dominate. "cold" draws maps from the default 256-map pool (most starts generate a map and its
crowd fields, as in the first hours of training); "warm" uses a 16-map pool that is already
cached (what `benchmarks/trainer_bench.py --map-pool 16` trains on). "+goals16" adds
`goals_per_map: 16` (goal fields kept per map); "+prefetch" makes the env prepare each world's
next episode (its start/goal draw and goal field) in a helper process (`prefetch=True`), so that
the stages it takes over run on the other core.

    python benchmarks/simulator_bench.py --rho-max 0.1 --threads 1            # as in training
    python benchmarks/simulator_bench.py --rho-max 0.1 --threads 1 --ref REV  # REV side by side
    python benchmarks/simulator_bench.py --policies   # cost of each scripted policy's decision

`--ref REV` runs the same scenarios on the simulator of git revision REV (checked out into a
temporary folder) in alternating subprocesses, so both columns share the machine's state. Every
scenario runs in a fresh process (caches of maps and goal fields start empty).
`--json PATH` writes every repeat's raw figures; `--from-json PATH` prints a saved run's tables
again. A scenario with an option the ref lacks ("+goals16", "+prefetch") is compared with the
ref's scenario without it.

The breakdown comes from a second pass with timing wrappers around the simulator's functions
(exclusive time: a function's share excludes the wrapped functions it calls):
crowd (the crowd model's steps), physics (pymunk steps), LiDAR, observation (goal, odometry,
people traces), world step (drive model, proxies, contacts, reward, termination), env glue (the
vector env's own bookkeeping), and for episode starts: map generation (maps and their crowd
fields, cache misses), goal field (fast marching), start/goal sampling, crowd rebuild, physics
rebuild, world reset (the rest of a world's reset), reset observation (observing the worlds that
started again), episode record (its T* path) and prefetch take (reading the helper's answers).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

STAGES = (
    "crowd",
    "physics",
    "lidar",
    "observation",
    "world step",
    "env glue",
    "map generation",
    "goal field",
    "start/goal sampling",
    "crowd rebuild",
    "physics rebuild",
    "world reset",
    "reset observation",
    "episode record",
    "prefetch take",
)
SCENARIOS = {  # name -> (worlds, policy, pool, goals_per_map, prefetch)
    "16 | random-28": (16, "random-28", 16, None, False),
    "16 | random-29 warm": (16, "random-29", 16, None, False),
    "16 | random-29 cold": (16, "random-29", 256, None, False),
    "1 | random-29 warm": (1, "random-29", 16, None, False),
    "16 | random-29 warm +goals16": (16, "random-29", 16, 16, False),
    "16 | random-29 cold +goals16": (16, "random-29", 256, 16, False),
    "16 | random-29 warm +prefetch": (16, "random-29", 16, None, True),
    "16 | random-29 cold +prefetch": (16, "random-29", 256, None, True),
}
CURRENT_ONLY = ("+goals", "+prefetch")  # options an earlier revision lacks
DEFAULT_SCENARIOS = list(SCENARIOS)


def _without_options(scenario: str) -> str:
    """The scenario without its CURRENT_ONLY options ("16 | random-29 warm +prefetch" ->
    "16 | random-29 warm"): what an earlier revision is compared on."""
    return " ".join(w for w in scenario.split(" ") if not any(w.startswith(t) for t in CURRENT_ONLY))


class StageTimer:
    """Exclusive seconds per stage from wrappers around functions; a stage marked `swallow`
    also takes the time of everything it calls."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self._stack: list[list[float]] = []  # [start, child seconds, swallow]
        self._undo: list[Callable[[], None]] = []

    def wrap(
        self, owner: Any, name: str, stage: str | Callable[[], str], swallow: Callable[[], bool] | None = None
    ) -> None:
        fn = owner[name] if isinstance(owner, dict) else getattr(owner, name)
        timer = self

        def timed(*args: Any, **kwargs: Any) -> Any:
            if timer._stack and timer._stack[-1][2]:
                return fn(*args, **kwargs)  # inside a swallowing stage: counted there
            frame = [time.perf_counter(), 0.0, bool(swallow and swallow())]
            label = stage if isinstance(stage, str) else stage()
            timer._stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                timer._stack.pop()
                spent = time.perf_counter() - frame[0]
                timer.seconds[label] += spent - frame[1]
                if timer._stack:
                    timer._stack[-1][1] += spent

        if isinstance(owner, dict):
            owner[name] = timed
            self._undo.append(lambda: owner.__setitem__(name, fn))
        else:
            setattr(owner, name, timed)
            self._undo.append(lambda: setattr(owner, name, fn))

    def undo(self) -> None:
        for f in reversed(self._undo):
            f()
        self._undo.clear()


@contextmanager
def stage_timer() -> Iterator[StageTimer]:
    """Wrap the simulator's functions by name (present in every revision this compares)."""
    from scorecard.simulator import crowd, episodes, maps, physics, vector_env, world

    t = StageTimer()
    started = {"flag": False}

    def reset_observation() -> bool:
        flag, started["flag"] = started["flag"], False
        return flag

    def mark_start(fn: Callable) -> Callable:
        def run(*args: Any, **kwargs: Any) -> Any:
            started["flag"] = True
            return fn(*args, **kwargs)

        return run

    t.wrap(crowd.CrowdBatch, "advance", "crowd")
    t.wrap(physics.PhysicsSpace, "step", "physics")
    t.wrap(world, "scan", "lidar")
    swallowing = {"now": False}

    def observe_stage() -> str:
        swallowing["now"] = reset_observation()
        return "reset observation" if swallowing["now"] else "observation"

    t.wrap(world.BatchedWorld, "observe", observe_stage, swallow=lambda: swallowing["now"])
    t.wrap(world.BatchedWorld, "step", "world step")
    t.wrap(vector_env.CrowdNavVectorEnv, "step", "env glue")
    t.wrap(maps, "generate_map", "map generation")
    t.wrap(world, "crowd_context", "map generation")
    t.wrap(episodes, "distance_field", "goal field")
    # Where the env draws its training episodes: by that name in vector_env in earlier
    # revisions, through episodes.training_draw now.
    t.wrap(vector_env if hasattr(vector_env, "sample_episode") else episodes, "sample_episode", "start/goal sampling")
    if hasattr(vector_env, "EpisodePrefetcher"):
        t.wrap(vector_env.EpisodePrefetcher, "take", "prefetch take")
    for name in list(crowd.BEHAVIOURS):
        t.wrap(crowd.BEHAVIOURS, name, "crowd rebuild")
    t.wrap(crowd.CrowdBatch, "reset_world", "crowd rebuild")
    t.wrap(physics.PhysicsSpace, "set_geometry", "physics rebuild")
    t.wrap(physics.PhysicsSpace, "__init__", "physics rebuild")
    t.wrap(world.BatchedWorld, "reset_world", "world reset")
    t.wrap(world.BatchedWorld, "record", "episode record")
    original_start = vector_env.CrowdNavVectorEnv._start
    vector_env.CrowdNavVectorEnv._start = mark_start(original_start)
    try:
        yield t
    finally:
        vector_env.CrowdNavVectorEnv._start = original_start
        t.undo()


def _env(scenario: str, rho_max: float | None, seed: int):  # noqa: ANN202
    from scorecard.simulator import SimConfig, make_vector_env

    n, _, pool, goals, prefetch = SCENARIOS[scenario]
    extra = {} if goals is None else {"goals_per_map": goals}
    crowd = {"density": 0.2} if rho_max is None else {"rho_max": rho_max}
    cfg = SimConfig(crowd=crowd, map_pool_size=pool, **extra)
    if goals is not None and pool <= 16:  # warm: the kept goal fields are cached too
        from scorecard.simulator.episodes import warm_goal_fields

        warm_goal_fields(cfg)
    if prefetch:  # an earlier revision's make_vector_env (--ref) takes no prefetch argument
        return make_vector_env(n, cfg, seed=seed, prefetch=True)
    return make_vector_env(n, cfg, seed=seed)


def run_scenario(scenario: str, steps: int, seed: int, rho_max: float | None) -> dict[str, Any]:
    """Steps/s and episode-start times per world (clean pass), stage shares (timed pass)."""
    n, policy, pool, _, prefetch = SCENARIOS[scenario]
    lo = 1 if policy == "random-28" else 0

    def ready_env(seed: int):  # noqa: ANN202
        env = _env(scenario, rho_max, seed)
        env.reset()
        rng = np.random.default_rng(seed)
        for _ in range(200 if pool <= 16 else 10):  # JIT, allocations; warm: fill the map cache
            env.step(rng.integers(lo, 29, n))
        if prefetch and pool <= 16:  # warm: the prefetch helper's maps are cached too
            env.prefetch_stats(settle=True)
        return env, rng

    env, rng = ready_env(seed)
    starts: list[float] = []
    start = env._start

    def timed_start(i: int) -> bool:
        t0 = time.perf_counter()
        ok = start(i)
        starts.append(time.perf_counter() - t0)
        return ok

    env._start = timed_start
    before = env.prefetch_stats() if prefetch else None
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(rng.integers(lo, 29, n))
    wall = time.perf_counter() - t0
    out: dict[str, Any] = {
        "steps_per_s": n * steps / wall,
        "episode_starts": len(starts),
        "start_ms_median": 1e3 * statistics.median(starts) if starts else float("nan"),
        "start_ms_p99": 1e3 * float(np.percentile(starts, 99)) if starts else float("nan"),
    }
    if before is not None:  # starts the helper had prepared (or was finishing), and those not
        after = env.prefetch_stats()
        for part in ("hits", "waits", "misses"):
            out[f"prefetch_{part}"] = after.get(part, 0) - before.get(part, 0)
    env.close()
    env, rng = ready_env(seed + 1000)  # other episodes: none of their goal fields is cached yet
    with stage_timer() as tm:
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(rng.integers(lo, 29, n))
        wall = time.perf_counter() - t0
    shares = {k: v / wall for k, v in tm.seconds.items()}
    shares["outside the env"] = max(0.0, 1.0 - sum(shares.values()))
    out["shares"] = shares
    return out


def child_main(args: argparse.Namespace) -> None:
    """One repeat of every scenario, printed as JSON (run in a subprocess per revision)."""
    if args.threads is not None:
        from scorecard.simulator import kernels

        kernels.set_threads(args.threads)
    res = {s: run_scenario(s, args.steps, args.seed, args.rho_max) for s in args.scenarios}
    print(json.dumps(res))


def _import_shim(tree: Path, shim: Path) -> None:
    """A folder whose scorecard package maps onto `tree`'s source folders: src/scorecard/<part>,
    or <part> at the top of the tree where a revision keeps it there."""
    pkg = shim / "scorecard"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    source = tree / "src" / "scorecard" if (tree / "src" / "scorecard").is_dir() else tree
    for part in ("simulator", "service", "client", "trainer", "cli"):
        if (source / part).is_dir():
            (pkg / part).symlink_to(source / part, target_is_directory=True)


def _run_child(args: argparse.Namespace, scenarios: list[str], pythonpath: str | None, seed: int) -> dict:
    cmd = [
        sys.executable,
        __file__,
        "--child",
        "--steps",
        str(args.steps),
        "--seed",
        str(seed),
        "--scenarios",
        ",".join(scenarios),
    ]
    if args.rho_max is not None:
        cmd += ["--rho-max", str(args.rho_max)]
    if args.threads is not None:
        cmd += ["--threads", str(args.threads)]
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    return json.loads(subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout)


def _fmt_share(shares: dict[str, float]) -> str:
    top = sorted(shares.items(), key=lambda kv: -kv[1])
    return ", ".join(f"{k} {v:.0%}" for k, v in top if v >= 0.02)


def compare_main(args: argparse.Namespace) -> None:
    root = Path(__file__).resolve().parent.parent
    versions: dict[str, str | None] = {"current": None}
    tmp = None
    if args.ref:
        tmp = tempfile.TemporaryDirectory()
        tree = Path(tmp.name) / "tree"
        subprocess.run(
            ["git", "-C", str(root), "worktree", "add", "--detach", str(tree), args.ref],
            check=True,
            capture_output=True,
        )
        _import_shim(tree, Path(tmp.name) / "shim")
        versions = {args.ref: str(Path(tmp.name) / "shim"), "current": None}
    runs: dict[str, list[dict]] = {v: [] for v in versions}
    try:
        for r in range(args.repeats):
            for name, path in versions.items():
                # One process per scenario: maps and goal fields cached by one scenario would
                # make the next one warm.
                run: dict = {}
                for scen in args.scenarios:
                    if name == "current" or _without_options(scen) == scen:
                        run.update(_run_child(args, [scen], path, seed=r))
                runs[name].append(run)
                print(f"repeat {r + 1}/{args.repeats}: {name} done", file=sys.stderr, flush=True)
    finally:
        if tmp is not None:
            subprocess.run(
                ["git", "-C", str(root), "worktree", "remove", "--force", str(Path(tmp.name) / "tree")],
                check=False,
                capture_output=True,
            )
            tmp.cleanup()
    if args.json:  # first: a run's figures outlive a failure to print them
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(
            json.dumps(
                {
                    "command": " ".join(["python", "benchmarks/simulator_bench.py", *sys.argv[1:]]),
                    "steps": args.steps,
                    "repeats": args.repeats,
                    "rho_max": args.rho_max,
                    "threads": args.threads,
                    "ref": args.ref,
                    "scenarios": args.scenarios,
                    "runs": runs,
                },
                indent=1,
            )
        )
    print(report(runs, args.scenarios, args.ref))


def report(runs: dict[str, list[dict]], scenarios: list[str], ref: str | None) -> str:
    """The tables of one run, as printed: `runs` maps each version (the ref first) to its repeats."""
    lines: list[str] = []

    def emit(line: str = "") -> None:
        lines.extend(line.split("\n"))

    def med(name: str, scen: str, key: str) -> float:
        vals = [run[scen][key] for run in runs[name] if scen in run]
        return statistics.median(vals) if vals else float("nan")

    def shares(name: str, scen: str) -> dict[str, float]:
        rows = [run[scen]["shares"] for run in runs[name] if scen in run]
        return {k: statistics.median(r[k] for r in rows) for k in rows[0]} if rows else {}

    names = list(runs)
    head = " | ".join(f"{n} steps/s" for n in names)
    ratio = " | current / ref" if ref else ""
    emit(f"| scenario | {head}{ratio} | start ms median / p99 ({' ; '.join(names)}) |")
    emit("|---|" + "---:|" * (len(names) + (1 if ref else 0)) + "---|")
    for scen in scenarios:
        sps = [med(n, scen, "steps_per_s") for n in names]
        cells = " | ".join("-" if np.isnan(v) else f"{v:,.0f}" for v in sps)
        rat = ""
        if ref:  # an option the ref lacks: against the ref's row without it
            ref_scen = scen if scen in runs[names[0]][0] else _without_options(scen)
            ref_sps = med(names[0], ref_scen, "steps_per_s")
            rat = " | -" if np.isnan(ref_sps) else f" | {sps[-1] / ref_sps:.2f}x"
        st = " ; ".join(
            "-"
            if np.isnan(med(n, scen, "start_ms_median"))
            else f"{med(n, scen, 'start_ms_median'):.1f} / {med(n, scen, 'start_ms_p99'):.1f}"
            for n in names
        )
        emit(f"| {scen} | {cells}{rat} | {st} |")
    if ref:
        emit("\nPer repeat, current / ref (same repeat; options the ref lacks against its row without them):")
        for scen in scenarios:
            ref_scen = scen if scen in runs[names[0]][0] else _without_options(scen)
            pairs = [
                (cur[scen]["steps_per_s"], old[ref_scen]["steps_per_s"])
                for cur, old in zip(runs["current"], runs[names[0]])
                if scen in cur and ref_scen in old
            ]
            if pairs:
                emit(f"- {scen}: " + ", ".join(f"{c / r:.2f}x" for c, r in pairs))
    for scen in scenarios:
        counts = [
            (run[scen]["prefetch_hits"], run[scen].get("prefetch_waits", 0), run[scen]["prefetch_misses"])
            for run in runs["current"]
            if "prefetch_hits" in run.get(scen, {})
        ]
        if counts:
            emit(
                f"\n{scen}: episode starts prepared by the helper (of which it was finishing) "
                "/ computed by the env, per repeat: " + ", ".join(f"{h} ({w}) / {m}" for h, w, m in counts)
            )
    emit()
    emit("Time shares (median over repeats, stages of 2% or more):")
    emit()
    emit("| scenario | version | shares |")
    emit("|---|---|---|")
    for scen in scenarios:
        for n in names:
            sh = shares(n, scen)
            if sh:
                emit(f"| {scen} | {n} | {_fmt_share(sh)} |")
    return "\n".join(lines)


def policy_costs(num_envs: int = 16, calls: int = 200, seed: int = 0) -> dict[str, float]:
    """Median ms per `num_envs`-world decision of each scripted baseline, printed as a table."""
    from scorecard.simulator import SimConfig, make_vector_env
    from scorecard.simulator.baselines import BASELINES

    env = make_vector_env(num_envs, SimConfig(crowd={"density": 0.2}), seed=seed)
    obs, _ = env.reset()
    rng = np.random.default_rng(seed)
    print(f"| policy | ms per {num_envs}-world decision (median of {calls}) |")
    print("|---|---:|")
    medians: dict[str, float] = {}
    for name, cls in BASELINES.items():
        policy = cls()
        for _ in range(10):
            policy(obs, env)
        times = []
        for _ in range(calls):
            t0 = time.perf_counter()
            policy(obs, env)
            times.append(time.perf_counter() - t0)
            obs, *_ = env.step(rng.integers(1, 29, num_envs))
        medians[name] = statistics.median(times) * 1e3
        print(f"| {name} | {medians[name]:.2f} |")
    return medians


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--policies", action="store_true", help="time the scripted policies instead")
    ap.add_argument(
        "--rho-max",
        type=float,
        default=None,
        help="draw each episode's density from U[0, RHO_MAX] as training does (default: a fixed density of 0.2)",
    )
    ap.add_argument(
        "--threads",
        type=int,
        default=None,
        help="threads of the crowd kernels (default: numba's, all cores; training uses 1)",
    )
    ap.add_argument("--ref", default=None, help="git revision to measure side by side")
    ap.add_argument(
        "--scenarios",
        type=lambda s: s.split(","),
        default=DEFAULT_SCENARIOS,
        help="comma-separated scenario names (default: all)",
    )
    ap.add_argument("--json", default=None, help="write the raw figures here")
    ap.add_argument(
        "--from-json",
        default=None,
        metavar="PATH",
        help="print the tables of a run saved with --json, measuring nothing",
    )
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    unknown = [s for s in args.scenarios if s not in SCENARIOS]
    if unknown:
        ap.error(f"unknown scenarios {unknown}; choose from {list(SCENARIOS)}")
    if args.policies:
        if args.threads is not None:
            from scorecard.simulator import kernels

            kernels.set_threads(args.threads)
        medians = policy_costs()
        if args.json:
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(
                json.dumps(
                    {
                        "command": " ".join(["python", "benchmarks/simulator_bench.py", *sys.argv[1:]]),
                        "ms_per_decision_median": medians,
                    },
                    indent=1,
                )
            )
    elif args.child:
        child_main(args)
    elif args.from_json:
        saved = json.loads(Path(args.from_json).read_text())
        scenarios = saved.get("scenarios") or list(saved["runs"]["current"][0])
        print(report(saved["runs"], scenarios, saved["ref"]))
    else:
        compare_main(args)


if __name__ == "__main__":
    main()
