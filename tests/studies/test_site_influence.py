"""The site influence diagnostic: the shared arm's episodes, every decision counted in one zone."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import tiny_memory_checkpoint

from scorecard.studies.site_influence import ZONES, influence_table, run_site_influence, zone_sums
from scorecard.trainer.memory.site_deploy import SiteJob, run_site_job


def test_it_plays_the_shared_arms_episodes_and_counts_every_decision_once(tmp_path):
    ckpt = str(tiny_memory_checkpoint(tmp_path, sim={"max_steps": 25}))
    job = SiteJob(checkpoint=ckpt, arm="shared", episode_set="site-ood", deployments=1, site_radius=2.0)
    res = run_site_influence(job, door_radius=2.0)
    played = run_site_job(job)["records"]
    assert res["records"] == played  # recording changes no decision
    rows = res["rows"]
    assert [(r["round"], r["zone"]) for r in rows] == [(k, z) for k in range(1, 7) for z in ZONES]
    for k in range(1, 7):  # the same episodes as the deployment's shared arm, decision for decision
        decisions = sum(r["decisions"] for r in rows if r["round"] == k)
        assert decisions == sum(rec["steps"] for rec in played if rec["round"] == k)
    first = [r for r in rows if r["round"] == 1]
    # the site's buffer is empty on arrival, and these short episodes all end at the last step,
    # so no robot's round-1 query finds a teammate's entries
    assert sum(r["found"] for r in first) == 0
    later = [r for r in rows if r["round"] > 1]
    assert sum(r["found"] for r in later) > 0
    for r in rows:
        assert 0 <= r["action_changed"] <= r["decisions"] and 0 <= r["found"] <= r["decisions"]
        assert r["negative_weight"] <= r["found"] + 1e-6  # alpha sums to at most 1 per query
    table = influence_table({1: rows}, [[1], [2], [3, 4, 5, 6]])
    assert "| 3-6 | door |" in table and "| 1 | elsewhere |" in table


def test_a_curator_labels_the_entries_at_the_doors_after_every_round(tmp_path):
    ckpt = str(tiny_memory_checkpoint(tmp_path, sim={"max_steps": 25}))
    # event labels: +1 wherever the robot made no contact (the rule would mark every entry of
    # these short, timed-out episodes -1 already)
    job = SiteJob(
        checkpoint=ckpt,
        arm="shared",
        episode_set="site-ood",
        deployments=1,
        site_radius=2.0,
        rounds=3,
        online={"labels": "event"},
    )
    # a door radius that takes in the whole site: every entry is "at a door"
    plain = run_site_influence(job, door_radius=100.0)
    curated = run_site_influence(job, door_radius=100.0, curate_doors=True)
    assert plain["curated"] == {} and list(curated["curated"].values())[0] > 0
    assert all(r["decisions"] == 0 for r in curated["rows"] if r["zone"] == "elsewhere")
    # round 3 retrieves the entries of rounds 1 and 2 (every episode ends at the last step):
    # some +1 as stored, all -1 once the curator has been
    before, after = ([r for r in res["rows"] if r["round"] == 3][0] for res in (plain, curated))
    assert before["found"] > 0 and before["negative_weight"] < before["found"] - 0.5
    assert after["found"] > 0 and after["retrieved_q"] == pytest.approx(-after["found"])
    assert after["negative_weight"] == pytest.approx(after["found"])


def test_zones_split_decisions_by_the_distance_to_an_active_door():
    decisions = {
        "door_distance": np.array([0.5, 1.9, 2.1, 10.0]),
        "action_changed": np.array([1.0, 0.0, 1.0, 1.0]),
        "kl": np.array([0.1, 0.2, 0.3, 0.4]),
        "input_share": np.array([0.5, 0.5, 0.5, 0.5]),
        "found": np.array([True, False, True, True]),
        "retrieved_q": np.array([-1.0, 9.0, 0.5, 1.0]),  # 9.0: a query that found nothing is not counted
        "negative_weight": np.array([1.0, 9.0, 0.0, 0.0]),
    }
    z = zone_sums(decisions, door_radius=2.0)
    assert z["door"]["decisions"] == 2 and z["door"]["action_changed"] == 1 and z["door"]["found"] == 1
    assert z["door"]["retrieved_q"] == -1.0 and z["door"]["negative_weight"] == 1.0
    assert z["elsewhere"]["decisions"] == 2 and z["elsewhere"]["retrieved_q"] == 1.5
    assert z["door"]["kl"] == pytest.approx(0.3) and z["elsewhere"]["kl"] == pytest.approx(0.7)


def test_it_refuses_arms_other_than_shared(tmp_path):
    ckpt = str(tiny_memory_checkpoint(tmp_path, sim={"max_steps": 5}))
    with pytest.raises(ValueError, match="shared arm"):
        run_site_influence(SiteJob(checkpoint=ckpt, arm="own", episode_set="site-ood", deployments=1))
