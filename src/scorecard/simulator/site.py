"""Site facts: lasting hidden facts of a building, drawn per map from its seed (off by default).

* Blind doors: alcoves of one geometry (two jambs in front of a wall) at `n_doors` places of a
  map. People step out of the `n_active` active ones at random times (Poisson, `door_rate` per
  minute), walk the map as ordinary crowd members and, after a while, leave through another
  door. An inactive door looks exactly like an active one to every sensor: only earlier visits
  tell which doors to fear.
* Glass: thin panes across routes. The robot's body collides with them, the LiDAR sees through
  them, people see and avoid them, and the geodesic distance (reward, success, SPL) goes around
  them: they are walls of the map's navigable grid, but not LiDAR targets.

Which doors there are, which are active, and where the glass stands depend only on the map (its
family, seed, size, grid, the robot radius) and the site settings that decide facts
(`SiteConfig.facts_key`): the same in every episode on that map.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .config import SiteConfig
from .crowd import LEAVE, CrowdBatch
from .geodesic import distance_field
from .lidar import FAR
from .maps import WALL, Map, cached_map, largest_component, signed_distance

DOOR_WIDTH = 1.0  # m between the jambs: a 0.3 m person passes, a 0.6 m robot barely fits in
JAMB_DEPTH = 0.4  # m the jambs stand out of the wall: the alcove hides who is about to step out
SPAWN_DEPTH = 0.35  # m from the wall face: where people appear, inside the alcove
DOOR_SPACING = 2.0  # m at least between two doors' openings
GLASS_THICKNESS = 0.05
GLASS_PASS = 0.7  # m left free beyond each end of a pane (the robot's 0.6 m + margin)
GLASS_HALF = (0.4, 1.2)  # half-length range of a pane, m
EXIT_RADIUS = 0.5  # m from a door's opening where a leaving person is gone
CLEAR_RADIUS = 0.7  # m: a door waits while someone stands this close to its opening
LEAVE_LIMIT = 60.0  # s a leaving person may take to reach its door before it is taken out


@dataclass(frozen=True)
class SiteFacts:
    """The site facts of one map (map frame, metres)."""

    key: tuple  # part of the goal-field cache key: the walls differ from the plain map's
    doors: np.ndarray  # (D, 2) door openings, where people appear
    normals: np.ndarray  # (D, 2) unit, out of the wall into the room
    active: np.ndarray  # (D,) bool: people step out of these
    frames: np.ndarray  # (2D, 4) the jambs, two per door (in the map's boxes)
    glass: np.ndarray  # (G, 4) panes (the map's glass)


# ---------------------------------------------------------------------------------------------
# Facts of a map
# ---------------------------------------------------------------------------------------------


@lru_cache(maxsize=512)
def cached_site_map(
    family: str, seed: int, size: tuple[float, float], resolution: float, robot_radius: float, facts_key: tuple
) -> Map:
    """The map with its site facts: the plain map's walls plus door jambs (`boxes`), glass
    (`glass`), and `site` (SiteFacts). A pure function of its key, cached like `cached_map`."""
    base = cached_map(family, seed, size, resolution, robot_radius)
    site_seed, n_doors, n_active, glass_panes = facts_key
    rng = np.random.default_rng([seed & 0xFFFFFFFF, site_seed, 0x517E])
    plan = _Plan(base, robot_radius)
    doors, normals, frames = _place_doors(plan, rng, n_doors)
    glass = _place_glass(plan, rng, glass_panes, doors)
    # Which doors are active: a stream of its own, so n_active never moves a door.
    pick = np.random.default_rng([seed & 0xFFFFFFFF, site_seed, 0xAC71]).permutation(len(doors))[:n_active]
    active = np.zeros(len(doors), bool)
    active[pick] = True
    facts = SiteFacts(("site",) + tuple(facts_key), doors, normals, active, frames.reshape(-1, 4), glass)
    return Map(
        base.width,
        base.height,
        plan.boxes,
        base.circles,
        base.family,
        base.seed,
        base.resolution,
        glass=glass,
        site=facts,
    )


def site_map(base: Map, site: SiteConfig, robot_radius: float, size: tuple[float, float]) -> Map:
    """`base` (a generated map) with the site facts `site` decides."""
    return cached_site_map(base.family, base.seed, tuple(size), base.resolution, robot_radius, site.facts_key())


def _door_frame(face: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """The two jambs (2, 4) of a door whose opening centre lies on the wall face `face`."""
    tangent = np.array([-normal[1], normal[0]])
    boxes = []
    for side in (-1.0, 1.0):
        mid = face + side * (DOOR_WIDTH / 2 + WALL / 2) * tangent + normal * (JAMB_DEPTH / 2)
        half = np.abs(tangent) * (WALL / 2) + np.abs(normal) * (JAMB_DEPTH / 2)
        boxes.append([mid[0] - half[0], mid[1] - half[1], mid[0] + half[0], mid[1] + half[1]])
    return np.asarray(boxes)


def _door_candidates(m: Map, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """(face point, normal) places on the long faces of thin walls with free floor in front."""
    out = []
    span = DOOR_WIDTH / 2 + WALL + 0.4  # keep clear of wall ends (doorways, corners)
    for x0, y0, x1, y1 in m.boxes:
        horizontal = (y1 - y0) <= WALL + 1e-6 and (x1 - x0) >= 2 * span + 0.2
        vertical = (x1 - x0) <= WALL + 1e-6 and (y1 - y0) >= 2 * span + 0.2
        if not (horizontal or vertical):
            continue
        for sign in (-1.0, 1.0):
            for u in rng.uniform((x0 if horizontal else y0) + span, (x1 if horizontal else y1) - span, 2):
                if horizontal:
                    face, normal = np.array([u, y1 if sign > 0 else y0]), np.array([0.0, sign])
                else:
                    face, normal = np.array([x1 if sign > 0 else x0, u]), np.array([sign, 0.0])
                out.append((face, normal))
    return [out[k] for k in rng.permutation(len(out))]


SLACK = 0.05  # m beyond the robot radius that a passage must keep where site facts are added


class _Plan:
    """A map's geometry while site facts are added to it, with its clearance grid kept up to
    date one obstacle at a time (the signed distance to a union is the minimum over its parts)."""

    def __init__(self, m: Map, robot_radius: float) -> None:
        self.m, self.r = m, robot_radius
        self.boxes, self.glass = m.boxes, np.zeros((0, 4))
        self.clear = m.clearance.astype(np.float64)
        xs, ys = m.cell_centers()
        gx, gy = np.meshgrid(xs, ys)
        self.points = np.stack([gx.ravel(), gy.ravel()], 1)
        self.main = largest_component(self.clear >= robot_radius + SLACK)

    def distance(self, pts: np.ndarray) -> np.ndarray:
        """Exact signed distance from (n, 2) points to everything placed so far."""
        return signed_distance(pts, np.vstack([self.boxes, self.glass]), self.m.circles)

    def navigable(self) -> np.ndarray:
        return largest_component(self.clear >= self.r)

    def try_add(self, boxes: np.ndarray, glass: bool, walk_to: np.ndarray | None = None) -> bool:
        """Add `boxes` unless they cut the robot's free space (with a little slack): the cells of
        its main piece that stay free must stay one piece (1% of them may be lost). `walk_to`: a
        point that must stay in the crowd's walkable area."""
        clear = np.minimum(self.clear, signed_distance(self.points, boxes, np.zeros((0, 3))).reshape(self.clear.shape))
        free = clear >= self.r + SLACK
        main = largest_component(free)
        if (self.main & free & ~main).sum() > 0.01 * self.main.sum():
            return False
        if walk_to is not None:
            r, c = self.m.world_to_cell(walk_to)
            if not largest_component(clear >= 0.3)[r, c]:
                return False
        self.clear, self.main = clear, main
        if glass:
            self.glass = np.vstack([self.glass, boxes])
        else:
            self.boxes = np.vstack([self.boxes, boxes])
        return True


