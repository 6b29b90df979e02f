"""Batched vector env: one process steps all worlds together (gymnasium VectorEnv, SAME_STEP autoreset).

On a step where world i ends, the returned observation is the first one of its next episode;
the last observation is in ``infos["final_obs"][i]`` and the final info (with the per-episode
metrics under ``"episode"``) in ``infos["final_info"]``, masked by ``infos["_final_obs"]`` /
``infos["_final_info"]`` (gymnasium 1.x conventions).

Fixed evaluation sets (``episodes=``): worlds take episodes from the list in order, each world
pulling the next unplayed episode when it finishes one. Once the list is exhausted, a world that
finishes becomes *idle*: it keeps returning its last observation, reward 0, terminated = truncated
= False, and ``infos["active"][i] = False``; its actions are ignored. Exactly len(episodes) final
infos are produced; ``records`` collects their EpisodeRecords and ``all_done`` turns True once
every episode has finished. See `run_episodes` for the evaluator's loop.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .config import SimConfig
from .env import observation_space, split_obs
from .episodes import Episode, episode_map, install_goal_field, training_draw
from .geodesic import GeodesicField
from .metrics import EpisodeRecord
from .prefetch import EpisodePrefetcher
from .robot import NUM_ACTIONS, WAIT
from .world import BatchedWorld

# Episodes asked of the prefetch helper ahead, per world: two, so that an episode that ends
# within a few decisions still finds its successor prepared.
PREFETCH_AHEAD = 2
# training_shaping: the part of each reward that shapes training only (SimConfig's failed-STOP
# terms; 0 in the paper's reward), so that a trainer can log the task's return beside it.
_INFO_KEYS = (
    "success",
    "collision_env",
    "collision_human",
    "geodesic_distance",
    "env_collisions",
    "human_collisions",
    "training_shaping",
)
# Only once some world has played a map with site facts (glass contacts, among env_collisions).
_SITE_INFO_KEYS = ("glass_collisions",)


class CrowdNavVectorEnv(VectorEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 3, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        config: SimConfig | None = None,
        seed: int | None = None,
        episodes: list[Episode] | None = None,
        render_mode: str | None = None,
        prefetch: bool = False,
        step_period: float = 0.0,
    ) -> None:
        if step_period < 0:
            raise ValueError(f"step_period must be >= 0 s, got {step_period}")
        self.cfg = cfg = config or SimConfig()
        # A floor on the wall time of one step of all the worlds (see make_vector_env).
        self.step_period = float(step_period)
        self.num_envs = num_envs
        self.world = BatchedWorld(num_envs, cfg)
        self.single_observation_space = observation_space(cfg)
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = render_mode
        self._fixed = list(episodes) if episodes is not None else None
        self._next = 0
        self._seed = seed
        self._counts = np.zeros(num_envs, np.int64)
        self.active = np.ones(num_envs, bool)
        self.records: list[EpisodeRecord] = []
        self._obs: dict[str, np.ndarray] | None = None
        # Each world's next episode prepared in a helper process (src/scorecard/simulator/prefetch.py).
        self._prefetch = EpisodePrefetcher(cfg) if prefetch else None

    # -- episode supply ------------------------------------------------------------------------
    def _episode_for(self, i: int) -> Episode | None:
        pf = self._prefetch
        if self._fixed is not None:
            j = self._next
            if j >= len(self._fixed):
                return None
            ep = self._fixed[j]
            self._next += 1
            if pf is not None:
                got = pf.take(("list", j)) if ("list", j) in pf else None
                if got is not None:
                    self._install(ep, got[1])
                for ahead in range(j + 1, min(j + 1 + PREFETCH_AHEAD * self.num_envs, len(self._fixed))):
                    if ("list", ahead) not in pf and ahead >= self.num_envs:
                        pf.submit_field(("list", ahead), self._fixed[ahead])
            return ep
        # Training: world i's k-th episode depends only on (seed, i, k): reproducible and
        # independent of how fast other worlds finish (and of when it is drawn).
        k = int(self._counts[i])
        self._counts[i] += 1
        if pf is None:
            return training_draw(self.cfg, self._seed, i, k)
        got = pf.take(("draw", i, k)) if ("draw", i, k) in pf else None
        if got is not None:
            drawn = got[0]
            assert drawn is not None, "the prefetch helper answers a draw with its episode"
            ep = drawn
            self._install(ep, got[1])
        else:  # the helper is not there yet: the same draw, here
            ep = training_draw(self.cfg, self._seed, i, k)
        # The next episode first: the helper answers every world's next one before any
        # world's one after.
        pf.promote(("draw", i, k + 1))
        for ahead in range(k + 1, k + 1 + PREFETCH_AHEAD):
            if ("draw", i, ahead) not in pf:
                pf.submit_draw(("draw", i, ahead), self._seed, i, ahead, rank=ahead - k - 1)
        return ep

    def _install(self, ep: Episode, distance: np.ndarray) -> None:
        install_goal_field(episode_map(ep, self.cfg), ep.goal, self.cfg.robot_radius, distance)

    def _start(self, i: int) -> bool:
        ep = self._episode_for(i)
        if ep is None:
            self.active[i] = False
            return False
        self.world.reset_world(i, ep)
        return True

    @property
    def all_done(self) -> bool:
        return not self.active.any()

    # -- gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._seed = seed
        self._counts[:] = 0
        self._next = 0
        self.records = []
        self.active[:] = True
        if options and "episodes" in options:
            self._fixed = list(options["episodes"])
        if self._prefetch is not None:  # what it prepared was for the old seed or list
            self._prefetch.forget()
            if self._fixed is None:
                self._prefetch.warm_training_maps()
        for i in range(self.num_envs):
            self._start(i)
        self._obs = self.world.observe()
        return self._copy(self._obs), {"active": self.active.copy(), "_active": np.ones(self.num_envs, bool)}

    def step(self, actions: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        started = time.perf_counter()
        out = self._step(actions)
        if self.step_period > 0:  # a robot's control period or a remote simulator's latency
            left = self.step_period - (time.perf_counter() - started)
            if left > 0:
                time.sleep(left)
        return out

    def _step(self, actions: np.ndarray) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        acts = np.asarray(actions, np.int64).reshape(self.num_envs).copy()
        idle = ~self.active
        acts[idle] = WAIT
        if self._prefetch is not None:
            self._prefetch.collect()
        r = self.world.step(acts)
        obs = self.world.observe()
        reward = r["reward"].astype(np.float64)
        term, trunc = r["terminated"].copy(), r["truncated"].copy()
        reward[idle] = 0.0
        term[idle] = False
        trunc[idle] = False
        infos: dict[str, Any] = {}
        keys = _INFO_KEYS + (_SITE_INFO_KEYS if "glass_collisions" in r else ())
        for k in keys:
            infos[k] = r[k].copy()
            infos[f"_{k}"] = np.ones(self.num_envs, bool)
        infos["training_shaping"][idle] = 0.0  # as the reward of an idle world
        done = np.nonzero(term | trunc)[0]
        if len(done):
            final = []
            started = []
            for i in done:
                rec = self.world.record(int(i), bool(r["success"][i]), bool(r["stopped"][i]), bool(trunc[i]))
                self.records.append(rec)
                fi = {k: (r[k][i].item()) for k in keys}
                fi["episode"] = rec.to_dict()
                last = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in split_obs(obs, int(i)).items()}
                final.append((int(i), last, fi))
                if self._start(int(i)):
                    started.append(int(i))
            if started:  # only the worlds that began a new episode have a new observation
                fresh = self.world.observe(np.asarray(started))
                for k in obs:
                    obs[k][started] = fresh[k]
            for j, fo, fi in final:
                infos = self._add_info(infos, {"final_obs": fo, "final_info": fi}, j)
        if self._obs is not None and idle.any():
            for k in obs:
                obs[k][idle] = self._obs[k][idle]
        self._obs = obs
        infos["active"] = self.active.copy()
        infos["_active"] = np.ones(self.num_envs, bool)
        return self._copy(obs), reward, term, trunc, infos

    @staticmethod
    def _copy(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: v.copy() for k, v in obs.items()}

    def prefetch_stats(self, settle: bool = False) -> dict[str, int] | None:
        """The prefetch helper's hits (waits: those among them that waited for it to finish) and
        misses so far (None without one); `settle`: first wait until it has answered everything
        asked of it (a warm start before timing)."""
        if self._prefetch is None:
            return None
        if settle:
            self._prefetch.settle()
        pf = self._prefetch
        return {"hits": pf.hits, "waits": pf.waits, "misses": pf.misses}

    def close_extras(self, **kwargs: Any) -> None:
        if self._prefetch is not None:
            self._prefetch.close()
            self._prefetch = None

    def render(self) -> np.ndarray | None:
        from .render import render_world

        return render_world(self.world, 0)

    def geodesic_field(self, i: int) -> GeodesicField | None:
        """Privileged accessor for scripted baselines: world i's current goal field (None
        before its first episode)."""
        return self.world.fields[i]


def make_vector_env(
    num_envs: int,
    config: SimConfig | None = None,
    seed: int | None = None,
    episodes: list[Episode] | None = None,
    prefetch: bool = False,
    step_period: float = 0.0,
) -> CrowdNavVectorEnv:
    """`prefetch`: prepare each world's next episode (its draw and goal field) in a helper
    process, on another core; the same episodes and numbers (src/scorecard/simulator/prefetch.py).

    `step_period`: every step returns no sooner than this many seconds after it was called, the
    worlds stepping together (a fleet of robots at a control period, or a remote or
    hardware-in-the-loop simulator that answers a batch of worlds per call). The simulation is
    unchanged; only the wall time is padded, the process sleeping (not computing) meanwhile.
    0: as fast as the CPU allows."""
    return CrowdNavVectorEnv(num_envs, config, seed, episodes, prefetch=prefetch, step_period=step_period)


Policy = Callable[[dict[str, np.ndarray], CrowdNavVectorEnv], np.ndarray]


def run_episodes(
    policy: Policy,
    episodes: list[Episode],
    num_envs: int = 16,
    config: SimConfig | None = None,
    reset_fn: Callable[[np.ndarray], None] | None = None,
    on_step: Callable[[np.ndarray, np.ndarray, np.ndarray, dict, np.ndarray], None] | None = None,
    on_episode: Callable[[EpisodeRecord], None] | None = None,
    step_period: float = 0.0,
) -> list[EpisodeRecord]:
    """Play a fixed set over `num_envs` worlds; returns exactly len(episodes) records (set order).

    `policy(obs, env) -> actions`; `reset_fn(mask)` is called with the worlds that started a new
    episode (e.g. to zero recurrent state); `on_step(reward, terminated, truncated, infos,
    active)` sees every step's outcome, `active` marking the worlds that were playing an episode
    (not idle) when it was taken; `on_episode(record)` sees each episode as it ends (a progress
    bar). `step_period`: every step takes at least this many seconds (see make_vector_env).
    """
    env = make_vector_env(min(num_envs, len(episodes)), config, episodes=episodes, step_period=step_period)
    obs, _ = env.reset()
    seen = 0
    while not env.all_done:
        active = env.active.copy()
        obs, reward, term, trunc, infos = env.step(policy(obs, env))
        if on_step is not None:
            on_step(reward, term, trunc, infos, active)
        if on_episode is not None:
            for record in env.records[seen:]:
                on_episode(record)
            seen = len(env.records)
        if reset_fn is not None and (term | trunc).any():
            reset_fn(term | trunc)
    order = {e.episode_id: k for k, e in enumerate(episodes)}
    return sorted(env.records, key=lambda r: order.get(r.episode_id, 0))
