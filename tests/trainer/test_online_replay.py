"""A robot that plays its episodes again (its actor restarted) stores each episode's online
entries once: the stores carry an idempotency key per robot and episode."""

import torch
from helpers import TINY_AGENT

from scorecard.client import MemoryClient
from scorecard.simulator import make_vector_env
from scorecard.trainer.agent import Agent
from scorecard.trainer.checkpoint import save_checkpoint
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.envs import obs_dims, sim_config
from scorecard.trainer.memory.deploy import open_eval_buffer
from scorecard.trainer.memory.evaluate import EvalJob, run_job

SMALL_SIM = {"max_steps": 30, "map_size": [8.0, 10.0], "geodesic_range": [2.0, 5.0]}


def test_a_replayed_shard_stores_nothing_twice(tmp_path):
    cfg = TrainConfig.model_validate(
        {"agent": TINY_AGENT, "env": {"sim": SMALL_SIM}, "memory": {"enabled": True, "proj_dim": 8, "feature_dim": 6}}
    )
    dims = obs_dims(make_vector_env(1, sim_config(SMALL_SIM)))
    torch.manual_seed(0)
    agent = Agent(cfg.agent, **dims, memory=cfg.memory)
    with torch.no_grad():
        agent.actor.bias[0] = -10.0  # no early STOP: episodes long enough to score
    ckpt = save_checkpoint(tmp_path / "model.pt", agent, cfg, 0, extra={"obs_dims": dims})
    with MemoryClient("memory://") as mem:
        buffer = open_eval_buffer(mem, agent, "online", None, name="shared")
        job = EvalJob(
            checkpoint=str(ckpt),
            setting="online",
            episode_set="ood",
            episodes=3,
            envs=3,
            buffer=buffer,
            agent_id="robot-0",
        )
        first = run_job(job, mem)
        stored = mem.get_buffer(buffer).inserted_total
        assert stored == first["memory"]["online_stored"] > 0
        again = run_job(job, mem)  # the same robot, the same episodes, from the start
        assert again["memory"]["online_stored"] == stored  # it stored them, as it believes ...
        assert mem.get_buffer(buffer).inserted_total == stored  # ... and the buffer kept one copy
        other = run_job(job.model_copy(update={"agent_id": "robot-1"}), mem)
        assert mem.get_buffer(buffer).inserted_total == stored + other["memory"]["online_stored"]
