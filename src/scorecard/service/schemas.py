"""Wire schemas of the memory service: the one contract shared by the server and the client SDK.

Vectors travel as JSON lists or, in the binary encoding (see ``codec``), as raw little-endian
float32 arrays; either way they validate into numpy arrays, so the engine only sees numpy.
Everything here is plain pydantic: no FastAPI, so the client can import it cheaply.
"""

from __future__ import annotations

import itertools
from typing import TYPE_CHECKING, Annotated, Any, Final, Literal

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PlainSerializer,
    WithJsonSchema,
    model_validator,
)

from .defaults import NAME_PATTERN

# Documented limits (also in the README): they bound memory per request and keep latency flat.
MAX_DIM = 4096
MAX_NUM_ACTIONS = 4096
MAX_CAPACITY = 1_000_000
MAX_STORE_BATCH = 8192
MAX_QUERY_BATCH = 1024
MAX_K = 256
MAX_PAGE_LIMIT = 1000
MAX_META_BYTES = 8192
MAX_LABEL_LENGTH = 128
LABEL_PATTERN = r"^[A-Za-z0-9_.:\-/@]{1,128}$"
Q_HISTOGRAM_BINS = 10
# Behind a shard proxy: the buffer a create or import acts on, sent by the SDK (the proxy routes
# by it and the shard checks it against the body), and the shard that answered.
BUFFER_HEADER = "X-Scorecard-Buffer"
SHARD_HEADER = "X-Scorecard-Shard"

INT64_MAX = 2**63 - 1  # ids and steps are SQLite integers
Role = Literal["agent", "curator", "admin"]


def _integral(value: Any) -> Any:
    """JSON Schema's integer includes 1.0; the server validates wire input strictly (no true for
    1, no "5" for 5), so an integral float is made an int first."""
    if type(value) is float and value.is_integer():
        return int(value)
    return value


Integer = Annotated[int, BeforeValidator(_integral)]
"""An integer on the wire: 3 or 3.0, not true or "3"."""


def _bounded_integer(ge: int, le: int) -> Any:
    # Bounds before the validator, or pydantic writes them to the schema as "ge"/"le", not "minimum".
    return Annotated[int, Field(ge=ge, le=le), BeforeValidator(_integral)]


# The float32 conversion rounds |x| < 2**128 - 2**103 to a finite value and anything larger to
# infinity (refused): that bound, exclusive, is what the schema states.
FLOAT32_BOUND = 2.0**128 - 2.0**103
_NUMBER_TYPES = frozenset({int, float})


def _numbers_only(value: Any, ndim: int) -> bool:
    """True if a list input holds only JSON numbers: numpy would also take bools and numeric
    strings, which the schema (and so the server) does not accept."""
    try:
        items = value if ndim == 1 else itertools.chain.from_iterable(value)
        return set(map(type, items)) <= _NUMBER_TYPES
    except TypeError:  # a row that is not a list: the shape check names it
        return True


def _as_float_array(ndim: int, dtype: type = np.float32, columns: int | None = None) -> Any:
    precision = "float32" if dtype is np.float32 else "float64"

    def convert(value: Any) -> np.ndarray:
        if isinstance(value, (str, bytes, dict)):
            raise ValueError(f"expected an array of numbers, got {type(value).__name__}")
        if isinstance(value, (list, tuple)) and not _numbers_only(value, ndim):
            raise ValueError("expected an array of numbers (not strings, booleans or nulls)")
        try:
            array: np.ndarray = np.asarray(value, dtype=dtype)
        except (TypeError, ValueError, OverflowError) as exc:
            if "inhomogeneous" in str(exc):
                raise ValueError("rows have different lengths") from None
            raise ValueError(f"expected an array of numbers ({exc})") from None
        if array.ndim != ndim:
            shape = "a list of numbers" if ndim == 1 else "a list of equal-length lists of numbers"
            raise ValueError(f"expected {shape}, got an array of shape {array.shape}")
        if columns is not None and array.shape[-1] != columns:
            raise ValueError(
                f"expected {columns} numbers (x, y) per {'row' if ndim == 2 else 'position'}, "
                f"got an array of shape {array.shape}"
            )
        if array.size and not np.isfinite(array).all():
            raise ValueError(f"contains NaN or infinite values (after {precision} conversion)")
        return array

    return convert


def _to_list(array: np.ndarray) -> list[Any]:
    return array.tolist()


_NUMBER = {"type": "number", "exclusiveMinimum": -FLOAT32_BOUND, "exclusiveMaximum": FLOAT32_BOUND}

