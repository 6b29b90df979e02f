"""Where on a site does the memory move the agent? (`studies/site_memory.py influence`)

A diagnostic for the deployment's null result. The fleet plays its sites round by round with a
shared buffer per site, as the deployment's `shared` arm does; at every decision it records, as
the influence study does on the standard sets, how m_hat moved the policy (the greedy action
with m_hat against the same step with m_hat zeroed; KL; the input share), and what the retrieval
brought back: whether the near filter found any entry and the alpha-weighted label of what it
found. Decisions are split by where the robot was: within `door_radius` of an active blind door
(the hazard only earlier visits can tell) or elsewhere. If the memory knew the doors, the labels
retrieved at them would be lower than elsewhere, and the decisions there would move more.

`curate_doors` adds a curator who, after every round, labels -1 each entry stored within
`door_radius` of an active door (the relabel call the console makes): the buffer then marks the
doors as no online label does, which asks whether the agent acts on a marked door at all.
"""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np
import torch

from scorecard.client import MemoryClient
from scorecard.trainer.evaluate import play_episodes
from scorecard.trainer.memory.runtime import ensure_buffer, retrieve_pooled
from scorecard.trainer.memory.site_deploy import (
    SiteJob,
    fleet_policy,
    round_records,
    site_agent,
    site_episodes,
    site_geometry,
    site_name,
)

from .curator import relabel_entries
from .influence import InfluencePolicy
from .site_curators import door_entries

ZONES = ("door", "elsewhere")
# Per-decision columns summed per (round, zone); the means are taken over seeds and sites later.
SUMS = ("decisions", "action_changed", "kl", "input_share", "found", "retrieved_q", "negative_weight")


class SiteInfluencePolicy(InfluencePolicy):
    """An `InfluencePolicy` on a site buffer that also keeps, per decision, the robot's distance
    to the nearest active door and what its near query found."""

    def __init__(self, *args: Any, active_doors: np.ndarray, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.active_doors = np.asarray(active_doors, np.float64).reshape(-1, 2)
        self.door_distance: list[np.ndarray] = []
        self.found: list[np.ndarray] = []
        self.retrieved_q: list[np.ndarray] = []  # sum_n alpha_n q_n; 0 where nothing was found
        self.negative_weight: list[np.ndarray] = []  # the alpha on entries labelled below 0
        self._site_step: tuple[np.ndarray, ...] | None = None
        self._found = np.zeros(0, bool)
        self._q = np.zeros(0)
        self._negative = np.zeros(0)

    def _retrieve_keeping_weights(self, h: torch.Tensor, obs: dict[str, torch.Tensor], t: int | None) -> torch.Tensor:
        assert self.client is not None and self.buffer is not None
        m_hat, r = retrieve_pooled(self.client, self.buffer, self.agent, h, obs)
        self._weights = torch.as_tensor(r.weights)
        w = np.asarray(r.weights, np.float64) * np.asarray(r.valid, bool)
        q = np.asarray(r.q, np.float64)
        self._found = np.asarray(r.found) > 0
        self._q = (w * q).sum(-1) if r.k else np.zeros(r.batch_size)
        self._negative = (w * (q < 0)).sum(-1) if r.k else np.zeros(r.batch_size)
        return m_hat

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], episode_start: np.ndarray) -> np.ndarray:
        actions = super().act(obs, episode_start)
        xy = np.asarray(obs["site_pose"], np.float64)[:, :2]
        if len(self.active_doors):
            dist = np.linalg.norm(xy[:, None, :] - self.active_doors[None], axis=-1).min(-1)
        else:
            dist = np.full(len(xy), np.inf)
        self._site_step = (dist, self._found, self._q, self._negative)
        return actions

    def observe(
        self,
        reward: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        infos: dict[str, Any],
        active: np.ndarray,
    ) -> None:
        super().observe(reward, terminated, truncated, infos, active)
        if self._site_step is not None:  # the worlds still playing, as the parent counts them
            for out, values in zip(
                (self.door_distance, self.found, self.retrieved_q, self.negative_weight), self._site_step
            ):
                out.append(values[active])

    def take(self) -> dict[str, np.ndarray]:
        """The decisions recorded since the last call, column by column, and start afresh."""
        cols = {
            "action_changed": self.flips,
            "kl": self.kl,
            "input_share": self.share,
            "door_distance": self.door_distance,
            "found": self.found,
            "retrieved_q": self.retrieved_q,
            "negative_weight": self.negative_weight,
        }
        out = {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}
        for v in cols.values():
            v.clear()
        self.m_norm.clear()
        self.alpha.clear()
        return out


