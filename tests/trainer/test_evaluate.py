"""Evaluation harness on a handful of real simulator episodes (the suite installs the simulator:
without it these fail at import, never skip)."""

import json

import torch

import scorecard.simulator.vector_env  # noqa: F401  (the real simulator the episodes play in)
from scorecard.trainer.agent import Agent
from scorecard.trainer.checkpoint import save_checkpoint
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.evaluate import evaluate_checkpoint, markdown_table

SMALL_SIM = {"max_steps": 30, "map_size": [8.0, 10.0], "geodesic_range": [2.0, 5.0]}


def test_eval_checkpoint_on_a_handful_of_episodes(tmp_path):
    torch.manual_seed(0)
    cfg = TrainConfig.model_validate({"agent": {"hidden_size": 16}, "env": {"sim": SMALL_SIM}})
    ckpt = save_checkpoint(tmp_path / "model.pt", Agent(cfg.agent), cfg, global_step=0)
    table = evaluate_checkpoint(
        ckpt, "id", num_episodes=4, num_envs=2, deterministic=False, seed=1, out_dir=tmp_path / "eval"
    )
    data = json.loads((tmp_path / "eval" / "id.json").read_text())
    assert data["summary"]["n"] == 4 and len(data["records"]) == 4
    ids = [r["episode_id"] for r in data["records"]]
    assert len(set(ids)) == 4  # every episode of the set played exactly once
    assert all(r["steps"] <= 30 for r in data["records"])
    assert "SR (%)" in table and "#HC" in table
    assert (tmp_path / "eval" / "id.md").read_text() == table
    ends = data["outcomes"]
    assert ends["success"] + ends["failed_stop"] + ends["timed_out"] + ends["other_failures"] == 4
    assert "How the 4 episodes ended" in table

    from typer.testing import CliRunner

    from scorecard.cli.main import app

    res = CliRunner().invoke(app, ["outcomes", str(tmp_path / "eval" / "id.json")])
    assert res.exit_code == 0 and "How the 4 episodes ended" in res.output
    res = CliRunner().invoke(app, ["outcomes", str(tmp_path / "model.pt")])
    assert res.exit_code == 2 and "Invalid value" in res.output  # a usage error, no traceback

    # `compare` pairs the agent with a scripted baseline on the same four episodes.
    res = CliRunner().invoke(
        app,
        [
            "sim",
            "baselines",
            "--set-name",
            "id",
            "--n",
            "4",
            "--num-envs",
            "2",
            "--policies",
            "follower",
            "--records-dir",
            str(tmp_path / "rec"),
        ],
    )
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(
        app,
        [
            "compare",
            str(tmp_path / "eval" / "id.json"),
            str(tmp_path / "rec" / "follower.json"),
            "--metric",
            "success",
            "--metric",
            "human_collisions",
        ],
    )
    assert res.exit_code == 0, res.output
    follower = json.loads((tmp_path / "rec" / "follower.json").read_text())["records"]
    mine = sum(r["human_collisions"] for r in data["records"]) / 4
    theirs = sum(r["human_collisions"] for r in follower) / 4
    assert f"| metric | n | {ckpt.parent.name} | follower |" in res.output  # named by the checkpoint's folder
    assert f"| human_collisions | 4 | {mine:.2f} | {theirs:.2f} | {mine - theirs:+.2f}" in res.output
    moved = tmp_path / "shipped" / "stage9" / "results" / "seed0"  # a run copied elsewhere, results beside it
    moved.mkdir(parents=True)
    (moved.parents[1] / "model.pt").write_bytes(ckpt.read_bytes())
    (moved / "id.json").write_text((tmp_path / "eval" / "id.json").read_text())
    res = CliRunner().invoke(
        app, ["compare", str(moved / "id.json"), str(tmp_path / "rec" / "follower.json"), "--metric", "success"]
    )
    assert res.exit_code == 0 and "| metric | n | stage9 | follower |" in res.output, res.output
    res = CliRunner().invoke(
        app,
        [
            "compare",
            str(tmp_path / "eval" / "id.json"),
            str(tmp_path / "rec" / "follower.json"),
            "--metric",
            "success",
            "--names",
            "agent, scripted",
            "--by-outcome",
        ],
    )
    assert res.exit_code == 0 and "| metric | n | agent | scripted |" in res.output, res.output
    assert "| success: episodes where | n | agent | scripted |" in res.output
    # --also averages FIRST over runs (here the same run twice: the same means), not with --by-outcome.
    res = CliRunner().invoke(
        app,
        [
            "compare",
            str(tmp_path / "eval" / "id.json"),
            str(tmp_path / "rec" / "follower.json"),
            "--metric",
            "human_collisions",
            "--also",
            str(tmp_path / "eval" / "id.json"),
        ],
    )
    assert res.exit_code == 0 and f"| {ckpt.parent.name} (mean of 2 runs) | follower |" in res.output, res.output
    assert f"| human_collisions | 4 | {mine:.2f} | {theirs:.2f} | {mine - theirs:+.2f}" in res.output
    res = CliRunner().invoke(
        app,
        [
            "compare",
            str(tmp_path / "eval" / "id.json"),
            str(tmp_path / "rec" / "follower.json"),
            "--also",
            str(tmp_path / "eval" / "id.json"),
            "--by-outcome",
        ],
    )
    assert res.exit_code == 2 and "Invalid value for --by-outcome" in res.output
    res = CliRunner().invoke(
        app,
        ["compare", str(tmp_path / "eval" / "id.json"), str(tmp_path / "rec" / "follower.json"), "--names", "agent"],
    )
    assert res.exit_code == 2 and "two comma-separated names" in res.output
    res = CliRunner().invoke(app, ["compare", str(tmp_path / "eval" / "id.json"), str(tmp_path / "model.pt")])
    assert res.exit_code == 2 and "Invalid value for SECOND" in res.output
    (tmp_path / "three.json").write_text(json.dumps(dict(data, records=data["records"][:3])))
    res = CliRunner().invoke(app, ["compare", str(tmp_path / "three.json"), str(tmp_path / "rec" / "follower.json")])
    assert res.exit_code == 2 and "different episodes" in res.output

    # The standard set ignores the checkpoint's short pairs (2-5 m); --set-sampling config uses them.
    assert data["set_sampling"] == "standard"
    res = CliRunner().invoke(
        app,
        [
            "eval",
            str(ckpt),
            "-e",
            "id",
            "--episodes",
            "4",
            "--envs",
            "2",
            "--set-sampling",
            "config",
            "--out",
            str(tmp_path / "own"),
        ],
    )
    assert res.exit_code == 0, res.output
    own = json.loads((tmp_path / "own" / "id.json").read_text())
    assert own["set_sampling"] == "config"
    assert all(r["geodesic_start_distance"] <= 5.0 + 0.2 for r in own["records"])
    assert [r["geodesic_start_distance"] for r in own["records"]] != [
        r["geodesic_start_distance"] for r in data["records"]
    ]
    res = CliRunner().invoke(app, ["eval", str(ckpt), "--set-sampling", "mine"])
    assert res.exit_code == 2 and "--set-sampling" in res.output and "'config'" in res.output

    # --set-seed draws another list of the same set; 0 is the standard list, as before.
    assert data["set_seed"] == 0
    res = CliRunner().invoke(
        app,
        [
            "eval",
            str(ckpt),
            "-e",
            "id",
            "--episodes",
            "2",
            "--envs",
            "2",
            "--set-seed",
            "1",
            "--out",
            str(tmp_path / "set1"),
        ],
    )
    assert res.exit_code == 0, res.output
    other = json.loads((tmp_path / "set1" / "id.json").read_text())
    assert other["set_seed"] == 1 and other["summary"]["n"] == 2
    assert {r["episode_id"] for r in other["records"]}.isdisjoint(ids)
    assert sorted(r["geodesic_start_distance"] for r in other["records"]) != sorted(
        r["geodesic_start_distance"] for r in data["records"][:2]
    )  # other maps and pairs
    res = CliRunner().invoke(
        app,
        [
            "eval",
            str(ckpt),
            "-e",
            "id",
            "--episodes",
            "2",
            "--envs",
            "2",
            "--set-seed",
            "0",
            "--out",
            str(tmp_path / "set0"),
        ],
    )
    assert res.exit_code == 0, res.output
    again = json.loads((tmp_path / "set0" / "id.json").read_text())
    first = {r["episode_id"]: r["geodesic_start_distance"] for r in data["records"]}
    assert {r["episode_id"]: r["geodesic_start_distance"] for r in again["records"]} == {
        k: first[k] for k in sorted(first)[:2]
    }
    res = CliRunner().invoke(app, ["eval", str(ckpt), "--set-seed", "-1"])
    assert res.exit_code == 2 and "--set-seed" in res.output


