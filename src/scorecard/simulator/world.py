"""Batched simulation of W independent worlds: robot dynamics, crowd, physics, sensors, reward.

Both the single env (W = 1) and the vector env run through this class, so they cannot diverge.
Data path per decision: velocity profile -> crowd (3 steps) -> proxies -> physics loop (10 model
steps, contacts) -> geodesic progress / reward -> LiDAR + observation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .config import SimConfig
from .crowd import BEHAVIOURS, PARK, CrowdBatch, crowd_context
from .episodes import Episode, episode_map, goal_field
from .geodesic import GeodesicField
from .lidar import FAR, scan
from .maps import Map
from .metrics import EpisodeRecord, fastest_time, sct, spl
from .physics import PROXY_PARK, PhysicsSpace
from .robot import ACTIONS, STOP, WAIT, heading_profile, velocity_profile
from .site import SiteState, box_distance

# People per world mirrored into pymunk each decision. Each proxy costs ~3 us per pymunk step for
# 16 worlds; 6 covers the people within one decision's reach at density 0.2 (overflows counted).
PROXIES = 6
REACH = 1.4  # m: robot-person centre distance that can close within one decision at walking speed
CONTACT_TOL = 0.01  # m: a contact starts below this surface distance...
RELEASE = 0.05  # m: ...and ends above this one (hysteresis: no double counting of a scrape)
SQUEEZE = 0.03  # m of wall penetration after which a squeezed robot is put back


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass
class Timers:
    """Cumulative seconds per stage (benchmark profile)."""

    crowd: float = 0.0
    physics: float = 0.0
    lidar: float = 0.0
    observation: float = 0.0
    reset: float = 0.0
    other: float = 0.0
    d: dict = field(default_factory=dict)


class BatchedWorld:
    def __init__(self, num_worlds: int, config: SimConfig | None = None) -> None:
        self.cfg = cfg = config or SimConfig()
        self.W = W = num_worlds
        self.physics = PhysicsSpace(W, PROXIES, cfg.robot_radius)
        self.crowd = CrowdBatch(W)
        self.timers = Timers()
        self.proxy_overflow = 0  # decisions where a person beyond the proxies was within REACH
        self.pos = np.zeros((W, 2))
        self.theta = np.zeros(W)
        self.vel = np.zeros((W, 2))
        self.acc = np.zeros((W, 2))
        self.start = np.zeros((W, 3))
        self.goal = np.zeros((W, 2))
        self.boxes = np.full((W, 1, 4), FAR)
        self.circles = np.zeros((W, 1, 3))
        self.circles[..., 2] = -1.0
        self.geo = np.zeros((W, 1, 1), np.float32)
        self.clear = np.zeros((W, 1, 1), np.float32)
        self.fields: list[GeodesicField | None] = [None] * W
        self.episodes: list[Episode | None] = [None] * W
        self.rngs = [np.random.default_rng(i) for i in range(W)]
        self.steps = np.zeros(W, np.int64)
        self.path_length = np.zeros(W)
        self.min_person = np.full(W, np.inf)
        self.env_collisions = np.zeros(W, np.int64)
        self.human_collisions = np.zeros(W, np.int64)
        self.contact_env = np.zeros(W, bool)
        self.contact_people = np.zeros((W, 0), bool)
        self.geo_prev = np.zeros(W)
        self.geo_start = np.zeros(W)
        self.optimal_time = np.zeros(W)
        self.prev_action = np.full(W, WAIT, np.int64)
        self.odom = np.zeros((W, 3))
        T = cfg.human_history
        self.hist = np.zeros((W, T, 0, 2))
        self.last_scan = np.zeros((W, cfg.lidar_beams))
        self.last_walls = np.zeros((W, cfg.lidar_beams))
        # Site facts (glass, doors): created by the first episode on a map with them, so that a
        # world without site facts does no work for them at all.
        self.site: SiteState | None = None

    # ------------------------------------------------------------------------------------------
    # Reset
    # ------------------------------------------------------------------------------------------
    def reset_world(self, i: int, ep: Episode) -> None:
        t0 = time.perf_counter()
        cfg = self.cfg
        m = episode_map(ep, cfg)
        f = goal_field(m, ep.goal, cfg.robot_radius)
        self.fields[i] = f
        self.episodes[i] = ep
        # Static geometry, padded across worlds.
        B, C = len(m.boxes), len(m.circles)
        if B > self.boxes.shape[1]:
            self.boxes = np.concatenate([self.boxes, np.full((self.W, B - self.boxes.shape[1], 4), FAR)], 1)
        if C > self.circles.shape[1]:
            pad = np.zeros((self.W, C - self.circles.shape[1], 3))
            pad[..., 2] = -1.0
            self.circles = np.concatenate([self.circles, pad], 1)
        self.boxes[i] = FAR
        self.boxes[i, :B] = m.boxes
        self.circles[i] = (0.0, 0.0, -1.0)
        self.circles[i, :C] = m.circles
        if self.W == 1:
            # Fresh space: pymunk keeps solver caches that would make a replay differ slightly.
            self.physics = PhysicsSpace(1, PROXIES, cfg.robot_radius)
        # The robot's body meets the glass too (the LiDAR, reading self.boxes, does not).
        solid = m.boxes if not len(m.glass) else np.vstack([m.boxes, m.glass])
        self.physics.set_geometry(i, solid, m.circles, key=(solid.tobytes(), m.circles.tobytes()))
        self.physics.place_robots(np.array([i]), np.asarray(ep.start[:2], float)[None])
        H, Wd = f.distance.shape
        if H > self.geo.shape[1] or Wd > self.geo.shape[2]:
            g = np.zeros((self.W, max(H, self.geo.shape[1]), max(Wd, self.geo.shape[2])), np.float32)
            g[:, : self.geo.shape[1], : self.geo.shape[2]] = self.geo
            self.geo = g
        self.geo[i] = 1e3
        self.geo[i, :H, :Wd] = f.distance
        if self.clear.shape[1:] != self.geo.shape[1:]:
            c = np.zeros(self.geo.shape, np.float32)
            h0, w0 = min(self.clear.shape[1], c.shape[1]), min(self.clear.shape[2], c.shape[2])
            c[:, :h0, :w0] = self.clear[:, :h0, :w0]
            self.clear = c
        self.clear[i] = 0.0
        self.clear[i, :H, :Wd] = m.clearance  # privileged (scripted baselines, rendering)
        self.geo_shape = getattr(self, "geo_shape", np.ones((self.W, 2), np.int64))
        self.geo_shape[i] = (H, Wd)
        # Robot.
        self.pos[i] = ep.start[:2]
        self.theta[i] = ep.start[2]
        self.start[i] = ep.start
        self.goal[i] = ep.goal
        self.vel[i] = 0.0
        self.acc[i] = 0.0
        self.steps[i] = 0
        self.path_length[i] = 0.0
        self.min_person[i] = np.inf
        self.env_collisions[i] = 0
        self.human_collisions[i] = 0
        self.contact_env[i] = False
        self.prev_action[i] = WAIT
        self.odom[i] = 0.0
        self.optimal_time[i] = np.nan  # computed lazily at episode end
        rng = np.random.default_rng([ep.crowd_seed, 1])
        self.rngs[i] = np.random.default_rng([ep.crowd_seed, 2])
        # Crowd.
        ctx = crowd_context(m, 0.25, cfg.crowd_waypoints)
        if ep.crowd_behaviour == "replay":
            n = 0
            params = dict(ep.crowd_params, trajectories=m.__dict__["_trajectories"])
        else:
            n = min(int(round(ep.crowd_density * ctx.floor_area)), cfg.crowd.max_people)
            params = dict(ep.crowd_params, radius=cfg.person_radius, avoid=np.array([ep.start[:2]]))
        init = BEHAVIOURS[ep.crowd_behaviour](rng, ctx, n, params)
        self.crowd.reset_world(i, ctx, init, rng)
        if m.site is not None or self.site is not None:
            self._reset_site(i, m, ep, len(init.pos))
        self._sync_people_arrays()
        self.contact_people[i] = False
        self.hist[i] = self.crowd.pos[i][None]
        d = self._geodesic(self.pos[i : i + 1], np.array([i]))[0]
        self.geo_prev[i] = d
        self.geo_start[i] = ep.geodesic_distance
        self.timers.reset += time.perf_counter() - t0

    def _reset_site(self, i: int, m: Map, ep: Episode, n_people: int) -> None:
        """World i's site facts for its new episode: glass for the contacts, and crowd slots for
        the people who will step out of its doors (none on a map without site facts)."""
        if self.site is None:
            self.site = SiteState(self.W)
        cr = self.crowd
        if m.site is not None and ep.site is not None:
            cr.ensure(n_people + ep.site.max_emerged, cr.K, cr.H, cr.Wd)
        speed = (ep.crowd_params.get("speed_mean", 1.2), ep.crowd_params.get("speed_std", 0.2))
        self.site.reset_world(
            i, m, ep.site, cr, n_people, np.random.default_rng([ep.crowd_seed, 3]), speed, self.cfg.person_radius
        )

    def _emerged(self, i: int, j: int) -> None:
        """Person j of world i has just stepped out of a door: no history before it, no contact."""
        self.hist[i, :, j] = self.crowd.pos[i, j]
        self.contact_people[i, j] = False

    def _sync_people_arrays(self) -> None:
        P = self.crowd.P
        if self.contact_people.shape[1] < P:
            c = np.zeros((self.W, P), bool)
            c[:, : self.contact_people.shape[1]] = self.contact_people
            self.contact_people = c
            h = np.zeros((self.W, self.cfg.human_history, P, 2))
            h[:] = PARK
            h[:, :, : self.hist.shape[2]] = self.hist
            self.hist = h

    # ------------------------------------------------------------------------------------------
    # Helpers
    # ------------------------------------------------------------------------------------------
    def _geodesic(self, xy: np.ndarray, idx: np.ndarray, grid: np.ndarray | None = None) -> np.ndarray:
        """Bilinear lookup of each world's goal field (or another stacked grid) at (n, 2) points."""
        res = self.cfg.grid_resolution
        H, Wd = self.geo_shape[idx, 0], self.geo_shape[idx, 1]
        fx = np.clip(xy[:, 0] / res - 0.5, 0, Wd - 1.000001)
        fy = np.clip(xy[:, 1] / res - 0.5, 0, H - 1.000001)
        ix, iy = fx.astype(np.int64), fy.astype(np.int64)
        tx, ty = fx - ix, fy - iy
        g = self.geo if grid is None else grid
        ix1, iy1 = np.minimum(ix + 1, Wd - 1), np.minimum(iy + 1, H - 1)
        return (
            g[idx, iy, ix] * (1 - tx) * (1 - ty)
            + g[idx, iy, ix1] * tx * (1 - ty)
            + g[idx, iy1, ix] * (1 - tx) * ty
            + g[idx, iy1, ix1] * tx * ty
        ).astype(np.float64)

    @staticmethod
    def _hysteresis(gap: np.ndarray, state: np.ndarray) -> np.ndarray:
        """Contact flags over model steps (S, ...) from surface gaps, starting from `state`."""
        out = np.empty(gap.shape, bool)
        cur = state
        for k in range(gap.shape[0]):
            cur = (gap[k] < CONTACT_TOL) | (cur & (gap[k] < RELEASE))
            out[k] = cur
        return out

    def _static_distance(self, p: np.ndarray, boxes: np.ndarray, circles: np.ndarray) -> np.ndarray:
        """Signed distance (W,) from robot centres to the given per-world boxes and circles."""
        qx = np.maximum(boxes[..., 0] - p[:, None, 0], p[:, None, 0] - boxes[..., 2])
        qy = np.maximum(boxes[..., 1] - p[:, None, 1], p[:, None, 1] - boxes[..., 3])
        db = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)
        dc = np.hypot(circles[..., 0] - p[:, None, 0], circles[..., 1] - p[:, None, 1]) - np.where(
            circles[..., 2] > 0, circles[..., 2], -1e6
        )
        return np.minimum(db.min(1), dc.min(1))

    # ------------------------------------------------------------------------------------------
    # Step
    # ------------------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> dict[str, np.ndarray]:
        """Advance all worlds one decision. Returns per-world arrays (reward, done flags, ...).

        Phases: drive model -> proxies (nearest people) -> crowd -> physics -> contacts ->
        reward and termination -> state and history."""
        tm = self.timers
        t0 = time.perf_counter()
        if self.site is not None:  # doors: people leave, and step out, before the crowd moves
            self.site.step(self.crowd, self.cfg.decision_dt, self._emerged)
        actions = np.asarray(actions, np.int64).reshape(self.W)
        stop = actions == STOP
        th, vxy = self._drive(actions, stop)
        pidx = self._proxies()
        t1 = time.perf_counter()
        tm.other += t1 - t0
        ppos, pact, prad = self._crowd(pidx)
        t2 = time.perf_counter()
        tm.crowd += t2 - t1
        traj = self._physics(vxy, ppos, prad)
        hits = self._contacts(traj, ppos, pact, prad, pidx)
        t3 = time.perf_counter()
        tm.physics += t3 - t2
        out = self._advance(actions, stop, traj, th, hits)
        tm.other += time.perf_counter() - t3
        return out

    def _drive(self, actions: np.ndarray, stop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The drive model over the decision: headings after each model step (S, W) and planar
        velocities at each step's midpoint heading (S, W, 2). STOP halts the robot at once."""
        cfg = self.cfg
        cmd = ACTIONS[actions].copy()
        prof, self.vel, self.acc = velocity_profile(
            cmd,
            self.vel,
            self.acc,
            cfg.decision_substeps,
            cfg.physics_dt,
            cfg.v_max,
            cfg.w_max,
            instant=cfg.dynamics == "instant",
        )
        prof[:, stop] = 0.0
        self.vel[stop] = 0.0
        self.acc[stop] = 0.0
        # Heading at each model step's midpoint; the robot is a disc, so heading is integrated here.
        return heading_profile(self.theta, prof, cfg.physics_dt)

    def _proxies(self) -> np.ndarray:
        """Indices (W, K) of the PROXIES people nearest to each robot now (K <= PROXIES)."""
        cr = self.crowd
        K = min(PROXIES, cr.P)
        if not K:
            return np.zeros((self.W, 0), np.int64)
        dist, pidx = cr.nearest(self.pos, K)
        if cr.P > K:  # more people within reach than proxies: count (should stay rare)
            kth = np.partition(dist, K, axis=1)[:, K]
            self.proxy_overflow += int((kth < REACH).sum())
        return pidx

    def _crowd(self, pidx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance the crowd one decision; the proxies' positions at every model step
        (S+1, W, K, 2), interpolated between crowd steps, with their activity and radii."""
        cfg, W, cr = self.cfg, self.W, self.crowd
        nc, S, dt = cfg.crowd_substeps, cfg.decision_substeps, cfg.physics_dt
        frames = cr.advance(nc, cfg.crowd_dt)  # (nc + 1, W, P, 2)
        kf = frames[:, np.arange(W)[:, None], pidx]  # (nc + 1, W, K, 2)
        pact = np.take_along_axis(cr.active, pidx, 1)
        prad = np.take_along_axis(cr.radius, pidx, 1)
        tk = np.arange(S + 1) * dt / cfg.crowd_dt
        j = np.minimum(tk.astype(np.int64), nc - 1)
        a = (tk - j)[:, None, None, None]
        ppos = kf[j] * (1 - a) + kf[j + 1] * a  # (S+1, W, K, 2)
        ppos = np.where(pact[None, ..., None], ppos, PARK + np.zeros_like(ppos))
        return ppos, pact, prad

    def _physics(self, vxy: np.ndarray, ppos: np.ndarray, prad: np.ndarray) -> np.ndarray:
        """The pymunk loop: robot positions at every model step (S+1, W, 2). A robot pushed into
        a wall by a person is put back where the decision started (squeeze guard)."""
        cfg, W = self.cfg, self.W
        S, dt = cfg.decision_substeps, cfg.physics_dt
        K = ppos.shape[2]
        phys = self.physics
        pvel = np.diff(ppos, axis=0) / dt
        padded = np.zeros((W, PROXIES))
        padded[:, :K] = prad
        phys.set_proxy_radius(np.where(padded > 0, padded, 0.25))
        ppos_full = np.empty((S + 1, W, PROXIES, 2))
        ppos_full[:] = PROXY_PARK  # unused proxies wait outside the map
        ppos_full[:, :, :K] = ppos
        pvel_full = np.zeros((S, W, PROXIES, 2))
        pvel_full[:, :, :K] = pvel
        traj = np.empty((S + 1, W, 2))
        traj[0] = self.pos
        for k in range(S):
            traj[k + 1] = phys.step(vxy[k], ppos_full[k], pvel_full[k], dt)
        return traj

    def _near_boxes(self, nb: int) -> np.ndarray:
        """The nb boxes (W, nb, 4) nearest to each robot now (contact flags, squeeze guard)."""
        qx = np.maximum(self.boxes[..., 0] - self.pos[:, None, 0], self.pos[:, None, 0] - self.boxes[..., 2])
        qy = np.maximum(self.boxes[..., 1] - self.pos[:, None, 1], self.pos[:, None, 1] - self.boxes[..., 3])
        bd = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0))
        if nb < self.boxes.shape[1]:
            bidx = np.argpartition(bd, nb - 1, axis=1)[:, :nb]
        else:
            bidx = np.broadcast_to(np.arange(nb), (self.W, nb))
        return np.take_along_axis(self.boxes, bidx[..., None], 1)

    def _contacts(
        self, traj: np.ndarray, ppos: np.ndarray, pact: np.ndarray, prad: np.ndarray, pidx: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Contacts with walls and people at every model step (hysteresis), and the squeeze
        guard; updates the contact state and counters. Per-world flags of the decision."""
        cfg, W = self.cfg, self.W
        S = cfg.decision_substeps
        K = ppos.shape[2]
        r_robot = cfg.robot_radius
        nb = min(8, self.boxes.shape[1])
        nboxes = self._near_boxes(nb)
        sd = self._static_distance(
            traj[1:].reshape(-1, 2),
            np.repeat(nboxes[None], S, 0).reshape(S * W, nb, 4),
            np.repeat(self.circles[None], S, 0).reshape(S * W, -1, 3),
        ).reshape(S, W)
        site = self.site
        if site is not None:  # glass is a wall for the body: an environment contact of its own kind
            G = site.glass.shape[1]
            sg = box_distance(traj[1:].reshape(-1, 2), np.repeat(site.glass[None], S, 0).reshape(S * W, G, 4)).reshape(
                S, W
            )
            sd = np.minimum(sd, sg)
        squeezed = sd[-1] < r_robot - SQUEEZE
        if squeezed.any():  # pushed into a wall by a person: put the robot back where it started
            traj[-1, squeezed] = traj[0, squeezed]
            self.physics.place_robots(np.nonzero(squeezed)[0], traj[0, squeezed])
        ce = self._hysteresis(sd - r_robot, self.contact_env)  # (S, W) in contact
        prev_ce = np.concatenate([self.contact_env[None], ce[:-1]], 0)
        env_start_k = ce & ~prev_ce
        self.env_collisions += env_start_k.sum(0)
        self.contact_env = ce[-1]
        if site is not None:
            cg = self._hysteresis(sg - r_robot, site.contact)
            site.collisions += (cg & ~np.concatenate([site.contact[None], cg[:-1]], 0)).sum(0)
            site.contact = cg[-1]
        hits = {
            "env_started": env_start_k.any(0),
            "env_any": ce.any(0),
            "hum_started": np.zeros(W, bool),
            "hum_any": np.zeros(W, bool),
            "nearest": np.full(W, np.inf),
        }  # nearest: smallest gap to a person
        if K:
            rows = np.arange(W)[:, None]
            gap = np.hypot(*(ppos[1:] - traj[1:, :, None]).transpose(3, 0, 1, 2)) - prad - r_robot  # (S, W, K)
            gap = np.where(pact, gap, np.inf)
            hits["nearest"] = gap.min((0, 2))  # surface to surface
            prev0 = self.contact_people[rows, pidx]
            now = self._hysteresis(gap, prev0)
            prev = np.concatenate([prev0[None], now[:-1]], 0)
            started = now & ~prev
            self.human_collisions += started.sum((0, 2))
            hits["hum_started"] = started.any((0, 2))
            hits["hum_any"] = now.any((0, 2))
            self.contact_people[:] = False
            self.contact_people[rows, pidx] = now[-1]
        return hits

    def _reward(
        self, stop: np.ndarray, d_now: np.ndarray, hits: dict[str, np.ndarray], terminated: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The paper's dense reward (plus the optional separate human-contact and proximity
        costs, and the training-only failed-STOP cost), success (STOP within the success radius
        of the goal), and the training-only part of the reward (0 in the paper's reward)."""
        cfg = self.cfg
        success = stop & (self.geo_prev <= cfg.success_radius)
        delta = np.where(stop, 0.0, d_now - self.geo_prev)
        if cfg.collision_penalty == "contact":
            env_hit, hum_hit = hits["env_any"], hits["hum_any"]
        else:
            env_hit, hum_hit = hits["env_started"], hits["hum_started"]
        if cfg.human_collision_cost is None:
            penalty = cfg.collision_cost * (env_hit | hum_hit)
        else:
            penalty = cfg.collision_cost * env_hit + cfg.human_collision_cost * hum_hit
        if cfg.proximity_cost is not None:
            closeness = np.clip(1.0 - hits["nearest"] / cfg.proximity_margin, 0.0, 1.0)
            penalty = penalty + cfg.proximity_cost * closeness
        reward = cfg.reward_success * success - cfg.reward_distance * delta - penalty - cfg.slack_cost
        shaping = np.zeros(self.W)
        if cfg.failed_stop_penalty or cfg.failed_stop_penalty_per_m:
            # An end without success before the time limit; the distance left is where the
            # robot stopped (d_now once it moved, e.g. into a collision that ends the episode).
            failed = terminated & ~success
            left = np.where(stop, self.geo_prev, d_now)
            shaping = -(failed * (cfg.failed_stop_penalty + cfg.failed_stop_penalty_per_m * left))
            reward = reward + shaping
        return reward, success, shaping

    def _advance(
        self, actions: np.ndarray, stop: np.ndarray, traj: np.ndarray, th: np.ndarray, hits: dict[str, np.ndarray]
    ) -> dict[str, np.ndarray]:
        """Progress, reward and termination; then the robot's state, odometry and the people's
        history move on to the end of the decision."""
        cfg = self.cfg
        path = np.hypot(*np.diff(traj, axis=0).transpose(2, 0, 1)).sum(0)
        pos = traj[-1]
        prev_pos, prev_theta = self.pos, self.theta
        self.pos = pos
        self.theta = wrap_angle(th[-1])
        self.path_length += path
        self.min_person = np.minimum(self.min_person, hits["nearest"])
        self.steps += 1
        d_now = self._geodesic(pos, np.arange(self.W))
        terminated = stop | (cfg.end_on_collision & (hits["env_started"] | hits["hum_started"]))
        truncated = ~terminated & (self.steps >= cfg.max_steps)
        reward, success, shaping = self._reward(stop, d_now, hits, terminated)
        self.geo_prev = np.where(stop, self.geo_prev, d_now)
        self._odometry(prev_pos, prev_theta)
        self.prev_action = actions
        self.hist[:, :-1] = self.hist[:, 1:]
        self.hist[:, -1] = self.crowd.pos[:, : self.hist.shape[2]]
        out = {
            "reward": reward,
            "training_shaping": shaping,
            "terminated": terminated,
            "truncated": truncated,
            "success": success,
            "stopped": stop,
            "collision_env": hits["env_started"],
            "collision_human": hits["hum_started"],
            "in_contact": hits["env_any"] | hits["hum_any"],
            "geodesic_distance": self.geo_prev.copy(),
            "env_collisions": self.env_collisions.copy(),
            "human_collisions": self.human_collisions.copy(),
        }
        if self.site is not None:
            out["glass_collisions"] = self.site.collisions.copy()
        return out

    def _odometry(self, prev_pos: np.ndarray, prev_theta: np.ndarray) -> None:
        st, sr = self.cfg.odom_noise_std
        if st == 0 and sr == 0:
            return
        c, s = np.cos(prev_theta), np.sin(prev_theta)
        d = self.pos - prev_pos
        dx, dy = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
        dth = wrap_angle(self.theta - prev_theta)
        for i, rng in enumerate(self.rngs):
            n = rng.normal(size=3)
            mag = np.hypot(dx[i], dy[i])
            ddx, ddy = dx[i] + st * mag * n[0], dy[i] + st * mag * n[1]
            ddt = dth[i] + sr * abs(dth[i]) * n[2]
            ce, se = np.cos(self.odom[i, 2]), np.sin(self.odom[i, 2])
            self.odom[i, 0] += ce * ddx - se * ddy
            self.odom[i, 1] += se * ddx + ce * ddy
            self.odom[i, 2] = wrap_angle(self.odom[i, 2] + ddt)

    # ------------------------------------------------------------------------------------------
    # Observations
    # ------------------------------------------------------------------------------------------
    def observe(self, worlds: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Observations of all worlds, or of `worlds` only (rows in that order): the vector env
        observes just the worlds that started a new episode after a step."""
        cfg = self.cfg
        t0 = time.perf_counter()
        if worlds is not None and cfg.lidar_noise_std > 0:
            # LiDAR noise draws from every world's stream on each observation: observe all, so
            # the streams advance as they always have.
            return {k: v[worlds] for k, v in self.observe().items()}
        w = slice(None) if worlds is None else np.asarray(worlds, np.int64)
        pos, theta = self.pos[w], self.theta[w]
        cr = self.crowd
        people = np.concatenate([cr.pos[w], np.where(cr.active[w], cr.radius[w], -1.0)[..., None]], -1)
        full, walls = scan(pos, theta, cfg.lidar_beams, cfg.lidar_max_range, self.boxes[w], self.circles[w], people)
        if cfg.lidar_noise_std > 0:
            noise = np.stack([r.normal(0, cfg.lidar_noise_std, cfg.lidar_beams) for r in self.rngs])
            full = np.where(full < cfg.lidar_max_range, np.clip(full + noise, 0, cfg.lidar_max_range), full)
        if worlds is None:
            self.last_scan, self.last_walls = full, walls
        else:
            self.last_scan[w], self.last_walls[w] = full, walls
        t1 = time.perf_counter()
        self.timers.lidar += t1 - t0
        c, s = np.cos(theta), np.sin(theta)
        rel = self.goal[w] - pos
        gx, gy = c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]
        gd = np.hypot(gx, gy)
        goal = np.stack(
            [
                gd,
                np.where(gd > 1e-9, gx / np.maximum(gd, 1e-9), 1.0),
                np.where(gd > 1e-9, gy / np.maximum(gd, 1e-9), 0.0),
            ],
            1,
        )
        if cfg.odom_noise_std == (0.0, 0.0):
            start = self.start[w]
            c0, s0 = np.cos(start[:, 2]), np.sin(start[:, 2])
            d = pos - start[:, :2]
            ox, oy = c0 * d[:, 0] + s0 * d[:, 1], -s0 * d[:, 0] + c0 * d[:, 1]
            oth = theta - start[:, 2]
        else:
            odom = self.odom[w]
            ox, oy, oth = odom[:, 0], odom[:, 1], odom[:, 2]
        odom = np.stack([ox, oy, np.cos(oth), np.sin(oth)], 1)
        humans, mask = self._humans(w, pos, walls, c, s)
        out: dict[str, np.ndarray] = {
            "scan": full.astype(np.float32),
            "goal": goal.astype(np.float32),
            "odom": odom.astype(np.float32),
            "prev_action": self.prev_action[w].copy(),
            "humans": humans,
            "humans_mask": mask,
        }
        if cfg.route_hint is not None:
            idx = np.arange(self.W)[w]
            out["route"] = self._route(idx, cfg.route_hint, np.arctan2(gy, gx))
        if cfg.site.enabled:  # a fleet localises on the site map: the pose in the map frame
            out["site_pose"] = np.stack([pos[:, 0], pos[:, 1], c, s], 1).astype(np.float32)
        self.timers.observation += time.perf_counter() - t1
        return out

    ROUTE_BEARINGS = 32  # ring samples of the route hint, 11.25 degrees apart

    def _route(self, idx: np.ndarray, radius: float, goal_bearing: np.ndarray) -> np.ndarray:
        """(n, 3) [geodesic distance, cos, sin] of the bearing (robot frame) to the point of
        least geodesic distance on a ring of `radius` m around each of the worlds `idx`; within
        `radius` of the goal (by geodesic distance) the goal's own bearing. Zeros for worlds
        without an episode."""
        B = self.ROUTE_BEARINGS
        pos = self.pos[idx]
        here = self._geodesic(pos, idx)
        angles = np.linspace(-np.pi, np.pi, B, endpoint=False)
        ring = pos[:, None, :] + radius * np.stack([np.cos(angles), np.sin(angles)], -1)[None]
        d = self._geodesic(ring.reshape(-1, 2), np.repeat(idx, B)).reshape(len(idx), B)
        bearing = np.where(here <= radius, goal_bearing, wrap_angle(angles[d.argmin(1)] - self.theta[idx]))
        out = np.stack([np.clip(here, 0.0, 1e3), np.cos(bearing), np.sin(bearing)], 1)
        active = np.array([self.episodes[i] is not None for i in idx])
        return np.where(active[:, None], out, 0.0).astype(np.float32)

    def _humans(
        self, w: slice | np.ndarray, pos: np.ndarray, walls: np.ndarray, c: np.ndarray, s: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Trace of the visible people nearest to each robot of the worlds `w`, robot frame."""
        cfg = self.cfg
        n = len(pos)
        M, T = cfg.human_slots, cfg.human_history
        cr = self.crowd
        P = cr.P
        out = np.zeros((n, M, T, 2), np.float32)
        mask = np.zeros((n, M), np.float32)
        if P == 0:
            return out, mask
        active, radius = cr.active[w], cr.radius[w]
        rel = cr.pos[w] - pos[:, None]
        rx = c[:, None] * rel[..., 0] + s[:, None] * rel[..., 1]
        ry = -s[:, None] * rel[..., 0] + c[:, None] * rel[..., 1]
        dist = np.hypot(rx, ry)
        bearing = np.arctan2(ry, rx)
        R = cfg.lidar_beams
        beam = np.round(bearing / (2 * np.pi / R)).astype(np.int64) % R
        wall = np.take_along_axis(walls, beam, 1)
        vis = active & (dist <= cfg.human_max_range) & (dist - radius <= wall)
        if cfg.human_fov_deg < 360.0:
            vis &= np.abs(bearing) <= np.deg2rad(cfg.human_fov_deg) / 2
        key = np.where(vis, dist, np.inf)
        m = min(M, P)
        order = np.argsort(key, axis=1)[:, :m]
        valid = np.take_along_axis(vis, order, 1)
        h = self.hist[w, :, :P]  # (n, T, P, 2)
        sel = np.take_along_axis(h, order[:, None, :, None], 2)  # (n, T, m, 2)
        d = sel - pos[:, None, None]
        hx = c[:, None, None] * d[..., 0] + s[:, None, None] * d[..., 1]
        hy = -s[:, None, None] * d[..., 0] + c[:, None, None] * d[..., 1]
        traj = np.stack([hx, hy], -1).transpose(0, 2, 1, 3)  # (n, m, T, 2)
        out[:, :m] = np.where(valid[..., None, None], traj, 0.0)
        mask[:, :m] = valid
        return out, mask

    # ------------------------------------------------------------------------------------------
    # Episode record
    # ------------------------------------------------------------------------------------------
    def record(self, i: int, success: bool, stopped: bool, truncated: bool) -> EpisodeRecord:
        cfg = self.cfg
        ep = self.episodes[i]
        f = self.fields[i]
        if np.isnan(self.optimal_time[i]):
            assert f is not None, "reset_world sets a world's goal field where it marks its optimal time unknown"
            path = f.path(self.start[i, :2])
            self.optimal_time[i] = fastest_time(path, float(self.start[i, 2]), cfg.v_max, cfg.w_max)
        # Completion time: decisions before the STOP decision, each decision_dt long.
        steps = int(self.steps[i])
        time_s = (steps - 1 if stopped else steps) * cfg.decision_dt
        geo_start = float(self.geo_start[i])
        return EpisodeRecord(
            episode_id=ep.episode_id if ep else "",
            scenario=ep.scenario if ep else "",
            success=bool(success),
            spl=spl(bool(success), geo_start, float(self.path_length[i])),
            sct=sct(bool(success), float(self.optimal_time[i]), time_s),
            human_collisions=int(self.human_collisions[i]),
            env_collisions=int(self.env_collisions[i]),
            path_length=float(self.path_length[i]),
            time_s=float(time_s),
            steps=steps,
            min_person_distance=float(self.min_person[i]),
            geodesic_start_distance=geo_start,
            optimal_time_s=float(self.optimal_time[i]),
            final_geodesic_distance=float(self.geo_prev[i]),
            stopped=bool(stopped),
            truncated=bool(truncated),
            extra=self._site_record(i) if ep is not None and ep.site is not None else {},
        )

    def _site_record(self, i: int) -> dict[str, int]:
        """What an episode with site facts adds to its record (glass contacts are among the
        environment contacts too)."""
        site = self.site
        if site is None:
            return {"glass_collisions": 0, "emerged_people": 0}
        return {"glass_collisions": int(site.collisions[i]), "emerged_people": int(site.emerged(i).sum())}
