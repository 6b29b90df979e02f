"""Site facts (src/scorecard/simulator/site.py): blind doors and glass, lasting per map, off by default."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

import scorecard.simulator as sim
from scorecard.simulator.config import SimConfig, SiteConfig
from scorecard.simulator.episodes import (
    SITE_ROBOTS,
    SITE_ROUNDS,
    Episode,
    by_map_rounds,
    deployments,
    episode_map,
    get_episode_set,
)
from scorecard.simulator.lidar import scan
from scorecard.simulator.maps import signed_distance
from scorecard.simulator.site import cached_site_map
from scorecard.simulator.world import BatchedWorld

ROOT = Path(__file__).resolve().parents[2]
FORWARD = 21  # v = 0.996 m/s, w = 0
WAIT = 28


@pytest.fixture(scope="module")
def site_set() -> list[Episode]:
    return get_episode_set("site-id", 3 * SITE_ROBOTS * SITE_ROUNDS)  # three deployments


def _map_with_glass(episodes: list[Episode]) -> tuple[Episode, object]:
    for ep in episodes:
        m = episode_map(ep, SimConfig())
        if len(m.glass) and len(m.site.doors) >= 2:
            return ep, m
    raise AssertionError("no map with glass and doors in the set")


def _episode_at(
    template: Episode,
    start: tuple[float, float, float],
    goal: tuple[float, float],
    site: SiteConfig | None = None,
    density: float = 0.0,
    eid: str = "t",
) -> Episode:
    return template.model_copy(
        update={
            "episode_id": eid,
            "start": start,
            "goal": goal,
            "crowd_density": density,
            "crowd_behaviour": "random_waypoints",
            "crowd_params": {},
            **({"site": site} if site is not None else {}),
        }
    )


def _facing_pane(m) -> tuple[np.ndarray, np.ndarray, float]:  # noqa: ANN001
    """A free start 1.2 m in front of one of the map's panes, the unit normal towards it, and
    the distance from the start to the pane's near face."""
    for x0, y0, x1, y1 in m.glass:
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        thin_x = (x1 - x0) < (y1 - y0)
        half = ((x1 - x0) if thin_x else (y1 - y0)) / 2
        for sign in (1.0, -1.0):
            n = np.array([sign, 0.0]) if thin_x else np.array([0.0, sign])
            start = centre - 1.2 * n
            if signed_distance(start[None], np.vstack([m.boxes, m.glass]), m.circles)[0] > 0.6:
                return start, n, 1.2 - half
    raise AssertionError("no free start in front of a pane")


def test_lidar_sees_through_glass_the_body_does_not(site_set: list[Episode]) -> None:
    template, m = _map_with_glass(site_set)
    start, n, gap = _facing_pane(m)
    heading = float(np.arctan2(n[1], n[0]))
    goal = tuple(start - 1.0 * n)  # behind the robot: any free cell will do
    ep = _episode_at(template, (float(start[0]), float(start[1]), heading), goal)
    env = sim.make_vector_env(1, SimConfig(max_steps=50), episodes=[ep])
    obs, _ = env.reset()
    # Beam 0 points at the pane; it reads what lies behind: the same range as a scan of the
    # walls alone, and farther than the pane.
    walls_only, _ = scan(start[None], np.array([heading]), 72, 8.0, m.boxes[None], m.circles[None], np.zeros((1, 0, 3)))
    with_glass, _ = scan(
        start[None],
        np.array([heading]),
        72,
        8.0,
        np.vstack([m.boxes, m.glass])[None],
        m.circles[None],
        np.zeros((1, 0, 3)),
    )
    assert with_glass[0, 0] == pytest.approx(gap, abs=1e-6)  # a glass-blind cast would be hit here
    assert obs["scan"][0, 0] == pytest.approx(walls_only[0, 0], abs=1e-4)
    assert obs["scan"][0, 0] > gap + 0.2
    # Driving straight at it: a glass contact, counted among the environment contacts, and the
    # robot never passes the pane.
    infos = {}
    for _ in range(12):
        obs, _, _, _, infos = env.step(np.array([FORWARD]))
        assert np.dot(env.world.pos[0] - start, n) < gap - 0.25
    assert infos["glass_collisions"][0] >= 1
    assert infos["env_collisions"][0] >= infos["glass_collisions"][0]
    assert np.dot(env.world.pos[0] - start, n) > gap - 0.4  # it got there: pressed against the pane


def test_geodesic_goes_around_glass(site_set: list[Episode]) -> None:
    from scorecard.simulator.episodes import goal_field
    from scorecard.simulator.maps import cached_map

    template, m = _map_with_glass(site_set)
    start, n, gap = _facing_pane(m)
    behind = start + (2 * gap + 0.1 + 0.6) * n  # just beyond the pane, on the far side
    plain = cached_map(template.map_family, template.map_seed, tuple(template.map_size), 0.1, 0.3)
    d_site = goal_field(m, tuple(behind), 0.3)(start[None])[0]
    d_plain = goal_field(plain, tuple(behind), 0.3)(start[None])[0]
    straight = float(np.hypot(*(behind - start)))
    assert d_plain == pytest.approx(straight, rel=0.1)
    assert d_site > straight + 0.5


