"""The memory module at run time: the agent's side of the scorecard memory, talking to the
buffer only through the client SDK (embedded by default, a shared service over HTTP).

Training (`TrainingMemory`, an extension of the training loop: src/scorecard/trainer/extension.py):
  rollout  `extra`: query with f_c(h_{t-1}); the service picks the top-K; m_hat_t is computed
           from the retrieved raw states with the current heads (`pooled_from_entries`), and
           the retrieval is kept in the rollout storage.
  fill     `after_gae`: the top p% of the rollout's steps by |A| are stored: key f_c(h_{t_n-k}),
           action a_{t_n-k}, label Q_bar_{t_n} = tanh(V + A), raw state h_{t_n-k}.
  usage    `before_update`: is the memory used, by the weights before the update (those that
           collected the rollout inline; one update newer in a pipelined run, whose worker is
           off on the next rollout by then: it waits for the fill, not for this).
  update   `update_extra`: alpha and m_n are recomputed differentiably over the same retrieved
           entries, so f_c, f_m, f_v and E learn; `aux_loss`: L_orth on the rollout's query
           features; `clip_gradients`: the memory's clip and per-part gradient norms.
  rekey    `after_update`, optional (off by default, beyond the paper): re-key the buffer with
           the new f_c.
  ship     `save` / `finish`: the buffer beside last.pt (resume) and, re-keyed with the final
           f_c, beside model.pt.

The service's pooled features (alpha-weighted means) are not used in training: they are
computed from the stored keys (f_c of the time of storage) and carry no gradient, while the
rollout's m_hat must be the one the update recomputes (docs/memory-agent.md, "Served pooled
features, or the recompute"). Deployment (`retrieve_pooled`) takes m_hat_t straight from them.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from scorecard.client import MemoryClient, Retrieval

from ..agent import Agent, AgentOutput
from ..config import MemoryConfig, TrainConfig
from ..extension import Extension
from ..memory_heads import MemoryHeads, orthogonality_loss
from ..ppo import Minibatch
from ..rollout import Obs, RolloutStorage
from ..rundir import RunDir
from .gradients import MemoryGradClip
from .scene import TrainingScenes
from .selection import saturated_q, top_fraction
from .usage import rollout_usage


def training_memory_buffer(cfg: TrainConfig) -> str:
    """A training run's buffer: named after its seed, so that runs sharing one memory service
    do not mix."""
    return f"{cfg.memory.buffer}-seed{cfg.run.seed}"


def training_memory(agent: Agent, cfg: TrainConfig, client: MemoryClient) -> TrainingMemory:
    """The run's `TrainingMemory` on `client`: the learner's, or a rollout process's own."""
    return TrainingMemory(
        agent,
        client,
        training_memory_buffer(cfg),
        agent_id=f"seed{cfg.run.seed}",
        map_repeat=cfg.env.sim.get("map_repeat"),
    )


def heads_of(agent: Agent) -> MemoryHeads:
    if agent.memory is None:
        raise ValueError("this agent has no memory heads (memory.enabled was false)")
    return agent.memory


def ensure_buffer(client: MemoryClient, name: str, agent: Agent) -> None:
    """Create the buffer for this agent's heads (idempotent for an identical config)."""
    heads = heads_of(agent)
    client.create_buffer(
        name,
        dim=heads.cfg.proj_dim,
        num_actions=heads.num_actions,
        capacity=heads.cfg.capacity,
        state_dim=heads.query_dim,
    )


def site_positions(obs: Mapping[str, Any]) -> np.ndarray:
    """(B, 2) robot positions in the site map's frame, from the `site_pose` observation."""
    if "site_pose" not in obs:
        raise KeyError(
            "memory.site_radius needs the simulator's 'site_pose' observation: run the "
            "agent with the site facts on (env.sim.site.enabled)"
        )
    pose = obs["site_pose"]
    pose = pose.numpy() if isinstance(pose, torch.Tensor) else np.asarray(pose)
    return np.asarray(pose[..., :2], np.float64)


def site_filter(cfg: MemoryConfig, obs: Mapping[str, Any]) -> dict[str, Any]:
    """The query's `near` filter under site memory (memory.site_radius); none without it."""
    if cfg.site_radius is None:
        return {}
    return {"near": site_positions(obs), "radius": cfg.site_radius}


def retrieve_pooled(
    client: MemoryClient, buffer: str, agent: Agent, h_prev: torch.Tensor, obs: Obs
) -> tuple[torch.Tensor, Retrieval]:
    """Deployment path: m_hat_t (B, M) from the service's pooled features."""
    heads = heads_of(agent)
    with torch.no_grad():
        query = heads.project(agent.query_features(h_prev, obs))
        r = client.query(buffer, query.numpy(), k=heads.cfg.top_k, tau=heads.tau_value(), **site_filter(heads.cfg, obs))
        nonempty = torch.as_tensor(r.found > 0)  # a near query may find nothing for some rows
        m_hat = heads.pooled_from_service(
            torch.as_tensor(r.pooled_key),
            torch.as_tensor(r.pooled_action_hist),
            torch.as_tensor(r.pooled_q),
            nonempty,
            signed_histogram(r, heads.num_actions),
        )
    return m_hat, r


