import torch

from scorecard.trainer.agent import Agent
from scorecard.trainer.config import AgentConfig
from scorecard.trainer.envs import obs_layout
from scorecard.trainer.fake_env import make_fake_vector_env
from scorecard.trainer.rollout import RolloutState, RolloutStorage, collect_rollout


def test_rollout_keeps_hidden_states_and_bootstraps_truncation():
    torch.manual_seed(0)
    envs = make_fake_vector_env(3, budget=5, seed=1)
    obs, _ = envs.reset(seed=1)
    agent = Agent(AgentConfig(hidden_size=16))
    storage = RolloutStorage(7, 3, obs_layout(envs), 16, history=8)
    state = RolloutState.initial(obs, agent)
    state, eps = collect_rollout(envs, agent, storage, state)
    # hiddens_in is the state the GRU read: zero at episode starts, previous h_t otherwise.
    for t in range(7):
        for b in range(3):
            if storage.episode_starts[t, b]:
                assert storage.hiddens_in[t, b].abs().sum() == 0
            else:
                torch.testing.assert_close(storage.hiddens_in[t, b], storage.hiddens[t - 1, b])
    # A truncated step has the critic's value of its final obs; other steps 0.
    trunc = storage.truncated & ~storage.terminated
    assert trunc.any()  # budget 5 < 7 steps, unless every world pressed STOP
    assert (storage.final_values[trunc] != 0).all()
    assert (storage.final_values[~trunc] == 0).all()
    # Episode step counter restarts after each done.
    assert (storage.episode_step[storage.episode_starts] == 0).all()
    assert len(eps) == int(storage.dones.sum())

    # Next rollout: history is the tail of this one, so h_{t-k} exists for early steps.
    prev = storage.hiddens.clone()
    state, _ = collect_rollout(envs, agent, storage, state)
    torch.testing.assert_close(storage.hidden_history[-7:], prev)
    h_k, a_k = storage.lookback(6)
    for t in range(7):
        for b in range(3):
            back = min(6, int(storage.episode_step[t, b]))
            ref = storage.hiddens[t - back, b] if t - back >= 0 else prev[t - back, b]
            torch.testing.assert_close(h_k[t, b], ref)


def test_action_mask_forbids_stop_in_rollout_and_update():
    from scorecard.trainer.config import PPOConfig
    from scorecard.trainer.ppo import ppo_update

    torch.manual_seed(0)
    envs = make_fake_vector_env(4, budget=6, seed=2)
    obs, _ = envs.reset(seed=2)
    agent = Agent(AgentConfig(hidden_size=16, stop_logit_init=5.0))  # STOP would dominate
    storage = RolloutStorage(8, 4, obs_layout(envs), 16)
    mask = torch.ones(29, dtype=torch.bool)
    mask[0] = False
    state, _ = collect_rollout(envs, agent, storage, RolloutState.initial(obs, agent), action_mask=mask)
    assert (storage.actions != 0).all() and not storage.terminated.any()
    storage.set_advantages()
    # First epoch, first minibatch: the policy is unchanged, so the ratio is exactly 1 only if
    # the update applies the same mask as the rollout (approx_kl ~ 0, no clipping).
    stats = ppo_update(
        agent,
        torch.optim.SGD(agent.parameters(), lr=0.0),
        storage,
        PPOConfig(num_envs=4, num_steps=8, update_epochs=1),
        action_mask=mask,
    )
    assert abs(stats["approx_kl"]) < 1e-6 and stats["clipfrac"] == 0.0


def test_rollout_records_the_distance_left_when_an_episode_stops():
    """The failed-STOP shaping reads the geodesic distance of the step that ended an episode,
    not of the next episode the world was reset into."""
    from scorecard.simulator import SimConfig, make_vector_env

    torch.manual_seed(0)
    envs = make_vector_env(2, SimConfig(max_steps=6, crowd={"density": 0.0}), seed=3)
    obs, _ = envs.reset(seed=3)
    agent = Agent(AgentConfig(hidden_size=16, stop_logit_init=3.0))  # STOP early and often
    storage = RolloutStorage(12, 2, obs_layout(envs), 16)
    _, episodes = collect_rollout(envs, agent, storage, RolloutState.initial(obs, agent))
    distances = storage.goal_distances[storage.dones]
    assert len(distances) == len(episodes) > 0
    assert (distances > 0).all()
    finals = sorted(e["final_geodesic_distance"] for e in episodes)
    torch.testing.assert_close(torch.sort(distances).values, torch.tensor(finals, dtype=torch.float32))
