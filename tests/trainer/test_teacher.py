"""Guidance by the simulator's scripted follower: schedule, loss, rollout labels, a run that learns."""

import numpy as np
import pytest
import torch
from helpers import SMALL_AGENT

from scorecard.trainer.agent import Agent, AgentConfig
from scorecard.trainer.config import TeacherConfig, TrainConfig
from scorecard.trainer.extension import Extensions
from scorecard.trainer.ppo import make_sequences
from scorecard.trainer.rollout import RolloutState, RolloutStorage, collect_rollout
from scorecard.trainer.teacher import (
    NO_LABEL,
    TEACHER_ACTION,
    ClearOfPeople,
    Distillation,
    TeacherLabels,
    TeacherLoss,
    WhenLost,
)
from scorecard.trainer.train import train

SMALL_SIM = {"max_steps": 60, "map_size": [8.0, 10.0], "geodesic_range": [2.0, 5.0], "crowd": {"density": 0.0}}


def test_weight_schedule():
    assert TeacherConfig().weight_at(0) == 0.0  # kind none: off whatever the coefficient
    t = TeacherConfig(kind="follower", coef=2.0, anneal_steps=100)
    assert [t.weight_at(s) for s in (0, 50, 100, 500)] == [2.0, 1.0, 0.0, 0.0]
    assert TeacherConfig(kind="follower", coef=0.5).weight_at(10**9) == 0.5
    held = TeacherConfig(kind="lookahead", coef=1.0, anneal_steps=100, floor=0.3)
    assert held.weight_at(50) == 0.5 and held.weight_at(90) == 0.3 and held.weight_at(10**9) == 0.3
    with pytest.raises(ValueError, match="floor"):
        TeacherConfig(kind="lookahead", coef=0.2, floor=0.3)
    with pytest.raises(ValueError):
        TrainConfig.model_validate({"teacher": {"kind": "oracle"}})


class _Out:
    def __init__(self, logits):
        self.logits = logits


class _Batch:
    def __init__(self, target):
        self.aux = {TEACHER_ACTION: target}


def test_loss_is_the_weighted_nll_of_the_teacher_action_and_skips_forbidden_ones():
    torch.manual_seed(0)
    logits = torch.randn(3, 4, 29)
    target = torch.randint(1, 29, (3, 4))
    target[0, 0] = 0  # STOP
    expected = -torch.log_softmax(logits, -1).gather(-1, target[..., None]).mean()
    loss = TeacherLoss(0.5)
    torch.testing.assert_close(loss(_Batch(target), _Out(logits)), 0.5 * expected)

    mask = torch.ones(29, dtype=torch.bool)
    mask[0] = False  # a no-STOP stage: the STOP label is left out, the rest use masked logits
    masked = logits.masked_fill(~mask, -1e9)
    nll = -torch.log_softmax(masked, -1).gather(-1, target[..., None]).squeeze(-1)
    got = TeacherLoss(1.0, mask)(_Batch(target), _Out(logits))
    torch.testing.assert_close(got, nll[target != 0].mean())
    assert got < 100  # the forbidden label would have cost ~1e9

    # As extensions: each term at its schedule's weight for the rollout's step, summed; a
    # teacher annealed out adds nothing, and nothing at all gives no term.
    storage = RolloutStorage(3, 4, {}, 8)
    both = Extensions(
        [
            Distillation(TeacherConfig(kind="follower", coef=1.0)),
            Distillation(TeacherConfig(kind="follower", coef=2.0, anneal_steps=100)),
        ]
    )
    both.after_rollout(storage, 0, None)
    torch.testing.assert_close(both.aux_loss(_Batch(target), _Out(logits)), 3 * expected)
    both.after_rollout(storage, 100, None)
    torch.testing.assert_close(both.aux_loss(_Batch(target), _Out(logits)), expected)
    assert Extensions().aux_loss(_Batch(target), _Out(logits)) is None


def test_unlabelled_steps_carry_no_loss():
    torch.manual_seed(1)
    logits = torch.randn(2, 5, 29)
    target = torch.randint(0, 29, (2, 5))
    with_gaps = target.clone()
    with_gaps[:, ::2] = NO_LABEL
    keep = with_gaps != NO_LABEL
    nll = -torch.log_softmax(logits, -1).gather(-1, target[..., None]).squeeze(-1)
    torch.testing.assert_close(TeacherLoss(1.0)(_Batch(with_gaps), _Out(logits)), nll[keep].mean())
    # nothing labelled: no loss and no NaN
    none = torch.full((2, 5), NO_LABEL)
    assert float(TeacherLoss(1.0)(_Batch(none), _Out(logits))) == 0.0


