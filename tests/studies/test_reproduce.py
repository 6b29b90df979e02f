"""`scorecard reproduce` (src/scorecard/studies/reproduce.py): the quick mode's tables, plots and
latency on tiny checkpoints, the plan of the tables asked for, and the seed-level comparison
on the committed Table II records."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import TINY_AGENT, tiny_memory_checkpoint

from scorecard.client import MemoryClient
from scorecard.trainer.agent import Agent

SHORT = {"max_steps": 30}  # episodes of the real simulator cut short: the agents never STOP


def test_reproduce_quick_writes_tables_plots_and_latency(tmp_path):
    from scorecard.studies.reproduce import reproduce
    from scorecard.trainer.checkpoint import load_agent, save_checkpoint
    from scorecard.trainer.memory.runtime import ensure_buffer
    from scorecard.trainer.rundir import RunDir

    root = tmp_path / "checkpoints"
    mem_ckpt = tiny_memory_checkpoint(tmp_path, TINY_AGENT, SHORT)
    (root / "memory_signal" / "seed1").mkdir(parents=True)
    mem_ckpt.rename(root / "memory_signal" / "seed1" / "model.pt")
    agent, cfg, ckpt = load_agent(root / "memory_signal" / "seed1" / "model.pt")
    with MemoryClient("memory://") as client:  # a small "trained" buffer
        ensure_buffer(client, "t", agent)
        states = torch.randn(20, agent.memory.query_dim)
        client.store(
            "t",
            agent.memory.project(states).detach().numpy(),
            np.arange(20) % 29,
            np.linspace(-1, 1, 20),
            states=states.numpy(),
        )
        client.export_buffer("t", RunDir(root / "memory_signal" / "seed1").buffer)
    base_cfg = cfg.model_copy(deep=True)
    base_cfg.memory.enabled = False
    base_cfg.agent.extra_features = 0
    save_checkpoint(
        root / "continue_teacher" / "seed1" / "model.pt", Agent(base_cfg.agent), base_cfg, 0, extra=ckpt["extra"]
    )
    probe = tmp_path / "memory-probe" / "model.pt"
    probe.parent.mkdir()
    shutil.copy(Path(__file__).resolve().parents[2] / "models" / "memory-probe" / "model.pt", probe)
    tables = reproduce(
        "quick",
        tmp_path / "out",
        memory="memory://",
        episodes=2,
        workers=2,
        checkpoints=root,
        progress=False,
        echo=lambda *_: None,
        influence_episodes=2,
        probe_instances=2,
        probe=probe,
    )
    assert set(tables) == {"table2", "table3", "latency", "influence", "probe"}
    assert "over 2 fresh instances" in tables["probe"]
    assert "## The memory probe" in (tmp_path / "out" / "README.md").read_text()
    assert "| memory_signal/seed1 |" in tables["influence"]
    for name in (
        "table2.md",
        "table3.md",
        "table2.png",
        "table3.png",
        "latency.md",
        "influence.md",
        "results.json",
        "README.md",
    ):
        assert (tmp_path / "out" / name).exists(), name
    assert "| metric | baseline | context = 0 | context = m_hat (trained buffer) |" in tables["table2"]
    assert "| episodes | 2 | 2 | 2 | 2 |" in tables["table3"]
    # Paired, seed-matched on the same episodes; every cell's records are kept for compare.
    assert "Paired, online buffer minus trained buffer (seeds [1] matched" in tables["table3"]
    assert "| success | 2 |" in tables["table2"]
    kept = json.loads((tmp_path / "out" / "records" / "table3" / "online_buffer-seed1.json").read_text())
    assert kept["job"]["setting"] == "online" and len(kept["records"]) == 2
    assert "Failed episodes: baseline: " in tables["table3"] and "out of decisions" in tables["table3"]
    assert "scorecard reproduce --mode quick --episodes 2 --out " in (tmp_path / "out" / "README.md").read_text()
    assert "| 4096 |" in tables["latency"]
    # --resume keeps every evaluation the first run left, and builds the same tables from them.
    said: list[str] = []
    again = reproduce(
        "quick",
        tmp_path / "out",
        memory="memory://",
        episodes=2,
        checkpoints=root,
        progress=False,
        echo=said.append,
        influence_episodes=2,
        resume=True,
        probe=None,
    )  # the probe table was checked above
    assert "7 evaluations (7 table cells), 7 kept from an earlier run" in said[0]
    assert again["table2"] == tables["table2"] and again["table3"] == tables["table3"]
    with pytest.raises(FileNotFoundError, match="missing checkpoints"):
        reproduce(
            "quick",
            tmp_path / "out2",
            memory="memory://",
            checkpoints=tmp_path / "none",
            progress=False,
            echo=lambda *_: None,
        )


def test_reproduce_plans_only_the_tables_asked_for():
    from scorecard.studies.reproduce import plan

    planned = plan("full", 3, None, "memory://", tables=("table3", "table5", "table4"))
    assert {t.name for t, *_ in planned} == {"table3", "table5", "table4"}
    assert {s for t, _, s, _ in planned if t.name != "table4"} == {1, 2, 3}
    assert {s for t, _, s, _ in planned if t.name == "table4"} == {1}  # one seed per ablation
    assert all(
        "memory_signal/" in j.checkpoint or "continue_teacher/" in j.checkpoint
        for t, *_, j in planned
        if t.name in ("table3", "table5")
    )  # the headline agents
    # Every table reads a folder that ships under checkpoints/.
    root = Path(__file__).resolve().parents[2]
    assert all((root / j.checkpoint).exists() for *_, j in plan("full", 3, None, "memory://"))
    with pytest.raises(ValueError, match="unknown tables"):
        plan("full", 3, None, "memory://", tables=("table9",))


def test_reproduce_tables_of_several_seeds_add_the_seed_level_comparison():
    """On the committed Table II records of two seeds: the paired table pools the seeds, the
    seed-level table gives each seed's own difference, which is that seed's paired difference."""
    import json
    from pathlib import Path

    from scorecard.simulator.metrics import paired_difference
    from scorecard.studies.reproduce import TABLES, paired_text
    from scorecard.trainer.evaluate import episode_records

    root = Path(__file__).resolve().parents[2] / "results" / "memory_signal" / "records" / "table2"
    table = next(t for t in TABLES if t.name == "table2")
    slugs = {"baseline": "baseline", "context = 0": "context___0"}
    columns = {c.label: c for c in table.columns}
    rows = [
        (columns[label], s, json.loads((root / f"{slug}-seed{s}.json").read_text()))
        for label, slug in slugs.items()
        for s in (1, 2)
    ]
    text = paired_text(table, rows)
    assert "Over seeds and episodes, context = 0 minus baseline" in text
    by = {(c.label, s): r["records"] for c, s, r in rows}
    seed2 = paired_difference(episode_records(by[("context = 0", 2)]), episode_records(by[("baseline", 2)]), "success")[
        "diff_mean"
    ]
    assert f"2: {seed2 * 100:+.2f} [" in text
    assert "| success | 2 x 100 |" in text