def signed_histogram(r: Retrieval, num_actions: int) -> torch.Tensor:
    """sum_n alpha_n q_n onehot(a_n) per query (B, A), from the retrieval's per-entry columns."""
    hist = torch.zeros(r.batch_size, num_actions)
    if r.k:
        hist.scatter_add_(1, torch.as_tensor(r.actions).long(), torch.as_tensor(r.weights * r.q, dtype=torch.float32))
    return hist


def entries_from_retrieval(
    r: Retrieval, top_k: int, state_dim: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(states (B, K, D), actions (B, K), q (B, K), valid (B, K)), padded to K."""
    b, k = r.batch_size, r.k
    states = torch.zeros(b, top_k, state_dim)
    actions = torch.zeros(b, top_k, dtype=torch.long)
    q = torch.zeros(b, top_k)
    valid = torch.zeros(b, top_k, dtype=torch.bool)
    if k:
        if r.states is None or r.states.shape[-1] != state_dim:
            raise ValueError(
                "the buffer's entries carry no raw states of the query size; training recomputes keys from them"
            )
        states[:, :k] = torch.as_tensor(r.states)
        actions[:, :k] = torch.as_tensor(r.actions)
        q[:, :k] = torch.as_tensor(r.q)
        valid[:, :k] = torch.as_tensor(r.valid)  # short rows of a near query are padded
    return states, actions, q, valid


class TrainingMemory(Extension):
    """One training run's buffer and the hooks that plug it into rollout, GAE and PPO (the
    module docstring lists them in the order a training iteration calls them). A Ray rollout
    actor keeps one too, for the rollout's queries only."""

    def __init__(
        self, agent: Agent, client: MemoryClient, buffer: str, agent_id: str = "trainer", map_repeat: int | None = None
    ):
        """`map_repeat`: the training worlds' episodes per map (env.sim.map_repeat), needed by
        site memory (memory.site_radius) to tell one world's maps apart."""
        self.agent = agent
        self.heads = heads_of(agent)
        self.cfg: MemoryConfig = self.heads.cfg
        self.client = client
        self.buffer = buffer
        self.agent_id = agent_id
        self.storage: RolloutStorage | None = None
        self.scenes = TrainingScenes(self.cfg.lookahead, agent_id, within_rollout=self.cfg.query != "hidden")
        if self.cfg.site_radius is not None and map_repeat is None:
            raise ValueError(
                "site memory (memory.site_radius) trains on repeated maps: set "
                "env.sim.map_repeat, so that a world's earlier episodes on a map can "
                "tell about its later ones"
            )
        self.regions = SiteRegions(map_repeat) if self.cfg.site_radius is not None and map_repeat is not None else None
        self.grad_clip = MemoryGradClip(self.cfg.max_grad_norm)
        self.usage: dict[str, float] = {}  # of the last rollout, by the policy that collected it
        ensure_buffer(client, buffer, agent)

    # -- rollout -------------------------------------------------------------------------------

    def attach(self, storage: RolloutStorage) -> None:
        """Allocate the per-step retrieval tensors in the rollout storage."""
        t, b, k, d = storage.num_steps, storage.num_envs, self.cfg.top_k, self.heads.query_dim
        storage.aux.update(
            {
                "mem_query": torch.zeros(t, b, d),
                "mem_states": torch.zeros(t, b, k, d),
                "mem_actions": torch.zeros(t, b, k, dtype=torch.long),
                "mem_q": torch.zeros(t, b, k),
                "mem_valid": torch.zeros(t, b, k, dtype=torch.bool),
                "mem_alpha": torch.zeros(t, b, k),
            }
        )
        self.scenes.attach(storage)
        if self.regions is not None:
            self.regions.attach(storage)
        self.storage = storage

    def _near(self, obs: Obs, t: int | None) -> dict[str, Any]:
        """Site memory's `near` filter for this step's query (none without site memory)."""
        if self.regions is None:
            return {}
        assert self.storage is not None
        xy = site_positions(obs)
        if t is not None:
            self.regions.step(self.storage, t)
            regions = None
        else:  # a bootstrap value: every world after the rollout, or the worlds just truncated
            regions = self.regions.of_bootstrap(self.storage, len(xy))
        return {"near": self.regions.place(xy, regions), "radius": self.cfg.site_radius}

    @torch.no_grad()
    def extra(self, h_prev: torch.Tensor, obs: Obs, t: int | None) -> torch.Tensor:
        """m_hat_t for every world (the GRU's extra input); records step t's retrieval."""
        feats = self.agent.query_features(h_prev, obs)
        r = self.client.query(
            self.buffer,
            self.heads.project(feats).numpy(),
            k=self.cfg.top_k,
            tau=self.heads.tau_value(),
            include_states=True,
            **self._near(obs, t),
        )
        states, actions, q, valid = entries_from_retrieval(r, self.cfg.top_k, self.heads.query_dim)
        m_hat, alpha = self.heads.pooled_from_entries(feats, states, actions, q, valid)
        if t is not None and self.storage is not None:
            aux = self.storage.aux
            aux["mem_query"][t], aux["mem_states"][t] = feats, states
            aux["mem_actions"][t], aux["mem_q"][t], aux["mem_valid"][t] = actions, q, valid
            aux["mem_alpha"][t] = alpha
        return m_hat

    # -- update --------------------------------------------------------------------------------

    def before_update(self, storage: RolloutStorage, action_mask: torch.Tensor | None) -> None:
        self.usage = rollout_usage(self.agent, storage, action_mask)

    def after_gae(self, storage: RolloutStorage) -> None:
        """The paper: fill after each rollout batch, then update."""
        self.fill_from_rollout(storage)

    def update_extra(self, mb: Minibatch) -> torch.Tensor:
        """m_hat recomputed with gradients over the entries retrieved at rollout time (the
        top-K choice itself is not differentiated): at the first epoch, the rollout's."""
        a = mb.aux
        m_hat, _ = self.heads.pooled_from_entries(
            a["mem_query"], a["mem_states"], a["mem_actions"], a["mem_q"], a["mem_valid"]
        )
        return m_hat

    def aux_loss(self, mb: Minibatch, out: AgentOutput) -> torch.Tensor:
        """orth_coef * L_orth on a sample of the minibatch's queries."""
        if not self.cfg.orth_coef:
            return torch.zeros(())
        feats = mb.aux["mem_query"].reshape(-1, self.heads.query_dim)
        if feats.shape[0] > self.cfg.orth_samples:
            feats = feats[torch.randperm(feats.shape[0])[: self.cfg.orth_samples]]
        return self.cfg.orth_coef * orthogonality_loss(self.heads.project(feats))

    def clip_gradients(self, agent: Agent, max_norm: float) -> dict[str, float]:
        """`MemoryGradClip`: the global clip or the memory's part on its own, and the norms."""
        return self.grad_clip(agent, max_norm)

    def scalars(self, storage: RolloutStorage) -> dict[str, float]:
        """The rollout's usage figures, the buffer's size, tau and the retrieved labels' mean."""
        valid = storage.aux["mem_valid"]
        stats = self.client.get_buffer(self.buffer)
        out = {
            **self.usage,
            "size": float(stats.size),
            "tau": self.heads.tau_value(),
            "retrieved_q_mean": float(storage.aux["mem_q"][valid].mean()) if valid.any() else 0.0,
        }
        return {f"memory/{k}": v for k, v in out.items()}

    def after_update(self, storage: RolloutStorage) -> None:
        if self.cfg.rekey:
            self.rekey()

    # -- filling -------------------------------------------------------------------------------

    def entry_states(self, storage: RolloutStorage) -> tuple[torch.Tensor, torch.Tensor]:
        """(state, action) of step t - k for every (t, b), clamped to the episode's first step.

        With the paper's hidden-state query the state is h_{t-k} (kept across rollouts); the
        observation-feature ablations use the query feature of step t - k, clamped to the
        rollout's first step as well (those features keep no history)."""
        k = self.cfg.lookahead
        if self.cfg.query == "hidden":
            return storage.lookback(k)
        idx = storage.lookback_steps(k)
        cols = torch.arange(storage.num_envs)[None, :].expand_as(idx)
        return storage.aux["mem_query"][idx, cols], storage.actions[idx, cols]

    def entry_positions(self, storage: RolloutStorage, t_idx: torch.Tensor, b_idx: torch.Tensor) -> np.ndarray | None:
        """Site memory: the map position of step t - k of every picked (t, b), where its state
        comes from (clamped to the rollout's first step: observations keep no history across
        rollouts, so an entry whose state is older gets the position of up to k steps later)."""
        if self.regions is None:
            return None
        back = storage.lookback_steps(self.cfg.lookahead)[t_idx, b_idx]
        xy = site_positions({"site_pose": storage.obs["site_pose"][back, b_idx]})
        return self.regions.place(xy, storage.aux[SiteRegions.AUX][back, b_idx].numpy())

    @torch.no_grad()
    def fill_from_rollout(self, storage: RolloutStorage, step: int | None = None) -> int:
        """Store the top p% of the rollout's steps by |A| (call after GAE). Returns the count."""
        t_idx, b_idx = top_fraction(storage.advantages.abs(), self.cfg.top_p)
        states, actions = self.entry_states(storage)
        q = saturated_q(storage.values, storage.advantages)[t_idx, b_idx]
        metas = self.scenes.build(storage, t_idx, b_idx, actions[t_idx, b_idx], q)  # every rollout
        if len(t_idx) == 0:
            return 0
        s = states[t_idx, b_idx]
        self.client.store(
            self.buffer,
            self.heads.project(s).numpy(),
            actions[t_idx, b_idx].numpy(),
            q.numpy().astype(np.float64),
            advantages=storage.advantages[t_idx, b_idx].numpy(),
            sources="train",
            agent_ids=self.agent_id,
            steps=storage.episode_step[t_idx, b_idx].numpy(),
            states=s.numpy(),
            metas=metas,
            positions=self.entry_positions(storage, t_idx, b_idx),
        )
        return len(t_idx)

    # -- maintenance ---------------------------------------------------------------------------

    @torch.no_grad()
    def rekey(self) -> int:
        """Re-key every entry with the current f_c from its raw state (one atomic batch)."""
        return rekey_buffer(self.client, self.buffer, self.heads)

    def export(self, path: str | Path) -> Path:
        self.client.export_buffer(self.buffer, path)
        return Path(path)

    def save(self, run_dir: Path) -> None:
        self.export(RunDir(run_dir).resume_buffer)

    def finish(self, run_dir: Path) -> None:
        """The buffer that ships: keyed with the final f_c, so deployment retrieval (the
        service's own cosine top-K) matches what the shipped heads compute."""
        self.rekey()
        self.export(RunDir(run_dir).buffer)
        self.client.close()


