"""Single-world gymnasium Env `Scorecard/CrowdNav-v0` (a BatchedWorld with one world)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .config import SimConfig
from .episodes import Episode, sample_episode, training_site
from .geodesic import GeodesicField
from .robot import NUM_ACTIONS
from .world import BatchedWorld

ENV_ID = "Scorecard/CrowdNav-v0"


def observation_space(cfg: SimConfig) -> spaces.Dict:
    M, T = cfg.human_slots, cfg.human_history
    big = np.float32(1e3)
    polar = spaces.Box(np.array([0, -1, -1], np.float32), np.array([big, 1, 1], np.float32), dtype=np.float32)
    route = {} if cfg.route_hint is None else {"route": polar}
    # [x, y, cos, sin] of the robot in the map frame: a fleet localises on its site's map.
    pose = (
        {}
        if not cfg.site.enabled
        else {
            "site_pose": spaces.Box(
                np.array([-big, -big, -1, -1], np.float32), np.array([big, big, 1, 1], np.float32), dtype=np.float32
            )
        }
    )
    return spaces.Dict(
        {
            "scan": spaces.Box(0.0, cfg.lidar_max_range, (cfg.lidar_beams,), np.float32),
            "goal": spaces.Box(np.array([0, -1, -1], np.float32), np.array([big, 1, 1], np.float32), dtype=np.float32),
            "odom": spaces.Box(
                np.array([-big, -big, -1, -1], np.float32), np.array([big, big, 1, 1], np.float32), dtype=np.float32
            ),
            "prev_action": spaces.Discrete(NUM_ACTIONS),
            "humans": spaces.Box(-big, big, (M, T, 2), np.float32),
            "humans_mask": spaces.Box(0.0, 1.0, (M,), np.float32),
            **route,
            **pose,
        }
    )


def split_obs(obs: dict[str, np.ndarray], i: int) -> dict[str, Any]:
    return {k: (int(v[i]) if k == "prev_action" else v[i]) for k, v in obs.items()}


class CrowdNavEnv(gym.Env):
    """PointGoal navigation among a non-reactive crowd. See docs/simulator.md for the spec.

    reset(options={"episode": Episode}) plays a given episode; otherwise one is sampled from the
    config (training distribution) with the env's seeded generator.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 3}

    def __init__(self, config: SimConfig | None = None, render_mode: str | None = None, **overrides: Any) -> None:
        cfg = config or SimConfig()
        if overrides:
            cfg = cfg.with_overrides(**overrides)
        self.cfg = cfg
        self.render_mode = render_mode
        self.world = BatchedWorld(1, cfg)
        self.observation_space = observation_space(cfg)
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self._count = 0
        self._trail: list[np.ndarray] = []

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        if seed is not None:
            self._count = 0  # episode ids restart with the generator
        ep = (options or {}).get("episode")
        if ep is None:
            ep = sample_episode(self.cfg, self.np_random, f"train-{self._count}", site=training_site(self.cfg))
        elif isinstance(ep, dict):
            ep = Episode.model_validate(ep)
        self._count += 1
        self.world.reset_world(0, ep)
        self._trail = [self.world.pos[0].copy()]
        obs = split_obs(self.world.observe(), 0)
        return obs, {"episode_id": ep.episode_id, "geodesic_distance": float(self.world.geo_prev[0])}

    def step(self, action: int) -> tuple[dict, float, bool, bool, dict]:
        r = self.world.step(np.array([int(action)]))
        obs = split_obs(self.world.observe(), 0)
        self._trail.append(self.world.pos[0].copy())
        info = {
            k: (v[0].item() if isinstance(v[0], np.generic) else v[0])
            for k, v in r.items()
            if k not in ("reward", "terminated", "truncated")
        }
        term, trunc = bool(r["terminated"][0]), bool(r["truncated"][0])
        if term or trunc:
            info["episode"] = self.world.record(0, bool(r["success"][0]), bool(r["stopped"][0]), trunc).to_dict()
        return obs, float(r["reward"][0]), term, trunc, info

    # -- privileged accessors for scripted baselines and rendering (never in observations) ----
    def geodesic_field(self) -> GeodesicField | None:
        """Privileged: the current goal's distance field (scripted baselines only; None before
        the first reset)."""
        return self.world.fields[0]

    def robot_pose(self) -> np.ndarray:
        """Privileged: true (x, y, theta) in the map frame."""
        return np.array([*self.world.pos[0], self.world.theta[0]])

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from .render import render_world

        return render_world(self.world, 0, trail=np.asarray(self._trail))


def make_env(config: SimConfig | None = None, **overrides: Any) -> gym.Env:
    """A CrowdNavEnv (unwrapped; add gymnasium wrappers as needed)."""
    render_mode = overrides.pop("render_mode", None)
    return CrowdNavEnv(config, render_mode=render_mode, **overrides)
