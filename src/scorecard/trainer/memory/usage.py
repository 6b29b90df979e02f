"""Is the memory used? What tells, for a batch of decisions (a rollout, or evaluation steps):

  input share      ||W_mem m'|| / ||W_obs x|| at the GRU input: how hard m_hat drives the GRU
                   next to the observations (m' is m_hat as the GRU reads it: `gru_feature`)
  alpha            the entropy of the retrieval weights over the top K (log K: uniform) and
                   the top weight (1 / K: uniform)
  action change    the share of greedy actions that differ when m_hat is zeroed, same h_{t-1}
                   and o_t, and the mean KL(with || without)

Logged per update in training (`memory/...` scalars) and per checkpoint by
the influence study (`scorecard.studies.influence`, the reproduce influence table).
"""

from __future__ import annotations

import math

import torch

from ..agent import Agent
from ..rollout import Obs, RolloutStorage, masked_logits


def alpha_stats(alpha: torch.Tensor, valid: torch.Tensor) -> dict[str, float]:
    """Mean entropy (nats) and mean top weight of alpha (..., K) over queries that retrieved."""
    any_valid = valid.any(-1)
    if not any_valid.any():
        return {"alpha_entropy": 0.0, "top_alpha": 0.0}
    a = alpha[any_valid]
    entropy = -(a * a.clamp_min(1e-12).log()).sum(-1)
    return {"alpha_entropy": float(entropy.mean()), "top_alpha": float(a.max(-1).values.mean())}


@torch.no_grad()
def decision_usage(
    agent: Agent, obs: Obs, h_in: torch.Tensor, m_hat: torch.Tensor, action_mask: torch.Tensor | None = None
) -> dict[str, torch.Tensor]:
    """Per decision (N = the flattened leading dims): input share, greedy action changed, KL.

    `h_in` is h_{t-1} after any episode-start reset (what the GRU read), `m_hat` the memory
    feature the agent computed for that decision."""
    assert agent.memory is not None, "agent has no memory"
    lead = h_in.shape[:-1]
    n = int(math.prod(lead))
    flat = {k: v.reshape(n, *v.shape[len(lead) :]) for k, v in obs.items()}
    x = agent.encoder(flat)
    feature = agent.memory.gru_feature(m_hat.reshape(n, -1))
    w = agent.gru.weight_ih_l0
    extra = agent.cfg.extra_features
    share = (feature @ w[:, -extra:].t()).norm(dim=-1) / ((x @ w[:, :-extra].t()).norm(dim=-1).clamp_min(1e-12))
    h0 = h_in.reshape(1, n, -1).contiguous()
    logits = []
    for feat in (feature, torch.zeros_like(feature)):
        _, h = agent.gru(torch.cat([x, feat], dim=-1)[None], h0)
        logits.append(masked_logits(agent.actor(h[0]), action_mask))
    p, q = torch.log_softmax(logits[0], -1), torch.log_softmax(logits[1], -1)
    return {
        "input_share": share.reshape(lead),
        "action_changed": (logits[0].argmax(-1) != logits[1].argmax(-1)).reshape(lead),
        "kl": (p.exp() * (p - q)).sum(-1).reshape(lead),
    }


def rollout_usage(agent: Agent, storage: RolloutStorage, action_mask: torch.Tensor | None = None) -> dict[str, float]:
    """The training scalars of one rollout (with the policy that collected it)."""
    d = decision_usage(agent, storage.obs, storage.hiddens_in, storage.extras, action_mask)
    out = {
        "input_share": float(d["input_share"].mean()),
        "action_change_rate": float(d["action_changed"].float().mean()),
        "kl": float(d["kl"].mean()),
    }
    if "mem_alpha" in storage.aux:
        out.update(alpha_stats(storage.aux["mem_alpha"], storage.aux["mem_valid"]))
    return out
