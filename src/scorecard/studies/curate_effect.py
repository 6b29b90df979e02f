"""Do a curator's labels change what the robot does? Relabel, compare on the same states, restore.

  record    the memory agent plays a small episode set greedily, reading its trained buffer on
            the memory service; every decision's state (h_{t-1}, o_t, the entries retrieved)
            is kept. These episodes are also the "before" of the downstream metrics.
  situation the decisions taken passing close to people: the nearest observed person within
            `near` metres (centre to centre, from o_t)
  curate    through the SDK's relabel call (the console's PATCH), q = `q` (default -1, "avoid")
            for the entries retrieved in that situation (`select="retrieved"`), or for the
            entries whose own scene snapshot shows a person within `near` (`select="scene"`)
  compare   the greedy action at every recorded state before and after, on identical inputs:
            how often it changes, in the situation and elsewhere, and in which direction
            (speed, turning towards or away from the nearest person, STOP); then the same
            episodes played again with the relabelled buffer (success, human collisions, paired)
  restore   the replaced labels put back; the greedy actions (and logits) at the same states
            must be the original ones exactly, and the episodes played again must match

An agent whose memory barely moves its policy shows no change here, whatever the labels.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from scorecard.client import MemoryClient
from scorecard.trainer.agent import Agent

from .curator import current_labels, entries_near_people, relabel_entries, restore_labels
from .decisions import DecisionStates, RecordingPolicy, greedy_decisions

Select = Literal["retrieved", "scene"]
DOWNSTREAM = ("success", "human_collisions", "spl", "time_s")


@dataclass
class RelabelEffect:
    """Greedy choices at the same states with the buffer's labels as they were, relabelled and
    restored; and the labels the curator replaced."""

    before_q: dict[int, float]
    before: np.ndarray
    after: np.ndarray
    restored: np.ndarray
    logits_restored: bool  # bit for bit
    labels_restored: bool  # every relabelled entry's q back to its old value
    during: Any = None  # what `while_relabelled` returned


def retrieved_ids(states: DecisionStates, mask: np.ndarray) -> list[int]:
    """The distinct entries the queries of the masked decisions retrieved."""
    ids = states.retrieved[np.asarray(mask, bool)]
    return sorted(set(ids[ids >= 0].tolist()))


def relabel_effect(
    agent: Agent,
    client: MemoryClient,
    buffer: str,
    states: DecisionStates,
    ids: list[int],
    q: float,
    reason: str,
    while_relabelled: Callable[[], Any] | None = None,
) -> RelabelEffect:
    """Greedy actions at `states` before, after relabelling `ids` to `q`, and after restoring."""
    before, logits_before = greedy_decisions(agent, client, buffer, states)
    before_q = relabel_entries(client, buffer, ids, q, reason)
    try:
        after, _ = greedy_decisions(agent, client, buffer, states)
        during = while_relabelled() if while_relabelled is not None else None
    finally:
        restore_labels(client, buffer, before_q, reason=f"restore after: {reason}")
    restored, logits_restored = greedy_decisions(agent, client, buffer, states)
    return RelabelEffect(
        before_q,
        before,
        after,
        restored,
        bool(torch.equal(logits_before, logits_restored)),
        current_labels(client, buffer, before_q) == before_q,
        during,
    )


# --- the navigation situation: passing close to people ---------------------------------------------


def nearest_person(obs: dict[str, torch.Tensor]) -> tuple[np.ndarray, np.ndarray]:
    """(distance (N,), bearing (N,)) of the nearest observed person at each decision, robot
    frame, from the last position of the tracks; inf and 0 where nobody is observed."""
    last = obs["humans"][:, :, -1].numpy().astype(np.float64)  # (N, M, 2)
    seen = obs["humans_mask"].numpy() > 0.5
    dist = np.where(seen, np.hypot(last[..., 0], last[..., 1]), np.inf)
    nearest = dist.argmin(-1)
    rows = np.arange(len(dist))
    d = dist[rows, nearest]
    bearing = np.where(np.isfinite(d), np.arctan2(last[rows, nearest, 1], last[rows, nearest, 0]), 0.0)
    return d, bearing


def rate(count: int, n: int) -> dict[str, Any]:
    from scorecard.trainer.envs import wilson

    return {
        "count": int(count),
        "n": int(n),
        "rate": count / n if n else float("nan"),
        "ci95": wilson(int(count), int(n)),
    }


def directions(
    before: np.ndarray, after: np.ndarray, bearing: np.ndarray, commands: np.ndarray, stop: int
) -> dict[str, Any]:
    """How the choices at the same states moved: counts among the changed ones (Wilson 95%
    intervals) and the mean change of speed and of the turn towards the nearest person over all
    of them (Student-t 95%). Turning towards: omega with the sign of the person's bearing."""
    from scorecard.trainer.envs import t_interval

    changed = before != after
    n = int(changed.sum())
    dv = commands[after, 0] - commands[before, 0]
    toward = (commands[after, 1] - commands[before, 1]) * np.sign(bearing)
    c = changed
    out: dict[str, Any] = {
        "changed": n,
        "slower": rate(int((dv[c] < 0).sum()), n),
        "faster": rate(int((dv[c] > 0).sum()), n),
        "turn_towards_person": rate(int((toward[c] > 0).sum()), n),
        "turn_away_from_person": rate(int((toward[c] < 0).sum()), n),
        "to_stop": rate(int((after[c] == stop).sum()), n),
        "from_stop": rate(int((before[c] == stop).sum()), n),
    }
    for key, values in (("speed_change_mps", dv), ("turn_towards_change_radps", toward)):
        out[key] = {"mean": float(values.mean()) if len(values) else float("nan"), "ci95": t_interval(values)}
    return out