def test_clear_of_people_labels_only_states_with_nobody_close():
    humans = np.zeros((3, 2, 4, 2), np.float32)
    humans[0, 0, -1] = (0.6, 0.0)  # world 0: a person 0.6 m ahead -> no label
    humans[1, 0, -1] = (3.0, 1.0)  # world 1: nearest 3.2 m away -> labelled
    humans[2, 0, -1] = (0.3, 0.3)  # world 2: close, but the slot is empty -> labelled
    humans[0, 1, :-1] = (0.1, 0.0)  # older trace points do not count
    mask = np.array([[1, 0], [1, 0], [0, 0]], np.float32)
    teacher = ClearOfPeople(lambda obs, envs: np.array([7, 8, 9]), radius=1.0)
    got = teacher({"humans": humans, "humans_mask": mask}, None)
    assert got.tolist() == [NO_LABEL, 8, 9]


def test_when_lost_labels_only_after_the_patience_without_progress():
    # Two worlds: world 0 keeps closing in; world 1 stalls at 5 m, then a new episode starts.
    trace = iter(
        [
            ([9.0, 5.0], [0, 0]),
            ([8.0, 5.05], [1, 1]),
            ([7.0, 4.95], [2, 2]),
            ([6.0, 5.0], [3, 3]),
            ([5.0, 4.8], [4, 4]),
            ([4.0, 4.7], [5, 5]),
            ([3.0, 6.0], [6, 0]),
            ([2.0, 6.0], [7, 1]),
        ]
    )
    calls = []

    def inner(obs, envs):
        calls.append(1)
        return np.array([7, 8])

    teacher = WhenLost(inner, patience=3, progress=lambda envs: next(trace))
    got = [teacher({}, None).tolist() for _ in range(8)]
    # World 1: 4.95 and 5.0 are within the 0.1 m margin of 5.0, so decision 3 is the third without
    # progress; 4.8 is progress; the reset at the 7th call starts the count again.
    assert got == [[NO_LABEL, NO_LABEL]] * 3 + [
        [NO_LABEL, 8],
        [NO_LABEL, NO_LABEL],
        [NO_LABEL, NO_LABEL],
        [NO_LABEL, NO_LABEL],
        [NO_LABEL, NO_LABEL],
    ]
    assert len(calls) == 1  # the teacher is asked only when some world is lost
    cfg = TrainConfig.model_validate({"teacher": {"kind": "field_follower", "lost_after": 20}})
    assert cfg.teacher.lost_after == 20
    with pytest.raises(ValueError):
        TeacherConfig(kind="field_follower", lost_after=0)


def test_when_lost_reads_the_simulator_worlds():
    from scorecard.simulator import SimConfig, make_vector_env
    from scorecard.simulator.baselines import FieldFollower
    from scorecard.simulator.robot import WAIT
    from scorecard.trainer.collector import build_teacher

    envs = make_vector_env(2, SimConfig.model_validate(SMALL_SIM), seed=5)
    obs, _ = envs.reset(seed=5)
    cfg = TrainConfig.model_validate({"teacher": {"kind": "field_follower", "lost_after": 3}})
    teacher = build_teacher(cfg, envs)
    labels = []
    for _ in range(5):  # a robot that only waits makes no progress: lost from the third decision
        labels.append(teacher(obs, envs).tolist())
        expected = FieldFollower()(obs, envs).tolist()
        obs, *_ = envs.step(np.full(2, WAIT))
    assert labels[:3] == [[NO_LABEL, NO_LABEL]] * 3
    assert labels[3] != [NO_LABEL, NO_LABEL] and all(a != NO_LABEL for a in labels[4])
    assert labels[4] == expected


