"""`scorecard fleet compare`: shared buffer, own buffers and no online memory on the same
episodes, against a real memory service on loopback (a tiny untrained agent, short episodes)."""

import json

from helpers import tiny_memory_checkpoint
from typer.testing import CliRunner

from scorecard.cli.main import app


def test_three_arms_play_the_same_episodes_and_only_the_shared_buffer_mixes_robots(server, tmp_path):
    from scorecard.simulator import get_episode_set
    from scorecard.simulator.metrics import wilson
    from scorecard.studies.fleet_compare import run_fleet_compare
    from scorecard.studies.fleet_report import write_report
    from scorecard.trainer.envs import sim_config

    ckpt = tiny_memory_checkpoint(tmp_path, sim={"max_steps": 30})
    ended = []
    res = run_fleet_compare(
        str(ckpt),
        robots=2,
        episodes=4,
        episode_set="ood",
        memory=server.url,
        envs=1,
        block=2,
        processes=False,  # robots: threads, own clients
        on_arm=ended.append,
    )
    assert ended == ["shared", "own", "none"]
    expected = [e.episode_id for e in get_episode_set("ood", 4, 0, sim_config({"max_steps": 30}))]
    assert res["episode_ids"] == expected
    for arm in ("shared", "own", "none"):
        assert [r["episode_id"] for r in res["records"][arm]] == expected, arm
    assert res["setup"]["control"] == "context0" and res["setup"]["memory_kind"] == "http"
    # Shared: one buffer on the service holding both robots' entries, read by both.
    shared = res["memory"]["shared"]
    robots = shared["robots"]
    assert shared["buffer"]["by_agent"] == {r: robots[r]["online_stored"] for r in ("robot-0", "robot-1")}
    assert all(robots[r]["online_stored"] > 0 for r in robots)
    assert shared["buffer"]["size"] == sum(v["online_stored"] for v in robots.values())
    # Own: each robot's buffer holds its own entries only.
    for stats in res["memory"]["own"]["robots"].values():
        assert stats["online_stored"] > 0 and stats["buffer_size"] == stats["online_stored"]
    assert all(not s for s in res["memory"]["none"]["robots"].values())  # no buffer at all
    # The curve: blocks of 2 episodes in set order, Wilson intervals for success.
    for arm, points in res["curve"].items():
        assert [(p["first"], p["last"], p["n"]) for p in points] == [(0, 1, 2), (2, 3, 2)]
        wins = sum(r["success"] for r in res["records"][arm][:2])
        assert points[0]["success"]["ci95"] == wilson(wins, 2)
        hc = [r["human_collisions"] for r in res["records"][arm][2:]]
        assert points[1]["human_collisions"]["mean"] == sum(hc) / 2
    assert set(res["paired"]) == {"shared-own", "shared-none", "own-none"}
    assert all(row["n"] == 4 for rows in res["paired"].values() for row in rows)
    paths = write_report(res, tmp_path / "out")
    assert paths["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(paths["json"].read_text())["episode_ids"] == expected
    text = paths["md"].read_text()
    assert "| 0-1 | 2 |" in text and "shared buffer - own buffers" in text
    _pool_with_a_second_run(paths["json"], tmp_path)


def _pool_with_a_second_run(saved, tmp_path):
    """`fleet pool`: the saved run and a second one (its no-memory arm failing every episode,
    gzipped) pooled: pairs within each run, blocks over both, and other episodes refused."""
    import copy
    import gzip

    first = json.loads(saved.read_text())
    second = copy.deepcopy(first)
    for rec in second["records"]["none"]:
        rec["success"] = False
    (tmp_path / "second.json.gz").write_bytes(gzip.compress(json.dumps(second).encode()))
    runner = CliRunner()
    res = runner.invoke(
        app, ["fleet", "pool", str(saved), str(tmp_path / "second.json.gz"), "--out", str(tmp_path / "pooled")]
    )
    assert res.exit_code == 0, res.output
    pooled = json.loads((tmp_path / "pooled" / "fleet_compare_pooled.json").read_text())
    row = next(r for r in pooled["paired"]["shared-none"] if r["metric"] == "success")
    shared = [float(r["success"]) for r in first["records"]["shared"]]
    none = [float(r["success"]) for r in first["records"]["none"]]
    assert row["n"] == 8
    assert row["a_mean"] == sum(shared) / 4
    assert row["b_mean"] == sum(none) / 8  # the second run's arm adds 4 failures
    assert [(p["first"], p["last"], p["n"]) for p in pooled["curve"]["shared"]] == [(0, 1, 4), (2, 3, 4)]
    assert "Pooled over 2 runs" in (tmp_path / "pooled" / "fleet_compare_pooled.md").read_text()
    other = copy.deepcopy(first)
    other["episode_ids"] = other["episode_ids"][::-1]
    (tmp_path / "other.json").write_text(json.dumps(other))
    res = runner.invoke(app, ["fleet", "pool", str(saved), str(tmp_path / "other.json")])
    assert res.exit_code == 2 and "played other episodes" in res.output
    res = runner.invoke(app, ["fleet", "pool", str(saved), str(saved), "--ray", "local"])  # plays nothing
    assert res.exit_code == 2 and "No such option" in res.output


def test_fleet_compare_options_are_checked_before_anything_runs(tmp_path):
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"")
    runner = CliRunner()
    res = runner.invoke(app, ["fleet", "run", str(ckpt), "--block", "4"])
    assert res.exit_code == 2 and "No such option" in res.output
    res = runner.invoke(app, ["fleet", "compare", str(ckpt), "--control", "baseline"])
    assert res.exit_code == 2 and "--control" in res.output and "'context0'" in res.output
    res = runner.invoke(app, ["fleet", "compare", str(ckpt), "--agents", "4", "--episodes", "3"])
    assert res.exit_code == 2 and "each of 4 agents" in res.output