def test_eval_plays_a_memory_agent_in_its_setting_and_refuses_what_cannot_run(tmp_path):
    import pytest
    from helpers import tiny_memory_checkpoint
    from typer.testing import CliRunner

    from scorecard.cli.main import app
    from scorecard.trainer.memory.evaluate import EvalOptionError, evaluate

    cfg = TrainConfig.model_validate({"agent": {"hidden_size": 16}, "env": {"sim": SMALL_SIM}})
    plain = save_checkpoint(tmp_path / "plain" / "model.pt", Agent(cfg.agent), cfg, global_step=0)
    mem = tiny_memory_checkpoint(tmp_path, sim=SMALL_SIM)
    table = evaluate(mem, "id", episodes=2, envs=2, setting="online", out_dir=tmp_path / "out")
    data = json.loads((tmp_path / "out" / "id-online.json").read_text())
    assert data["job"]["setting"] == "online" and data["summary"]["n"] == 2
    assert "mem@id:online" in table and (tmp_path / "out" / "id-online.md").read_text() == table
    # Refused before anything plays or connects to Ray; the CLI names the option.
    for ckpt, kwargs, option, words in (
        (plain, {"setting": "online"}, "setting", "has no memory"),
        (mem, {"standard_set": False}, "set_sampling", "standard sets only"),
        (mem, {"setting": "both", "ray": "local"}, "ray", "it is a fleet"),
        (plain, {"set_seed": 1, "ray": "local"}, "set_seed", "standard episode list only"),
    ):
        with pytest.raises(EvalOptionError, match=words) as err:
            evaluate(ckpt, "id", episodes=2, out_dir=tmp_path / "never", **kwargs)
        assert err.value.option == option
    assert not (tmp_path / "never").exists()
    res = CliRunner().invoke(app, ["eval", str(plain), "--setting", "online"])
    assert res.exit_code == 2 and "--setting" in res.output


