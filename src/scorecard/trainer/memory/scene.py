"""Scene snapshots for stored scorecards: what the robot saw at step t_n - k, for curators.

Each stored entry carries `meta["scene"]` (the wire schema `Scene`, version 1, robot frame),
built from the agent's own observations, so nothing is recorded per step beyond what the
rollout storage already keeps (training) or a view of each step's observation (online), and a
snapshot is built only for the entries picked for storing:

  robot    at (0, 0) heading 0; v and omega of the command in force (the previous action);
           odometry pose in the episode's start frame
  goal     from the goal observation (distance, bearing)
  people   the observed people (last position; velocity from the last two, over one decision)
  lidar    the scan, beam 0 straight ahead, counter-clockwise
  action   the entry's action a_{t_n-k} with its (v, omega)
  outcome  what happened at t_n (success, human collision, ...), the label, V and A there
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import torch

from scorecard.client import Scene

from ..rollout import EVENT_FLAGS, RolloutStorage

SCENE_OBS = ("scan", "goal", "odom", "prev_action", "humans", "humans_mask", "site_pose")


@lru_cache(maxsize=1)
def default_layout() -> dict[str, Any]:
    """The simulator's sensor layout (decision period, action table, LiDAR geometry)."""
    from ..envs import sensor_layout

    return sensor_layout()


def _r(x: float, digits: int = 3) -> float:
    return round(float(x), digits)


def scene_from_observation(
    obs: Mapping[str, Any],
    action: int,
    *,
    layout: Mapping[str, Any] | None = None,
    step: int | None = None,
    outcome: dict[str, Any] | None = None,
    episode: str | None = None,
    map_name: str | None = None,
    agent: str | None = None,
    site: SiteGeometry | None = None,
) -> dict[str, Any]:
    """One world's observation (arrays without the batch axis) -> a Scene as JSON; `site` (with
    a `site_pose` observation): the site's doors and glass, drawn in the robot's frame."""
    lay = layout or default_layout()
    commands = lay["commands"]
    scene: dict[str, Any] = {
        "version": 1,
        "frame": "robot",
        "step": step,
        "agent": agent,
        "episode": episode,
        "map": map_name,
    }
    robot: dict[str, Any] = {"radius": lay["robot_radius"]}
    if "prev_action" in obs:
        prev = int(np.asarray(obs["prev_action"]))
        if 0 <= prev < len(commands):
            robot["v"], robot["omega"] = _r(commands[prev][0]), _r(commands[prev][1])
    if "odom" in obs:
        ox, oy, c, s = (float(v) for v in np.asarray(obs["odom"], np.float64)[:4])
        robot["odometry"] = {"x": _r(ox), "y": _r(oy), "heading": _r(math.atan2(s, c))}
    scene["robot"] = robot
    if "site_pose" in obs:  # a site's robot localises on its map: version 2 carries the pose
        x, y, c, s = (float(v) for v in np.asarray(obs["site_pose"], np.float64)[:4])
        scene["version"] = 2
        scene["site_pose"] = {"x": _r(x), "y": _r(y), "heading": _r(math.atan2(s, c))}
        if site is not None:
            scene.update(site_in_robot_frame(site, (x, y), (c, s)))
    if "goal" in obs:
        d, c, s = (float(v) for v in np.asarray(obs["goal"], np.float64)[:3])
        scene["goal"] = {"x": _r(d * c), "y": _r(d * s)}
    a = int(action)
    scene["action"] = {"index": a}
    if 0 <= a < len(commands):
        scene["action"].update(v=_r(commands[a][0]), omega=_r(commands[a][1]))
    if "humans" in obs:
        scene["people"] = _people(
            np.asarray(obs["humans"], np.float64),
            np.asarray(obs.get("humans_mask", np.ones(len(obs["humans"]))), bool),
            lay["decision_dt"],
            lay["person_radius"],
        )
    if "scan" in obs:
        ranges = np.asarray(obs["scan"], np.float64).tolist()
        scene["lidar"] = {
            "angle_min": _r(lay["lidar_angle_min"], 6),
            "angle_increment": _r(lay["lidar_fov"] / max(len(ranges), 1), 6),
            "range_max": lay["lidar_range"],
            "ranges": [_r(v, 2) for v in ranges],
        }
    if outcome is not None:
        scene["outcome"] = outcome
    # Validated here, where a mistake is the trainer's, rather than as a 422 from the service.
    return Scene.model_validate(scene).model_dump(mode="json", exclude_none=True)


