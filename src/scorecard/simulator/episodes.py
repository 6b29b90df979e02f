"""Episodes (map, start, goal, crowd) and fixed evaluation sets saved as JSON, like Habitat datasets.

An Episode fully determines what an agent faces: the map (family, seed, size range), the start
pose and goal, and the crowd (behaviour, density, parameters, seed). Every agent evaluated on a
set therefore sees the same episodes. Sets:

- ``id``: random waypoints, density ~ U[0, 0.2] per episode (the end of the training curriculum);
- ``ood``: density 0.2, the ``ood_mix`` crowd (grouping + idling + wild speeds/accelerations);
- ``nocrowd``: the same kind of maps and start/goal pairs, no people;
- ``site-id`` / ``site-ood``: deployments on maps with site facts (blind doors, glass; see
  site.py): per map, `SITE_ROBOTS` robots play `SITE_ROUNDS` rounds, with the ``id`` crowd, or
  the ``ood`` crowd with busier doors.

Evaluation maps are drawn from seeds >= 1_000_000, disjoint from the training pool [0, pool).
"""

from __future__ import annotations

import json
from collections import OrderedDict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, Field, SerializerFunctionWrapHandler, model_serializer

from .config import SimConfig, SiteConfig
from .geodesic import GeodesicField, distance_field
from .maps import Map, cached_map, mixed_family, open_map
from .site import cached_site_map
from .trajectories import EXAMPLE_FILE, load_trajectories

EVAL_SEED_BASE = 1_000_000
# Fresh training maps (`SimConfig.map_repeat`) come from seeds far above the pool and the sets.
FRESH_MAP_SEED_BASE = 1_000_000_000
FRESH_MAP_SEED_RANGE = 1_000_000_000
SET_NAMES = ("id", "ood", "nocrowd", "site-id", "site-ood")
SITE_SETS = ("site-id", "site-ood")
SITE_SEED_BASE = 2_000_000  # the site sets' maps, apart from the other sets'
SITE_ROBOTS, SITE_ROUNDS = 4, 6  # a site set's deployment: robots per map, rounds each
# The site sets' site facts: the defaults, and for site-ood more doors active and busier.
SITE_SET_FACTS = {"site-id": SiteConfig(enabled=True), "site-ood": SiteConfig(enabled=True, n_active=2, door_rate=6.0)}


