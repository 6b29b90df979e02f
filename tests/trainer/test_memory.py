"""The scorecard memory module of the agent, on the embedded backend unless noted."""

import math

import numpy as np
import pytest
import torch
from helpers import TINY_AGENT, fake_obs, memory_agent, tiny_memory_checkpoint

from scorecard.client import MemoryClient
from scorecard.trainer.agent import Agent
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.envs import obs_layout
from scorecard.trainer.fake_env import make_fake_vector_env
from scorecard.trainer.memory.online import EpisodeTrace, OnlineConfig, select_online
from scorecard.trainer.memory.runtime import TrainingMemory, retrieve_pooled
from scorecard.trainer.memory.selection import saturated_q, sparse_gae, top_fraction
from scorecard.trainer.memory_heads import orthogonality_loss
from scorecard.trainer.ppo import make_sequences
from scorecard.trainer.rollout import RolloutState, RolloutStorage, collect_rollout
from scorecard.trainer.scalars import read_scalars

SHORT = {"max_steps": 30}  # episodes of the real simulator cut short: the agents never STOP


def _filled(agent: Agent, client: MemoryClient, n: int = 12, name: str = "buf") -> TrainingMemory:
    mem = TrainingMemory(agent, client, name)
    gen = torch.Generator().manual_seed(1)
    states = torch.randn(n, agent.memory.query_dim, generator=gen)
    keys = agent.memory.project(states).detach().numpy()
    client.store(name, keys, np.arange(n) % 29, np.linspace(-1, 1, n), states=states.numpy())
    return mem


def _rollout(mem: TrainingMemory, agent: Agent, steps: int, envs: int, seed: int) -> RolloutStorage:
    """One rollout of the fake env with the memory plugged in."""
    vec = make_fake_vector_env(envs, budget=5, seed=seed)
    obs, _ = vec.reset(seed=seed)
    storage = RolloutStorage(steps, envs, obs_layout(vec), 16, 6, history=8)
    mem.attach(storage)
    collect_rollout(vec, agent, storage, RolloutState.initial(obs, agent), extension=mem)
    return storage


# --- selection ---------------------------------------------------------------------------------


def test_saturated_q_is_tanh_of_value_plus_advantage():
    v, a = torch.tensor([0.0, 2.0, -3.0]), torch.tensor([0.5, 10.0, 1.0])
    torch.testing.assert_close(saturated_q(v, a), torch.tanh(torch.tensor([0.5, 12.0, -2.0])))
    assert saturated_q(torch.tensor([100.0]), torch.tensor([0.0])).item() == pytest.approx(1.0)


def test_top_fraction_takes_ceil_p_largest_stably():
    scores = torch.tensor([[0.1, 5.0], [3.0, 5.0], [0.0, 1.0]])
    t, b = top_fraction(scores, 0.5)  # ceil(0.5 * 6) = 3: both 5.0s (index order), then 3.0
    assert list(zip(t.tolist(), b.tolist())) == [(0, 1), (1, 1), (1, 0)]
    (i,) = top_fraction(torch.tensor([1.0, 2.0, 3.0]), 0.05)  # at least one
    assert i.tolist() == [2]
    (i,) = top_fraction(torch.tensor([9.0, 2.0, 3.0]), 0.5, valid=torch.tensor([False, True, True]))
    assert i.tolist() == [2]


def test_fill_selects_top_p_by_abs_advantage_with_k_step_offset():
    agent = memory_agent(lookahead=2, top_p=0.25)
    storage = RolloutStorage(4, 2, {"goal": ((3,), torch.float32)}, 16, 6, history=8)
    storage.hiddens = torch.arange(8.0)[:, None].repeat(1, 16).reshape(4, 2, 16)  # h = 2t + b
    storage.actions = torch.arange(8).reshape(4, 2)  # a = 2t + b
    storage.episode_step = torch.tensor([[0, 5], [1, 6], [2, 0], [3, 1]])  # world 1 restarts at t=2
    storage.advantages = torch.tensor([[0.0, 0.1], [0.2, -0.3], [0.0, 0.0], [-4.0, 3.0]])
    storage.values = torch.full((4, 2), 0.5)
    storage.hidden_history[:] = -1.0  # previous rollout's h
    with MemoryClient("memory://") as client:
        mem = TrainingMemory(agent, client, "buf")
        assert mem.fill_from_rollout(storage) == 2  # ceil(0.25 * 8)
        entries = list(client.iter_entries("buf"))
    # Picks, largest |A| first: (t=3, b=0) then (t=3, b=1).
    # (3, 0): h and a of t - 2 = 1, world 0 -> 2 * 1 + 0 = 2.
    # (3, 1): the episode began at t = 2 (1 step ago), so t - 2 clamps to t = 2 -> 2 * 2 + 1 = 5.
    assert [e.action for e in entries] == [2, 5]
    assert [e.state[0] for e in entries] == [2.0, 5.0]
    assert [e.q for e in entries] == pytest.approx([math.tanh(0.5 - 4.0), math.tanh(0.5 + 3.0)])
    assert [e.advantage for e in entries] == pytest.approx([-4.0, 3.0])
    # The stored key is f_c of the stored state.
    key = agent.memory.project(torch.tensor(entries[0].state)[None]).detach().numpy()[0]
    np.testing.assert_allclose(entries[0].key, key, rtol=1e-5, atol=1e-6)


