"""REST routes under /v1. Each route decodes, calls the engine, encodes; nothing more."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from ..codec import JSON, MSGPACK
from ..engine import EntryBatch, QueryOutcome, snapshot
from ..schemas import (
    BUFFER_HEADER,
    INT64_MAX,
    MAX_PAGE_LIMIT,
    NAME_PATTERN,
    BufferConfig,
    BufferList,
    BufferStats,
    Entry,
    EntryPage,
    ErrorResponse,
    QueryRequest,
    QueryResponse,
    RekeyRequest,
    RekeyResponse,
    RelabelRequest,
    StoreRequest,
    StoreResponse,
    WhoAmI,
)
from .deps import Context, context
from .encoding import read_body, read_model, respond
from .shard import check_routed_buffer


def _body_doc(model: type) -> dict[str, Any]:
    """OpenAPI request body for routes that read the body themselves (JSON or msgpack)."""
    ref = {"$ref": f"#/components/schemas/{model.__name__}"}
    return {"requestBody": {"required": True, "content": {JSON: {"schema": ref}, MSGPACK: {"schema": ref}}}}


ERRORS: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorResponse} for code in (400, 401, 403, 404, 409, 413, 415, 422, 503)
}


def _links(*operations: str, **parameters: str) -> dict[str, Any]:
    """OpenAPI links: which operations take a value of this answer (a client or a conformance
    checker follows them from a new buffer to its entries)."""
    return {op: {"operationId": op, "parameters": parameters} for op in operations}


# Links: from a new buffer to its routes, and from a buffer's newest entry (or a page of them)
# to the entry routes. Not from a store's ids: a batch larger than the capacity evicts its first.
BUFFER_LINKS = _links("store_entries", "query", "rekey", "delete_buffer", name="$response.body#/name")
STORED_LINKS = _links("buffer_stats", "list_entries", "export_buffer", "store_entries", name="$request.path.name")
NEWEST_ENTRY_LINKS = _links("get_entry", "relabel_entry", "delete_entry", name="$request.path.name",
                            entry_id="$response.body#/newest_id")  # fmt: skip
PAGE_LINKS = _links("get_entry", "relabel_entry", "delete_entry", name="$request.path.name",
                    entry_id="$response.body#/entries/0/id")  # fmt: skip
SAME_ENTRY_LINKS = _links("get_entry", "relabel_entry", "delete_entry", name="$request.path.name",
                          entry_id="$request.path.entry_id")  # fmt: skip

# operationId = the route function's name: stable, readable, and what the links above name.
router = APIRouter(prefix="/v1", responses=ERRORS, generate_unique_id_function=lambda route: route.name)
BufferName = Annotated[str, Path(pattern=NAME_PATTERN)]
EntryId = Annotated[int, Path(ge=-INT64_MAX - 1, le=INT64_MAX)]  # any int64; ids start at 1
Agent = Annotated[Context, Depends(context("agent"))]
Curator = Annotated[Context, Depends(context("curator"))]
Admin = Annotated[Context, Depends(context("admin"))]

# Hot routes first: the router tries routes in order.


# -- query ----------------------------------------------------------------------------------------


@router.post("/buffers/{name}/query", response_model=QueryResponse, openapi_extra=_body_doc(QueryRequest),
             tags=["query"],
             summary="Batched top-K cosine retrieval with softmax weights and pooled features")  # fmt: skip
async def query(request: Request, name: BufferName, ctx: Agent) -> Response:
    buffer = ctx.engine.buffer(name)
    body = await read_model(request, QueryRequest, ctx.settings.max_body_bytes)
    near = body.near
    args = (
        body.queries,
        body.k,
        body.tau,
        body.include_keys,
        body.include_states,
        None if near is None else near.positions,
        None if near is None else near.radius,
    )
    # Small searches run inline (a thread hop costs more than they do); big ones must not stall the loop.
    if body.queries.shape[0] * buffer.index.size <= ctx.settings.inline_query_work:
        outcome = buffer.query(*args)
    else:
        outcome = await run_in_threadpool(buffer.query, *args)
    return respond(request, query_payload(outcome))


def query_payload(outcome: QueryOutcome) -> dict[str, Any]:
    r = outcome.result
    # Per-row top-K values go as plain lists: for k-sized rows, msgpack packs and unpacks lists
    # of floats ~3x faster than one array extension each (batch 64: 137 vs 469 us to encode),
    # for ~7% more bytes. float32 values survive the float64 round trip exactly.
    ids, sims, weights = r.ids.tolist(), r.similarities.tolist(), r.weights.tolist()
    actions, q = r.actions.tolist(), r.q.tolist()
    if r.found is not None and int(r.found.min()) < r.ids.shape[1]:
        return _short_rows_payload(outcome, ids, sims, weights, actions, q)
    results = []
    for i in range(len(ids)):
        item: dict[str, Any] = {
            "ids": ids[i],
            "similarities": sims[i],
            "weights": weights[i],
            "actions": actions[i],
            "q": q[i],
        }
        if outcome.keys is not None:
            item["keys"] = outcome.keys[i]
        if outcome.states is not None:
            item["states"] = outcome.states[i]
        results.append(item)
    return {
        "results": results,
        "pooled": {"key": r.pooled_key, "action_hist": r.pooled_action_hist, "q": r.pooled_q},
    }


def _short_rows_payload(
    outcome: QueryOutcome,
    ids: list[list[int]],
    sims: list[list[float]],
    weights: list[list[float]],
    actions: list[list[int]],
    q: list[list[float]],
) -> dict[str, Any]:
    """A `near` answer whose rows found fewer entries than others: each row's lists hold only what
    it found (the padding stays in the engine)."""
    r = outcome.result
    assert r.found is not None  # a near answer counts each row's entries
    results = []
    for i, n in enumerate(r.found.tolist()):
        item: dict[str, Any] = {
            "ids": ids[i][:n],
            "similarities": sims[i][:n],
            "weights": weights[i][:n],
            "actions": actions[i][:n],
            "q": q[i][:n],
        }
        if outcome.keys is not None:
            item["keys"] = outcome.keys[i, :n]
        if outcome.states is not None:
            item["states"] = outcome.states[i, :n]
        results.append(item)
    return {
        "results": results,
        "pooled": {"key": r.pooled_key, "action_hist": r.pooled_action_hist, "q": r.pooled_q},
    }


# -- store ----------------------------------------------------------------------------------------


@router.post("/buffers/{name}/entries", response_model=StoreResponse, openapi_extra=_body_doc(StoreRequest),
             responses={200: {"links": STORED_LINKS}}, tags=["entries"],
             summary="Store a batch atomically; returns new ids and FIFO-evicted ids")  # fmt: skip
async def store_entries(request: Request, name: BufferName, ctx: Agent) -> Response:  # fmt: skip
    buffer = ctx.engine.buffer(name)
    body = await read_model(request, StoreRequest, ctx.settings.max_body_bytes)
    batch = EntryBatch.from_request(body.entries, body.columns, buffer.row.dim)
    outcome = await run_in_threadpool(buffer.store_batch, batch, body.idempotency_key)
    return respond(request, {"ids": outcome.ids, "evicted": outcome.evicted, "replayed": outcome.replayed})


# -- buffers --------------------------------------------------------------------------------------


@router.get("/whoami", response_model=WhoAmI, tags=["auth"], summary="The caller's key name and role")
async def whoami(request: Request, ctx: Agent) -> Response:
    return respond(request, {"name": ctx.principal.name, "role": ctx.principal.role})


@router.post("/buffers", response_model=BufferStats, openapi_extra=_body_doc(BufferConfig), tags=["buffers"],
             status_code=201, responses={
                 201: {"description": "Created", "links": BUFFER_LINKS},
                 200: {"model": BufferStats, "description": "Exists with this very config", "links": BUFFER_LINKS}},
             summary="Create a buffer (idempotent for an identical config; 409 otherwise)")  # fmt: skip
async def create_buffer(request: Request, ctx: Admin) -> Response:
    config = await read_model(request, BufferConfig, ctx.settings.max_body_bytes)
    check_routed_buffer(request, config.name, "name")
    buffer, created = await run_in_threadpool(ctx.engine.create_buffer, config)
    return respond(request, buffer.stats(), status=201 if created else 200)


@router.get("/buffers", response_model=BufferList, tags=["buffers"])
async def list_buffers(request: Request, ctx: Agent) -> Response:
    return respond(request, {"buffers": [b.stats() for b in ctx.engine.buffers()]})


@router.get(
    "/buffers/{name}",
    response_model=BufferStats,
    responses={200: {"links": NEWEST_ENTRY_LINKS}},
    tags=["buffers"],
    summary="Buffer config and statistics",
)
async def buffer_stats(request: Request, name: BufferName, ctx: Agent) -> Response:
    return respond(request, ctx.engine.buffer(name).stats())


@router.delete("/buffers/{name}", status_code=204, tags=["buffers"])
async def delete_buffer(name: BufferName, ctx: Admin) -> Response:
    await run_in_threadpool(ctx.engine.delete_buffer, name)
    return Response(status_code=204)


# -- entries --------------------------------------------------------------------------------------


@router.get(
    "/buffers/{name}/entries",
    response_model=EntryPage,
    responses={200: {"links": PAGE_LINKS}},
    tags=["entries"],
    summary="Page through entries",
)
async def list_entries(
    request: Request,
    name: BufferName,
    ctx: Curator,
    after: Annotated[
        int | None, Query(ge=-INT64_MAX - 1, le=INT64_MAX, description="Cursor: entries with a larger id")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE_LIMIT)] = 100,
    source: str | None = None,
    agent_id: str | None = None,
    episode_id: str | None = None,
    q_min: Annotated[float | None, Query(ge=-1.0, le=1.0)] = None,
    q_max: Annotated[float | None, Query(ge=-1.0, le=1.0)] = None,
) -> Response:
    entries, cursor = await run_in_threadpool(
        ctx.engine.buffer(name).list_entries, after, limit, source, agent_id, episode_id, q_min, q_max
    )
    return respond(request, {"entries": entries, "next_cursor": cursor})


@router.get(
    "/buffers/{name}/entries/{entry_id}",
    response_model=Entry,
    responses={200: {"links": SAME_ENTRY_LINKS}},
    tags=["entries"],
)
async def get_entry(request: Request, name: BufferName, entry_id: EntryId, ctx: Curator) -> Response:
    return respond(request, ctx.engine.buffer(name).entry(entry_id))


@router.delete("/buffers/{name}/entries/{entry_id}", status_code=204, tags=["entries"])
async def delete_entry(name: BufferName, entry_id: EntryId, ctx: Curator) -> Response:
    await run_in_threadpool(ctx.engine.buffer(name).delete_entry, entry_id)
    return Response(status_code=204)


@router.patch("/buffers/{name}/entries/{entry_id}", response_model=Entry, openapi_extra=_body_doc(RelabelRequest),
              responses={200: {"links": SAME_ENTRY_LINKS}}, tags=["entries"],
              summary="Relabel an entry (curator override); kept in its audit history")  # fmt: skip
async def relabel_entry(request: Request, name: BufferName, entry_id: EntryId, ctx: Curator) -> Response:  # fmt: skip
    body = await read_model(request, RelabelRequest, ctx.settings.max_body_bytes)
    entry = await run_in_threadpool(ctx.engine.buffer(name).relabel, entry_id, body.q, body.reason, ctx.principal.name)
    return respond(request, entry)


@router.post("/buffers/{name}/rekey", response_model=RekeyResponse, openapi_extra=_body_doc(RekeyRequest),
             tags=["entries"], summary="Replace the keys of given entries in one atomic batch")  # fmt: skip
async def rekey(request: Request, name: BufferName, ctx: Agent) -> Response:
    buffer = ctx.engine.buffer(name)  # an unknown buffer is a 404 whatever the body, as for store and query
    body = await read_model(request, RekeyRequest, ctx.settings.max_body_bytes)
    updated = await run_in_threadpool(buffer.rekey, body.ids, body.keys)
    return respond(request, {"updated": updated})


# -- snapshots ------------------------------------------------------------------------------------


@router.get("/buffers/{name}/export", tags=["snapshots"], summary="Export a buffer to one snapshot file",
            response_class=Response, responses={200: {"content": {"application/octet-stream": {}}}})  # fmt: skip
async def export_buffer(name: BufferName, ctx: Admin) -> Response:
    data = await run_in_threadpool(ctx.engine.export_buffer, name)
    return Response(data, media_type="application/octet-stream",
                    headers={"Content-Disposition": f'attachment; filename="{name}.scorecard"'})  # fmt: skip


@router.post("/buffers/import", response_model=BufferStats, status_code=201, tags=["snapshots"],
             summary="Import a snapshot file",
             openapi_extra={"requestBody": {"required": True,
                                            "content": {"application/octet-stream": {}}}})  # fmt: skip
async def import_buffer(
    request: Request,
    ctx: Admin,
    name: Annotated[str | None, Query(pattern=NAME_PATTERN, description="Import under this name")] = None,
    replace: Annotated[bool, Query(description="Overwrite an existing buffer of that name")] = False,
) -> Response:
    data = await read_body(request, ctx.settings.max_body_bytes)
    if BUFFER_HEADER.lower() in request.headers:  # the name it would take: the query's, else the file's
        check_routed_buffer(request, name or snapshot.peek_name(data), "name" if name else "file")
    buffer = await run_in_threadpool(ctx.engine.import_buffer, data, name, replace)
    return respond(request, buffer.stats(), status=201)
