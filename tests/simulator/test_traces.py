"""The simulator plays exactly the recorded episodes: starts, goals, crowd, contacts, rewards and
observations match `data/traces.json` (recorded with `python tests/simulator/sim_traces.py --write`)."""

from __future__ import annotations

import json

import pytest
from sim_traces import REFERENCE, record_traces


@pytest.fixture(scope="module", params=[False, True], ids=["in-process", "prefetched"])
def traces(request: pytest.FixtureRequest) -> tuple[dict, dict]:
    """The reference, and the traces played now: next episodes drawn in the env's process, or
    prepared by its prefetch helper (which must not change a single number)."""
    return json.loads(REFERENCE.read_text()), record_traces(prefetch=request.param)


@pytest.mark.parametrize("name", ["train", "ood"])
def test_trace_matches_reference(traces: tuple[dict, dict], name: str) -> None:
    ref, now = traces[0][name], traces[1][name]
    assert now["records"] == ref["records"]
    for key in ("reward", "terminated", "truncated", "pos", "people"):
        for step, (a, b) in enumerate(zip(now[key], ref[key], strict=True)):
            assert a == b, f"{name}: {key} differs at step {step}"
    for step, (a, b) in enumerate(zip(now["obs"], ref["obs"], strict=True)):
        assert a == b, f"{name}: observation differs at step {step}"


def test_path_kernels_match_their_numpy_twins(monkeypatch: pytest.MonkeyPatch) -> None:
    """T* paths (steepest descent + string pulling) are the same with and without numba."""
    import numpy as np

    import scorecard.simulator as sim
    from scorecard.simulator import geodesic, kernels
    from scorecard.simulator.episodes import episode_map, goal_field

    cfg = sim.SimConfig()
    episodes = sim.get_episode_set("nocrowd", 12)
    fields = [goal_field(episode_map(ep, cfg), ep.goal, cfg.robot_radius) for ep in episodes]
    fast = [f.path(np.asarray(ep.start[:2])) for f, ep in zip(fields, episodes)]
    monkeypatch.setattr(kernels, "HAVE_NUMBA", False)
    slow = [f.path(np.asarray(ep.start[:2])) for f, ep in zip(fields, episodes)]
    assert kernels.HAVE_NUMBA is False and geodesic.kernels.HAVE_NUMBA is False
    for a, b in zip(fast, slow, strict=True):
        assert len(a) > 2 or np.hypot(*(a[-1] - a[0])) > 0
        np.testing.assert_array_equal(a, b)


def test_drive_kernel_matches_its_numpy_twin(monkeypatch: pytest.MonkeyPatch) -> None:
    import numpy as np

    from scorecard.simulator import kernels, robot

    rng = np.random.default_rng(0)
    cases = []
    for _ in range(20):
        vel = np.abs(rng.normal(0, 0.6, (16, 2))) * np.array([1.0, 0.0]) + rng.normal(0, 1.5, (16, 2)) * [0.0, 1.0]
        cases.append((robot.ACTIONS[rng.integers(0, 29, 16)], vel, rng.normal(0, 2.0, (16, 2))))
    fast = [robot.velocity_profile(c, v, a, 10, 1 / 30, 0.996, 2.914) for c, v, a in cases]
    monkeypatch.setattr(kernels, "HAVE_NUMBA", False)
    slow = [robot.velocity_profile(c, v, a, 10, 1 / 30, 0.996, 2.914) for c, v, a in cases]
    for f, s in zip(fast, slow, strict=True):
        for x, y in zip(f, s, strict=True):
            np.testing.assert_array_equal(x, y)
