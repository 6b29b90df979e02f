"""The training loop's extension point: how `Extensions` composes its parts, when the loop calls
each hook, that a plug-in which changes nothing leaves a run's numbers as they were, and that
a seeded memory run gives the same numbers every time."""

import csv
import hashlib

import pytest
import torch
from helpers import SMALL_AGENT, TINY_AGENT, TINY_MEMORY

from scorecard.trainer.agent import Agent
from scorecard.trainer.collector import PipelinedCollector, RolloutPlan
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.extension import Extension, Extensions
from scorecard.trainer.fake_env import FakeFactory
from scorecard.trainer.rollout import RolloutStorage
from scorecard.trainer.train import train


class _Extra(Extension):
    def __init__(self, value: float, width: int) -> None:
        self.value, self.width = value, width

    def extra(self, h_prev, obs, t):
        return torch.full((h_prev.shape[0], self.width), self.value)

    def update_extra(self, mb):
        return torch.full((*mb.actions.shape, self.width), self.value)


class _Clip(Extension):
    def clip_gradients(self, agent, max_norm):
        return {"clipped": 1.0}


class _Loss(Extension):
    def __init__(self, value: float) -> None:
        self.value = value

    def aux_loss(self, mb, out):
        return torch.tensor(self.value)

    def scalars(self, storage):
        return {f"x/{self.value}": self.value}


def test_extensions_flatten_concatenate_sum_and_allow_one_clip():
    parts = Extensions([_Extra(1.0, 2), Extensions([_Loss(0.5), _Extra(2.0, 1)]), _Loss(0.25)])
    assert len(parts.parts) == 4  # nested ones flattened
    extra = parts.extra(torch.zeros(3, 8), {}, 0)
    assert extra.tolist() == [[1.0, 1.0, 2.0]] * 3  # in order, along the feature axis
    assert float(parts.aux_loss(None, None)) == 0.75
    assert parts.scalars(None) == {"x/0.5": 0.5, "x/0.25": 0.25}
    assert parts.clip_gradients(None, 1.0) is None  # nobody clips: the global clip applies
    assert Extensions([parts, _Clip()]).clip_gradients(None, 1.0) == {"clipped": 1.0}
    with pytest.raises(ValueError, match="more than one"):
        Extensions([_Clip(), parts, _Clip()])
    assert [type(p) for p in parts.rollout_parts()] == [_Extra, _Extra]
    empty = Extensions()
    assert empty.extra(torch.zeros(3, 8), {}, None) is None and empty.aux_loss(None, None) is None
    assert empty.rollout_parts() == [] and empty.scalars(None) == {}


class _Recorder(Extension):
    """Writes down which hook the loop calls, in order (decisions and minibatches once per
    rollout), and changes nothing."""

    def __init__(self) -> None:
        self.calls: list[str] = []

    def _note(self, name: str) -> None:
        if not self.calls or self.calls[-1] != name:
            self.calls.append(name)

    def attach(self, storage):
        self._note("attach")

    def extra(self, h_prev, obs, t):
        self._note("extra")

    def observe(self, t, obs, envs, storage):
        self._note("observe")

    def after_rollout(self, storage, step, action_mask):
        self._note(f"after_rollout {step}")

    def after_gae(self, storage):
        assert storage.advantages.abs().sum() > 0
        self._note("after_gae")

    def before_update(self, storage, action_mask):
        self._note("before_update")

    def update_extra(self, mb):
        self._note("update")

    def aux_loss(self, mb, out):
        self._note("update")

    def scalars(self, storage):
        self._note("scalars")
        return {"recorder/calls": float(len(self.calls))}

    def after_update(self, storage):
        self._note("after_update")

    def save(self, run_dir):
        self._note("save")

    def finish(self, run_dir):
        self._note("finish")


def _cfg(tmp_path, name, **extra):
    return TrainConfig.model_validate(
        {
            "agent": TINY_AGENT,
            "ppo": {
                "num_envs": 4,
                "num_steps": 16,
                "total_steps": 4 * 16 * 3,
                "update_epochs": 2,
                "num_minibatches": 2,
            },
            "run": {"run_dir": str(tmp_path / name), "checkpoint_every": 128, "seed": 5},
            **extra,
        }
    )


