"""The OpenAPI document matches the server: schemathesis, every check, every phase, finds nothing.

A real server (the service's own entry point, uvicorn on a loopback port, in memory) and the
schemathesis command line against its /openapi.json, bounded by example count and seeded so a
run repeats. tests/service/schemathesis.toml and schemathesis_hooks.py say what a schema cannot
(and why). The schema's links, which the stateful phase follows, are also walked here by hand:
from a new buffer, through a store, to each entry route.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import httpx
import pytest

from scorecard.client.local import free_loopback_port

HERE = Path(__file__).parent
SEED = 1
MAX_EXAMPLES = 5  # per operation, for the fuzzing phase (the config gives the stateful phase its own)


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory):
    port = free_loopback_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("SCORECARD_")}
    with open(tmp_path_factory.mktemp("service") / "server.log", "wb") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "scorecard.service", "--port", str(port), "--in-memory", "--log-level", "warning"],
            stdout=log, stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.1)
    try:
        yield url
    finally:
        proc.terminate()
        proc.wait(10)


def test_schemathesis_finds_nothing(service: str, tmp_path: Path) -> None:
    calls = tmp_path / "calls.log"
    env = os.environ | {
        "SCHEMATHESIS_HOOKS": str(HERE / "schemathesis_hooks.py"),
        "SCORECARD_CONFORMANCE_URL": service,
        "SCORECARD_CONFORMANCE_LOG": str(calls),
    }
    command = [
        sys.executable, "-m", "schemathesis.cli", "--config-file", str(HERE / "schemathesis.toml"),
        "run", f"{service}/openapi.json", "--checks", "all",
        "--phases", "examples,coverage,fuzzing,stateful", "--max-examples", str(MAX_EXAMPLES),
        "--seed", str(SEED), "--workers", "1", "--request-timeout", "60",
        "--report", "json", "--report-dir", str(tmp_path), "--no-color", "--generation-database", "none",
    ]  # fmt: skip
    run = subprocess.run(command, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=240)
    reports = list(tmp_path.glob("json-*.json"))
    assert reports, run.stdout[-3000:] + run.stderr[-3000:]
    report = json.loads(reports[0].read_text())
    assert report["failures"] == [] and report["errors"] == [], run.stdout[-6000:]
    assert run.returncode == 0, run.stdout[-6000:]
    assert report["operations"]["tested"] == report["operations"]["total"]
    assert all(report["phases"][phase]["status"] == "success" for phase in ("coverage", "fuzzing", "stateful"))

    # The stateful phase followed links from new buffers to stores into them (an unlinked store
    # names a buffer that does not exist, so it is never a 2xx).
    stateful = Counter(tuple(line.split()) for line in calls.read_text().splitlines() if line.startswith("stateful "))
    assert any(route == "/v1/buffers/{name}/entries" and int(status) < 300 for _, _, route, status in stateful)


def _operations(schema: dict) -> dict[str, tuple[str, str, dict]]:
    return {op["operationId"]: (method.upper(), path, op) for path, item in schema["paths"].items()
            for method, op in item.items()}  # fmt: skip


def _resolve(expression: object, request_path: dict[str, object], body: object) -> object:
    """The runtime expressions the schema's links use: $request.path.X and $response.body#/pointer."""
    if not isinstance(expression, str) or not expression.startswith("$"):
        return expression
    if expression.startswith("$request.path."):
        return request_path[expression.removeprefix("$request.path.")]
    value = body
    for part in expression.removeprefix("$response.body#/").split("/"):
        value = value[int(part)] if isinstance(value, list) else value[part]  # type: ignore[index]
    return value


def test_links_lead_from_a_new_buffer_to_its_entries(service: str) -> None:
    """Walk create -> store -> buffer stats -> every entry route, each step only through a link."""
    schema = httpx.get(f"{service}/openapi.json").json()
    operations = _operations(schema)
    with httpx.Client(base_url=service) as http:
        created = http.post("/v1/buffers", json={"name": "linked", "dim": 2, "num_actions": 3})
        assert created.status_code == 201
        step = ("POST", "/v1/buffers", {}, created)
        for source, link_name, body in [
            ("create_buffer", "store_entries", {"entries": [{"key": [1, 0], "action": 1, "q": 0.5}]}),
            ("store_entries", "buffer_stats", None),
            ("buffer_stats", "get_entry", None),
            ("get_entry", "relabel_entry", {"q": -0.5}),
            ("relabel_entry", "delete_entry", None),
        ]:
            _, _, source_op = operations[source]
            code = str(step[3].status_code)
            link = source_op["responses"][code]["links"][link_name]
            method, template, _ = operations[link["operationId"]]
            params = {k: _resolve(v, step[2], step[3].json()) for k, v in link["parameters"].items()}
            response = http.request(method, template.format(**params), json=body)
            assert response.status_code < 300, (link_name, response.text)
            step = (method, template, params, response)
        assert step[3].status_code == 204  # the entry is gone
        assert http.get(f"/v1/buffers/linked/entries/{step[2]['entry_id']}").status_code == 404