def test_markdown_table_layout():
    s = {
        "n": 10,
        "success": {"mean": 0.5, "ci95": (0.2, 0.8)},
        "spl": {"mean": 0.4, "ci95": (0.1, 0.6)},
        "sct": {"mean": 0.3, "ci95": (0.1, 0.5)},
        "human_collisions": {"mean": 2.0, "ci95": (1.0, 3.0)},
        "env_collisions": {"mean": 1.0, "ci95": (0.5, 1.5)},
    }
    t = markdown_table({"a": s, "b": s}, blank={"a": {"human_collisions"}})
    rows = t.strip().splitlines()
    assert rows[2] == "| SR (%) ↑ | 50.00 [20.00, 80.00] | 50.00 [20.00, 80.00] |"
    assert rows[5].startswith("| #HC ↓ | n.a. | 2.00")
    assert rows[-1] == "| episodes | 10 | 10 |"


def test_table_one_and_gif(tmp_path):
    from scorecard.trainer.evaluate import AgentPolicy, render_gifs, table_one

    cfg = TrainConfig.model_validate({"agent": {"hidden_size": 16}, "env": {"sim": SMALL_SIM}})
    agent = Agent(cfg.agent)
    ckpt = save_checkpoint(tmp_path / "model.pt", agent, cfg, global_step=0)
    table = table_one(ckpt, num_episodes=2, num_envs=2, out_dir=tmp_path / "t1")
    head = table.splitlines()[2]
    assert "agent, eval w/o crowd" in head and "follower, w/ crowd" in head
    assert (tmp_path / "t1" / "table1.json").exists()
    gifs = render_gifs(AgentPolicy(agent), "nocrowd", 1, SMALL_SIM, tmp_path / "gifs")
    assert len(gifs) == 1 and gifs[0].stat().st_size > 0