def test_people_avoid_glass(site_set: list[Episode]) -> None:
    from scorecard.simulator.crowd import crowd_context
    from scorecard.simulator.maps import cached_map

    template, m = _map_with_glass(site_set)
    plain = cached_map(template.map_family, template.map_seed, tuple(template.map_size), 0.1, 0.3)
    centres = m.glass.reshape(-1, 2, 2).mean(1)
    rc = m.world_to_cell(centres)
    # The crowd's fields treat the panes as walls; on the plain map the same cells are open floor.
    assert (crowd_context(m).clearance[rc[:, 0], rc[:, 1]] <= 0.05).all()
    assert (crowd_context(plain).clearance[rc[:, 0], rc[:, 1]] > 0.3).all()
    ep = _episode_at(template, template.start, template.goal, density=0.3, eid="crowd")
    world = BatchedWorld(1, SimConfig())
    world.reset_world(0, ep)
    closest, near = np.inf, 0
    for _ in range(150):
        world.step(np.array([WAIT]))
        cr = world.crowd
        p = cr.pos[0, cr.active[0]]
        d = signed_distance(p, m.glass, np.zeros((0, 3))) - cr.radius[0, cr.active[0]]
        closest = min(closest, float(d.min()))
        near += int((d < 1.0).sum())
    assert near > 0  # people did walk by the panes...
    assert closest > -0.02  # ...and none walked through one


def _door_world(cfg: SimConfig, site: SiteConfig, episodes: list[Episode]) -> BatchedWorld:
    world = BatchedWorld(len(episodes), cfg)
    for i, template in enumerate(episodes):
        world.reset_world(i, _episode_at(template, template.start, template.goal, site=site, eid=f"d{i}"))
    return world


def test_active_doors_emit_at_their_rate_inactive_ones_never(site_set: list[Episode]) -> None:
    rate, steps = 12.0, 600  # people per minute per active door; 200 s
    site = SiteConfig(enabled=True, n_doors=4, n_active=2, door_rate=rate, door_stay=20.0, max_emerged=32)
    maps = {(e.map_family, e.map_seed): e for e in site_set}
    cfg = SimConfig(max_steps=10_000)
    world = _door_world(cfg, site, list(maps.values()))
    present = []
    for _ in range(steps):
        world.step(np.full(world.W, WAIT))
        present.append(int(world.crowd.active.sum()))  # nobody but the people from the doors
    expected, total = 0.0, 0
    for i in range(world.W):
        facts = world.site.facts[i]
        counts = world.site.emerged(i)
        assert len(counts) == 4 and facts.active.sum() == 2
        assert (counts[~facts.active] == 0).all()  # inactive doors: nobody, ever
        expected += rate / 60.0 * steps * cfg.decision_dt * facts.active.sum()
        total += int(counts[facts.active].sum())
    # Poisson: within 4 standard deviations (half or double the rate fails by far).
    assert abs(total - expected) < 4 * np.sqrt(expected), (total, expected)
    # People also leave (through the doors): far fewer present than ever stepped out.
    assert present[-1] < 0.6 * total


def test_nobody_appears_without_active_doors(site_set: list[Episode]) -> None:
    site = SiteConfig(enabled=True, n_doors=4, n_active=0, door_rate=60.0)
    world = _door_world(SimConfig(), site, site_set[:1])
    for _ in range(60):
        world.step(np.array([WAIT]))
    assert not world.crowd.active.any()


def test_doors_share_one_geometry(site_set: list[Episode]) -> None:
    _, m = _map_with_glass(site_set)
    f = m.site
    assert f.active.any() and not f.active.all()
    shapes = []
    for k, (door, n) in enumerate(zip(f.doors, f.normals, strict=True)):
        t = np.array([-n[1], n[0]])
        corners = f.frames[2 * k : 2 * k + 2].reshape(-1, 2, 2)  # two jambs, [lo, hi] corners
        pts = np.stack([corners[..., 0, 0], corners[..., 0, 1], corners[..., 1, 0], corners[..., 1, 1]], -1)
        xy = np.stack([pts[:, [0, 2, 2, 0]], pts[:, [1, 1, 3, 3]]], -1).reshape(-1, 2) - door
        local = np.round(np.stack([xy @ t, xy @ n], -1), 6)
        shapes.append(sorted(map(tuple, local)))
        # The jambs are walls of the map: the LiDAR and the robot see them like any other.
        assert any(np.allclose(b, f.frames[2 * k]) for b in m.boxes)
    assert all(s == shapes[0] for s in shapes)


