"""Curators before the fleet arrives (`studies/site_memory.py curators`): after a survey of a
site fills its buffer, a curator labels the entries at the site's active doors, and the fleet's
next round is played from the buffer as surveyed, curated, and curated then restored.
"""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np

from scorecard.client import MemoryClient
from scorecard.trainer.evaluate import play_episodes
from scorecard.trainer.memory.deploy import MemoryPolicy
from scorecard.trainer.memory.runtime import ensure_buffer
from scorecard.trainer.memory.site_deploy import (
    SiteJob,
    fleet_policy,
    site_agent,
    site_episodes,
    site_geometry,
    site_name,
)

from .curator import relabel_entries, restore_labels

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
    agent, sim_cfg = site_agent(job)
    if agent.memory is None:
        raise ValueError(f"curators label a memory agent's buffer; {job.checkpoint} has no memory")
    records: list[dict[str, Any]] = []
    labelled: dict[str, int] = {}
    with MemoryClient(job.memory, actor="curator-study") as mem:
        for dep in site_episodes(job):
            site = site_name(dep)
            geometry = site_geometry(dep, sim_cfg)
            active_doors = geometry.doors[geometry.active]
            survey = f"site-{site}-survey-{uuid.uuid4().hex[:8]}"
            ensure_buffer(mem, survey, agent)
            policy = fleet_policy(MemoryPolicy, agent, mem, survey, dep, geometry, job.online)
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
                    policy = fleet_policy(MemoryPolicy, agent, mem, buffer, dep, geometry, job.online)
                    for rec in play_episodes(policy, arrival, len(arrival), sim_cfg):
                        records.append({**rec.to_dict(), "site": site, "round": survey_rounds + 1, "arm": arm})
                finally:
                    mem.delete_buffer(buffer)
    return {"job": job.model_dump(), "records": records, "labelled": labelled}
