"""Shared fixtures: a real memory server (uvicorn subprocess on a free loopback port)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from servers import ServerProcess


@pytest.fixture
def server_factory(tmp_path: Path) -> Iterator:
    started: list[ServerProcess] = []

    def make(data_dir: Path | None | str = "auto", **kwargs) -> ServerProcess:
        directory = tmp_path / f"data{len(started)}" if data_dir == "auto" else data_dir
        server = ServerProcess(data_dir=directory, log_path=tmp_path / f"server{len(started)}.log", **kwargs)
        started.append(server)
        return server.start()

    yield make
    for server in started:
        server.stop()


@pytest.fixture
def server(server_factory) -> ServerProcess:
    return server_factory()


@pytest.fixture(scope="module")
def shared_server(tmp_path_factory) -> Iterator[ServerProcess]:
    """One server for a whole test module; tests use distinct buffer names."""
    base = tmp_path_factory.mktemp("shared")
    server = ServerProcess(data_dir=base / "data", log_path=base / "server.log").start()
    yield server
    server.stop()
