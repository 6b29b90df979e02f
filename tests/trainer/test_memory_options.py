"""The memory recipe's optional departures from the paper (each off by default) and the
scalars that tell whether the memory is used."""

import math

import numpy as np
import pytest
import torch
from helpers import TINY_AGENT, TINY_MEMORY, fake_obs, memory_agent

from scorecard.client import MemoryClient
from scorecard.trainer.agent import Agent
from scorecard.trainer.config import MemoryConfig, TrainConfig
from scorecard.trainer.fake_env import make_fake_vector_env
from scorecard.trainer.memory.gradients import MemoryGradClip
from scorecard.trainer.memory.runtime import entries_from_retrieval, retrieve_pooled
from scorecard.trainer.memory.usage import alpha_stats, decision_usage
from scorecard.trainer.ppo import clip_global
from scorecard.trainer.train import param_groups


def _store(agent: Agent, client: MemoryClient, actions, q, name: str = "buf") -> None:
    client.create_buffer(name, dim=8, num_actions=29, capacity=64, state_dim=16)
    states = torch.randn(len(actions), 16, generator=torch.Generator().manual_seed(1))
    client.store(
        name,
        agent.memory.project(states).detach().numpy(),
        np.asarray(actions),
        np.asarray(q, np.float64),
        states=states.numpy(),
    )