def curate_effect(
    checkpoint: str,
    episode_set: str = "id",
    episodes: int = 16,
    envs: int = 8,
    memory: str = "serve",
    near: float = 1.0,
    select: Select = "retrieved",
    q: float = -1.0,
    replay_restored: bool = True,
) -> dict[str, Any]:
    """The whole study on a navigation memory agent (see the module); a JSON-ready payload."""
    from contextlib import nullcontext

    from scorecard.client.local import local_service
    from scorecard.trainer.checkpoint import git_revision, load_agent
    from scorecard.trainer.envs import (
        STOP,
        get_episode_set,
        paired_difference,
        sensor_layout,
        set_sim_threads,
        sim_config,
    )
    from scorecard.trainer.evaluate import episode_records, play_episodes, summarize
    from scorecard.trainer.memory.deploy import MemoryPolicy, open_eval_buffer
    from scorecard.trainer.memory.evaluate import trained_buffer_of

    if near <= 0:
        raise ValueError(f"near must be a positive distance in metres, got {near}")
    if select not in ("retrieved", "scene"):
        raise ValueError(f"select must be retrieved or scene, got {select!r}")
    torch.set_num_threads(1)
    set_sim_threads(1)
    start = time.time()
    agent, cfg, _ = load_agent(checkpoint)
    sim_cfg = sim_config(cfg.env.sim)
    episode_list = get_episode_set(episode_set, episodes, 0, sim_cfg)
    commands = np.asarray(sensor_layout(cfg.env.sim)["commands"])
    server = local_service() if memory == "serve" else nullcontext(memory)
    with server as address, MemoryClient(address, actor="curator") as client:
        buffer = open_eval_buffer(client, agent, "trained", trained_buffer_of(checkpoint))
        try:

            def play() -> list[dict[str, Any]]:
                policy = MemoryPolicy(agent, client, buffer)
                return [r.to_dict() for r in play_episodes(policy, episode_list, envs, sim_cfg)]

            recorder = RecordingPolicy(agent, client, buffer)
            records_before = [r.to_dict() for r in play_episodes(recorder, episode_list, envs, sim_cfg)]
            states = recorder.states()
            dist, bearing = nearest_person(states.obs)
            close = dist <= near
            ids = retrieved_ids(states, close) if select == "retrieved" else entries_near_people(client, buffer, near)
            effect = relabel_effect(
                agent,
                client,
                buffer,
                states,
                ids,
                q,
                reason=f"curator: q={q:g} for entries {select} near people (<= {near:g} m)",
                while_relabelled=play,
            )
            records_restored = play() if replay_restored else None
            buffer_size = client.get_buffer(buffer).size
        finally:
            client.delete_buffer(buffer)
    records_after = effect.during
    changed = effect.before != effect.after
    old_q = np.array(list(effect.before_q.values()), np.float64)
    ra, rb = episode_records(records_after), episode_records(records_before)
    return {
        "setup": {
            "checkpoint": checkpoint,
            "episode_set": episode_set,
            "episodes": episodes,
            "envs": envs,
            "near_m": near,
            "select": select,
            "q": q,
            "memory_kind": address.split(":", 1)[0],
            "buffer_size": buffer_size,
            "revision": git_revision(),
        },
        "decisions": {
            "recorded": len(states),
            "close_to_people": int(close.sum()),
            "recorded_actions_replayed": float((effect.before == states.actions).mean()),
        },
        "entries": {
            "relabelled": len(effect.before_q),
            "label_changed": int((old_q != q).sum()),
            "old_q_mean": float(old_q.mean()) if len(old_q) else float("nan"),
            "old_q_negative": int((old_q < 0).sum()),
        },
        "action_changed": {
            "close_to_people": rate(int(changed[close].sum()), int(close.sum())),
            "elsewhere": rate(int(changed[~close].sum()), int((~close).sum())),
        },
        "direction_close_to_people": directions(
            effect.before[close], effect.after[close], bearing[close], commands, STOP
        ),
        "restore": {
            "actions_equal": bool(np.array_equal(effect.before, effect.restored)),
            "differing": int((effect.before != effect.restored).sum()),
            "logits_equal": effect.logits_restored,
            "labels_equal": effect.labels_restored,
            "episodes_equal": None
            if records_restored is None
            else json.dumps(records_restored) == json.dumps(records_before),
        },
        "downstream": {
            "before": summarize(records_before),
            "relabelled": summarize(records_after),
            "paired_relabelled_minus_before": [paired_difference(ra, rb, key) for key in DOWNSTREAM],
        },
        "records": {"before": records_before, "relabelled": records_after},
        "wall_s": time.time() - start,
    }


