"""Unit tests of the crowd-navigation simulator (fast; the whole file runs in well under a minute)."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import scorecard.simulator as sim
import scorecard.simulator.kernels  # noqa: F401
from scorecard.simulator.config import SimConfig
from scorecard.simulator.episodes import Episode, generate_set, get_episode_set, load_episodes, save_episodes
from scorecard.simulator.geodesic import dijkstra_distance, distance_field, path_length
from scorecard.simulator.lidar import scan
from scorecard.simulator.maps import FAMILIES, generate_map
from scorecard.simulator.metrics import (
    EpisodeRecord,
    aggregate,
    fastest_time,
    format_by_outcome,
    format_outcomes,
    format_paired,
    outcomes,
    paired_by_outcome,
    paired_difference,
    paired_difference_of_runs,
    sct,
    spl,
    wilson,
)
from scorecard.simulator.robot import ACTIONS, STOP, WAIT, second_order_step
from scorecard.simulator.trajectories import EXAMPLE_FILE, load_trajectories
from scorecard.simulator.world import BatchedWorld, wrap_angle


def _ep(start, goal, geo, density=0.0, family="open", seed=0, size=(10.0, 12.0)) -> Episode:
    return Episode(
        episode_id="t",
        map_family=family,
        map_seed=seed,
        map_size=size,
        start=start,
        goal=goal,
        geodesic_distance=geo,
        crowd_density=density,
        crowd_seed=1,
    )


# --- maps -------------------------------------------------------------------------------------
@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_map_connected_and_navigable(family: str, seed: int) -> None:
    from scipy import ndimage

    m = generate_map(family, seed, (8.0, 14.0))
    nav = m.navigable(0.3)
    assert nav.sum() * m.resolution**2 > 10.0
    _, n = ndimage.label(nav, structure=np.ones((3, 3)))
    assert n == 1
    cfg = SimConfig(map_family=family, map_size=(8.0, 14.0))
    ep = sim.episodes.sample_episode(cfg, np.random.default_rng(seed), "x", map_seed=seed)
    for p in (ep.start[:2], ep.goal):
        r, c = m.world_to_cell(np.array(p))
        assert nav[r, c]
    assert math.isfinite(ep.geodesic_distance) and ep.geodesic_distance > 0


def test_map_deterministic() -> None:
    a, b = generate_map("rooms", 5), generate_map("rooms", 5)
    assert np.array_equal(a.boxes, b.boxes) and np.array_equal(a.circles, b.circles)


# --- geodesic ---------------------------------------------------------------------------------
def test_geodesic_open_is_euclidean_and_beats_dijkstra() -> None:
    nav = np.ones((60, 60), bool)
    f = distance_field(nav, np.array([0.55, 0.55]), 0.1)
    p = np.array([5.25, 3.15])
    truth = np.hypot(*(p - [0.55, 0.55]))
    assert abs(f(p) - truth) < 0.03
    dj = dijkstra_distance(nav, (5, 5), 0.1)[31, 52]
    assert dj > truth * 1.03  # the 8-connected bias fast marching avoids


def test_geodesic_around_wall_matches_analytic() -> None:
    # 8 x 8 m, wall x in [3.9, 4.1], y < 6 (cells blocked). Path from (2, 2) to (6, 2) passes the
    # corner region near (4, 6): reference = two straight legs via the wall tip.
    res = 0.05
    n = 160
    nav = np.ones((n, n), bool)
    xs = (np.arange(n) + 0.5) * res
    wall = (np.abs(xs[None, :] - 4.0) < 0.1) & (xs[:, None] < 6.0)
    nav[wall] = False
    f = distance_field(nav, np.array([6.0, 2.0]), res)
    tip = np.array([4.0, 6.05])
    ref = np.hypot(*(np.array([2.0, 2.0]) - tip)) + np.hypot(*(np.array([6.0, 2.0]) - tip))
    assert abs(f(np.array([2.0, 2.0])) - ref) / ref < 0.02
    poly = f.path(np.array([2.0, 2.0]))
    assert abs(path_length(poly) - ref) / ref < 0.03


# --- lidar ------------------------------------------------------------------------------------
def test_lidar_analytic_hits() -> None:
    boxes = np.array([[[5.0, -10.0, 6.0, 10.0]]])  # wall at x = 5
    circles = np.zeros((1, 0, 3))
    people = np.array([[[0.0, 3.0, 0.5]]])  # person centred 3 m to the left
    full, walls = scan(np.zeros((1, 2)), np.zeros(1), 72, 8.0, boxes, circles, people)
    assert abs(full[0, 0] - 5.0) < 1e-6  # beam 0 straight ahead
    assert abs(full[0, 18] - 2.5) < 1e-6  # beam 18 = +90 deg (counter-clockwise)
    assert walls[0, 18] == 8.0
    ang = np.deg2rad(30)
    assert abs(full[0, 6] - 5.0 / math.cos(ang)) < 1e-6
    assert full[0, 36] == 8.0  # nothing behind: max range


# --- robot dynamics ---------------------------------------------------------------------------
def test_second_order_converges_and_respects_limits() -> None:
    vel, acc = np.zeros((1, 2)), np.zeros((1, 2))
    cmd = np.array([[0.996, 2.914]])
    amax = 0.0
    for _ in range(90):
        v0 = vel.copy()
        vel, acc = second_order_step(cmd, vel, acc, 1 / 30, 0.996, 2.914)
        amax = max(amax, abs((vel - v0)[0, 0]) * 30)
    assert np.allclose(vel, cmd, atol=2e-2)
    assert amax <= 2.058 + 1e-6
    assert ACTIONS.shape == (29, 2) and (ACTIONS[STOP] == 0).all() and (ACTIONS[WAIT] == 0).all()
    assert np.allclose(ACTIONS[7 * 3 + 5], [0.996, 2.914])


# --- world: collisions and reward -------------------------------------------------------------
def _world(density=0.0, **kw) -> BatchedWorld:
    return BatchedWorld(1, SimConfig(map_size=(10.0, 12.0), **kw))


def test_wall_collision_counted_once_and_no_tunnelling() -> None:
    w = _world(dynamics="instant")
    m = sim.episodes.cached_map("open", 0, (10.0, 12.0), 0.1, 0.3)
    y = m.height / 2
    w.reset_world(0, _ep((1.5, y, math.pi), (5.0, y), 3.5))
    w.crowd.active[:] = False
    w.crowd.pos[:] = -50
    events = 0
    for _ in range(12):  # drive into the west wall (x = 0.15) and keep pushing
        r = w.step(np.array([21]))
        events += int(r["collision_env"][0])
        assert w.pos[0, 0] >= 0.15 + 0.3 - 0.02  # never through the wall
    assert events == 1 and w.env_collisions[0] == 1
    assert r["in_contact"][0]


def test_reward_terms() -> None:
    cfg = SimConfig(map_size=(10.0, 12.0), dynamics="instant")
    w = BatchedWorld(1, cfg)
    m = sim.episodes.cached_map("open", 0, (10.0, 12.0), 0.1, 0.3)
    y = m.height / 2
    w.reset_world(0, _ep((3.0, y, 0.0), (6.0, y), 3.0))
    w.crowd.active[:] = False
    w.crowd.pos[:] = -50
    d0 = w.geo_prev[0]
    r = w.step(np.array([21]))  # full speed straight at the goal, 1/3 s
    dd = w.geo_prev[0] - d0
    assert dd < -0.28  # 9 of 10 model steps move: the drive lags one 1/30 s step
    assert r["reward"][0] == pytest.approx(-1.0 * dd - 0.01, abs=1e-9)
    while w.geo_prev[0] > 0.25:
        w.step(np.array([7 if w.geo_prev[0] < 0.6 else 21]))
    r = w.step(np.array([STOP]))
    assert r["success"][0] and r["terminated"][0]
    assert r["reward"][0] == pytest.approx(2.5 - 0.01)


def _person_ahead(**kw: object) -> BatchedWorld:
    """A robot at (4, y) facing its goal at (8, y), and one person standing 1.5 m ahead."""
    w = _world(dynamics="instant", **kw)
    m = sim.episodes.cached_map("open", 0, (10.0, 12.0), 0.1, 0.3)
    y = m.height / 2
    w.reset_world(0, _ep((4.0, y, 0.0), (8.0, y), 4.0, density=0.05))
    cr = w.crowd
    cr.active[0] = False
    cr.active[0, 0] = True
    cr.pos[0, 0] = (5.5, y)
    cr.mode[0, 0] = 1
    cr.idle_timer[0, 0] = 1e9
    cr._nbr = None
    return w


def test_human_collision_counted() -> None:
    w = _person_ahead()
    hits = 0
    for _ in range(6):
        hits += int(w.step(np.array([21]))["collision_human"][0])
    assert hits == 1 and w.human_collisions[0] == 1
    assert w.min_person[0] <= 0.011


def test_separate_human_collision_cost() -> None:
    """human_collision_cost charges contacts with people on their own; walls keep collision_cost."""

    def rewards(**kw: float) -> np.ndarray:
        w = _person_ahead(**kw)  # full speed into the person
        return np.array([float(w.step(np.array([21]))["reward"][0]) for _ in range(6)])

    paper, heavier = rewards(), rewards(human_collision_cost=0.7)
    extra = heavier - paper
    assert np.isclose(extra, -0.6).sum() >= 1  # the decisions in contact pay 0.7 instead of 0.1
    assert np.all(np.isclose(extra, 0.0) | np.isclose(extra, -0.6))
    assert np.allclose(rewards(human_collision_cost=0.1), paper)


def test_proximity_cost_grows_towards_contact() -> None:
    """proximity_cost charges 0 beyond the margin, more as the gap closes, the full cost at contact."""

    def rewards(**kw: float) -> np.ndarray:
        w = _person_ahead(**kw)  # full speed into the person, 1.5 m ahead
        return np.array([float(w.step(np.array([21]))["reward"][0]) for _ in range(6)])

    paper = rewards()
    extra = paper - rewards(proximity_cost=0.4, proximity_margin=0.5)  # what the cost took, >= 0
    assert np.all(extra >= -1e-12) and np.all(extra <= 0.4 + 1e-12)
    assert extra[0] == pytest.approx(0.0)  # the first decision stays ~0.67 m from the person
    first = int(np.argmax(extra > 0))
    assert np.all(np.diff(extra[: first + 2]) >= 0)  # rising while the robot closes in
    assert np.isclose(extra, 0.4).any()  # a decision in contact pays the full cost
    assert np.allclose(rewards(proximity_cost=0.0), paper)


# --- metrics ----------------------------------------------------------------------------------
def test_spl_sct_hand_computed() -> None:
    assert spl(True, 5.0, 10.0) == 0.5 and spl(True, 5.0, 4.0) == 1.0 and spl(False, 5.0, 5.0) == 0.0
    assert sct(True, 4.0, 8.0) == 0.5 and sct(False, 4.0, 4.0) == 0.0
    # Straight 3 m, facing away: pivot pi at w_max, then 3 m at v_max.
    t = fastest_time(np.array([[0, 0], [3, 0]]), math.pi, 1.0, 2.0)
    assert t == pytest.approx(math.pi / 2 + 3.0)
    # L-shape 4 m + 4 m with a 90 deg corner: arc radius 0.5 replaces 2 * 0.5 of straight line.
    t = fastest_time(np.array([[0, 0], [4, 0], [4, 4]]), 0.0, 1.0, 2.0)
    assert t == pytest.approx(8.0 - 1.0 + (math.pi / 2) / 2.0)


def test_aggregate_wilson() -> None:
    lo, hi = wilson(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-3) and hi == pytest.approx(0.9433, abs=1e-3)
    recs = [
        EpisodeRecord("e", i % 2 == 0, 0.5, 0.25, 1, 2, 3.0, 4.0, 5, 0.5, 3.0, 2.0, 0.1, True, False) for i in range(10)
    ]
    a = aggregate(recs)
    assert a["n"] == 10 and a["success"]["mean"] == 0.5 and a["spl"]["mean"] == 0.5
    assert a["spl"]["ci95"][0] == pytest.approx(0.5)


def test_paired_difference_matches_episodes_by_id() -> None:
    def rec(eid: str, success: bool, hc: int) -> EpisodeRecord:
        return EpisodeRecord(eid, success, 0.5, 0.25, hc, 0, 3.0, 4.0, 5, 0.5, 3.0, 2.0, 0.1, True, False)

    # Hard episodes are hard for both: the pairing takes the shared part out of the interval.
    a = [rec("e0", True, 1), rec("e1", True, 11), rec("e2", False, 21), rec("e3", True, 31)]
    b = [rec("e3", True, 33), rec("e2", True, 22), rec("e1", True, 13), rec("e0", True, 2)]  # other order
    d = paired_difference(a, b, "human_collisions")
    assert d["n"] == 4 and d["a_mean"] == 16.0 and d["b_mean"] == 17.5
    assert d["diff_mean"] == -1.5  # per episode: -1, -2, -1, -2
    half = 3.182446305284263 * np.std([-1, -2, -1, -2], ddof=1) / 2  # t(0.975, 3) * s / sqrt(4)
    assert d["diff_ci95"] == pytest.approx((-1.5 - half, -1.5 + half))
    assert d["ratio"] == pytest.approx(16.0 / 17.5)
    lo, hi = d["ratio_ci95"]
    assert lo < d["ratio"] < hi < 1.0  # every resampling has fewer contacts in a
    s = paired_difference(a, b, "success")
    assert s["diff_mean"] == -0.25 and s["ratio"] == 0.75
    assert "| human_collisions | 4 | 16.00 | 17.50 | -1.50" in format_paired([d, s], "a", "b")
    assert "| success | 4 | 75.00 | 100.00 | -25.00" in format_paired([d, s], "a", "b")
    with pytest.raises(ValueError, match="different episodes: 1 only in the first"):
        paired_difference(a + [rec("e9", True, 0)], b, "human_collisions")
    with pytest.raises(ValueError, match="appears twice in the second"):
        paired_difference(a, b + [rec("e0", True, 0)], "human_collisions")
    with pytest.raises(ValueError, match="unknown metric 'contacts'"):
        paired_difference(a, b, "contacts")

    # Several runs of the first policy: its value per episode is their mean.
    a2 = [rec("e0", True, 3), rec("e1", True, 13), rec("e2", True, 23), rec("e3", True, 33)]
    m = paired_difference_of_runs([a, a2], b, "human_collisions")
    assert m["runs"] == 2 and m["a_mean"] == 17.0 and m["diff_mean"] == -0.5  # per episode: 0, -1, 0, -1
    assert paired_difference_of_runs([a, a], b, "human_collisions")["diff_ci95"] == pytest.approx(d["diff_ci95"])
    assert paired_difference_of_runs([a, a2], b, "success")["a_mean"] == 0.875
    with pytest.raises(ValueError, match="different episodes"):
        paired_difference_of_runs([a, a2[:3]], b, "human_collisions")
    with pytest.raises(ValueError, match="no runs"):
        paired_difference_of_runs([], b, "human_collisions")

    # Split by who succeeded: e2 (only a fails) holds -1 of the total -6; the three shared successes the rest.
    split = {row["group"]: row for row in paired_by_outcome(a, b, "human_collisions")}
    assert [split[g]["n"] for g in ("both succeed", "only the first fails", "only the second fails", "both fail")] == [
        3,
        1,
        0,
        0,
    ]
    assert split["both succeed"]["diff_sum"] == -5.0 and split["only the first fails"]["diff_sum"] == -1.0
    assert split["only the first fails"]["share"] == pytest.approx(1 / 6)
    table = format_by_outcome(list(split.values()), "human_collisions", "a", "b")
    assert "| both succeed | 3 | 14.33 | 16.00 | -5.0 | 83% |" in table and "| both fail | 0 | - |" in table
    assert paired_difference(a, b, "steps")["diff_mean"] == 0.0  # any numeric field pairs
    with pytest.raises(ValueError, match="no episode records"):
        paired_difference([], [], "success")
    far = [
        EpisodeRecord(r.episode_id, r.success, 0.5, 0.25, 0, 0, 3.0, 4.0, 5, math.inf, 3.0, 2.0, 0.1, True, False)
        for r in a
    ]
    with pytest.raises(ValueError, match="not finite"):
        paired_by_outcome(far, b, "min_person_distance")


def test_outcomes_tell_giving_up_from_getting_lost() -> None:
    def rec(success: bool, stopped: bool, truncated: bool, start: float, final: float, steps: int) -> EpisodeRecord:
        return EpisodeRecord("e", success, 0.0, 0.0, 0, 0, 12.0, 1.0, steps, 1.0, start, 1.0, final, stopped, truncated)

    recs = [
        rec(True, True, False, 5.0, 0.1, 30),
        rec(False, True, False, 8.0, 6.0, 20),
        rec(False, True, False, 9.0, 4.0, 40),
        rec(False, False, True, 10.0, 9.0, 500),
        rec(False, False, False, 4.0, 3.0, 7),
    ]  # ended by a collision
    o = outcomes(recs)
    assert (o["n"], o["success"], o["failed_stop"], o["timed_out"], o["other_failures"]) == (5, 1, 2, 1, 1)
    assert o["failed_stop_median_distance_m"] == 5.0 and o["failed_stop_median_steps"] == 30
    assert o["timed_out_median_progress_m"] == 1.0 and o["timed_out_median_path_m"] == 12.0
    text = format_outcomes(o)
    assert "1 success (20.0%)" in text and "2 STOP away from the goal (median 5.0 m left" in text
    assert "Human contacts" not in text  # no contacts, no contact rates
    recs[0].human_collisions, recs[3].human_collisions = 3, 30  # 30 decisions, 500 decisions
    o = outcomes(recs)
    assert o["human_contacts_per_100_decisions"] == pytest.approx(100 * 33 / 597)
    assert o["human_contacts_per_100_decisions_success"] == pytest.approx(10.0)
    assert o["human_contacts_share_timed_out"] == pytest.approx(30 / 33)
    assert "10.0 in successes; 91% of them in time-outs" in format_outcomes(o)
    only_success = outcomes([rec(True, True, False, 5.0, 0.1, 30)])
    assert math.isnan(only_success["timed_out_median_progress_m"])
    assert "nan" not in format_outcomes(only_success)  # no medians for outcomes that did not happen
    assert "0 STOP away from the goal; 0 out of decisions;" in format_outcomes(only_success)


# --- env API ----------------------------------------------------------------------------------
def test_check_env_and_registry() -> None:
    env = gym.make(sim.ENV_ID, render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert obs["prev_action"] == WAIT
    assert env.observation_space.contains(obs)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3


def test_determinism_under_seed() -> None:
    def roll(seed: int) -> list:
        env = sim.make_env(crowd={"density": 0.1})
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(15):
            obs, r, te, tr, _ = env.step(int(rng.integers(1, 29)))
            out.append((obs["scan"].copy(), r))
            if te or tr:
                break
        return out

    a, b = roll(7), roll(7)
    assert all(np.array_equal(x[0], y[0]) and x[1] == y[1] for x, y in zip(a, b))


def test_vector_env_autoreset_final_obs() -> None:
    v = sim.make_vector_env(3, SimConfig(map_size=(8.0, 10.0)), seed=0)
    obs, _ = v.reset()
    acts = np.array([STOP, 1, STOP])
    obs, rew, term, trunc, infos = v.step(acts)
    assert term.tolist() == [True, False, True]
    assert infos["_final_obs"].tolist() == [True, False, True]
    assert infos["final_obs"][0]["scan"].shape == (72,)
    assert infos["final_info"]["_episode"].tolist() == [True, False, True]
    assert obs["prev_action"][0] == WAIT  # already the next episode's first observation
    assert "success" in infos["final_info"]["episode"]


def test_vector_env_fixed_set_exact_count() -> None:
    eps = generate_set("nocrowd", 5, seed=1, cfg=SimConfig(map_size=(8.0, 10.0)))
    v = sim.make_vector_env(2, SimConfig(map_size=(8.0, 10.0)), episodes=eps)
    v.reset()
    finals = 0
    for _ in range(50):
        _, _, term, trunc, infos = v.step(np.full(2, STOP))
        finals += int((term | trunc).sum())
        if v.all_done:
            break
    assert finals == 5 and len(v.records) == 5 and v.all_done
    _, rew, term, _, infos = v.step(np.full(2, STOP))  # idle: done-free no-ops
    assert not term.any() and (rew == 0).all() and not infos["active"].any()


# --- episode sets, config, replay ----------------------------------------------------------------
def test_episode_set_save_load(tmp_path) -> None:
    cfg = SimConfig(map_size=(8.0, 10.0))
    eps = generate_set("ood", 4, seed=2, cfg=cfg)
    assert all(e.crowd_density == 0.2 and e.crowd_behaviour == "ood_mix" for e in eps)
    p = save_episodes(tmp_path / "ood.json", eps, cfg, "ood")
    back, cfg2 = load_episodes(p)
    assert back == eps and cfg2 == cfg
    assert generate_set("ood", 4, seed=2, cfg=cfg) == eps  # deterministic
    ids = generate_set("id", 4, seed=2, cfg=cfg)
    assert [e.start for e in ids] == [e.start for e in eps]  # same geometry across sets


def test_named_sets_ignore_a_training_distribution() -> None:
    """A config trained on long pairs meets the standard episodes unless it asks for its own."""
    long_pairs = SimConfig(geodesic_range=(6.0, 12.0), min_geodesic_ratio=1.3, lidar_beams=36)
    standard = get_episode_set("nocrowd", 4, seed=3)
    assert get_episode_set("nocrowd", 4, seed=3, cfg=long_pairs) == standard
    own = get_episode_set("nocrowd", 4, seed=3, cfg=long_pairs, standard=False)
    assert own != standard and all(e.geodesic_distance >= 6.0 for e in own)


def test_config_yaml_roundtrip() -> None:
    cfg = SimConfig(dynamics="instant", crowd={"rho_max": 0.05})
    assert SimConfig.from_yaml(cfg.to_yaml()) == cfg
    assert SimConfig.from_dict(cfg.to_dict()) == cfg


def test_replay_loader_and_crowd() -> None:
    t = load_trajectories(EXAMPLE_FILE)
    assert t.positions.shape[1] == 24 and abs(t.dt - 0.4) < 1e-9
    pos, present = t.at(10.0)
    assert present.any() and (pos[present] >= 0).all()
    env = sim.make_env(crowd={"behaviour": "replay"})
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(28)
    assert env.world.crowd.active[0].any()


@pytest.mark.parametrize("behaviour", ["grouping", "idling", "wild", "ood_mix"])
def test_behaviours_run(behaviour: str) -> None:
    env = sim.make_env(crowd={"behaviour": behaviour, "density": 0.15}, map_size=(8.0, 10.0))
    env.reset(seed=1)
    for _ in range(10):
        obs, *_ = env.step(28)
    cr = env.world.crowd
    assert np.isfinite(cr.pos).all()
    # People never end up inside walls.
    from scorecard.simulator.maps import signed_distance

    act = cr.active[0]
    d = signed_distance(cr.pos[0, act], env.world.boxes[0], env.world.circles[0][env.world.circles[0, :, 2] > 0])
    assert (d > 0.05).all()


# --- numba kernels agree with their numpy twins ---------------------------------------------------
@pytest.mark.skipif(not sim.kernels.HAVE_NUMBA, reason="numba not installed")
def test_kernel_threads_are_bounded() -> None:
    import numba

    before = numba.get_num_threads()
    try:
        sim.kernels.set_threads(10_000)  # clamped to the pool numba started with
        assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS
        sim.kernels.set_threads(0)  # at least one
        assert numba.get_num_threads() == 1
    finally:
        numba.set_num_threads(before)


@pytest.mark.skipif(not sim.kernels.HAVE_NUMBA, reason="numba not installed")
def test_kernels_match_numpy() -> None:
    env = sim.make_env(crowd={"behaviour": "ood_mix", "density": 0.2}, map_size=(8.0, 10.0))
    env.reset(seed=4)
    w = env.world
    cr = w.crowd
    cr._refresh_neighbours()
    state = {
        k: getattr(cr, k).copy()
        for k in ("pos", "vel", "v_pref", "v_max", "mode", "waypoint", "err_angle", "idle_timer")
    }
    res = {}
    for use in (True, False):
        for k, v in state.items():
            getattr(cr, k)[:] = v
        cr._nbr_age = 0
        cr.use_numba = use
        frames = cr.advance(3, 1 / 9)
        res[use] = frames
    assert np.allclose(res[True], res[False], atol=1e-9)
    people = np.concatenate([cr.pos, np.where(cr.active, cr.radius, -1.0)[..., None]], -1)
    a = scan(w.pos, w.theta, 72, 8.0, w.boxes, w.circles, people, use_numba=True)
    b = scan(w.pos, w.theta, 72, 8.0, w.boxes, w.circles, people, use_numba=False)
    assert np.allclose(a[0], b[0], atol=1e-9) and np.allclose(a[1], b[1], atol=1e-9)


def test_slides_along_wall() -> None:
    w = _world(dynamics="instant")
    m = sim.episodes.cached_map("open", 0, (10.0, 12.0), 0.1, 0.3)
    y = m.height / 2
    # Heading 170 deg: mostly into the west wall, a little along it (+y after contact).
    w.reset_world(0, _ep((0.8, y, math.radians(170)), (5.0, y), 4.0))
    w.crowd.active[:] = False
    w.crowd.pos[:] = -50
    for _ in range(6):
        w.step(np.array([21]))
    assert w.pos[0, 0] > 0.15 + 0.3 - 0.02
    assert w.pos[0, 1] > y + 0.1  # the tangential component survives the contact


def test_vector_env_reproducible() -> None:
    def roll() -> np.ndarray:
        v = sim.make_vector_env(2, SimConfig(map_size=(8.0, 10.0), crowd={"density": 0.1}), seed=5)
        obs, _ = v.reset()
        rng = np.random.default_rng(1)
        for _ in range(8):
            obs, *_ = v.step(rng.integers(1, 29, 2))
        return obs["scan"]

    assert np.array_equal(roll(), roll())


def test_step_period_paces_wall_time_only() -> None:
    """A paced env takes at least its period per step and plays exactly the unpaced episodes."""
    import time

    def roll(period: float) -> tuple[np.ndarray, float]:
        v = sim.make_vector_env(2, SimConfig(map_size=(8.0, 10.0), crowd={"density": 0.1}), seed=5, step_period=period)
        v.reset()
        rng = np.random.default_rng(1)
        took = []
        for _ in range(4):
            t0 = time.perf_counter()
            obs, *_ = v.step(rng.integers(1, 29, 2))
            took.append(time.perf_counter() - t0)
        return obs["scan"], min(took)

    fast, _ = roll(0.0)
    paced, shortest = roll(0.05)
    assert np.array_equal(fast, paced)
    assert shortest >= 0.05
    with pytest.raises(ValueError, match="step_period"):
        sim.make_vector_env(1, SimConfig(map_size=(8.0, 10.0)), step_period=-0.1)


def test_observation_frames() -> None:
    env = sim.make_env(map_size=(10.0, 12.0))
    ep = _ep((3.0, 6.0, math.pi / 2), (3.0, 9.0), 3.0)
    obs, _ = env.reset(options={"episode": ep})
    # Goal 3 m straight ahead; odometry at the origin with heading 0.
    assert obs["goal"] == pytest.approx(np.array([3.0, 1.0, 0.0], np.float32), abs=1e-5)
    assert obs["odom"] == pytest.approx(np.array([0.0, 0.0, 1.0, 0.0], np.float32), abs=1e-6)
    obs, *_ = env.step(7 * 3 + 0)  # full speed ahead, 1/3 s
    assert obs["odom"][0] > 0.03 and abs(obs["odom"][1]) < 1e-6  # second-order: slow start


def test_cli_episodes_and_baselines(tmp_path) -> None:
    from typer.testing import CliRunner

    from scorecard.cli.main import app

    r = CliRunner().invoke(app, ["sim", "episodes", "--out", str(tmp_path), "--n", "3", "--sets", "nocrowd"])
    assert r.exit_code == 0, r.output
    eps, _ = load_episodes(tmp_path / "nocrowd_3_s0.json")
    assert len(eps) == 3

    r = CliRunner().invoke(
        app,
        [
            "sim",
            "baselines",
            "--set-name",
            "nocrowd",
            "--n",
            "2",
            "--policies",
            "field_follower",
            "--out",
            str(tmp_path / "b.json"),
        ],
    )
    assert r.exit_code == 0, r.output
    assert list(json.loads((tmp_path / "b.json").read_text())) == ["field_follower@nocrowd"]
    r = CliRunner().invoke(app, ["sim", "baselines", "--n", "2", "--policies", "follower,teleport"])
    assert r.exit_code != 0 and "teleport" in r.output

    # Per-episode records for `scorecard compare` (tests/trainer/test_evaluate.py pairs them).
    r = CliRunner().invoke(
        app,
        [
            "sim",
            "baselines",
            "--set-name",
            "id",
            "--n",
            "3",
            "--num-envs",
            "3",
            "--policies",
            "follower,field_follower",
            "--records-dir",
            str(tmp_path / "rec"),
        ],
    )
    assert r.exit_code == 0, r.output
    follower = json.loads((tmp_path / "rec" / "follower.json").read_text())
    assert follower["policy"] == "follower" and len(follower["records"]) == 3
    assert follower["summary"]["n"] == 3 and follower["outcomes"]["n"] == 3
    assert sorted(r["episode_id"] for r in follower["records"]) == [f"id-0-{i:05d}" for i in range(3)]


@pytest.mark.slow
def test_large_maps() -> None:
    for fam in FAMILIES:
        m = generate_map(fam, 3, (28.0, 30.0))
        assert m.navigable_area(0.3) > 200.0


def test_odometry_noise_drifts() -> None:
    clean = sim.make_env(map_size=(10.0, 12.0), dynamics="instant")
    noisy = sim.make_env(map_size=(10.0, 12.0), dynamics="instant", odom_noise_std=(0.05, 0.05))
    ep = _ep((3.0, 6.0, 0.0), (7.0, 6.0), 4.0)
    a, _ = clean.reset(options={"episode": ep})
    b, _ = noisy.reset(options={"episode": ep})
    for _ in range(6):
        a, *_ = clean.step(21)
        b, *_ = noisy.step(21)
    assert np.array_equal(a["scan"], b["scan"])  # noise never touches the world
    assert not np.allclose(a["odom"], b["odom"]) and np.allclose(a["odom"], b["odom"], atol=0.3)


def test_grouping_and_idling_semantics() -> None:
    from scorecard.simulator.crowd import FOLLOW, IDLE

    env = sim.make_env(crowd={"behaviour": "grouping", "density": 0.1}, map_family="open", map_size=(12.0, 14.0))
    env.reset(seed=2)
    for _ in range(15):
        env.step(28)
    cr = env.world.crowd
    f = np.nonzero(cr.active[0] & (cr.mode[0] == FOLLOW))[0]
    assert len(f) > 0
    gap = np.hypot(*(cr.pos[0, f] - cr.pos[0, cr.leader[0, f]]).T)
    assert np.median(gap) < 2.0  # members stay with their leader

    env = sim.make_env(
        crowd={"behaviour": "idling", "density": 0.1, "params": {"idle_range": [100.0, 200.0]}}, map_size=(10.0, 12.0)
    )
    env.reset(seed=2)
    cr = env.world.crowd
    idle = np.nonzero(cr.active[0] & (cr.mode[0] == IDLE))[0]
    p0 = cr.pos[0, idle].copy()
    for _ in range(6):
        env.step(28)
    assert len(idle) > 0 and np.abs(cr.pos[0, idle] - p0).max() < 0.05  # standing still


# --- scripted baselines ---------------------------------------------------------------------------
def test_field_follower_steers_like_the_path_follower_and_reaches_goals() -> None:
    """The cheap teacher (one field lookup) must head where the path-extracting follower heads
    and, like it, reach the goal on empty maps."""
    from scorecard.simulator.baselines import FieldFollower, GeodesicFollower
    from scorecard.simulator.vector_env import run_episodes

    cfg = SimConfig(map_size=(8.0, 10.0), geodesic_range=(2.0, 6.0))
    eps = generate_set("nocrowd", 8, seed=2, cfg=cfg)
    v = sim.make_vector_env(4, cfg, episodes=eps)
    obs, _ = v.reset()
    path, field = GeodesicFollower(), FieldFollower()
    gaps = []
    for _ in range(60):
        a, b = path.heading_error(v)[0], field.heading_error(v)[0]
        active = np.array([ep is not None for ep in v.world.episodes])
        gaps.extend(np.abs(wrap_angle(a - b))[active])
        obs, *_ = v.step(path(obs, v))
    # measured: median 0.07 rad, 90th percentile 0.18 (the ring's bearings are 0.2 rad apart)
    assert np.median(gaps) < 0.15 and np.percentile(gaps, 90) < 0.4, np.percentile(gaps, [50, 90])
    recs = run_episodes(FieldFollower(), eps, 4, cfg)
    assert np.mean([r.success for r in recs]) >= 7 / 8


def test_crowd_fork_shows_the_true_future_and_leaves_the_crowd_alone() -> None:
    """The look-ahead teacher's premise: people ignore the robot, so a fork of the crowd advanced
    ahead gives exactly the positions the crowd itself reaches, and advancing it changes nothing."""
    cfg = SimConfig(map_size=(8.0, 10.0))
    v = sim.make_vector_env(3, cfg, episodes=generate_set("id", 3, seed=5, cfg=cfg))
    v.reset()
    for _ in range(3):
        v.step(np.full(3, 28))
    cr = v.world.crowd
    before = cr.pos.copy()
    fork = cr.fork()
    ahead = [fork.advance(cfg.crowd_substeps, cfg.crowd_dt)[-1] for _ in range(4)]
    np.testing.assert_array_equal(cr.pos, before)
    assert fork.direction is cr.direction  # the static grids are shared, not copied
    for k in range(4):
        v.step(np.full(3, 28))
        np.testing.assert_allclose(cr.pos[cr.active], ahead[k][cr.active], atol=1e-9)
    assert np.abs(ahead[-1] - before)[cr.active].max() > 0.1  # people did move


def test_lookahead_avoider_has_fewer_contacts_than_the_field_follower() -> None:
    """Same episodes, same crowd (it ignores the robot): dodging by the crowd's future must cut
    the contacts without costing successes, and without people it must act as the follower."""
    from scorecard.simulator.baselines import FieldFollower, LookaheadAvoider
    from scorecard.simulator.vector_env import run_episodes

    cfg = SimConfig(map_size=(8.0, 10.0), geodesic_range=(3.0, 7.0))
    eps = [e for seed in (3, 4, 5) for e in generate_set("id", 16, seed=seed, cfg=cfg)]
    before = sim.kernels.get_threads()
    sim.kernels.set_threads(1)  # the crowd's parallel kernel sums in thread order: pin it
    try:
        field = run_episodes(FieldFollower(), eps, 8, cfg)
        ahead = run_episodes(LookaheadAvoider(), eps, 8, cfg)
    finally:
        sim.kernels.set_threads(before)
    contacts = [sum(r.human_collisions for r in recs) for recs in (field, ahead)]
    # measured: 213 contacts against 118, 48/48 successes against 47/48
    assert contacts[1] < 0.7 * contacts[0], contacts
    assert sum(r.success for r in ahead) >= sum(r.success for r in field) - 1

    empty = generate_set("nocrowd", 4, seed=4, cfg=cfg)
    v = sim.make_vector_env(4, cfg, episodes=empty)
    obs, _ = v.reset()
    for _ in range(20):
        a = FieldFollower()(obs, v)
        np.testing.assert_array_equal(LookaheadAvoider()(obs, v), a)
        obs, *_ = v.step(a)
    with pytest.raises(ValueError, match="future"):
        LookaheadAvoider(future="psychic")


def test_route_hint_is_optional_and_leads_to_the_goal() -> None:
    from scorecard.simulator.baselines import _command

    assert "route" not in sim.make_vector_env(2, SimConfig(), seed=0).single_observation_space.spaces
    cfg = SimConfig(route_hint=0.35)
    env = sim.make_vector_env(2, cfg, seed=0)
    assert env.single_observation_space["route"].shape == (3,)
    obs, _ = env.reset(seed=0)
    # At the start, the hint's distance is the world's own geodesic distance to the goal.
    np.testing.assert_allclose(obs["route"][:, 0], env.world.geo_prev, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(np.hypot(obs["route"][:, 1], obs["route"][:, 2]), 1.0, atol=1e-5)

    def steer_by_hint(obs: dict, env) -> np.ndarray:  # noqa: ANN001 - reads nothing but the hint
        err = np.arctan2(obs["route"][:, 2], obs["route"][:, 1])
        here = obs["route"][:, 0]
        v_idx = np.where(np.abs(err) < 0.35, 3, np.where(np.abs(err) < 0.9, 1, 0))
        act = _command(v_idx, err)
        act = np.where(act == STOP, WAIT, act)
        return np.where(here < 0.8 * cfg.success_radius, STOP, act)

    records = sim.run_episodes(steer_by_hint, get_episode_set("nocrowd", 8, 0, cfg), 8, cfg)
    assert sum(r.success for r in records) >= 7, [r.success for r in records]
