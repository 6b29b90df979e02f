"""The REST contract against a real uvicorn server on loopback, through raw HTTP."""

from __future__ import annotations

import itertools
import json

import httpx
import msgpack
import numpy as np
import pytest

from scorecard.service import codec
from scorecard.service.schemas import MAX_K, MAX_QUERY_BATCH, MAX_STORE_BATCH

DIM, ACTIONS = 4, 29
_names = itertools.count()


@pytest.fixture
def http(shared_server):
    with httpx.Client(base_url=shared_server.url, timeout=10) as client:
        yield client


@pytest.fixture
def buffer(http: httpx.Client) -> str:
    name = f"api{next(_names)}"
    r = http.post("/v1/buffers", json={"name": name, "dim": DIM, "num_actions": ACTIONS, "capacity": 8})
    assert r.status_code == 201, r.text
    return name


def entry(key=(1.0, 0.0, 0.0, 0.0), action=1, q=0.5, **kw):
    return {"key": list(key), "action": action, "q": q, **kw}


def test_health_ready_openapi_docs(http: httpx.Client) -> None:
    assert http.get("/healthz").json()["status"] == "ok"
    assert http.get("/readyz").json()["status"] == "ready"
    spec = http.get("/openapi.json").json()
    assert "/v1/buffers/{name}/query" in spec["paths"]
    for model in ("QueryRequest", "QueryResponse", "StoreRequest", "EntryIn", "BufferStats"):
        assert model in spec["components"]["schemas"], model
    assert http.get("/docs").status_code == 200


def test_create_idempotent_then_conflict(http: httpx.Client, buffer: str) -> None:
    same = {"name": buffer, "dim": DIM, "num_actions": ACTIONS, "capacity": 8}
    assert http.post("/v1/buffers", json=same).status_code == 200
    r = http.post("/v1/buffers", json={**same, "capacity": 9})
    assert r.status_code == 409 and r.json()["error"]["code"] == "conflict"
    assert any(b["name"] == buffer for b in http.get("/v1/buffers").json()["buffers"])


def test_store_query_stats_json(http: httpx.Client, buffer: str) -> None:
    r = http.post(f"/v1/buffers/{buffer}/entries", json={"entries": [
        entry((1, 0, 0, 0), 1, 1.0, agent_id="r1", source="train"),
        entry((0, 1, 0, 0), 2, -1.0, agent_id="r2", source="online", state=[1.0, 2.0]),
    ]})  # fmt: skip
    assert r.status_code == 200, r.text
    assert r.json() == {"ids": [1, 2], "evicted": [], "replayed": False}
    r = http.post(f"/v1/buffers/{buffer}/query", json={"queries": [[1, 0.2, 0, 0]], "k": 5, "include_keys": True})
    body = r.json()
    assert set(body) == {"results", "pooled"}
    res = body["results"][0]
    assert res["ids"] == [1, 2] and res["actions"] == [1, 2]
    assert sum(res["weights"]) == pytest.approx(1.0, abs=1e-6)
    assert len(res["keys"]) == 2
    hist = body["pooled"]["action_hist"][0]
    assert len(hist) == ACTIONS and hist[1] == pytest.approx(res["weights"][0], abs=1e-6)
    stats = http.get(f"/v1/buffers/{buffer}").json()
    for key in (
        "name",
        "dim",
        "num_actions",
        "capacity",
        "size",
        "inserted_total",
        "evicted_total",
        "relabeled_total",
        "queries_total",
        "oldest_id",
        "newest_id",
        "q_histogram",
        "by_source",
        "by_agent",
    ):
        assert key in stats, key  # fmt: skip
    assert stats["by_source"] == {"train": 1, "online": 1} and stats["by_agent"] == {"r1": 1, "r2": 1}
    assert stats["queries_total"] == 1 and sum(stats["q_histogram"]["counts"]) == 2


def test_empty_buffer_query_is_context_zero(http: httpx.Client, buffer: str) -> None:
    body = http.post(f"/v1/buffers/{buffer}/query", json={"queries": [[1, 0, 0, 0], [0, 1, 0, 0]]}).json()
    assert [r["ids"] for r in body["results"]] == [[], []]
    assert body["pooled"]["key"] == [[0.0] * DIM] * 2 and body["pooled"]["q"] == [0.0, 0.0]
    assert body["pooled"]["action_hist"] == [[0.0] * ACTIONS] * 2