def zone_sums(decisions: dict[str, np.ndarray], door_radius: float) -> dict[str, dict[str, float]]:
    """Per zone (at an active door, elsewhere): the sums of `SUMS` over its decisions. The label
    columns are summed over the decisions whose query found an entry only."""
    at_door = decisions["door_distance"] <= door_radius
    out: dict[str, dict[str, float]] = {}
    for zone, mask in zip(ZONES, (at_door, ~at_door)):
        found = mask & decisions["found"].astype(bool)
        out[zone] = {
            "decisions": float(mask.sum()),
            "action_changed": float(decisions["action_changed"][mask].sum()),
            "kl": float(decisions["kl"][mask].sum()),
            "input_share": float(decisions["input_share"][mask].sum()),
            "found": float(found.sum()),
            "retrieved_q": float(decisions["retrieved_q"][found].sum()),
            "negative_weight": float(decisions["negative_weight"][found].sum()),
        }
    return out


def run_site_influence(job: SiteJob, door_radius: float = 2.0, curate_doors: bool = False) -> dict[str, Any]:
    """The shared arm of `job` with every decision recorded: per site and round, the zone sums;
    the episodes' records as `run_site_job` gives them; with `curate_doors`, how many entries
    the curator labelled on each site."""
    if job.arm != "shared":
        raise ValueError(f"the influence diagnostic plays the shared arm, not {job.arm!r}")
    agent, sim_cfg = site_agent(job)
    if agent.memory is None:
        raise ValueError(f"the influence diagnostic needs a memory agent; {job.checkpoint} has no memory")
    rows: list[dict[str, Any]] = []
    records: list[dict[str, Any]] = []
    curated: dict[str, int] = {}
    with MemoryClient(job.memory, actor="site-influence") as mem:
        for dep in site_episodes(job):
            site = site_name(dep)
            geometry = site_geometry(dep, sim_cfg)
            active = geometry.doors[geometry.active]
            buffer = f"site-{site}-influence-{uuid.uuid4().hex[:8]}"
            ensure_buffer(mem, buffer, agent)
            policy = fleet_policy(
                SiteInfluencePolicy, agent, mem, buffer, dep, geometry, job.online, active_doors=active
            )
            labelled: set[int] = set()
            try:
                for r, round_episodes in enumerate(dep.rounds[: job.rounds]):
                    played = play_episodes(policy, round_episodes, len(round_episodes), sim_cfg)
                    records += round_records(played, round_episodes, site, r + 1)
                    zones = zone_sums(policy.take(), door_radius)
                    rows += [{"site": site, "round": r + 1, "zone": z, **s} for z, s in zones.items()]
                    if curate_doors:  # this round's new entries at the doors; the earlier ones stay -1
                        fresh = sorted(set(door_entries(mem, buffer, active, door_radius)) - labelled)
                        relabel_entries(mem, buffer, fresh, -1.0, reason="people step out of this door")
                        labelled.update(fresh)
                curated[site] = len(labelled)
            finally:
                mem.delete_buffer(buffer)
    return {
        "job": job.model_dump(),
        "door_radius": door_radius,
        "curate_doors": curate_doors,
        "rows": rows,
        "records": records,
        "curated": curated if curate_doors else {},
    }


def influence_table(rows_by_seed: dict[int, list[dict[str, Any]]], rounds: list[list[int]]) -> str:
    """Markdown: per group of rounds and zone, the means over every seed's decisions there, then
    each seed's share of greedy actions changed and its retrieved label."""
    seeds = sorted(rows_by_seed)
    lines = [
        "| rounds | zone | decisions | greedy actions changed by m_hat | mean KL | input share | "
        "queries that found an entry | retrieved label (alpha-weighted) | alpha on labels < 0 | "
        "changed, per seed | retrieved label, per seed |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for group in rounds:
        for zone in ZONES:
            per_seed = {s: _sum(_of(rows_by_seed[s], zone, group)) for s in seeds}
            tot = _sum(list(per_seed.values()))
            n, f = tot["decisions"], tot["found"]
            changed = "; ".join(f"{s}: {_pct(v['action_changed'], v['decisions'])}" for s, v in per_seed.items())
            label = "; ".join(f"{s}: {_ratio(v['retrieved_q'], v['found'], 3)}" for s, v in per_seed.items())
            lines.append(
                f"| {_span(group)} | {zone} | {n:,.0f} | {_pct(tot['action_changed'], n)} | "
                f"{_ratio(tot['kl'], n, 4)} | {_pct(tot['input_share'], n)} | {_pct(f, n)} | "
                f"{_ratio(tot['retrieved_q'], f, 3)} | {_pct(tot['negative_weight'], f)} | {changed} | {label} |"
            )
    return "\n".join(lines)


def _of(rows: list[dict[str, Any]], zone: str, rounds: list[int]) -> list[dict[str, Any]]:
    return [r for r in rows if r["zone"] == zone and r["round"] in rounds]


def _sum(rows: list[dict[str, Any]]) -> dict[str, float]:
    return {k: float(sum(r[k] for r in rows)) for k in SUMS}


def _pct(num: float, den: float) -> str:
    return f"{100 * num / den:.1f}%" if den else "-"


def _ratio(num: float, den: float, digits: int) -> str:
    return f"{num / den:+.{digits}f}" if den else "-"


def _span(group: list[int]) -> str:
    return str(group[0]) if len(group) == 1 else f"{group[0]}-{group[-1]}"
