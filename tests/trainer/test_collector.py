"""Rollout collectors: the pipelined worker process collects what the inline collector would,
one update behind, and reports its failures."""

import numpy as np
import pytest
import torch
from helpers import SMALL_AGENT, store_random_entries

from scorecard.client import MemoryClient
from scorecard.trainer.agent import Agent
from scorecard.trainer.collector import InlineCollector, PipelinedCollector, RolloutPlan
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.envs import SimulatorFactory
from scorecard.trainer.fake_env import FakeFactory
from scorecard.trainer.memory.runtime import training_memory
from scorecard.trainer.rollout import RolloutStorage
from scorecard.trainer.train import train

PLAN = RolloutPlan(rho=None, allow_stop=True, teacher_weight=0.0, seed=5)
NEXT = RolloutPlan(rho=None, allow_stop=True, teacher_weight=0.0, seed=5 + 4 * 16)
FIELDS = (
    "actions",
    "logprobs",
    "rewards",
    "terminated",
    "truncated",
    "values",
    "final_values",
    "hiddens_in",
    "hiddens",
    "episode_starts",
    "episode_step",
    "next_value",
    "hidden_history",
)


def _cfg(tmp_path, total=4 * 16 * 6, **run):
    return TrainConfig.model_validate(
        {
            "agent": SMALL_AGENT,
            "ppo": {"num_envs": 4, "num_steps": 16, "total_steps": total, "learning_rate": 1e-3},
            "run": {"run_dir": str(tmp_path / "run"), "seed": 3, **run},
        }
    )


def _storage(cfg, collector):
    return RolloutStorage(
        cfg.ppo.num_steps,
        cfg.ppo.num_envs,
        collector.obs_layout,
        cfg.agent.hidden_size,
        cfg.agent.extra_features,
        cfg.ppo.hidden_history,
    )


def _same(a: RolloutStorage, b: RolloutStorage):
    for name in FIELDS:
        torch.testing.assert_close(getattr(a, name), getattr(b, name), rtol=0, atol=0, msg=name)
    for k in a.obs:
        torch.testing.assert_close(a.obs[k], b.obs[k], rtol=0, atol=0, msg=k)


def test_worker_collects_what_inline_collects_one_update_behind(tmp_path):
    cfg = _cfg(tmp_path)
    factory = FakeFactory(8)
    inline = InlineCollector(cfg, factory, PLAN)
    torch.manual_seed(0)
    agent = Agent(cfg.agent, **inline.obs_dims)
    # Inline: two rollouts in a row with the same weights (sampling noise from torch seed 11).
    torch.manual_seed(11)
    ref1, ref2 = _storage(cfg, inline), _storage(cfg, inline)
    inline.collect(agent, ref1, PLAN)
    ref2.hiddens, ref2.actions = ref1.hiddens.clone(), ref1.actions.clone()  # history carries over
    inline.collect(agent, ref2, NEXT)
    inline.close()

    pipe = PipelinedCollector(cfg, factory, PLAN, torch_seed=11)
    try:
        got = _storage(cfg, pipe)
        finished = pipe.collect(agent, got, PLAN, NEXT)
        _same(got, ref1)
        assert all("return" in e for e in finished)
        # The update changes the weights; the rollout handed back next was already under way
        # with the old ones: one update of policy lag.
        with torch.no_grad():
            for p in agent.parameters():
                p.mul_(0.0)
        pipe.collect(agent, got, NEXT, None)
        _same(got, ref2)
        assert pipe.rollout_seconds > 0 and pipe.wait_seconds >= 0
    finally:
        pipe.close()
    assert pipe._proc.poll() == 0  # the worker exited cleanly


def _memory_cfg(tmp_path):
    return TrainConfig.model_validate(
        {
            "agent": SMALL_AGENT,
            "ppo": {"num_envs": 4, "num_steps": 16, "total_steps": 4 * 16 * 6, "learning_rate": 1e-3},
            "memory": {"enabled": True, "capacity": 64, "top_k": 3},
            "run": {"run_dir": str(tmp_path / "run"), "seed": 3, "pipeline": True},
        }
    )


