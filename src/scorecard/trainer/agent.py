"""The PPO-GRU navigation agent (paper eqs. for h_t, pi and V), without explicit memory.

    h_t   = GRU(h_{t-1}, [enc(o_t) .. x_t])     x_t: optional extra feature (memory m_hat_t)
    a_t  ~ pi(. | h_t)                           linear actor head, categorical over 29 actions
    V_t   = phi(h_t)                             linear critic head

`step` advances one decision for a batch of worlds (rollout); `unroll` replays whole sequences
with the hidden state reset at episode starts, in a single GRU call (PPO update).
Both give the same numbers for the same inputs; a test holds them to that.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.distributions import Categorical

from .config import AgentConfig, MemoryConfig
from .encoders import ObservationEncoder, layer_init
from .memory_heads import MemoryHeads


@dataclass
class AgentOutput:
    logits: torch.Tensor  # (..., A)
    value: torch.Tensor  # (...)
    hidden: torch.Tensor  # h_t, (..., H)


class Agent(nn.Module):
    def __init__(
        self,
        cfg: AgentConfig,
        num_beams: int = 72,
        trace_len: int = 4,
        memory: MemoryConfig | None = None,
        route_hint: bool = False,
    ):
        super().__init__()
        self.cfg = cfg
        self.encoder = ObservationEncoder(cfg, num_beams, trace_len, route_hint)
        # The memory's learned heads live in the agent: one state dict, one optimizer.
        self.memory = None
        if memory is not None and memory.enabled:
            if cfg.extra_features != memory.feature_dim:
                raise ValueError("agent.extra_features must equal memory.feature_dim")
            self.memory = MemoryHeads(memory, self.query_dim(memory.query), cfg.num_actions)
        self.gru = nn.GRU(self.encoder.out_features + cfg.extra_features, cfg.hidden_size)
        for name, p in self.gru.named_parameters():
            if "weight" in name:
                nn.init.orthogonal_(p)
            else:
                nn.init.zeros_(p)
        # Small actor gain: a near-uniform initial policy; gain 1 for the critic (CleanRL/PPO).
        self.actor = layer_init(nn.Linear(cfg.hidden_size, cfg.num_actions), gain=0.01)
        self.critic = layer_init(nn.Linear(cfg.hidden_size, 1), gain=1.0)
        with torch.no_grad():
            self.actor.bias[cfg.stop_action] = cfg.stop_logit_init

    @property
    def hidden_size(self) -> int:
        return self.cfg.hidden_size

    def query_dim(self, query: str) -> int:
        return {"hidden": self.cfg.hidden_size, "obs": self.encoder.out_features, "human": self.cfg.human_features}[
            query
        ]

    @torch.no_grad()
    def query_features(self, h_prev: torch.Tensor, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """What the memory is queried with: h_{t-1} (the paper), or for the Table IV ablations
        all observation embeddings enc(o_t) or the crowd feature of the human encoder."""
        assert self.memory is not None, "agent has no memory"
        query = self.memory.cfg.query
        if query == "hidden":
            return h_prev
        if query == "obs":
            return self.encoder(obs)
        return self.encoder.humans(obs["humans"], obs["humans_mask"])

    def initial_state(self, batch: int) -> torch.Tensor:
        return torch.zeros(batch, self.cfg.hidden_size)

    def gru_input(self, obs: dict[str, torch.Tensor], extra: torch.Tensor | None) -> torch.Tensor:
        x = self.encoder(obs)
        if self.cfg.extra_features:
            if extra is None:  # context = 0: the memory feature zeroed
                extra = x.new_zeros(*x.shape[:-1], self.cfg.extra_features)
            elif self.memory is not None:
                extra = self.memory.gru_feature(extra)
            x = torch.cat([x, extra], dim=-1)
        return x

    def heads(self, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.actor(hidden), self.critic(hidden).squeeze(-1)

    def step(
        self,
        obs: dict[str, torch.Tensor],
        h_prev: torch.Tensor,
        episode_start: torch.Tensor,
        extra: torch.Tensor | None = None,
    ) -> AgentOutput:
        """One decision for B worlds. h_prev (B, H) is reset to 0 where episode_start (B,)."""
        h_in = h_prev * (1.0 - episode_start.float())[:, None]
        x = self.gru_input(obs, extra)
        _, h = self.gru(x[None], h_in[None].contiguous())
        h = h[0]
        logits, value = self.heads(h)
        return AgentOutput(logits, value, h)

    def unroll(
        self,
        obs: dict[str, torch.Tensor],
        h0: torch.Tensor,
        episode_starts: torch.Tensor,
        extra: torch.Tensor | None = None,
    ) -> AgentOutput:
        """Replay (T, B) sequences from h0 (B, H), resetting h at every episode start.

        The columns are split at episode starts into segments; all segments go through one
        GRU call, padded (segments beginning at t = 0 start from h0, the others from zeros).
        """
        x = self.gru_input(obs, extra)  # (T, B, D)
        hidden = gru_with_resets(self.gru, x, h0, episode_starts)
        logits, value = self.heads(hidden)
        return AgentOutput(logits, value, hidden)

    @staticmethod
    def distribution(logits: torch.Tensor) -> Categorical:
        return Categorical(logits=logits)


def gru_with_resets(gru: nn.GRU, x: torch.Tensor, h0: torch.Tensor, episode_starts: torch.Tensor) -> torch.Tensor:
    """h_t for every step of x (T, B, D), hidden reset to 0 where episode_starts (T, B) is set."""
    steps, batch, dim = x.shape
    starts = episode_starts.bool().clone()
    first_is_start = starts[0].clone()
    starts[0] = True  # every column opens a segment at t = 0
    # Column-major flattening so each segment is contiguous: flat index = b * T + t.
    flat_starts = starts.t().reshape(-1)
    seg = torch.cumsum(flat_starts.long(), 0) - 1  # segment id per step
    num_seg = int(seg[-1]) + 1
    seg_begin = torch.nonzero(flat_starts).squeeze(1)  # flat index of each start
    pos = torch.arange(steps * batch) - seg_begin[seg]  # position inside segment
    lengths = torch.bincount(seg, minlength=num_seg)
    padded = x.new_zeros(int(lengths.max()), num_seg, dim)
    padded[pos, seg] = x.transpose(0, 1).reshape(-1, dim)
    # Initial state per segment: h0 (masked) for the segment that opens a column, else zeros.
    h_init = h0.new_zeros(num_seg, h0.shape[-1])
    col_first_seg = seg[torch.arange(batch) * steps]
    h_init[col_first_seg] = h0 * (~first_is_start).float()[:, None]
    # Padding sits after each segment's end and the GRU is causal, so the outputs read back at
    # valid positions are exact. One padded call beats pack_padded_sequence on CPU (measured
    # ~2x on the backward pass) because the batch stays dense.
    out, _ = gru(padded, h_init[None].contiguous())
    return out[pos, seg].reshape(batch, steps, -1).transpose(0, 1)