def test_options_are_off_by_default_and_validated():
    cfg = MemoryConfig()
    assert (cfg.input_norm, cfg.max_grad_norm, cfg.adam_eps, cfg.learn_tau, cfg.signed_action) == (
        False,
        None,
        None,
        False,
        False,
    )
    agent = memory_agent()
    names = {n for n, _ in agent.named_parameters()}
    assert not any(n.startswith(("memory.log_tau", "memory.input_norm")) for n in names)
    for bad in ({"max_grad_norm": 0}, {"adam_eps": -1e-8}, {"tau_min": 0}, {"signed_action": "x"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            MemoryConfig(**bad)


def test_input_norm_scales_m_hat_to_unit_rms_and_keeps_zero():
    agent = memory_agent(input_norm=True)
    m = torch.randn(5, 6) * 0.3
    out = agent.memory.gru_feature(m)
    torch.testing.assert_close(out.pow(2).mean(-1), torch.ones(5), rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(agent.memory.gru_feature(m * 100), out, rtol=1e-4, atol=1e-4)
    assert agent.memory.gru_feature(torch.zeros(2, 6)).abs().sum() == 0  # context = 0 stays 0
    # Without the option, the GRU reads m_hat as it is.
    torch.testing.assert_close(memory_agent().memory.gru_feature(m), m)
    # The gain is learned with the heads (their parameter group) and gets a gradient.
    obs, h = fake_obs(3), torch.zeros(3, 16)
    agent.step(obs, h, torch.zeros(3, dtype=torch.bool), torch.randn(3, 6)).logits.sum().backward()
    assert agent.memory.input_norm.weight.grad.abs().sum() > 0
    cfg = TrainConfig.model_validate({"memory": {"enabled": True, "input_norm": True, "feature_dim": 6}})
    groups = param_groups(agent, cfg)
    assert any(p is agent.memory.input_norm.weight for p in groups[1]["params"])


def test_signed_action_tells_which_retrieved_action_went_well():
    # Two buffers with the same actions and the same labels, paired the other way round: the
    # service's pooled action histogram and mean label are equal, so the paper's m_hat is too.
    pairs = {"good_first": ([1, 2], [1.0, -1.0]), "good_second": ([1, 2], [-1.0, 1.0])}
    for signed, should_differ in ((False, False), (True, True)):
        agent = memory_agent(signed_action=signed, top_k=2)
        with torch.no_grad():  # equal keys: alpha is exactly 1/2 for both entries
            agent.memory.f_c[2].weight.zero_()
            agent.memory.f_c[2].bias.fill_(1.0)
        with MemoryClient("memory://") as client:
            h = torch.randn(1, 16)
            out = {}
            for name, (actions, q) in pairs.items():
                _store(agent, client, actions, q, name)
                out[name], r = retrieve_pooled(client, name, agent, h, {})
                np.testing.assert_allclose(r.weights, [[0.5, 0.5]], rtol=1e-5)
                # Exact: the service path equals the differentiable recompute over the entries.
                rs = client.query(name, agent.memory.project(h).detach().numpy(), k=2, include_states=True)
                recomputed, _ = agent.memory.pooled_from_entries(h, *entries_from_retrieval(rs, 2, 16))
                torch.testing.assert_close(out[name], recomputed, rtol=1e-5, atol=1e-6)
        differ = not torch.allclose(out["good_first"], out["good_second"])
        assert differ == should_differ, signed


def test_learned_tau_is_a_parameter_used_by_the_service_query_and_clamped():
    agent = memory_agent(learn_tau=True, tau=0.5, top_k=4)
    heads = agent.memory
    assert heads.tau_value() == pytest.approx(0.5)
    with torch.no_grad():
        heads.log_tau.fill_(math.log(0.1))
    with MemoryClient("memory://") as client:
        _store(agent, client, [1, 2, 3, 4, 5, 6], np.linspace(-1, 1, 6))
        h = torch.randn(3, 16)
        m_service, r = retrieve_pooled(client, "buf", agent, h, {})
        rs = client.query("buf", heads.project(h).detach().numpy(), k=4, include_states=True)
        m_entries, alpha = heads.pooled_from_entries(h, *entries_from_retrieval(rs, 4, 16))
        np.testing.assert_allclose(r.weights, alpha.detach().numpy(), rtol=1e-4, atol=1e-6)
        torch.testing.assert_close(m_service, m_entries.detach(), rtol=1e-4, atol=1e-5)
        m_entries.sum().backward()
    assert heads.log_tau.grad is not None and heads.log_tau.grad != 0
    with torch.no_grad():
        heads.log_tau.fill_(math.log(1e-6))
    assert heads.tau_value() == pytest.approx(heads.cfg.tau_min)


def _gradients(agent: Agent) -> None:
    """A loss whose gradient is dominated by the critic's (as in PPO)."""
    agent.zero_grad()
    torch.manual_seed(3)
    obs, h = fake_obs(4), torch.zeros(4, 16)
    with torch.no_grad():
        agent.gru.weight_ih_l0[:, -6:] = 0.3
    m = agent.memory.scorecards(
        agent.memory.project(torch.randn(4, 16)), torch.tensor([1, 2, 3, 4]), torch.tensor([1.0, -1.0, 0.5, 0.0])
    )
    out = agent.step(obs, h, torch.zeros(4, dtype=torch.bool), m)
    (out.value.sum() + out.logits[:, 1].sum() + 1000.0 * agent.critic.bias.sum()).backward()


def test_separate_clip_keeps_the_heads_gradient_out_of_the_global_clip():
    agent = memory_agent()
    _gradients(agent)
    before = agent.memory.f_m.weight.grad.clone()
    f_m_norm = float(torch.cat([before.flatten(), agent.memory.f_m.bias.grad]).norm())
    columns_before = agent.gru.weight_ih_l0.grad[:, -6:].clone()
    stats = MemoryGradClip(None)(agent, 0.5)  # the paper's recipe: one clip
    scale = stats["memory/clip_scale"]
    assert scale < 0.01  # the critic's gradient dominates the global norm
    torch.testing.assert_close(agent.memory.f_m.weight.grad, before * scale)
    assert stats["memory/grad_norm/f_m"] == pytest.approx(f_m_norm, rel=1e-5)

    agent = memory_agent()
    _gradients(agent)
    rest_norm = math.sqrt(
        sum(
            float(p.grad.pow(2).sum())
            for n, p in agent.named_parameters()
            if not n.startswith("memory.") and p.grad is not None and n != "gru.weight_ih_l0"
        )
        + float(agent.gru.weight_ih_l0.grad[:, :-6].pow(2).sum())
    )
    stats = MemoryGradClip(10.0)(agent, 0.5)
    assert stats["memory/clip_scale"] == 1.0  # below its own norm: untouched
    torch.testing.assert_close(agent.memory.f_m.weight.grad, before)
    torch.testing.assert_close(agent.gru.weight_ih_l0.grad[:, -6:], columns_before)
    # Everything else is clipped to the global norm without the memory's part.
    clipped = math.sqrt(
        sum(
            float(p.grad.pow(2).sum())
            for n, p in agent.named_parameters()
            if not n.startswith("memory.") and n != "gru.weight_ih_l0"
        )
        + float(agent.gru.weight_ih_l0.grad[:, :-6].pow(2).sum())
    )
    assert rest_norm > 0.5 and clipped == pytest.approx(0.5, rel=1e-4)
    # And the memory's own clip bites when its norm is exceeded.
    agent = memory_agent()
    _gradients(agent)
    memory_norm = math.sqrt(
        sum(v**2 for k, v in MemoryGradClip(None)(agent, 1e9).items() if k.startswith("memory/grad_norm/"))
    )
    _gradients(agent)
    stats = MemoryGradClip(memory_norm / 4)(agent, 0.5)
    assert stats["memory/clip_scale"] == pytest.approx(0.25, rel=1e-3)
    # The default clip of a memoryless update is the old global one.
    _gradients(agent)
    assert clip_global(agent, 0.5)["grad_norm"] > 0.5


def test_adam_eps_of_the_memory_group():
    agent = memory_agent()
    cfg = TrainConfig.model_validate({"memory": {"enabled": True, "feature_dim": 6, "adam_eps": 1e-10}})
    groups = param_groups(agent, cfg)
    assert groups[1]["eps"] == 1e-10 and "eps" not in groups[0]
    opt = torch.optim.Adam(groups, lr=1e-3, eps=1e-5)
    assert [g["eps"] for g in opt.param_groups] == [1e-5, 1e-10]
    # A gradient of 1e-7 moves a parameter by ~lr with eps 1e-10, ~lr/100 with eps 1e-5.
    moved = []
    for eps in (1e-5, 1e-10):
        p = torch.nn.Parameter(torch.zeros(1))
        step = torch.optim.Adam([p], lr=1e-3, eps=eps)
        p.grad = torch.full((1,), 1e-7)
        step.step()
        moved.append(abs(float(p.detach())))
    assert moved[1] > 50 * moved[0]


def test_usage_diagnostics_measure_what_they_name():
    agent = memory_agent()
    obs, h = fake_obs(6), torch.randn(6, 16)
    m = torch.randn(6, 6)
    with torch.no_grad():
        agent.gru.weight_ih_l0[:, -6:] = 0.0
    d = decision_usage(agent, obs, h, m)
    assert d["input_share"].abs().max() == 0 and not d["action_changed"].any()
    assert d["kl"].abs().max() < 1e-6
    with torch.no_grad():  # memory columns that dominate the GRU input
        agent.gru.weight_ih_l0[:, -6:] = 5.0 * torch.randn(agent.gru.weight_ih_l0.shape[0], 6)
        agent.actor.weight.mul_(100.0)
    d = decision_usage(agent, obs, h, m)
    w = agent.gru.weight_ih_l0
    x = agent.encoder(obs)
    expected = (m @ w[:, -6:].t()).norm(dim=-1) / (x @ w[:, :-6].t()).norm(dim=-1)
    torch.testing.assert_close(d["input_share"], expected.detach())
    with_m = agent.step(obs, h, torch.zeros(6, dtype=torch.bool), m).logits.argmax(-1)
    without = agent.step(obs, h, torch.zeros(6, dtype=torch.bool), None).logits.argmax(-1)
    assert torch.equal(d["action_changed"], with_m != without) and d["action_changed"].any()
    # alpha: uniform over K gives entropy log K and top weight 1/K; one-hot gives 0 and 1.
    uniform = alpha_stats(torch.full((3, 4), 0.25), torch.ones(3, 4, dtype=torch.bool))
    assert uniform == pytest.approx({"alpha_entropy": math.log(4), "top_alpha": 0.25})
    onehot = alpha_stats(torch.eye(4)[:3], torch.ones(3, 4, dtype=torch.bool))
    assert onehot == pytest.approx({"alpha_entropy": 0.0, "top_alpha": 1.0})


def test_training_logs_the_memory_usage_scalars(tmp_path):
    from scorecard.trainer.scalars import read_scalars
    from scorecard.trainer.train import train

    cfg = TrainConfig.model_validate(
        {
            "agent": TINY_AGENT,
            "ppo": {"num_envs": 4, "num_steps": 16, "total_steps": 4 * 16 * 3, "update_epochs": 1},
            "run": {"run_dir": str(tmp_path / "run"), "checkpoint_every": 10**6, "seed": 5},
            "memory": TINY_MEMORY,
        }
    )
    train(cfg, lambda n, r, s: make_fake_vector_env(n, 8, s), show_progress=False)
    scalars = read_scalars(tmp_path / "run" / "scalars.csv")
    last = {tag: values[-1] for tag, (_, values) in scalars.items()}
    for part in ("f_c", "f_m", "f_v", "E", "tau", "gru_memory_columns"):
        assert last[f"memory/grad_norm/{part}"] > 0, part
    assert 0 < last["memory/input_share"] < 10  # fresh agent: orthogonal memory columns
    assert 0 < last["memory/alpha_entropy"] <= math.log(3) + 1e-6
    assert 1 / 3 - 1e-6 <= last["memory/top_alpha"] <= 1
    assert 0 <= last["memory/action_change_rate"] <= 1 and last["memory/kl"] >= 0
    assert 0 < last["memory/clip_scale"] <= 1 and last["loss/grad_norm"] > 0
    assert last["memory/tau"] != 1.0  # learned
    # The first update's rollout had an empty buffer: m_hat = 0, no share, no change.
    assert scalars["memory/input_share"][1][0] == 0 and scalars["memory/action_change_rate"][1][0] == 0
