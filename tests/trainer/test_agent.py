import torch
from helpers import fake_obs

from scorecard.trainer.agent import Agent
from scorecard.trainer.config import AgentConfig


def _step_loop(agent, obs, h0, starts, extra=None):
    h, hs, values = h0, [], []
    for t in range(starts.shape[0]):
        o = {k: v[t] for k, v in obs.items()}
        out = agent.step(o, h, starts[t], None if extra is None else extra[t])
        h = out.hidden
        hs.append(h)
        values.append(out.value)
    return torch.stack(hs), torch.stack(values)


def test_unroll_matches_step_loop_with_resets_inside_sequence():
    torch.manual_seed(0)
    agent = Agent(AgentConfig(hidden_size=32, extra_features=5))
    T, B = 12, 4
    obs = fake_obs(T, B)
    starts = torch.zeros(T, B, dtype=torch.bool)
    starts[0, 1] = True  # column 1 begins with a new episode: h0 ignored
    starts[4, 0] = True  # resets inside the sequence
    starts[5, 2] = True
    starts[6, 2] = True  # a one-step episode
    starts[11, 3] = True  # reset on the last step
    h0 = torch.randn(B, 32)
    extra = torch.randn(T, B, 5)
    hs_ref, v_ref = _step_loop(agent, obs, h0, starts, extra)
    out = agent.unroll(obs, h0, starts, extra)
    torch.testing.assert_close(out.hidden, hs_ref, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out.value, v_ref, atol=1e-5, rtol=1e-5)


def test_reset_cuts_dependence_on_the_past():
    torch.manual_seed(1)
    agent = Agent(AgentConfig(hidden_size=16))
    T, B = 6, 2
    obs = fake_obs(T, B)
    starts = torch.zeros(T, B, dtype=torch.bool)
    starts[3] = True
    a = agent.unroll(obs, torch.randn(B, 16), starts).hidden
    obs2 = {k: v.clone() for k, v in obs.items()}
    obs2["goal"][:3] = torch.randn(3, B, 3)  # change the previous episode only
    b = agent.unroll(obs2, torch.randn(B, 16), starts).hidden
    assert not torch.allclose(a[:3], b[:3])
    torch.testing.assert_close(a[3:], b[3:])


def test_gradients_flow_through_unroll_and_stop_at_resets():
    torch.manual_seed(3)
    agent = Agent(AgentConfig(hidden_size=16))
    T, B = 5, 3
    starts = torch.zeros(T, B, dtype=torch.bool)
    starts[2, 1] = True  # column 1: a new episode begins at t = 2
    obs = fake_obs(T, B)
    obs["goal"].requires_grad_(True)
    h0 = torch.randn(B, 16, requires_grad=True)
    out = agent.unroll(obs, h0, starts)
    (out.value.sum() + out.logits.sum()).backward()
    # Every parameter takes part in the forward: each gets a finite, non-zero gradient.
    for name, p in agent.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name
    assert (h0.grad.abs().sum(-1) > 0).all()  # every column's first episode reads h0

    # From the outputs of column 1's second episode alone, the gradient reaches that episode's
    # inputs and nothing before the reset (h0, the first episode's observations) nor any other
    # column; while the GRU's recurrence still carries it back through the episode's steps.
    obs["goal"].grad, h0.grad = None, None
    agent.zero_grad()
    out = agent.unroll(obs, h0, starts)
    (out.value[2:, 1].sum() + out.logits[2:, 1].sum()).backward()
    goal = obs["goal"].grad.abs().sum(-1)  # (T, B)
    assert (goal[2:, 1] > 0).all() and torch.isfinite(obs["goal"].grad).all()
    assert (goal[:2, 1] == 0).all() and (goal[:, [0, 2]] == 0).all()
    assert (h0.grad == 0).all()
    assert agent.gru.weight_hh_l0.grad.abs().sum() > 0
    # The last step's outputs reach back to the episode's first step only through the GRU.
    obs["goal"].grad = None
    out = agent.unroll(obs, h0, starts)
    (out.value[4, 1] + out.logits[4, 1].sum()).backward()
    goal = obs["goal"].grad.abs().sum(-1)
    assert (goal[2:, 1] > 0).all() and (goal[:2, 1] == 0).all() and (goal[:, [0, 2]] == 0).all()


def test_route_hint_is_an_extra_input_that_starts_silent_when_fine_tuned(tmp_path):
    import pytest

    from scorecard.trainer.checkpoint import load_agent, save_checkpoint
    from scorecard.trainer.config import TrainConfig
    from scorecard.trainer.train import load_pretrained

    cfg = AgentConfig(hidden_size=16)
    torch.manual_seed(2)
    base = Agent(cfg)
    torch.manual_seed(2)
    hinted = Agent(cfg, route_hint=True)
    # Built last in the encoder: the other encoders initialise as without the hint.
    for k, v in base.state_dict().items():
        if k.startswith("encoder."):
            torch.testing.assert_close(hinted.state_dict()[k], v, msg=k)
    assert hinted.encoder.out_features == base.encoder.out_features + cfg.goal_features
    obs, h, start = fake_obs(3), torch.zeros(3, 16), torch.ones(3, dtype=torch.bool)
    with pytest.raises(KeyError, match="route"):
        hinted.step(obs, h, start)
    obs["route"] = torch.randn(3, 3)
    # Fine-tuned from a checkpoint without the hint, the new GRU columns start at zero.
    load_pretrained(hinted, base.state_dict())
    torch.testing.assert_close(hinted.step(obs, h, start).logits, base.step(obs, h, start).logits)
    obs["route"] = torch.randn(3, 3)
    torch.testing.assert_close(hinted.step(obs, h, start).logits, base.step(obs, h, start).logits)
    # The checkpoint remembers that the agent reads the hint.
    path = save_checkpoint(
        tmp_path / "model.pt",
        hinted,
        TrainConfig(agent=cfg),
        global_step=0,
        extra={"obs_dims": {"num_beams": 72, "trace_len": 4, "route_hint": True}},
    )
    loaded, _, _ = load_agent(path)
    torch.testing.assert_close(loaded.step(obs, h, start).logits, hinted.step(obs, h, start).logits)