def test_msgpack_encoding_carries_the_same_fields(http: httpx.Client, buffer: str) -> None:
    headers = {"content-type": codec.MSGPACK, "accept": codec.MSGPACK}
    body = codec.packb({"entries": [{"key": np.array([0.0, 0, 1, 0], np.float32), "action": 3, "q": 0.1}]})
    r = http.post(f"/v1/buffers/{buffer}/entries", content=body, headers=headers)
    assert r.headers["content-type"] == codec.MSGPACK and codec.unpackb(r.content)["ids"] == [1]
    body = codec.packb({"queries": np.array([[0.0, 0, 1, 0]], np.float32), "k": 2})
    answer = codec.unpackb(http.post(f"/v1/buffers/{buffer}/query", content=body, headers=headers).content)
    # Pooled features come as float32 array extensions; the k-sized per-row values as lists.
    assert answer["pooled"]["key"].dtype == np.float32 and answer["pooled"]["key"].shape == (1, DIM)
    assert answer["results"][0]["weights"] == [1.0] and answer["results"][0]["ids"] == [1]


def test_relabel_with_audit_and_paging(http: httpx.Client, buffer: str) -> None:
    http.post(f"/v1/buffers/{buffer}/entries", json={"entries": [entry(q=0.1 * i, episode_id=f"e{i % 2}")
                                                                  for i in range(6)]})  # fmt: skip
    r = http.patch(f"/v1/buffers/{buffer}/entries/2", json={"q": -1.0, "reason": "human collision"})
    assert r.status_code == 200
    hist = r.json()["history"]
    assert hist[0]["old_q"] == pytest.approx(0.1) and hist[0]["new_q"] == -1.0
    assert hist[0]["reason"] == "human collision" and hist[0]["who"] == "anonymous"
    assert http.get(f"/v1/buffers/{buffer}/entries/2").json()["q"] == -1.0
    page = http.get(f"/v1/buffers/{buffer}/entries", params={"limit": 2}).json()
    assert [e["id"] for e in page["entries"]] == [1, 2] and page["next_cursor"] == 2
    page = http.get(f"/v1/buffers/{buffer}/entries", params={"after": 2, "limit": 10}).json()
    assert [e["id"] for e in page["entries"]] == [3, 4, 5, 6] and page["next_cursor"] is None
    page = http.get(f"/v1/buffers/{buffer}/entries", params={"episode_id": "e1", "q_min": 0.0}).json()
    assert [e["id"] for e in page["entries"]] == [4, 6]
    assert http.delete(f"/v1/buffers/{buffer}/entries/3").status_code == 204
    assert http.get(f"/v1/buffers/{buffer}/entries/3").status_code == 404
    assert http.get(f"/v1/buffers/{buffer}").json()["relabeled_total"] == 1


def test_rekey_and_snapshot_over_http(http: httpx.Client, buffer: str) -> None:
    http.post(f"/v1/buffers/{buffer}/entries", json={"entries": [entry(), entry((0, 1, 0, 0))]})
    r = http.post(f"/v1/buffers/{buffer}/rekey", json={"ids": [1, 2], "keys": [[0, 0, 0, 1], [0, 0, 1, 0]]})
    assert r.json() == {"updated": 2}
    assert http.get(f"/v1/buffers/{buffer}/entries/1").json()["key"] == [0, 0, 0, 1]
    r = http.post(f"/v1/buffers/{buffer}/rekey", json={"ids": [1, 99], "keys": [[1, 0, 0, 0], [1, 0, 0, 0]]})
    assert r.status_code == 404
    assert http.get(f"/v1/buffers/{buffer}/entries/1").json()["key"] == [0, 0, 0, 1]  # unchanged
    data = http.get(f"/v1/buffers/{buffer}/export").content
    r = http.post("/v1/buffers/import", params={"name": f"{buffer}-copy"}, content=data,
                  headers={"content-type": "application/octet-stream"})  # fmt: skip
    assert r.status_code == 201 and r.json()["size"] == 2
    assert http.post("/v1/buffers/import", params={"name": f"{buffer}-copy"}, content=data).status_code == 409
    assert http.post("/v1/buffers/import", params={"name": "z"}, content=b"\x93garbage").status_code == 422