Vector = Annotated[
    np.ndarray,
    BeforeValidator(_as_float_array(1)),
    PlainSerializer(_to_list, when_used="json"),
    WithJsonSchema({"type": "array", "items": {"type": "number"}}),
]
"""A finite float32 vector; JSON list in, numpy out."""

Matrix = Annotated[
    np.ndarray,
    BeforeValidator(_as_float_array(2)),
    PlainSerializer(_to_list, when_used="json"),
    WithJsonSchema({"type": "array", "items": {"type": "array", "items": {"type": "number"}}}),
]
"""A finite float32 matrix (rows of equal length); JSON list of lists in, numpy out."""

# Request-side vectors say in the schema what the server accepts: float32 numbers, non-empty
# rows, the documented batch limits. What no schema can say (a key's size must be the buffer's
# `dim`, rows of one matrix must be of equal length) is checked by the engine, answering 422.
_KEY = {"type": "array", "items": _NUMBER, "minItems": 1, "maxItems": MAX_DIM}
_STATE = {"type": "array", "items": _NUMBER, "minItems": 1}

KeyVector = Annotated[np.ndarray, BeforeValidator(_as_float_array(1)), WithJsonSchema(_KEY)]
"""One key (the buffer's `dim` numbers)."""

StateVector = Annotated[np.ndarray, BeforeValidator(_as_float_array(1)), WithJsonSchema(_STATE)]
"""One raw hidden state (the buffer's `state_dim` numbers, when it fixes one)."""


def _rows(row: dict[str, Any], max_rows: int) -> Any:
    schema = {"type": "array", "items": row, "minItems": 1, "maxItems": max_rows}
    return Annotated[np.ndarray, BeforeValidator(_as_float_array(2)), WithJsonSchema(schema)]


# Positions are float64: a site map in metres needs more than float32's 7 digits far from its
# origin, and a radius test on rounded coordinates would move entries across the boundary.
_POSITION = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}

Position = Annotated[
    np.ndarray,
    BeforeValidator(_as_float_array(1, np.float64, columns=2)),
    WithJsonSchema(_POSITION),
]
"""A robot's (x, y) in the site map's frame, metres (finite float64)."""

PositionRows = Annotated[
    np.ndarray,
    BeforeValidator(_as_float_array(2, np.float64, columns=2)),
    WithJsonSchema({"type": "array", "items": _POSITION, "minItems": 1, "maxItems": MAX_QUERY_BATCH}),
]
"""(B, 2) positions, one row per query."""

if TYPE_CHECKING:  # what the validators below produce
    QueryRows = np.ndarray
    KeyRows = np.ndarray
    StateRows = np.ndarray
    EntryId = int
    StateDim = int
    Step = int
else:
    QueryRows = _rows(_KEY, MAX_QUERY_BATCH)
    KeyRows = _rows(_KEY, MAX_STORE_BATCH)
    StateRows = _rows(_STATE, MAX_STORE_BATCH)

    EntryId = _bounded_integer(-INT64_MAX - 1, INT64_MAX)
    """An entry id (ids start at 1; any other int64 names no entry: 404)."""
    StateDim = _bounded_integer(1, MAX_DIM)
    Step = _bounded_integer(0, INT64_MAX)

BufferName = Annotated[str, Field(pattern=NAME_PATTERN, description="Letters, digits, '_', '.', '-'; 1-64 chars.")]
Label = Annotated[str, Field(pattern=LABEL_PATTERN, max_length=MAX_LABEL_LENGTH)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True, allow_inf_nan=False)


# ---------------------------------------------------------------------------------------------
# Buffers


class BufferConfig(_Model):
    """A named FIFO memory: the paper's buffer M with N = capacity entries."""

    name: BufferName
    dim: Integer = Field(ge=1, le=MAX_DIM, description="Key size: the output size of the projection f_c.")
    num_actions: Integer = Field(ge=1, le=MAX_NUM_ACTIONS, description="Size of the discrete action set.")
    capacity: Integer = Field(default=512, ge=1, le=MAX_CAPACITY, description="FIFO size N (paper: 512).")
    state_dim: StateDim | None = Field(
        default=None, description="Size of the optional raw hidden state; None: not fixed."
    )


class BufferStats(BufferConfig):
    size: int
    inserted_total: int
    evicted_total: int
    relabeled_total: int
    queries_total: int
    oldest_id: int | None
    newest_id: int | None
    q_histogram: QHistogram
    by_source: dict[str, int]
    by_agent: dict[str, int]


