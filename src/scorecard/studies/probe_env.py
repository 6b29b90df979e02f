"""A memory probe: a tiny batched env with the simulator's spaces in which only the memory holds
the answer (the scorecard memory's end-to-end test and study, `src/scorecard/studies/probe.py`).

Every episode plays on one of `num_maps` maps, and the map is observable: each map has its own
scan (a room of random walls) and goal bearing, and the observation shows nothing else. On each
map one of `num_choices` actions pays,
and which one is hidden: no observation shows it and nothing within an episode reveals it (the
reward is not observed). Maps and answers are drawn from the probe instance and drawn afresh
every `block_steps` steps, so weights can memorise neither: only scorecards stored from earlier
episodes on the same map (this action, this outcome) say which action pays there. A policy
without memory is at chance, 1 / num_choices.

An episode is `episode_len` decisions. The first is a look (reward 0 whatever the action): its
memory query is h_{-1} = 0, which knows no map. Each later decision earns +1 for the map's
answer and -1 otherwise, so the optimal return is episode_len - 1 and chance (two choices) is
0; a decision's label Q_bar = tanh(r) is then +0.76 or -0.76, emulate or avoid. Then the
episode ends (terminated: the task is over, there is no future to bootstrap).

Episodes have one length, so all worlds start and end them together and share one answer
table at every step, as a shared buffer needs. The env is batched (one numpy step for all
worlds), with gymnasium's same-step autoreset like the simulator's vector env.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from pydantic import BaseModel, ConfigDict, Field, model_validator

NUM_BEAMS = 72  # the simulator's scan size


class ProbeConfig(BaseModel):
    """The probe task's size: maps, hidden choices, decisions per episode, answer turnover."""

    model_config = ConfigDict(extra="forbid")

    num_maps: int = Field(32, ge=1, description="observable maps per block")
    num_choices: int = Field(2, ge=2, description="actions that may pay (chance: 1 / this)")
    num_actions: int = Field(2, ge=2, description="the action space (at least num_choices)")
    episode_len: int = Field(8, ge=2, description="decisions per episode; the first one looks")
    block_steps: int | None = Field(
        64,
        ge=1,
        description="steps between fresh draws of the maps and answers (training); "
        "None keeps one set for the whole instance (evaluation)",
    )

    @model_validator(mode="after")
    def _enough_actions(self) -> ProbeConfig:
        if self.num_actions < self.num_choices:
            raise ValueError(f"num_actions ({self.num_actions}) must be at least num_choices ({self.num_choices})")
        if self.block_steps is not None and self.block_steps % self.episode_len:
            raise ValueError(
                f"block_steps ({self.block_steps}) must be a multiple of "
                f"episode_len ({self.episode_len}): maps change between episodes"
            )
        return self

    @property
    def optimal_return(self) -> float:
        return float(self.episode_len - 1)

    @property
    def chance_return(self) -> float:
        return self.optimal_return * (2.0 / self.num_choices - 1.0)


SECTORS = 8  # a map's scan: this many wall segments at random ranges


@dataclass(frozen=True)
class ProbeMaps:
    """One instance's maps for one block: what each looks like, and which action pays there."""

    scans: np.ndarray  # (maps, beams) ranges
    bearings: np.ndarray  # (maps,) goal bearing
    answers: np.ndarray  # (maps,) the paying action