def test_memory_worker_retrieves_what_the_learner_stored_before_its_update(tmp_path):
    cfg = _memory_cfg(tmp_path)
    factory = FakeFactory(8)
    inline = InlineCollector(cfg, factory, PLAN)
    torch.manual_seed(0)
    agent = Agent(cfg.agent, **inline.obs_dims, memory=cfg.memory)
    memory = training_memory(agent, cfg, MemoryClient("memory://"))
    store_random_entries(memory, 20, seed=1)
    # Inline: a rollout, the learner's stores, the next rollout (the same weights throughout).
    torch.manual_seed(11)
    refs = [_storage(cfg, inline), _storage(cfg, inline)]
    for ref, plan in zip(refs, (PLAN, NEXT)):
        memory.attach(ref)
        ref.hiddens, ref.actions = refs[0].hiddens.clone(), refs[0].actions.clone()
        inline.collect(agent, ref, plan, extension=memory)
        if plan is PLAN:
            store_random_entries(memory, 20, seed=2)
    inline.close()
    memory.client.delete_buffer(memory.buffer)

    pipe = PipelinedCollector(cfg, factory, PLAN, torch_seed=11)
    learner = training_memory(agent, cfg, MemoryClient("memory://"))
    store_random_entries(learner, 20, seed=1)
    try:
        got = _storage(cfg, pipe)
        learner.attach(got)
        pipe.collect(agent, got, PLAN, NEXT, extension=learner)
        _same_memory(got, refs[0])
        # A memory run's next request waits for the learner's stores (start_next, after GAE)
        # and carries them; what comes after it (more entries, the update) reaches the worker
        # with the request after.
        store_random_entries(learner, 20, seed=2)
        pipe.start_next(agent)
        store_random_entries(learner, 20, seed=3)
        with torch.no_grad():
            for p in agent.parameters():
                p.mul_(0.0)
        pipe.collect(agent, got, NEXT, None, extension=learner)
        _same_memory(got, refs[1])
        assert pipe.policy_lag == 1
    finally:
        pipe.close()
        learner.client.close()
    assert pipe._proc.poll() == 0


def _same_memory(a: RolloutStorage, b: RolloutStorage):
    _same(a, b)
    assert b.aux["mem_valid"].all()  # every query found its top-K in the buffer
    for k in ("mem_query", "mem_states", "mem_actions", "mem_q", "mem_valid", "mem_alpha"):
        torch.testing.assert_close(a.aux[k], b.aux[k], rtol=0, atol=0, msg=k)
    torch.testing.assert_close(a.extras, b.extras, rtol=0, atol=0)


def test_worker_rebuilds_worlds_on_a_new_density_and_masks_stop(tmp_path):
    cfg = _cfg(tmp_path)
    pipe = PipelinedCollector(cfg, FakeFactory(8), PLAN, torch_seed=1)
    try:
        agent = Agent(cfg.agent, **pipe.obs_dims)
        storage = _storage(cfg, pipe)
        no_stop = RolloutPlan(rho=0.1, allow_stop=False, teacher_weight=0.0, seed=9)
        pipe.collect(agent, storage, PLAN, no_stop)
        pipe.collect(agent, storage, no_stop, None)
        assert not (storage.actions == cfg.agent.stop_action).any()
        assert storage.episode_starts[0].all()  # new worlds: every episode restarts
        pipe.collect(agent, storage, PLAN, NEXT)  # the worker is off on NEXT ...
        with pytest.raises(RuntimeError, match="collecting"):
            pipe.collect(agent, storage, PLAN, None)  # ... so asking for PLAN is an error
    finally:
        pipe.close()


def test_pipeline_refuses_what_it_cannot_do(tmp_path):
    cfg = _cfg(tmp_path)
    with pytest.raises(TypeError, match="pickles"):
        PipelinedCollector(cfg, lambda n, r, s: None, PLAN, torch_seed=0)
    pipe = PipelinedCollector(cfg, FakeFactory(8), PLAN, torch_seed=0)  # built without memory
    try:
        agent = Agent(_memory_cfg(tmp_path).agent, **pipe.obs_dims, memory=_memory_cfg(tmp_path).memory)
        memory = training_memory(agent, _memory_cfg(tmp_path), MemoryClient("memory://"))
        with pytest.raises(ValueError, match="memory.enabled=False"):
            pipe.collect(agent, _storage(cfg, pipe), PLAN, None, extension=memory)
    finally:
        pipe.close()