class QHistogram(_Model):
    edges: list[float] = Field(description=f"{Q_HISTOGRAM_BINS + 1} bin edges over [-1, 1].")
    counts: list[int]


class BufferList(_Model):
    buffers: list[BufferStats]


# ---------------------------------------------------------------------------------------------
# Entries


class EntryIn(_Model):
    """One scorecard: key f_c(h_{t_n-k}), action a_{t_n-k} and the saturated value Q_bar_{t_n}."""

    key: KeyVector
    action: Integer = Field(ge=0, le=MAX_NUM_ACTIONS - 1)
    q: float = Field(ge=-1.0, le=1.0)
    advantage: float | None = None
    source: Label = "train"
    agent_id: Label | None = None
    episode_id: Label | None = None
    step: Step | None = None
    state: StateVector | None = Field(default=None, description="Raw hidden state h, for re-keying.")
    position: Position | None = Field(
        default=None,
        description="[x, y]: where the robot was, metres in the site map's frame; a `near` query "
        "finds only entries that have one.",
    )
    meta: dict[str, Any] | None = Field(default=None, description=f"Free-form JSON, at most {MAX_META_BYTES} bytes.")


_LABEL = {"type": "string", "pattern": LABEL_PATTERN, "maxLength": MAX_LABEL_LENGTH}


def _column(items: dict[str, Any], nullable: bool = True) -> Any:
    """A per-row column's schema (the engine checks it, naming entries[i].<field>)."""
    schema: dict[str, Any] = {"type": "array", "items": items, "minItems": 1, "maxItems": MAX_STORE_BATCH}
    return WithJsonSchema({"anyOf": [schema, {"type": "null"}]} if nullable else schema, mode="validation")


def _label_column(nullable: bool) -> Any:
    """One label for every row, one per row (null: none, where allowed), or null (where allowed)."""
    row = {"anyOf": [_LABEL, {"type": "null"}]} if nullable else _LABEL
    forms = [_LABEL, {"type": "array", "items": row, "minItems": 1, "maxItems": MAX_STORE_BATCH}]
    return WithJsonSchema({"anyOf": [*forms, {"type": "null"}] if nullable else forms}, mode="validation")


class EntryColumns(_Model):
    """A store batch as columns, row i holding entry i: the same fields and rules as `EntryIn`.

    One key matrix instead of a vector object per entry: the SDK sends this, since decoding and
    validating thousands of small objects cost the server more than storing them. A single
    label broadcasts to every row. Errors still name the entry, as ``entries[i].<field>``.
    Every column has one value per row of `key`.
    """

    key: KeyRows = Field(description="(B, dim) keys.")
    # Ranges and labels are checked by the engine (their schemas below say the same), so that a
    # bad value is named entries[i].<field> rather than by a branch of a type union.
    action: Annotated[list[Integer], _column({"type": "integer", "minimum": 0, "maximum": MAX_NUM_ACTIONS - 1},
                                             nullable=False)]  # fmt: skip
    q: Annotated[list[float], _column({"type": "number", "minimum": -1.0, "maximum": 1.0}, nullable=False)]
    advantage: Annotated[list[float | None] | None, _column({"anyOf": [{"type": "number"}, {"type": "null"}]})] = None
    source: Annotated[Any, _label_column(nullable=False)] = "train"
    agent_id: Annotated[Any, _label_column(nullable=True)] = None
    episode_id: Annotated[Any, _label_column(nullable=True)] = None
    step: Annotated[list[Integer | None] | None, _column({"anyOf": [
        {"type": "integer", "minimum": 0, "maximum": INT64_MAX}, {"type": "null"}]})] = None  # fmt: skip
    state: StateRows | None = Field(
        default=None, description="(B, state_dim) raw hidden states, for every row or none."
    )
    # Checked by the engine (entries[i].position), like the ranges above.
    position: Annotated[Any, _column({"anyOf": [_POSITION, {"type": "null"}]})] = Field(
        default=None,
        description="(B, 2) positions [x, y] in the site map's frame, metres; a row may be null "
        "(that entry has no position).",
    )
    meta: list[dict[str, Any] | None] | None = Field(
        default=None, description=f"Free-form JSON objects, at most {MAX_META_BYTES} bytes each."
    )


class StoreRequest(_Model):
    """Exactly one of `entries` (a list of objects) and `columns` (one array per field). The
    engine checks that, so that the error names the field (a model-level error has no location);
    the `oneOf` tells clients the same."""

    model_config = ConfigDict(json_schema_extra={"oneOf": [
        {"required": ["entries"], "properties": {"entries": {"type": "array"}}},
        {"required": ["columns"], "properties": {"columns": {"type": "object"}}},
    ]})  # fmt: skip

    entries: list[EntryIn] | None = Field(default=None, min_length=1, max_length=MAX_STORE_BATCH)
    columns: EntryColumns | None = None
    idempotency_key: Label | None = Field(
        default=None, description="Retrying with the same key returns the first answer instead of storing twice."
    )


