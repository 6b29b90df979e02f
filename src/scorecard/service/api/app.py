"""The FastAPI application: routes, health probes, metrics, errors, lifespan of the engine."""

from __future__ import annotations

import inspect
import logging
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from fastapi import FastAPI, Request, Response
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST, disable_created_metrics, generate_latest
from pydantic import BaseModel

from ..auth import Keyring
from ..config import Settings
from ..engine import MemoryEngine
from ..schemas import (
    BufferConfig,
    EntryPage,
    ErrorResponse,
    Health,
    QueryRequest,
    Ready,
    RekeyRequest,
    RelabelRequest,
    StoreRequest,
)
from .console import router as console_router
from .errors import install_error_handlers
from .fastlane import QueryFastLane
from .metrics import Metrics, MetricsMiddleware
from .routes import router
from .shard import ShardHeader

log = logging.getLogger("scorecard.service")
disable_created_metrics()  # the *_created series only add noise to every scrape

try:
    __version__ = version("scorecard")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0"


def create_app(
    settings: Settings | None = None, engine: MemoryEngine | None = None, keyring: Keyring | None = None
) -> FastAPI:
    """Build the app; the engine is opened at startup (or taken as given, e.g. in tests), and the
    keyring is read from the settings unless the caller has already loaded it."""
    settings = settings or Settings()
    keyring = keyring if keyring is not None else Keyring.load(settings.keys_file, settings.api_keys)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        owned = app.state.engine is None
        if owned:
            app.state.engine = MemoryEngine(settings.data_dir, settings.durability, settings.blas_threads)
        loader = None
        if not app.state.engine.ready:
            # Rebuild the indexes in the background: /healthz answers at once, /readyz says 503
            # until every buffer is back in memory (a large store takes a while).
            def load() -> None:
                try:
                    app.state.engine.load()
                except Exception as exc:  # noqa: BLE001 - surfaced by /readyz and the log
                    app.state.load_error = exc
                    log.exception("cannot load the store")

            loader = threading.Thread(target=load, name="scorecard-load", daemon=True)
            loader.start()
        try:
            yield
        finally:
            if loader is not None:
                loader.join()
            if owned:
                app.state.engine.close()
                app.state.engine = None

    app = FastAPI(
        **_telemetry_option(settings.otel),
        title="Scorecard memory service",
        version=__version__,
        description="FIFO scorecard buffers shared by a fleet of agents: store, batched top-K cosine "
        "retrieval with softmax weights and pooled features, curator relabelling, snapshots.",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.keyring = keyring
    app.state.engine = engine
    app.state.load_error = None
    metrics = Metrics(lambda: app.state.engine)
    app.state.metrics = metrics
    install_error_handlers(app)
    app.include_router(router)
    app.include_router(console_router)

    @app.get("/healthz", response_model=Health, tags=["health"], summary="Liveness (no auth)")
    async def healthz() -> dict[str, str]:
        return {"status": "ok", "version": __version__}

    @app.get(
        "/readyz",
        response_model=Ready,
        tags=["health"],
        summary="Readiness: store open and loaded",
        responses={503: {"model": Ready | ErrorResponse, "description": "Loading, or the store failed to load"}},
    )
    async def readyz() -> Response:
        if app.state.load_error is not None:
            message = f"the store failed to load: {app.state.load_error}"
            return JSONResponse({"error": {"code": "store_failed", "message": message, "field": None}}, 503)
        current = app.state.engine
        ready = current is not None and current.ready
        body = {"status": "ready" if ready else "loading", "buffers": len(current.buffers()) if ready else 0}
        return JSONResponse(body, status_code=200 if ready else 503)

    @app.get("/metrics", tags=["health"], summary="Prometheus metrics", response_class=Response)
    async def prometheus(_: Request) -> Response:
        return Response(generate_latest(metrics.registry), media_type=CONTENT_TYPE_LATEST)

    # Request models read by hand (JSON or msgpack) still belong in the OpenAPI components.
    _register_schemas(app, [BufferConfig, StoreRequest, QueryRequest, RelabelRequest, RekeyRequest, EntryPage])
    query_route = next(r for r in router.routes if getattr(r, "path", "") == "/v1/buffers/{name}/query")
    app.add_middleware(QueryFastLane, state=app.state, route=query_route)  # inside the metrics
    app.add_middleware(MetricsMiddleware, metrics=metrics)
    if settings.shard is not None:
        app.add_middleware(ShardHeader, name=settings.shard)
    return app


def _telemetry_option(enabled: bool) -> dict[str, Any]:
    """Recent FastAPI instruments every request for OpenTelemetry unless told not to; versions
    without native telemetry have no such option (and no such cost)."""
    if enabled or "telemetry" not in inspect.signature(FastAPI.__init__).parameters:
        return {}
    return {"telemetry": {"tracing": False, "metrics": False, "logs": False, "operation_spans": False}}


def _register_schemas(app: FastAPI, models: list[type[BaseModel]]) -> None:
    original = app.openapi

    def openapi() -> dict:
        if app.openapi_schema:
            return app.openapi_schema
        schema = original()
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        for model in models:
            doc = model.model_json_schema(ref_template="#/components/schemas/{model}", mode="validation")
            for name, sub in doc.pop("$defs", {}).items():
                components.setdefault(name, sub)
            components.setdefault(model.__name__, doc)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