def _pct(r: dict[str, Any]) -> str:
    lo, hi = r["ci95"]
    return f"{r['count']}/{r['n']} = {100 * r['rate']:.2f}% [{100 * lo:.2f}, {100 * hi:.2f}]"


def curate_markdown(p: dict[str, Any]) -> str:
    """The study's payload as markdown: counts with 95% intervals."""
    from scorecard.trainer.envs import format_paired

    s, d, e, r = p["setup"], p["decisions"], p["entries"], p["restore"]
    lines = [
        f"Curator relabelling, `{s['checkpoint']}`, {s['episodes']} `{s['episode_set']}` episodes, "
        f"trained buffer ({s['buffer_size']} entries) on the memory service ({s['memory_kind']}).",
        "",
        f"Situation: nearest observed person within {s['near_m']:g} m: {d['close_to_people']} of "
        f"{d['recorded']} recorded decisions. Curator: q = {s['q']:g} for the {e['relabelled']} entries "
        f"{s['select']} there (their old labels: mean {e['old_q_mean']:.3f}, {e['old_q_negative']} negative, "
        f"{e['label_changed']} other than {s['q']:g}).",
        "",
        "| greedy action changed, same states | count / n [95% CI] |",
        "|---|---|",
        f"| close to people | {_pct(p['action_changed']['close_to_people'])} |",
        f"| elsewhere | {_pct(p['action_changed']['elsewhere'])} |",
        "",
    ]
    dr = p["direction_close_to_people"]
    lines += [
        f"Direction of the {dr['changed']} changed choices close to people (share of them, 95% CI):",
        "",
        "| direction | count / n [95% CI] |",
        "|---|---|",
    ]
    for key in ("slower", "faster", "turn_towards_person", "turn_away_from_person", "to_stop", "from_stop"):
        lines.append(f"| {key.replace('_', ' ')} | {_pct(dr[key])} |")
    for key, unit in (("speed_change_mps", "m/s"), ("turn_towards_change_radps", "rad/s")):
        lo, hi = dr[key]["ci95"]
        lines.append(
            f"| mean {key.rsplit('_', 1)[0].replace('_', ' ')} over all close decisions | "
            f"{dr[key]['mean']:+.4f} {unit} [{lo:+.4f}, {hi:+.4f}] |"
        )
    lines += [
        "",
        "Same episodes with the relabelled buffer, paired (relabelled - before):",
        "",
        format_paired(p["downstream"]["paired_relabelled_minus_before"], "relabelled", "before"),
        "",
        f"Restored labels: greedy actions equal at every state: {r['actions_equal']} ({r['differing']} "
        f"differ); logits bit-equal: {r['logits_equal']}; labels back: {r['labels_equal']}; episodes "
        f"played again equal: {r['episodes_equal']}.",
        "",
    ]
    return "\n".join(lines)
