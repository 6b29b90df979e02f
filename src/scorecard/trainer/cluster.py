"""Ray, the engine of everything that fans out: connecting to a cluster (or starting a local
instance) and the placement the actors use. Ray is an optional dependency (`pip install
'scorecard[ray]'`); only the code paths that need it import it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

RAY_EXTRA = "pip install 'scorecard[ray]'"
FORWARDED_ENV = ("SCORECARD_API_KEY", "SCORECARD_MEMORY")  # the driver's, to every actor


def import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError(f"this needs Ray, which is not installed ({RAY_EXTRA})") from exc
    return ray


def connect(address: str | None) -> bool:
    """Join the cluster at `address` (host:port of its head, or "auto"); None starts a local
    Ray instance on this machine (or joins the one RAY_ADDRESS names). Returns True when this
    call started the connection, so the caller knows whether to shut it down."""
    ray = import_ray()
    if ray.is_initialized():
        return False
    # The actors' memory clients read the service's address and key from the job, not from
    # whatever environment their node was started with.
    env = {k: os.environ[k] for k in FORWARDED_ENV if k in os.environ}
    options: dict[str, Any] = {
        "logging_level": "WARNING",
        "log_to_driver": False,
        "runtime_env": {"env_vars": env} if env else None,
    }
    if address is None:
        ray.init(include_dashboard=False, **options)
    else:
        ray.init(address=address, **options)
    return True


def disconnect(started: bool) -> None:
    if started:
        import_ray().shutdown()


@contextmanager
def ray_session(address: str | None) -> Iterator[bool]:
    """Connected to Ray for the block, as the commands' `--ray` says: None runs without Ray
    (yields False), "local" starts an instance on this machine, "auto" or host:port joins a
    cluster (yields True). A connection this block started is shut down after it."""
    if address is None:
        yield False
        return
    started = connect(None if address == "local" else address)
    try:
        yield True
    finally:
        disconnect(started)


def spread() -> dict[str, Any]:
    """Actor options that place actors on as many nodes as possible (one per node first)."""
    return {"scheduling_strategy": "SPREAD"}


def node_id() -> str:
    """The Ray node this code runs on (inside an actor or task)."""
    return import_ray().get_runtime_context().get_node_id()