@dataclass(frozen=True)
class SiteGeometry:
    """A site map's doors and glass in the map frame (the simulator's site facts), for a curator's
    view of a scene: which doors people step out of is a fact of the site that no sensor shows."""

    doors: np.ndarray  # (D, 2) door openings
    normals: np.ndarray  # (D, 2) out of the wall into the room
    active: np.ndarray  # (D,) bool
    glass: np.ndarray  # (G, 4) panes [x0, y0, x1, y1]
    door_width: float = 1.0


def site_in_robot_frame(site: SiteGeometry, xy: tuple[float, float], cs: tuple[float, float]) -> dict[str, Any]:
    """Doors (the segment across each opening) and glass panes in the robot's frame."""
    (x, y), (c, s) = xy, cs

    def frame(px: float, py: float) -> tuple[float, float]:
        dx, dy = px - x, py - y
        return _r(c * dx + s * dy), _r(-s * dx + c * dy)

    doors = []
    for (dx, dy), (nx, ny), active in zip(site.doors, site.normals, site.active):
        half = site.door_width / 2  # across the opening: perpendicular to the wall's normal
        x0, y0 = frame(dx - ny * half, dy + nx * half)
        x1, y1 = frame(dx + ny * half, dy - nx * half)
        doors.append({"x0": x0, "y0": y0, "x1": x1, "y1": y1, "active": bool(active)})
    glass = []
    for gx0, gy0, gx1, gy1 in site.glass:
        x0, y0 = frame(gx0, gy0)
        x1, y1 = frame(gx1, gy1)
        glass.append({"x0": x0, "y0": y0, "x1": x1, "y1": y1})
    return {"doors": doors, "glass": glass}


def _people(tracks: np.ndarray, mask: np.ndarray, dt: float, radius: float) -> list[dict[str, float]]:
    """(M, T, 2) tracks in the robot frame, oldest first, and their (M,) mask -> people."""
    out = []
    for m in np.flatnonzero(mask):
        x, y = tracks[m, -1]
        vx, vy = (tracks[m, -1] - tracks[m, -2]) / dt if tracks.shape[1] > 1 else (0.0, 0.0)
        out.append({"x": _r(x), "y": _r(y), "vx": _r(vx), "vy": _r(vy), "radius": radius})
    return out


def event_at(success: bool, human: bool, env: bool, terminated: bool, truncated: bool) -> str:
    """The one word for what happened at a step, the most telling first."""
    if success:
        return "success"
    if human:
        return "human_collision"
    if env:
        return "env_collision"
    if terminated:
        return "failed_stop"
    if truncated:
        return "timeout"
    return "none"


