"""A small fake navigation env with the simulator's spaces: tests and benchmarks of the trainer
run without the simulator, and the PPO smoke test has a task it must learn.

Task (trivial, learnable in a few thousand steps): the rewarded action is 1 when the goal
bearing's cosine is positive and 2 otherwise; STOP (0) terminates, the step budget truncates.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class FakeNavEnv(gym.Env):
    def __init__(self, budget: int = 16):
        self.budget = budget
        self.observation_space = spaces.Dict(
            {
                "scan": spaces.Box(0, 10, (72,), np.float32),
                "goal": spaces.Box(-np.inf, np.inf, (3,), np.float32),
                "odom": spaces.Box(-np.inf, np.inf, (4,), np.float32),
                "prev_action": spaces.Discrete(29),
                "humans": spaces.Box(-np.inf, np.inf, (8, 4, 2), np.float32),
                "humans_mask": spaces.Box(0, 1, (8,), np.float32),
            }
        )
        self.action_space = spaces.Discrete(29)

    def _obs(self, prev: int) -> dict:
        r = self.np_random
        th = r.uniform(-np.pi, np.pi)
        self._target = 1 if np.cos(th) > 0 else 2
        mask = (r.random(8) < 0.5).astype(np.float32)
        return {
            "scan": r.uniform(0.5, 8, 72).astype(np.float32),
            "goal": np.array([r.uniform(0, 10), np.cos(th), np.sin(th)], np.float32),
            "odom": r.normal(size=4).astype(np.float32),
            "prev_action": prev,
            "humans": (r.normal(size=(8, 4, 2)) * mask[:, None, None]).astype(np.float32),
            "humans_mask": mask,
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t, self._ret, self._hits = 0, 0.0, 0
        return self._obs(28), {}

    def step(self, action):
        action = int(action)
        reward = 1.0 if action == self._target else 0.0
        self._t += 1
        self._ret += reward
        self._hits += reward > 0
        terminated = action == 0
        truncated = self._t >= self.budget and not terminated
        info = {"success": bool(self._hits > self._t / 2)}
        if terminated or truncated:
            info["episode"] = {
                "success": float(info["success"]),
                "spl": 0.0,
                "sct": 0.0,
                "human_collisions": 0.0,
                "env_collisions": 0.0,
                "return": self._ret,
            }
        return self._obs(action), reward, terminated, truncated, info


def make_fake_vector_env(num_envs: int = 4, budget: int = 16, seed: int = 0):
    envs = gym.vector.SyncVectorEnv(
        [lambda: FakeNavEnv(budget) for _ in range(num_envs)], autoreset_mode=gym.vector.AutoresetMode.SAME_STEP
    )
    envs.reset(seed=seed)
    return envs


class FakeFactory:
    """An EnvFactory of fake envs that pickles (a worker process can build it)."""

    def __init__(self, budget: int = 16):
        self.budget = budget

    def __call__(self, num_envs: int, rho_max: float | None, seed: int):
        return make_fake_vector_env(num_envs, self.budget, seed)

    def __repr__(self) -> str:
        return f"FakeFactory(budget={self.budget})"