def test_delete_buffer(http: httpx.Client, buffer: str) -> None:
    assert http.delete(f"/v1/buffers/{buffer}").status_code == 204
    assert http.get(f"/v1/buffers/{buffer}").status_code == 404
    assert http.delete(f"/v1/buffers/{buffer}").status_code == 404


BAD_STORES = [
    ({"entries": [entry(key=(1, 2, 3))]}, 422, "entries[0].key"),
    ({"entries": [entry(), entry(key=(1, 2, 3, float("nan")))]}, 422, "entries[1].key"),
    ({"entries": [entry(q=1.01)]}, 422, "entries[0].q"),
    ({"entries": [entry(q=float("inf"))]}, 422, "entries[0].q"),
    ({"entries": [entry(action=ACTIONS)]}, 422, "entries[0].action"),
    ({"entries": [entry(action=-1)]}, 422, "entries[0].action"),
    ({"entries": [entry(action=1.5)]}, 422, "entries[0].action"),
    ({"entries": []}, 422, "entries"),
    ({"entries": [entry()] * (MAX_STORE_BATCH + 1)}, 422, "entries"),
    ({"entries": [entry(extra=1)]}, 422, "entries[0].extra"),
    ({"entries": [entry(source="no spaces allowed")]}, 422, "entries[0].source"),
    ({"entries": [entry(key="abcd")]}, 422, "entries[0].key"),
    ({}, 422, "entries"),
    # the columnar form: the same rules, errors still naming the entry
    ({"columns": {"key": [[1, 0, 0, 0], [1, 2, 3, float("nan")]], "action": [1, 1], "q": [0, 0]}}, 422, "columns.key"),
    ({"columns": {"key": [[1, 0, 0, 0], [0, 1, 0, 0]], "action": [1, 1], "q": [0, 1.5]}}, 422, "entries[1].q"),
    ({"columns": {"key": [[1, 0, 0, 0], [0, 1, 0, 0]], "action": [1, ACTIONS], "q": [0, 0]}}, 422, "entries[1].action"),
    ({"columns": {"key": [[1, 0, 0, 0], [0, 1, 0, 0]], "action": [1], "q": [0, 0]}}, 422, "entries.action"),
    ({"columns": {"key": [[1, 0, 0]], "action": [1], "q": [0]}}, 422, "entries[0].key"),
    ({"columns": {"key": [[1, 0, 0, 0], [0, 1, 0]], "action": [1, 1], "q": [0, 0]}}, 422, "columns.key"),
    ({"columns": {"key": [[1, 0, 0, 0]], "action": [1], "q": [0], "source": ["a b"]}}, 422, "entries[0].source"),
    ({"columns": {"key": [[1, 0, 0, 0]], "action": [1], "q": [0], "state": [[1], [2]]}}, 422, "entries.state"),
    ({"columns": {"key": [[1, 0, 0, 0]], "action": [1], "q": [0], "agent_id": ["a", "b"]}}, 422, "entries.agent_id"),
    ({"columns": {"key": [[1, 0, 0, 0]], "action": [1], "q": [0], "extra": [1]}}, 422, "columns.extra"),
    ({"columns": {"key": [[1, 0, 0, 0]], "action": [1], "q": [0]}, "entries": [entry()]}, 422, "columns"),
]


@pytest.mark.parametrize(("body", "status", "field"), BAD_STORES)
def test_bad_store_is_rejected_whole(http: httpx.Client, buffer: str, body, status: int, field: str) -> None:
    http.post(f"/v1/buffers/{buffer}/entries", json={"entries": [entry()]})
    content = json.dumps(body).encode()  # allow_nan: NaN/Infinity literals, as a sloppy client sends them
    r = http.post(f"/v1/buffers/{buffer}/entries", content=content, headers={"content-type": "application/json"})
    assert r.status_code == status, r.text
    error = r.json()["error"]
    assert error["field"] == field and error["message"]
    assert http.get(f"/v1/buffers/{buffer}").json()["size"] == 1  # nothing changed


