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
from typing import Any, Literal, TypeVar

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

P = TypeVar("P", bound=MemoryPolicy)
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
    keep_entries: bool = Field(
        False,
        description="return every buffer's entries as it ends "
        "(keys, positions, episodes) for the neighbour measurement",
    )
    rounds: int | None = Field(None, ge=1, description="play only each site's first rounds (None: all)")
    keep_buffers: bool = Field(
        False, description="leave the sites' buffers on the service (for the curator console) instead of deleting them"
    )
    label: str = ""


def site_episodes(job: SiteJob) -> list[Any]:
    """The job's deployments (the simulator's `Deployment`s), first `deployments` sites of the set."""
    from ..envs import SITE_ROBOTS, SITE_ROUNDS, SITE_SETS, deployments, get_episode_set

    if job.episode_set not in SITE_SETS:
        raise ValueError(f"a site evaluation plays a site set ({', '.join(SITE_SETS)}), not {job.episode_set!r}")
    episodes = get_episode_set(job.episode_set, job.deployments * SITE_ROBOTS * SITE_ROUNDS, job.set_seed)
    return deployments(episodes, SITE_ROBOTS)


def site_sim_config(cfg: Any) -> Any:
    """The agent's own worlds with the site facts' observation (`site_pose`) on."""
    from ..envs import sim_config

    overrides = dict(cfg.env.sim)
    overrides["site"] = {**dict(overrides.get("site") or {}), "enabled": True}
    return sim_config(overrides)


def with_site_radius(agent: Any, radius: float) -> None:
    """Retrieval within `radius` of the robot: a deployment choice, not a weight."""
    agent.memory.cfg = agent.memory.cfg.model_copy(update={"site_radius": float(radius)})


def site_agent(job: SiteJob) -> tuple[Any, Any]:
    """The job's agent (a memory agent retrieving within the job's radius) and its worlds' sim
    config with the site facts on; one torch and one simulator thread, as a pool worker."""
    from ..envs import set_sim_threads

    torch.set_num_threads(1)
    set_sim_threads(1)
    agent, cfg, _ = load_agent(job.checkpoint)
    if agent.memory is not None:
        with_site_radius(agent, job.site_radius)
    return agent, site_sim_config(cfg)


def round_records(played: list[Any], round_episodes: list[Any], site: str, round_no: int) -> list[dict[str, Any]]:
    """One round's episode records, tagged with their site, round and robot (its world)."""
    robot = {e.episode_id: j for j, e in enumerate(round_episodes)}
    return [{**rec.to_dict(), "site": site, "round": round_no, "robot": robot[rec.episode_id]} for rec in played]


def run_site_job(
    job: SiteJob, on_round: Callable[[int, int], None] | None = None, client: MemoryClient | None = None
) -> dict[str, Any]:
    """Play every deployment of the job, round by round; per-episode records tagged with their
    site, round and robot, and (keep_entries) each buffer's entries. `on_round(site, round)`
    is called after every round (a progress bar); `client`: an open client to use (its buffers
    then outlive the call with `keep_buffers`)."""
    agent, sim_cfg = site_agent(job)
    if job.arm in ("shared", "own", "context0") and agent.memory is None:
        raise ValueError(f"arm {job.arm!r} needs a memory agent; {job.checkpoint} has no memory")
    records: list[dict[str, Any]] = []
    entries: list[dict[str, Any]] = []
    kept: list[str] = []
    with nullcontext(client) if client is not None else MemoryClient(job.memory, actor=f"site-{job.arm}") as mem:
        for d, dep in enumerate(site_episodes(job)):
            site = site_name(dep)
            robots = len(dep.rounds[0])
            policy, buffers = _policy(job, agent, mem, site, robots)
            if isinstance(policy, MemoryPolicy):  # the control's policy takes no scene snapshots
                policy.maps = {e.episode_id: site for e in dep.episodes()}
                policy.sites = {site: site_geometry(dep, sim_cfg)}
            try:
                for r, round_episodes in enumerate(dep.rounds[: job.rounds]):
                    played = play_episodes(policy, round_episodes, len(round_episodes), sim_cfg)
                    records += round_records(played, round_episodes, site, r + 1)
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


def site_name(dep: Any) -> str:
    """A deployment's site: its map (family and seed)."""
    return f"{dep.map_family}-{dep.map_seed}"


def fleet_policy(
    policy: type[P],
    agent: Any,
    mem: MemoryClient,
    buffer: str,
    dep: Any,
    geometry: SiteGeometry,
    online: OnlineConfig,
    **kwargs: Any,
) -> P:
    """The fleet on one site sharing `buffer`: every robot (world) reads and fills it under its
    own agent id, and its scene snapshots carry the site's doors and glass. `policy`: the
    MemoryPolicy class to build (MemoryPolicy, or a study's recording one, with its `kwargs`)."""
    site = site_name(dep)
    robots = [(buffer, f"robot-{j}") for j in range(len(dep.rounds[0]))]
    out = policy(agent, mem, buffer, online=online, robots=robots, **kwargs)
    out.maps = {e.episode_id: site for e in dep.episodes()}
    out.sites = {site: geometry}
    return out


def site_geometry(dep: Any, sim_cfg: Any) -> SiteGeometry:
    """A deployment's doors and glass (the simulator's site facts of its map)."""
    from ..envs import episode_map

    facts = episode_map(dep.rounds[0][0], sim_cfg).site
    if facts is None:
        raise ValueError(f"deployment {site_name(dep)} is on a map without site facts")
    return SiteGeometry(facts.doors, facts.normals, facts.active, facts.glass)


def _policy(job: SiteJob, agent: Any, mem: MemoryClient, site: str, robots: int) -> tuple[AgentPolicy, list[str]]:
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
    return {
        "site": site,
        "episode": entry.episode_id,
        "agent": entry.agent_id,
        "q": entry.q,
        "key": np.asarray(entry.key, np.float32).tolist(),
        "position": None if entry.position is None else [float(v) for v in entry.position],
        "event": (scene.get("outcome") or {}).get("event"),
    }