def test_site_facts_last_per_map(site_set: list[Episode]) -> None:
    cfg = SimConfig()
    by_map: dict[int, list[Episode]] = {}
    for ep in site_set:
        by_map.setdefault(ep.map_seed, []).append(ep)
    (a, b), other = list(by_map.values())[0][:2], list(by_map.values())[1][0]
    assert a.start != b.start
    fa, fb, fo = (episode_map(e, cfg).site for e in (a, b, other))
    for name in ("doors", "active", "glass"):
        np.testing.assert_array_equal(getattr(fa, name), getattr(fb, name))
    assert fa.doors.shape != fo.doors.shape or not np.allclose(fa.doors, fo.doors)
    # Seeded, not remembered: built again from scratch, the same facts.
    key = (a.map_family, a.map_seed, tuple(a.map_size), 0.1, 0.3, a.site.facts_key())
    cached_site_map.cache_clear()
    again = cached_site_map(*key).site
    np.testing.assert_array_equal(again.doors, fa.doors)
    np.testing.assert_array_equal(again.active, fa.active)
    # Another site seed: another building on the same plan.
    moved = cached_site_map(*key[:-1], SiteConfig(seed=5).facts_key()).site
    assert (
        moved.doors.shape != fa.doors.shape
        or not np.allclose(moved.doors, fa.doors)
        or not np.array_equal(moved.active, fa.active)
    )


def test_site_sets_are_deployments(site_set: list[Episode]) -> None:
    assert all(ep.site is not None and ep.site.enabled for ep in site_set)
    deps = deployments(site_set)
    assert len(deps) == 3
    for dep in deps:
        assert len(dep.rounds) == SITE_ROUNDS and all(len(r) == SITE_ROBOTS for r in dep.rounds)
        assert len({(e.start, e.goal) for e in dep.episodes()}) == SITE_ROBOTS * SITE_ROUNDS
    rounds = by_map_rounds(site_set, SITE_ROBOTS)
    first = rounds[: 3 * SITE_ROBOTS]  # round 0: each map's robots' first episodes
    assert [e.episode_id for e in first] == [e.episode_id for d in deps for e in d.rounds[0]]
    ood = get_episode_set("site-ood", SITE_ROBOTS * SITE_ROUNDS)
    assert {e.crowd_behaviour for e in ood} == {"ood_mix"} and ood[0].site.n_active == 2
    plain = get_episode_set("id", 10)
    assert not {e.map_seed for e in plain} & {e.map_seed for e in site_set}
    assert all(e.site is None for e in plain)


def test_site_pose_observation_and_records(site_set: list[Episode]) -> None:
    cfg = SimConfig(site={"enabled": True}, max_steps=5)
    env = sim.make_vector_env(2, cfg, episodes=site_set[:2])
    assert "site_pose" in env.single_observation_space.spaces
    obs, _ = env.reset()
    for _ in range(5):
        obs, *_ = env.step(np.array([FORWARD, WAIT]))
        w = env.world
        np.testing.assert_allclose(obs["site_pose"][:, :2], w.pos, atol=1e-5)
        np.testing.assert_allclose(obs["site_pose"][:, 2], np.cos(w.theta), atol=1e-5)
        np.testing.assert_allclose(obs["site_pose"][:, 3], np.sin(w.theta), atol=1e-5)
    assert env.all_done and {"glass_collisions", "emerged_people"} <= set(env.records[0].extra)
    # Training draws carry the config's site facts.
    train = sim.make_vector_env(1, cfg.with_overrides(max_steps=500), seed=0)
    train.reset()
    assert train.world.episodes[0].site == cfg.site and train.world.site.facts[0] is not None


def test_site_off_changes_nothing() -> None:
    cfg = SimConfig()
    assert "site" not in cfg.to_dict() and SimConfig.from_yaml(cfg.to_yaml()) == cfg
    on = cfg.with_overrides(site={"enabled": True})
    assert SimConfig.from_yaml(on.to_yaml()).site.enabled
    # Configs written before site facts existed still load, with the site off; those that turn
    # it on say so.
    files = sorted((ROOT / "configs").glob("*.yaml")) + sorted((ROOT / "checkpoints").glob("**/config.yaml"))
    assert files
    on_files = []
    for path in files:
        doc = yaml.safe_load(path.read_text()) or {}
        sim_part = (doc.get("env") or {}).get("sim") or {}
        site = SimConfig.from_dict(sim_part).site
        if "site" in sim_part:
            assert site.enabled == bool(sim_part["site"].get("enabled", False)), path
            on_files.append(path)
        else:
            assert site == SiteConfig(), path
    assert len(on_files) < len(files)
    # A plain episode: no site key in its JSON, no pose observation, no site work in the world.
    ep = get_episode_set("id", 1)[0]
    assert "site" not in ep.model_dump() and ep.site is None
    env = sim.make_vector_env(1, cfg, episodes=[ep])
    obs, _ = env.reset()
    assert set(obs) == {"scan", "goal", "odom", "prev_action", "humans", "humans_mask"}
    traj = []
    for _ in range(20):
        _, _, _, _, infos = env.step(np.array([FORWARD]))
        traj.append(env.world.pos[0].copy())
    assert env.world.site is None and "glass_collisions" not in infos
    # The same episode under a config whose site settings differ but stay off: the same run.
    off = sim.make_vector_env(1, SimConfig(site={"n_doors": 7, "glass_panes": 5}), episodes=[ep])
    off.reset()
    for k in range(20):
        off.step(np.array([FORWARD]))
        np.testing.assert_array_equal(off.world.pos[0], traj[k])
