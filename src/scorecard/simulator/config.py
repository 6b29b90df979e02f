"""One configuration object for the crowd-navigation simulator (pydantic, YAML/dict round trip)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, SerializerFunctionWrapHandler, model_serializer, model_validator

Dynamics = Literal["second_order", "instant"]
MapFamily = Literal["rooms", "corridors", "open", "mixed"]


class CrowdConfig(BaseModel):
    """How the crowd of a training episode is drawn (evaluation sets store these per episode)."""

    model_config = ConfigDict(extra="forbid")

    behaviour: str = "random_waypoints"
    # Training samples density ~ U[density_min, rho_max] per episode (paper: curriculum 0.05 -> 0.2).
    rho_max: float = Field(0.2, ge=0.0, le=1.0)
    density_min: float = Field(0.0, ge=0.0)
    # A fixed density overrides the uniform draw (OOD: 0.2 for every episode).
    density: float | None = Field(None, ge=0.0, le=1.0)
    max_people: int = Field(64, ge=0, description="hard cap so large maps stay tractable")
    params: dict[str, Any] = Field(default_factory=dict, description="behaviour-specific knobs")


class SiteConfig(BaseModel):
    """Site facts: lasting hidden facts of a building (blind doors that people step out of,
    glass panes the LiDAR sees through), drawn per map from its seed. Off by default."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(
        False,
        description="training episodes carry site facts, and the "
        "observation gains 'site_pose' (the robot's pose in the map frame)",
    )
    seed: int = Field(0, ge=0, description="mixed with each map's seed: another building on the same plan")
    # Blind doors: alcoves of identical geometry in walls; people step out of the active ones.
    n_doors: int = Field(4, ge=0, description="door sites per map (all look the same)")
    n_active: int = Field(1, ge=0, description="doors people step out of (a lasting fact of the map)")
    door_rate: float = Field(3.0, ge=0.0, description="people per minute per active door (Poisson)")
    door_stay: float = Field(
        30.0,
        gt=0.0,
        description="s an emerged person walks the map (mean, exponential) before leaving through another door",
    )
    max_emerged: int = Field(
        8, ge=1, description="emerged people present at once per world; arrivals beyond it wait behind their door"
    )
    # Glass: thin panes across main routes; the robot collides with them, LiDAR rays pass through.
    glass_panes: int = Field(2, ge=0, description="panes per map (fewer where no place fits)")

    @model_validator(mode="after")
    def _check(self) -> SiteConfig:
        if self.n_active > self.n_doors:
            raise ValueError("site.n_active must not exceed site.n_doors")
        return self

    def facts_key(self) -> tuple:
        """What decides a map's site facts (the geometry and which doors are active)."""
        return (self.seed, self.n_doors, self.n_active, self.glass_panes)