def _maybe(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else _r(x, 4)


class TrainingScenes:
    """Scenes of a training rollout's stored entries (`TrainingMemory.fill_from_rollout`).

    Keeps the last `lookback` steps of observations of the previous rollout, so that step
    t_n - k exists at a rollout's start, as `RolloutStorage.lookback` does for h and a;
    `within_rollout` clamps to the rollout's first step instead (the observation-query
    ablations, whose entries do the same)."""

    def __init__(
        self, lookback: int, agent_id: str, within_rollout: bool = False, layout: Mapping[str, Any] | None = None
    ):
        self.k = lookback
        self.agent_id = agent_id
        self.within_rollout = within_rollout
        self.layout = layout
        self._tail: dict[str, torch.Tensor] = {}

    def attach(self, storage: RolloutStorage) -> None:
        """Ask the rollout for the per-step collision flags the outcomes need."""
        for _, key in EVENT_FLAGS:
            storage.aux[key] = torch.zeros(storage.num_steps, storage.num_envs, dtype=torch.bool)

    def build(
        self, storage: RolloutStorage, t_idx: torch.Tensor, b_idx: torch.Tensor, actions: torch.Tensor, q: torch.Tensor
    ) -> list[dict[str, Any]]:
        """One meta dict {"scene": ...} per selected (t_n, b); then keeps this rollout's tail."""
        keys = [k for k in SCENE_OBS if k in storage.obs]
        metas = []
        done = storage.dones
        for j, (t, b) in enumerate(zip(t_idx.tolist(), b_idx.tolist())):
            ep_step = int(storage.episode_step[t, b])
            back = min(ep_step, self.k)
            if self.within_rollout or not self._has_tail(keys, t - back):
                back = min(back, t)
            src = t - back
            obs = {key: (storage.obs[key][src, b] if src >= 0 else self._tail[key][src, b]).numpy() for key in keys}
            ends = torch.nonzero(done[t:, b]).flatten()
            success = bool(storage.successes[t + int(ends[0]), b]) if len(ends) else None
            flag = {name: bool(storage.aux[key][t, b]) if key in storage.aux else False for name, key in EVENT_FLAGS}
            event = event_at(
                bool(storage.successes[t, b]),
                flag["collision_human"],
                flag["collision_env"],
                bool(storage.terminated[t, b]),
                bool(storage.truncated[t, b]),
            )
            outcome = {
                "event": event,
                "success": success,
                "label_step": ep_step,
                "q": _maybe(float(q[j])),
                "value": _maybe(float(storage.values[t, b])),
                "advantage": _maybe(float(storage.advantages[t, b])),
                "reward": _maybe(float(storage.rewards[t, b])),
            }
            scene = scene_from_observation(
                obs, int(actions[j]), layout=self.layout, step=ep_step - back, outcome=outcome, agent=self.agent_id
            )
            metas.append({"scene": scene})
        self._keep_tail(storage, keys)
        return metas

    def _has_tail(self, keys: Sequence[str], src: int) -> bool:
        return src >= 0 or all(key in self._tail and -src <= self._tail[key].shape[0] for key in keys)

    def _keep_tail(self, storage: RolloutStorage, keys: Sequence[str]) -> None:
        for key in keys:
            current = storage.obs[key][-self.k :] if self.k else storage.obs[key][:0]
            old = self._tail.get(key)
            joined = current if old is None or old.shape[1:] != current.shape[1:] else torch.cat([old, current])
            self._tail[key] = joined[-self.k :].clone() if self.k else joined.clone()


def online_scenes(
    trace: Any,
    back: np.ndarray,
    picks: np.ndarray,
    q: np.ndarray,
    advantages: np.ndarray | None,
    success: bool,
    terminated: bool,
    *,
    episode: str | None,
    map_name: str | None,
    agent: str,
    layout: Mapping[str, Any] | None = None,
    site: SiteGeometry | None = None,
) -> list[dict[str, Any]]:
    """Scenes of an online episode's stored entries: step `back[j]` shown, labelled at `picks[j]`."""
    last = len(trace) - 1
    metas = []
    for j, (src, t) in enumerate(zip(np.asarray(back).tolist(), np.asarray(picks).tolist())):
        end = t == last
        env_hit = bool(trace.env_collision[t]) if t < len(trace.env_collision) else False
        event = event_at(
            end and success,
            bool(trace.human_collision[t]),
            env_hit,
            end and terminated and not success,
            end and not terminated,
        )
        outcome = {
            "event": event,
            "success": success,
            "label_step": int(t),
            "q": _maybe(float(q[j])),
            "value": _maybe(float(trace.values[t])),
            "advantage": None if advantages is None else _maybe(float(advantages[j])),
            "reward": _maybe(float(trace.rewards[t])),
        }
        scene = scene_from_observation(
            trace.observations[src],
            trace.actions[src],
            layout=layout,
            step=int(src),
            outcome=outcome,
            episode=episode,
            map_name=map_name,
            agent=agent,
            site=site,
        )
        metas.append({"scene": scene})
    return metas


def observation_row(obs: Mapping[str, np.ndarray], i: int) -> dict[str, np.ndarray]:
    """World i's part of a batched observation, as views (no copy; the env hands out fresh arrays)."""
    return {k: obs[k][i] for k in SCENE_OBS if k in obs}