class StoreResponse(_Model):
    ids: list[int]
    evicted: list[int]
    replayed: bool = Field(default=False, description="True when answered from the idempotency record.")


class Relabel(_Model):
    """One label change, as kept in an entry's audit history."""

    old_q: float
    new_q: float
    who: str
    at: float = Field(description="Unix time in seconds.")
    reason: str


class Entry(_Model):
    id: int
    key: Vector
    action: int
    q: float
    advantage: float | None
    source: str
    agent_id: str | None
    episode_id: str | None
    step: int | None
    state: Vector | None
    position: list[float] | None = Field(
        default=None, min_length=2, max_length=2, description="[x, y] in the site map's frame, metres; None: none."
    )
    meta: dict[str, Any] | None
    created_at: float
    history: list[Relabel] = Field(default_factory=list)


class EntryPage(_Model):
    entries: list[Entry]
    next_cursor: int | None = Field(description="Pass as `after` to get the next page; None at the end.")


class RelabelRequest(_Model):
    q: float = Field(ge=-1.0, le=1.0)
    reason: str = Field(default="", max_length=1000)


class RekeyRequest(_Model):
    ids: list[EntryId] = Field(min_length=1, max_length=MAX_STORE_BATCH, json_schema_extra={"uniqueItems": True})
    keys: KeyRows = Field(description="One key per id, in the same order.")


class RekeyResponse(_Model):
    updated: int


# ---------------------------------------------------------------------------------------------
# Queries


class NearFilter(_Model):
    """Retrieval near a place: each query row looks only at the entries stored with a position
    within `radius` of that row's position (Euclidean, inclusive, in float64)."""

    positions: PositionRows = Field(
        description="(B, 2): one [x, y] per query row, in the order of `queries`; metres in the site map's frame."
    )
    radius: float = Field(gt=0.0, description="Metres, > 0 and finite.")


class QueryRequest(_Model):
    queries: QueryRows = Field(description="One row per query, each of the buffer's `dim`.")
    k: Integer = Field(default=5, ge=1, le=MAX_K, description="Top-K (paper: 5).")
    tau: float = Field(default=1.0, gt=0.0, le=1e6, description="Softmax temperature (paper: 1.0).")
    include_keys: bool = False
    include_states: bool = False
    near: NearFilter | None = Field(
        default=None,
        description="Take each row's top-K only among the entries with a position within `radius` "
        "of the row's position; entries without a position are never found. A row may then find fewer than k "
        "entries, or none (all-zero pooled features, as for an empty buffer).",
    )


class QueryResult(_Model):
    """Top-K entries for one query, best first; `weights` is the paper's alpha over the top-K.

    Every list holds what the row found: min(k, buffer size) entries, or fewer (possibly none)
    with `near`.
    """

    ids: list[int]
    similarities: Vector
    weights: Vector
    actions: list[int]
    q: Vector
    keys: Matrix | None = None
    states: Matrix | None = None


class Pooled(_Model):
    """Alpha-weighted pooled features over what each row found, one row per query; all zeros for a
    row that found nothing (an empty buffer, or nothing near)."""

    key: Matrix
    action_hist: Matrix
    q: Vector


class QueryResponse(_Model):
    results: list[QueryResult]
    pooled: Pooled


# ---------------------------------------------------------------------------------------------
# Errors and health


class ErrorDetail(_Model):
    code: str
    message: str
    field: str | None = None


class ErrorResponse(_Model):
    error: ErrorDetail


class Health(_Model):
    status: Literal["ok"]
    version: str


class Ready(_Model):
    status: Literal["ready", "loading"]
    buffers: int


class WhoAmI(_Model):
    """The caller's key as the service sees it (what the console shows and greys out)."""

    name: str
    role: Role


# ---------------------------------------------------------------------------------------------
# Scene snapshots: `meta["scene"]` of an entry
#
# The situation the entry's state came from (step t_n - k), as the robot saw it, so that a
# curator can judge the label. The service checks the shape and stores it as data; it knows no
# simulator. Any agent can fill one: the trainer does from its observations, a real robot from
# its own sensors. Frame "robot": metres, x straight ahead, y to the left, angles in radians
# counter-clockwise from x; the robot at (0, 0) heading 0 unless `robot` says otherwise.