class SimConfig(BaseModel):
    """Everything that defines the task; serialisable so a run records exactly what it trained on."""

    model_config = ConfigDict(extra="forbid")

    # --- maps -------------------------------------------------------------------------------
    map_family: MapFamily = "mixed"
    map_size: tuple[float, float] = (10.0, 20.0)  # side length range in metres (8..30 supported)
    map_pool_size: int = Field(256, ge=1, description="training maps are drawn from this many seeds")
    map_repeat: int | None = Field(
        None,
        ge=1,
        description="training: each world plays this many consecutive episodes on one "
        "map, then moves to a fresh one no other block uses (not from the pool): a map's earlier "
        "episodes tell about its later ones, but no map comes back in another block. None: every "
        "episode draws its map from the pool",
    )
    grid_resolution: float = Field(0.1, gt=0.0, description="navigable grid / geodesic cell, m")
    geodesic_range: tuple[float, float] = (2.0, 12.0)
    min_geodesic_ratio: float = 1.1  # geodesic / Euclidean below this is "trivially straight"
    straight_keep_prob: float = 0.1  # ...and such pairs are kept with this probability only
    start_goal_margin: float = 0.1  # start/goal keep this much clearance beyond the robot radius
    goals_per_map: int | None = Field(
        None,
        ge=1,
        description="draw goals from this many fixed cells per map, whose fast-marching "
        "fields are computed once per map and kept (about 0.1 MB each): an episode start then "
        "costs no field. None: any free cell, a new field per episode. The named evaluation sets "
        "always draw from any free cell",
    )

    # --- robot ------------------------------------------------------------------------------
    robot_radius: float = 0.3
    dynamics: Dynamics = "second_order"
    decision_substeps: int = Field(10, ge=1)  # model steps per decision (3 Hz at dt = 1/30 s)
    physics_dt: float = 1.0 / 30.0
    v_max: float = 0.996
    w_max: float = 2.914

    # --- task -------------------------------------------------------------------------------
    max_steps: int = Field(500, ge=1, description="decision budget per episode (truncation)")
    success_radius: float = 0.3
    end_on_collision: bool = False
    reward_success: float = 2.5
    reward_distance: float = 1.0
    collision_cost: float = 0.1
    # A separate cost for human contacts (None: the paper's single C_colli for any contact, so a
    # decision touching a wall and a person pays once). Set, walls pay collision_cost and people
    # pay this, each on its own.
    human_collision_cost: float | None = Field(None, ge=0.0)
    # A dense cost for coming close to people before touching them (None: off, the paper's reward).
    # Each decision pays proximity_cost * (1 - gap / proximity_margin) for the smallest
    # surface-to-surface gap to any person during the decision, so 0 at the margin and the full
    # cost at contact: a gradient to steer by, where the contact cost only says "too late".
    proximity_cost: float | None = Field(None, ge=0.0)
    proximity_margin: float = Field(0.5, gt=0.0, description="m, surface to surface")
    slack_cost: float = 0.01
    # "contact": penalise every decision with any contact (pushing along a wall is not free);
    # "start": only decisions where a new contact starts.
    collision_penalty: Literal["contact", "start"] = "contact"
    # Training-only shaping, off (0) in the paper's reward: an episode that ends without success
    # before its time limit (a STOP away from the goal, or a collision with end_on_collision)
    # costs failed_stop_penalty plus failed_stop_penalty_per_m per metre of geodesic distance
    # still to go. The trainer sets them in the worlds it trains in (its env.failed_stop_penalty).
    failed_stop_penalty: float = Field(0.0, ge=0.0)
    failed_stop_penalty_per_m: float = Field(0.0, ge=0.0)

    # --- sensors ----------------------------------------------------------------------------
    lidar_beams: int = Field(72, ge=4)
    lidar_max_range: float = 8.0
    lidar_noise_std: float = 0.0  # metres, Gaussian, applied to hits below max range
    odom_noise_std: tuple[float, float] = (0.0, 0.0)  # (m per m travelled, rad per rad turned)
    human_slots: int = Field(8, ge=1)  # M nearest visible people
    human_history: int = Field(4, ge=1)  # T positions, one per decision, oldest first
    human_fov_deg: float = Field(360.0, gt=0.0, le=360.0)
    human_max_range: float = 8.0
    route_hint: float | None = Field(
        None,
        gt=0.0,
        description="privileged, off in the paper's setting: add an observation "
        "'route' [geodesic distance to the goal, cos, sin of the bearing (robot frame) to the "
        "point of least geodesic distance on a ring of this many metres], what a global planner "
        "on the map would hand a local policy. None: no such observation",
    )

    # --- crowd ------------------------------------------------------------------------------
    crowd: CrowdConfig = Field(default_factory=CrowdConfig)
    # The crowd integrates at 9 Hz (3 steps per decision); the physics interpolates between them.
    crowd_substeps: int = Field(3, ge=1)
    crowd_waypoints: int = Field(8, ge=2, description="waypoint distance fields per map")
    person_radius: tuple[float, float] = (0.2, 0.3)

    # --- site facts (off by default) --------------------------------------------------------
    site: SiteConfig = Field(default_factory=SiteConfig)

    @model_validator(mode="after")
    def _check(self) -> SimConfig:
        if self.map_size[0] > self.map_size[1] or self.map_size[0] < 4.0:
            raise ValueError("map_size must be an increasing range with sides >= 4 m")
        if self.geodesic_range[0] >= self.geodesic_range[1]:
            raise ValueError("geodesic_range must be increasing")
        return self

    @model_serializer(mode="wrap")
    def _serialise(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        # Default site settings are left out, so a config without site facts dumps (and hashes,
        # and saves) exactly as it did before the field existed.
        data = handler(self)
        if isinstance(data, dict) and self.site == SiteConfig():
            data.pop("site", None)
        return data

    @property
    def decision_dt(self) -> float:
        return self.physics_dt * self.decision_substeps

    @property
    def crowd_dt(self) -> float:
        return self.decision_dt / self.crowd_substeps

    # --- serialisation ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SimConfig:
        return cls.model_validate(data)

    def to_yaml(self, path: str | Path | None = None) -> str:
        text = yaml.safe_dump(self.to_dict(), sort_keys=False)
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_yaml(cls, source: str | Path) -> SimConfig:
        """Load from a YAML file path or a YAML string."""
        text = str(source)
        if isinstance(source, Path) or ("\n" not in text and len(text) < 1024 and Path(text).is_file()):
            text = Path(source).read_text()
        return cls.from_dict(yaml.safe_load(text) or {})

    def with_overrides(self, **overrides: Any) -> SimConfig:
        """Copy with top-level overrides; `crowd` and `site` may be dicts merged into the current ones."""
        data = self.to_dict()
        for key, value in overrides.items():
            if key in ("crowd", "site") and isinstance(value, dict):
                data.setdefault(key, {}).update(value)
            elif isinstance(value, BaseModel):
                data[key] = value.model_dump(mode="json")
            else:
                data[key] = value
        return SimConfig.from_dict(data)