def _door_fits(plan: _Plan, face: np.ndarray, normal: np.ndarray, nav: np.ndarray) -> bool:
    """Nothing but its own wall near the alcove, and open, reachable floor in front of it."""
    m = plan.m
    tangent = np.array([-normal[1], normal[0]])
    inside = face + normal * SPAWN_DEPTH
    probes = np.array([inside, inside + tangent * (DOOR_WIDTH / 2 + WALL), inside - tangent * (DOOR_WIDTH / 2 + WALL)])
    front = face + normal[None] * np.array([[0.9], [1.5]])
    if (front < 0.2).any() or (front[:, 0] > m.width - 0.2).any() or (front[:, 1] > m.height - 0.2).any():
        return False
    d = plan.distance(np.vstack([probes, front]))
    if (d[:3] < SPAWN_DEPTH - 0.02).any() or (d[3:] < 0.5).any():
        return False
    rc = m.world_to_cell(front)
    return bool(nav[rc[:, 0], rc[:, 1]].all())


def _place_doors(plan: _Plan, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Up to `count` doors: openings (D, 2), normals (D, 2), jambs (D, 2, 4)."""
    doors: list[np.ndarray] = []
    normals: list[np.ndarray] = []
    frames: list[np.ndarray] = []
    nav = plan.navigable()
    for face, normal in _door_candidates(plan.m, rng) if count else []:
        if len(doors) == count:
            break
        spawn = face + normal * SPAWN_DEPTH
        if any(np.hypot(*(spawn - d)) < DOOR_SPACING for d in doors) or not _door_fits(plan, face, normal, nav):
            continue
        frame = _door_frame(face, normal)
        if plan.try_add(frame, glass=False, walk_to=spawn):  # people must be able to walk out
            doors.append(spawn)
            normals.append(normal)
            frames.append(frame)
    if not doors:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 4))
    return np.asarray(doors), np.asarray(normals), np.asarray(frames)


def _route(m: Map, rng: np.random.Generator, nav: np.ndarray) -> np.ndarray:
    """A shortest path (K, 2) between a random free cell and a far one: where people and robots
    would walk."""
    rows, cols = np.nonzero(nav)
    a = int(rng.integers(len(rows)))
    goal = m.cell_to_world(np.array([rows[a], cols[a]]))
    f = distance_field(nav, goal, m.resolution)
    d = f.distance[rows, cols]
    far = np.nonzero(d >= np.quantile(d, 0.7))[0]
    b = int(far[rng.integers(len(far))])
    return f.path(m.cell_to_world(np.array([rows[b], cols[b]])))


def _pane_across(plan: _Plan, route: np.ndarray, rng: np.random.Generator) -> np.ndarray | None:
    """An axis-aligned pane across `route` where the floor is open enough to pass either end."""
    seg = np.diff(route, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    if lengths.sum() < 2.0:
        return None
    # Points along the route, away from its ends (a start or goal right at the glass is dull).
    s = np.linspace(0.25, 0.75, 21) * lengths.sum()
    k = np.minimum(np.searchsorted(np.cumsum(lengths), s), len(seg) - 1)
    t = (s - np.concatenate([[0.0], np.cumsum(lengths)])[k]) / np.maximum(lengths[k], 1e-9)
    pts = route[k] + seg[k] * t[:, None]
    clear = plan.distance(pts)
    for j in rng.permutation(len(pts)):
        room = clear[j] - GLASS_PASS
        if room < GLASS_HALF[0]:
            continue
        half = float(min(rng.uniform(*GLASS_HALF), room))
        along_x = abs(seg[k[j], 0]) >= abs(seg[k[j], 1])  # the route runs along x: a pane along y
        hx, hy = (GLASS_THICKNESS / 2, half) if along_x else (half, GLASS_THICKNESS / 2)
        x, y = pts[j]
        return np.array([x - hx, y - hy, x + hx, y + hy])
    return None


def _place_glass(plan: _Plan, rng: np.random.Generator, count: int, doors: np.ndarray) -> np.ndarray:
    """Up to `count` panes (G, 4) across main routes, each keeping the free space in one piece."""
    placed: list[np.ndarray] = []
    for _ in range(6 * count):
        if len(placed) == count:
            break
        pane = _pane_across(plan, _route(plan.m, rng, plan.navigable()), rng)
        if pane is None:
            continue
        centre = pane.reshape(2, 2).mean(0)
        if len(doors) and np.hypot(*(doors - centre).T).min() < 2.0:
            continue  # keep the doors' fronts free for the people stepping out
        if any(np.hypot(*(p.reshape(2, 2).mean(0) - centre)) < 2.0 for p in placed):
            continue
        if plan.try_add(pane[None], glass=True):
            placed.append(pane)
    return np.asarray(placed).reshape(-1, 4)


# ---------------------------------------------------------------------------------------------
# The doors at work: people stepping out of the active ones, and leaving through any
# ---------------------------------------------------------------------------------------------


def box_distance(p: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Signed distance (n,) from points (n, 2) to per-point boxes (n, B, 4); FAR-padded rows
    are far away."""
    qx = np.maximum(boxes[..., 0] - p[:, None, 0], p[:, None, 0] - boxes[..., 2])
    qy = np.maximum(boxes[..., 1] - p[:, None, 1], p[:, None, 1] - boxes[..., 3])
    return (np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)).min(1)


