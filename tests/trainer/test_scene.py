"""Scene snapshots of stored scorecards (src/scorecard/trainer/memory/scene.py): what the robot saw, in its frame."""

import math

import numpy as np
import pytest
import torch
from helpers import TINY_AGENT, memory_agent

from scorecard.client import MemoryClient, Scene
from scorecard.trainer.memory.runtime import TrainingMemory
from scorecard.trainer.memory.scene import TrainingScenes, default_layout, scene_from_observation
from scorecard.trainer.rollout import RolloutStorage


def _robot_frame(points: np.ndarray, pos: np.ndarray, theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    d = points - pos
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)


def test_scene_of_a_simulator_observation_matches_the_world():
    from scorecard.simulator import CrowdConfig, SimConfig, make_vector_env
    from scorecard.simulator.robot import ACTIONS

    cfg = SimConfig(crowd=CrowdConfig(density=0.15))
    env = make_vector_env(1, cfg, seed=3)
    obs, _ = env.reset(seed=3)
    w = env.world
    for action in (9, 9, 15):
        before = w.crowd.pos[0].copy()
        obs, *_ = env.step(np.array([action]))
    row = {k: v[0] for k, v in obs.items()}
    scene = scene_from_observation(row, 4, step=3, agent="robot-0")
    Scene.model_validate(scene)  # the wire schema, version 1
    assert (scene["version"], scene["frame"], scene["step"], scene["agent"]) == (1, "robot", 3, "robot-0")
    # Robot: the command in force is the previous action's; the action shown is the entry's.
    assert (scene["robot"]["v"], scene["robot"]["omega"]) == pytest.approx(tuple(ACTIONS[15]), abs=1e-3)
    assert (scene["action"]["index"], scene["action"]["v"], scene["action"]["omega"]) == pytest.approx(
        (4, *ACTIONS[4]), abs=1e-3
    )
    goal = _robot_frame(w.goal[0], w.pos[0], w.theta[0])
    assert (scene["goal"]["x"], scene["goal"]["y"]) == pytest.approx(tuple(goal), abs=2e-3)
    # People: each observed person is a real one, where the world has them, at the world's speed.
    assert scene["people"], "expected people in view at density 0.15"
    truth = _robot_frame(w.crowd.pos[0], w.pos[0], w.theta[0])
    velocity = _robot_frame(w.crowd.pos[0], before, 0.0) - _robot_frame(before, before, 0.0)
    c, s = math.cos(w.theta[0]), math.sin(w.theta[0])
    velocity = np.stack([c * velocity[:, 0] + s * velocity[:, 1], -s * velocity[:, 0] + c * velocity[:, 1]], -1)
    velocity /= cfg.decision_dt
    for person in scene["people"]:
        j = int(np.argmin(np.hypot(*(truth - [person["x"], person["y"]]).T)))
        assert (person["x"], person["y"]) == pytest.approx(tuple(truth[j]), abs=2e-3)
        assert (person["vx"], person["vy"]) == pytest.approx(tuple(velocity[j]), abs=1e-2)
    # LiDAR: the scan as observed, beam 0 ahead, counter-clockwise over 360 degrees.
    lidar = scene["lidar"]
    assert lidar["ranges"] == pytest.approx(obs["scan"][0].tolist(), abs=5e-3)
    assert lidar["angle_increment"] * len(lidar["ranges"]) == pytest.approx(2 * math.pi, abs=1e-4)
    assert len(str(scene)) < 8192  # well inside the service's meta limit


def _storage(steps: int, envs: int) -> RolloutStorage:
    """A hand-filled rollout whose goal observation names its step: goal distance = 10 t + b."""
    storage = RolloutStorage(steps, envs, {"goal": ((3,), torch.float32), "prev_action": ((), torch.long)}, 16, 6)
    return storage


def _mark(storage: RolloutStorage, offset: int) -> None:
    t = torch.arange(storage.num_steps, dtype=torch.float32)[:, None]
    b = torch.arange(storage.num_envs, dtype=torch.float32)[None, :]
    storage.obs["goal"][..., 0] = 10 * (t + offset) + b
    storage.obs["goal"][..., 1] = 1.0


