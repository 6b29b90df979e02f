"""Non-reactive crowd: social-force people following geodesic direction fields, batched over worlds.

People avoid walls and each other (Helbing-style social force) but ignore the robot. Each person
walks towards one of K per-map waypoints by following the negative gradient of that waypoint's
fast-marching distance field, i.e. along geodesic paths. Behaviours (random waypoints, grouping,
idling, wild, replay, ...) are named samplers of per-person parameters and modes, registered in
`BEHAVIOURS`; one vectorised step function integrates all of them for all worlds at once.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import skfmm
from scipy import ndimage

from . import kernels
from .maps import Map, largest_component
from .trajectories import Trajectories

WALK, IDLE, FOLLOW, REPLAY = 0, 1, 2, 3
# Walks to an exit (site facts' doors) and takes no part in waypoint arrivals and jams; the
# kernels walk it like WALK (they special-case IDLE, FOLLOW and REPLAY only).
LEAVE = 4
PARK = np.array([-50.0, -50.0])  # where absent people wait (outside every map)

# Social-force constants (Helbing & Molnar 1995 style; chosen for 0.2-0.3 m radii).
A_PEOPLE, B_PEOPLE, LAMBDA = 2.0, 0.3, 0.35
A_WALL, B_WALL = 3.0, 0.1
PAIR_CUTOFF = 2.5  # m between centres; beyond it the repulsion is < 0.1% of its contact value
NEIGHBOURS = 8  # people interacting with each person (nearest, refreshed every few steps)
NEIGHBOUR_REFRESH = 6  # two decisions
ACC_CAP = 8.0  # m/s^2 bound on the total acceleration (keeps overlaps from exploding)
KEEP_RIGHT = 0.6  # sidestep force / repulsion for people ahead (breaks head-on deadlocks)
TAU = 0.5  # relaxation time towards the desired velocity, s
_CONSTS = np.array([0.0] * 9)  # filled below, order of kernels.advance_kernel
ARRIVE = 0.8  # waypoint reached within this distance, m
STUCK_SPEED, STUCK_TIME = 0.15, 4.0  # slower than this for this long: pick another waypoint


_CONSTS[:] = [TAU, A_PEOPLE, B_PEOPLE, LAMBDA, A_WALL, B_WALL, ACC_CAP, PAIR_CUTOFF, KEEP_RIGHT]

# ---------------------------------------------------------------------------------------------
# Per-map context (cached on the map object)
# ---------------------------------------------------------------------------------------------


@dataclass
class CrowdMapContext:
    waypoints: np.ndarray  # (K, 2)
    direction: np.ndarray  # (K, H, W) uint8 heading of -grad(distance), 256 levels
    clearance: np.ndarray  # (H, W) float32
    clear_grad: np.ndarray  # (H, W, 2) float32 unit gradient of clearance (points away from walls)
    spawn: np.ndarray  # (N, 2) centres of person-navigable cells
    passages: np.ndarray  # (N', 2) navigable cells with little clearance (doors, corridors)
    floor_area: float  # m^2 of floor not covered by obstacles
    resolution: float
    exits: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (D, 2) doors people leave by
    exit_direction: np.ndarray = field(default_factory=lambda: np.zeros((0, 1, 1), np.uint8))  # (D, H, W)


def crowd_context(m: Map, person_radius: float = 0.25, n_waypoints: int = 8) -> CrowdMapContext:
    """Waypoints (farthest-point sampled) and their direction fields; cached per map."""
    cache: dict = m.__dict__.setdefault("_crowd_ctx", {})
    key = (round(person_radius, 3), n_waypoints)
    if key in cache:
        return cache[key]
    res = m.resolution
    clear = m.clearance
    nav = largest_component(clear >= person_radius)
    rows, cols = np.nonzero(nav)
    spawn = np.stack([(cols + 0.5) * res, (rows + 0.5) * res], 1)
    rng = np.random.default_rng([m.seed & 0xFFFFFFFF, 31337])
    # Farthest-point sampling spreads waypoints over rooms instead of clumping them.
    wp = [spawn[rng.integers(len(spawn))]]
    dmin = np.full(len(spawn), np.inf)
    for _ in range(n_waypoints - 1):
        dmin = np.minimum(dmin, np.hypot(*(spawn - wp[-1]).T))
        wp.append(spawn[int(dmin.argmax())])
    waypoints = np.asarray(wp)
    direction = np.empty((n_waypoints,) + nav.shape, np.uint8)
    # People walk along fast paths on a speed map that slows down near walls (full speed from
    # 0.5 m of clearance): routes keep to the middle of corridors and doors instead of hugging
    # corners, where the wall repulsion would stall them.
    speed = np.clip((clear - person_radius) / 0.5, 0.05, 1.0)
    for k, p in enumerate(waypoints):
        direction[k] = _direction_field(nav, speed, p, res)
    # Exits (the doors of a map with site facts): people who leave walk to one of them. They
    # are not among the waypoints that walkers pick at random.
    exits = np.zeros((0, 2)) if m.site is None else np.asarray(m.site.doors, float).reshape(-1, 2)
    exit_direction = np.empty((len(exits),) + nav.shape, np.uint8)
    for k, p in enumerate(exits):
        exit_direction[k] = _direction_field(nav, speed, p, res)
    gy, gx = np.gradient(clear.astype(np.float64))
    n = np.hypot(gx, gy) + 1e-9
    clear_grad = np.stack([gx / n, gy / n], -1).astype(np.float32)
    cval = clear[rows, cols]
    passages = spawn[(cval < person_radius + 0.6)]
    ctx = CrowdMapContext(
        waypoints,
        direction,
        clear,
        clear_grad,
        spawn,
        passages if len(passages) else spawn,
        float((clear >= 0).sum()) * res * res,
        res,
        exits,
        exit_direction,
    )
    cache[key] = ctx
    return ctx


def _direction_field(nav: np.ndarray, speed: np.ndarray, p: np.ndarray, res: float) -> np.ndarray:
    """(H, W) uint8 heading (256 levels) of the fastest descent towards point `p` over `nav`."""
    xs = (np.arange(nav.shape[1]) + 0.5) * res
    ys = (np.arange(nav.shape[0]) + 0.5) * res
    phi = np.hypot(xs[None, :] - p[0], ys[:, None] - p[1]) - res
    tt = skfmm.travel_time(np.ma.MaskedArray(phi, ~nav), np.where(nav, speed, 1.0), dx=res)
    valid = ~np.ma.getmaskarray(tt)
    d = np.where(valid, np.ma.getdata(tt), 0.0)
    if (~valid).any() and valid.any():
        edt, (ri, ci) = ndimage.distance_transform_edt(~valid, return_indices=True)
        d = d[ri, ci] + 2.0 * edt * res  # rises outside the walkable area: leads back in
    gy, gx = np.gradient(d)
    # Smooth the descent direction (sigma 1.5 cells): the raw gradient of a first-arrival
    # field jumps by tens of degrees between neighbouring cells near walls and cut loci, and
    # people would zig-zag across such a seam instead of walking.
    gx = ndimage.gaussian_filter(gx, 1.5)
    gy = ndimage.gaussian_filter(gy, 1.5)
    ang = np.arctan2(-gy, -gx)
    return np.round((ang % (2 * np.pi)) / (2 * np.pi) * 256).astype(np.int64) % 256


# ---------------------------------------------------------------------------------------------
# Behaviours: named samplers of per-person parameters
# ---------------------------------------------------------------------------------------------


@dataclass
class PeopleInit:
    """Initial state and parameters of the n people of one world."""

    pos: np.ndarray  # (n, 2)
    radius: np.ndarray
    v_pref: np.ndarray
    a_max: np.ndarray
    mode: np.ndarray  # WALK / IDLE / FOLLOW / REPLAY
    waypoint: np.ndarray  # (n,) int
    idle_timer: np.ndarray  # s left standing (IDLE)
    idle_prob: np.ndarray  # probability to start idling on reaching a waypoint
    idle_range: tuple[float, float] = (5.0, 40.0)
    leader: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # -1 = none
    offset: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # in the leader's frame
    erratic_rate: np.ndarray = field(default_factory=lambda: np.zeros(0))  # heading changes per s
    replay: Trajectories | None = None
    replay_t0: float = 0.0

    def __post_init__(self) -> None:
        n = len(self.pos)
        if len(self.leader) != n:
            self.leader = np.full(n, -1, np.int64)
        if len(self.offset) != n:
            self.offset = np.zeros((n, 2))
        if len(self.erratic_rate) != n:
            self.erratic_rate = np.zeros(n)


Behaviour = Callable[[np.random.Generator, CrowdMapContext, int, dict[str, Any]], PeopleInit]
BEHAVIOURS: dict[str, Behaviour] = {}


def register_behaviour(name: str) -> Callable[[Behaviour], Behaviour]:
    """Decorator: make a crowd model available by name (episodes store the name)."""

    def deco(fn: Behaviour) -> Behaviour:
        BEHAVIOURS[name] = fn
        return fn

    return deco


def _normal(rng: np.random.Generator, n: int, mean: float, std: float, lo: float, hi: float) -> np.ndarray:
    return np.clip(rng.normal(mean, std, n), lo, hi)


def spawn_positions(
    rng: np.random.Generator,
    cells: np.ndarray,
    n: int,
    radius: np.ndarray,
    avoid: np.ndarray | None = None,
    avoid_dist: float = 1.0,
) -> np.ndarray:
    """Non-overlapping positions among candidate cells, away from `avoid` points (robot start)."""
    cand = cells[rng.integers(len(cells), size=max(8 * n, 16))] + rng.uniform(-0.03, 0.03, (max(8 * n, 16), 2))
    if avoid is not None and len(avoid):
        far = np.hypot(cand[:, None, 0] - avoid[None, :, 0], cand[:, None, 1] - avoid[None, :, 1]).min(1) > avoid_dist
        cand = cand[far]
    placed = np.empty((n, 2))  # accepted positions, filled in order
    k = 0
    spacing = 2 * radius.max() + 0.05 if n else 0.0
    for p in cand:
        if k == n:
            break
        if not k or np.hypot(*(placed[:k] - p).T).min() > spacing:
            placed[k] = p
            k += 1
    out = [placed[j] for j in range(k)]
    while len(out) < n:  # very dense: accept overlaps rather than fewer people than asked
        out.append(cells[rng.integers(len(cells))])
    return np.asarray(out).reshape(-1, 2)


def _base(rng: np.random.Generator, ctx: CrowdMapContext, n: int, p: dict[str, Any]) -> PeopleInit:
    lo, hi = p.get("radius", (0.2, 0.3))
    radius = rng.uniform(lo, hi, n)
    pos = spawn_positions(rng, ctx.spawn, n, radius, p.get("avoid"))
    return PeopleInit(
        pos=pos,
        radius=radius,
        # Typical free walking: 1.2-1.3 m/s, sd ~0.2 (e.g. Weidmann 1993); acceleration ~1 m/s^2.
        v_pref=_normal(rng, n, p.get("speed_mean", 1.2), p.get("speed_std", 0.2), 0.4, 1.9),
        a_max=_normal(rng, n, p.get("accel_mean", 1.0), p.get("accel_std", 0.3), 0.3, 3.0),
        mode=np.full(n, WALK, np.int64),
        waypoint=rng.integers(len(ctx.waypoints), size=n),
        idle_timer=np.zeros(n),
        idle_prob=np.zeros(n),
    )


@register_behaviour("random_waypoints")
def random_waypoints(rng: np.random.Generator, ctx: CrowdMapContext, n: int, p: dict[str, Any]) -> PeopleInit:
    """Training crowd: everyone walks between random waypoints."""
    return _base(rng, ctx, n, p)


def _make_idlers(rng: np.random.Generator, ctx: CrowdMapContext, init: PeopleInit, idx: np.ndarray, p: dict) -> None:
    lo, hi = p.get("idle_range", (5.0, 60.0))
    init.idle_range = (lo, hi)
    if len(idx):
        # Idlers stand in passages (doorways, corridors) where they are in the way.
        init.pos[idx] = spawn_positions(rng, ctx.passages, len(idx), init.radius[idx], p.get("avoid"))
    init.mode[idx] = IDLE
    init.idle_timer[idx] = rng.uniform(lo, hi, len(idx))
    init.idle_prob[idx] = p.get("idle_again", 0.5)


def _make_groups(rng: np.random.Generator, init: PeopleInit, idx: np.ndarray, p: dict) -> None:
    i = 0
    lo, hi = p.get("group_size", (2, 5))
    while i < len(idx) - 1:
        size = min(int(rng.integers(lo, hi + 1)), len(idx) - i)
        members = idx[i : i + size]
        lead = members[0]
        for k, m in enumerate(members[1:], start=1):
            # Side by side / slightly behind the leader, in the leader's heading frame.
            lateral = (k + 1) // 2 * (0.7 if k % 2 else -0.7)
            init.offset[m] = (-0.3 * ((k + 1) // 2), lateral)
            init.leader[m] = lead
            init.mode[m] = FOLLOW
            init.pos[m] = init.pos[lead] + np.array([-0.3, lateral]) * 0.5
            init.v_pref[m] = init.v_pref[lead]
        init.waypoint[members] = init.waypoint[lead]
        i += size


def _wild_params(rng: np.random.Generator, init: PeopleInit, idx: np.ndarray, p: dict) -> None:
    n = len(idx)
    fast = rng.random(n) < p.get("fast_fraction", 0.5)
    init.v_pref[idx] = np.where(fast, _normal(rng, n, 2.0, 0.35, 1.4, 3.0), _normal(rng, n, 0.35, 0.12, 0.1, 0.7))
    init.a_max[idx] = _normal(rng, n, 1.5, 1.0, 0.2, 5.0)
    init.erratic_rate[idx] = p.get("erratic_rate", 0.25)


@register_behaviour("idling")
def idling(rng: np.random.Generator, ctx: CrowdMapContext, n: int, p: dict[str, Any]) -> PeopleInit:
    """A fraction of people stand still in passages for varied durations, then walk on."""
    init = _base(rng, ctx, n, p)
    k = int(round(p.get("idle_fraction", 0.4) * n))
    _make_idlers(rng, ctx, init, rng.permutation(n)[:k], p)
    return init


@register_behaviour("grouping")
def grouping(rng: np.random.Generator, ctx: CrowdMapContext, n: int, p: dict[str, Any]) -> PeopleInit:
    """Clusters of 2-5 people that share a waypoint and walk in formation."""
    init = _base(rng, ctx, n, p)
    k = int(round(p.get("group_fraction", 0.7) * n))
    _make_groups(rng, init, rng.permutation(n)[:k], p)
    return init


@register_behaviour("wild")
def wild(rng: np.random.Generator, ctx: CrowdMapContext, n: int, p: dict[str, Any]) -> PeopleInit:
    """Very slow and very fast walkers, higher acceleration variance, erratic heading changes."""
    init = _base(rng, ctx, n, p)
    _wild_params(rng, init, np.arange(n), p)
    return init


@register_behaviour("ood_mix")
def ood_mix(rng: np.random.Generator, ctx: CrowdMapContext, n: int, p: dict[str, Any]) -> PeopleInit:
    """The paper's OOD crowd: wild speed/acceleration samples plus groups and idlers."""
    init = _base(rng, ctx, n, p)
    _wild_params(rng, init, np.arange(n), p)
    perm = rng.permutation(n)
    n_group = int(round(p.get("group_fraction", 0.4) * n))
    n_idle = int(round(p.get("idle_fraction", 0.25) * n))
    _make_groups(rng, init, perm[:n_group], p)
    _make_idlers(rng, ctx, init, perm[n_group : n_group + n_idle], p)
    return init