@dataclass
class _WorldDoors:
    """One world's doors during an episode."""

    facts: SiteFacts
    config: SiteConfig
    rng: np.random.Generator
    slots: np.ndarray  # crowd slots reserved for people from the doors
    first_exit: int  # crowd waypoint index of door 0 (exits follow the waypoints)
    speed: tuple[float, float]  # mean and sd of their preferred speed, m/s
    radius: tuple[float, float]
    pending: np.ndarray  # (D,) arrivals waiting behind each door
    leave_at: np.ndarray  # per slot: crowd time at which the person heads for a door
    since: np.ndarray  # per slot: crowd time at which the person started leaving
    exit_door: np.ndarray  # per slot
    emerged: np.ndarray  # (D,) people who stepped out of each door this episode


class SiteState:
    """Per-world site state of a BatchedWorld: glass (for contacts), doors, counters."""

    def __init__(self, num_worlds: int) -> None:
        self.W = num_worlds
        self.glass = np.full((num_worlds, 1, 4), FAR)
        self.contact = np.zeros(num_worlds, bool)
        self.collisions = np.zeros(num_worlds, np.int64)
        self.doors: list[_WorldDoors | None] = [None] * num_worlds
        self.facts: list[SiteFacts | None] = [None] * num_worlds

    def reset_world(
        self,
        i: int,
        m: Map,
        site: SiteConfig | None,
        crowd: CrowdBatch,
        n_people: int,
        rng: np.random.Generator,
        speed: tuple[float, float],
        radius: tuple[float, float],
    ) -> None:
        """World i starts an episode on map `m`; `n_people` crowd slots are taken already."""
        self.contact[i] = False
        self.collisions[i] = 0
        self.glass[i] = FAR
        self.doors[i] = None
        facts = self.facts[i] = m.site
        if facts is None or site is None:
            return
        G = len(facts.glass)
        if G > self.glass.shape[1]:
            self.glass = np.concatenate([self.glass, np.full((self.W, G - self.glass.shape[1], 4), FAR)], 1)
        self.glass[i, :G] = facts.glass
        if not facts.active.any() or site.door_rate <= 0:
            return
        slots = np.arange(n_people, n_people + site.max_emerged)
        k = site.max_emerged
        self.doors[i] = _WorldDoors(
            facts,
            site,
            rng,
            slots,
            int(crowd.n_waypoints_i[i]),
            speed,
            radius,
            np.zeros(len(facts.doors), np.int64),
            np.full(k, np.inf),
            np.zeros(k),
            np.zeros(k, np.int64),
            np.zeros(len(facts.doors), np.int64),
        )

    def step(self, crowd: CrowdBatch, dt: float, on_spawn: Callable[[int, int], None]) -> None:
        """Once per decision of `dt` s, before the crowd moves: leavers reach their doors and go,
        people whose time is up head for a door, and new arrivals step out of the active doors
        (one per door and decision, when nobody stands in its opening)."""
        for i, wd in enumerate(self.doors):
            if wd is not None:
                self._leave(i, wd, crowd)
                self._arrive(i, wd, crowd, dt, on_spawn)

    def _leave(self, i: int, wd: _WorldDoors, crowd: CrowdBatch) -> None:
        now = crowd.time[i]
        s = wd.slots
        act = crowd.active[i, s]
        if not act.any():
            return
        leaving = act & (crowd.mode[i, s] == LEAVE)
        doors = wd.facts.doors[wd.exit_door]
        gone = leaving & ((np.hypot(*(crowd.pos[i, s] - doors).T) < EXIT_RADIUS) | (now - wd.since > LEAVE_LIMIT))
        for k in np.nonzero(gone)[0]:
            crowd.remove(i, s[k])
            wd.leave_at[k] = np.inf
        start = act & ~leaving & (now >= wd.leave_at)
        for k in np.nonzero(start)[0]:
            crowd.mode[i, s[k]] = LEAVE
            crowd.waypoint[i, s[k]] = wd.first_exit + wd.exit_door[k]
            wd.since[k] = now

    def _arrive(
        self, i: int, wd: _WorldDoors, crowd: CrowdBatch, dt: float, on_spawn: Callable[[int, int], None]
    ) -> None:
        f, cfg, rng = wd.facts, wd.config, wd.rng
        lam = cfg.door_rate / 60.0 * dt
        wd.pending[f.active] += rng.poisson(lam, int(f.active.sum()))
        for d in np.nonzero(wd.pending > 0)[0]:
            free = np.nonzero(~crowd.active[i, wd.slots])[0]
            if not len(free):
                return
            near = np.hypot(*(crowd.pos[i] - f.doors[d]).T)
            if (crowd.active[i] & (near < CLEAR_RADIUS)).any():
                continue  # someone in the opening: the next one waits behind the door
            k = int(free[0])
            v = float(np.clip(rng.normal(*wd.speed), 0.4, 1.9))
            r = float(rng.uniform(*wd.radius))
            others = np.nonzero(np.arange(len(f.doors)) != d)[0]
            wd.exit_door[k] = int(rng.choice(others)) if len(others) else d
            wd.leave_at[k] = crowd.time[i] + rng.exponential(cfg.door_stay)
            waypoint = int(rng.integers(crowd.n_waypoints_i[i]))
            crowd.spawn(
                i,
                int(wd.slots[k]),
                f.doors[d],
                f.normals[d] * v,
                r,
                v,
                float(np.clip(rng.normal(1.0, 0.3), 0.3, 3.0)),
                waypoint,
            )
            wd.pending[d] -= 1
            wd.emerged[d] += 1
            on_spawn(i, int(wd.slots[k]))

    def emerged(self, i: int) -> np.ndarray:
        """(D,) people who stepped out of each of world i's doors in its episode so far."""
        wd = self.doors[i]
        facts = self.facts[i]
        return wd.emerged.copy() if wd is not None else np.zeros(0 if facts is None else len(facts.doors), np.int64)
