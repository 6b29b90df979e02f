"""Site memory in the trainer: positions stored with entries, retrieval within a radius, one
region of the position frame per training world and map, deployments round by round."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import TINY_AGENT, memory_agent, tiny_memory_checkpoint

from scorecard.client import MemoryClient
from scorecard.trainer.memory.runtime import SiteRegions, TrainingMemory, entries_from_retrieval
from scorecard.trainer.memory.site_deploy import SiteJob, run_site_job
from scorecard.trainer.rollout import RolloutStorage


def storage(num_steps: int = 4, num_envs: int = 3) -> RolloutStorage:
    shapes = {"site_pose": ((4,), torch.float32)}
    return RolloutStorage(num_steps, num_envs, shapes, hidden_size=16, history=6)


def test_regions_follow_each_worlds_maps():
    st = storage()
    regions = SiteRegions(map_repeat=2)
    regions.attach(st)
    starts = [[1, 1, 1], [0, 1, 0], [1, 0, 0], [0, 1, 1]]  # world 1 starts a 3rd episode at t = 3
    for t, row in enumerate(starts):
        st.episode_starts[t] = torch.tensor(row, dtype=torch.bool)
        regions.step(st, t)
    blocks = st.aux[SiteRegions.AUX] % 100_000
    worlds = st.aux[SiteRegions.AUX] // 100_000
    assert worlds.tolist() == [[0, 1, 2]] * 4
    # episodes 1-2 on a world's first map, episode 3 on its second
    assert blocks[:, 1].tolist() == [0, 0, 0, 1] and blocks[:, 0].tolist() == [0, 0, 0, 0]
    placed = regions.place(np.zeros((3, 2)))
    gaps = np.diff(placed[:, 0])
    assert (gaps >= SiteRegions.SPACING).all() and (placed[:, 1] == 0).all()


def test_bootstrap_rows_are_the_truncated_worlds():
    st = storage()
    regions = SiteRegions(map_repeat=1)
    regions.attach(st)
    st.episode_starts[0] = torch.tensor([True, True, True])
    regions.step(st, 0)
    st.truncated[0] = torch.tensor([False, True, True])
    st.terminated[0] = torch.tensor([False, False, True])  # ended at the goal: no bootstrap
    assert regions.of_bootstrap(st, 1).tolist() == [regions.current()[1]]
    assert regions.of_bootstrap(st, 3).tolist() == regions.current().tolist()
    with pytest.raises(RuntimeError, match="2 rows, but 1 worlds"):
        regions.of_bootstrap(st, 2)


def test_site_memory_needs_repeated_maps():
    with MemoryClient("memory://") as client:
        with pytest.raises(ValueError, match="env.sim.map_repeat"):
            TrainingMemory(memory_agent(site_radius=2.0), client, "b")
        assert TrainingMemory(memory_agent(site_radius=2.0), client, "b", map_repeat=3).regions is not None


def test_short_rows_of_a_near_query_are_masked():
    agent = memory_agent()
    heads = agent.memory
    with MemoryClient("memory://") as client:
        client.create_buffer("b", dim=heads.cfg.proj_dim, num_actions=29, state_dim=heads.query_dim)
        states = torch.randn(6, heads.query_dim)
        client.store(
            "b",
            heads.project(states).detach().numpy(),
            np.arange(6),
            np.zeros(6),
            states=states.numpy(),
            positions=[[0, 0], [0, 1], [0, 2], [10, 0], [10, 1], [50, 50]],
        )
        q = heads.project(torch.randn(3, heads.query_dim)).detach().numpy()
        r = client.query("b", q, k=5, include_states=True, near=[[0, 0], [10, 0], [90, 90]], radius=1.5)
    assert r.found.tolist() == [2, 2, 0]
    st, actions, qv, valid = entries_from_retrieval(r, 5, heads.query_dim)
    assert valid.sum(1).tolist() == [2, 2, 0]
    assert set(actions[0][valid[0]].tolist()) == {0, 1} and set(actions[1][valid[1]].tolist()) == {3, 4}
    # masked entries give no weight to m_hat: a row that found nothing reads the empty buffer's m_hat
    feats = torch.randn(3, heads.query_dim)
    m_hat, alpha = heads.pooled_from_entries(feats, st, actions, qv, valid)
    assert torch.all(alpha[~valid] == 0) and torch.count_nonzero(m_hat[2]) == 0


def test_a_deployment_plays_rounds_and_fills_site_buffers(tmp_path):
    ckpt = str(tiny_memory_checkpoint(tmp_path, sim={"max_steps": 25}))
    out = {}
    for arm in ("shared", "own", "context0"):
        out[arm] = run_site_job(
            SiteJob(checkpoint=ckpt, arm=arm, episode_set="site-ood", deployments=1, site_radius=2.0, keep_entries=True)
        )
    ids = [r["episode_id"] for r in out["shared"]["records"]]
    assert len(ids) == 24 and len(set(ids)) == 24
    for arm in ("own", "context0"):  # same episodes, same order
        assert [r["episode_id"] for r in out[arm]["records"]] == ids
    rounds = [(r["round"], r["robot"]) for r in out["shared"]["records"]]
    assert sorted(rounds) == [(k, j) for k in range(1, 7) for j in range(4)]
    shared, own = out["shared"]["entries"], out["own"]["entries"]
    assert shared and own and not out["context0"]["entries"]
    pos = np.array([e["position"] for e in shared])
    assert (pos > 0).all() and (pos < 31).all()  # map-frame metres
    assert {e["agent"] for e in shared} == {f"robot-{j}" for j in range(4)}
    with MemoryClient("memory://") as client:  # the job's buffers are gone afterwards
        assert not [b for b in client.list_buffers() if b.name.startswith("site-")]


def test_site_jobs_refuse_sets_without_sites(tmp_path):
    ckpt = str(tiny_memory_checkpoint(tmp_path, sim={"max_steps": 5}))
    with pytest.raises(ValueError, match="site set"):
        run_site_job(SiteJob(checkpoint=ckpt, arm="shared", episode_set="ood", deployments=1))


def test_the_site_demo_prints_rounds_writes_the_figure_and_keeps_the_buffer(tmp_path):
    import io

    from rich.console import Console

    from scorecard.cli.demo import run_site_demo

    ckpt = tiny_memory_checkpoint(tmp_path, sim={"max_steps": 20})
    printed = io.StringIO()
    address = run_site_demo(
        "memory://", ckpt, rounds=2, out=tmp_path / "demo", wait=False, console=Console(file=printed, width=120)
    )
    text = printed.getvalue()
    assert address is None and "played 16 episodes" in text
    assert "shared buffer" in text and "context = 0" in text
    assert (tmp_path / "demo" / "site_demo.png").stat().st_size > 0
    table = (tmp_path / "demo" / "site_demo.md").read_text()
    assert "| 1 (n 4) |" in table and "| 2 (n 4) |" in table
    assert "holds" in text and "labelled bad" in text


def test_scenes_of_a_site_carry_its_doors_and_glass_in_the_robot_frame():
    from scorecard.trainer.memory.scene import SiteGeometry, site_in_robot_frame

    site = SiteGeometry(
        doors=np.array([[3.0, 1.0]]),
        normals=np.array([[0.0, 1.0]]),
        active=np.array([True]),
        glass=np.array([[2.0, 2.0, 2.0, 4.0]]),
    )
    # robot at (2, 1) facing +y: the door 1 m to its right, the pane from 1 m to 3 m ahead
    got = site_in_robot_frame(site, (2.0, 1.0), (0.0, 1.0))
    door = got["doors"][0]
    assert door["active"] is True
    assert sorted([door["y0"], door["y1"]]) == pytest.approx([-1.5, -0.5])
    assert door["x0"] == pytest.approx(0.0) and door["x1"] == pytest.approx(0.0)
    pane = got["glass"][0]
    assert (pane["x0"], pane["y0"], pane["x1"], pane["y1"]) == pytest.approx((1.0, 0.0, 3.0, 0.0))


def test_site_memory_trains_pipelined_with_each_worlds_maps_in_their_own_regions(tmp_path):
    # The pipelined worker counts its worlds' episode starts (SiteRegions) over every world, as
    # the inline collector does, so the learner stores each entry in its world's region.
    from scorecard.trainer.config import TrainConfig
    from scorecard.trainer.rundir import RunDir
    from scorecard.trainer.train import train

    cfg = TrainConfig.model_validate(
        {
            "agent": TINY_AGENT,
            "ppo": {"num_envs": 2, "num_steps": 16, "total_steps": 2 * 16 * 3, "update_epochs": 1},
            "env": {"sim": {"max_steps": 20, "map_repeat": 2, "site": {"enabled": True}}},
            "memory": {
                "enabled": True,
                "capacity": 64,
                "top_p": 0.25,
                "proj_dim": 8,
                "feature_dim": 6,
                "site_radius": 2.0,
            },
            "run": {"run_dir": str(tmp_path / "run"), "seed": 2, "collector": "pipeline"},
        }
    )
    train(cfg, show_progress=False)
    with MemoryClient("memory://") as client:
        client.import_buffer(RunDir(tmp_path / "run").buffer, name="b")
        positions = np.array([e.position for e in client.iter_entries("b")])
    regions = np.round(positions[:, 0] / SiteRegions.SPACING).astype(int)
    assert sorted(set(regions // 100_000)) == [0, 1]  # both worlds, each in its own region
    local = positions - np.stack([regions * SiteRegions.SPACING, np.zeros(len(regions))], axis=1)
    assert (local > 0).all() and (local < 31).all()  # map-frame metres within the region
