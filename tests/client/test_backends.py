"""The SDK's seam: each client calls one typed backend, HTTP or embedded, through explicit methods."""

from __future__ import annotations

import asyncio
import inspect

import httpx
import numpy as np
import pytest

from scorecard.client import AsyncMemoryClient, MemoryClient
from scorecard.client._backend import AsyncBackend, Backend
from scorecard.client._embedded import AsyncEmbeddedBackend, EmbeddedBackend
from scorecard.client._http_backend import AsyncHTTPBackend, HTTPBackend
from scorecard.client.local import local_service


def _methods(cls: type) -> dict[str, inspect.Signature]:
    return {name: inspect.signature(fn) for name, fn in vars(cls).items()
            if inspect.isfunction(fn) and not name.startswith("_")}  # fmt: skip


@pytest.mark.parametrize(("protocol", "implementation", "is_async"), [
    (Backend, HTTPBackend, False), (Backend, EmbeddedBackend, False),
    (AsyncBackend, AsyncHTTPBackend, True), (AsyncBackend, AsyncEmbeddedBackend, True),
])  # fmt: skip
def test_each_backend_implements_every_operation_of_its_protocol(protocol: type, implementation: type,
                                                                  is_async: bool) -> None:  # fmt: skip
    wanted, given = _methods(protocol), _methods(implementation)
    assert wanted.keys() <= given.keys(), wanted.keys() - given.keys()
    for name, signature in wanted.items():
        assert list(given[name].parameters) == list(signature.parameters), name
        assert inspect.iscoroutinefunction(getattr(implementation, name)) == is_async, name


def test_clients_pick_their_backend_by_address() -> None:
    with MemoryClient("memory://") as embedded, MemoryClient("http://127.0.0.1:1") as remote:
        assert isinstance(embedded._backend, EmbeddedBackend) and isinstance(remote._backend, HTTPBackend)
        assert embedded.is_embedded and not remote.is_embedded

    async def scenario() -> None:
        async with AsyncMemoryClient("memory://") as embedded, AsyncMemoryClient("http://127.0.0.1:1") as remote:
            assert isinstance(embedded._backend, AsyncEmbeddedBackend)
            assert isinstance(remote._backend, AsyncHTTPBackend)

    asyncio.run(scenario())


def test_a_closed_client_says_so() -> None:
    mem = MemoryClient("memory://")
    mem.close()
    mem.close()  # twice is fine
    assert not mem.is_embedded
    with pytest.raises(RuntimeError, match="closed"):
        mem.list_buffers()


def test_local_service_starts_a_server_and_stops_it() -> None:
    with local_service() as url:
        with MemoryClient(url) as mem:
            mem.create_buffer("loc", dim=2, num_actions=2)
            mem.store("loc", np.eye(2), [0, 1], [0.5, -0.5])
            assert mem.query("loc", [1, 0], k=1).ids.tolist() == [[1]]
        assert "/readyz" in httpx.get(f"{url}/openapi.json").json()["paths"]
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"{url}/healthz", timeout=2)
