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
- `LookaheadAvoider`: the field follower, unless its command would bring the robot within
  `margin` of a person in the next `horizon` decisions (2 s). Then it weighs the follower's turn
  rate and its `swerve` neighbours at every speed, plus WAIT, each held over the horizon: cost =
  geodesic distance at the end + `hit_cost` if a contact is predicted (discounted by how soon) +
  `stick` x how far the command is from the follower's (so near-ties resolve the same way every
  time, which a student can learn). Doubly privileged: it reads the crowd's true future from a
  fork of the crowd (`CrowdBatch.fork`), well defined because people ignore the robot. The
  trainer's people-aware teacher. `lookahead_cv` guesses the future instead, from each person's
  current velocity over 1 s: information the agent has too.
- `ReactiveAvoider`: the same path target, plus the observation only: WAIT while a person is in a
  1.4 m x 1.6 m box ahead, turn in place towards the freer side when the front LiDAR sector
  (+-30 deg) is closer than 0.5 m.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from .config import SimConfig
from .episodes import episode_map
from .geodesic import GeodesicField, distance_field
from .robot import ACTIONS, ANGULAR, LINEAR, STOP, WAIT, heading_profile, velocity_profile
from .world import BatchedWorld, wrap_angle

MARGIN = 0.06  # m of extra clearance the follower plans with (0.8 m doors stay open)


class WorldEnv(Protocol):
    """What a scripted baseline reads of an env, the single or the vector one: its batched
    world (privileged) and the config it runs."""

    @property
    def world(self) -> BatchedWorld: ...

    @property
    def cfg(self) -> SimConfig: ...


def _command(v_idx: np.ndarray, err: np.ndarray) -> np.ndarray:
    w_want = np.clip(1.8 * err, -ANGULAR.max(), ANGULAR.max())
    w_idx = np.abs(w_want[:, None] - ANGULAR[None]).argmin(1)
    return 7 * v_idx + w_idx


class GeodesicFollower:
    def __init__(self, lookahead: float = 0.35) -> None:
        self.lookahead = lookahead
        self._fields: dict[int, tuple[str, GeodesicField]] = {}

    def _field(self, env: WorldEnv, i: int) -> GeodesicField:
        w = env.world
        ep = w.episodes[i]
        assert ep is not None, f"world {i} plays no episode: it has no path to follow"
        cached = self._fields.get(i)
        if cached is not None and cached[0] == ep.episode_id:
            return cached[1]
        m = episode_map(ep, w.cfg)
        nav = m.navigable(w.cfg.robot_radius + MARGIN)
        f = w.fields[i]
        assert f is not None, "reset_world sets a world's goal field with its episode"
        s = m.world_to_cell(np.asarray(ep.start[:2]))
        g = m.world_to_cell(np.asarray(ep.goal))
        if nav[s[0], s[1]] and nav[g[0], g[1]]:
            f = distance_field(nav, np.asarray(ep.goal, float), m.resolution)
        self._fields[i] = (ep.episode_id, f)
        return f

    def heading_error(self, env: WorldEnv) -> tuple[np.ndarray, np.ndarray]:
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

    def __call__(self, obs: dict[str, np.ndarray], env: WorldEnv) -> np.ndarray:
        err, here = self.heading_error(env)
        v_idx = np.where(np.abs(err) < 0.35, 3, np.where(np.abs(err) < 0.9, 1, 0))
        near = here < 0.8
        v_idx = np.where(near & (np.abs(err) > 0.3), 0, np.where(near, 1, v_idx))
        act = _command(v_idx, err)
        act = np.where(act == STOP, WAIT, act)
        return np.where(here < 0.8 * env.cfg.success_radius, STOP, act)


class FieldFollower(GeodesicFollower):
    bearings = 32  # ring samples: 11 degrees apart

    def heading_error(self, env: WorldEnv) -> tuple[np.ndarray, np.ndarray]:
        w = env.world
        idx = np.arange(w.W)
        here = w._geodesic(w.pos, idx)
        angles = np.linspace(-np.pi, np.pi, self.bearings, endpoint=False)
        ring = w.pos[:, None, :] + self.lookahead * np.stack([np.cos(angles), np.sin(angles)], -1)[None]
        d = w._geodesic(ring.reshape(-1, 2), np.repeat(idx, self.bearings)).reshape(w.W, self.bearings)
        err = wrap_angle(angles[d.argmin(1)] - w.theta)
        active = np.array([ep is not None for ep in w.episodes])
        return np.where(active, err, 0.0), here