# --- retrieval and gradients --------------------------------------------------------------------


def test_alpha_recomputed_in_update_equals_service_alpha_at_rollout():
    agent = memory_agent(top_k=3)
    with MemoryClient("memory://") as client:
        mem = _filled(agent, client)
        storage = _rollout(mem, agent, steps=6, envs=3, seed=2)
        aux = storage.aux
        assert aux["mem_valid"].all()
        # What the service says for the same queries with the same weights:
        for t in (0, 3, 5):
            keys = agent.memory.project(aux["mem_query"][t]).detach().numpy()
            r = client.query("buf", keys, k=3)
            np.testing.assert_allclose(aux["mem_alpha"][t].numpy(), r.weights, rtol=1e-4, atol=1e-6)
            np.testing.assert_array_equal(aux["mem_actions"][t].numpy(), r.actions)
            # ... and its pooled features give the same m_hat (f_m, f_v, E linear).
            m_service, _ = retrieve_pooled(client, "buf", agent, aux["mem_query"][t], {})
            torch.testing.assert_close(m_service, storage.extras[t], rtol=1e-4, atol=1e-5)
        # The update's differentiable recompute gives back the rollout's m_hat.
        mb = make_sequences(storage, None)
        torch.testing.assert_close(mem.update_extra(mb), mb.extras, rtol=1e-5, atol=1e-6)


def test_gradients_reach_f_c_f_m_f_v_and_action_embedding():
    agent = memory_agent(top_k=3)
    with MemoryClient("memory://") as client:
        mem = _filled(agent, client)
        mb = make_sequences(_rollout(mem, agent, steps=4, envs=2, seed=3), None)
        with torch.no_grad():  # as after some training: the GRU reads its memory columns
            agent.gru.weight_ih_l0[:, -6:] = 0.5
        out = agent.unroll(mb.obs, mb.h0, mb.episode_starts, mem.update_extra(mb))
        loss = out.value.sum() + out.logits[..., 1].sum() + mem.aux_loss(mb, out)
        loss.backward()
    heads = agent.memory
    for name, param in (
        ("f_c", heads.f_c[0].weight),
        ("f_c out", heads.f_c[2].weight),
        ("f_m", heads.f_m.weight),
        ("f_v", heads.f_v.weight),
        ("E", heads.action_embedding.weight),
    ):
        assert param.grad is not None and param.grad.abs().sum() > 0, name


def test_empty_buffer_gives_zero_context():
    agent = memory_agent()
    with MemoryClient("memory://") as client:
        mem = TrainingMemory(agent, client, "empty")
        m = mem.extra(torch.randn(4, 16), fake_obs(4), None)
        assert m.shape == (4, 6) and m.abs().sum() == 0
        m2, r = retrieve_pooled(client, "empty", agent, torch.randn(4, 16), fake_obs(4))
        assert r.k == 0 and m2.abs().sum() == 0


def test_orthogonality_loss_on_known_vectors():
    eye = torch.eye(4)
    assert orthogonality_loss(eye * 3.0).item() == pytest.approx(0.0)  # orthogonal
    assert orthogonality_loss(torch.ones(5, 3)).item() == pytest.approx(1.0)  # all the same
    v = torch.tensor([[1.0, 0.0], [1.0, 1.0]])  # cos 45 deg: off-diagonal entries 1/sqrt(2)
    assert orthogonality_loss(v).item() == pytest.approx(0.5)
    x = torch.randn(6, 3, requires_grad=True)
    orthogonality_loss(x).backward()
    assert x.grad.abs().sum() > 0


