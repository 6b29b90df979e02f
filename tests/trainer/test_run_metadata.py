"""meta.json names the revision a run was trained from; from a dirty tree, source.diff keeps the
uncommitted source changes, so the run can be made again (a real git repository in tmp_path)."""

from __future__ import annotations

import hashlib
import json
import subprocess

from scorecard.trainer.checkpoint import write_run_metadata
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.rundir import RunDir


def _git(repo, *args):
    subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True)


def _repo(tmp_path):
    repo = tmp_path / "repo"
    (repo / "src").mkdir(parents=True)
    (repo / "docs").mkdir()
    (repo / "src" / "loss.py").write_text("COEF = 1.0\n")
    (repo / "docs" / "notes.md").write_text("notes\n")
    _git(repo, "init", "-q")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@example.com", "add", ".")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@example.com", "commit", "-qm", "first")
    return repo


def test_a_clean_tree_writes_its_revision_and_no_diff(tmp_path):
    repo = _repo(tmp_path)
    run = RunDir(tmp_path / "run")
    write_run_metadata(run.path, TrainConfig(), source=repo / "src")
    meta = json.loads(run.meta.read_text())
    assert len(meta["git_revision"]) == 40 and "source_diff" not in meta
    assert not run.source_diff.exists()


def test_a_dirty_tree_keeps_its_source_changes_beside_the_run(tmp_path):
    repo = _repo(tmp_path)
    (repo / "src" / "loss.py").write_text("COEF = 0.5\n")
    (repo / "docs" / "notes.md").write_text("edited\n")  # not source: left out of the diff
    run = RunDir(tmp_path / "run")
    write_run_metadata(run.path, TrainConfig(), source=repo / "src")
    meta = json.loads(run.meta.read_text())
    assert meta["git_revision"].endswith("-dirty") and meta["source_diff"] == "source.diff"
    diff = run.source_diff.read_text()
    assert "-COEF = 1.0" in diff and "+COEF = 0.5" in diff and "notes.md" not in diff
    assert meta["source_diff_sha256"] == hashlib.sha256(diff.encode()).hexdigest()
    # the diff applies to the recorded revision and gives the tree that trained
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(repo), str(clone)], check=True)
    _git(clone, "checkout", "-q", meta["git_revision"].removesuffix("-dirty"))
    _git(clone, "apply", str(run.source_diff))
    assert (clone / "src" / "loss.py").read_text() == "COEF = 0.5\n"


def test_only_docs_changed_means_a_dirty_revision_without_a_diff(tmp_path):
    repo = _repo(tmp_path)
    (repo / "docs" / "notes.md").write_text("edited\n")
    run = RunDir(tmp_path / "run")
    run.path.mkdir()
    run.source_diff.write_text("of an earlier start\n")  # a resumed run: the old diff goes
    write_run_metadata(run.path, TrainConfig(), source=repo / "src")
    meta = json.loads(run.meta.read_text())
    assert meta["git_revision"].endswith("-dirty") and "source_diff" not in meta
    assert not run.source_diff.exists()
