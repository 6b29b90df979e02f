"""Evaluation harness: run a policy on a fixed episode set in parallel worlds, aggregate
SR / SPL / SCT / #HC / #EC with 95% confidence intervals, write JSON and a markdown table.

A policy is anything with `reset(num_envs)` and `act(obs, episode_start) -> actions`; the
trained agent (`AgentPolicy`) and the simulator's scripted baselines both fit. Aggregation and
the tables are the simulator's metrics module's (reached through src/scorecard/trainer/envs.py).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from .agent import Agent, AgentOutput
from .rollout import RolloutHooks, obs_to_torch

OnEpisode = Callable[[Any], None]  # sees each EpisodeRecord as its episode ends (a progress bar)


class Policy(Protocol):
    def reset(self, num_envs: int) -> None: ...

    def act(self, obs: dict[str, np.ndarray], episode_start: np.ndarray) -> np.ndarray: ...


class AgentPolicy:
    """The PPO-GRU agent as an evaluation policy (greedy or sampled actions).

    `hooks` give the GRU's extra input of every decision, as in training: the rollout half of
    the training loop's extension point (`RolloutHooks.extra`, with t = None: evaluation
    records no rollout). The memory at deployment is one (`memory.deploy.MemoryFeature`); the
    plain agent has the empty `RolloutHooks()`, which gives none."""

    def __init__(self, agent: Agent, deterministic: bool = True, hooks: RolloutHooks | None = None, seed: int = 0):
        self.agent = agent.eval()
        self.deterministic = deterministic
        self.hooks = hooks if hooks is not None else RolloutHooks()
        self.generator = torch.Generator().manual_seed(seed)
        self.hidden = torch.zeros(0)
        self.last: AgentOutput | None = None  # the latest decision (value, h_t): online memory
        self.last_h_in = torch.zeros(0)
        self.last_extra: torch.Tensor | None = None  # the extra GRU input of that decision

    def reset(self, num_envs: int) -> None:
        self.hidden = self.agent.initial_state(num_envs)

    def observe(
        self,
        reward: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        infos: dict[str, Any],
        active: np.ndarray,
    ) -> None:
        """Every step's outcome (see `play_episodes`); the plain agent needs none of it."""

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], episode_start: np.ndarray) -> np.ndarray:
        o = obs_to_torch(obs)
        start = torch.as_tensor(episode_start, dtype=torch.bool)
        h_in = self.hidden * (~start).float()[:, None]
        extra = self.hooks.extra(h_in, o, None)
        out = self.agent.step(o, h_in, start, extra)
        self.hidden, self.last, self.last_h_in, self.last_extra = out.hidden, out, h_in, extra
        if self.deterministic:
            return out.logits.argmax(-1).numpy()
        probs = torch.softmax(out.logits, -1)
        return torch.multinomial(probs, 1, generator=self.generator).squeeze(-1).numpy()


def episode_records(records: list[dict[str, Any]]) -> list[Any]:
    """JSON episode records back as the simulator's EpisodeRecord (unknown keys dropped)."""
    from .envs import records_from_dicts

    return records_from_dicts(records)


def seed_matched_records(by_seed: dict[int, list[dict[str, Any]]]) -> list[Any]:
    """Several seeds' JSON records on the same episodes as one list of EpisodeRecords, each id
    prefixed with its seed ("seed1/id-0-00000"): pairing two such lists matches seed s of one
    with seed s of the other, episode by episode."""
    return episode_records(
        [rec | {"episode_id": f"seed{s}/{rec['episode_id']}"} for s, recs in by_seed.items() for rec in recs]
    )


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The simulator's aggregate: means with 95% CIs (Wilson for SR, Student-t otherwise)."""
    from .envs import aggregate

    return aggregate(episode_records(records))


def count_outcomes(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The simulator's `outcomes` (how episodes ended) of JSON episode records."""
    from .envs import outcomes

    return outcomes(episode_records(records))


def markdown_table(columns: dict[str, dict[str, Any]], blank: dict[str, set[str]] | None = None) -> str:
    """The simulator's paper-style table (`format_columns`): a row per metric, a column per
    evaluated setting, "mean [95% CI]" cells; `blank` names metrics printed "n.a." per column."""
    from .envs import format_columns

    return format_columns(columns, blank)


def write_results(out_dir: str | Path, name: str, payload: dict[str, Any], table: str) -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name}.json").write_text(json.dumps(payload, indent=2))
    (out / f"{name}.md").write_text(table)


# --- on the project's simulator -----------------------------------------------------------------