def test_memory_config_sets_the_gru_extra_input():
    cfg = TrainConfig.model_validate({"memory": {"enabled": True, "feature_dim": 24}})
    assert cfg.agent.extra_features == 24
    with pytest.raises(ValueError, match="extra_features"):
        TrainConfig.model_validate({"agent": {"extra_features": 5}, "memory": {"enabled": True, "feature_dim": 24}})
    with pytest.raises(ValueError, match="lookahead"):
        TrainConfig.model_validate({"memory": {"enabled": True, "lookahead": 9}})
    assert TrainConfig().agent.extra_features == 0


@pytest.mark.parametrize("query,dim", [("obs", None), ("human", 8)])
def test_observation_query_ablations(query, dim):
    agent = memory_agent(query=query, top_k=2)
    d = agent.memory.query_dim
    assert d == (dim or agent.encoder.out_features)
    assert agent.query_features(torch.zeros(3, 16), fake_obs(3)).shape == (3, d)
    with MemoryClient("memory://") as client:
        mem = _filled(agent, client)
        storage = _rollout(mem, agent, steps=5, envs=2, seed=4)
        storage.advantages = torch.randn(5, 2)
        assert mem.fill_from_rollout(storage) == 1
        assert client.get_buffer("buf").size == 13


# --- deployment: online labelling ----------------------------------------------------------------


def _trace(n=10, collide_at=()):
    tr = EpisodeTrace()
    for t in range(n):
        tr.states.append(torch.full((4,), float(t)))
        tr.actions.append(t)
        tr.values.append(0.25 * t)  # exact in float32: equal |dV| everywhere
        tr.human_collision.append(t in collide_at)
    return tr


def test_sparse_gae_scores_the_end_of_an_episode():
    adv = sparse_gae(torch.zeros(5), success=True, terminated=True)
    # Zero critic: A_t = (gamma * lambda)^(T-1-t) * 1.
    expected = torch.tensor([(0.99 * 0.95) ** (4 - t) for t in range(5)])
    torch.testing.assert_close(adv, expected)
    assert (sparse_gae(torch.zeros(5), success=False, terminated=True) < 0).all()


def test_online_labelling_strategies_on_scripted_episodes():
    cfg = OnlineConfig(top_p=0.2, lookahead=3, scoring="value_td")
    # value_td with V_t = t / 4: every |dV| is 0.25 except the terminal step (|0 - 2.25|),
    # so the top 2 are step 9 then step 0 (stable order).
    rule = select_online(_trace(collide_at=(0,)), True, True, cfg)
    assert rule.steps.tolist() == [9, 0]
    assert rule.actions.tolist() == [6, 0]  # t_n - 3, clamped at the episode start
    assert rule.states[:, 0].tolist() == [6.0, 0.0]
    assert rule.q.tolist() == [1.0, -1.0]  # success, but a human collision at step 0
    failed = select_online(_trace(), False, True, cfg)
    assert failed.q.tolist() == [-1.0, -1.0]  # a failed episode: all -1
    value = select_online(_trace(), True, True, cfg.model_copy(update={"labels": "value"}))
    assert value.q.tolist() == pytest.approx([math.tanh(2.25), math.tanh(0.0)])
    # sgn(R) of the deployment reward r': the terminal outcome alone, blind to the collision
    # at step 0 that the rule marks.
    sign_cfg = cfg.model_copy(update={"labels": "sign_return"})
    assert select_online(_trace(collide_at=(0,)), True, True, sign_cfg).q.tolist() == [1.0, 1.0]
    assert select_online(_trace(), False, False, sign_cfg).q.tolist() == [-1.0, -1.0]
    # The trace keeps the dense training reward for the scene snapshot only: a success whose
    # every step's reward is negative is still labelled +1.
    losing = _trace()
    losing.rewards = [-1.0] * len(losing)
    assert select_online(losing, True, True, sign_cfg).q.tolist() == [1.0, 1.0]
    gae = select_online(_trace(), True, False, cfg.model_copy(update={"scoring": "sparse_gae"}))
    assert len(gae.q) == 2


def _labels_by_step(picked):
    return dict(zip(picked.steps.tolist(), picked.q.tolist()))


