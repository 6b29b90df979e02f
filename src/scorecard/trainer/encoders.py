"""Observation encoders: enc(o_t) in h_t = GRU(h_{t-1}, enc(o_t)).

Inputs follow the simulator's Dict observation space: "scan" (72,), "goal" (3,) [dist, cos, sin],
"odom" (4,) [x, y, cos th, sin th], "prev_action" (int), "humans" (M, T, 2), "humans_mask" (M,).
All encoders accept any leading batch shape (..., feature dims).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .config import AgentConfig


def layer_init(layer: nn.Module, gain: float = math.sqrt(2), bias: float = 0.0) -> nn.Module:
    """Orthogonal weights with an explicit gain, constant bias (the PPO implementation detail)."""
    if isinstance(layer, (nn.Linear, nn.Conv1d)):
        nn.init.orthogonal_(layer.weight, gain)
        nn.init.constant_(layer.bias, bias)
    return layer


def mlp(inp: int, out: int, hidden: int | None = None) -> nn.Sequential:
    hidden = hidden or out
    return nn.Sequential(layer_init(nn.Linear(inp, hidden)), nn.ReLU(), layer_init(nn.Linear(hidden, out)), nn.ReLU())


class CircularConv1d(nn.Conv1d):
    """Conv1d with circular padding. Small batches (a rollout step: one scan per world) go
    through unfold + one matmul, ~2.5x faster there than the conv kernel; large batches (the
    PPO update) through the conv kernel, ~1.5x faster there (measured on this CPU)."""

    small_batch = 256

    def __init__(self, c_in: int, c_out: int, kernel_size: int, stride: int):
        super().__init__(c_in, c_out, kernel_size, stride=stride)
        self.pad = kernel_size // 2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        p = self.pad
        x = torch.cat([x[..., -p:], x, x[..., :p]], dim=-1)  # wrap: beam 0 meets the last beam
        if x.shape[0] > self.small_batch:
            return F.conv1d(x, self.weight, self.bias, stride=self.stride)
        windows = x.unfold(-1, self.kernel_size[0], self.stride[0])  # (N, C, L_out, K)
        return torch.einsum("nclk,ock->nol", windows, self.weight) + self.bias[:, None]


class ScanEncoder(nn.Module):
    """1D-CNN over the LiDAR ranges with circular padding: beam 0 and beam 71 are neighbours."""

    def __init__(self, num_beams: int, channels: tuple[int, ...], out: int, max_range: float):
        super().__init__()
        self.max_range = max_range
        layers: list[nn.Module] = []
        c_in, length = 1, num_beams
        for c_out in channels:
            layers += [layer_init(CircularConv1d(c_in, c_out, kernel_size=5, stride=2)), nn.ReLU()]
            c_in, length = c_out, (length + 2 * 2 - 5) // 2 + 1
        self.conv = nn.Sequential(*layers)
        self.fc = nn.Sequential(layer_init(nn.Linear(c_in * length, out)), nn.ReLU())

    def forward(self, scan: torch.Tensor) -> torch.Tensor:
        lead = scan.shape[:-1]
        # Ranges normalised to [0, 1]; readings beyond max_range carry no extra information.
        x = (scan / self.max_range).clamp(0.0, 1.0).reshape(-1, 1, scan.shape[-1])
        return self.fc(self.conv(x).flatten(1)).reshape(*lead, -1)


class GoalEncoder(nn.Module):
    """MLP on the polar goal; distance enters both linearly (scaled) and as log1p."""

    def __init__(self, out: int):
        super().__init__()
        self.net = mlp(4, out)

    def forward(self, goal: torch.Tensor) -> torch.Tensor:
        dist = goal[..., :1].clamp(min=0.0)
        x = torch.cat([dist / 10.0, torch.log1p(dist), goal[..., 1:3]], dim=-1)
        return self.net(x)


class OdomEncoder(nn.Module):
    """MLP on the episodic pose (x, y scaled to ~unit range, heading as cos/sin)."""

    def __init__(self, out: int):
        super().__init__()
        self.net = mlp(4, out)

    def forward(self, odom: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([odom[..., :2] / 10.0, odom[..., 2:4]], dim=-1))


class _AttentionBlock(nn.Module):
    """Pre-LN transformer block (self-attention + MLP) with an optional key padding mask."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim)
        self.ff = nn.Sequential(nn.Linear(dim, 2 * dim), nn.ReLU(), nn.Linear(2 * dim, dim))

    def forward(self, x: torch.Tensor, key_valid: torch.Tensor | None = None) -> torch.Tensor:
        n, length, dim = x.shape
        q, k, v = self.qkv(self.norm1(x)).reshape(n, length, 3, self.heads, dim // self.heads).permute(2, 0, 3, 1, 4)
        # Explicit softmax attention: for sets of ~9 tokens it beats the fused CPU kernel.
        logits = (q @ k.transpose(-1, -2)) / math.sqrt(dim // self.heads)
        if key_valid is not None:
            logits = logits.masked_fill(~key_valid[:, None, None, :], float("-inf"))
        att = torch.softmax(logits, dim=-1) @ v
        x = x + self.proj(att.transpose(1, 2).reshape(n, length, dim))
        return x + self.ff(self.norm2(x))


class _LatentQueryPool(nn.Module):
    """Attention pooling of a short token sequence with a learned latent query (Wayformer's
    latent queries, one query per head). q . k with a fixed query is a linear score of the
    token, so scores and values come out of one linear layer: a few ops per call matter at
    rollout time, where the batch is only the number of worlds."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.score_value = nn.Linear(dim, heads + dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, length, dim = x.shape
        score, value = self.score_value(x).split([self.heads, dim], dim=-1)
        weight = torch.softmax(score / math.sqrt(dim // self.heads), dim=1)  # over the sequence
        value = value.reshape(n, length, self.heads, dim // self.heads)
        pooled = torch.einsum("nlh,nlhd->nhd", weight, value).reshape(n, dim)
        return F.relu(self.proj(pooled))


class HumanEncoder(nn.Module):
    """Wayformer-inspired crowd encoder.

    1. per person: embed each of the T trace points (position, distance and displacement since
       the previous point, + a learned time embedding), attention-pool the trace with a learned
       latent query into one person token;
    2. across people: self-attention over [crowd token, person tokens] with absent people masked;
       the output of the learned crowd token is the crowd feature.
    The crowd token is always a valid key, so an empty scene gives a well-defined (learned)
    feature instead of the NaNs of a fully masked softmax.
    """

    def __init__(self, trace_len: int, dim: int, heads: int, out: int):
        super().__init__()
        self.point = nn.Linear(5, dim)  # (x, y, distance, dx, dy) per trace point
        self.time = nn.Parameter(torch.zeros(trace_len, dim))
        self.temporal = _LatentQueryPool(dim, heads)
        self.social = _AttentionBlock(dim, heads)
        self.crowd_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.out = nn.Sequential(nn.LayerNorm(dim), layer_init(nn.Linear(dim, out)), nn.ReLU())
        nn.init.normal_(self.time, std=0.02)
        nn.init.normal_(self.crowd_token, std=0.02)

    def forward(self, humans: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        *lead, m, t, _ = humans.shape
        pos = humans.reshape(-1, m, t, 2)
        valid = mask.reshape(-1, m) > 0.5
        # Zero absent people so whatever the simulator pads with cannot leak through.
        pos = pos * valid[..., None, None]
        vel = torch.diff(pos, dim=2, prepend=pos[:, :, :1])  # displacement per decision
        pts = torch.cat([pos / 5.0, pos.norm(dim=-1, keepdim=True) / 5.0, vel], dim=-1)
        tok = F.relu(self.point(pts) + self.time)  # (N, M, T, D)
        n = tok.shape[0]
        tok = self.temporal(tok.reshape(n * m, t, -1)).reshape(n, m, -1)
        tok = torch.cat([self.crowd_token.expand(n, 1, -1), tok], dim=1)
        key_valid = torch.cat([torch.ones(n, 1, dtype=torch.bool, device=valid.device), valid], 1)
        crowd = self.social(tok, key_valid)[:, 0]
        return self.out(crowd).reshape(*lead, -1)


class ObservationEncoder(nn.Module):
    """enc(o_t): all modality features concatenated (the GRU input, before any memory feature)."""

    def __init__(self, cfg: AgentConfig, num_beams: int = 72, trace_len: int = 4, route_hint: bool = False):
        super().__init__()
        self.scan = ScanEncoder(num_beams, tuple(cfg.scan_channels), cfg.scan_features, cfg.scan_max_range)
        self.goal = GoalEncoder(cfg.goal_features)
        self.odom = OdomEncoder(cfg.odom_features)
        self.prev_action = nn.Embedding(cfg.num_actions, cfg.action_embed)
        self.humans = HumanEncoder(trace_len, cfg.human_dim, cfg.human_heads, cfg.human_features)
        self.out_features = (
            cfg.scan_features + cfg.goal_features + cfg.odom_features + cfg.action_embed + cfg.human_features
        )
        # The simulator's optional privileged "route" observation (SimConfig.route_hint): polar,
        # like the goal, so it gets an encoder of the same kind. Built last, so that the other
        # encoders initialise as they do without it.
        self.route = GoalEncoder(cfg.goal_features) if route_hint else None
        if self.route is not None:
            self.out_features += cfg.goal_features

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = [
            self.scan(obs["scan"]),
            self.goal(obs["goal"]),
            self.odom(obs["odom"]),
            self.prev_action(obs["prev_action"].long()),
            self.humans(obs["humans"], obs["humans_mask"]),
        ]
        if self.route is not None:
            if "route" not in obs:
                raise KeyError(
                    "this agent reads the simulator's 'route' observation: run it with "
                    "the sim config it trained with (env.sim.route_hint)"
                )
            parts.append(self.route(obs["route"]))
        return torch.cat(parts, dim=-1)
