"""Schemathesis hooks for the conformance test: the rules no JSON schema can state.

A store, query or rekey request is valid only for the buffer it names: its keys have the
buffer's `dim` values, its actions lie below `num_actions`, its states have the buffer's state
size, the columns of one batch have as many rows as its key matrix, and a query's `near` filter
has one position per query row. A schema can say none of that, so a request drawn from the schema
alone is, almost always, rightly refused with 422.

Before each *positive* case (one the schema calls valid) is sent, this hook reads the named
buffer's config from the server and fits the drawn body to it: vectors cut or padded with
zeros, columns (and near positions) to the batch's row count, actions folded into range. What the schema says is
left as drawn. So the server must accept every such request, and schemathesis's
positive_data_acceptance check still judges every one of them. Negative cases are sent as drawn.
"""

from __future__ import annotations

import json
import os
import urllib.error
import urllib.request
from typing import Any

import schemathesis

BASE_URL = os.environ["SCORECARD_CONFORMANCE_URL"]
CALL_LOG = os.environ["SCORECARD_CONFORMANCE_LOG"]  # one line per answer: phase, method, route, status
MAX_META_BYTES = 8192
_ROW_COLUMNS = ("action", "q", "advantage", "source", "agent_id", "episode_id", "step", "meta", "position")


@schemathesis.hook
def before_call(ctx: Any, case: Any, **kwargs: Any) -> None:
    meta = case.meta
    if meta is None or not meta.generation.mode.is_positive or not isinstance(case.body, dict):
        return
    path = case.operation.path
    if path not in ("/v1/buffers/{name}/entries", "/v1/buffers/{name}/query", "/v1/buffers/{name}/rekey"):
        return
    if case.method.upper() != "POST":
        return
    config = _buffer_config(str((case.path_parameters or {}).get("name", "")))
    if config is None:  # no such buffer: the server answers 404, which the check allows
        return
    body = case.body
    if path.endswith("/query"):
        body["queries"] = [_fit(row, config["dim"]) for row in body["queries"]]
        near = body.get("near")
        if isinstance(near, dict) and isinstance(near.get("positions"), list) and near["positions"]:
            rows = len(body["queries"])
            near["positions"] = (near["positions"] + [near["positions"][-1]] * rows)[:rows]
    elif path.endswith("/rekey"):
        ids = _held_ids(body["ids"], str(case.path_parameters["name"]))
        n = min(len(ids), len(body["keys"]))
        body["ids"], body["keys"] = ids[:n], [_fit(row, config["dim"]) for row in body["keys"][:n]]
    elif isinstance(body.get("entries"), list):
        body["entries"] = [_fit_entry(entry, config) for entry in body["entries"]]
        _same_state_size(body["entries"], config)
    elif isinstance(body.get("columns"), dict):
        _fit_columns(body["columns"], config)


@schemathesis.hook
def after_call(ctx: Any, case: Any, response: Any) -> None:
    phase = case.meta.phase.name if case.meta is not None else "-"
    with open(CALL_LOG, "a") as log:
        log.write(f"{phase} {case.method.upper()} {case.operation.path} {response.status_code}\n")


@schemathesis.hook
def filter_failure(ctx: Any, failure: Any, case: Any, response: Any) -> bool:
    """Keep every failure but one misreading: rekey answers 404 naming `ids` when an id is not in
    the buffer, which the checker takes for "the buffer just created is gone" (ST302)."""
    if failure.code != "ST302" or response.status_code != 404:
        return True
    try:
        return response.json()["error"]["field"] != "ids"
    except (ValueError, KeyError, TypeError):
        return True


def _buffer_config(name: str) -> dict[str, Any] | None:
    try:
        with urllib.request.urlopen(f"{BASE_URL}/v1/buffers/{name}", timeout=5) as response:
            return json.loads(response.read())
    except urllib.error.HTTPError:
        return None


def _held_ids(drawn: list[int], name: str) -> list[int]:
    """The drawn ids folded onto ids the buffer holds (it has none: left as drawn, a 404)."""
    try:
        with urllib.request.urlopen(f"{BASE_URL}/v1/buffers/{name}/entries?limit=50", timeout=5) as response:
            held = [entry["id"] for entry in json.loads(response.read())["entries"]]
    except urllib.error.HTTPError:
        held = []
    if not held:
        return drawn
    return list(dict.fromkeys(held[int(i) % len(held)] for i in drawn))


def _fit(row: list[float], size: int) -> list[float]:
    return (list(row) + [0.0] * size)[:size]


def _fit_entry(entry: dict[str, Any], config: dict[str, Any]) -> dict[str, Any]:
    entry["key"] = _fit(entry["key"], config["dim"])
    entry["action"] = entry["action"] % config["num_actions"]
    if entry.get("state") is not None and config["state_dim"] is not None:
        entry["state"] = _fit(entry["state"], config["state_dim"])
    if _too_big(entry.get("meta")):
        entry["meta"] = None
    return entry


def _same_state_size(entries: list[dict[str, Any]], config: dict[str, Any]) -> None:
    """A buffer without a fixed state size takes the size of the first states it stores."""
    if config["state_dim"] is None:
        for entry in entries:
            entry["state"] = None


def _fit_columns(columns: dict[str, Any], config: dict[str, Any]) -> None:
    columns["key"] = [_fit(row, config["dim"]) for row in columns["key"]]
    rows = len(columns["key"])
    for name in _ROW_COLUMNS:
        value = columns.get(name)
        if isinstance(value, list):
            columns[name] = (value + [value[-1] if value else None] * rows)[:rows]
    columns["action"] = [a % config["num_actions"] for a in columns["action"]]
    if columns.get("meta") is not None:
        columns["meta"] = [None if _too_big(m) else m for m in columns["meta"]]
    if columns.get("state") is not None:
        if config["state_dim"] is None:
            columns["state"] = None
        else:
            columns["state"] = [_fit(row, config["state_dim"]) for row in columns["state"]][:rows]
            columns["state"] += [[0.0] * config["state_dim"]] * (rows - len(columns["state"]))


def _too_big(meta: Any) -> bool:
    return meta is not None and len(json.dumps(meta, separators=(",", ":")).encode()) > MAX_META_BYTES
