"""The memory probe: can the scorecard memory carry information that the policy uses, end to end?

On the probe env (`src/scorecard/studies/probe_env.py`) only the memory holds the answer: which action pays
on a map is hidden, and new maps come with new answers. A probe agent is trained with the
project's own PPO trainer and memory module (`configs/memory_probe.yaml`, departures as
`--set` overrides; 32 maps per block of answers, so that weights cannot fit them) and then
scored on fresh instances (8 maps each), with maps and answers that no training step saw:

  fill     earlier episodes: one rollout through the training path from an empty buffer (so
           the agent acts at chance: `TrainingMemory`, the service picks the top K, the top
           p% of the steps by |A| are stored with their labels Q_bar = tanh(V + A)), no update;
           each map is met in about 8 episodes
  measure  greedy episodes through the deployment path (`MemoryPolicy`: m_hat from the
           service's pooled features), the buffer read-only; and the same episodes with
           m_hat zeroed (context = 0), and with the buffer's labels shuffled by a curator's
           relabel calls (the agent must read the labels, not just the stored actions)

Scores are the mean return as a fraction of the optimal return (1 = every decision right, 0 =
chance with two choices) and the hit rate of the decisions that can pay (1 / num_choices =
chance), with the usage diagnostics of `memory/usage.py` over the measured decisions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from scipy import stats

from scorecard.client import MemoryClient
from scorecard.trainer.agent import Agent
from scorecard.trainer.config import TrainConfig, load_config
from scorecard.trainer.envs import obs_layout
from scorecard.trainer.memory.deploy import MemoryPolicy
from scorecard.trainer.memory.runtime import TrainingMemory
from scorecard.trainer.rollout import RolloutState, RolloutStorage, collect_rollout

from .influence import InfluencePolicy
from .probe_env import ProbeConfig, ProbeFactory, make_probe_vector_env

RECIPE = Path(__file__).resolve().parents[3] / "configs" / "memory_probe.yaml"
EVAL_INSTANCES = 1_000_000  # evaluation instances start here; training ones are run seeds
EVAL_PROBE = ProbeConfig(num_maps=8, block_steps=None)
Mode = Literal["memory", "context0", "shuffled"]


def probe_config(overrides: list[str] | None = None, path: str | Path | None = None) -> TrainConfig:
    """The probe agent's recipe, with `section.key=value` overrides (the departures)."""
    return load_config(path or RECIPE, overrides)


def train_probe(cfg: TrainConfig, probe: ProbeConfig | None = None, progress: bool = False) -> Any:
    """Train a probe agent with the project's trainer (`scorecard.trainer.train.train`)."""
    from scorecard.trainer.train import train

    return train(cfg, ProbeFactory(probe or ProbeConfig()), show_progress=progress)


@dataclass
class InstanceScore:
    instance: int
    return_fraction: dict[str, float]  # per mode: mean return / optimal return
    hit_rate: dict[str, float]  # per mode
    usage: dict[str, float]  # memory mode: input share, action change, alpha
    stored: int  # entries in the buffer after the fill


def fill_buffer(agent: Agent, cfg: TrainConfig, client: MemoryClient, buffer: str, envs: Any, rollouts: int) -> int:
    """Earlier episodes: `rollouts` rollouts through the training path, each followed by the
    trainer's fill (GAE, top p% by |A|), no update. Returns the buffer size."""
    memory = TrainingMemory(agent, client, buffer, agent_id="probe")
    p = cfg.ppo
    storage = RolloutStorage(
        p.num_steps, envs.num_envs, obs_layout(envs), cfg.agent.hidden_size, cfg.agent.extra_features, p.hidden_history
    )
    memory.attach(storage)
    obs, _ = envs.reset(seed=envs.instance)
    state = RolloutState.initial(obs, agent)
    for _ in range(rollouts):
        state, _ = collect_rollout(envs, agent, storage, state, extension=memory)
        storage.set_advantages(p.gamma, p.gae_lambda)
        memory.fill_from_rollout(storage)
    return client.get_buffer(buffer).size


def shuffle_labels(client: MemoryClient, buffer: str, seed: int) -> int:
    """A curator's scramble: every entry relabelled with another entry's label."""
    entries = list(client.iter_entries(buffer))
    labels = np.random.default_rng(seed).permutation([e.q for e in entries])
    for entry, q in zip(entries, labels):
        client.relabel(buffer, entry.id, float(q), reason="probe: shuffled labels")
    return len(entries)


