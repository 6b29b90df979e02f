import torch
from helpers import fake_obs

from scorecard.trainer.config import AgentConfig
from scorecard.trainer.encoders import HumanEncoder, ObservationEncoder, ScanEncoder


def test_observation_encoder_shapes_any_leading_dims():
    cfg = AgentConfig()
    enc = ObservationEncoder(cfg)
    assert enc(fake_obs(5)).shape == (5, enc.out_features)
    assert enc(fake_obs(3, 4)).shape == (3, 4, enc.out_features)


def test_scan_encoder_is_circular():
    # Rolling the scan by the total stride (8 beams) rolls the conv features exactly: only true
    # with circular padding (zero padding would treat beam 0 and beam 71 as a border).
    enc = ScanEncoder(72, (4, 4, 4), 16, max_range=8.0)
    scan = torch.rand(2, 72) * 8
    feats = enc.conv(scan[:, None] / 8)
    rolled = enc.conv(torch.roll(scan, 8, dims=-1)[:, None] / 8)
    torch.testing.assert_close(torch.roll(feats, 1, dims=-1), rolled)


def test_human_encoder_ignores_absent_people_and_handles_empty_scene():
    enc = HumanEncoder(trace_len=4, dim=16, heads=2, out=8).eval()
    humans = torch.randn(3, 8, 4, 2)
    mask = torch.zeros(3, 8)
    mask[:, :3] = 1
    out = enc(humans, mask)
    garbage = humans.clone()
    garbage[:, 3:] = 1e3 * torch.randn_like(garbage[:, 3:])  # absent slots: anything
    torch.testing.assert_close(enc(garbage, mask), out)
    # Permuting the present people does not change the crowd feature (set encoder).
    perm = humans.clone()
    perm[:, [0, 1, 2]] = humans[:, [2, 0, 1]]
    torch.testing.assert_close(enc(perm, mask), out, atol=1e-5, rtol=1e-5)
    # No one around: finite and the same for any padding.
    empty = torch.zeros(3, 8)
    e1, e2 = enc(humans, empty), enc(garbage, empty)
    assert torch.isfinite(e1).all()
    torch.testing.assert_close(e1, e2)
    # A present person does change it.
    assert not torch.allclose(out, e1)


def test_circular_conv_matches_torch_circular_padding_on_both_paths():
    from scorecard.trainer.encoders import CircularConv1d

    conv = CircularConv1d(3, 4, kernel_size=5, stride=2)
    ref = torch.nn.Conv1d(3, 4, 5, stride=2, padding=2, padding_mode="circular")
    ref.load_state_dict(conv.state_dict())
    for n in (4, conv.small_batch + 1):  # unfold path and conv-kernel path
        x = torch.randn(n, 3, 72)
        torch.testing.assert_close(conv(x), ref(x), atol=1e-5, rtol=1e-5)


def test_encoder_outputs_are_finite_for_edge_inputs():
    enc = ObservationEncoder(AgentConfig())
    obs = fake_obs(4, people=0)
    obs["scan"][:] = 0.0  # touching a wall everywhere
    obs["goal"][:, 0] = 0.0  # at the goal
    assert torch.isfinite(enc(obs)).all()