class Episode(BaseModel):
    episode_id: str
    scenario: str = "train"
    map_family: str
    map_seed: int
    map_size: tuple[float, float]
    start: tuple[float, float, float]  # x, y, heading (map frame)
    goal: tuple[float, float]
    geodesic_distance: float
    crowd_behaviour: str = "random_waypoints"
    crowd_density: float = 0.0
    crowd_seed: int = 0
    crowd_params: dict[str, Any] = Field(default_factory=dict)
    replay_file: str | None = None  # crowd replay: trajectories file (frame, id, x, y)
    replay_fps: float = 25.0
    # Site facts of the map (doors, glass: site.py); None: the plain map. Part of the episode,
    # so a set played under any config meets the same building.
    site: SiteConfig | None = None

    @model_serializer(mode="wrap")
    def _serialise(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        # An episode without site facts dumps exactly as before the field existed.
        data = handler(self)
        if isinstance(data, dict) and self.site is None:
            data.pop("site", None)
        return data


# ---------------------------------------------------------------------------------------------
# Maps and goal fields for an episode (cached: both are pure functions of their keys)
# ---------------------------------------------------------------------------------------------

_FIELDS: OrderedDict[tuple, GeodesicField] = OrderedDict()
_FIELD_CACHE = 256


def episode_map(ep: Episode, cfg: SimConfig) -> Map:
    if ep.replay_file is not None:
        return replay_map(ep.replay_file, ep.replay_fps, cfg.grid_resolution)
    return _map(ep.map_family, ep.map_seed, _size(ep.map_size), cfg, ep.site)


def _size(size: Sequence[float]) -> tuple[float, float]:
    """A (min, max) side range as the hashable pair that the map caches key on."""
    lo, hi = size
    return lo, hi


def _map(family: str, seed: int, size: tuple[float, float], cfg: SimConfig, site: SiteConfig | None) -> Map:
    """The generated map, with the site facts `site` decides where given."""
    if site is None:
        return cached_map(family, seed, size, cfg.grid_resolution, cfg.robot_radius)
    return cached_site_map(family, seed, size, cfg.grid_resolution, cfg.robot_radius, site.facts_key())


def training_site(cfg: SimConfig) -> SiteConfig | None:
    """The site facts training episodes carry: the config's, where enabled."""
    return cfg.site if cfg.site.enabled else None


_REPLAY_MAPS: dict[tuple, Map] = {}


def replay_map(path: str, fps: float, resolution: float) -> Map:
    key = (str(path), fps, resolution)
    if key not in _REPLAY_MAPS:
        traj = load_trajectories(path, fps)
        m = open_map(*traj.extent, resolution=resolution)
        m.__dict__["_trajectories"] = traj
        _REPLAY_MAPS[key] = m
    return _REPLAY_MAPS[key]


def _field_key(m: Map, goal: tuple[float, float], robot_radius: float) -> tuple:
    key = (m.family, m.seed, m.width, m.height, m.resolution, robot_radius, round(goal[0], 4), round(goal[1], 4))
    # A map with site facts has other walls (glass, door frames) than its plain twin.
    return key if m.site is None else key + m.site.key


def goal_field(m: Map, goal: tuple[float, float], robot_radius: float) -> GeodesicField:
    """Fast-marching field for a goal on the robot's navigable grid: a goal of the map's fixed
    goal cells (`goal_cells`) keeps its field with the map, any other is LRU-cached."""
    key = _field_key(m, goal, robot_radius)
    f = _pinned_fields(m).get(key)
    if f is not None:
        return f
    f = _FIELDS.get(key)
    if f is None:
        f = distance_field(m.navigable(robot_radius), np.asarray(goal, float), m.resolution)
        _cache_field(key, f)
    else:
        _FIELDS.move_to_end(key)
    return f


def _cache_field(key: tuple, f: GeodesicField) -> None:
    """Keep `f` in the LRU of goal fields, dropping the least recently used beyond its size."""
    _FIELDS[key] = f
    if len(_FIELDS) > _FIELD_CACHE:
        _FIELDS.popitem(last=False)


def install_goal_field(m: Map, goal: tuple[float, float], robot_radius: float, distance: np.ndarray) -> None:
    """Put a goal field computed elsewhere (the prefetch helper's, the same numbers
    `distance_field` gives) in the cache that `goal_field` reads."""
    key = _field_key(m, goal, robot_radius)
    if key in _pinned_fields(m) or key in _FIELDS:
        return
    nav = m.navigable(robot_radius)
    if distance.shape != nav.shape or distance.dtype != np.float32:
        raise ValueError(
            f"goal field of shape {distance.shape} / {distance.dtype} for a map grid of {nav.shape} / float32"
        )
    _cache_field(key, GeodesicField(distance, nav, m.resolution, np.asarray(goal, float)))


def _pinned_fields(m: Map) -> dict[tuple, GeodesicField]:
    """The goal fields kept with map `m` (its fixed goal cells'), by goal_field's key."""
    return m.__dict__.setdefault("_pinned_fields", {})


def _start_goal_cells(m: Map, cfg: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the cells a start or a goal may sit on (cached with the map)."""
    cache = m.__dict__.setdefault("_start_goal_cells", {})
    key = (cfg.robot_radius, cfg.start_goal_margin)
    if key not in cache:
        nav = m.navigable(cfg.robot_radius)
        roomy = nav & (m.clearance >= cfg.robot_radius + cfg.start_goal_margin)
        cache[key] = np.nonzero(roomy if roomy.any() else nav)  # never start or end touching a wall
    return cache[key]


def goal_cells(m: Map, cfg: SimConfig, count: int) -> np.ndarray:
    """`count` fixed goal cells of map `m` (indices into `_start_goal_cells`), drawn from the
    map's seed; their goal fields are computed on first use and kept with the map."""
    cache = m.__dict__.setdefault("_goal_cells", {})
    key = (cfg.robot_radius, cfg.start_goal_margin, count)
    if key not in cache:
        rows, _ = _start_goal_cells(m, cfg)
        rng = np.random.default_rng([m.seed & 0xFFFFFFFF, 2718, count])
        cache[key] = rng.choice(len(rows), size=min(count, len(rows)), replace=False)
    return cache[key]


def _pinned_goal_field(m: Map, goal: tuple[float, float], robot_radius: float) -> GeodesicField:
    key = _field_key(m, goal, robot_radius)
    pinned = _pinned_fields(m)
    if key not in pinned:
        pinned[key] = distance_field(m.navigable(robot_radius), np.asarray(goal, float), m.resolution)
    return pinned[key]


def warm_goal_fields(cfg: SimConfig, map_seeds: Iterable[int] | None = None) -> int:
    """Compute ahead the kept goal fields of the training maps (`cfg.goals_per_map` per map, for
    map seeds `map_seeds`, default the whole pool), e.g. before timing or in a worker that starts
    up; returns how many fields were computed. A no-op without `goals_per_map`."""
    if cfg.goals_per_map is None:
        return 0
    done = 0
    for seed in range(cfg.map_pool_size) if map_seeds is None else map_seeds:
        family = cfg.map_family if cfg.map_family != "mixed" else mixed_family(seed)
        m = _map(family, seed, _size(cfg.map_size), cfg, training_site(cfg))
        rows, cols = _start_goal_cells(m, cfg)
        before = len(_pinned_fields(m))
        for g in goal_cells(m, cfg, cfg.goals_per_map):
            _pinned_goal_field(m, ((cols[g] + 0.5) * m.resolution, (rows[g] + 0.5) * m.resolution), cfg.robot_radius)
        done += len(_pinned_fields(m)) - before
    return done


# ---------------------------------------------------------------------------------------------
# Sampling
# ---------------------------------------------------------------------------------------------


def sample_start_goal(
    m: Map, cfg: SimConfig, rng: np.random.Generator, tries: int = 30
) -> tuple[tuple[float, float, float], tuple[float, float], float]:
    """Start/goal with geodesic distance in cfg.geodesic_range; straight pairs mostly rejected.

    With `cfg.goals_per_map`, goals come from the map's fixed goal cells (`goal_cells`)."""
    rows, cols = _start_goal_cells(m, cfg)
    pool = None if cfg.goals_per_map is None else goal_cells(m, cfg, cfg.goals_per_map)
    lo, hi = cfg.geodesic_range
    best = None
    for _ in range(tries):
        if pool is None:
            g = int(rng.integers(len(rows)))
            goal = ((cols[g] + 0.5) * m.resolution, (rows[g] + 0.5) * m.resolution)
            f = goal_field(m, goal, cfg.robot_radius)
        else:
            g = int(pool[rng.integers(len(pool))])
            goal = ((cols[g] + 0.5) * m.resolution, (rows[g] + 0.5) * m.resolution)
            f = _pinned_goal_field(m, goal, cfg.robot_radius)
        d = f.distance[rows, cols]
        ok = (d >= lo) & (d <= hi)
        if not ok.any():
            if best is None:
                far = int(np.argmax(np.where(d < np.inf, d, -1)))
                best = (far, goal, f)
            continue
        cand = np.nonzero(ok)[0]
        for s in rng.permutation(cand)[:20]:
            sx, sy = (cols[s] + 0.5) * m.resolution, (rows[s] + 0.5) * m.resolution
            euclid = float(np.hypot(sx - goal[0], sy - goal[1]))
            ratio = d[s] / max(euclid, 1e-6)
            if ratio >= cfg.min_geodesic_ratio or rng.random() < cfg.straight_keep_prob:
                return (float(sx), float(sy), float(rng.uniform(-np.pi, np.pi))), goal, float(d[s])
    # Small maps may not reach the range: fall back to the farthest reachable start found.
    if best is None:  # every goal had in-range starts, but all were rejected as straight
        g = int(rng.integers(len(rows))) if pool is None else int(pool[rng.integers(len(pool))])
        goal = ((cols[g] + 0.5) * m.resolution, (rows[g] + 0.5) * m.resolution)
        f = (goal_field if pool is None else _pinned_goal_field)(m, goal, cfg.robot_radius)
        d = f.distance[rows, cols]
        best = (int(np.argmax(np.where(d < np.inf, d, -1))), goal, f)
    s, goal, f = best
    sx, sy = (cols[s] + 0.5) * m.resolution, (rows[s] + 0.5) * m.resolution
    return (float(sx), float(sy), float(rng.uniform(-np.pi, np.pi))), goal, float(f.distance[rows[s], cols[s]])


def sample_episode(
    cfg: SimConfig,
    rng: np.random.Generator,
    episode_id: str,
    scenario: str = "train",
    map_seed: int | None = None,
    behaviour: str | None = None,
    density: float | None = None,
    crowd_params: dict[str, Any] | None = None,
    site: SiteConfig | None = None,
) -> Episode:
    """Draw one episode. Training: map from the pool, density ~ U[density_min, rho_max]. `site`:
    on that map with these site facts (starts and goals then avoid glass and door frames)."""
    cc = cfg.crowd
    if map_seed is None:
        map_seed = int(rng.integers(cfg.map_pool_size))
    family = cfg.map_family if cfg.map_family != "mixed" else mixed_family(map_seed)
    if behaviour is None:
        behaviour = cc.behaviour
    params = dict(cc.params if crowd_params is None else crowd_params)
    if behaviour == "replay":
        path = str(params.pop("file", EXAMPLE_FILE))
        fps = float(params.pop("fps", 25.0))
        m = replay_map(path, fps, cfg.grid_resolution)
        start, goal, geo = sample_start_goal(m, cfg, rng)
        traj = m.__dict__["_trajectories"]
        params["t0"] = float(rng.uniform(0, max(traj.duration - 30.0, 0.0)))
        return Episode(
            episode_id=episode_id,
            scenario=scenario,
            map_family="replay",
            map_seed=-1,
            map_size=(m.width, m.height),
            start=start,
            goal=goal,
            geodesic_distance=geo,
            crowd_behaviour="replay",
            crowd_seed=int(rng.integers(2**31)),
            crowd_params=params,
            replay_file=path,
            replay_fps=fps,
        )
    m = _map(family, map_seed, _size(cfg.map_size), cfg, site)
    start, goal, geo = sample_start_goal(m, cfg, rng)
    if density is None:
        density = (
            cc.density
            if cc.density is not None
            else float(rng.uniform(cc.density_min, max(cc.rho_max, cc.density_min)))
        )
    return Episode(
        episode_id=episode_id,
        scenario=scenario,
        map_family=family,
        map_seed=map_seed,
        map_size=tuple(cfg.map_size),
        start=start,
        goal=goal,
        geodesic_distance=geo,
        crowd_behaviour=behaviour,
        crowd_density=float(density),
        crowd_seed=int(rng.integers(2**31)),
        crowd_params=params,
        site=site,
    )


def training_draw(cfg: SimConfig, seed: int | None, world: int, count: int) -> Episode:
    """World `world`'s `count`-th training episode of a vector env seeded `seed`: it depends
    only on (seed, world, count), not on when it is drawn or how fast other worlds finish."""
    key = 0 if seed is None else seed
    rng = np.random.default_rng([key, world, count])
    map_seed = None if cfg.map_repeat is None else repeat_map_seed(key, world, count // cfg.map_repeat)
    return sample_episode(cfg, rng, f"train-{seed}-{world}-{count}", map_seed=map_seed, site=training_site(cfg))


def repeat_map_seed(seed: int, world: int, block: int) -> int:
    """The fresh map of world `world`'s `block`-th block of episodes (`SimConfig.map_repeat`):
    drawn from a range that neither the training pool nor the named sets use."""
    rng = np.random.default_rng([seed, world, block, 0x6D6170])
    return FRESH_MAP_SEED_BASE + int(rng.integers(FRESH_MAP_SEED_RANGE))


def generate_set(
    name: str,
    n: int = 200,
    seed: int = 0,
    cfg: SimConfig | None = None,
    episodes_per_map: int = 5,
    on_episode: Callable[[Episode], None] | None = None,
) -> list[Episode]:
    """Fixed evaluation set `id`, `ood`, `nocrowd`, `site-id` or `site-ood` (deterministic in
    name, n, seed, config); `on_episode` sees each episode as it is drawn (a progress bar). The
    site sets hold deployments: SITE_ROBOTS x SITE_ROUNDS episodes per map, round by round
    (`deployments`), whatever `episodes_per_map` says."""
    if name not in SET_NAMES:
        raise ValueError(f"unknown set {name!r}; choose from {SET_NAMES}")
    cfg = cfg or SimConfig()
    site = SITE_SET_FACTS.get(name)
    if site is not None:
        episodes_per_map = SITE_ROBOTS * SITE_ROUNDS
    # Same maps and start/goal pairs for all three plain sets (same rng stream for geometry).
    rng_geo = np.random.default_rng([seed, 4242] if site is None else [seed, 4242, SET_NAMES.index(name)])
    rng_crowd = np.random.default_rng([seed, 99, SET_NAMES.index(name)])
    base = EVAL_SEED_BASE if site is None else SITE_SEED_BASE
    out = []
    params: dict[str, Any]
    for k in range(n):
        map_seed = base + seed * 10_000 + k // episodes_per_map
        if name in ("id", "site-id"):
            beh, dens, params = "random_waypoints", float(rng_crowd.uniform(0.0, 0.2)), {}
        elif name in ("ood", "site-ood"):
            beh, dens, params = "ood_mix", 0.2, {}
        else:
            beh, dens, params = "random_waypoints", 0.0, {}
        ep = sample_episode(cfg, rng_geo, f"{name}-{seed}-{k:05d}", name, map_seed, beh, dens, params, site)
        ep.crowd_seed = int(rng_crowd.integers(2**31))
        out.append(ep)
        if on_episode is not None:
            on_episode(ep)
    return out


def by_map_rounds(episodes: list[Episode], robots: int = 1) -> list[Episode]:
    """The same episodes, one per map per round: round r holds every map's r-th episode, maps in
    the order they first appear. A set's episodes on one map are consecutive, so a batch of worlds
    plays them side by side; in rounds, a map's later episodes start after its earlier ones, as a
    robot that keeps working in the same building meets them. `robots`: a round holds each map's
    next `robots` episodes (a site set's deployment: `by_map_rounds(eps, SITE_ROBOTS)`)."""
    groups: dict[tuple[str, int], list[Episode]] = {}
    for ep in episodes:
        groups.setdefault((ep.map_family, ep.map_seed), []).append(ep)
    rounds = max(((len(g) + robots - 1) // robots for g in groups.values()), default=0)
    return [e for r in range(rounds) for g in groups.values() for e in g[r * robots : (r + 1) * robots]]


@dataclass
class Deployment:
    """A fleet on one map: `rounds[r][j]` is robot j's episode of round r (new start, goal and
    crowd each round; the same building, site facts included)."""

    map_family: str
    map_seed: int
    rounds: list[list[Episode]]

    def episodes(self) -> list[Episode]:
        """The deployment's episodes in round order."""
        return [ep for episodes in self.rounds for ep in episodes]


def deployments(episodes: list[Episode], robots: int = SITE_ROBOTS) -> list[Deployment]:
    """A set's episodes as deployments, one per map (in order of first appearance): each map's
    episodes, in set order, are round 0's `robots` episodes, then round 1's, and so on."""
    groups: dict[tuple[str, int], list[Episode]] = {}
    for ep in episodes:
        groups.setdefault((ep.map_family, ep.map_seed), []).append(ep)
    return [
        Deployment(family, seed, [g[r : r + robots] for r in range(0, len(g), robots)])
        for (family, seed), g in groups.items()
    ]


_SETS: dict[tuple, list[Episode]] = {}

# The fields that decide which maps and start/goal pairs a set holds. A training config may narrow
# them (long pairs only, one map family), but the named sets are a fixed benchmark: they take these
# from the defaults, so agents trained on different distributions meet the same episodes. The
# robot's radius and the grid stay the caller's: they decide which starts are free.
SET_SAMPLING_FIELDS = (
    "map_family",
    "map_size",
    "geodesic_range",
    "min_geodesic_ratio",
    "straight_keep_prob",
    "start_goal_margin",
    "goals_per_map",
)


def standard_set_config(cfg: SimConfig | None = None) -> SimConfig:
    """`cfg` with the set-sampling fields put back to their defaults."""
    defaults = SimConfig()
    cfg = cfg or defaults
    return cfg.model_copy(update={f: getattr(defaults, f) for f in SET_SAMPLING_FIELDS})


def get_episode_set(
    name: str, n: int = 200, seed: int = 0, cfg: SimConfig | None = None, standard: bool = True
) -> list[Episode]:
    """The named set by size and seed (memoised in-process; save it to share across runs).

    `standard` draws it from the default maps and start/goal pairs whatever `cfg` says
    (`standard_set_config`); False draws it from `cfg`'s own, e.g. a long-pairs curriculum.
    """
    cfg = standard_set_config(cfg) if standard else (cfg or SimConfig())
    key = (name, n, seed, cfg.model_dump_json())
    if key not in _SETS:
        _SETS[key] = generate_set(name, n, seed, cfg)
    return [e.model_copy() for e in _SETS[key]]


def save_episodes(path: str | Path, episodes: list[Episode], cfg: SimConfig | None = None, name: str = "") -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "format": "scorecard-episodes/1",
        "name": name,
        "config": (cfg or SimConfig()).to_dict(),
        "episodes": [e.model_dump(mode="json") for e in episodes],
    }
    path.write_text(json.dumps(doc, indent=1))
    return path


def load_episodes(path: str | Path) -> tuple[list[Episode], SimConfig]:
    """Episodes and the config they were generated with (map resolution, robot radius...)."""
    doc = json.loads(Path(path).read_text())
    return [Episode.model_validate(e) for e in doc["episodes"]], SimConfig.from_dict(doc["config"])
