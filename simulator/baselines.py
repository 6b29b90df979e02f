"""Scripted baselines that sanity-check the world (not learned agents).

- `GeodesicFollower`: pure pursuit along the shortest path, ignoring people. Privileged: it
  reads the map and the true pose through `env.world` (`world.episodes`, `world.pos/theta`;
  scripted baselines only, never in observations). It plans on a grid inflated 6 cm beyond the
  robot radius (falling back to the task's grid where that disconnects start or goal), replans
  from the current position every decision, aims at the first path vertex 0.35 m away, and
  issues STOP once the geodesic distance is below 0.8 x the success radius.
- `FieldFollower`: the follower's controller without path extraction: it aims at the point of
  lowest geodesic distance (the task's own field) on a ring of 0.35 m around the robot, one
  vectorised lookup for all worlds. About as good, and cheap enough to label every training step
  (the trainer's teacher, `TeacherConfig`).
- `ReactiveAvoider`: the same path target, plus the observation only: WAIT while a person is in a
  1.4 m x 1.6 m box ahead, turn in place towards the freer side when the front LiDAR sector
  (+-30 deg) is closer than 0.5 m.
"""

from __future__ import annotations

import numpy as np

from .episodes import episode_map
from .geodesic import GeodesicField, distance_field
from .robot import ANGULAR, STOP, WAIT
from .world import wrap_angle

MARGIN = 0.06  # m of extra clearance the follower plans with (0.8 m doors stay open)


def _command(v_idx: np.ndarray, err: np.ndarray) -> np.ndarray:
    w_want = np.clip(1.8 * err, -ANGULAR.max(), ANGULAR.max())
    w_idx = np.abs(w_want[:, None] - ANGULAR[None]).argmin(1)
    return 7 * v_idx + w_idx


class GeodesicFollower:
    def __init__(self, lookahead: float = 0.35) -> None:
        self.lookahead = lookahead
        self._fields: dict[int, tuple[str, GeodesicField]] = {}

    def _field(self, env, i: int) -> GeodesicField:  # noqa: ANN001
        w = env.world
        ep = w.episodes[i]
        cached = self._fields.get(i)
        if cached is not None and cached[0] == ep.episode_id:
            return cached[1]
        m = episode_map(ep, w.cfg)
        nav = m.navigable(w.cfg.robot_radius + MARGIN)
        f = w.fields[i]
        s = m.world_to_cell(np.asarray(ep.start[:2]))
        g = m.world_to_cell(np.asarray(ep.goal))
        if nav[s[0], s[1]] and nav[g[0], g[1]]:
            f = distance_field(nav, np.asarray(ep.goal, float), m.resolution)
        self._fields[i] = (ep.episode_id, f)
        return f

    def heading_error(self, env) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
        w = env.world
        here = w._geodesic(w.pos, np.arange(w.W))
        err = np.zeros(w.W)
        for i in range(w.W):
            if w.episodes[i] is None:
                continue
            path = self._field(env, i).path(w.pos[i], graze=False)
            tgt = path[-1]
            for p in path[1:]:
                if np.hypot(*(p - w.pos[i])) > self.lookahead:
                    tgt = p
                    break
            h = np.arctan2(tgt[1] - w.pos[i, 1], tgt[0] - w.pos[i, 0])
            err[i] = wrap_angle(h - w.theta[i])
        return err, here

    def __call__(self, obs: dict, env) -> np.ndarray:  # noqa: ANN001
        err, here = self.heading_error(env)
        v_idx = np.where(np.abs(err) < 0.35, 3, np.where(np.abs(err) < 0.9, 1, 0))
        near = here < 0.8
        v_idx = np.where(near & (np.abs(err) > 0.3), 0, np.where(near, 1, v_idx))
        act = _command(v_idx, err)
        act = np.where(act == STOP, WAIT, act)
        return np.where(here < 0.8 * env.cfg.success_radius, STOP, act)


class FieldFollower(GeodesicFollower):
    bearings = 32  # ring samples: 11 degrees apart

    def heading_error(self, env) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
        w = env.world
        idx = np.arange(w.W)
        here = w._geodesic(w.pos, idx)
        angles = np.linspace(-np.pi, np.pi, self.bearings, endpoint=False)
        ring = w.pos[:, None, :] + self.lookahead * np.stack([np.cos(angles), np.sin(angles)], -1)[None]
        d = w._geodesic(ring.reshape(-1, 2), np.repeat(idx, self.bearings)).reshape(w.W, self.bearings)
        err = wrap_angle(angles[d.argmin(1)] - w.theta)
        active = np.array([ep is not None for ep in w.episodes])
        return np.where(active, err, 0.0), here


class ReactiveAvoider(GeodesicFollower):
    def __init__(self, clearance: float = 0.5, person_gap: float = 1.4) -> None:
        super().__init__()
        self.clearance, self.person_gap = clearance, person_gap

    def __call__(self, obs: dict, env) -> np.ndarray:  # noqa: ANN001
        base = super().__call__(obs, env)
        scan = obs["scan"]
        R = scan.shape[1]
        k = max(1, R // 12)  # +-30 degrees
        front = np.concatenate([scan[:, -k:], scan[:, : k + 1]], 1).min(1)
        left = scan[:, k : 3 * k].mean(1)
        right = scan[:, -3 * k : -k].mean(1)
        h = obs["humans"][:, :, -1]  # latest positions, robot frame
        ahead = (obs["humans_mask"] > 0) & (h[..., 0] > 0) & (h[..., 0] < self.person_gap) & (np.abs(h[..., 1]) < 0.8)
        person = ahead.any(1)
        blocked = front < self.clearance
        turn = np.where(left > right, 5, 6)  # (0, +2.914) or (0, -2.914)
        act = np.where(blocked & ~person & (base != STOP), turn, base)
        return np.where(person & (base != STOP), WAIT, act)


BASELINES = {"follower": GeodesicFollower, "field_follower": FieldFollower, "avoider": ReactiveAvoider}
