"""Site deployments: a fleet of robots comes to a building it has never seen and learns its hidden
facts (blind doors, glass; the simulator's site sets) through its online buffer.

A deployment is one site map, `robots` robots and its rounds: in round r every robot plays one
episode there (a new start, goal and crowd), so round r means each robot has played r - 1
episodes on that site. The robots of a round play side by side (one world each), and an episode's
scorecards are stored as it ends. Arms, on the same episodes:

  shared    one buffer per site, empty at the start, that every robot fills and reads
  own       one buffer per robot and site: each robot learns the site alone
  context0  the memory agent with m_hat = 0 (it cannot adapt)
  control   the same fine-tune without memory (it cannot adapt either)

Entries carry the robot's position on the site map and queries retrieve among the entries within
`site_radius` metres (the service's `near` filter): retrieval that knows where it is.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from contextlib import nullcontext
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from scorecard.client import MemoryClient

from ..checkpoint import load_agent
from ..evaluate import AgentPolicy, play_episodes
from .deploy import MemoryPolicy
from .online import OnlineConfig
from .runtime import ensure_buffer
from .scene import SiteGeometry

SiteArm = Literal["shared", "own", "context0", "control"]
SITE_ARMS: tuple[SiteArm, ...] = ("shared", "own", "context0", "control")


class SiteJob(BaseModel):
    """One arm of a site evaluation: picklable, so a process pool can run arms side by side."""

    model_config = ConfigDict(extra="forbid")

    checkpoint: str = Field(description="the memory agent, or the control for arm 'control'")
    arm: SiteArm
    episode_set: str = "site-ood"
    deployments: int = Field(10, ge=1, description="sites (maps), each a deployment")
    set_seed: int = 0
    site_radius: float = Field(2.0, gt=0, description="retrieval radius, m")
    memory: str = Field("memory://", description="client address for the buffers")
    online: OnlineConfig = Field(default_factory=OnlineConfig)
    keep_entries: bool = Field(False, description="return every buffer's entries as it ends "
                               "(keys, positions, episodes) for the neighbour measurement")
    rounds: int | None = Field(None, ge=1, description="play only each site's first rounds (None: all)")
    keep_buffers: bool = Field(False, description="leave the sites' buffers on the service "
                               "(for the curator console) instead of deleting them")
    label: str = ""


def site_episodes(job: SiteJob) -> list[Any]:
    """The job's deployments (the simulator's `Deployment`s), first `deployments` sites of the set."""
    from ..envs import SITE_ROBOTS, SITE_ROUNDS, SITE_SETS, deployments, get_episode_set

    if job.episode_set not in SITE_SETS:
        raise ValueError(f"a site evaluation plays a site set ({', '.join(SITE_SETS)}), not {job.episode_set!r}")
    episodes = get_episode_set(job.episode_set, job.deployments * SITE_ROBOTS * SITE_ROUNDS, job.set_seed)
    return deployments(episodes, SITE_ROBOTS)


def _site_sim_config(cfg: Any) -> Any:
    """The agent's own worlds with the site facts' observation (`site_pose`) on."""
    from ..envs import sim_config

    overrides = dict(cfg.env.sim)
    overrides["site"] = {**dict(overrides.get("site") or {}), "enabled": True}
    return sim_config(overrides)


def _with_site_radius(agent: Any, radius: float) -> None:
    """Retrieval within `radius` of the robot: a deployment choice, not a weight."""
    agent.memory.cfg = agent.memory.cfg.model_copy(update={"site_radius": float(radius)})


def run_site_job(job: SiteJob, on_round: Callable[[int, int], None] | None = None,
                 client: MemoryClient | None = None) -> dict[str, Any]:
    """Play every deployment of the job, round by round; per-episode records tagged with their
    site, round and robot, and (keep_entries) each buffer's entries. `on_round(site, round)`
    is called after every round (a progress bar); `client`: an open client to use (its buffers
    then outlive the call with `keep_buffers`)."""
    from ..envs import set_sim_threads

    torch.set_num_threads(1)
    set_sim_threads(1)
    agent, cfg, _ = load_agent(job.checkpoint)
    sim_cfg = _site_sim_config(cfg)
    if job.arm in ("shared", "own", "context0") and agent.memory is None:
        raise ValueError(f"arm {job.arm!r} needs a memory agent; {job.checkpoint} has no memory")
    if agent.memory is not None:
        _with_site_radius(agent, job.site_radius)
    records: list[dict[str, Any]] = []
    entries: list[dict[str, Any]] = []
    kept: list[str] = []
    with (nullcontext(client) if client is not None else MemoryClient(job.memory, actor=f"site-{job.arm}")) as mem:
        for d, dep in enumerate(site_episodes(job)):
            site = f"{dep.map_family}-{dep.map_seed}"
            robots = len(dep.rounds[0])
            policy, buffers = _policy(job, agent, mem, site, robots)
            policy.maps = {e.episode_id: site for e in dep.episodes()}
            if isinstance(policy, MemoryPolicy):
                policy.sites = {site: site_geometry(dep, sim_cfg)}
            try:
                for r, round_episodes in enumerate(dep.rounds[:job.rounds]):
                    played = play_episodes(policy, round_episodes, len(round_episodes), sim_cfg)
                    by_id = {e.episode_id: j for j, e in enumerate(round_episodes)}
                    for rec in played:
                        records.append({**rec.to_dict(), "site": site, "round": r + 1,
                                        "robot": by_id[rec.episode_id]})
                    if on_round is not None:
                        on_round(d, r)
                if job.keep_entries:
                    entries += [_entry_row(e, site) for b in buffers for e in mem.iter_entries(b)]
            finally:
                for b in buffers:
                    if job.keep_buffers:
                        kept.append(b)
                    else:
                        mem.delete_buffer(b)
    return {"job": job.model_dump(), "records": records, "entries": entries, "buffers": kept}


def site_geometry(dep: Any, sim_cfg: Any) -> SiteGeometry:
    """A deployment's doors and glass (the simulator's site facts of its map)."""
    from ..envs import episode_map

    facts = episode_map(dep.rounds[0][0], sim_cfg).site
    return SiteGeometry(facts.doors, facts.normals, facts.active, facts.glass)


def _policy(job: SiteJob, agent: Any, mem: MemoryClient, site: str,
            robots: int) -> tuple[AgentPolicy, list[str]]:
    """The arm's policy for one site and the buffers it opened there."""
    if job.arm == "control":
        return AgentPolicy(agent, deterministic=True), []
    if job.arm == "context0":
        return MemoryPolicy(agent, None, None), []
    tag = uuid.uuid4().hex[:8]
    if job.arm == "shared":
        buffer = f"site-{site}-{tag}"
        ensure_buffer(mem, buffer, agent)
        robot_ids = [(buffer, f"robot-{j}") for j in range(robots)]
        return MemoryPolicy(agent, mem, buffer, online=job.online, robots=robot_ids), [buffer]
    own = [(f"site-{site}-robot{j}-{tag}", f"robot-{j}") for j in range(robots)]
    for buffer, _ in own:
        ensure_buffer(mem, buffer, agent)
    return MemoryPolicy(agent, mem, None, online=job.online, robots=own), [b for b, _ in own]