SCENE_VERSION: Final = 2  # what this service writes and documents; it reads SCENE_VERSIONS
SCENE_VERSIONS = (1, 2)
MAX_SCENE_PEOPLE = 64
MAX_SCENE_BEAMS = 1440
MAX_SCENE_WALLS = 256
SceneEvent = Literal["success", "human_collision", "env_collision", "timeout", "failed_stop", "none"]


class ScenePoint(_Model):
    x: float
    y: float


class ScenePose(ScenePoint):
    heading: float = 0.0


class SceneRobot(_Model):
    x: float = 0.0
    y: float = 0.0
    heading: float = 0.0
    radius: float | None = Field(default=None, gt=0)
    v: float | None = Field(default=None, description="Linear velocity, m/s (the command in force).")
    omega: float | None = Field(default=None, description="Angular velocity, rad/s.")
    odometry: ScenePose | None = Field(default=None, description="Pose in the episode's start frame.")


class SceneAction(_Model):
    """The action taken in this state: the entry's action, with what it commands."""

    index: int = Field(ge=0)
    v: float | None = None
    omega: float | None = None


class ScenePerson(_Model):
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    radius: float | None = Field(default=None, gt=0)


class SceneLidar(_Model):
    """A planar range scan: beam i points at angle_min + i * angle_increment."""

    angle_min: float
    angle_increment: float
    range_max: float = Field(gt=0)
    ranges: list[float] = Field(max_length=MAX_SCENE_BEAMS, description="Metres; range_max: no return.")


class SceneWall(_Model):
    """A wall segment from (x0, y0) to (x1, y1)."""

    x0: float
    y0: float
    x1: float
    y1: float


class SceneDoor(SceneWall):
    """A doorway across the segment from (x0, y0) to (x1, y1): people may step out of it unseen."""

    active: bool | None = Field(default=None, description="Whether the door is releasing people now; None: not known.")


class SceneGlass(SceneWall):
    """A glass wall from (x0, y0) to (x1, y1): solid, but the LiDAR does not see it."""


class SceneOutcome(_Model):
    """What labelled the entry: the step t_n its label comes from, and how things went there."""

    event: SceneEvent = Field(description="What happened at step t_n.")
    success: bool | None = Field(default=None, description="Whether the episode reached its goal; None: not known.")
    label_step: int | None = Field(default=None, ge=0, description="t_n, the step the label comes from.")
    q: float | None = Field(default=None, description="The label given, Q_bar in [-1, 1].")
    value: float | None = Field(default=None, description="V at t_n.")
    advantage: float | None = Field(default=None, description="A at t_n (or the surprise score that picked it).")
    reward: float | None = Field(default=None, description="The reward of step t_n, if the agent has one.")


class Scene(_Model):
    """The scene snapshot kept in an entry's `meta["scene"]`, version 2 (version 1 is the same
    without `doors`, `glass` and `site_pose`)."""

    version: Literal[1, 2] = SCENE_VERSION
    frame: Literal["robot"] = "robot"
    robot: SceneRobot = Field(default_factory=SceneRobot)
    goal: ScenePoint | None = None
    action: SceneAction | None = None
    people: list[ScenePerson] = Field(default_factory=list, max_length=MAX_SCENE_PEOPLE)
    lidar: SceneLidar | None = None
    walls: list[SceneWall] = Field(default_factory=list, max_length=MAX_SCENE_WALLS)
    doors: list[SceneDoor] = Field(default_factory=list, max_length=MAX_SCENE_WALLS, description="Version 2.")
    glass: list[SceneGlass] = Field(default_factory=list, max_length=MAX_SCENE_WALLS, description="Version 2.")
    site_pose: ScenePose | None = Field(
        default=None, description="Version 2: the robot's pose in the site map's frame (metres, radians)."
    )
    outcome: SceneOutcome | None = None
    map: str | None = Field(default=None, max_length=MAX_LABEL_LENGTH)
    episode: str | None = Field(default=None, max_length=MAX_LABEL_LENGTH)
    step: int | None = Field(default=None, ge=0, description="The step shown, t_n - k.")
    agent: str | None = Field(default=None, max_length=MAX_LABEL_LENGTH)

    @model_validator(mode="after")
    def _fields_of_its_version(self) -> Scene:
        # A version-1 reader draws none of these: a scene that carries them must say version 2.
        if self.version == 1 and (self.doors or self.glass or self.site_pose is not None):
            raise ValueError("doors, glass and site_pose need scene version 2")
        return self


BufferStats.model_rebuild()
