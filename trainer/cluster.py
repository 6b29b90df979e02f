"""Ray, the engine of everything that fans out: connecting to a cluster (or starting a local
instance) and the placement the actors use. Ray is an optional dependency (`pip install
'scorecard[ray]'`); only the code paths that need it import it.
"""

from __future__ import annotations

from typing import Any

RAY_EXTRA = "pip install 'scorecard[ray]'"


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
    if address is None:
        ray.init(include_dashboard=False, logging_level="WARNING", log_to_driver=False)
    else:
        ray.init(address=address, logging_level="WARNING", log_to_driver=False)
    return True


def disconnect(started: bool) -> None:
    if started:
        import_ray().shutdown()


def spread() -> dict[str, Any]:
    """Actor options that place actors on as many nodes as possible (one per node first)."""
    return {"scheduling_strategy": "SPREAD"}


def node_id() -> str:
    """The Ray node this code runs on (inside an actor or task)."""
    return import_ray().get_runtime_context().get_node_id()