def _entry_row(entry: Any, site: str) -> dict[str, Any]:
    scene = (entry.meta or {}).get("scene") or {}
    return {"site": site, "episode": entry.episode_id, "agent": entry.agent_id, "q": entry.q,
            "key": np.asarray(entry.key, np.float32).tolist(),
            "position": None if entry.position is None else [float(v) for v in entry.position],
            "event": (scene.get("outcome") or {}).get("event")}


def site_neighbours(entries: list[dict[str, Any]], k: int = 5, radius: float = 2.0) -> dict[str, Any]:
    """Does retrieval find an entry's own place? For every buffer entry (the `keep_entries` rows
    of a shared arm: one buffer per site), its k nearest entries from *other episodes*, under three
    retrievals: keys alone over every site's entries pooled in one buffer (the paper's buffer);
    keys alone within the entry's own site buffer; and the site buffer's `near` filter (keys
    among the entries within `radius` metres). For each: the share of neighbours on the same
    site and within `radius` metres of the entry, and how many neighbours a query finds."""
    keys = np.asarray([e["key"] for e in entries], np.float64)
    keys /= np.maximum(np.linalg.norm(keys, axis=1, keepdims=True), 1e-12)
    pos = np.asarray([e["position"] for e in entries], np.float64)
    site = np.asarray([e["site"] for e in entries])
    episode = np.asarray([f"{e['site']}/{e['episode']}" for e in entries])
    other = episode[:, None] != episode[None, :]
    same_site = site[:, None] == site[None, :]
    near = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1) <= radius
    sims = keys @ keys.T

    def measure(allowed: np.ndarray) -> dict[str, float]:
        scored = np.where(allowed, sims, -np.inf)
        top = np.argsort(-scored, axis=1, kind="stable")[:, :k]
        found = np.take_along_axis(allowed, top, axis=1)
        n = found.sum(1)
        hit_site = (np.take_along_axis(same_site, top, axis=1) & found).sum(1)
        hit_near = (np.take_along_axis(same_site & near, top, axis=1) & found).sum(1)
        has = n > 0
        return {"same_site": float(hit_site[has].sum() / max(n[has].sum(), 1)),
                "same_site_within_radius": float(hit_near[has].sum() / max(n[has].sum(), 1)),
                "mean_found": float(n.mean()), "found_any": float(has.mean()), "found_k": float((n == k).mean())}

    return {"entries": len(entries), "sites": int(len(set(site.tolist()))), "k": k, "radius": radius,
            "pooled_keys": measure(other),
            "site_buffer_keys": measure(other & same_site),
            "site_buffer_near": measure(other & same_site & near),
            "chance_within_radius": float((other & same_site & near).sum() / max((other & same_site).sum(), 1))}


