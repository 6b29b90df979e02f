"""Server settings: one pydantic-settings object, read once (env vars SCORECARD_*, CLI flags)."""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from .defaults import DEFAULT_PORT, NAME_PATTERN


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="SCORECARD_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(default=DEFAULT_PORT, ge=0, le=65535)
    data_dir: Path | None = Field(default=Path("data"), description="SQLite store; None keeps everything in memory.")
    keys_file: Path | None = Field(default=None, description="YAML file of API keys (see README).")
    api_keys: str | None = Field(
        default=None, description="Comma-separated 'role:name:key' triples, beside or instead of a keys file."
    )
    insecure: bool = Field(default=False, description="Allow a non-loopback bind with no API keys.")
    durability: Literal["full", "normal", "off"] = "full"
    blas_threads: int | None = Field(default=1, ge=1)
    max_body_bytes: int = Field(default=64 * 1024 * 1024, ge=1024)
    inline_query_work: int = Field(
        default=1_000_000,
        description="Queries with batch x buffer size above this run in a worker thread, not the event loop.",
    )
    keep_alive_s: int = Field(default=75, ge=1, description="Idle HTTP keep-alive before the server closes.")
    log_level: Literal["critical", "error", "warning", "info", "debug"] = "info"
    otel: bool = Field(
        default=False,
        description="FastAPI's native OpenTelemetry instrumentation (traces, metrics, logs to the global "
        "providers). Off by default: /metrics serves Prometheus, and with it on FastAPI checks the "
        "providers on every request.",
    )
    access_log: bool = False
    shard: str | None = Field(
        default=None,
        pattern=NAME_PATTERN,
        description="This server's name in a shard map: sent back in an X-Scorecard-Shard header on every "
        "response, so a client behind the shard proxy can see which shard answered.",
    )


def is_loopback(host: str) -> bool:
    if host in ("localhost", "ip6-localhost"):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False
