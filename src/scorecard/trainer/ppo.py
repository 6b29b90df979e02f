"""The PPO update with recurrent sequence replay.

The rollout (T, B) is cut into sequences of `bptt_len` steps (truncated BPTT; the whole rollout
by default). Each sequence starts from the hidden state the GRU actually had at that step during
the rollout, and the hidden state is reset at every episode start inside it. Minibatches are
groups of sequences (i.e. of environments), so a minibatch replays in one GRU call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from .agent import Agent, AgentOutput
from .config import PPOConfig
from .rollout import Obs, RolloutStorage, masked_logits


@dataclass
class Minibatch:
    """A set of sequences, every field (L, S, ...) with S sequences of L steps."""

    obs: Obs
    actions: torch.Tensor
    logprobs: torch.Tensor
    values: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor
    episode_starts: torch.Tensor
    extras: torch.Tensor
    hiddens_in: torch.Tensor
    h0: torch.Tensor  # (S, H) state at the first step of each sequence
    aux: dict[str, torch.Tensor]  # plug-ins' per-step tensors (RolloutStorage.aux)


class UpdateHooks:
    """What a plug-in adds to the update: the update half of `extension.Extension`, the
    training loop's one extension point (src/scorecard/trainer/extension.py). No-ops by default."""

    def update_extra(self, mb: Minibatch) -> torch.Tensor | None:
        """The GRU's extra input (L, S, E) for the minibatch, differentiably; None: the one the
        rollout stored (`mb.extras`, if the agent has extra features). The memory: m_hat
        recomputed with the current heads over the entries retrieved at rollout time."""
        return None

    def aux_loss(self, mb: Minibatch, out: AgentOutput) -> torch.Tensor | None:
        """A term added to the PPO loss (logged as `loss/aux_loss`), or None."""
        return None

    def clip_gradients(self, agent: Agent, max_norm: float) -> dict[str, float] | None:
        """Clip the gradients in place instead of `clip_global` and return diagnostics
        (averaged over the minibatches, logged under `loss/` unless named `memory/...`);
        None: not this plug-in's business, the global clip applies."""
        return None


def clip_global(agent: Agent, max_norm: float) -> dict[str, float]:
    """The default: one clip over the whole agent's gradient."""
    return {"grad_norm": float(nn.utils.clip_grad_norm_(agent.parameters(), max_norm))}


def _to_sequences(x: torch.Tensor, chunks: int) -> torch.Tensor:
    """(T, B, ...) -> (L, B * chunks, ...), sequence index s = b * chunks + c."""
    t, b, *rest = x.shape
    length = t // chunks
    return x.reshape(chunks, length, b, *rest).transpose(0, 1).transpose(1, 2).reshape(length, b * chunks, *rest)


def make_sequences(storage: RolloutStorage, bptt_len: int | None) -> Minibatch:
    length = bptt_len or storage.num_steps
    chunks = storage.num_steps // length
    seq = lambda x: _to_sequences(x, chunks)  # noqa: E731
    hiddens_in = seq(storage.hiddens_in)
    return Minibatch(
        obs={k: seq(v) for k, v in storage.obs.items()},
        actions=seq(storage.actions),
        logprobs=seq(storage.logprobs),
        values=seq(storage.values),
        advantages=seq(storage.advantages),
        returns=seq(storage.returns),
        episode_starts=seq(storage.episode_starts),
        extras=seq(storage.extras),
        hiddens_in=hiddens_in,
        h0=hiddens_in[0],
        aux={k: seq(v) for k, v in storage.aux.items()},
    )


def _select(mb: Minibatch, idx: torch.Tensor) -> Minibatch:
    pick = lambda x: x[:, idx]  # noqa: E731
    return Minibatch(
        obs={k: pick(v) for k, v in mb.obs.items()},
        actions=pick(mb.actions),
        logprobs=pick(mb.logprobs),
        values=pick(mb.values),
        advantages=pick(mb.advantages),
        returns=pick(mb.returns),
        episode_starts=pick(mb.episode_starts),
        extras=pick(mb.extras),
        hiddens_in=pick(mb.hiddens_in),
        h0=mb.h0[idx],
        aux={k: pick(v) for k, v in mb.aux.items()},
    )


def explained_variance(pred: torch.Tensor, target: torch.Tensor) -> float:
    var = target.var()
    return float("nan") if var == 0 else float(1 - (target - pred).var() / var)


def ppo_update(
    agent: Agent,
    optimizer: torch.optim.Optimizer,
    storage: RolloutStorage,
    cfg: PPOConfig,
    extension: UpdateHooks | None = None,
    action_mask: torch.Tensor | None = None,
) -> dict[str, float]:
    """Run `update_epochs` epochs over `num_minibatches` minibatches; return diagnostics.

    `extension`: what plug-ins add (`UpdateHooks`: the memory's recomputed extra input, aux
    losses, the memory's gradient clip). `action_mask` as in the rollout that collected it."""
    data = make_sequences(storage, cfg.bptt_len)
    num_seq = data.actions.shape[1]
    per_mb = max(1, num_seq // cfg.num_minibatches)
    stats: dict[str, list[float]] = {
        k: [] for k in ("policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac", "aux_loss")
    }
    hooks = extension or UpdateHooks()
    for _ in range(cfg.update_epochs):
        order = torch.randperm(num_seq)
        for start in range(0, num_seq, per_mb):
            mb = _select(data, order[start : start + per_mb])
            extra = hooks.update_extra(mb)
            if extra is None and agent.cfg.extra_features:
                extra = mb.extras
            out = agent.unroll(mb.obs, mb.h0, mb.episode_starts, extra)
            dist = agent.distribution(masked_logits(out.logits, action_mask))
            logp = dist.log_prob(mb.actions)
            entropy = dist.entropy().mean()
            logratio = logp - mb.logprobs
            ratio = logratio.exp()
            with torch.no_grad():
                approx_kl = ((ratio - 1) - logratio).mean()  # low-variance KL estimator
                clipfrac = ((ratio - 1).abs() > cfg.clip_coef).float().mean()

            adv = mb.advantages
            if cfg.norm_adv:
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()

            if cfg.clip_vloss:
                v_clipped = mb.values + (out.value - mb.values).clamp(-cfg.clip_coef, cfg.clip_coef)
                v_loss = 0.5 * torch.max((out.value - mb.returns) ** 2, (v_clipped - mb.returns) ** 2).mean()
            else:
                v_loss = 0.5 * ((out.value - mb.returns) ** 2).mean()

            loss = pg_loss - cfg.ent_coef * entropy + cfg.vf_coef * v_loss
            aux = hooks.aux_loss(mb, out)
            if aux is None:
                aux = torch.zeros(())
            loss = loss + aux

            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            clipped = hooks.clip_gradients(agent, cfg.max_grad_norm)
            if clipped is None:
                clipped = clip_global(agent, cfg.max_grad_norm)
            for k, v in clipped.items():
                stats.setdefault(k, []).append(v)
            optimizer.step()

            for k, v in (
                ("policy_loss", pg_loss),
                ("value_loss", v_loss),
                ("entropy", entropy),
                ("approx_kl", approx_kl),
                ("clipfrac", clipfrac),
                ("aux_loss", aux),
            ):
                stats[k].append(float(v.detach()))
    out_stats = {k: float(np.mean(v)) for k, v in stats.items()}
    out_stats["explained_variance"] = explained_variance(storage.values, storage.returns)
    return out_stats