def _agent_runner(policy: AgentPolicy) -> tuple[Callable, Callable]:
    """Adapt AgentPolicy to the simulator's run_episodes(policy(obs, env), reset_fn(mask))."""
    state: dict[str, np.ndarray] = {}

    def act(obs: dict[str, np.ndarray], env: Any) -> np.ndarray:
        if "start" not in state:
            policy.reset(env.num_envs)
            state["start"] = np.ones(env.num_envs, bool)
        actions = policy.act(obs, state["start"])
        state["start"] = np.zeros(env.num_envs, bool)
        return actions

    def reset(mask: np.ndarray) -> None:
        state["start"] = state.get("start", np.zeros(len(mask), bool)) | mask

    return act, reset


def play_episodes(
    policy: AgentPolicy,
    episodes: list[Any],
    num_envs: int,
    sim_cfg: Any,
    on_episode: OnEpisode | None = None,
    step_period: float = 0.0,
) -> list[Any]:
    """EpisodeRecords of an AgentPolicy on the given episodes; the policy's `observe` sees
    every step's outcome (a memory policy fills its online buffer from it). `step_period`:
    every step takes at least this many seconds (robots at a control period)."""
    from .envs import run_episodes

    act, reset = _agent_runner(policy)
    return run_episodes(
        act,
        episodes,
        num_envs,
        sim_cfg,
        reset_fn=reset,
        on_step=policy.observe,
        on_episode=on_episode,
        step_period=step_period,
    )


def evaluate_policy_on_set(
    policy: Any,
    episode_set: str,
    num_episodes: int,
    num_envs: int,
    sim_overrides: dict[str, Any],
    set_seed: int = 0,
    standard_set: bool = True,
    on_episode: OnEpisode | None = None,
) -> list[Any]:
    """EpisodeRecords of `policy` (AgentPolicy or a scripted baseline) on a fixed set: the
    standard one, or (standard_set=False) one drawn from the agent's own start/goal sampling."""
    from .envs import get_episode_set, run_episodes, sim_config

    cfg = sim_config(sim_overrides)
    episodes = get_episode_set(episode_set, num_episodes, set_seed, cfg, standard_set)
    if isinstance(policy, AgentPolicy):
        return play_episodes(policy, episodes, num_envs, cfg, on_episode)
    return run_episodes(policy, episodes, num_envs, cfg, on_episode=on_episode)


def render_gifs(
    policy: AgentPolicy,
    episode_set: str,
    count: int,
    sim_overrides: dict[str, Any],
    out_dir: Path,
    set_seed: int = 0,
    fps: int = 6,
    standard_set: bool = True,
) -> list[Path]:
    """GIFs of the first `count` episodes of the set, through the simulator's renderer."""
    from .envs import get_episode_set, make_vector_env, render_world, sim_config, write_animation

    cfg = sim_config(sim_overrides)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for ep in get_episode_set(episode_set, count, set_seed, cfg, standard_set)[:count]:
        env = make_vector_env(1, cfg, episodes=[ep])
        obs, _ = env.reset()
        policy.reset(1)
        start = np.ones(1, bool)
        frames, trail = [], [env.world.pos[0].copy()]
        while not env.all_done:
            frames.append(render_world(env.world, 0, np.asarray(trail)))
            obs, _, term, trunc, _ = env.step(policy.act(obs, start))
            start = np.zeros(1, bool)
            trail.append(env.world.pos[0].copy())
        paths.append(write_animation(frames, out_dir / f"{ep.episode_id}.gif", fps))
    return paths


def shard_records(
    checkpoint: str,
    episode_set: str,
    episodes: int,
    num_envs: int,
    deterministic: bool,
    seed: int,
    standard_set: bool,
    shard: tuple[int, int],
) -> dict[str, Any]:
    """Episode records (dicts) of shard (i, n) of a plain checkpoint's evaluation on the
    standard episode list: what one Ray actor plays (`ray_jobs.run_calls`)."""
    from .checkpoint import load_agent
    from .envs import get_episode_set, set_sim_threads, sim_config

    torch.set_num_threads(1)
    set_sim_threads(1)
    agent, cfg, _ = load_agent(checkpoint)
    sim_cfg = sim_config(cfg.env.sim)
    index, count = shard
    chosen = get_episode_set(episode_set, episodes, 0, sim_cfg, standard_set)[index::count]
    policy = AgentPolicy(agent, deterministic, seed=seed)
    return {"records": [r.to_dict() for r in play_episodes(policy, chosen, num_envs, sim_cfg)]}