def test_worker_failure_reaches_the_trainer(tmp_path):
    cfg = _cfg(tmp_path)
    with pytest.raises(RuntimeError, match="no_such_option"):
        PipelinedCollector(cfg, SimulatorFactory({"no_such_option": 1}), PLAN, torch_seed=0)


def test_pipelined_training_improves_the_trivial_task(tmp_path):
    # The PPO smoke task of test_train.py (20 updates of 256 steps) with rollouts one update
    # behind: reward per step must still rise well above chance (1/29 ~ 0.034).
    cfg = TrainConfig.model_validate(
        {
            "agent": SMALL_AGENT,
            "ppo": {
                "num_envs": 8,
                "num_steps": 32,
                "total_steps": 8 * 32 * 20,
                "learning_rate": 1e-3,
                "update_epochs": 4,
                "num_minibatches": 2,
            },
            "run": {"run_dir": str(tmp_path / "run"), "seed": 3, "pipeline": True},
        }
    )
    res = train(cfg, FakeFactory(16), show_progress=False)
    assert res.global_step == 8 * 32 * 20
    per_step = [e["return"] / e["length"] for e in res.episodes]
    first, last = np.mean(per_step[:30]), np.mean(per_step[-30:])
    assert first < 0.08
    assert last > 2 * first and last > 0.1, (first, last)
    assert (tmp_path / "run" / "model.pt").exists()


def test_run_section_names_the_collector():
    run = TrainConfig.model_validate({}).run
    assert run.collector_kind == "inline" and run.ray.address is None and run.ray.workers == 1
    assert TrainConfig.model_validate({"run": {"pipeline": True}}).run.collector_kind == "pipeline"
    ray = TrainConfig.model_validate(
        {"ppo": {"num_envs": 8}, "run": {"collector": "ray", "ray": {"address": "10.0.0.1:6379", "workers": 4}}}
    ).run
    assert ray.collector_kind == "ray" and ray.ray.address == "10.0.0.1:6379"
    with pytest.raises(ValueError, match="run.pipeline is true but run.collector is 'ray'"):
        TrainConfig.model_validate({"run": {"pipeline": True, "collector": "ray"}})
    with pytest.raises(ValueError, match="does not split evenly"):
        TrainConfig.model_validate({"ppo": {"num_envs": 16}, "run": {"collector": "ray", "ray": {"workers": 3}}})
    with pytest.raises(ValueError, match="collector"):
        TrainConfig.model_validate({"run": {"collector": "threads"}})


def test_memory_runs_take_any_collector_and_address():
    # Every collector's workers answer their queries from a copy of the learner's buffer, so
    # an embedded buffer serves a pipelined or a Ray run as well as a service does.
    for collector in ("inline", "pipeline", "ray"):
        for address in ("memory://", "http://10.0.0.2:8750"):
            cfg = TrainConfig.model_validate(
                {"memory": {"enabled": True, "address": address}, "run": {"collector": collector}}
            )
            assert cfg.run.collector_kind == collector
    with pytest.raises(ValueError, match="site memory .* not ray"):
        TrainConfig.model_validate({"memory": {"enabled": True, "site_radius": 2.0}, "run": {"collector": "ray"}})


def test_sim_prefetch_and_pacing_reach_the_worlds_of_every_collector(tmp_path):
    """run.sim_prefetch and env.step_period_s reach the worlds of the trainer's factory, and the
    factory still pickles (the pipelined worker and Ray actors build their worlds from it)."""
    import pickle

    from scorecard.trainer.envs import training_factory

    cfg = _cfg(tmp_path, sim_prefetch=True)
    cfg.env.step_period_s = 0.25
    envs = pickle.loads(pickle.dumps(training_factory(cfg)))(2, None, 0)
    try:
        assert envs._prefetch is not None and envs._prefetch._proc.poll() is None
        assert envs.step_period == 0.25
    finally:
        envs.close()
    default = TrainConfig.model_validate({})
    assert default.run.sim_prefetch is False and default.env.step_period_s == 0.0
