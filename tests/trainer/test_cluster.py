"""Training, evaluation and a fleet on a real two-node Ray cluster on this machine.

The module starts a Ray head and a second node with `ray start` (one CPU each, loopback only,
no dashboard), once for all its tests, and stops both by their process groups at the end.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import ray
import torch
from helpers import SMALL_AGENT, store_random_entries, tiny_memory_checkpoint
from typer.testing import CliRunner

from scorecard.cli.main import app
from scorecard.client import MemoryClient
from scorecard.client.local import free_loopback_port as free_port, local_service
from scorecard.trainer.agent import Agent
from scorecard.trainer.checkpoint import save_checkpoint
from scorecard.trainer.cluster import connect
from scorecard.trainer.collector import PipelinedCollector, RolloutPlan
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.evaluate import evaluate_checkpoint
from scorecard.trainer.fake_env import FakeFactory
from scorecard.trainer.memory.runtime import training_memory
from scorecard.trainer.ray_collector import RayCollector
from scorecard.trainer.rollout import RolloutStorage
from scorecard.trainer.scalars import read_scalars
from scorecard.trainer.train import train

SMALL_SIM = {"max_steps": 30, "map_size": [8.0, 10.0], "geodesic_range": [2.0, 5.0]}
PLAN = RolloutPlan(rho=None, allow_stop=True, teacher_weight=0.0, seed=5)
START_TIMEOUT = 120  # s for each `ray start`


def _ray_start(args: list[str]) -> subprocess.Popen:
    """`ray start ...` in its own session, so that its process group holds the node's daemons
    and workers. Loopback only and short-lived: no token (the head would otherwise write one
    to ~/.ray, and this driver reads Ray's auth mode once, at import)."""
    exe = Path(sys.executable).with_name("ray")
    env = os.environ | {"RAY_USAGE_STATS_ENABLED": "0", "RAY_AUTH_MODE": "disabled"}
    return subprocess.Popen(
        [
            str(exe),
            "start",
            *args,
            "--node-ip-address=127.0.0.1",
            "--num-cpus=1",
            "--object-store-memory=100000000",
            f"--dashboard-agent-listen-port={free_port()}",
            "--include-log-monitor=false",
            "--disable-usage-stats",
        ],
        env=env,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _started(proc: subprocess.Popen) -> None:
    try:
        out, _ = proc.communicate(timeout=START_TIMEOUT)
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError(f"ray start took over {START_TIMEOUT} s") from exc
    if proc.returncode != 0:
        raise RuntimeError(f"ray start failed:\n{out[-3000:]}")


def _stop(group: int) -> None:
    """The node's daemons and workers, by their process group: only what this module started."""
    for sig, wait in ((signal.SIGTERM, 1.0), (signal.SIGKILL, 0.0)):
        try:
            os.killpg(group, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            try:
                os.killpg(group, 0)
            except ProcessLookupError:
                return
            time.sleep(0.2)


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    temp = tempfile.mkdtemp(prefix="rt", dir="/tmp")  # Ray's socket paths must stay short
    port = free_port()
    address = f"127.0.0.1:{port}"
    procs: list[subprocess.Popen] = []
    try:
        # The second node retries until the head's GCS answers: both start side by side.
        procs.append(_ray_start(["--head", f"--port={port}", "--include-dashboard=false", f"--temp-dir={temp}"]))
        procs.append(_ray_start([f"--address={address}"]))
        for proc in procs:
            _started(proc)
        assert connect(address)
        deadline = time.monotonic() + START_TIMEOUT
        while len([n for n in ray.nodes() if n["Alive"]]) < 2:
            assert time.monotonic() < deadline, "the second node did not join"
            time.sleep(0.5)
        yield address
    finally:
        ray.shutdown()
        for proc in reversed(procs):
            _stop(proc.pid)
        shutil.rmtree(temp, ignore_errors=True)


@pytest.fixture(scope="module")
def service() -> Iterator[str]:
    """One memory service (uvicorn on loopback) for the module's tests; distinct buffers."""
    with local_service(timeout=START_TIMEOUT) as url:
        yield url


def _fake_cfg(tmp_path: Path, workers: int, total: int, **extra) -> TrainConfig:
    return TrainConfig.model_validate(
        {
            "agent": SMALL_AGENT,
            "ppo": {"num_envs": 4, "num_steps": 16, "total_steps": total, "learning_rate": 1e-3, "update_epochs": 1},
            "run": {"run_dir": str(tmp_path / "run"), "seed": 3, "collector": "ray", "ray": {"workers": workers}},
            **extra,
        }
    )


@pytest.mark.parametrize("memory", [False, True], ids=["plain", "memory"])
def test_one_ray_worker_collects_the_pipelined_first_rollout(cluster, tmp_path, memory):
    # With memory: both workers answer their queries from a copy of the learner's buffer.
    extra = {"memory": {"enabled": True, "capacity": 64, "top_k": 3}} if memory else {}
    cfg = _fake_cfg(tmp_path, workers=1, total=256, **extra)
    factory = FakeFactory(8)
    with ThreadPoolExecutor(1) as pool:  # both start (import torch, build worlds) side by side
        starting = pool.submit(PipelinedCollector, cfg, factory, PLAN, torch_seed=11)
        ray_col = RayCollector(cfg, factory, PLAN, torch_seed=11)
        pipe = starting.result()
    try:
        torch.manual_seed(0)
        agent = Agent(cfg.agent, **ray_col.obs_dims, memory=cfg.memory)
        learner = None
        if memory:
            learner = training_memory(agent, cfg, MemoryClient("memory://"))
            store_random_entries(learner, 20, seed=1)
        got, ref = (
            RolloutStorage(16, 4, c.obs_layout, 32, cfg.agent.extra_features, cfg.ppo.hidden_history)
            for c in (ray_col, pipe)
        )
        if learner is not None:
            learner.attach(got)
            learner.attach(ref)
        finished = ray_col.collect(agent, got, PLAN, None, extension=learner)
        assert finished == pipe.collect(agent, ref, PLAN, None, extension=learner)
        for name in (
            "actions",
            "logprobs",
            "rewards",
            "terminated",
            "truncated",
            "dones",
            "successes",
            "values",
            "final_values",
            "hiddens_in",
            "hiddens",
            "extras",
            "episode_starts",
            "episode_step",
            "next_value",
            "hidden_history",
            "action_history",
        ):
            torch.testing.assert_close(getattr(got, name), getattr(ref, name), rtol=0, atol=0, msg=name)
        for k in ref.obs:
            torch.testing.assert_close(got.obs[k], ref.obs[k], rtol=0, atol=0, msg=k)
        if memory:
            assert ref.aux["mem_valid"].all()  # the queries found the learner's entries
            for k in ("mem_query", "mem_states", "mem_actions", "mem_q", "mem_alpha"):
                torch.testing.assert_close(got.aux[k], ref.aux[k], rtol=0, atol=0, msg=k)
        assert ray_col.policy_lag == 0 and ray_col.broadcast_seconds > 0
    finally:
        ray_col.close()
        pipe.close()


def _named_rollout_actors() -> list:
    names = [a["name"] for a in ray.util.list_named_actors(all_namespaces=True) if a["name"].startswith("rollout-")]
    return [ray.get_actor(n) for n in sorted(names)]


def test_training_survives_a_killed_actor_and_stores_each_entry_once(cluster, service, tmp_path):
    # Memory run over the service: two actors (one per node) query it, the learner fills it.
    updates = 6
    cfg = _fake_cfg(
        tmp_path,
        workers=2,
        total=4 * 16 * updates,
        memory={"enabled": True, "address": service, "capacity": 512, "top_p": 0.1, "proj_dim": 8, "feature_dim": 6},
    )
    outcome: dict = {}

    def run() -> None:
        try:
            outcome["result"] = train(cfg, FakeFactory(8), show_progress=False)
        except BaseException as exc:  # noqa: BLE001 - reported by the test thread
            outcome["error"] = exc

    trainer = threading.Thread(target=run)
    trainer.start()
    scalars = tmp_path / "run" / "scalars.csv"
    deadline = time.monotonic() + 60
    victim = None
    while victim is None and trainer.is_alive():
        assert time.monotonic() < deadline, "no rollout actor was seen busy"
        actors = _named_rollout_actors()
        if len(actors) == 2 and scalars.exists() and scalars.read_text().count("\n") > 1:
            infos = ray.get([a.describe.remote() for a in actors])
            assert len({i["node"] for i in infos}) == 2  # spread over both nodes
            busy = [i for i in infos if i["busy"]]
            if busy:
                victim = busy[0]["pid"]
                os.kill(victim, signal.SIGKILL)  # mid-rollout
        time.sleep(0.02)
    trainer.join(120)
    assert not trainer.is_alive()
    assert "error" not in outcome, outcome.get("error")
    assert victim is not None
    res = outcome["result"]
    assert res.global_step == cfg.ppo.total_steps
    tags = read_scalars(res.run_dir / "scalars.csv")
    assert tags["perf/actor_restarts"][1][-1] == 1.0
    assert tags["perf/policy_lag"][1] == [0.0] + [1.0] * (updates - 1)
    # The learner stored the top 10% of every rollout exactly once: no entry twice.
    with MemoryClient(service) as client:
        stats = client.get_buffer("train-seed3")
        ids = [e.id for e in client.iter_entries("train-seed3")]
    per_update = math.ceil(0.1 * 4 * 16)
    assert stats.inserted_total == stats.size == len(ids) == updates * per_update
    assert len(set(ids)) == len(ids)


def _plain_checkpoint(tmp_path: Path) -> Path:
    torch.manual_seed(0)
    cfg = TrainConfig.model_validate({"agent": {"hidden_size": 16}, "env": {"sim": SMALL_SIM}})
    agent = Agent(cfg.agent)
    with torch.no_grad():  # a decisive policy: a fresh one's near-equal logits tie on rounding
        agent.actor.weight.mul_(300.0)
    return save_checkpoint(tmp_path / "plain" / "model.pt", agent, cfg, global_step=0)


def test_eval_sharded_over_both_nodes_gives_the_records_of_one_process(cluster, tmp_path):
    # A world per episode on both sides: which episode a world played before changes the
    # next one it plays (at the 1e-3 level), so reused worlds would compare schedules too.
    ckpt = _plain_checkpoint(tmp_path)
    evaluate_checkpoint(ckpt, "id", num_episodes=6, num_envs=6, out_dir=tmp_path / "one")
    res = CliRunner().invoke(
        app,
        [
            "eval",
            str(ckpt),
            "--episodes",
            "6",
            "--envs",
            "3",
            "--out",
            str(tmp_path / "ray"),
            "--ray",
            cluster,
            "--workers",
            "2",
        ],
    )
    assert res.exit_code == 0, res.output
    one = json.loads((tmp_path / "one" / "id.json").read_text())
    sharded = json.loads((tmp_path / "ray" / "id.json").read_text())
    assert len(set(sharded["ray"]["nodes"])) == 2
    ids = [r["episode_id"] for r in one["records"]]
    assert [r["episode_id"] for r in sharded["records"]] == ids
    for a, b in zip(sharded["records"], one["records"]):
        assert a.keys() == b.keys()
        for key, value in b.items():
            if isinstance(value, float):  # batched float64 kernels round per batch
                assert a[key] == pytest.approx(value, rel=1e-9, abs=1e-9), key
            else:
                assert a[key] == value, key


def test_reproduce_jobs_on_actors_give_the_records_of_local_runs(cluster, tmp_path):
    from scorecard.studies.reproduce import _run_all
    from scorecard.trainer.memory.evaluate import EvalJob, run_job

    mem = str(tiny_memory_checkpoint(tmp_path, SMALL_AGENT, SMALL_SIM))
    jobs = [
        EvalJob(checkpoint=mem, setting=setting, episode_set=episode_set, episodes=2, envs=2)
        for setting, episode_set in (("context0", "id"), ("online", "ood"), ("context0", "ood"))
    ]
    on_ray = _run_all(jobs, workers=2, progress=False, on_ray=True)
    assert len({r["node"] for r in on_ray}) == 2  # the pool's two actors, one per node
    for job, res in zip(jobs, on_ray):
        assert res["job"] == job.model_dump()  # back in job order, whatever finished first
        assert res["records"] == run_job(job)["records"]


def test_fleet_of_two_actors_shares_one_buffer_on_the_service(cluster, service, tmp_path):
    from scorecard.trainer.memory.fleet import run_fleet

    ckpt = tiny_memory_checkpoint(tmp_path, SMALL_AGENT, SMALL_SIM)
    res = run_fleet(str(ckpt), agents=2, episodes=4, episode_set="ood", memory=service, envs=2, ray_actors=True)
    assert len(set(res["nodes"].values())) == 2  # one robot per node
    by_agent = res["buffer"]["by_agent"]
    assert set(by_agent) == {"robot-0", "robot-1"}
    assert by_agent == res["per_agent_stored"] and all(v > 0 for v in by_agent.values())
    assert res["buffer"]["inserted_total"] == res["buffer"]["size"] == sum(by_agent.values())
    assert "| episodes | 2 | 2 | 4 |" in res["table"]


def test_a_robot_killed_mid_episode_replays_without_storing_twice(cluster, service, tmp_path):
    """A robot actor killed after its first store replays its episodes on the restarted actor:
    the buffer holds every episode once, none missing, no entry twice."""
    from scorecard.trainer.memory.fleet import run_fleet

    ckpt = tiny_memory_checkpoint(tmp_path, SMALL_AGENT, SMALL_SIM)
    outcome: dict = {}

    def run() -> None:
        try:
            outcome["result"] = run_fleet(
                str(ckpt),
                agents=2,
                episodes=6,
                episode_set="ood",
                memory=service,
                envs=1,
                ray_actors=True,
                step_period=0.02,
                cpus_per_robot=0.5,
                actor_prefix="killable",
            )
        except BaseException as exc:  # noqa: BLE001 - reported by the test thread
            outcome["error"] = exc

    fleet = threading.Thread(target=run)
    fleet.start()
    killed = False
    deadline = time.monotonic() + 90
    with MemoryClient(service) as client:
        while not killed and fleet.is_alive():
            assert time.monotonic() < deadline, "robot-0 never stored"
            for b in client.list_buffers():
                if b.name.startswith("fleet-online-") and b.by_agent.get("robot-0"):
                    ray.kill(ray.get_actor("killable-0"), no_restart=False)  # mid-shard
                    killed = True
            time.sleep(0.02)
    fleet.join(180)
    assert not fleet.is_alive() and "error" not in outcome, outcome.get("error")
    assert killed
    res = outcome["result"]
    check, load = res["check"], res["load"]
    assert check["episodes_stored"] == load["store_requests"] > 0
    assert (
        check["entries_missing"],
        check["entries_unexpected"],
        check["episodes_mismatched"],
        check["entries_evicted"],
    ) == (0, 0, 0, 0)
    assert check["stores_replayed"] > 0  # the restarted robot's first stores were its replays
    # One world per robot: one query row per request of the final runs, so the service
    # having seen more rows means the killed run's queries happened, and were replayed.
    assert res["buffer"]["queries_total"] > load["query_requests"]