def evaluate_checkpoint(
    checkpoint: str | Path,
    episode_set: str = "id",
    num_episodes: int | None = None,
    num_envs: int = 8,
    deterministic: bool = True,
    seed: int = 0,
    out_dir: str | Path = "results/eval",
    gifs: int = 0,
    standard_set: bool = True,
    sim_threads: int = 1,
    ray_workers: int | None = None,
    set_seed: int = 0,
    on_episode: OnEpisode | None = None,
) -> str:
    """`scorecard eval`: write <set>.json (summary, how episodes ended, per-episode records)
    and <set>.md. `standard_set=False` draws the set from the checkpoint's own start/goal
    sampling instead of the standard one (SET_SAMPLING_FIELDS). `sim_threads` bounds the
    simulator's kernel threads: more than one per process thrashes when anything else runs.
    `ray_workers`: play the episodes on that many Ray actors of the connected cluster
    (`shard_records` each, src/scorecard/trainer/ray_jobs.py), with `num_envs` worlds each; the
    records come back in set order.
    `set_seed` draws another list of episodes of the same set (0: the standard list); `seed`
    only seeds sampled actions. `on_episode` sees each episode played here as it ends."""
    from .checkpoint import load_agent
    from .envs import format_evaluation, outcomes, set_sim_threads

    if ray_workers is not None and set_seed != 0:
        raise ValueError("Ray shards play the standard episode list only (set_seed 0)")
    torch.set_num_threads(1)
    set_sim_threads(sim_threads)
    agent, cfg, ckpt = load_agent(checkpoint)
    n = num_episodes or 200
    policy = AgentPolicy(agent, deterministic, seed=seed)
    nodes: list[str] = []
    if ray_workers is not None:
        from .ray_jobs import interleave, run_calls

        parts = run_calls(
            shard_records,
            [
                (str(checkpoint), episode_set, n, num_envs, deterministic, seed, standard_set, (i, ray_workers))
                for i in range(ray_workers)
            ],
        )
        rows, nodes = interleave([p["records"] for p in parts]), [p["node"] for p in parts]
        records = episode_records(rows)
    else:
        records = evaluate_policy_on_set(
            policy,
            episode_set,
            n,
            num_envs,
            cfg.env.sim,
            set_seed=set_seed,
            standard_set=standard_set,
            on_episode=on_episode,
        )
        rows = [r.to_dict() for r in records]
    summary = summarize(rows)
    ends = outcomes(records)
    table = format_evaluation(f"{Path(checkpoint).stem}@{episode_set}", summary, ends, crowd=episode_set != "nocrowd")
    payload = {
        "checkpoint": str(checkpoint),
        "global_step": ckpt.get("global_step"),
        "episode_set": episode_set,
        "set_sampling": "standard" if standard_set else "config",
        "set_seed": set_seed,
        "episodes": n,
        "deterministic": deterministic,
        "seed": seed,
        "summary": summary,
        "outcomes": ends,
        "records": rows,
    }
    if nodes:
        payload["ray"] = {"workers": ray_workers, "nodes": nodes}
    out = Path(out_dir)
    write_results(out, episode_set, payload, table)
    if gifs:
        render_gifs(
            AgentPolicy(agent, deterministic, seed=seed),
            episode_set,
            gifs,
            cfg.env.sim,
            out / "gifs",
            set_seed=set_seed,
            standard_set=standard_set,
        )
    return table


def table_one(
    checkpoint: str | Path,
    num_episodes: int | None = None,
    num_envs: int = 8,
    seed: int = 0,
    out_dir: str | Path = "results/table1",
    with_baseline: bool = True,
    on_episode: OnEpisode | None = None,
) -> str:
    """Paper Table I: the crowd-trained agent without crowd (`nocrowd`) vs with crowd (`id`),
    beside the scripted geodesic follower on the same episodes for scale."""
    from .checkpoint import load_agent
    from .envs import GeodesicFollower, set_sim_threads

    torch.set_num_threads(1)
    set_sim_threads(1)
    agent, cfg, ckpt = load_agent(checkpoint)
    n = num_episodes or 200
    columns: dict[str, Any] = {}
    runs = [("agent, eval w/o crowd", "nocrowd"), ("agent, eval w/ crowd", "id")]
    if with_baseline:
        runs += [("follower, w/o crowd", "nocrowd"), ("follower, w/ crowd", "id")]
    for label, episode_set in runs:
        policy: Any = AgentPolicy(agent, True, seed=seed) if label.startswith("agent") else GeodesicFollower()
        records = evaluate_policy_on_set(policy, episode_set, n, num_envs, cfg.env.sim, on_episode=on_episode)
        columns[label] = summarize([r.to_dict() for r in records])
    blank = {k: {"human_collisions"} for k in columns if "w/o" in k}
    table = (
        "Table I (ours): PPO-GRU baseline trained with crowd, deterministic actions; "
        "cells are mean [95% CI].\n\n" + markdown_table(columns, blank)
    )
    write_results(
        out_dir,
        "table1",
        {"checkpoint": str(checkpoint), "global_step": ckpt.get("global_step"), "episodes": n, "columns": columns},
        table,
    )
    return table
