"""Training throughput of the PPO-GRU trainer vs sb3-contrib RecurrentPPO on the same env.

Environment steps per second, rollout (acting + simulating) and update (PPO epochs) measured
separately, on the same batched vector env, with networks of comparable size. sb3-contrib is
imported lazily: without it the peer is skipped with a message.

    python benchmarks/trainer_bench.py                    # simulator, 16 worlds, rho 0.1
    python benchmarks/trainer_bench.py --env fake         # trainer only, no simulator
    python benchmarks/trainer_bench.py --map-pool 16      # worlds on 16 maps, cached after warm-up
    python benchmarks/trainer_bench.py --map-pool 16 --goals-per-map 16   # goal fields kept too
    python benchmarks/trainer_bench.py --json bench.json  # also write the numbers

"ours-pipelined" is our trainer with `run.pipeline: true`: rollouts in a worker process, one
update ahead of the PPO update in this one (trainer/collector.py), so it uses both cores where
the others use one. Its rollout column is the worker's own time; its total is wall time.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from typing import Any

import numpy as np
import torch


def make_env_factory(kind: str, map_pool: int | None, goals_per_map: int | None = None) -> Any:
    """An EnvFactory (num_envs, rho, seed) -> vector env that pickles (the pipelined worker
    builds its own)."""
    if kind == "fake":
        from scorecard.trainer.fake_env import FakeFactory

        return FakeFactory(500)
    from scorecard.trainer.envs import SimulatorFactory

    overrides: dict[str, Any] = {} if map_pool is None else {"map_pool_size": map_pool}
    if goals_per_map is not None:
        overrides["goals_per_map"] = goals_per_map
    return SimulatorFactory(overrides)


def _train_config(num_envs: int, num_steps: int, hidden: int, stop_logit_init: float,
                  threads: int, pipeline: bool) -> Any:
    from scorecard.trainer.config import TrainConfig

    return TrainConfig.model_validate({
        "agent": {"hidden_size": hidden, "stop_logit_init": stop_logit_init},
        "ppo": {"num_envs": num_envs, "num_steps": num_steps},
        "run": {"torch_threads": threads, "sim_threads": 1, "pipeline": pipeline}})


def bench_ours(factory: Any, rho: float, num_envs: int, num_steps: int, updates: int, hidden: int,
               stop_logit_init: float = 0.0, threads: int = 1, pipeline: bool = False) -> dict:
    """Our trainer's loop: rollouts from the worlds in this process, or (pipeline) from a worker
    process one update ahead (trainer/collector.py), then GAE and the PPO update."""
    from scorecard.trainer.agent import Agent
    from scorecard.trainer.collector import InlineCollector, PipelinedCollector, RolloutPlan
    from scorecard.trainer.gae import compute_gae
    from scorecard.trainer.ppo import ppo_update
    from scorecard.trainer.rollout import RolloutStorage

    cfg = _train_config(num_envs, num_steps, hidden, stop_logit_init, threads, pipeline)
    plan = RolloutPlan(rho=rho, allow_stop=True, teacher_weight=0.0, seed=0)
    collector = (PipelinedCollector(cfg, factory, plan, torch_seed=0) if pipeline
                 else InlineCollector(cfg, factory, plan))
    try:
        # stop_logit_init 0 by default: the same near-uniform initial policy as the peer's, so
        # both see the same episode lengths (and simulator reset load) from a fresh start.
        agent = Agent(cfg.agent, **collector.obs_dims)
        opt = torch.optim.Adam(agent.parameters(), lr=cfg.ppo.learning_rate, eps=1e-5)
        storage = RolloutStorage(num_steps, num_envs, collector.obs_layout, hidden)
        t_roll, t_upd, t_wall = [], [], []
        for i in range(updates + 1):  # the first iteration is warm-up
            t0 = time.perf_counter()
            collector.collect(agent, storage, plan, plan if i < updates else None)
            t1 = time.perf_counter()
            storage.advantages, storage.returns = compute_gae(
                storage.rewards, storage.values, storage.terminated, storage.truncated,
                storage.final_values, storage.next_value)
            ppo_update(agent, opt, storage, cfg.ppo)
            t2 = time.perf_counter()
            if i:
                t_roll.append(collector.rollout_seconds)  # the worker's own time when pipelined
                t_upd.append(t2 - t1)
                t_wall.append(t2 - t0)
    finally:
        collector.close()
    name = "ours-pipelined (2 processes)" if pipeline else "ours (PPO-GRU)"
    return _result(name, num_envs * num_steps, t_roll, t_upd,
                   sum(p.numel() for p in agent.parameters()), t_wall if pipeline else None)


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


def bench_sb3(factory: Any, rho: float, num_envs: int, num_steps: int, updates: int,
              hidden: int) -> dict:
    try:
        from sb3_contrib import RecurrentPPO
    except ImportError:
        return {"name": "sb3-contrib RecurrentPPO", "skipped": "sb3-contrib not installed "
                "(pip install sb3-contrib)"}
    venv = _SB3Adapter(factory(num_envs, rho, 0))
    # Same PPO schedule as ours: 128-step rollouts, 2 epochs, 2 minibatches; LSTM of the same
    # width as our GRU, one shared recurrent layer, linear heads (like ours).
    model = RecurrentPPO(
        "MultiInputLstmPolicy", venv, n_steps=num_steps, batch_size=num_steps * num_envs // 2,
        n_epochs=2, learning_rate=2.5e-4, gamma=0.99, gae_lambda=0.95, clip_range=0.2,
        ent_coef=0.01, vf_coef=0.5, max_grad_norm=0.5, device="cpu", verbose=0,
        policy_kwargs={"lstm_hidden_size": hidden, "n_lstm_layers": 1, "shared_lstm": True,
                       "enable_critic_lstm": False, "net_arch": {"pi": [], "vf": []}})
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
    return _result("sb3-contrib RecurrentPPO", num_envs * num_steps, t_roll[1:], t_upd[1:],
                   sum(p.numel() for p in model.policy.parameters()))


def _result(name: str, steps: int, t_roll: list[float], t_upd: list[float], params: int,
            t_wall: list[float] | None = None) -> dict:
    """Steps/s of each phase; total from the wall time where the phases overlap, else their sum."""
    r, u = float(np.sum(t_roll)), float(np.sum(t_upd))
    n = steps * len(t_roll)
    total = float(np.sum(t_wall)) if t_wall is not None else r + u
    return {"name": name, "params": params, "rollout_sps": n / r, "update_sps": n / u,
            "total_sps": n / total, "iterations": len(t_roll)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", choices=("sim", "fake"), default="sim")
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--steps", type=int, default=128)
    ap.add_argument("--updates", type=int, default=4)
    ap.add_argument("--hidden", type=int, default=128)
    ap.add_argument("--rho", type=float, default=0.1, help="crowd rho_max (simulator)")
    ap.add_argument("--map-pool", type=int, default=None,
                    help="maps the worlds are drawn from (simulator; default: the training "
                    "pool of 256, most of which are generated during a short benchmark)")
    ap.add_argument("--goals-per-map", type=int, default=None,
                    help="simulator goals_per_map (goal fields kept per map; default: any cell)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--stop-logit-init", type=float, default=0.0,
                    help="our STOP bias at init (training recipe: -2; 0 = parity with the peer)")
    ap.add_argument("--skip-sb3", action="store_true")
    ap.add_argument("--order", default="ours,sb3,ours",
                    help="comma-separated runs, in order: ours, sb3, pipelined")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.env == "sim":  # as in training (run.sim_threads = 1); numba would take both cores
        from scorecard.trainer.envs import set_sim_threads

        set_sim_threads(1)
    factory = make_env_factory(args.env, args.map_pool, args.goals_per_map)
    # The simulator caches maps process-wide, so whoever runs first pays for map generation.
    # Default order ours, sb3, ours: compare the second "ours" row (warm cache) with sb3.
    results = []
    for name in args.order.split(","):
        if name == "ours":
            results.append(bench_ours(factory, args.rho, args.envs, args.steps, args.updates,
                                      args.hidden, args.stop_logit_init, args.threads))
        elif name == "pipelined":
            results.append(bench_ours(factory, args.rho, args.envs, args.steps, args.updates,
                                      args.hidden, args.stop_logit_init, args.threads,
                                      pipeline=True))
        elif name == "sb3" and not args.skip_sb3:
            results.append(bench_sb3(factory, args.rho, args.envs, args.steps, args.updates,
                                     args.hidden))
        else:
            raise SystemExit(f"unknown run {name!r} in --order (ours, sb3, pipelined)")
    print(f"env={args.env} worlds={args.envs} rollout={args.steps} hidden={args.hidden} "
          f"map_pool={args.map_pool or 'default'} goals_per_map={args.goals_per_map or 'any'} "
          f"threads={args.threads} cpu={platform.processor() or platform.machine()}")
    print(f"{'trainer':28s} {'params':>8s} {'rollout sps':>12s} {'update sps':>11s} "
          f"{'total sps':>10s}")
    for r in results:
        if "skipped" in r:
            print(f"{r['name']:28s} skipped: {r['skipped']}")
            continue
        print(f"{r['name']:28s} {r['params']:8d} {r['rollout_sps']:12.0f} {r['update_sps']:11.0f} "
              f"{r['total_sps']:10.0f}")
    peer = [r for r in results if r["name"].startswith("sb3") and "skipped" not in r]
    for prefix in ("ours (", "ours-pipelined"):
        ours = [r for r in results if r["name"].startswith(prefix)]
        if ours and peer:
            o, q = ours[-1], peer[-1]
            print(f"speed-up, last {o['name']} vs peer: "
                  f"rollout {o['rollout_sps'] / q['rollout_sps']:.2f}x, "
                  f"update {o['update_sps'] / q['update_sps']:.2f}x, "
                  f"total {o['total_sps'] / q['total_sps']:.2f}x")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "results": results}, f, indent=2)


if __name__ == "__main__":
    main()
