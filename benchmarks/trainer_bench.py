"""Training throughput of the PPO-GRU trainer vs sb3-contrib RecurrentPPO on the same env.

Environment steps per second, rollout (acting + simulating) and update (PPO epochs) measured
separately, on the same batched vector env, with networks of comparable size. sb3-contrib is
imported lazily: without it the peer is skipped with a message.

    python benchmarks/trainer_bench.py                    # simulator, 16 worlds, rho 0.1
    python benchmarks/trainer_bench.py --env fake         # trainer only, no simulator
    python benchmarks/trainer_bench.py --map-pool 16      # worlds on 16 maps, cached after warm-up
    python benchmarks/trainer_bench.py --map-pool 16 --goals-per-map 16   # goal fields kept too
    python benchmarks/trainer_bench.py --json bench.json  # also write the numbers
    # latency-bound workers: every step takes >= 0.1 s (10 Hz robots), 4 worlds per worker
    python benchmarks/trainer_bench.py --step-period 0.1 --worlds-per-worker 4 \
        --cpus-per-worker 0.25 --order ray1,ray2,ray4,ray8 --skip-sb3

"ours-pipelined" is our trainer with `run.pipeline: true`: rollouts in a worker process, one
update ahead of the PPO update in this one (src/scorecard/trainer/collector.py), so it uses both cores where
the others use one. Its rollout column is the worker's own time; its total is wall time.

"rayN" rows collect on N Ray actors. By default they split `--envs` worlds between them; with
`--worlds-per-worker W` every actor brings W worlds of its own (N x W in all: weak scaling, as
robots joining a fleet would), and the summary gives each row's throughput over N times the
one-worker row of the same repeat ("of linear"). `--step-period S` makes every step of a
vector env take at least S seconds (`env.step_period_s`): workers that mostly wait, as a robot
at its control period or a remote simulator would, so that what is measured is the collector's
own overhead per worker and the learner's cap, not the sharing of this machine's cores.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import time
from typing import Any

import numpy as np
import torch


def make_env_factory(
    kind: str, map_pool: int | None, goals_per_map: int | None = None, prefetch: bool = False, step_period: float = 0.0
) -> Any:
    """An EnvFactory (num_envs, rho, seed) -> vector env that pickles (the pipelined worker
    builds its own); `prefetch`: the simulator prepares next episodes in a helper process;
    `step_period`: every step takes at least this many seconds (env.step_period_s)."""
    if kind == "fake":
        if step_period:
            raise SystemExit("--step-period paces the simulator's worlds: use --env sim")
        from scorecard.trainer.fake_env import FakeFactory

        return FakeFactory(500)
    from scorecard.trainer.envs import SimulatorFactory

    overrides: dict[str, Any] = {} if map_pool is None else {"map_pool_size": map_pool}
    if goals_per_map is not None:
        overrides["goals_per_map"] = goals_per_map
    if step_period:
        return SimulatorFactory(overrides, prefetch, step_period)
    # Without prefetch, the call an earlier revision's factory takes too (env_limit_bench --ref).
    return SimulatorFactory(overrides, prefetch) if prefetch else SimulatorFactory(overrides)


def _train_config(
    num_envs: int,
    num_steps: int,
    hidden: int,
    stop_logit_init: float,
    threads: int,
    collector: str,
    workers: int = 1,
    compile_acting: bool = False,
    cpus_per_worker: float = 1.0,
) -> Any:
    from scorecard.trainer.config import TrainConfig

    return TrainConfig.model_validate(
        {
            "agent": {"hidden_size": hidden, "stop_logit_init": stop_logit_init},
            "ppo": {"num_envs": num_envs, "num_steps": num_steps},
            "run": {
                "torch_threads": threads,
                "sim_threads": 1,
                "collector": collector,
                "ray": {"workers": workers, "cpus_per_worker": cpus_per_worker},
                "compile_acting": compile_acting,
            },
        }
    )


COLLECTOR_NAMES = {
    "inline": "ours (PPO-GRU)",
    "pipeline": "ours-pipelined (2 processes)",
    "ray": "ours-ray ({} worker{})",
}
COMPILED = ", compiled acting"  # name suffix of the rows with run.compile_acting
COMPILABLE = ("ours", "pipelined", "rayN")  # --order runs that take a -c suffix
RUNS = (*COMPILABLE, "env", "sb3", "forward")
RAY_RUN = re.compile(r"ray([1-9][0-9]*)")  # rayN: N Ray workers


def run_kind(name: str) -> str:
    """The kind of an --order run: rayN for any N, else the name itself."""
    return "rayN" if RAY_RUN.fullmatch(name) else name


def bench_ours(
    factory: Any,
    rho: float,
    num_envs: int,
    num_steps: int,
    updates: int,
    hidden: int,
    stop_logit_init: float = 0.0,
    threads: int = 1,
    collector: str = "inline",
    workers: int = 1,
    compile_acting: bool = False,
    cpus_per_worker: float = 1.0,
) -> dict:
    """Our trainer's loop: rollouts from the worlds in this process, from a worker process one
    update ahead (pipeline), or from Ray actors one update ahead (ray, the worlds split over
    `workers`), then GAE and the PPO update. `compile_acting`: run.compile_acting (the compile
    happens in the warm-up rollout, which is not timed); `cpus_per_worker`: run.ray's
    reservation per actor (below 1 for workers that mostly wait)."""
    from scorecard.trainer.agent import Agent
    from scorecard.trainer.collector import RolloutPlan
    from scorecard.trainer.ppo import ppo_update
    from scorecard.trainer.rollout import RolloutStorage
    from scorecard.trainer.train import make_collector

    cfg = _train_config(
        num_envs, num_steps, hidden, stop_logit_init, threads, collector, workers, compile_acting, cpus_per_worker
    )
    plan = RolloutPlan(rho=rho, allow_stop=True, teacher_weight=0.0, seed=0)
    source = make_collector(cfg, factory, plan, torch_seed=0)
    broadcast: list[float] = []
    try:
        # stop_logit_init 0 by default: the same near-uniform initial policy as the peer's, so
        # both see the same episode lengths (and simulator reset load) from a fresh start.
        agent = Agent(cfg.agent, **source.obs_dims)
        opt = torch.optim.Adam(agent.parameters(), lr=cfg.ppo.learning_rate, eps=1e-5)
        storage = RolloutStorage(num_steps, num_envs, source.obs_layout, hidden)
        t_roll, t_upd, t_wall = [], [], []
        for i in range(updates + 1):  # the first iteration is warm-up
            t0 = time.perf_counter()
            source.collect(agent, storage, plan, plan if i < updates else None)
            t1 = time.perf_counter()
            storage.set_advantages()
            ppo_update(agent, opt, storage, cfg.ppo)
            t2 = time.perf_counter()
            if i:
                t_roll.append(source.rollout_seconds)  # the workers' own time when not inline
                t_upd.append(t2 - t1)
                t_wall.append(t2 - t0)
                broadcast.append(source.stats().get("perf/broadcast_s", 0.0))
    finally:
        source.close()
    name = COLLECTOR_NAMES[collector].format(workers, "s" if workers > 1 else "")
    name += COMPILED if compile_acting else ""
    out = _result(
        name,
        num_envs * num_steps,
        t_roll,
        t_upd,
        sum(p.numel() for p in agent.parameters()),
        t_wall if collector != "inline" else None,
    )
    out |= {
        "collector": collector,
        "workers": workers,
        "worlds_per_worker": num_envs // workers,
        "compile_acting": compile_acting,
    }
    if collector == "ray":
        out["put_s"] = float(np.median(broadcast))
    return out


def bench_env(factory: Any, rho: float, num_envs: int, num_steps: int, updates: int) -> dict:
    """The environment alone in the same setting: uniform random actions, no agent."""
    envs = factory(num_envs, rho, 0)
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    n = envs.single_action_space.n
    times = []
    for i in range(updates + 1):  # the first rollout's worth of steps is warm-up
        t0 = time.perf_counter()
        for _ in range(num_steps):
            envs.step(rng.integers(0, n, num_envs))
        if i:
            times.append(time.perf_counter() - t0)
        elif hasattr(envs, "prefetch_stats"):  # warm: the prefetch helper's maps too
            envs.prefetch_stats(settle=True)
    envs.close()
    steps = num_envs * num_steps * len(times)
    return {
        "name": "environment alone (random actions)",
        "env_sps": steps / float(np.sum(times)),
        "iterations": len(times),
    }


def bench_forward(
    factory: Any,
    rho: float,
    num_envs: int,
    hidden: int,
    stop_logit_init: float,
    threads: int,
    steps: int = 200,
    rounds: int = 7,
) -> dict:
    """The acting forward alone, eager against compiled (run.compile_acting): one batch of real
    observations of `num_envs` worlds, `steps` decisions per round, the two interleaved over
    `rounds` rounds; ms per decision of all the worlds, medians over the rounds."""
    from scorecard.trainer.acting import CompiledActing
    from scorecard.trainer.agent import Agent
    from scorecard.trainer.envs import obs_dims
    from scorecard.trainer.rollout import obs_to_torch

    envs = factory(num_envs, rho, 0)
    obs, _ = envs.reset(seed=0)
    cfg = _train_config(num_envs, 2, hidden, stop_logit_init, threads, "inline")
    agent = Agent(cfg.agent, **obs_dims(envs))
    envs.close()
    o, h = obs_to_torch(obs), torch.zeros(num_envs, hidden)
    start = torch.zeros(num_envs, dtype=torch.bool)
    acts = {"eager": agent.step, "compiled": CompiledActing(agent, num_envs)}
    ms: dict[str, list[float]] = {k: [] for k in acts}
    with torch.inference_mode():
        for act in acts.values():  # warm-up: the compile, first allocations
            act(o, h, start)
        for _ in range(rounds):
            for k, act in acts.items():
                t0 = time.perf_counter()
                for _ in range(steps):
                    act(o, h, start)
                ms[k].append((time.perf_counter() - t0) / steps * 1e3)
    eager, compiled = float(np.median(ms["eager"])), float(np.median(ms["compiled"]))
    return {
        "name": f"acting forward alone, {num_envs} worlds",
        "forward_ms_eager": eager,
        "forward_ms_compiled": compiled,
        "compiled_over_eager": compiled / eager,
        "rounds_ms": ms,
    }


def bench_broadcast(hidden: int, actors: int, repeats: int = 20) -> dict:
    """What one weight broadcast costs: ray.put of the agent's state dict, then every actor
    receiving and unpickling it (on one machine, through the shared-memory object store)."""
    import ray

    from scorecard.trainer.agent import Agent
    from scorecard.trainer.config import AgentConfig

    @ray.remote(num_cpus=0)
    class Sink:
        def take(self, weights: dict) -> int:
            return len(weights)

    state = Agent(AgentConfig(hidden_size=hidden)).state_dict()
    sinks = [Sink.remote() for _ in range(actors)]
    ray.get([s.take.remote({}) for s in sinks])
    put, total = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ref = ray.put(state)
        t1 = time.perf_counter()
        ray.get([s.take.remote(ref) for s in sinks])
        total.append(time.perf_counter() - t0)
        put.append(t1 - t0)
    for s in sinks:
        ray.kill(s)
    nbytes = sum(t.numel() * t.element_size() for t in state.values())
    return {"actors": actors, "bytes": nbytes, "put_s": float(np.median(put)), "broadcast_s": float(np.median(total))}


class _SB3Adapter:
    """Presents a gymnasium 1.x vector env (autoreset SAME_STEP) as an SB3 VecEnv."""

    def __new__(cls, venv: Any):
        from stable_baselines3.common.vec_env import VecEnv

        class Adapter(VecEnv):
            def __init__(self, v: Any):
                self.v = v
                super().__init__(v.num_envs, v.single_observation_space, v.single_action_space)
                self._actions = None

            def reset(self):
                obs, _ = self.v.reset()
                return obs

            def step_async(self, actions):
                self._actions = actions

            def step_wait(self):
                obs, rew, term, trunc, infos = self.v.step(self._actions)
                done = np.asarray(term) | np.asarray(trunc)
                out_infos = [{} for _ in range(self.num_envs)]
                for i in np.nonzero(done)[0]:
                    fo = infos["final_obs"][i]
                    out_infos[i]["terminal_observation"] = fo
                    out_infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                return obs, np.asarray(rew, np.float32), done, out_infos

            def close(self):
                self.v.close()

            def get_attr(self, attr_name, indices=None):
                return [None] * self.num_envs

            def set_attr(self, attr_name, value, indices=None):
                pass

            def env_method(self, method_name, *args, indices=None, **kwargs):
                return [None] * self.num_envs

            def env_is_wrapped(self, wrapper_class, indices=None):
                return [False] * self.num_envs

        return Adapter(venv)


def bench_sb3(factory: Any, rho: float, num_envs: int, num_steps: int, updates: int, hidden: int) -> dict:
    try:
        from sb3_contrib import RecurrentPPO
    except ImportError:
        return {"name": "sb3-contrib RecurrentPPO", "skipped": "sb3-contrib not installed (pip install sb3-contrib)"}
    venv = _SB3Adapter(factory(num_envs, rho, 0))
    # Same PPO schedule as ours: 128-step rollouts, 2 epochs, 2 minibatches; LSTM of the same
    # width as our GRU, one shared recurrent layer, linear heads (like ours).
    model = RecurrentPPO(
        "MultiInputLstmPolicy",
        venv,
        n_steps=num_steps,
        batch_size=num_steps * num_envs // 2,
        n_epochs=2,
        learning_rate=2.5e-4,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.01,
        vf_coef=0.5,
        max_grad_norm=0.5,
        device="cpu",
        verbose=0,
        policy_kwargs={
            "lstm_hidden_size": hidden,
            "n_lstm_layers": 1,
            "shared_lstm": True,
            "enable_critic_lstm": False,
            "net_arch": {"pi": [], "vf": []},
        },
    )
    t_roll, t_upd = [], []
    collect, train = model.collect_rollouts, model.train

    def timed_collect(*a, **k):
        t = time.perf_counter()
        r = collect(*a, **k)
        t_roll.append(time.perf_counter() - t)
        return r

    def timed_train(*a, **k):
        t = time.perf_counter()
        r = train(*a, **k)
        t_upd.append(time.perf_counter() - t)
        return r

    model.collect_rollouts, model.train = timed_collect, timed_train
    model.learn(total_timesteps=(updates + 1) * num_steps * num_envs)
    venv.close()
    return _result(
        "sb3-contrib RecurrentPPO",
        num_envs * num_steps,
        t_roll[1:],
        t_upd[1:],
        sum(p.numel() for p in model.policy.parameters()),
    )


def _result(
    name: str, steps: int, t_roll: list[float], t_upd: list[float], params: int, t_wall: list[float] | None = None
) -> dict:
    """Steps/s of each phase; total from the wall time where the phases overlap, else their sum."""
    r, u = float(np.sum(t_roll)), float(np.sum(t_upd))
    n = steps * len(t_roll)
    total = float(np.sum(t_wall)) if t_wall is not None else r + u
    return {
        "name": name,
        "params": params,
        "rollout_sps": n / r,
        "update_sps": n / u,
        "total_sps": n / total,
        "iterations": len(t_roll),
        "steps_per_rollout": steps,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", choices=("sim", "fake"), default="sim")
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--steps", type=int, default=128)
    ap.add_argument("--updates", type=int, default=4)
    ap.add_argument("--hidden", type=int, default=128)
    ap.add_argument("--rho", type=float, default=0.1, help="crowd rho_max (simulator)")
    ap.add_argument(
        "--map-pool",
        type=int,
        default=None,
        help="maps the worlds are drawn from (simulator; default: the training "
        "pool of 256, most of which are generated during a short benchmark)",
    )
    ap.add_argument(
        "--goals-per-map",
        type=int,
        default=None,
        help="simulator goals_per_map (goal fields kept per map; default: any cell)",
    )
    ap.add_argument(
        "--prefetch", action="store_true", help="the simulator prepares each world's next episode in a helper process"
    )
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--step-period",
        type=float,
        default=0.0,
        metavar="S",
        help="every step of a vector env takes at least S seconds (env.step_period_s:"
        " latency-bound worlds; simulator only)",
    )
    ap.add_argument(
        "--worlds-per-worker",
        type=int,
        default=None,
        metavar="W",
        help="rayN rows: every worker brings W worlds of its own (N x W in all, "
        "weak scaling); default: the --envs worlds split between the N workers",
    )
    ap.add_argument(
        "--cpus-per-worker",
        type=float,
        default=1.0,
        help="run.ray.cpus_per_worker of the rayN rows (below 1 lets more workers "
        "than cores start, for latency-bound workers)",
    )
    ap.add_argument(
        "--stop-logit-init",
        type=float,
        default=0.0,
        help="our STOP bias at init (training recipe: -2; 0 = parity with the peer)",
    )
    ap.add_argument("--skip-sb3", action="store_true")
    ap.add_argument(
        "--order",
        default="ours,sb3,ours",
        help="comma-separated runs, in order: ours, sb3, pipelined, rayN (N Ray "
        "actors on a local Ray instance: ray1, ray2, ray8, ...), "
        "env (the environment alone, random actions), forward (the acting "
        "forward alone, eager and compiled); a -c suffix on ours, pipelined or "
        "rayN turns on run.compile_acting",
    )
    ap.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="play the whole order this many times; the summary gives medians, and "
        "each row's ratio to the environment alone of its own repeat",
    )
    ap.add_argument(
        "--budget-steps",
        type=float,
        default=100e6,
        help="training budget the scaling model sizes a machine for (the paper "
        "states none; 100M env steps is an assumption)",
    )
    ap.add_argument(
        "--link-gbps", type=float, default=10.0, help="network bandwidth between nodes assumed by the scaling model"
    )
    ap.add_argument("--json", default=None)
    ap.add_argument(
        "--from-json",
        default=None,
        metavar="PATH",
        help="print the summary of an earlier --repeats run from its JSON (with "
        "--json, write the JSON again with the summary recomputed); runs nothing",
    )
    args = ap.parse_args()
    if args.from_json:
        reprint(args.from_json, args.json)
        return
    torch.set_num_threads(args.threads)
    if args.env == "sim":  # as in training (run.sim_threads = 1); numba would take both cores
        from scorecard.trainer.envs import set_sim_threads

        set_sim_threads(1)
    factory = make_env_factory(args.env, args.map_pool, args.goals_per_map, args.prefetch, args.step_period)
    if args.env == "sim" and args.goals_per_map:
        # Steady state, as for the map cache: the kept goal fields are computed once per map in
        # a run's first minutes, so this process computes them before timing. Worker processes
        # (pipelined, Ray) compute theirs when a goal is first drawn.
        from scorecard.simulator.episodes import warm_goal_fields
        from scorecard.trainer.envs import sim_config

        warm_goal_fields(sim_config(factory.overrides))
    order = args.order.split(",")
    started_ray = False
    if any(n.startswith("ray") for n in order):
        from scorecard.trainer.cluster import connect

        started_ray = connect(None)  # one local instance for every Ray row
    # The simulator caches maps process-wide, so whoever runs first pays for map generation.
    # Default order ours, sb3, ours: compare the second "ours" row (warm cache) with sb3.
    results, broadcasts = [], []
    common = (factory, args.rho, args.envs, args.steps, args.updates, args.hidden, args.stop_logit_init, args.threads)
    for token in order:
        kind = run_kind(token.removesuffix("-c"))
        if kind not in RUNS or (token.endswith("-c") and kind not in COMPILABLE):
            raise SystemExit(f"unknown run {token!r} in --order")
    for repeat in range(args.repeats):
        for token in order:
            name, compiled = token.removesuffix("-c"), token.endswith("-c")
            row: dict | None = None
            if name == "ours":
                row = bench_ours(*common, compile_acting=compiled)
            elif name == "pipelined":
                row = bench_ours(*common, collector="pipeline", compile_acting=compiled)
            elif run_kind(name) == "rayN":
                workers = int(name[3:])
                envs = args.envs if args.worlds_per_worker is None else (workers * args.worlds_per_worker)
                row = bench_ours(
                    factory,
                    args.rho,
                    envs,
                    args.steps,
                    args.updates,
                    args.hidden,
                    args.stop_logit_init,
                    args.threads,
                    collector="ray",
                    workers=workers,
                    compile_acting=compiled,
                    cpus_per_worker=args.cpus_per_worker,
                )
            elif name == "env":
                row = bench_env(factory, args.rho, args.envs, args.steps, args.updates)
            elif name == "forward":
                row = bench_forward(factory, args.rho, args.envs, args.hidden, args.stop_logit_init, args.threads)
            elif not args.skip_sb3:
                row = bench_sb3(factory, args.rho, args.envs, args.steps, args.updates, args.hidden)
            if row is not None:
                results.append(row | {"repeat": repeat})
    if started_ray or any(n.startswith("ray") for n in order):
        broadcasts = [bench_broadcast(args.hidden, n) for n in (1, 2)]
    model = None
    ray1 = [r for r in results if r.get("collector") == "ray" and r["workers"] == 1 and not r["compile_acting"]]
    if ray1 and broadcasts:
        # The learner's cap: its update rate in the largest Ray row (the biggest batch it
        # updated on), median over the repeats.
        most = max(r["workers"] for r in results if r.get("collector") == "ray")
        cap = float(
            np.median(
                [
                    r["update_sps"]
                    for r in results
                    if r.get("collector") == "ray" and r["workers"] == most and not r["compile_acting"]
                ]
            )
        )
        model = scaling_model(
            ray1[-1],
            broadcasts,
            rollout_bytes_per_step(factory, args),
            args.budget_steps,
            args.link_gbps,
            learner_update_sps=cap,
            learner_workers=most,
        )
    if started_ray:
        from scorecard.trainer.cluster import disconnect

        disconnect(started_ray)
    print(
        f"env={args.env} worlds={args.envs} rollout={args.steps} hidden={args.hidden} "
        f"map_pool={args.map_pool or 'default'} goals_per_map={args.goals_per_map or 'any'} "
        f"prefetch={args.prefetch} step_period={args.step_period} "
        f"worlds_per_worker={args.worlds_per_worker or 'split'} "
        f"threads={args.threads} cpu={platform.processor() or platform.machine()} "
        f"cores={os.cpu_count()} load={os.getloadavg()[0]:.1f}"
    )
    print(f"{'trainer':46s} {'params':>8s} {'rollout sps':>12s} {'update sps':>11s} {'total sps':>10s}")
    env_rows = [r for r in results if "env_sps" in r]
    for r in results:
        if "skipped" in r:
            print(f"{r['name']:46s} skipped: {r['skipped']}")
        elif "env_sps" in r:
            print(f"{r['name']:46s} {'':8s} {'':12s} {'':11s} {r['env_sps']:10.0f}")
        elif "forward_ms_eager" in r:
            print(forward_line(r))
        else:
            print(
                f"{r['name']:46s} {r['params']:8d} {r['rollout_sps']:12.0f} "
                f"{r['update_sps']:11.0f} {r['total_sps']:10.0f}"
            )
    peer = [r for r in results if r["name"].startswith("sb3") and "skipped" not in r]
    for name in dict.fromkeys(r["name"] for r in results if "rollout_sps" in r and r.get("collector")):
        ours = [r for r in results if r["name"] == name]
        if peer:
            o, q = ours[-1], peer[-1]
            print(
                f"speed-up, last {o['name']} vs peer: "
                f"rollout {o['rollout_sps'] / q['rollout_sps']:.2f}x, "
                f"update {o['update_sps'] / q['update_sps']:.2f}x, "
                f"total {o['total_sps'] / q['total_sps']:.2f}x"
            )
        if env_rows:
            print(f"{ours[-1]['name']}: {ours[-1]['total_sps'] / env_rows[-1]['env_sps']:.2f} of the environment alone")
    rays = {r["workers"]: r for r in results if r.get("collector") == "ray" and not r["compile_acting"]}
    for n in sorted(rays):
        if n > 1 and 1 in rays:
            print(f"ray, {n} workers vs 1: {rays[n]['total_sps'] / rays[1]['total_sps']:.2f}x (linear: {n}x)")
    summary = summarize(results) if args.repeats > 1 else None
    if summary is not None:
        print_summary(summary, args.repeats)
    if model is not None:
        print_model(model)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "args": vars(args),
                    "machine": {"cores": os.cpu_count(), "load_1min": os.getloadavg()[0]},
                    "results": results,
                    "summary": summary,
                    "broadcast": broadcasts,
                    "scaling_model": model,
                },
                f,
                indent=2,
            )


def reprint(path: str, out: str | None) -> None:
    with open(path) as f:
        data = json.load(f)
    data["summary"] = summarize(data["results"])
    print_summary(data["summary"], data["args"].get("repeats", 1))
    if out:
        with open(out, "w") as f:
            json.dump(data, f, indent=2)


def summarize(results: list[dict]) -> list[dict]:
    """Per run (in order of first appearance): medians over the repeats, and the median of its
    ratio to the environment alone of the same repeat (the mean of that repeat's env rows), so
    that the machine's drift between repeats cancels out of the ratio."""
    env_of: dict[int, float] = {}
    for rep in {r["repeat"] for r in results}:
        env = [r["env_sps"] for r in results if r["repeat"] == rep and "env_sps" in r]
        if env:
            env_of[rep] = float(np.mean(env))
    out = []
    for name in dict.fromkeys(r["name"] for r in results if "skipped" not in r):
        rows = [r for r in results if r["name"] == name]
        if "forward_ms_eager" in rows[0]:
            out.append(
                {"name": name, "runs": len(rows)}
                | {
                    k: float(np.median([r[k] for r in rows]))
                    for k in ("forward_ms_eager", "forward_ms_compiled", "compiled_over_eager")
                }
            )
            continue
        total = [r.get("total_sps", r.get("env_sps")) for r in rows]
        entry: dict[str, Any] = {
            "name": name,
            "runs": len(rows),
            "total_sps_median": float(np.median(total)),
            "total_sps_min": float(np.min(total)),
            "total_sps_max": float(np.max(total)),
        }
        if "rollout_sps" in rows[0]:
            entry["rollout_sps_median"] = float(np.median([r["rollout_sps"] for r in rows]))
            entry["update_sps_median"] = float(np.median([r["update_sps"] for r in rows]))
            ratios = [r["total_sps"] / env_of[r["repeat"]] for r in rows if r["repeat"] in env_of]
            if ratios:
                entry |= {
                    "of_env_median": float(np.median(ratios)),
                    "of_env_min": float(np.min(ratios)),
                    "of_env_max": float(np.max(ratios)),
                }
            eager = {
                r["repeat"]: r["total_sps"]
                for r in results
                if r["name"] == name.removesuffix(COMPILED) and name.endswith(COMPILED)
            }
            paired = [r["total_sps"] / eager[r["repeat"]] for r in rows if r["repeat"] in eager]
            if paired:  # compiled over eager, the same collector in the same repeat
                entry |= {
                    "vs_eager_median": float(np.median(paired)),
                    "vs_eager_min": float(np.min(paired)),
                    "vs_eager_max": float(np.max(paired)),
                }
            linear = [
                r["total_sps"] / (r["workers"] * one[r["repeat"]]["total_sps"])
                for r in rows
                if r.get("collector") == "ray" and (one := _one_worker_rows(results, r)).get(r["repeat"])
            ]
            if linear:  # weak scaling: over N x the one-worker row of the same repeat
                entry |= {
                    "of_linear_median": float(np.median(linear)),
                    "of_linear_min": float(np.min(linear)),
                    "of_linear_max": float(np.max(linear)),
                }
        out.append(entry)
    return out


def _one_worker_rows(results: list[dict], row: dict) -> dict[int, dict]:
    """Per repeat, the one-worker Ray row that `row` scales from: the same worlds per worker
    and the same acting (weak scaling), else none."""
    return {
        r["repeat"]: r
        for r in results
        if r.get("collector") == "ray"
        and r["workers"] == 1
        and r["worlds_per_worker"] == row["worlds_per_worker"]
        and r["compile_acting"] == row["compile_acting"]
    }


def forward_line(r: dict) -> str:
    return (
        f"{r['name']:46s} eager {r['forward_ms_eager']:.2f} ms, compiled "
        f"{r['forward_ms_compiled']:.2f} ms per decision ({r['compiled_over_eager']:.2f}x)"
    )


def print_summary(summary: list[dict], repeats: int) -> None:
    print(
        f"\nsummary over {repeats} repeats: medians (min-max); ratio to the environment alone "
        "of the same repeat; compiled rows also over the eager row of the same repeat"
    )
    print(
        f"{'trainer':46s} {'rollout sps':>11s} {'update sps':>10s} {'total sps':>16s} "
        f"{'of env alone':>17s} {'of linear':>17s}"
    )
    for e in summary:
        if "forward_ms_eager" in e:
            print(forward_line(e) + f" (median of {e['runs']})")
            continue
        total = f"{e['total_sps_median']:.0f} ({e['total_sps_min']:.0f}-{e['total_sps_max']:.0f})"
        line = f"{e['name']:46s} "
        line += (
            f"{e['rollout_sps_median']:11.0f} {e['update_sps_median']:10.0f} "
            if "rollout_sps_median" in e
            else f"{'':11s} {'':10s} "
        )
        line += f"{total:>16s}"
        line += (
            (f" {e['of_env_median']:.2f} ({e['of_env_min']:.2f}-{e['of_env_max']:.2f})").rjust(18)
            if "of_env_median" in e
            else " " * 18
        )
        if "of_linear_median" in e:
            line += (f" {e['of_linear_median']:.2f} ({e['of_linear_min']:.2f}-{e['of_linear_max']:.2f})").rjust(18)
        if "vs_eager_median" in e:
            line += f"  {e['vs_eager_median']:.2f}x eager ({e['vs_eager_min']:.2f}-{e['vs_eager_max']:.2f})"
        print(line)


def rollout_bytes_per_step(factory: Any, args: argparse.Namespace) -> float:
    """Pickled size of one env step of a rollout (what an actor sends the learner)."""
    import pickle

    from scorecard.trainer.collector import storage_payload
    from scorecard.trainer.envs import obs_layout
    from scorecard.trainer.rollout import RolloutStorage

    envs = factory(args.envs, args.rho, 0)
    storage = RolloutStorage(args.steps, args.envs, obs_layout(envs), args.hidden)
    envs.close()
    return len(pickle.dumps(storage_payload(storage), protocol=5)) / (args.steps * args.envs)


def scaling_model(
    ray1: dict,
    broadcasts: list[dict],
    step_bytes: float,
    budget: float,
    link_gbps: float,
    workers: tuple[int, ...] = (1, 2, 8, 32, 128),
    workers_per_node: int = 16,
    learner_update_sps: float | None = None,
    learner_workers: int = 1,
) -> dict:
    """Throughput projected from measured costs, weak scaling (every worker keeps its worlds):
    per update, N workers collect N x w x T steps in parallel (one worker's measured time), and
    the learner, one update behind, updates on them (its measured steps/s), broadcasts the
    weights (ray.put + a measured cost per receiving actor + one copy per node over the link)
    and receives the rollouts (their pickled bytes over the link). An iteration takes the
    longer of the two sides. `learner_update_sps`: the learner's measured cap (its update rate
    in the row of `learner_workers` workers), else the one-worker row's update rate."""
    w, t = ray1["worlds_per_worker"], ray1["steps_per_rollout"] // ray1["worlds_per_worker"]
    update_sps = learner_update_sps or ray1["update_sps"]
    collect_s = w * t / ray1["rollout_sps"]
    per_actor = max(broadcasts[1]["broadcast_s"] - broadcasts[0]["broadcast_s"], 0.0) / (
        broadcasts[1]["actors"] - broadcasts[0]["actors"]
    )
    put_s, weight_bytes = broadcasts[0]["put_s"], broadcasts[0]["bytes"]
    link = link_gbps * 1e9 / 8
    rows = []
    for n in workers:
        steps = n * w * t
        nodes = -(-n // workers_per_node)
        update_s = steps / update_sps
        broadcast_s = put_s + n * per_actor + (nodes - 1) * weight_bytes / link
        gather_s = steps * step_bytes / link if n > workers_per_node else 0.0
        learner_s = update_s + broadcast_s + gather_s
        iteration = max(collect_s, learner_s)
        sps = steps / iteration
        limit = (
            "collection"
            if collect_s >= learner_s
            else max(
                (("update", update_s), ("broadcast", broadcast_s), ("rollout transfer", gather_s)), key=lambda kv: kv[1]
            )[0]
        )
        rows.append(
            {
                "workers": n,
                "nodes": nodes,
                "steps_per_update": steps,
                "collect_s": collect_s,
                "update_s": update_s,
                "broadcast_s": broadcast_s,
                "gather_s": gather_s,
                "sps": sps,
                "of_linear": sps / (n * ray1["rollout_sps"]),
                "limit": limit,
                "budget_hours": budget / sps / 3600,
            }
        )
    return {
        "worlds_per_worker": w,
        "rollout_len": t,
        "worker_rollout_sps": ray1["rollout_sps"],
        "learner_update_sps": update_sps,
        "learner_measured_at_workers": learner_workers,
        "collect_s": collect_s,
        "workers_at_cap": collect_s * update_sps / (w * t),
        "put_s": put_s,
        "per_actor_receive_s": per_actor,
        "weight_bytes": weight_bytes,
        "rollout_bytes_per_step": step_bytes,
        "link_gbps": link_gbps,
        "workers_per_node": workers_per_node,
        "budget_steps": budget,
        "rows": rows,
    }


def print_model(m: dict) -> None:
    print(
        f"\nscaling model: {m['worlds_per_worker']} worlds x {m['rollout_len']} steps per "
        f"worker, worker {m['worker_rollout_sps']:.0f} steps/s, learner update "
        f"{m['learner_update_sps']:.0f} steps/s (measured with "
        f"{m.get('learner_measured_at_workers', 1)} workers; the update alone becomes the "
        f"limit from {m.get('workers_at_cap', float('nan')):.0f} workers), "
        f"ray.put {m['put_s'] * 1e3:.2f} ms + "
        f"{m['per_actor_receive_s'] * 1e3:.2f} ms per actor, weights "
        f"{m['weight_bytes'] / 1e6:.2f} MB, rollout {m['rollout_bytes_per_step']:.0f} B/step, "
        f"{m['link_gbps']:.0f} Gb/s links, {m['workers_per_node']} workers per node"
    )
    print(
        f"{'workers':>7s} {'nodes':>5s} {'collect s':>9s} {'update s':>8s} {'bcast s':>7s} "
        f"{'xfer s':>6s} {'steps/s':>9s} {'of linear':>9s} {'limit':>16s} "
        f"{'h for ' + format(m['budget_steps'], '.0e'):>10s}"
    )
    for r in m["rows"]:
        print(
            f"{r['workers']:7d} {r['nodes']:5d} {r['collect_s']:9.2f} {r['update_s']:8.2f} "
            f"{r['broadcast_s']:7.3f} {r['gather_s']:6.2f} {r['sps']:9.0f} "
            f"{r['of_linear']:9.2f} {r['limit']:>16s} {r['budget_hours']:10.1f}"
        )


if __name__ == "__main__":
    main()
