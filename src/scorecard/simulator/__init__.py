"""Crowd navigation simulator: PointGoal navigation of a differential-drive robot among a
non-reactive crowd (2D, pymunk + numpy). See docs/simulator.md."""

from gymnasium.envs.registration import register, registry

from .config import CrowdConfig, SimConfig, SiteConfig
from .env import ENV_ID, CrowdNavEnv, make_env
from .episodes import (
    Deployment,
    Episode,
    by_map_rounds,
    deployments,
    generate_set,
    get_episode_set,
    load_episodes,
    save_episodes,
)
from .metrics import EpisodeRecord, aggregate
from .vector_env import CrowdNavVectorEnv, make_vector_env, run_episodes

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="scorecard.simulator.env:CrowdNavEnv", max_episode_steps=None)

__all__ = [
    "ENV_ID",
    "CrowdConfig",
    "CrowdNavEnv",
    "CrowdNavVectorEnv",
    "Deployment",
    "Episode",
    "EpisodeRecord",
    "SimConfig",
    "SiteConfig",
    "aggregate",
    "by_map_rounds",
    "deployments",
    "generate_set",
    "get_episode_set",
    "load_episodes",
    "make_env",
    "make_vector_env",
    "run_episodes",
    "save_episodes",
]
