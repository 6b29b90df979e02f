"""API keys and roles on a real server: 401 without a known key, 403 for a too-low role."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from scorecard.client import AuthenticationError, MemoryClient, PermissionDeniedError
from scorecard.service.auth import Keyring, KeyringError

KEYS = {"agent": "agent-secret", "curator": "curator-secret", "admin": "admin-secret"}


@pytest.fixture
def keyed_server(server_factory, tmp_path: Path):
    keys_file = tmp_path / "keys.yaml"
    admin_digest = hashlib.sha256(KEYS["admin"].encode()).hexdigest()
    keys_file.write_text(
        "keys:\n"
        f"  - {{name: robot-1, role: agent, key: {KEYS['agent']}}}\n"
        f"  - {{name: alice, role: curator, key: {KEYS['curator']}}}\n"
        f"  - {{name: ops, role: admin, key: 'sha256:{admin_digest}'}}\n"
    )
    return server_factory(keys_file=keys_file)


def call(url: str, key: str | None, method: str, path: str, **kw) -> int:
    headers = {"authorization": f"Bearer {key}"} if key else {}
    return httpx.request(method, url + path, headers=headers, timeout=5, **kw).status_code


def test_roles(keyed_server) -> None:
    url = keyed_server.url
    assert call(url, None, "GET", "/healthz") == 200  # liveness needs no key
    assert call(url, None, "GET", "/v1/buffers") == 401
    assert call(url, "wrong", "GET", "/v1/buffers") == 401
    create = {"json": {"name": "m", "dim": 2, "num_actions": 3}}
    assert call(url, KEYS["agent"], "POST", "/v1/buffers", **create) == 403
    assert call(url, KEYS["curator"], "POST", "/v1/buffers", **create) == 403
    assert call(url, KEYS["admin"], "POST", "/v1/buffers", **create) == 201  # via its sha256 digest
    store = {"json": {"entries": [{"key": [1, 0], "action": 0, "q": 0.5}]}}
    assert call(url, KEYS["agent"], "POST", "/v1/buffers/m/entries", **store) == 200
    assert call(url, KEYS["agent"], "POST", "/v1/buffers/m/query", json={"queries": [[1, 0]]}) == 200
    assert call(url, KEYS["agent"], "GET", "/v1/buffers/m") == 200
    assert call(url, KEYS["agent"], "GET", "/v1/buffers/m/entries") == 403
    assert call(url, KEYS["agent"], "PATCH", "/v1/buffers/m/entries/1", json={"q": -1}) == 403
    assert call(url, KEYS["curator"], "GET", "/v1/buffers/m/entries") == 200
    assert call(url, KEYS["curator"], "PATCH", "/v1/buffers/m/entries/1", json={"q": -1}) == 200
    assert call(url, KEYS["curator"], "GET", "/v1/buffers/m/export") == 403
    assert call(url, KEYS["admin"], "GET", "/v1/buffers/m/export") == 200
    assert call(url, KEYS["curator"], "DELETE", "/v1/buffers/m") == 403
    r = httpx.get(url + "/v1/buffers", headers={"x-api-key": KEYS["agent"]})
    assert r.status_code == 200
    entry = httpx.get(url + "/v1/buffers/m/entries/1", headers={"x-api-key": KEYS["curator"]}).json()
    assert entry["history"][0]["who"] == "alice"


def test_sdk_maps_auth_errors(keyed_server) -> None:
    with MemoryClient(keyed_server.url) as anonymous, pytest.raises(AuthenticationError):
        anonymous.list_buffers()
    with MemoryClient(keyed_server.url, api_key=KEYS["agent"]) as agent:
        with pytest.raises(PermissionDeniedError) as err:
            agent.create_buffer("x", dim=2, num_actions=2)
        assert err.value.status_code == 403 and "admin" in err.value.message


def test_api_key_from_environment(keyed_server, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SCORECARD_API_KEY", KEYS["agent"])
    with MemoryClient(keyed_server.url) as agent:
        assert agent.list_buffers() == []


def test_keyring_parsing() -> None:
    ring = Keyring.load(None, "agent:r1:s1, curator:c:s2")
    assert len(ring) == 2 and ring.authenticate("s2").role == "curator" and ring.authenticate("x") is None
    with pytest.raises(KeyringError, match="role"):
        Keyring.load(None, "boss:r1:s1")
    with pytest.raises(KeyringError, match="role:name:key"):
        Keyring.load(None, "agent-only")


def test_no_keys_refuses_public_bind(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SCORECARD_")}
    out = subprocess.run(
        [sys.executable, "-m", "scorecard.cli.main", "serve", "--host", "0.0.0.0", "--port", "1", "--in-memory"],
        capture_output=True, text=True, timeout=60, env=env,
    )  # fmt: skip
    assert out.returncode == 2
    assert "refusing to listen" in out.stderr and "--insecure" in out.stderr


def test_memory_cli_against_a_server(server, tmp_path: Path) -> None:
    with MemoryClient(server.url) as mem:
        mem.create_buffer("cli", dim=2, num_actions=2)
        mem.store("cli", [[1, 0], [0, 1]], [0, 1], [0.1, 0.2])
    env = {k: v for k, v in os.environ.items() if not k.startswith("SCORECARD_")}

    def scorecard(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "scorecard.cli.main", "memory", *args, "--memory", server.url],
                              capture_output=True, text=True, timeout=60, env=env)  # fmt: skip

    assert "cli" in scorecard("stats").stdout
    out = scorecard("relabel", "cli", "2", "--q", "-1", "--reason", "bad")
    assert out.returncode == 0 and "-1.000" in out.stdout
    snap = tmp_path / "cli.scorecard"
    assert scorecard("export", "cli", str(snap)).returncode == 0 and snap.stat().st_size > 0
    out = scorecard("import", str(snap), "--name", "cli-copy")
    assert out.returncode == 0 and "2 entries" in out.stdout
    bad = scorecard("relabel", "cli", "99", "--q", "0")
    assert bad.returncode == 1 and "no entry 99" in bad.stdout


def test_malformed_keys_file_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "keys.yaml"
    bad.write_text("keys:\n  - {name: x, role: wizard, key: s}\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("SCORECARD_")}
    out = subprocess.run([sys.executable, "-m", "scorecard.cli.main", "serve", "--in-memory", "--keys-file", str(bad)],
                         capture_output=True, text=True, timeout=60, env=env)  # fmt: skip
    assert out.returncode == 2 and "unknown role 'wizard'" in out.stderr
