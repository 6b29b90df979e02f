import torch

from scorecard.trainer.gae import compute_gae


def test_gae_hand_computed_termination_and_truncation():
    # gamma = lambda = 0.5 keeps the arithmetic readable. Column 0: STOP at t=1, time-out at t=3
    # (final obs value 100); the value after the rollout (999, a new episode) must be ignored.
    # Column 1: one ongoing episode, bootstrapped from next_value = 8.
    rewards = torch.tensor([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    values = torch.tensor([[10.0, 0.0], [20.0, 0.0], [30.0, 0.0], [40.0, 0.0]])
    term = torch.zeros(4, 2, dtype=torch.bool)
    trunc = torch.zeros(4, 2, dtype=torch.bool)
    term[1, 0] = True
    trunc[3, 0] = True
    final_values = torch.zeros(4, 2)
    final_values[3, 0] = 100.0
    final_values[2, 1] = 555.0  # not truncated there: must be ignored
    adv, ret = compute_gae(
        rewards, values, term, trunc, final_values, next_value=torch.tensor([999.0, 8.0]), gamma=0.5, gae_lambda=0.5
    )
    # t=3: 4 + .5*100 - 40 = 14 | t=2: 3 + .5*40 - 30 + .25*14 = -3.5
    # t=1: 2 + 0 - 20 = -18 (terminated: no bootstrap, no carry) | t=0: 1 + 10 - 10 + .25*-18
    expected0 = torch.tensor([-3.5, -18.0, -3.5, 14.0])
    expected1 = torch.tensor([0.0625, 0.25, 1.0, 4.0])
    torch.testing.assert_close(adv[:, 0], expected0)
    torch.testing.assert_close(adv[:, 1], expected1)
    torch.testing.assert_close(ret, adv + values)


def test_truncation_differs_from_termination():
    r = torch.ones(3, 1)
    v = torch.full((3, 1), 5.0)
    flag = torch.zeros(3, 1, dtype=torch.bool)
    flag[-1] = True
    fv = torch.full((3, 1), 5.0)
    a_term, _ = compute_gae(r, v, flag, torch.zeros_like(flag), fv, torch.zeros(1))
    a_trunc, _ = compute_gae(r, v, torch.zeros_like(flag), flag, fv, torch.zeros(1))
    # A time-out in a state worth 5 is not a cliff: the last advantage is r + 0.99*5 - 5.
    assert abs(float(a_trunc[-1]) - (1 + 0.99 * 5 - 5)) < 1e-6
    assert float(a_term[-1]) == -4.0
    # Both flags set: termination wins.
    a_both, _ = compute_gae(r, v, flag, flag, fv, torch.zeros(1))
    torch.testing.assert_close(a_both, a_term)