class LookaheadAvoider(FieldFollower):
    def __init__(
        self,
        horizon: int = 6,
        margin: float = 0.1,
        hit_gap: float = 0.02,
        hit_cost: float = 10.0,
        discount: float = 0.85,
        people: int = 8,
        sample_every: int = 5,
        lookahead: float = 0.35,
        stick: float = 0.5,
        swerve: int = 1,
        future: str = "true",
    ) -> None:
        super().__init__(lookahead)
        if future not in ("true", "constant_velocity"):
            raise ValueError(f"future must be 'true' or 'constant_velocity', got {future!r}")
        self.future = future
        self.horizon, self.margin, self.hit_gap, self.hit_cost = horizon, margin, hit_gap, hit_cost
        self.discount, self.stick, self.swerve = discount, stick, swerve
        self.people, self.sample_every = people, sample_every

    def _candidates(self, base: np.ndarray) -> np.ndarray:
        """(W, A) commands to weigh, column 0 the follower's own: its turn rate and its `swerve`
        neighbours on either side (3: every turn rate), at every speed, plus WAIT. With the
        default 1 it can slow down, wait or swerve, never hold a tight circle for the horizon."""
        W = len(base)
        order = np.argsort(ANGULAR)  # turn rates from right to left
        rank = np.argsort(order)[np.where(base == WAIT, 0, base % 7)]
        steps = np.arange(-self.swerve, self.swerve + 1)
        w_idx = order[np.clip(rank[:, None] + steps[None], 0, 6)]  # (W, 2s+1)
        v_idx = np.arange(len(LINEAR))
        moves = (7 * v_idx[None, :, None] + w_idx[:, None, :]).reshape(W, -1)
        moves = np.where(moves == STOP, WAIT, moves)
        return np.concatenate([base[:, None], moves, np.full((W, 1), WAIT)], 1)

    def _rollouts(self, env: WorldEnv, acts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Robot positions (T, W, A, 2) with each world's A commands held over the horizon, and
        the sample times (T,) in seconds."""
        w, cfg = env.world, env.world.cfg
        W, A = acts.shape
        S, dt = cfg.decision_substeps * self.horizon, cfg.physics_dt
        prof, _, _ = velocity_profile(
            ACTIONS[acts].reshape(-1, 2),
            np.repeat(w.vel, A, 0),
            np.repeat(w.acc, A, 0),
            S,
            dt,
            cfg.v_max,
            cfg.w_max,
            instant=cfg.dynamics == "instant",
        )
        _, vxy = heading_profile(np.repeat(w.theta, A), prof, dt)
        xy = np.repeat(w.pos, A, 0)[None] + dt * np.cumsum(vxy, 0)
        ks = np.arange(self.sample_every - 1, S, self.sample_every)
        return xy[ks].reshape(len(ks), W, A, 2), (ks + 1) * dt

    def _future_people(self, env: WorldEnv, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The `people` nearest people of each world at times t: positions (T, W, K, 2), radii
        (W, K) and presence (W, K). `future` "true": from a fork of the crowd advanced over the
        horizon; "constant_velocity": extrapolated from their current velocities."""
        w, cfg = env.world, env.world.cfg
        cr = w.crowd
        _, pidx = cr.nearest(w.pos, min(self.people, cr.P))
        if self.future == "constant_velocity":  # what an agent could extrapolate from the traces
            pos = np.take_along_axis(cr.pos, pidx[..., None], 1)
            vel = np.take_along_axis(cr.vel, pidx[..., None], 1)
            future = pos[None] + t[:, None, None, None] * vel[None]
        else:
            fork = cr.fork()
            frames = np.concatenate([fork.advance(cfg.crowd_substeps, cfg.crowd_dt)[1:] for _ in range(self.horizon)])
            tc = (np.arange(len(frames)) + 1) * cfg.crowd_dt
            j = np.clip(np.searchsorted(tc, t - 1e-9), 0, len(frames) - 1)
            future = frames[j][:, np.arange(w.W)[:, None], pidx]
        return future, np.take_along_axis(cr.radius, pidx, 1), np.take_along_axis(cr.active, pidx, 1)

    def __call__(self, obs: dict[str, np.ndarray], env: WorldEnv) -> np.ndarray:
        base = super().__call__(obs, env)
        w, cfg = env.world, env.world.cfg
        if w.crowd.P == 0:
            return base
        acts = self._candidates(base)
        xy, t = self._rollouts(env, acts)
        people, radius, present = self._future_people(env, t)
        gap = np.linalg.norm(xy[:, :, :, None] - people[:, :, None], axis=-1) - radius[None, :, None] - cfg.robot_radius
        gap = np.where(present[None, :, None], gap, np.inf).min(-1)  # (T, W, A) to the nearest person
        soon = self.discount ** np.arange(len(t))[:, None, None]
        hit = (soon * (gap < self.hit_gap)).max(0)  # (W, A): a contact, weighted by how soon
        T, W, A = xy.shape[:3]
        idx = np.tile(np.repeat(np.arange(W), A), T)
        # A candidate that grazes a wall (clearance map) is ruled out unless all of them do.
        wall = w._geodesic(xy.reshape(-1, 2), idx, grid=w.clear).reshape(T, W, A).min(0) < cfg.robot_radius + 0.03
        cmd = ACTIONS[acts] / np.array([cfg.v_max, cfg.w_max])
        change = np.abs(cmd - cmd[:, :1]).sum(-1)  # (W, A) how far each command is from the follower's
        cost = (
            w._geodesic(xy[-1].reshape(-1, 2), idx[: W * A]).reshape(W, A)
            + self.hit_cost * hit
            + self.stick * change
            + 100.0 * wall
        )
        best = acts[np.arange(W), cost.argmin(1)]
        keep = (gap[:, :, 0].min(0) >= self.margin) | (base == STOP)
        return np.where(keep, base, best)


class ReactiveAvoider(GeodesicFollower):
    def __init__(self, clearance: float = 0.5, person_gap: float = 1.4) -> None:
        super().__init__()
        self.clearance, self.person_gap = clearance, person_gap

    def __call__(self, obs: dict[str, np.ndarray], env: WorldEnv) -> np.ndarray:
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


def ConstantVelocityLookahead() -> LookaheadAvoider:  # noqa: N802 (a baseline constructor, like the classes)
    """`LookaheadAvoider` on what an agent could know: each person keeps their current velocity
    (observable from their last positions), over a 1 s horizon, where that guess still holds."""
    return LookaheadAvoider(horizon=3, future="constant_velocity")


BASELINES: dict[str, Callable[[], GeodesicFollower]] = {
    "follower": GeodesicFollower,
    "field_follower": FieldFollower,
    "lookahead": LookaheadAvoider,
    "lookahead_cv": ConstantVelocityLookahead,
    "avoider": ReactiveAvoider,
}
