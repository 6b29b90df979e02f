"""Simulator throughput: aggregate decision steps/s for 1 and 16 worlds at density 0.2, random policy.

Prints median steps/s over repeats and the share of time per stage (crowd, physics, LiDAR,
observation, resets, other). "random-28" draws uniformly among the 28 non-STOP actions (episodes
run to the step budget); "random-29" includes STOP, so episodes last ~29 decisions and resets
dominate. Resets are measured twice: "cold" draws maps from the default 256-map pool, so most
resets generate a map and its crowd fields (what the first hours of training see); "warm" uses
a 16-map pool that is already cached, so a reset costs episode sampling (goal fast-marching
field), crowd spawn and the episode record (T* path).

    python benchmarks/simulator_bench.py [--steps 150] [--repeats 3]
    python benchmarks/simulator_bench.py --rho-max 0.1 --threads 1   # densities and threads as in training
    python benchmarks/simulator_bench.py --policies   # cost of each scripted policy's decision

`--policies` times one call of every scripted baseline (simulator/baselines.py) for 16 worlds at
density 0.2, the worlds driven by random non-STOP actions between calls: the cost a trainer pays
per rollout step to label it with a teacher (trainer/teacher.py).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from scorecard.simulator import SimConfig, make_vector_env


def run(num_envs: int, steps: int, policy: str, seed: int,
        crowd: dict | None = None) -> tuple[float, dict[str, float]]:
    warm = policy.endswith("warm")
    cfg = SimConfig(crowd=crowd or {"density": 0.2}, map_pool_size=16 if warm else 256)
    env = make_vector_env(num_envs, cfg, seed=seed)
    env.reset()
    rng = np.random.default_rng(seed)
    lo = 1 if policy == "random-28" else 0
    for _ in range(200 if warm else 10):  # JIT, allocations; "warm": fill the map cache
        env.step(rng.integers(lo, 29, num_envs))
    tm = env.world.timers
    tm.__init__()
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(rng.integers(lo, 29, num_envs))
    wall = time.perf_counter() - t0
    stages = {k: getattr(tm, k) for k in ("crowd", "physics", "lidar", "observation", "reset", "other")}
    stages["python/env glue"] = max(0.0, wall - sum(stages.values()))
    return num_envs * steps / wall, {k: v / wall for k, v in stages.items()}


def policy_costs(num_envs: int = 16, calls: int = 200, seed: int = 0) -> None:
    from scorecard.simulator.baselines import BASELINES

    env = make_vector_env(num_envs, SimConfig(crowd={"density": 0.2}), seed=seed)
    obs, _ = env.reset()
    rng = np.random.default_rng(seed)
    print(f"| policy | ms per {num_envs}-world decision (median of {calls}) |")
    print("|---|---:|")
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
        print(f"| {name} | {statistics.median(times) * 1e3:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--policies", action="store_true", help="time the scripted policies instead")
    ap.add_argument("--rho-max", type=float, default=None,
                    help="draw each episode's density from U[0, RHO_MAX] as training does "
                    "(default: a fixed density of 0.2)")
    ap.add_argument("--threads", type=int, default=None,
                    help="threads of the crowd kernels (default: numba's, all cores; training uses 1)")
    args = ap.parse_args()
    if args.threads is not None:
        from scorecard.simulator import kernels

        kernels.set_threads(args.threads)
    crowd = None if args.rho_max is None else {"rho_max": args.rho_max}
    if args.policies:
        policy_costs()
        return
    print("| worlds | policy | decision steps/s (median) | crowd | physics | LiDAR | obs | resets | other+glue |")
    print("|---|---|---|---|---|---|---|---|---|")
    for policy in ("random-28", "random-29 cold", "random-29 warm"):
        for n in (1, 16):
            res = [run(n, args.steps, policy, seed=r, crowd=crowd) for r in range(args.repeats)]
            sps = statistics.median(r[0] for r in res)
            share = {k: statistics.median(r[1][k] for r in res) for k in res[0][1]}
            other = share["other"] + share["python/env glue"]
            print(f"| {n} | {policy} | {sps:,.0f} | {share['crowd']:.0%} | {share['physics']:.0%} | "
                  f"{share['lidar']:.0%} | {share['observation']:.0%} | {share['reset']:.0%} | {other:.0%} |")


if __name__ == "__main__":
    main()