def measure(policy: MemoryPolicy, envs: Any, episodes: int) -> tuple[float, float]:
    """Greedy episodes: (mean return / optimal return, hit rate of the paying decisions)."""
    obs, _ = envs.reset(seed=envs.instance + 1)
    policy.reset(envs.num_envs)
    start = np.ones(envs.num_envs, bool)
    active = np.ones(envs.num_envs, bool)
    hits: list[float] = []
    returns: list[float] = []
    for _ in range(episodes * envs.cfg.episode_len):
        actions = policy.act(obs, start)
        obs, reward, term, trunc, infos = envs.step(actions)
        policy.observe(reward, term, trunc, infos, active)
        start = term | trunc
        if "final_info" in infos:
            hits.extend(infos["final_info"]["episode"]["hit_rate"].tolist())
            returns.extend(infos["final_info"]["episode"]["return"].tolist())
    return float(np.mean(returns)) / envs.cfg.optimal_return, float(np.mean(hits))


def score_instance(
    agent: Agent,
    cfg: TrainConfig,
    probe: ProbeConfig,
    instance: int,
    client: MemoryClient,
    modes: tuple[Mode, ...] = ("memory", "context0"),
    fill_rollouts: int = 1,
    episodes: int = 4,
    num_envs: int = 16,
) -> InstanceScore:
    """Fill a fresh buffer on one instance, then measure each mode on the same instance."""
    fixed = probe.model_copy(update={"block_steps": None})
    envs = make_probe_vector_env(num_envs, fixed, instance, seed=instance)
    buffer = f"probe-{instance}-{np.random.default_rng().integers(1 << 30)}"
    torch.manual_seed(instance)  # the fill's sampled actions
    try:
        stored = fill_buffer(agent, cfg, client, buffer, envs, fill_rollouts)
        fraction: dict[str, float] = {}
        hit_rate: dict[str, float] = {}
        usage: dict[str, float] = {}
        for mode in sorted(modes, key=lambda m: m == "shuffled"):  # shuffling relabels: last
            if mode == "context0":
                policy: MemoryPolicy = MemoryPolicy(agent, None, None)
            else:
                if mode == "shuffled":
                    shuffle_labels(client, buffer, instance)
                policy = InfluencePolicy(agent, client, buffer)
            fraction[mode], hit_rate[mode] = measure(policy, envs, episodes)
            if mode == "memory" and isinstance(policy, InfluencePolicy):
                usage = policy.summary()
    finally:
        client.delete_buffer(buffer)
    return InstanceScore(instance, fraction, hit_rate, usage, stored)


def evaluate_probe(
    agent: Agent,
    cfg: TrainConfig,
    probe: ProbeConfig | None = None,
    address: str = "memory://",
    instances: int = 16,
    modes: tuple[Mode, ...] = ("memory", "context0"),
    fill_rollouts: int = 1,
    episodes: int = 4,
    num_envs: int = 16,
    first: int = EVAL_INSTANCES,
) -> dict[str, Any]:
    """Score a probe agent on `instances` fresh instances through the client at `address`."""
    probe = probe or EVAL_PROBE
    agent.eval()
    with MemoryClient(address, actor="probe") as client:
        scores = [
            score_instance(agent, cfg, probe, first + i, client, modes, fill_rollouts, episodes, num_envs)
            for i in range(instances)
        ]
    out: dict[str, Any] = {
        "address_kind": address.split(":", 1)[0],
        "instances": instances,
        "chance": probe.chance_return / probe.optimal_return,
        "chance_hit_rate": 1.0 / probe.num_choices,
    }
    for mode in modes:
        fractions = np.array([s.return_fraction[mode] for s in scores])
        # Student's t over the instances: with a handful of them, 1.96 would be too narrow.
        half = (
            (float(stats.t.ppf(0.975, len(fractions) - 1)) * fractions.std(ddof=1) / np.sqrt(len(fractions)))
            if len(fractions) > 1
            else float("nan")
        )
        out[mode] = {
            "mean": float(fractions.mean()),
            "ci95": float(half),
            "hit_rate": float(np.mean([s.hit_rate[mode] for s in scores])),
            "per_instance": fractions.round(4).tolist(),
        }
    if "memory" in modes:
        keys = scores[0].usage.keys()
        out["usage"] = {k: float(np.mean([s.usage[k] for s in scores])) for k in keys}
    out["stored_mean"] = float(np.mean([s.stored for s in scores]))
    return out