@register_behaviour("replay")
def replay(rng: np.random.Generator, ctx: CrowdMapContext, n: int, p: dict[str, Any]) -> PeopleInit:
    """Recorded trajectories (p['trajectories']: Trajectories) starting at p['t0'] seconds."""
    traj: Trajectories = p["trajectories"]
    m = traj.positions.shape[1]
    init = PeopleInit(
        pos=np.zeros((m, 2)),
        radius=np.full(m, 0.25),
        v_pref=np.ones(m),
        a_max=np.ones(m),
        mode=np.full(m, REPLAY, np.int64),
        waypoint=np.zeros(m, np.int64),
        idle_timer=np.zeros(m),
        idle_prob=np.zeros(m),
        replay=traj,
        replay_t0=float(p.get("t0", 0.0)),
    )
    init.pos, _ = traj.at(init.replay_t0)
    return init


# ---------------------------------------------------------------------------------------------
# Batched state and step
# ---------------------------------------------------------------------------------------------


class CrowdBatch:
    """People of W worlds in padded (W, P) arrays; capacity grows with the largest crowd seen."""

    # Per-person state, (W, P) unless noted: `_alloc` sets and grows these (the names in _FLOAT
    # and _INT through setattr), so they are declared here for the type checker.
    pos: npt.NDArray[np.float64]  # (W, P, 2)
    vel: npt.NDArray[np.float64]  # (W, P, 2)
    offset: npt.NDArray[np.float64]  # (W, P, 2) formation slot in the leader's frame
    active: npt.NDArray[np.bool_]
    radius: npt.NDArray[np.float64]
    v_pref: npt.NDArray[np.float64]
    v_max: npt.NDArray[np.float64]
    a_max: npt.NDArray[np.float64]
    idle_timer: npt.NDArray[np.float64]
    idle_prob: npt.NDArray[np.float64]
    erratic_rate: npt.NDArray[np.float64]
    err_timer: npt.NDArray[np.float64]
    err_angle: npt.NDArray[np.float64]
    stuck: npt.NDArray[np.float64]
    mode: npt.NDArray[np.int64]
    waypoint: npt.NDArray[np.int64]
    leader: npt.NDArray[np.int64]

    _FLOAT = (
        "radius",
        "v_pref",
        "v_max",
        "a_max",
        "idle_timer",
        "idle_prob",
        "erratic_rate",
        "err_timer",
        "err_angle",
        "stuck",
    )
    _INT = ("mode", "waypoint", "leader")

    def __init__(self, num_worlds: int) -> None:
        self.W = num_worlds
        self.P = 0
        self.H = self.Wd = 1
        self.K = 1
        self.res = 0.1
        self._alloc(1)
        self._alloc_grids(1, 1, 1)
        self.waypoints = np.zeros((num_worlds, 1, 2))
        self.idle_range = np.tile([5.0, 40.0], (num_worlds, 1))
        self.replays: dict[int, tuple[Trajectories, float]] = {}
        self.time = np.zeros(num_worlds)
        self.rngs = [np.random.default_rng(i) for i in range(num_worlds)]
        self._nbr: np.ndarray | None = None
        self.use_numba = kernels.HAVE_NUMBA
        self._nbr_w = np.zeros((num_worlds, 0, 0))
        self._nbr_age = 0

    def nearest(self, points: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Distances (W, P) from each world's point (W, 2) to its people (inf for absent ones), and
        the indices (W, k) of the k nearest, unordered (k <= P)."""
        dist = np.where(self.active, np.hypot(*(self.pos - points[:, None]).transpose(2, 0, 1)), np.inf)
        if k < self.P:
            return dist, np.argpartition(dist, k - 1, axis=1)[:, :k]
        return dist, np.broadcast_to(np.arange(self.P), (self.W, self.P)).copy()

    def fork(self) -> CrowdBatch:
        """An independent copy to look ahead with: advancing it leaves this crowd untouched.

        The crowd ignores the robot, so a fork advanced n decisions shows exactly where people
        will be (privileged: scripted planners only). The static per-map grids are shared, not
        copied (advance only reads them), which keeps a fork at a fraction of a deep copy.
        """
        shared = (self.direction, self.clearance, self.clear_grad)
        return copy.deepcopy(self, memo={id(a): a for a in shared})

    # -- storage ---------------------------------------------------------------------------
    def _alloc(self, P: int) -> None:
        W, old = self.W, self.P

        def grow(a: np.ndarray | None, fill: float, shape: tuple, dtype: Any) -> np.ndarray:
            out = np.full(shape, fill, dtype)
            if a is not None and old:
                out[:, :old] = a
            return out

        g = getattr
        self.pos = grow(g(self, "pos", None), 0.0, (W, P, 2), np.float64)
        if old == 0:
            self.pos[:] = PARK
        else:
            self.pos[:, old:] = PARK
        self.vel = grow(g(self, "vel", None), 0.0, (W, P, 2), np.float64)
        self.offset = grow(g(self, "offset", None), 0.0, (W, P, 2), np.float64)
        self.active = grow(g(self, "active", None), False, (W, P), bool)
        for name in self._FLOAT:
            setattr(self, name, grow(g(self, name, None), 0.0, (W, P), np.float64))
        for name in self._INT:
            setattr(self, name, grow(g(self, name, None), -1 if name == "leader" else 0, (W, P), np.int64))
        self.P = P

    def _alloc_grids(self, K: int, H: int, Wd: int) -> None:
        W = self.W
        self.direction = np.zeros((W, K, H, Wd), np.uint8)
        self.clearance = np.full((W, H, Wd), 10.0, np.float32)
        self.clear_grad = np.zeros((W, H, Wd, 2), np.float32)
        self.K, self.H, self.Wd = K, H, Wd

    def ensure(self, P: int, K: int, H: int, Wd: int) -> None:
        if P > self.P:
            self._alloc(P)
            self._nbr = None
        if K > self.K or H > self.H or Wd > self.Wd:
            keep = (self.direction, self.clearance, self.clear_grad, self.K, self.H, self.Wd)
            self._alloc_grids(max(K, self.K), max(H, self.H), max(Wd, self.Wd))
            d, c, g, k0, h0, w0 = keep
            self.direction[:, :k0, :h0, :w0] = d
            self.clearance[:, :h0, :w0] = c
            self.clear_grad[:, :h0, :w0] = g
            wp = np.zeros((self.W, self.K, 2))
            wp[:, : self.waypoints.shape[1]] = self.waypoints
            self.waypoints = wp

    # -- per-world reset -------------------------------------------------------------------
    def reset_world(self, i: int, ctx: CrowdMapContext, init: PeopleInit, rng: np.random.Generator) -> None:
        n = len(init.pos)
        K, (H, Wd) = ctx.direction.shape[0], ctx.clearance.shape
        E = len(ctx.exits)  # exits follow the waypoints (indices K..K+E-1); walkers never pick them
        self.ensure(n, K + E, H, Wd)
        self.res = ctx.resolution
        self.direction[i] = 0
        self.direction[i, :K, :H, :Wd] = ctx.direction
        if E:
            self.direction[i, K : K + E, :H, :Wd] = ctx.exit_direction
        self.clearance[i] = 10.0
        self.clearance[i, :H, :Wd] = ctx.clearance
        self.clear_grad[i] = 0
        self.clear_grad[i, :H, :Wd] = ctx.clear_grad
        self.waypoints[i] = 0
        self.waypoints[i, :K] = ctx.waypoints
        self.waypoints[i, K:] = ctx.waypoints[0]
        if E:
            self.waypoints[i, K : K + E] = ctx.exits
        self.n_waypoints_i = getattr(self, "n_waypoints_i", np.ones(self.W, np.int64))
        if len(self.n_waypoints_i) != self.W:
            self.n_waypoints_i = np.ones(self.W, np.int64)
        self.n_waypoints_i[i] = K
        self.active[i] = False
        self.pos[i] = PARK
        self.vel[i] = 0.0
        self.offset[i] = 0.0
        for name in self._FLOAT:
            getattr(self, name)[i] = 0.0
        self.mode[i] = WALK
        self.waypoint[i] = 0
        self.leader[i] = -1
        self.active[i, :n] = True
        self.pos[i, :n] = init.pos
        self.radius[i, :n] = init.radius
        self.v_pref[i, :n] = init.v_pref
        self.v_max[i, :n] = 1.3 * init.v_pref + 0.1
        self.a_max[i, :n] = init.a_max
        self.mode[i, :n] = init.mode
        self.waypoint[i, :n] = init.waypoint
        self.idle_timer[i, :n] = init.idle_timer
        self.idle_prob[i, :n] = init.idle_prob
        self.leader[i, :n] = init.leader
        self.offset[i, :n] = init.offset
        self.erratic_rate[i, :n] = init.erratic_rate
        self.idle_range[i] = init.idle_range
        self.time[i] = 0.0
        self.rngs[i] = rng
        self.replays.pop(i, None)
        self._nbr = None
        if init.replay is not None:
            self.replays[i] = (init.replay, init.replay_t0)
            self._apply_replay(i, 0.0)

    def spawn(
        self,
        i: int,
        j: int,
        pos: np.ndarray,
        vel: np.ndarray,
        radius: float,
        v_pref: float,
        a_max: float,
        waypoint: int,
    ) -> None:
        """Bring inactive slot j of world i in as a walker (a person stepping out of a door)."""
        for name in self._FLOAT:
            getattr(self, name)[i, j] = 0.0
        self.active[i, j] = True
        self.pos[i, j] = pos
        self.vel[i, j] = vel
        self.offset[i, j] = 0.0
        self.radius[i, j] = radius
        self.v_pref[i, j] = v_pref
        self.v_max[i, j] = 1.3 * v_pref + 0.1
        self.a_max[i, j] = a_max
        self.mode[i, j] = WALK
        self.waypoint[i, j] = waypoint
        self.leader[i, j] = -1

    def remove(self, i: int, j: int) -> None:
        """Take person j of world i out (through a door): inactive, parked outside the map."""
        self.active[i, j] = False
        self.pos[i, j] = PARK
        self.vel[i, j] = 0.0
        self.mode[i, j] = WALK

    def _apply_replay(self, i: int, dt: float) -> None:
        traj, t0 = self.replays[i]
        n = traj.positions.shape[1]
        p, present = traj.at(t0 + self.time[i])
        old = self.pos[i, :n].copy()
        self.pos[i, :n] = np.where(present[:, None], p, PARK)
        self.vel[i, :n] = (
            np.where(present[:, None] & self.active[i, :n, None], (self.pos[i, :n] - old) / dt, 0) if dt else 0
        )
        self.active[i, :n] = present

    # -- dynamics --------------------------------------------------------------------------
    def _refresh_neighbours(self) -> None:
        """Nearest NEIGHBOURS active people of each person, with pair weights (0 = none)."""
        P = self.P
        n = min(NEIGHBOURS, max(P - 1, 1))
        if self.use_numba:
            nbr = np.empty((self.W, P, n), np.int64)
            ok = np.empty((self.W, P, n), np.bool_)
            kernels.neighbours_kernel(self.pos, self.active, n, nbr, ok)
        else:
            d = (self.pos[:, :, None, 0] - self.pos[:, None, :, 0]) ** 2 + (
                self.pos[:, :, None, 1] - self.pos[:, None, :, 1]
            ) ** 2
            valid = self.active[:, :, None] & self.active[:, None, :]
            valid &= ~np.eye(P, dtype=bool)[None]
            d = np.where(valid, d, np.inf)
            nbr = np.argsort(d, axis=2, kind="stable")[..., :n]
            ok = np.isfinite(np.take_along_axis(d, nbr, 2))
            nbr = np.where(ok, nbr, np.arange(P)[None, :, None])
        wi3 = np.arange(self.W)[:, None, None]
        lead_i = self.leader[:, :, None]
        lead_j = self.leader[wi3, nbr]
        me = np.arange(P)[None, :, None]
        same = ((lead_i >= 0) & ((lead_i == lead_j) | (lead_i == nbr))) | ((lead_j >= 0) & (lead_j == me))
        self._nbr = nbr
        self._nbr_w = np.where(ok, np.where(same, 0.3, 1.0), 0.0)  # group mates keep closer
        self._nbr_age = 0

    def _lookup(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest-cell flat indices into the (W, H, Wd) grids and the world index grid."""
        r = np.clip((pos[..., 1] / self.res).astype(np.int64), 0, self.H - 1)
        c = np.clip((pos[..., 0] / self.res).astype(np.int64), 0, self.Wd - 1)
        wi = np.arange(self.W)[:, None]
        return (wi * self.H + r) * self.Wd + c, wi

    def _desired_numpy(self) -> np.ndarray:
        """numpy twin of kernels.desired_kernel: (W, P, 2) desired velocities."""
        act, pos, vel, mode = self.active, self.pos, self.vel, self.mode
        cell, wi = self._lookup(pos)
        # Desired heading from the waypoint's geodesic direction field.
        flat = (wi * self.K + self.waypoint) * (self.H * self.Wd) + (cell - wi * self.H * self.Wd)
        ang = self.direction.reshape(-1)[flat].astype(np.float64) * (2 * np.pi / 256) + self.err_angle
        vdes = np.stack([np.cos(ang), np.sin(ang)], -1) * self.v_pref[..., None]
        # Followers: leader's velocity plus a spring to the formation slot in the leader's frame.
        follow = (mode == FOLLOW) & (self.leader >= 0)
        if follow.any():
            lead = np.where(self.leader >= 0, self.leader, 0)
            lp = np.take_along_axis(pos, lead[..., None], 1)
            lv = np.take_along_axis(vel, lead[..., None], 1)
            lh = np.take_along_axis(vdes, lead[..., None], 1)
            lh = np.where((np.take_along_axis(mode, lead, 1) == IDLE)[..., None], 0.0, lh)
            hd = lh / (np.linalg.norm(lh, axis=-1, keepdims=True) + 1e-9)
            slot = lp + hd * self.offset[..., :1] + np.stack([-hd[..., 1], hd[..., 0]], -1) * self.offset[..., 1:]
            fv = lv + 1.5 * (slot - pos)
            fs = np.linalg.norm(fv, axis=-1, keepdims=True)
            fv = fv * np.minimum(1.0, 1.6 * (self.v_pref[..., None] + 0.2) / (fs + 1e-9))
            vdes = np.where(follow[..., None], fv, vdes)
        vdes[(mode == IDLE) | (mode == REPLAY) | ~act] = 0.0
        return vdes

    def advance(self, n: int, dt: float) -> np.ndarray:
        """n crowd steps of dt; returns positions at the n + 1 step boundaries, (n+1, W, P, 2).

        Mode changes (waypoint arrivals, idling, erratic events) are applied once per call, i.e.
        once per decision: fine at 0.33 s granularity and it keeps the inner loop compiled.
        """
        out = np.empty((n + 1,) + self.pos.shape)
        out[0] = self.pos
        if self.P == 0:
            return out
        act = self.active
        still = (self.mode == IDLE) | (self.mode == REPLAY) | ~act
        vdes = np.zeros_like(self.vel)
        if self.use_numba and not self.replays:
            # Neighbour lists are refreshed at most once per call (n <= NEIGHBOUR_REFRESH steps).
            if self._nbr_age + n > NEIGHBOUR_REFRESH or self._nbr is None:
                self._refresh_neighbours()
            self._nbr_age += n
            kernels.advance_kernel(
                n,
                self.pos,
                self.vel,
                vdes,
                self.v_pref,
                self.radius,
                self.a_max,
                self.v_max,
                act,
                still,
                self.mode,
                self.waypoint,
                self.leader,
                self.offset,
                self.err_angle,
                self.direction,
                self._nbr,
                self._nbr_w,
                self.clearance,
                self.clear_grad,
                self.res,
                dt,
                _CONSTS,
                out,
            )
            self.time += n * dt
            self._switch_modes(n * dt)
            return out
        for j in range(n):
            if self._nbr_age >= NEIGHBOUR_REFRESH or self._nbr is None:
                self._refresh_neighbours()
            self._nbr_age += 1
            if self.use_numba:
                kernels.desired_kernel(
                    self.pos,
                    self.vel,
                    self.v_pref,
                    act,
                    self.mode,
                    self.waypoint,
                    self.leader,
                    self.offset,
                    self.err_angle,
                    self.direction,
                    self.res,
                    vdes,
                )
                kernels.crowd_kernel(
                    self.pos,
                    self.vel,
                    vdes,
                    self.radius,
                    self.a_max,
                    self.v_max,
                    act,
                    still,
                    self._nbr,
                    self._nbr_w,
                    self.clearance,
                    self.clear_grad,
                    self.res,
                    dt,
                    TAU,
                    A_PEOPLE,
                    B_PEOPLE,
                    LAMBDA,
                    A_WALL,
                    B_WALL,
                    ACC_CAP,
                    PAIR_CUTOFF,
                    KEEP_RIGHT,
                )
            else:
                self._integrate_numpy(self._desired_numpy(), still, dt)
            self.time += dt
            for i in self.replays:
                self._apply_replay(i, dt)
            out[j + 1] = self.pos
        self._switch_modes(n * dt)
        return out

    def step(self, dt: float) -> None:
        """One crowd step (mode changes included)."""
        self.advance(1, dt)

    def _integrate_numpy(self, vdes: np.ndarray, still: np.ndarray, dt: float) -> None:
        """numpy twin of kernels.crowd_kernel (used without numba; tests check they agree)."""
        act, pos, vel = self.active, self.pos, self.vel
        cell, _ = self._lookup(pos)
        drive = (vdes - vel) / TAU
        dn = np.linalg.norm(drive, axis=-1, keepdims=True)
        drive *= np.minimum(1.0, self.a_max[..., None] / (dn + 1e-9))
        # Pairwise repulsion (anisotropic: stronger ahead) over each person's NEIGHBOURS nearest
        # people, a list refreshed every few steps: the force is negligible beyond ~2 m, and the
        # full (P x P) interaction would dominate the step at P ~ 60.
        nbr, nw = self._nbr, self._nbr_w
        wi3 = np.arange(self.W)[:, None, None]
        q = pos[wi3, nbr]  # (W, P, N, 2)
        dx = pos[:, :, None, 0] - q[..., 0]
        dy = pos[:, :, None, 1] - q[..., 1]
        d = np.sqrt(dx * dx + dy * dy) + 1e-9
        rsum = self.radius[:, :, None] + self.radius[wi3, nbr]
        mag = nw * A_PEOPLE * np.exp(np.minimum((rsum - d) / B_PEOPLE, 10.0)) / d
        mag = np.where(dx * dx + dy * dy > PAIR_CUTOFF**2, 0.0, mag)
        head = np.where(((vdes**2).sum(-1) < 1e-12)[..., None], vel, vdes)  # desired, else actual
        sp = np.sqrt((head**2).sum(-1)) + 1e-9
        cos_phi = -(dx * (head[..., 0] / sp)[..., None] + dy * (head[..., 1] / sp)[..., None]) / d
        front = 0.5 * (1 + cos_phi)
        mag *= LAMBDA + (1 - LAMBDA) * front
        side = KEEP_RIGHT * mag * d * front  # sidestep to the right of one's heading
        ex, ey = (head[..., 0] / sp)[..., None], (head[..., 1] / sp)[..., None]
        f_pair = np.stack([(mag * dx + side * ey).sum(2), (mag * dy - side * ex).sum(2)], -1)
        # Walls: exponential repulsion along the clearance gradient.
        c = self.clearance.reshape(-1)[cell]
        g = self.clear_grad.reshape(-1, 2)[cell]
        f_wall = (A_WALL * np.exp(np.minimum((self.radius - c) / B_WALL, 10.0)))[..., None] * g
        acc = drive + f_pair + f_wall
        acc[~act] = 0.0
        an = np.linalg.norm(acc, axis=-1, keepdims=True)
        acc *= np.minimum(1.0, ACC_CAP / (an + 1e-9))
        vel += dt * acc
        sn = np.linalg.norm(vel, axis=-1, keepdims=True)
        vel *= np.minimum(1.0, self.v_max[..., None] / (sn + 1e-9))
        vel[still] = 0.0
        pos += dt * vel
        # Hard constraint: never inside a wall (project out along the clearance gradient).
        cell, _ = self._lookup(pos)
        pen = self.radius - self.clearance.reshape(-1)[cell]
        push = (pen > 0) & act
        if push.any():
            pos[push] += pen[push, None] * self.clear_grad.reshape(-1, 2)[cell[push]]

    def _switch_modes(self, dt: float) -> None:
        act = self.active
        wp = np.take_along_axis(self.waypoints, self.waypoint[..., None], 1)
        walking = act & (self.mode == WALK)
        arrived = walking & (np.hypot(*(self.pos - wp).transpose(2, 0, 1)) < ARRIVE)
        # Jams (counter-flows in a doorway, a dead end of the crowd): give up, choose another goal.
        slow = walking & (np.hypot(self.vel[..., 0], self.vel[..., 1]) < STUCK_SPEED)
        self.stuck = np.where(slow, self.stuck + dt, 0.0)
        gave_up = self.stuck > STUCK_TIME
        self.stuck[gave_up] = 0.0
        arrived |= gave_up
        idle = act & (self.mode == IDLE)
        self.idle_timer[idle] -= dt
        done_idle = idle & (self.idle_timer <= 0)
        self.mode[done_idle] = WALK
        erratic = act & (self.erratic_rate > 0)
        self.err_timer[erratic] -= dt
        self.err_angle[self.err_timer <= 0] = 0.0
        if not (arrived.any() or done_idle.any() or erratic.any()):
            return
        for i in np.nonzero(arrived.any(1) | done_idle.any(1) | erratic.any(1))[0]:
            rng = self.rngs[i]
            K = int(self.n_waypoints_i[i])
            js = np.nonzero(arrived[i] | done_idle[i])[0]
            if len(js):
                self.waypoint[i, js] = (self.waypoint[i, js] + rng.integers(1, K, len(js))) % K
                # Arrivals may start idling (idlers come back to passages in between walks).
                rest = js[arrived[i, js] & (rng.random(len(js)) < self.idle_prob[i, js])]
                self.mode[i, rest] = IDLE
                lo, hi = self.idle_range[i]
                self.idle_timer[i, rest] = rng.uniform(lo, hi, len(rest))
                # Group members adopt their leader's waypoint (they steer by the leader anyway).
                members = np.nonzero(self.leader[i] >= 0)[0]
                self.waypoint[i, members] = self.waypoint[i, self.leader[i, members]]
            e = np.nonzero(erratic[i])[0]
            if len(e):
                # Erratic changes: a random heading offset and a fresh speed for a short while.
                fire = e[rng.random(len(e)) < self.erratic_rate[i, e] * dt]
                if len(fire):
                    self.err_angle[i, fire] = rng.uniform(-1.2, 1.2, len(fire))
                    self.err_timer[i, fire] = rng.uniform(0.5, 2.0, len(fire))
                    self.v_pref[i, fire] = np.clip(self.v_pref[i, fire] * rng.lognormal(0, 0.3, len(fire)), 0.1, 3.0)
                    self.v_max[i, fire] = 1.3 * self.v_pref[i, fire] + 0.1