def test_rollout_records_the_follower_action_of_each_visited_state():
    from scorecard.simulator import SimConfig, make_vector_env
    from scorecard.simulator.baselines import GeodesicFollower
    from scorecard.trainer.envs import make_teacher, obs_layout

    envs = make_vector_env(2, SimConfig.model_validate(SMALL_SIM), seed=4)
    obs, _ = envs.reset(seed=4)
    agent = Agent(AgentConfig(hidden_size=16))
    storage = RolloutStorage(40, 2, obs_layout(envs), 16)
    asked: list[np.ndarray] = []
    follower = make_teacher("follower", envs)

    def spy(o, e):
        # The answer must be the follower's in the very state the agent acts in.
        a = follower(o, e)
        assert (a == GeodesicFollower()(o, e)).all()
        asked.append(np.asarray(a))
        return a

    collect_rollout(envs, agent, storage, RolloutState.initial(obs, agent), extension=TeacherLabels(spy))
    assert len(asked) == 40
    torch.testing.assert_close(storage.aux[TEACHER_ACTION], torch.as_tensor(np.stack(asked)))
    assert make_sequences(storage, 8).aux[TEACHER_ACTION].shape == (8, 10)  # cut like the rest


def test_the_lookahead_teacher_leaves_the_worlds_as_they_would_be():
    """It looks ahead on a fork of the crowd: a rollout with it must visit exactly the states
    and earn exactly the rewards of the same rollout without a teacher."""
    from scorecard.simulator import SimConfig, make_vector_env
    from scorecard.trainer.envs import make_teacher, obs_layout

    agent = Agent(AgentConfig(hidden_size=16))
    runs = []
    for with_teacher in (False, True):
        crowded = SMALL_SIM | {"crowd": {"density": 0.15}}
        envs = make_vector_env(2, SimConfig.model_validate(crowded), seed=6)
        obs, _ = envs.reset(seed=6)
        storage = RolloutStorage(30, 2, obs_layout(envs), 16)
        torch.manual_seed(0)
        labels = TeacherLabels(make_teacher("lookahead", envs)) if with_teacher else None
        collect_rollout(envs, agent, storage, RolloutState.initial(obs, agent), extension=labels)
        runs.append((storage, envs.world.crowd.pos.copy()))
    (plain, pos0), (taught, pos1) = runs
    torch.testing.assert_close(plain.actions, taught.actions)
    torch.testing.assert_close(plain.rewards, taught.rewards)
    np.testing.assert_array_equal(pos0, pos1)
    assert (taught.aux[TEACHER_ACTION] >= 0).all() and pos0.shape[1] > 0  # labelled, and people there


def test_teacher_needs_the_simulator_env():
    from scorecard.trainer.envs import make_teacher
    from scorecard.trainer.fake_env import make_fake_vector_env

    with pytest.raises(TypeError, match="env.world"):
        make_teacher("follower", make_fake_vector_env(2, 16, 0))
    with pytest.raises(ValueError, match="unknown teacher"):
        make_teacher("nobody", make_fake_vector_env(2, 16, 0))


def test_training_with_the_teacher_raises_agreement(tmp_path):
    # 12 updates of 4 x 64 steps on small empty maps with the teacher loss alone driving most of
    # the change: agreement of its sampled actions with the follower must climb well above chance
    # (1/29 ~ 3%). Seeds 2-4 measured 0.04-0.06 at first, ~0.2 after 12 updates.
    cfg = TrainConfig.model_validate(
        {
            "agent": SMALL_AGENT,
            "ppo": {
                "num_envs": 4,
                "num_steps": 64,
                "total_steps": 4 * 64 * 12,
                "learning_rate": 2e-3,
                "update_epochs": 4,
                "num_minibatches": 2,
                "anneal_lr": False,
            },
            "env": {"sim": SMALL_SIM},
            "run": {"run_dir": str(tmp_path / "run"), "checkpoint_every": 10**6, "seed": 2},
            "teacher": {"kind": "field_follower", "coef": 2.0},
        }
    )
    train(cfg, show_progress=False)
    from scorecard.trainer.scalars import read_scalars

    scalars = read_scalars(tmp_path / "run" / "scalars.csv")
    agree = scalars["teacher/agreement"][1]
    nll = scalars["teacher/nll"][1]
    assert scalars["teacher/weight"][1] == [2.0] * 12
    assert np.mean(agree[:2]) < 0.15, agree
    assert np.mean(agree[-3:]) > 2 * np.mean(agree[:2]) and np.mean(agree[-3:]) > 0.12, agree
    assert nll[-1] < nll[0]
