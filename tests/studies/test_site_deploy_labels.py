"""The site deployment study's labels option (studies/site_memory.py deploy --labels): which saved
runs it keeps, and where its files go."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from scorecard.trainer.memory.site_deploy import SiteJob

SCRIPT = Path(__file__).resolve().parents[2] / "studies" / "site_memory.py"


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("site_memory_study", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _saved(job: dict) -> dict:
    """A run's job as a saved result holds it: the SiteJob dumped, every default in."""
    return SiteJob.model_validate(job).model_dump()


def test_runs_that_store_no_labels_are_kept_under_other_labels(study):
    args = ("site-ood", 6, 2.0)
    for arm in ("context0", "control"):
        rule = study.deploy_job(arm, 1, *args, "rule", "ckpt{seed}")
        event = study.deploy_job(arm, 1, *args, "event", "ckpt{seed}")
        assert study.same_job(_saved(rule), event)
    for arm in ("shared", "own"):
        rule = study.deploy_job(arm, 1, *args, "rule", "ckpt{seed}")
        event = study.deploy_job(arm, 1, *args, "event", "ckpt{seed}")
        assert event["online"] == {"labels": "event"} and event["keep_entries"]
        assert not study.same_job(_saved(rule), event)
        assert study.same_job(_saved(event), event)
        # A saved run with another window is another job.
        other = _saved(event) | {"online": {"labels": "event", "event_steps": 6}}
        assert not study.same_job(other, event)
    # Any other field still tells runs apart.
    c0 = study.deploy_job("context0", 1, *args, "event", "ckpt{seed}")
    assert not study.same_job(_saved(study.deploy_job("context0", 2, *args, "event", "ckpt{seed}")), c0)
    assert not study.same_job(_saved(study.deploy_job("context0", 1, "site-ood", 5, 2.0, "event", "ckpt{seed}")), c0)


def test_files_are_named_after_labels_other_than_the_rule(study):
    assert study.deploy_stem({"episode_set": "site-ood"}) == "deploy-site-ood"
    assert study.deploy_stem({"episode_set": "site-ood", "labels": "rule"}) == "deploy-site-ood"
    assert study.deploy_stem({"episode_set": "site-ood", "labels": "event"}) == "deploy-site-ood-event"
    assert study.stored_labels([{"q": -1.0}, {"q": 1.0}, {"q": -0.5}]) == {"entries": 3, "negative": 2}