def test_store_columns_json_and_msgpack(http: httpx.Client, buffer: str) -> None:
    body = {"columns": {"key": [[1, 0, 0, 0], [0, 1, 0, 0]], "action": [1, 2], "q": [1.0, -1.0],
                        "source": "online", "agent_id": ["r1", None], "step": [3, None],
                        "state": [[1.0, 2.0], [3.0, 4.0]], "meta": [{"place": "door"}, None]}}  # fmt: skip
    r = http.post(f"/v1/buffers/{buffer}/entries", json=body)
    assert r.status_code == 200, r.text
    first, second = r.json()["ids"]
    got = http.get(f"/v1/buffers/{buffer}/entries/{first}").json()
    assert (got["action"], got["q"], got["source"], got["agent_id"], got["step"]) == (1, 1.0, "online", "r1", 3)
    assert got["state"] == [1.0, 2.0] and got["meta"] == {"place": "door"}
    assert http.get(f"/v1/buffers/{buffer}/entries/{second}").json()["agent_id"] is None
    packed = codec.packb({"columns": {"key": np.eye(DIM, dtype=np.float32)[:3], "action": [0, 1, 2],
                                      "q": [0.1, 0.2, 0.3]}})  # fmt: skip
    r = http.post(f"/v1/buffers/{buffer}/entries", content=packed, headers={"content-type": codec.MSGPACK})
    assert r.status_code == 200, r.text
    assert len(r.json()["ids"]) == 3
    assert http.get(f"/v1/buffers/{buffer}").json()["size"] == 5


BAD_QUERIES = [
    ({"queries": [[1, 2, 3]]}, 422, "queries"),
    ({"queries": [[1, 2, 3, 4]], "k": 0}, 422, "k"),
    ({"queries": [[1, 2, 3, 4]], "k": MAX_K + 1}, 422, "k"),
    ({"queries": [[1, 2, 3, 4]], "tau": 0}, 422, "tau"),
    ({"queries": [[1, 2, 3, 4]], "tau": -1}, 422, "tau"),
    ({"queries": []}, 422, "queries"),
    ({"queries": [[1, 2, 3, 4]] * (MAX_QUERY_BATCH + 1)}, 422, "queries"),
    ({"queries": [[1, 2], [1]]}, 422, "queries"),
    ({"queries": [1, 2, 3, 4]}, 422, "queries"),
    ({"k": 3}, 422, "queries"),
]


@pytest.mark.parametrize(("body", "status", "field"), BAD_QUERIES)
def test_bad_query(http: httpx.Client, buffer: str, body, status: int, field: str) -> None:
    r = http.post(f"/v1/buffers/{buffer}/query", json=body)
    assert r.status_code == status, r.text
    assert r.json()["error"]["field"] == field


def test_nan_in_query_json(http: httpx.Client, buffer: str) -> None:
    r = http.post(f"/v1/buffers/{buffer}/query", content=b'{"queries": [[1, 2, 3, NaN]]}',
                  headers={"content-type": "application/json"})  # fmt: skip
    assert r.status_code in (400, 422) and r.json()["error"]["message"]


@pytest.mark.parametrize(
    ("content", "ctype", "status", "code"),
    [
        (b"{not json", "application/json", 400, "malformed_body"),
        (b"", "application/json", 400, "malformed_body"),
        (b"[1, 2]", "application/json", 400, "malformed_body"),
        (b"\xc1\xc1", codec.MSGPACK, 400, "malformed_body"),
        (msgpack.packb({"queries": msgpack.ExtType(1, b"f\x02\x01")}), codec.MSGPACK, 400, "malformed_body"),
        (msgpack.packb({"queries": msgpack.ExtType(9, b"")}), codec.MSGPACK, 400, "malformed_body"),
        (b"queries=1", "application/x-www-form-urlencoded", 415, "unsupported_media_type"),
    ],
)
def test_malformed_bodies(http: httpx.Client, buffer: str, content: bytes, ctype: str, status: int, code: str) -> None:
    r = http.post(f"/v1/buffers/{buffer}/query", content=content, headers={"content-type": ctype})
    assert r.status_code == status, r.text
    assert r.json()["error"]["code"] == code


def test_unknown_things_are_404(http: httpx.Client, buffer: str) -> None:
    assert http.post("/v1/buffers/nope/query", json={"queries": [[1, 0, 0, 0]]}).status_code == 404
    assert http.get(f"/v1/buffers/{buffer}/entries/12345").status_code == 404
    assert http.patch(f"/v1/buffers/{buffer}/entries/12345", json={"q": 0}).status_code == 404
    assert http.get("/v2/whatever").json()["error"]["code"] == "not_found"
    r = http.post("/v1/buffers", json={"name": "bad name!", "dim": 4, "num_actions": 2})
    assert r.status_code == 422 and r.json()["error"]["field"] == "name"
    r = http.post("/v1/buffers", json={"name": "ok", "dim": 0, "num_actions": 2})
    assert r.status_code == 422 and r.json()["error"]["field"] == "dim"
    r = http.patch(f"/v1/buffers/{buffer}/entries/1", json={"q": 3})
    assert r.status_code in (404, 422)