def test_event_labels_follow_the_contacts_after_each_stored_decision():
    # Every step picked; k = 3, so step t_n stores the decision of step max(t_n - 3, 0); a
    # window of k steps after it reaches t_n.
    cfg = OnlineConfig(top_p=1.0, lookahead=3, scoring="value_td", labels="event", event_steps=3)
    trace = _trace(n=12, collide_at=(7,))
    trace.env_collision = [t == 1 for t in range(12)]  # a bump (glass, a wall) at step 1
    # -1 where a contact lies in [t_n - k, t_n] (clamped start): t_n 0-4 see the bump at 1,
    # t_n 7-10 the person at 7; t_n 5 and 6 (decisions at 2, 3) and 11 (at 8) none.
    expected = {t: (1.0 if t in (5, 6, 11) else -1.0) for t in range(12)}
    for success in (True, False):  # the outcome does not move an event label
        assert _labels_by_step(select_online(trace, success, True, cfg)) == expected
    # The rule marks every entry of the failed episode instead.
    rule = select_online(trace, False, True, cfg.model_copy(update={"labels": "rule"}))
    assert set(rule.q.tolist()) == {-1.0}
    # event_steps = 0: only a contact caused by the stored decision's own action counts.
    zero = _labels_by_step(select_online(trace, True, True, cfg.model_copy(update={"event_steps": 0})))
    assert [t for t, q in sorted(zero.items()) if q < 0] == [4, 10]
    # A longer window reaches further after the decision, never before it: t_n 11 (decision
    # at 8) stays +1 after the person at 7.
    five = _labels_by_step(select_online(trace, True, True, cfg.model_copy(update={"event_steps": 5})))
    assert [t for t, q in sorted(five.items()) if q > 0] == [11]
    # Without a bumper signal in the trace, people alone.
    people = _labels_by_step(select_online(_trace(n=12, collide_at=(7,)), True, True, cfg))
    assert [t for t, q in sorted(people.items()) if q < 0] == [7, 8, 9, 10]
    # The default window: the decision's step and the 2 after it.
    default = _labels_by_step(
        select_online(trace, True, True, OnlineConfig(top_p=1.0, lookahead=3, scoring="value_td", labels="event"))
    )
    assert [t for t, q in sorted(default.items()) if q < 0] == [0, 1, 2, 3, 4, 8, 9, 10]


def test_context_zero_policy_matches_agent_without_memory_feature():
    from scorecard.trainer.evaluate import AgentPolicy
    from scorecard.trainer.memory.deploy import MemoryPolicy

    agent = memory_agent()
    obs = {k: v.numpy() for k, v in fake_obs(3).items()}
    a = MemoryPolicy(agent, None, None)
    b = AgentPolicy(agent)
    a.reset(3)
    b.reset(3)
    start = np.ones(3, bool)
    np.testing.assert_array_equal(a.act(obs, start), b.act(obs, start))
    torch.testing.assert_close(a.hidden, b.hidden)


# --- the real service ---------------------------------------------------------------------------


def test_curator_relabel_changes_the_retrieved_pooled_feature(server):
    agent = memory_agent(top_k=3)
    with torch.no_grad():  # give f_v a visible effect on m_hat
        agent.memory.f_v.weight.fill_(1.0)
    with MemoryClient(server.url) as client:
        _filled(agent, client, name="curated")
        h = torch.randn(1, 16)
        before, r = retrieve_pooled(client, "curated", agent, h, {})
        top = int(r.ids[0, 0])
        old_q = float(r.q[0, 0])
        client.relabel("curated", top, -old_q if old_q else 1.0, reason="curator: test")
        after, r2 = retrieve_pooled(client, "curated", agent, h, {})
    assert r2.ids[0, 0] == top and r2.q[0, 0] != pytest.approx(old_q)
    assert not torch.allclose(before, after)
    # Only the label moved: the change is f_m's response to alpha_top * delta q through f_v.
    delta_q = float(r2.pooled_q[0] - r.pooled_q[0])
    w_v = agent.memory.f_m.weight[:, -agent.memory.cfg.value_embed :] @ agent.memory.f_v.weight
    torch.testing.assert_close(after - before, (w_v[:, 0] * delta_q)[None].detach(), rtol=1e-4, atol=1e-5)


# --- end to end ----------------------------------------------------------------------------------


