"""Prometheus metrics: per-route request counts and latency, and live buffer gauges."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

# Fine buckets at the bottom: a query is ~0.1 ms, a durable store a few ms.
LATENCY_BUCKETS = (0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5)


class EngineCollector(Collector):
    """Reads buffer counters at scrape time, so the hot path pays nothing for them."""

    def __init__(self, engine_getter: Any) -> None:
        self._engine_getter = engine_getter

    def collect(self) -> Iterator[Any]:
        engine = self._engine_getter()
        size = GaugeMetricFamily("scorecard_buffer_entries", "Entries in the buffer", labels=["buffer"])
        capacity = GaugeMetricFamily("scorecard_buffer_capacity", "FIFO capacity", labels=["buffer"])
        totals = {
            name: CounterMetricFamily(f"scorecard_buffer_{name}", help_, labels=["buffer"])
            for name, help_ in (
                ("inserted", "Entries stored"),
                ("evicted", "Entries evicted by FIFO"),
                ("relabeled", "Relabels by curators"),
                ("queries", "Query vectors answered"),
            )
        }
        if engine is not None:
            for buffer in engine.buffers():
                stats = buffer.stats()
                size.add_metric([buffer.name], stats["size"])
                capacity.add_metric([buffer.name], stats["capacity"])
                for name, family in totals.items():
                    family.add_metric([buffer.name], stats[f"{name}_total"])
        yield size
        yield capacity
        yield from totals.values()


class Metrics:
    def __init__(self, engine_getter: Any) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "scorecard_requests", "HTTP requests", ["method", "route", "status"], registry=self.registry
        )
        self.latency = Histogram(
            "scorecard_request_seconds", "Request latency", ["route"], buckets=LATENCY_BUCKETS, registry=self.registry
        )
        self.registry.register(EngineCollector(engine_getter))
        # labels() hashes and locks on every call; the few (method, route, status) series a
        # server sees are looked up once and kept.
        self._series: dict[tuple[str, str, int], tuple[Any, Any]] = {}

    def observe(self, method: str, route: str, status: int, seconds: float) -> None:
        series = self._series.get((method, route, status))
        if series is None:
            series = (self.requests.labels(method, route, str(status)), self.latency.labels(route))
            self._series[(method, route, status)] = series
        series[0].inc()
        series[1].observe(seconds)


class MetricsMiddleware:
    """Pure ASGI (no BaseHTTPMiddleware overhead); labels by route template, not raw path."""

    def __init__(self, app: Any, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        status = 500

        async def send_wrapper(message: dict[str, Any]) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            self.metrics.observe(scope["method"], template, status, time.perf_counter() - start)