def test_metrics_exposes_routes_and_buffers(http: httpx.Client, buffer: str) -> None:
    http.post(f"/v1/buffers/{buffer}/entries", json={"entries": [entry()]})
    http.post(f"/v1/buffers/{buffer}/query", json={"queries": [[1, 0, 0, 0]]})
    text = http.get("/metrics").text
    assert 'scorecard_requests_total{method="POST",route="/v1/buffers/{name}/query",status="200"}' in text
    assert 'scorecard_request_seconds_bucket{le="0.0001",route="/v1/buffers/{name}/query"}' in text
    assert f'scorecard_buffer_entries{{buffer="{buffer}"}} 1.0' in text
    assert f'scorecard_buffer_queries_total{{buffer="{buffer}"}} 1.0' in text


def test_a_scene_in_meta_is_checked_against_its_schema(http: httpx.Client, buffer: str) -> None:
    scene = {
        "version": 1,
        "people": [{"x": 1.0, "y": -0.5, "vx": 0.3, "vy": 0.0}],
        "goal": {"x": 4.0, "y": 1.0},
        "lidar": {"angle_min": 0.0, "angle_increment": 0.5, "range_max": 8.0, "ranges": [1.0, 8.0]},
        "outcome": {"event": "human_collision", "label_step": 12},
        "map": "rooms-3",
        "step": 6,
    }
    r = http.post(f"/v1/buffers/{buffer}/entries", json={"entries": [entry(meta={"scene": scene, "note": "kept"})]})
    assert r.status_code == 200, r.text
    got = http.get(f"/v1/buffers/{buffer}/entries/{r.json()['ids'][0]}").json()["meta"]
    assert got == {"scene": scene, "note": "kept"}  # stored as sent: the service draws nothing
    door = {"x0": 2.0, "y0": 1.0, "x1": 2.0, "y1": 2.0}
    v2 = {
        **scene,
        "version": 2,
        "doors": [{**door, "active": True}, door],
        "glass": [{**door, "x0": 3.0}],
        "site_pose": {"x": 12.5, "y": -3.0, "heading": 1.5},
    }
    r = http.post(f"/v1/buffers/{buffer}/entries", json={"entries": [entry(meta={"scene": v2})]})
    assert r.status_code == 200, r.text
    assert http.get(f"/v1/buffers/{buffer}/entries/{r.json()['ids'][0]}").json()["meta"] == {"scene": v2}
    bad = [
        ({**scene, "people": [{"x": "near", "y": 0}]}, "entries[0].meta.scene.people[0].x"),
        ({**scene, "outcome": {"event": "exploded"}}, "entries[0].meta.scene.outcome.event"),
        ({**scene, "version": 3}, "entries[0].meta.scene.version"),
        ({**scene, "colour": "red"}, "entries[0].meta.scene.colour"),
        ({**scene, "doors": [door]}, "entries[0].meta.scene"),  # version 1 has no doors
        ({**v2, "doors": [{**door, "active": "maybe"}]}, "entries[0].meta.scene.doors[0].active"),
        ({**v2, "glass": [{"x0": 1.0}]}, "entries[0].meta.scene.glass[0].y0"),
        ({**v2, "site_pose": {"x": 1.0}}, "entries[0].meta.scene.site_pose.y"),
        ("a door", "entries[0].meta.scene"),
    ]
    for value, field in bad:
        r = http.post(f"/v1/buffers/{buffer}/entries", json={"entries": [entry(meta={"scene": value})]})
        assert r.status_code == 422 and r.json()["error"]["field"] == field, (field, r.text)
    assert http.get(f"/v1/buffers/{buffer}").json()["size"] == 2  # nothing else was stored


def test_whoami_names_the_key_and_its_role(http: httpx.Client) -> None:
    assert http.get("/v1/whoami").json() == {"name": "anonymous", "role": "admin"}  # a server without keys
