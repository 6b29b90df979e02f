"""One exception class per failure, the same for the HTTP and the embedded backend."""

from __future__ import annotations

from typing import Any


class ScorecardError(Exception):
    """Base of every error the client raises."""


class APIConnectionError(ScorecardError):
    """The server could not be reached (or the connection broke before an answer)."""


class APITimeoutError(APIConnectionError):
    """The request timed out."""


class APIStatusError(ScorecardError):
    """The service answered with an error status; `code` and `field` come from its error body."""

    status_code: int = 0

    def __init__(self, message: str, *, status_code: int, code: str = "", field: str | None = None,
                 body: Any = None) -> None:  # fmt: skip
        super().__init__(f"{status_code} {code}: {message}" if code else f"{status_code}: {message}")
        self.message = message
        self.status_code = status_code
        self.code = code
        self.field = field
        self.body = body


class BadRequestError(APIStatusError):
    """400: malformed body."""


class AuthenticationError(APIStatusError):
    """401: missing or unknown API key."""


class PermissionDeniedError(APIStatusError):
    """403: the key's role does not allow this call."""


class NotFoundError(APIStatusError, LookupError):
    """404: unknown buffer or entry."""


class ConflictError(APIStatusError):
    """409: e.g. a buffer of that name exists with another config."""


class PayloadTooLargeError(APIStatusError):
    """413: body over the server's limit."""


class UnsupportedMediaTypeError(APIStatusError):
    """415: unknown Content-Type."""


class InvalidInputError(APIStatusError, ValueError):
    """422: a value does not fit (key size, NaN, q range, action range, k, tau, batch size...)."""


class RateLimitError(APIStatusError):
    """429."""


class InternalServerError(APIStatusError):
    """5xx."""


class ServiceUnavailableError(InternalServerError):
    """503: e.g. the store is still loading."""


_BY_STATUS: dict[int, type[APIStatusError]] = {
    400: BadRequestError, 401: AuthenticationError, 403: PermissionDeniedError, 404: NotFoundError,
    409: ConflictError, 413: PayloadTooLargeError, 415: UnsupportedMediaTypeError, 422: InvalidInputError,
    429: RateLimitError, 503: ServiceUnavailableError,
}  # fmt: skip


def error_for_status(status: int, code: str, message: str, field: str | None = None,
                     body: Any = None) -> APIStatusError:  # fmt: skip
    cls = _BY_STATUS.get(status) or (InternalServerError if status >= 500 else APIStatusError)
    return cls(message, status_code=status, code=code, field=field, body=body)
