"""Reference traces of the simulator: a few episodes played with fixed action sequences, digested
step by step. `test_traces.py` replays them and compares with the values recorded by
`python tests/simulator/sim_traces.py --write`, so a speed change that alters what the robot
experiences (starts, goals, crowd, contacts, rewards, observations) is caught.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import scorecard.simulator as sim
from scorecard.simulator import kernels

REFERENCE = Path(__file__).parent / "data" / "traces.json"
OBS_KEYS = ("scan", "goal", "odom", "humans", "humans_mask", "prev_action")


def _digest(obs: dict[str, np.ndarray]) -> dict[str, list[float]]:
    """Per-world sums of each observation (float64): any change in a value shows up."""
    return {k: np.asarray(obs[k], np.float64).reshape(len(obs[k]), -1).sum(1).tolist() for k in OBS_KEYS}


def _play(env: sim.CrowdNavVectorEnv, steps: int, seed: int) -> dict:
    obs, _ = env.reset()
    rng = np.random.default_rng(seed)
    out: dict = {"obs": [_digest(obs)], "reward": [], "terminated": [], "truncated": [], "pos": [], "people": []}
    for _ in range(steps):
        if env.all_done:
            break
        obs, reward, term, trunc, _ = env.step(rng.integers(0, 29, env.num_envs))
        out["obs"].append(_digest(obs))
        out["reward"].append(reward.tolist())
        out["terminated"].append(term.tolist())
        out["truncated"].append(trunc.tolist())
        out["pos"].append(env.world.pos.ravel().tolist())
        out["people"].append(float(np.where(env.world.crowd.active[..., None], env.world.crowd.pos, 0.0).sum()))
    out["records"] = [r.to_dict() for r in env.records]
    return out


def record_traces(prefetch: bool = False) -> dict:
    """Training sampling (episode ends mid-batch, new maps and goals) and a fixed `ood` set;
    `prefetch`: next episodes prepared by the vector env's helper process."""
    threads = kernels.get_threads()
    kernels.set_threads(1)  # the crowd kernel's sums depend on the thread count
    try:
        train_cfg = sim.SimConfig(crowd={"rho_max": 0.2}, map_pool_size=4)
        envs = [
            sim.make_vector_env(4, train_cfg, seed=7, prefetch=prefetch),
            sim.make_vector_env(2, sim.SimConfig(), episodes=sim.get_episode_set("ood", 3), prefetch=prefetch),
        ]
        train, fixed = _play(envs[0], 90, seed=1), _play(envs[1], 400, seed=2)
        for env in envs:
            env.close()
    finally:
        kernels.set_threads(threads)
    return {"train": train, "ood": fixed}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--write", action="store_true", help="overwrite the reference file")
    args = ap.parse_args()
    traces = record_traces()
    if args.write:
        REFERENCE.write_text(json.dumps(traces))
        print(f"wrote {REFERENCE}")
    else:
        print(json.dumps({k: len(v["reward"]) for k, v in traces.items()}))