def draw_maps(instance: int, block: int, cfg: ProbeConfig) -> ProbeMaps:
    rng = np.random.default_rng([instance, block])
    walls = rng.uniform(1.0, 8.0, (cfg.num_maps, SECTORS))
    scans = np.repeat(walls, -(-NUM_BEAMS // SECTORS), axis=1)[:, :NUM_BEAMS].astype(np.float32)
    # Balanced answers: every choice pays on as many maps as the others (up to one), so no
    # fixed action beats chance, not even within a block, and weights have nothing to track.
    answers = rng.permutation(np.arange(cfg.num_maps) % cfg.num_choices)
    return ProbeMaps(scans, rng.uniform(-np.pi, np.pi, cfg.num_maps), answers)


class MemoryProbeVectorEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, cfg: ProbeConfig, instance: int, seed: int = 0):
        self.cfg = cfg
        self.num_envs = num_envs
        self.instance = instance
        self.single_observation_space = spaces.Dict(
            {
                "scan": spaces.Box(0, 10, (NUM_BEAMS,), np.float32),
                "goal": spaces.Box(-np.inf, np.inf, (3,), np.float32),
                "odom": spaces.Box(-np.inf, np.inf, (4,), np.float32),
                "prev_action": spaces.Discrete(cfg.num_actions),
                "humans": spaces.Box(-np.inf, np.inf, (8, 4, 2), np.float32),
                "humans_mask": spaces.Box(0, 1, (8,), np.float32),
            }
        )
        self.single_action_space = spaces.Discrete(cfg.num_actions)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._seed = seed
        self._block = -1
        self.clock = 0  # steps since reset(): blocks span episodes

    @property
    def current(self) -> ProbeMaps:
        """The maps and answers of the current block."""
        block = 0 if self.cfg.block_steps is None else self.clock // self.cfg.block_steps
        if block != self._block:
            self._block, self._maps = block, draw_maps(self.instance, block, self.cfg)
        return self._maps

    # -- episodes --------------------------------------------------------------------------------
    def _new_episodes(self) -> None:
        rng = np.random.default_rng([self._seed, self._episodes])
        self.maps = rng.integers(0, self.cfg.num_maps, self.num_envs)
        self.t = 0
        self.hits = np.zeros(self.num_envs, np.int64)
        self.ret = np.zeros(self.num_envs)
        self._episodes += 1

    def _obs(self) -> dict[str, np.ndarray]:
        """The map and nothing else: odometry and the previous action stay constant, so the
        GRU's state (the memory's query) codes the map, not the time or the agent's habits."""
        n = self.num_envs
        maps = self.current
        bearing = maps.bearings[self.maps]
        goal = np.stack([np.full(n, 2.0), np.cos(bearing), np.sin(bearing)], 1).astype(np.float32)
        odom = np.zeros((n, 4), np.float32)
        odom[:, 2] = 1.0
        return {
            "scan": maps.scans[self.maps],
            "goal": goal,
            "odom": odom,
            "prev_action": np.zeros(n, np.int64),
            "humans": np.zeros((n, 8, 4, 2), np.float32),
            "humans_mask": np.zeros((n, 8), np.float32),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._seed = seed
        self._episodes = 0
        self.clock = 0
        self._new_episodes()
        return self._obs(), {"map": self.maps.copy()}

    def step(self, actions: np.ndarray):
        acts = np.asarray(actions, np.int64).reshape(self.num_envs)
        decision = self.t > 0
        paid = (acts == self.current.answers[self.maps]) & decision
        reward = np.where(paid, 1.0, -1.0) * decision
        self.hits += paid
        self.ret += reward
        self.t += 1
        self.clock += 1
        n = self.num_envs
        decisions = self.cfg.episode_len - 1
        success = self.hits * 2 > decisions  # most decisions paid
        infos: dict[str, Any] = {
            "success": success,
            "_success": np.ones(n, bool),
            "map": self.maps.copy(),
            "_map": np.ones(n, bool),
        }
        done = self.t >= self.cfg.episode_len
        terminated = np.full(n, done)
        if done:
            episode = {
                "success": success.astype(np.float64),
                "spl": np.zeros(n),
                "sct": np.zeros(n),
                "human_collisions": np.zeros(n),
                "env_collisions": np.zeros(n),
                "return": self.ret.copy(),
                "hit_rate": self.hits / decisions,
                "map": self.maps.astype(np.float64),
                "length": np.full(n, float(self.cfg.episode_len)),
            }
            infos["final_info"] = {"episode": episode, "_episode": np.ones(n, bool)}
            infos["_final_info"] = np.ones(n, bool)
            self._new_episodes()
        return self._obs(), reward, terminated, np.zeros(n, bool), infos


def make_probe_vector_env(num_envs: int, cfg: ProbeConfig, instance: int, seed: int = 0) -> MemoryProbeVectorEnv:
    envs = MemoryProbeVectorEnv(num_envs, cfg, instance, seed)
    envs.reset(seed=seed)
    return envs


class ProbeFactory:
    """An EnvFactory for training on the probe (picklable). The instance is the seed the trainer
    passes (the run's seed), shifted by `instance_offset`, so training seeds see different answer
    sequences, none of them an evaluation instance's."""

    def __init__(self, cfg: ProbeConfig, instance_offset: int = 0):
        self.cfg = cfg
        self.instance_offset = instance_offset

    def __call__(self, num_envs: int, rho_max: float | None, seed: int) -> MemoryProbeVectorEnv:
        return make_probe_vector_env(num_envs, self.cfg, self.instance_offset + seed, seed)

    def __repr__(self) -> str:
        return f"ProbeFactory({self.cfg!r}, instance_offset={self.instance_offset})"