CURATOR_ARMS = ("surveyed", "curated", "restored")


def door_entries(client: MemoryClient, buffer: str, doors: np.ndarray, radius: float) -> list[int]:
    """Ids of the entries stored within `radius` metres of a door opening (map frame)."""
    if len(doors) == 0:
        return []
    out = []
    for e in client.iter_entries(buffer):
        if e.position is not None and np.min(np.linalg.norm(doors - np.asarray(e.position), axis=1)) <= radius:
            out.append(e.id)
    return out


def run_curator_job(job: SiteJob, door_radius: float = 2.0, survey_rounds: int = 2) -> dict[str, Any]:
    """Curators before the fleet arrives: on every site, the fleet's first `survey_rounds` rounds
    (a survey) fill the site's buffer; a curator then labels the entries within `door_radius` of
    the site's active blind doors -1 through the relabel call the console makes. The fleet's next
    round is played three times on the same episodes, each from its own copy of the surveyed
    buffer: as surveyed, curated, and curated then restored (the labels put back). Records are
    tagged with that arm; only that round (the arrival) is recorded."""
    from ..envs import set_sim_threads
    from .curator import relabel_entries, restore_labels

    torch.set_num_threads(1)
    set_sim_threads(1)
    agent, cfg, _ = load_agent(job.checkpoint)
    if agent.memory is None:
        raise ValueError(f"curators label a memory agent's buffer; {job.checkpoint} has no memory")
    sim_cfg = _site_sim_config(cfg)
    _with_site_radius(agent, job.site_radius)
    records: list[dict[str, Any]] = []
    labelled: dict[str, int] = {}
    with MemoryClient(job.memory, actor="curator-study") as mem:
        for dep in site_episodes(job):
            site = f"{dep.map_family}-{dep.map_seed}"
            geometry = site_geometry(dep, sim_cfg)
            active_doors = geometry.doors[geometry.active]
            survey = f"site-{site}-survey-{uuid.uuid4().hex[:8]}"
            ensure_buffer(mem, survey, agent)
            robots = [(survey, f"robot-{j}") for j in range(len(dep.rounds[0]))]
            policy = MemoryPolicy(agent, mem, survey, online=job.online, robots=robots)
            policy.maps = {e.episode_id: site for e in dep.episodes()}
            policy.sites = {site: geometry}
            for survey_round in dep.rounds[:survey_rounds]:
                play_episodes(policy, survey_round, len(survey_round), sim_cfg)
            arrival = dep.rounds[survey_rounds]
            snapshot = mem.export_buffer(survey)
            mem.delete_buffer(survey)
            for arm in CURATOR_ARMS:
                buffer = f"site-{site}-{arm}-{uuid.uuid4().hex[:8]}"
                mem.import_buffer(snapshot, name=buffer)
                try:
                    if arm != "surveyed":
                        ids = door_entries(mem, buffer, active_doors, door_radius)
                        before = relabel_entries(mem, buffer, ids, -1.0, reason="people step out of this door")
                        labelled[site] = len(ids)
                        if arm == "restored":
                            restore_labels(mem, buffer, before)
                    robots = [(buffer, f"robot-{j}") for j in range(len(arrival))]
                    policy = MemoryPolicy(agent, mem, buffer, online=job.online, robots=robots)
                    policy.maps = {e.episode_id: site for e in dep.episodes()}
                    policy.sites = {site: geometry}
                    for rec in play_episodes(policy, arrival, len(arrival), sim_cfg):
                        records.append({**rec.to_dict(), "site": site, "round": survey_rounds + 1, "arm": arm})
                finally:
                    mem.delete_buffer(buffer)
    return {"job": job.model_dump(), "records": records, "labelled": labelled}
