"""Rollout collection from a gymnasium vector env (autoreset SAME_STEP) into preallocated storage.

Per step t and world b the storage keeps what PPO needs and what the memory module will need:
obs, actions, logprobs, rewards, terminated / truncated / dones, values, advantages, returns,
the GRU input state `hiddens_in` (h_{t-1} after the episode-start reset: what the GRU actually
read, also the memory query) and output state `hiddens` (h_t), plus `hidden_history`: the last
few h_t of the previous rollout, so that h_{t-k} exists for the first k steps of a rollout.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from .acting import StepFn
from .agent import Agent
from .gae import compute_gae

Obs = dict[str, torch.Tensor]


# (info key, storage.aux key): per-step event flags copied when the aux tensor exists
EVENT_FLAGS = (("collision_human", "scene_collision_human"), ("collision_env", "scene_collision_env"))


def obs_to_torch(obs: dict[str, np.ndarray]) -> Obs:
    return {k: torch.as_tensor(np.asarray(v)) for k, v in obs.items()}


def index_obs(obs: Obs, idx: Any) -> Obs:
    return {k: v[idx] for k, v in obs.items()}


@dataclass
class RolloutStorage:
    num_steps: int
    num_envs: int
    obs_space: dict[str, tuple[tuple[int, ...], torch.dtype]]
    hidden_size: int
    extra_features: int = 0
    history: int = 8
    # Per-step side tensors (T, B, ...) of plug-ins (the memory's retrievals); PPO cuts them
    # into sequences along with everything else.
    aux: dict[str, torch.Tensor] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t, b, h = self.num_steps, self.num_envs, self.hidden_size
        self.obs: Obs = {k: torch.zeros((t, b, *shape), dtype=dt) for k, (shape, dt) in self.obs_space.items()}
        self.actions = torch.zeros(t, b, dtype=torch.long)
        self.logprobs = torch.zeros(t, b)
        self.rewards = torch.zeros(t, b)
        self.terminated = torch.zeros(t, b, dtype=torch.bool)
        self.truncated = torch.zeros(t, b, dtype=torch.bool)
        self.dones = torch.zeros(t, b, dtype=torch.bool)
        self.successes = torch.zeros(t, b, dtype=torch.bool)  # info["success"] of the step
        # info["geodesic_distance"] after the step (metres to the goal); 0 where envs lack it
        self.goal_distances = torch.zeros(t, b)
        self.episode_starts = torch.zeros(t, b, dtype=torch.bool)
        self.episode_step = torch.zeros(t, b, dtype=torch.long)  # steps since episode start
        self.values = torch.zeros(t, b)
        self.final_values = torch.zeros(t, b)  # V(final obs) on truncated steps
        self.advantages = torch.zeros(t, b)
        self.returns = torch.zeros(t, b)
        self.hiddens_in = torch.zeros(t, b, h)
        self.hiddens = torch.zeros(t, b, h)
        self.extras = torch.zeros(t, b, self.extra_features)
        self.next_value = torch.zeros(b)
        # Last `history` h_t / a_t of the previous rollout, oldest first.
        self.hidden_history = torch.zeros(self.history, b, h)
        self.action_history = torch.zeros(self.history, b, dtype=torch.long)

    def roll_history(self) -> None:
        """Call after using a rollout: its tail becomes the next rollout's history."""
        k = min(self.history, self.num_steps)
        self.hidden_history = torch.cat([self.hidden_history, self.hiddens[-k:]])[-self.history :]
        self.action_history = torch.cat([self.action_history, self.actions[-k:]])[-self.history :]

    def lookback_steps(self, k: int) -> torch.Tensor:
        """(T, B) rollout index of step t - k, clamped to the episode start and to t = 0
        (for per-step tensors that, unlike h and a, keep no history across rollouts)."""
        t = torch.arange(self.num_steps)[:, None]
        back = torch.minimum(torch.clamp(self.episode_step, max=k), t.expand_as(self.episode_step))
        return t - back

    def set_advantages(self, gamma: float = 0.99, gae_lambda: float = 0.95) -> None:
        """`advantages` and `returns` of the rollout just collected, by GAE (gae.py)."""
        self.advantages, self.returns = compute_gae(
            self.rewards,
            self.values,
            self.terminated,
            self.truncated,
            self.final_values,
            self.next_value,
            gamma,
            gae_lambda,
        )

    def lookback(self, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(h_{t-k}, a_{t-k}) for every (t, b), clamped to the first step of the episode."""
        if k > self.history:
            raise ValueError(f"lookback {k} exceeds kept history {self.history}")
        h = torch.cat([self.hidden_history, self.hiddens])
        a = torch.cat([self.action_history, self.actions])
        t = torch.arange(self.num_steps)[:, None]
        idx = self.history + t - torch.clamp(self.episode_step, max=k)
        cols = torch.arange(self.num_envs)[None, :].expand_as(idx)
        return h[idx, cols], a[idx, cols]


class RolloutHooks:
    """What a plug-in adds to a rollout: the rollout half of `extension.Extension`, the training
    loop's one extension point (src/scorecard/trainer/extension.py). No-ops by default."""

    def extra(self, h_prev: torch.Tensor, obs: Obs, t: int | None) -> torch.Tensor | None:
        """The GRU's extra input (B, E) for a decision from `h_prev` (B, H, after the episode-start
        reset) and `obs`, or None for none. `t` is the rollout step being recorded; None for
        the decisions that are not (the bootstrap values after a time limit and after the
        rollout). The memory: m_hat_t from the retrieval for f_c(h_{t-1})."""
        return None

    def observe(self, t: int, obs: Obs, envs: Any, storage: RolloutStorage) -> None:
        """Step t, once its decision is recorded and before the worlds step: `envs` still hold
        the state of `obs`. The teacher: its action in that state."""


@dataclass
class RolloutState:
    """What carries over from one rollout to the next."""

    obs: Obs
    episode_start: torch.Tensor  # (B,) bool: obs is the first of an episode
    hidden: torch.Tensor  # (B, H) h_{t-1} before the reset
    episode_step: torch.Tensor  # (B,) long
    episode_return: torch.Tensor = field(default_factory=lambda: torch.zeros(0))

    @classmethod
    def initial(cls, obs: dict[str, np.ndarray], agent: Agent) -> RolloutState:
        o = obs_to_torch(obs)
        b = next(iter(o.values())).shape[0]
        return cls(
            o, torch.ones(b, dtype=torch.bool), agent.initial_state(b), torch.zeros(b, dtype=torch.long), torch.zeros(b)
        )


def masked_logits(logits: torch.Tensor, action_mask: torch.Tensor | None) -> torch.Tensor:
    return logits if action_mask is None else logits.masked_fill(~action_mask, -1e9)


def episode_records(infos: dict[str, Any], done: np.ndarray) -> list[dict[str, Any]]:
    """Per-episode metric dicts of the worlds whose episode ended this step.

    gymnasium 1.x vector layout: infos["final_info"]["episode"] is a dict of per-world arrays
    and infos["final_info"]["_episode"] says which worlds have one.
    """
    final = infos.get("final_info") or {}
    ep = final.get("episode") or {}
    mask = np.asarray(final.get("_episode", np.ones(len(done), bool)), bool)
    # Numbers become floats, strings (episode id, scenario) stay; nested dicts are dropped.
    cols = {k: np.asarray(v) for k, v in ep.items() if not k.startswith("_") and not isinstance(v, dict)}
    out = []
    for i in np.nonzero(done)[0]:
        rec: dict[str, Any] = {}
        if mask[i]:
            for k, v in cols.items():
                rec[k] = float(v[i]) if v.dtype != object else v[i]
        out.append(rec)
    return out


def final_obs(infos: dict[str, Any], idx: np.ndarray) -> dict[str, np.ndarray]:
    """Stack infos["final_obs"] for worlds idx (object array of dicts, or a batched dict)."""
    fo = infos["final_obs"]
    if isinstance(fo, dict):
        return {k: np.asarray(v)[idx] for k, v in fo.items()}
    items = [fo[i] for i in idx]
    return {k: np.stack([np.asarray(it[k]) for it in items]) for k in items[0]}


@torch.inference_mode()
def collect_rollout(
    envs: Any,
    agent: Agent,
    storage: RolloutStorage,
    state: RolloutState,
    extension: RolloutHooks | None = None,
    deterministic: bool = False,
    action_mask: torch.Tensor | None = None,
    act: StepFn | None = None,
) -> tuple[RolloutState, list[dict[str, Any]]]:
    """Fill `storage` with num_steps steps of every world; return new state and ended episodes.

    `extension` is what plug-ins add (`RolloutHooks`: the memory's extra GRU input, the
    teacher's labels; the agent's own actions drive the worlds). `action_mask` (A,) bool,
    False = forbidden: used by curriculum stages without STOP; the PPO update must apply the
    same mask so log-probabilities match. `act`, if given, replaces `agent.step` for the
    decisions (src/scorecard/trainer/acting.py: the compiled forward).

    Inference mode rather than no_grad: the same numbers at a little less cost (no version
    counters or autograd bookkeeping on the forward's tensors). What leaves it (the rollout
    state, the storage written in place) is read by the update, never differentiated through."""
    storage.roll_history()
    storage.final_values.zero_()  # only truncated steps get one; no stale values from before
    storage.successes.zero_()
    storage.goal_distances.zero_()
    finished: list[dict[str, Any]] = []
    hooks = extension or RolloutHooks()
    step = act or agent.step
    obs, start, h, ep_step, ep_ret = (
        state.obs,
        state.episode_start,
        state.hidden,
        state.episode_step,
        state.episode_return,
    )
    for t in range(storage.num_steps):
        for k, v in obs.items():
            storage.obs[k][t] = v
        storage.episode_starts[t] = start
        storage.episode_step[t] = ep_step
        h_in = h * (~start).float()[:, None]
        extra = hooks.extra(h_in, obs, t)
        out = step(obs, h_in, start, extra)
        logp_all = torch.log_softmax(masked_logits(out.logits, action_mask), dim=-1)
        # Gumbel-max sampling: same distribution as Categorical.sample, a fraction of the cost.
        noise = 0.0 if deterministic else -torch.log(-torch.log(torch.rand_like(logp_all)))
        action = (logp_all + noise).argmax(-1)
        storage.hiddens_in[t] = h_in
        storage.hiddens[t] = out.hidden
        storage.values[t] = out.value
        storage.actions[t] = action
        storage.logprobs[t] = logp_all.gather(-1, action[:, None]).squeeze(-1)
        if extra is not None:
            storage.extras[t] = extra
        hooks.observe(t, obs, envs, storage)  # the worlds still hold the state of `obs`

        next_obs, reward, term, trunc, infos = envs.step(action.numpy())
        term, trunc = np.asarray(term, bool), np.asarray(trunc, bool)
        done = term | trunc
        storage.rewards[t] = torch.as_tensor(reward, dtype=torch.float32)
        storage.terminated[t] = torch.as_tensor(term)
        storage.truncated[t] = torch.as_tensor(trunc)
        storage.dones[t] = torch.as_tensor(done)
        if "success" in infos:
            storage.successes[t] = torch.as_tensor(np.asarray(infos["success"], bool))
        if "geodesic_distance" in infos:
            storage.goal_distances[t] = torch.as_tensor(np.asarray(infos["geodesic_distance"], np.float32))
        for info_key, aux_key in EVENT_FLAGS:  # only where a plug-in asked (memory scenes)
            if aux_key in storage.aux and info_key in infos:
                storage.aux[aux_key][t] = torch.as_tensor(np.asarray(infos[info_key], bool))

        cut = np.nonzero(trunc & ~term)[0]
        if len(cut):  # value of the state the time limit cut us off in (see gae.py)
            fo = obs_to_torch(final_obs(infos, cut))
            h_cut = out.hidden[cut]
            x_cut = hooks.extra(h_cut, fo, None)
            v = step(fo, h_cut, torch.zeros(len(cut), dtype=torch.bool), x_cut).value
            storage.final_values[t, torch.as_tensor(cut)] = v

        # Logged returns are the task's: the simulator's training-only shaping (its failed-STOP
        # cost) is in the reward learnt from, and left out of the return runs are compared by.
        shaping = infos.get("training_shaping")
        ep_ret = ep_ret + (
            storage.rewards[t]
            if shaping is None
            else storage.rewards[t] - torch.as_tensor(np.asarray(shaping, np.float32))
        )
        if done.any():
            for i, rec in zip(np.nonzero(done)[0], episode_records(infos, done)):
                rec.setdefault("return", float(ep_ret[i]))
                rec.setdefault("length", float(ep_step[i] + 1))
                finished.append(rec)
        done_t = torch.as_tensor(done)
        ep_ret = ep_ret * (~done_t).float()
        ep_step = torch.where(done_t, 0, ep_step + 1)
        obs, start, h = obs_to_torch(next_obs), done_t, out.hidden

    extra = hooks.extra(h * (~start).float()[:, None], obs, None)
    storage.next_value = step(obs, h, start, extra).value
    return RolloutState(obs, start, h, ep_step, ep_ret), finished