class SiteRegions:
    """Site memory in training: one buffer holds every training world's sites, so each (world,
    map) gets a region of the position frame of its own, `SPACING` metres from any other. A
    `near` query (radius << SPACING) then only ever finds entries of the map the robot is on,
    as with a buffer per site. A world plays `map_repeat` episodes on a map before it moves to
    a fresh one (env.sim.map_repeat): its episode starts, counted here, tell which map it is on."""

    SPACING = 1000.0  # m between regions: maps are at most 30 m on a side
    AUX = "site_region"  # (T, B) the region of every rollout step, for the stored entries

    def __init__(self, map_repeat: int):
        self.map_repeat = map_repeat
        self.starts: np.ndarray | None = None  # episodes started per world
        self.last_t = 0  # the rollout step last queried

    def attach(self, storage: RolloutStorage) -> None:
        storage.aux[self.AUX] = torch.zeros(storage.num_steps, storage.num_envs, dtype=torch.long)
        self.starts = np.zeros(storage.num_envs, np.int64)

    def step(self, storage: RolloutStorage, t: int) -> None:
        """Count step t's episode starts and record every world's region at t."""
        assert self.starts is not None
        self.starts += storage.episode_starts[t].numpy().astype(np.int64)
        storage.aux[self.AUX][t] = torch.as_tensor(self.current())
        self.last_t = t

    def of_bootstrap(self, storage: RolloutStorage, rows: int) -> np.ndarray:
        """Regions of a bootstrap query: all worlds (the value after the rollout) or, for fewer
        rows, the worlds the time limit cut at the last step queried, in world order (as
        `collect_rollout` asks for their values right after that step)."""
        regions = self.current()
        if rows == len(regions):
            return regions
        t = self.last_t
        cut = np.flatnonzero((storage.truncated[t] & ~storage.terminated[t]).numpy())
        if len(cut) != rows:
            raise RuntimeError(f"a bootstrap query of {rows} rows, but {len(cut)} worlds were truncated at step {t}")
        return regions[cut]

    def current(self) -> np.ndarray:
        """(B,) the region each world is in now: its world index and its map block."""
        assert self.starts is not None
        blocks = np.maximum(self.starts - 1, 0) // self.map_repeat
        return np.arange(len(self.starts)) * 100_000 + blocks

    def place(self, xy: np.ndarray, regions: np.ndarray | None = None) -> np.ndarray:
        """(N, 2) map positions moved into their regions (default: every world's current one)."""
        region = self.current() if regions is None else np.asarray(regions)
        offset = np.stack([region * self.SPACING, np.zeros(len(region))], axis=1)
        return np.asarray(xy, np.float64) + offset


@torch.no_grad()
def rekey_buffer(client: MemoryClient, buffer: str, heads: MemoryHeads) -> int:
    ids, states = [], []
    for entry in client.iter_entries(buffer):
        if entry.state is not None:
            ids.append(entry.id)
            states.append(np.asarray(entry.state, np.float32))
    if not ids:
        return 0
    keys = heads.project(torch.as_tensor(np.stack(states))).numpy()
    return client.rekey(buffer, ids, keys).updated
