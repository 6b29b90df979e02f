"""checkpoints/manifest.yaml against the tree: every shipped run folder is listed and every listed
one is there, recipes and bases exist, each run's recorded init_from and seed are what the
manifest says, the release cards and the reproduce plan agree with it, and checkpoints/README.md
shows it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml
from pydantic import ValidationError

from scorecard.cli.models import find_model
from scorecard.trainer.checkpoint import load_checkpoint
from scorecard.trainer.manifest import Manifest, bases_table, load_manifest, runs_table
from scorecard.trainer.rundir import RunDir

ROOT = Path(__file__).resolve().parents[2]
MANIFEST = load_manifest(ROOT / "checkpoints" / "manifest.yaml")
FOLDERS = [(run, seed) for run in MANIFEST.runs for seed in run.seeds]


def test_every_shipped_run_folder_is_listed_and_every_listed_one_is_there():
    weights = {
        str(p.parent.relative_to(ROOT)) for top in ("checkpoints", "models") for p in (ROOT / top).rglob(RunDir.MODEL)
    }
    releases = {f"models/{d.name}" for d in (ROOT / "models").iterdir() if d.is_dir()}
    listed = {run.path.format(seed=seed) for run, seed in FOLDERS}
    assert listed == weights | releases
    for run, seed in FOLDERS:
        assert run.weights_dir(seed).model.is_file(), run.path
        assert (ROOT / run.recipe).is_file(), run.recipe
    for base in MANIFEST.unshipped:
        assert (ROOT / base.recipe).is_file(), base.recipe
        assert not (ROOT / base.recorded).exists(), f"{base.recorded} ships: list it under runs"


@pytest.mark.parametrize(("run", "seed"), FOLDERS, ids=[r.path.format(seed=s) for r, s in FOLDERS])
def test_a_run_records_the_seed_base_and_overrides_the_manifest_gives(run, seed):
    folder = RunDir(ROOT / run.weights_dir(seed).path)
    config = yaml.safe_load(folder.config.read_text())
    meta = json.loads(folder.meta.read_text())
    embedded = load_checkpoint(folder.model)["config"]
    if embedded != config:
        # The copy beside is the embedded one, but for an init_from renamed after training
        # (checkpoints/baseline: its base was then checkpoints/baseline), which meta.json's note
        # explains, naming both.
        then, now = embedded["run"].pop("init_from"), config["run"]["init_from"]
        assert embedded == {**config, "run": {k: v for k, v in config["run"].items() if k != "init_from"}}
        assert str(Path(then).parent) in meta["note"] and str(Path(now).parent) in meta["note"]
    assert config["run"]["seed"] == seed
    recorded = config["run"]["init_from"]
    base = run.of_seed(run.base, seed)
    if base is None:
        assert recorded is None
    else:  # through a renamed folder or to a base that is not shipped, the recorded path resolves
        assert recorded is not None and MANIFEST.resolve(recorded) == base, recorded
        if base in {r.path.format(seed=seed) for r in MANIFEST.runs}:
            assert (ROOT / base).is_dir()
    for override in run.overrides:
        key, value = override.split("=", 1)
        section, name = key.split(".")
        assert config[section][name] == yaml.safe_load(value), override
    command = meta["command"]
    if command.startswith("scorecard train"):
        assert command.split()[2] == run.recipe


def test_release_cards_agree_with_the_manifest():
    for run in MANIFEST.runs:
        if not run.path.startswith("models/"):
            continue
        (seed,) = run.seeds
        model = find_model(Path(run.path).name, ROOT / "models")
        assert model.card["config"] == run.recipe
        assert model.card.get("config_overrides", []) == run.overrides
        assert model.run.path == ROOT / run.weights_dir(seed).path
        assert model.card.get("weights") == run.of_seed(run.weights, seed)
        base = run.of_seed(run.base, seed)
        named = next((u.base for u in MANIFEST.unshipped if u.name == base), base)  # what it came from
        if named is None:
            assert model.card["base_model"].startswith("none"), run.path
        else:
            assert (Path(named).name if named.startswith("models/") else named) in model.card["base_model"]


def test_the_reproduce_tables_compare_each_memory_agent_with_its_control():
    from scorecard.studies import reproduce

    for memory, control in (
        (reproduce.SIGNAL, reproduce.CONTROL),
        (reproduce.MEM, reproduce.BASE),
        (reproduce.SIGNAL_NO_NORM, reproduce.CONTROL),
    ):
        run = MANIFEST.run(f"checkpoints/{memory}")
        assert run.role in ("memory agent", "ablation") and run.control == f"checkpoints/{control}"
        assert MANIFEST.run(f"checkpoints/{control}").role == "control"


def test_renamed_and_unshipped_bases_are_what_git_history_says():
    import shutil
    import subprocess

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()

    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    if git("rev-parse", "--is-shallow-repository") == "true":
        pytest.skip("a shallow clone")
    for old, new in MANIFEST.moved.items():  # the renamed folder's last model.pt is the run's
        removed = git("rev-list", "-1", "HEAD", "--", f"{old}/{RunDir.MODEL}")
        assert git("rev-parse", f"{removed}^:{old}/{RunDir.MODEL}") == git("hash-object", f"{new}/{RunDir.MODEL}")
    for base in MANIFEST.unshipped:
        assert base.history is not None, base.name
        rev, folder = base.history.split(":", 1)
        meta = json.loads(git("show", f"{rev}:{folder}/{RunDir.META}"))
        assert meta["seed"] == base.seed and base.recipe in meta["command"], base.name


def test_checkpoints_readme_shows_the_manifest():
    readme = (ROOT / "checkpoints" / "README.md").read_text()
    assert runs_table(MANIFEST) in readme
    assert bases_table(MANIFEST) in readme


def test_the_manifest_refuses_names_it_cannot_resolve():
    runs = [
        {
            "path": "checkpoints/a",
            "role": "control",
            "what": "a",
            "recipe": "configs/x.yaml",
            "seeds": [1],
            "base": "checkpoints/gone",
            "read_by": "-",
        }
    ]
    with pytest.raises(ValidationError, match=r"runs\[checkpoints/a\]\.base: 'checkpoints/gone'"):
        Manifest.model_validate({"runs": runs})
    with pytest.raises(ValidationError, match=r"moved\[old\]"):
        Manifest.model_validate({"runs": [{**runs[0], "base": None}], "moved": {"old": "checkpoints/b"}})
    with pytest.raises(ValidationError, match="several seeds need"):
        Manifest.model_validate({"runs": [{**runs[0], "base": None, "seeds": [1, 2]}]})
