"""No input may produce a 500: random bodies and parameters against a real server."""

from __future__ import annotations

import json
from urllib.parse import quote

import httpx
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats(allow_nan=True) | st.text(max_size=20),
    lambda children: st.lists(children, max_size=6) | st.dictionaries(st.text(max_size=10), children, max_size=6),
    max_leaves=30,
)
# Bodies shaped like the real ones, with values drawn from anywhere.
vectors = st.lists(st.floats(allow_nan=True, allow_infinity=True) | st.integers() | st.text(max_size=3), max_size=6)
entries = st.fixed_dictionaries({"key": vectors | json_values, "action": json_values, "q": json_values},
                                optional={"state": vectors, "meta": json_values, "source": json_values,
                                          "step": json_values, "advantage": json_values})  # fmt: skip
bodies = st.one_of(
    json_values,
    st.fixed_dictionaries({"entries": st.lists(entries, max_size=4)}, optional={"idempotency_key": json_values}),
    st.fixed_dictionaries(
        {"queries": st.lists(vectors, max_size=3) | json_values},
        optional={"k": json_values, "tau": json_values, "include_keys": json_values},
    ),
    st.fixed_dictionaries({"ids": json_values, "keys": st.lists(vectors, max_size=3)}),
    st.fixed_dictionaries({"q": json_values}, optional={"reason": json_values}),
    st.fixed_dictionaries(
        {"name": json_values, "dim": json_values, "num_actions": json_values}, optional={"capacity": json_values}
    ),
)
routes = st.sampled_from([
    ("POST", "/v1/buffers"), ("POST", "/v1/buffers/fz/entries"), ("POST", "/v1/buffers/fz/query"),
    ("POST", "/v1/buffers/fz/rekey"), ("PATCH", "/v1/buffers/fz/entries/1"), ("POST", "/v1/buffers/import"),
])  # fmt: skip


@pytest.fixture(scope="module")
def fuzz_client(shared_server):
    with httpx.Client(base_url=shared_server.url, timeout=10) as client:
        client.post("/v1/buffers", json={"name": "fz", "dim": 4, "num_actions": 3, "capacity": 50})
        client.post("/v1/buffers/fz/entries", json={"entries": [{"key": [1, 0, 0, 0], "action": 0, "q": 0.0}]})
        yield client


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(route=routes, body=bodies)
def test_random_bodies_never_500(fuzz_client: httpx.Client, route, body) -> None:
    method, path = route
    content = json.dumps(body).encode()
    r = fuzz_client.request(method, path, content=content, headers={"content-type": "application/json"})
    assert r.status_code < 500, (r.status_code, r.text, body)
    if r.status_code >= 400:
        assert r.json()["error"]["message"]


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(params=st.dictionaries(st.sampled_from(["after", "limit", "source", "q_min", "q_max", "agent_id"]),
                              st.text(max_size=8) | st.integers().map(str), max_size=4),
       entry=st.text(max_size=8))  # fmt: skip
def test_random_query_params_never_500(fuzz_client: httpx.Client, params, entry: str) -> None:
    r = fuzz_client.get("/v1/buffers/fz/entries", params=params)
    assert r.status_code < 500, (r.status_code, r.text)
    r = fuzz_client.get(f"/v1/buffers/fz/entries/{quote(entry, safe='') or 'x'}")
    assert r.status_code < 500, (r.status_code, r.text)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=200))
def test_random_binary_bodies_never_500(fuzz_client: httpx.Client, data: bytes) -> None:
    for ctype in ("application/x-msgpack", "application/json"):
        r = fuzz_client.post("/v1/buffers/fz/query", content=data, headers={"content-type": ctype})
        assert r.status_code < 500, (r.status_code, r.text)


def test_body_over_the_limit_is_413(server_factory) -> None:
    server = server_factory(data_dir=None, env={"SCORECARD_MAX_BODY_BYTES": "4096"})
    httpx.post(f"{server.url}/v1/buffers", json={"name": "x", "dim": 4, "num_actions": 2})
    big = {"entries": [{"key": [0.5] * 4, "action": 0, "q": 0.0}] * 200}
    r = httpx.post(f"{server.url}/v1/buffers/x/entries", json=big)
    assert r.status_code == 413 and "limit" in r.json()["error"]["message"]
