"""The learned parts of the scorecard memory: f_c, f_m, f_v and the action embeddings E.

They are part of the agent's network (one state dict, one optimizer), so they sit beside the
encoders, below `agent.py`; the rest of the method (`trainer/memory/`) sits above the agent and
reaches them through it (`agent.memory`).

    sigma_{t,n} = cos(f_c(h_{t-1}), f_c(h_n))                 retrieval similarity
    alpha_{t,n} = softmax_{top-K}(sigma_{t,n} / tau)           the paper's alpha
    m_n         = f_m( f_c(h_n) .. E[a_n] .. f_v(Q_bar_n) )    a scorecard
                  [.. Q_bar_n E[a_n]  with `signed_action`, beyond the paper]
    m_hat_t     = sum_n alpha_{t,n} m_n                        the GRU's extra input

f_m and f_v are linear and sum(alpha) = 1, so m_hat_t equals f_m applied to the alpha-weighted
means of the keys, action one-hots and labels: exactly the pooled features the memory service
returns (`pooled_from_service`). Training recomputes the same quantity from the retrieved raw
states instead (`pooled_from_entries`), so gradients reach f_c through the keys as well.
An empty retrieval gives m_hat = 0, the paper's "context = 0".

`signed_action` keeps this exact: the label-weighted action histogram sum_n alpha_n q_n
onehot(a_n) comes from the retrieval's per-entry weights, actions and labels.
With `learn_tau` (beyond the paper) the temperature is a parameter, log tau, clamped at
`tau_min`; the recompute and the service query both use its current value.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from .config import MemoryConfig


class MemoryHeads(nn.Module):
    def __init__(self, cfg: MemoryConfig, query_dim: int, num_actions: int):
        super().__init__()
        self.cfg = cfg
        self.query_dim = query_dim
        self.num_actions = num_actions
        self.f_c = nn.Sequential(
            nn.Linear(query_dim, cfg.proj_hidden), nn.ReLU(), nn.Linear(cfg.proj_hidden, cfg.proj_dim)
        )
        self.action_embedding = nn.Embedding(num_actions, cfg.action_embed)  # E
        self.f_v = nn.Linear(1, cfg.value_embed)
        signed = cfg.action_embed if cfg.signed_action else 0
        self.f_m = nn.Linear(cfg.proj_dim + cfg.action_embed + cfg.value_embed + signed, cfg.feature_dim)
        self.log_tau = nn.Parameter(torch.tensor(math.log(cfg.tau))) if cfg.learn_tau else None
        # RMSNorm maps 0 to 0, so an empty buffer and context = 0 still give a zero input.
        self.input_norm = nn.RMSNorm(cfg.feature_dim, eps=1e-6) if cfg.input_norm else None

    def temperature(self) -> torch.Tensor:
        """tau: the configured constant, or the learned one (differentiable)."""
        if self.log_tau is None:
            return torch.tensor(self.cfg.tau)
        return self.log_tau.exp().clamp(min=self.cfg.tau_min)

    def tau_value(self) -> float:
        """tau as a number: what the service is queried with."""
        return float(self.temperature().detach())

    @property
    def feature_dim(self) -> int:
        return self.cfg.feature_dim

    def gru_feature(self, m_hat: torch.Tensor) -> torch.Tensor:
        """What the GRU reads of m_hat: itself, or RMS-normalised with a learned gain
        (`input_norm`), times `input_scale`."""
        if self.input_norm is not None:
            m_hat = self.input_norm(m_hat)
        return m_hat * self.cfg.input_scale if self.cfg.input_scale != 1.0 else m_hat

    def project(self, x: torch.Tensor) -> torch.Tensor:
        """f_c: query features -> retrieval space (the stored keys)."""
        return self.f_c(x)

    def scorecards(self, keys: torch.Tensor, actions: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """m_n from projected keys (..., Dc), actions (...) and labels (...)."""
        embedded = self.action_embedding(actions.long())
        parts = [keys, embedded, self.f_v(q[..., None].float())]
        if self.cfg.signed_action:
            parts.append(q[..., None].float() * embedded)
        return self.f_m(torch.cat(parts, dim=-1))

    def similarities(self, query: torch.Tensor, states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Cosine similarity of f_c(query) (..., Dq) to f_c(states) (..., K, Dq); also f_c(states)."""
        keys = self.project(states)
        q = F.normalize(self.project(query), dim=-1)
        return (F.normalize(keys, dim=-1) * q[..., None, :]).sum(-1), keys

    def pooled_from_entries(
        self,
        query: torch.Tensor,
        states: torch.Tensor,
        actions: torch.Tensor,
        q: torch.Tensor,
        valid: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(m_hat (..., M), alpha (..., K)) over the K retrieved entries of every query.

        `valid` (..., K) masks padding (a buffer with fewer than K entries); a query with no
        valid entry gets alpha = 0 and m_hat = 0."""
        sim, keys = self.similarities(query, states)
        any_valid = valid.any(-1, keepdim=True)
        logits = (sim / self.temperature()).masked_fill(~valid, float("-inf"))
        logits = torch.where(any_valid, logits, torch.zeros_like(logits))  # no all--inf rows
        alpha = torch.softmax(logits, dim=-1) * any_valid
        m = self.scorecards(keys, actions, q)
        return (alpha[..., None] * m).sum(-2), alpha

    def pooled_from_service(
        self,
        pooled_key: torch.Tensor,
        pooled_action_hist: torch.Tensor,
        pooled_q: torch.Tensor,
        nonempty: torch.Tensor,
        signed_hist: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """m_hat from the service's pooled features (B, Dc), (B, A), (B,): exact for linear
        f_m, f_v and E because the weights alpha sum to one. `signed_hist` (B, A), the
        label-weighted action histogram, is needed with `signed_action`."""
        actions = pooled_action_hist @ self.action_embedding.weight
        parts = [pooled_key, actions, self.f_v(pooled_q[..., None])]
        if self.cfg.signed_action:
            if signed_hist is None:
                raise ValueError("signed_action needs the label-weighted action histogram")
            parts.append(signed_hist @ self.action_embedding.weight)
        return self.f_m(torch.cat(parts, dim=-1)) * nonempty[..., None].float()


def orthogonality_loss(projected: torch.Tensor) -> torch.Tensor:
    """Mean squared off-diagonal entry of the Gram matrix of normalised projections (N, D).

    The paper's sum over h != h' of f_c(h) . f_c(h')^T - I: zero for mutually orthogonal
    projections, one when they all coincide. (The diagonal of a Gram matrix of unit vectors is
    the identity, so only the off-diagonal terms carry a gradient.)"""
    n = projected.shape[0]
    if n < 2:
        return projected.new_zeros(())
    u = F.normalize(projected, dim=-1)
    gram = u @ u.t()
    off = gram - torch.eye(n, dtype=gram.dtype)
    return (off**2).sum() / (n * (n - 1))
