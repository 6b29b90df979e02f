"""`scorecard models`: the release models under models/, their cards, and the defaults that use them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from scorecard.cli.main import app
from scorecard.cli.models import (
    DEFAULT_CHECKPOINT,
    DEFAULT_MEMORY_AGENT,
    DEFAULT_MODEL,
    SITE_MEMORY_AGENT,
    card_metrics,
    find_model,
    model_path,
    record_metrics,
    records_table,
    release_models,
)
from scorecard.trainer.rundir import RunDir

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "models"
RELEASES = sorted(d.name for d in MODELS.iterdir() if d.is_dir())


def probe_results(path: Path) -> tuple[dict[str, Any], str, list[str]]:
    """What the probe agent's card must say, from the probe study's record of the run: the metrics
    block (scores to 3 decimals), the headline (2 decimals) and the rows of the results table
    (embedded and over HTTP)."""
    run = json.loads(path.read_text())
    embedded, http = run["scores"]["embedded"], run["scores"]["http"]
    figures = {
        "instances": embedded["instances"],
        "memory": round(embedded["memory"]["mean"], 3),
        "context0": round(embedded["context0"]["mean"], 3),
        "labels_shuffled": round(embedded["shuffled"]["mean"], 3),
        "memory_over_http": round(http["memory"]["mean"], 3),
        "input_share": round(embedded["usage"]["input_share"], 3),
        "greedy_actions_changed_by_m_hat": round(embedded["usage"]["greedy_action_changed"], 3),
    }
    headline = (
        f"probe: {embedded['memory']['mean']:.2f} of the optimal return, "
        f"{embedded['context0']['mean']:.2f} with m_hat zeroed"
    )
    rows = [
        f"| {label} | {embedded[mode]['mean']:.3f} | {http[mode]['mean']:.3f} |"
        for label, mode in (
            ("with its memory", "memory"),
            ("m_hat zeroed (context = 0)", "context0"),
            ("labels shuffled by a curator", "shuffled"),
        )
    ]
    return figures, headline, rows


SITE_ARMS = (
    ("shared", "shared buffer"),
    ("own", "own buffer per robot"),
    ("context0", "context = 0"),
    ("control", "control (no memory)"),
)


def site_results(path: Path) -> tuple[dict[str, Any], str, list[str]]:
    """What the site-memory agent's card must say, from its deployment figures (rounds 3 on,
    `studies/site_memory.py ship`): SR %, human and glass collisions per arm, and the paired
    shared - context = 0 differences."""
    run = json.loads(path.read_text())
    arms, paired = run["arms"], run["paired"]["shared-context0"]
    figures = {
        "episode_set": run["episode_set"],
        "sites": run["deployments"],
        "from_round": run["from_round"],
        **{f"{arm}_SR": round(arms[arm]["success"] * 100, 1) for arm, _ in SITE_ARMS},
        **{f"{arm}_HC": round(arms[arm]["human_collisions"], 2) for arm, _ in SITE_ARMS},
        "shared_minus_context0_SR": round(paired["success"]["diff_mean"] * 100, 1),
        "shared_minus_context0_HC": round(paired["human_collisions"]["diff_mean"], 2),
    }
    headline = (
        f"{run['episode_set']} rounds {run['from_round']}+: SR {figures['shared_SR']:.1f} with the shared "
        f"buffer, {figures['context0_SR']:.1f} with context = 0"
    )
    rows = [
        f"| {label} | {arms[arm]['n']} | {arms[arm]['success'] * 100:.1f} | {arms[arm]['human_collisions']:.2f} | "
        f"{arms[arm]['glass_collisions']:.2f} |"
        for arm, label in SITE_ARMS
    ]
    return figures, headline, rows


# A memory agent's metrics block -> what its card must say, from results/<block>.json.
MEMORY_RESULTS = {"probe": probe_results, "site": site_results}


def invoke(*args: str):
    return CliRunner().invoke(app, ["models", *args])


def test_models_lists_every_release_with_its_observation_and_headline():
    res = invoke("--root", str(MODELS))
    assert res.exit_code == 0, res.output
    assert DEFAULT_MODEL in RELEASES and len(RELEASES) >= 3
    for model in release_models(MODELS):
        row = next(line for line in res.output.splitlines() if f" {model.name} " in line)
        assert model.card["observation"] in row and model.card["headline"][:20] in row, row
    assert f"{DEFAULT_MODEL} (default)" in res.output


def test_models_show_prints_the_card_and_a_bad_name_is_a_usage_error():
    res = invoke("show", DEFAULT_MODEL, "--root", str(MODELS))
    assert res.exit_code == 0, res.output
    assert res.output == (MODELS / DEFAULT_MODEL / "README.md").read_text() + "\n"
    assert res.output.startswith("---\nname: navigator\n") and "observation: paper-faithful" in res.output
    res = invoke("show", "navigatr", "--root", str(MODELS))
    assert res.exit_code == 2
    assert "no release model 'navigatr'" in res.output and DEFAULT_MODEL in res.output
    res = invoke("--root", str(ROOT / "no-such-folder"))
    assert res.exit_code == 2 and "no release models folder" in res.output


def test_a_card_without_front_matter_is_refused(tmp_path):
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "README.md").write_text("# broken\n\nno front matter\n")
    res = invoke("--root", str(tmp_path))
    assert res.exit_code == 2 and "does not start with a YAML front matter" in res.output
    (tmp_path / "broken" / "README.md").write_text("---\nname: other\nobservation: paper-faithful\n---\n")
    res = invoke("show", "broken", "--root", str(tmp_path))
    assert res.exit_code == 2 and "must be the folder's" in res.output


@pytest.mark.parametrize("name", RELEASES)
def test_release_folder_is_complete_and_its_card_matches_its_results(name: str):
    model = find_model(name, MODELS)
    assert RunDir(model.folder).card.is_file()
    # The run's files: in the release folder, or in the run folder its card names as weights
    # (never both: one copy in the tree).
    run = model.run
    for part in (run.model, run.config, run.meta):
        assert part.is_file(), part
    if run.path != model.folder:
        assert "weights" in model.card and run.path.is_relative_to(ROOT / "checkpoints")
        assert not any((model.folder / name).exists() for name in (*RunDir.SHIPPED, RunDir.BUFFER))
    config = yaml.safe_load(run.config.read_text())
    assert run.buffer.is_file() == bool(config["memory"]["enabled"])
    for key in ("task", "config", "steps", "wall_time_min", "base_model", "headline"):
        assert model.card.get(key) not in (None, ""), key
    assert (ROOT / model.card["config"]).is_file()
    for heading in ("## What it is for", "## How it was trained", "## How it was evaluated", "## Results", "## Limits"):
        assert heading in model.text, heading
    if "records" in model.card:
        # A memory agent scored in the memory tables: its metrics are its cells of them, read
        # from the per-episode records the card names; the memory and context = 0 arms are
        # this model's weights, the control another run's.
        block = record_metrics(model.card["records"], ROOT)
        assert model.card["metrics"] == block
        for arm, seeds in model.card["records"].items():
            for sets in seeds.values():
                for file in sets.values():
                    played = ROOT / json.loads((ROOT / file).read_text())["job"]["checkpoint"]
                    assert (played == model.checkpoint) == (arm != "control"), (arm, file)
        assert {"set_seed_0", "set_seed_1"} <= set(block["memory"])  # no headline rests on one list
        assert model.card["headline"] == f"SR {block['memory']['set_seed_0']['id']['SR']} on id"
        assert records_table(block) in model.text
        return
    if config["memory"]["enabled"]:
        # Memory agents are scored on their own task: each block of the card's metrics is read
        # from results/<block>.json, and the front matter, headline and results table say what
        # that file says.
        blocks = model.card.get("metrics") or {}
        assert blocks, f"{name}: the card of a memory agent lists no metrics"
        for block, figures in blocks.items():
            assert block in MEMORY_RESULTS, f"{name}: no check reads metrics block {block!r} from results"
            expected, headline, rows = MEMORY_RESULTS[block](model.folder / "results" / f"{block}.json")
            assert figures == expected, block
            assert model.card["headline"] == headline
            for row in rows:
                assert row in model.text.splitlines(), row
        return
    # Every figure in the front matter is what the committed results files say.
    assert model.card["metrics"] == card_metrics(model.folder / "results")
    assert {"id", "ood"} <= set(model.card["metrics"]["set_seed_0"])
    assert {"id", "ood"} <= set(model.card["metrics"]["set_seed_1"])  # no headline rests on one list
    for path in (model.folder / "results").glob("seed*/*.json"):
        data = json.loads(path.read_text())
        assert data.get("set_seed", 0) == int(path.parent.name.removeprefix("seed")), path
        assert data["episode_set"] == path.stem and data["set_sampling"] == "standard"
    assert model.card["headline"].endswith(model.card["metrics"]["set_seed_0"]["id"]["SR"] + " on id")


def test_defaults_name_the_release_models():
    import typer

    # Each default is a release model's weights.
    assert ROOT / DEFAULT_CHECKPOINT == model_path(DEFAULT_MODEL, MODELS)
    assert ROOT / DEFAULT_MEMORY_AGENT == model_path("navigator-memory", MODELS)
    assert ROOT / SITE_MEMORY_AGENT == model_path("site-memory", MODELS)
    for path in (DEFAULT_CHECKPOINT, DEFAULT_MEMORY_AGENT, SITE_MEMORY_AGENT):
        assert (ROOT / path).is_file(), path
    # Every checkpoint a command takes by default is one of the three, and the right one.
    expected = {
        ("eval", "checkpoint"): DEFAULT_CHECKPOINT,
        ("table1", "checkpoint"): DEFAULT_CHECKPOINT,
        ("demo", "checkpoint"): DEFAULT_MEMORY_AGENT,
        ("demo", "site_checkpoint"): SITE_MEMORY_AGENT,
        ("fleet run", "checkpoint"): DEFAULT_MEMORY_AGENT,
        ("fleet compare", "checkpoint"): DEFAULT_MEMORY_AGENT,
        ("curate-effect", "checkpoint"): DEFAULT_MEMORY_AGENT,
    }
    found = {}

    def walk(command, words):
        for name, sub in getattr(command, "commands", {}).items():
            walk(sub, [*words, name])
        for param in getattr(command, "params", []):
            if isinstance(param.default, Path) and param.default.name == "model.pt":
                found[(" ".join(words), param.name)] = param.default

    walk(typer.main.get_command(app), [])
    assert found == expected
    listed = invoke("--root", str(MODELS)).output
    assert all(str(path) in listed for path in expected.values())


def test_models_runs_prints_the_manifest_and_refuses_a_bad_one(tmp_path):
    from scorecard.trainer.manifest import bases_table, load_manifest, runs_table

    manifest = ROOT / "checkpoints" / "manifest.yaml"
    res = invoke("runs", "--manifest", str(manifest))
    assert res.exit_code == 0, res.output
    loaded = load_manifest(manifest)
    assert res.output == runs_table(loaded) + "\n" + bases_table(loaded)
    bad = tmp_path / "manifest.yaml"
    bad.write_text("runs:\n  - path: checkpoints/x\n    role: teacher\n")
    res = invoke("runs", "--manifest", str(bad))
    assert res.exit_code == 2 and "role" in res.output
