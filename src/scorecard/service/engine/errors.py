"""Domain errors of the memory engine; the HTTP layer and the embedded client map them 1:1."""

from __future__ import annotations


class EngineError(Exception):
    """Base class; `code` is the stable machine-readable name sent on the wire."""

    code = "engine_error"
    status = 500

    def __init__(self, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.field = field


class InvalidInput(EngineError):
    """The request is well-formed but its values do not fit the buffer (size, range, finiteness)."""

    code = "invalid_input"
    status = 422


class NotFound(EngineError):
    code = "not_found"
    status = 404


class Conflict(EngineError):
    """The request contradicts the current state (different config, stale import)."""

    code = "conflict"
    status = 409


class NotReady(EngineError):
    code = "not_ready"
    status = 503
