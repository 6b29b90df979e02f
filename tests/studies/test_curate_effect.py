"""Curators change behaviour: relabelling entries through the service changes the agent's greedy
choices at the same states, and restoring the labels restores them exactly (real server)."""

from pathlib import Path

import numpy as np
import torch
from helpers import tiny_memory_checkpoint
from typer.testing import CliRunner

from scorecard.cli.main import app
from scorecard.client import MemoryClient

ROOT = Path(__file__).resolve().parents[2]
PROBE = ROOT / "models" / "memory-probe" / "model.pt"


def test_relabelling_changes_the_probe_agents_choices_and_restoring_restores_them(shared_server):
    from scorecard.studies.curate_effect import relabel_effect, retrieved_ids
    from scorecard.studies.decisions import RecordingPolicy
    from scorecard.studies.probe import EVAL_INSTANCES, EVAL_PROBE, fill_buffer, measure
    from scorecard.studies.probe_env import make_probe_vector_env
    from scorecard.trainer.checkpoint import load_agent
    from scorecard.trainer.memory.deploy import MemoryPolicy

    torch.set_num_threads(1)
    agent, cfg, _ = load_agent(PROBE)
    agent.eval()
    instance = EVAL_INSTANCES + 3
    envs = make_probe_vector_env(8, EVAL_PROBE, instance, seed=instance)
    torch.manual_seed(instance)
    with MemoryClient(shared_server.url, actor="curator") as client:
        fill_buffer(agent, cfg, client, "probe", envs, rollouts=1)
        recorder = RecordingPolicy(agent, client, "probe")
        before_return, _ = measure(recorder, envs, 2)
        states = recorder.states()
        ids = retrieved_ids(states, np.ones(len(states), bool))
        effect = relabel_effect(
            agent,
            client,
            "probe",
            states,
            ids,
            -1.0,
            "test: avoid",
            while_relabelled=lambda: measure(MemoryPolicy(agent, client, "probe"), envs, 2),
        )
        histories = [client.get_entry("probe", i).history for i in ids[:5]]
    assert np.array_equal(effect.before, states.actions)  # replaying the states gives the choices taken
    # "Avoid" on the scorecards it retrieved moves the probe agent: some choices at the very
    # same states, and, as one changed choice changes the next states, most of its return.
    changed = float((effect.before != effect.after).mean())
    assert changed > 0.03, changed
    assert before_return > 0.9 and effect.during[0] < before_return - 0.5, (before_return, effect.during)
    assert np.array_equal(effect.restored, effect.before) and effect.logits_restored
    assert effect.labels_restored and len(effect.before_q) == len(ids) > 0
    for history, entry_id in zip(histories, ids):  # both calls in the audit history
        assert [h.new_q for h in history] == [-1.0, effect.before_q[entry_id]]


def test_curate_effect_runs_end_to_end_on_a_navigation_agent(shared_server, tmp_path):
    from scorecard.studies.curate_effect import curate_effect, curate_markdown
    from scorecard.trainer.checkpoint import load_agent
    from scorecard.trainer.memory.runtime import ensure_buffer
    from scorecard.trainer.rundir import RunDir

    ckpt = tiny_memory_checkpoint(tmp_path, sim={"max_steps": 20})
    agent, _, _ = load_agent(ckpt)
    with MemoryClient("memory://") as client:  # a small "trained" buffer beside the checkpoint
        ensure_buffer(client, "t", agent)
        states = torch.randn(24, agent.memory.query_dim)
        client.store(
            "t",
            agent.memory.project(states).detach().numpy(),
            np.arange(24) % 29,
            np.linspace(-1, 1, 24),
            states=states.numpy(),
        )
        client.export_buffer("t", RunDir.of(ckpt).buffer)
    res = curate_effect(str(ckpt), "id", episodes=2, envs=2, memory=shared_server.url, near=50.0)
    d = res["decisions"]
    assert d["recorded"] == sum(r["steps"] for r in res["records"]["before"])  # every decision
    assert d["recorded"] > 0 and d["close_to_people"] > 0 and d["recorded_actions_replayed"] == 1.0
    assert 0 < res["entries"]["relabelled"] <= 24 and res["entries"]["old_q_negative"] < res["entries"]["relabelled"]
    close = res["action_changed"]["close_to_people"]
    assert close["n"] == d["close_to_people"] and 0 <= close["ci95"][0] <= close["rate"] <= close["ci95"][1]
    assert res["restore"] == {
        "actions_equal": True,
        "differing": 0,
        "logits_equal": True,
        "labels_equal": True,
        "episodes_equal": True,
    }
    assert [row["n"] for row in res["downstream"]["paired_relabelled_minus_before"]] == [2, 2, 2, 2]
    assert "close to people |" in curate_markdown(res)


def test_curate_effect_rejects_bad_options(tmp_path):
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"")
    runner = CliRunner()
    res = runner.invoke(app, ["curate-effect", str(ckpt), "--select", "nearest"])
    assert res.exit_code == 2 and "--select" in res.output and "'retrieved'" in res.output
    res = runner.invoke(app, ["curate-effect", str(ckpt), "--q", "-2"])
    assert res.exit_code == 2 and "[-1, 1]" in res.output
    res = runner.invoke(app, ["curate-effect", str(ckpt), "--near", "0"])
    assert res.exit_code == 2 and "--near" in res.output