def test_training_scenes_show_step_t_minus_k_even_across_rollouts():
    scenes = TrainingScenes(lookback=2, agent_id="seed1", layout=default_layout())
    first, second = _storage(4, 2), _storage(4, 2)
    for s in (first, second):
        scenes.attach(s)
    _mark(first, 0)
    _mark(second, 4)  # the rollout after: steps 4..7 of the same episodes
    first.episode_step = torch.arange(4)[:, None].repeat(1, 2)
    second.episode_step = first.episode_step + 4
    second.episode_step[2:, 1] = torch.tensor([0, 1])  # world 1 starts a new episode at t = 2
    second.values[:] = 0.5
    second.advantages[1, 0] = -2.0
    second.successes[3, 0] = second.dones[3, 0] = True
    second.aux["scene_collision_human"][1, 0] = True
    scenes.build(
        first,
        torch.tensor([], dtype=torch.long),
        torch.tensor([], dtype=torch.long),
        torch.tensor([], dtype=torch.long),
        torch.tensor([]),
    )
    t_idx, b_idx = torch.tensor([1, 3, 3]), torch.tensor([0, 0, 1])
    metas = scenes.build(second, t_idx, b_idx, torch.tensor([7, 8, 9]), torch.tensor([-0.9, 0.1, 0.2]))
    got = [m["scene"] for m in metas]
    for scene in got:
        Scene.model_validate(scene)
    # (t=1, b=0) at episode step 5: step 3, the previous rollout's last step but zero.
    assert got[0]["step"] == 3 and got[0]["goal"]["x"] == pytest.approx(30.0)
    assert got[0]["outcome"] == {
        "event": "human_collision",
        "success": True,
        "label_step": 5,
        "q": -0.9,
        "value": 0.5,
        "advantage": -2.0,
        "reward": 0.0,
    }
    assert got[0]["action"]["index"] == 7 and got[0]["agent"] == "seed1"
    # (t=3, b=0): the step two before, in this rollout; the goal was reached there.
    assert got[1]["step"] == 5 and got[1]["goal"]["x"] == pytest.approx(50.0)
    assert got[1]["outcome"]["event"] == "success"
    # (t=3, b=1): the episode began at t = 2, so t - 2 clamps to its first step.
    assert got[2]["step"] == 0 and got[2]["goal"]["x"] == pytest.approx(61.0)
    assert "success" not in got[2]["outcome"]  # not known: the episode goes on past the rollout


def test_stored_training_entries_carry_their_scene():
    agent = memory_agent(lookahead=1, top_p=0.5)
    storage = _storage(3, 2)
    _mark(storage, 0)
    storage.episode_step = torch.arange(3)[:, None].repeat(1, 2)
    storage.advantages = torch.tensor([[0.0, 0.1], [0.2, -3.0], [0.0, 4.0]])
    with MemoryClient("memory://") as client:
        mem = TrainingMemory(agent, client, "buf")
        mem.attach(storage)
        assert mem.fill_from_rollout(storage) == 3
        entries = list(client.iter_entries("buf"))
    for e in entries:
        scene = e.meta["scene"]
        assert scene["outcome"]["label_step"] == e.step and scene["step"] == max(e.step - 1, 0)
        assert scene["goal"]["x"] == pytest.approx(10 * scene["step"] + (1 if e.advantage in (-3.0, 4.0) else 0))
        assert scene["outcome"]["q"] == pytest.approx(e.q, abs=1e-4)


def _short_episode_checkpoint(tmp_path, max_steps: int):
    """A small untrained memory agent whose episodes time out after `max_steps`."""
    from scorecard.simulator import make_vector_env
    from scorecard.trainer.agent import Agent
    from scorecard.trainer.checkpoint import save_checkpoint
    from scorecard.trainer.config import TrainConfig
    from scorecard.trainer.envs import obs_dims

    cfg = TrainConfig.model_validate(
        {
            "agent": TINY_AGENT,
            "env": {"sim": {"max_steps": max_steps}},
            "memory": {"enabled": True, "proj_dim": 8, "feature_dim": 6},
        }
    )
    dims = obs_dims(make_vector_env(1))
    torch.manual_seed(0)
    agent = Agent(cfg.agent, **dims, memory=cfg.memory)
    with torch.no_grad():
        agent.actor.bias[0] = -10.0  # no STOP: every episode runs to its time limit
    return save_checkpoint(tmp_path / "mem" / "model.pt", agent, cfg, 0, extra={"obs_dims": dims})


def test_online_entries_carry_the_scene_of_their_episode(tmp_path):
    from scorecard.trainer.checkpoint import load_agent
    from scorecard.trainer.memory.deploy import open_eval_buffer
    from scorecard.trainer.memory.evaluate import EvalJob, run_job
    from scorecard.trainer.memory.online import OnlineConfig

    ckpt = _short_episode_checkpoint(tmp_path, max_steps=30)
    with MemoryClient("memory://") as mem:
        open_eval_buffer(mem, load_agent(str(ckpt))[0], "online", None, name="online")
        job = EvalJob(
            checkpoint=str(ckpt),
            setting="online",
            episode_set="ood",
            episodes=2,
            envs=2,
            buffer="online",
            agent_id="robot-7",
            online=OnlineConfig(top_p=0.2, lookahead=3),
        )
        run_job(job, mem)
        entries = list(mem.iter_entries("online"))
    assert entries
    for e in entries:
        scene = Scene.model_validate(e.meta["scene"])
        assert scene.agent == "robot-7" and scene.episode.startswith("ood-") and scene.map
        assert scene.outcome.label_step == e.step and scene.step == max(e.step - 3, 0)
        assert scene.outcome.q == pytest.approx(e.q) and scene.outcome.value is not None
        assert scene.lidar is not None and len(scene.lidar.ranges) == 72
    ends = [e for e in entries if e.step == 29]  # time-outs at max_steps = 30
    assert ends and all(
        e.meta["scene"]["outcome"]["event"] in ("timeout", "human_collision", "env_collision") for e in ends
    )