@pytest.mark.parametrize("collector", ["inline", "pipeline"])
def test_memory_training_run_ships_a_buffer_keyed_by_the_final_heads(tmp_path, collector):
    from scorecard.trainer.checkpoint import load_agent
    from scorecard.trainer.fake_env import FakeFactory
    from scorecard.trainer.rundir import RunDir
    from scorecard.trainer.train import train

    cfg = TrainConfig.model_validate(
        {
            "agent": TINY_AGENT,
            "ppo": {"num_envs": 4, "num_steps": 16, "total_steps": 4 * 16 * 3, "update_epochs": 1},
            "run": {"run_dir": str(tmp_path / "run"), "checkpoint_every": 64, "seed": 5, "collector": collector},
            "memory": {"enabled": True, "capacity": 32, "top_p": 0.1, "proj_dim": 8, "feature_dim": 6},
        }
    )
    res = train(cfg, FakeFactory(8), show_progress=False)
    run = RunDir(res.run_dir)  # the memory runtime writes both buffers where RunDir names them
    # The first rollout queried an empty buffer; the last one (the third) found entries, also
    # in the pipelined worker, whose copy of the buffer is one update behind the learner's.
    retrieved = read_scalars(run.scalars)["memory/retrieved_q_mean"][1]
    assert retrieved[0] == 0.0 and retrieved[-1] != 0.0, retrieved
    assert run.buffer.exists() and run.resume_buffer.exists()
    agent, loaded_cfg, _ = load_agent(run.model)
    assert agent.memory is not None and loaded_cfg.agent.extra_features == 6
    with MemoryClient("memory://") as client:
        stats = client.import_buffer(run.buffer, name="shipped")
        assert stats.size == 3 * math.ceil(0.1 * 64)
        entry = next(client.iter_entries("shipped"))
        key = agent.memory.project(torch.tensor(entry.state)[None]).detach().numpy()[0]
        np.testing.assert_allclose(entry.key, key, rtol=1e-4, atol=1e-5)
    # Resume brings the buffer back and carries on.
    cfg2 = cfg.model_copy(deep=True)
    cfg2.ppo.total_steps = 4 * 16 * 4
    assert train(cfg2, FakeFactory(8), resume=True, show_progress=False).global_step == 256


def test_two_agent_fleet_shares_one_online_buffer_on_a_real_server(server, tmp_path):
    from scorecard.trainer.memory.fleet import run_fleet

    ckpt = tiny_memory_checkpoint(tmp_path, TINY_AGENT, SHORT)
    res = run_fleet(str(ckpt), agents=2, episodes=4, episode_set="ood", memory=server.url, envs=2)
    assert res["address"] == server.url
    by_agent = res["buffer"]["by_agent"]
    assert set(by_agent) == {"robot-0", "robot-1"}
    assert by_agent == res["per_agent_stored"] and all(v > 0 for v in by_agent.values())
    assert res["buffer"]["by_source"] == {"online": sum(by_agent.values())}
    assert "| episodes | 2 | 2 | 4 |" in res["table"]
    # Every agent read the shared buffer at every step.
    assert res["buffer"]["queries_total"] > 0
    load = res["load"]
    # One query request per decision of a robot's 2 worlds, each a row of queries_total.
    assert load["robots"] == 2 and 2 * load["query_requests"] == res["buffer"]["queries_total"]
    assert 0 < load["query_ms_p50"] <= load["query_ms_p99"] and load["store_requests"] > 0
    assert res["check"] == {
        "entries": res["buffer"]["size"],
        "episodes_stored": load["store_requests"],
        "stores_replayed": 0,
        "entries_missing": 0,
        "entries_unexpected": 0,
        "episodes_mismatched": 0,
        "entries_evicted": 0,
    }


def test_fleet_split_over_site_buffers_keeps_each_robot_on_its_own(server, tmp_path):
    """buffers=2: robots 0 and 2 fill one buffer, 1 and 3 the other; each is checked whole."""
    from scorecard.trainer.memory.fleet import run_fleet

    ckpt = tiny_memory_checkpoint(tmp_path, TINY_AGENT, SHORT)
    res = run_fleet(str(ckpt), agents=4, episodes=4, episode_set="ood", memory=server.url, envs=1, buffers=2)
    assert [set(b["by_agent"]) for b in res["buffers"]] == [{"robot-0", "robot-2"}, {"robot-1", "robot-3"}]
    assert res["check"]["entries_missing"] == res["check"]["entries_unexpected"] == 0
    assert res["check"]["entries"] == sum(b["size"] for b in res["buffers"])
    with pytest.raises(ValueError, match="buffers"):
        run_fleet(str(ckpt), agents=2, episodes=2, memory=server.url, buffers=3)
