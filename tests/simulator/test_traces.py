"""The simulator plays exactly the recorded episodes: starts, goals, crowd, contacts, rewards and
observations match `data/traces.json` (recorded with `python tests/simulator/sim_traces.py --write`)."""

from __future__ import annotations

import json

import pytest

from sim_traces import REFERENCE, record_traces


@pytest.fixture(scope="module")
def traces() -> tuple[dict, dict]:
    return json.loads(REFERENCE.read_text()), record_traces()


@pytest.mark.parametrize("name", ["train", "ood"])
def test_trace_matches_reference(traces: tuple[dict, dict], name: str) -> None:
    ref, now = traces[0][name], traces[1][name]
    assert now["records"] == ref["records"]
    for key in ("reward", "terminated", "truncated", "pos", "people"):
        for step, (a, b) in enumerate(zip(now[key], ref[key], strict=True)):
            assert a == b, f"{name}: {key} differs at step {step}"
    for step, (a, b) in enumerate(zip(now["obs"], ref["obs"], strict=True)):
        assert a == b, f"{name}: observation differs at step {step}"