def _digest(run_dir, skip=("perf/", "recorder/")):
    """(scalars without wall times, perf/ and the recorder's; a hash of model.pt's weights)."""
    with (run_dir / "scalars.csv").open() as f:
        rows = [(r["step"], r["tag"], r["value"]) for r in csv.DictReader(f) if not r["tag"].startswith(skip)]
    state = torch.load(run_dir / "model.pt", weights_only=False)["agent"]
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(state[k].contiguous().numpy().tobytes())
    return rows, h.hexdigest()


MEMORY = {**TINY_MEMORY, "rekey": True}


def test_the_loop_calls_every_hook_in_order_and_a_plugin_that_changes_nothing_changes_nothing(tmp_path):
    recorder = _Recorder()
    cfg = _cfg(tmp_path, "with", memory=MEMORY)
    train(cfg, FakeFactory(8), show_progress=False, extensions=[recorder])
    iteration = ["extra", "observe", "extra"]  # decisions and steps, then the bootstrap value
    assert recorder.calls[0] == "attach" and recorder.calls[-1] == "finish"
    rollout = recorder.calls[1 : recorder.calls.index("after_rollout 0")]
    assert set(rollout) == set(iteration) and rollout[0] == "extra" and rollout[-1] == "extra"
    assert [c for c in recorder.calls if c.startswith("after_rollout")] == [
        "after_rollout 0",
        "after_rollout 64",
        "after_rollout 128",
    ]
    first = recorder.calls.index("after_rollout 0")
    assert recorder.calls[first : first + 6] == [
        "after_rollout 0",
        "after_gae",
        "before_update",
        "update",
        "scalars",
        "after_update",
    ]
    assert recorder.calls.count("save") == 2  # at step 128 and at the end (192)

    # The same run without it: the same numbers, the memory's own included.
    train(_cfg(tmp_path, "without", memory=MEMORY), FakeFactory(8), show_progress=False)
    with_rows, with_model = _digest(tmp_path / "with")
    without_rows, without_model = _digest(tmp_path / "without")
    assert with_rows == without_rows and with_model == without_model
    assert any(tag.startswith("memory/") for _, tag, _ in with_rows)


def test_a_seeded_memory_run_gives_the_same_numbers_every_time(tmp_path):
    for name in ("a", "b"):
        train(
            _cfg(tmp_path, name, memory=MEMORY | {"rekey": False, "orth_samples": 16}),
            FakeFactory(8),
            show_progress=False,
        )
    rows_a, model_a = _digest(tmp_path / "a")
    rows_b, model_b = _digest(tmp_path / "b")
    assert rows_a == rows_b and model_a == model_b
    assert _entries(tmp_path / "a") == _entries(tmp_path / "b")


def _entries(run_dir):
    """What the shipped buffer holds, entry by entry (key, state, action, label, |A|, step)."""
    from scorecard.client import MemoryClient

    with MemoryClient("memory://") as client:
        client.import_buffer(run_dir / "buffer.scorecard", name="shipped")
        out = [
            (tuple(e.key), tuple(e.state), e.action, e.q, e.advantage, e.step) for e in client.iter_entries("shipped")
        ]
    assert out
    return out


def test_the_pipelined_collector_refuses_rollout_hooks_it_cannot_run(tmp_path):
    cfg = TrainConfig.model_validate(
        {
            "agent": SMALL_AGENT,
            "ppo": {"num_envs": 4, "num_steps": 16},
            "run": {"run_dir": str(tmp_path / "run"), "seed": 3},
        }
    )
    plan = RolloutPlan(rho=None, allow_stop=True, teacher_weight=0.0, seed=5)
    pipe = PipelinedCollector(cfg, FakeFactory(8), plan, torch_seed=1)
    try:
        agent = Agent(cfg.agent, **pipe.obs_dims)
        storage = RolloutStorage(16, 4, pipe.obs_layout, cfg.agent.hidden_size)
        with pytest.raises(ValueError, match="rollout hooks"):
            pipe.collect(agent, storage, plan, None, extension=Extensions([_Loss(1.0), _Extra(1.0, 2)]))
        pipe.collect(agent, storage, plan, None, extension=Extensions([_Loss(1.0)]))  # update-only: fine
    finally:
        pipe.close()
