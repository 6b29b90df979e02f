"""Client SDK of the Scorecard memory: HTTP (sync/async) or embedded, one interface.

from scorecard.client import MemoryClient
with MemoryClient("memory://") as mem:          # or "http://127.0.0.1:8750", "embedded:./mem"
    mem.create_buffer("train", dim=128, num_actions=29)
    mem.store("train", keys, actions, q)
    hits = mem.query("train", queries, k=5)    # hits.weights is the paper's alpha
"""

from ._exceptions import (
    APIConnectionError,
    APIStatusError,
    APITimeoutError,
    AuthenticationError,
    BadRequestError,
    ConflictError,
    InternalServerError,
    InvalidInputError,
    NotFoundError,
    PayloadTooLargeError,
    PermissionDeniedError,
    RateLimitError,
    ScorecardError,
    ServiceUnavailableError,
    UnsupportedMediaTypeError,
)
from .client import DEFAULT_ADDRESS, AsyncMemoryClient, MemoryClient, parse_address
from .types import BufferStats, Entry, EntryPage, RekeyResponse, Retrieval, Scene, StoreResponse

__all__ = [
    "APIConnectionError", "APIStatusError", "APITimeoutError", "AsyncMemoryClient", "AuthenticationError",
    "BadRequestError", "BufferStats", "ConflictError", "DEFAULT_ADDRESS", "Entry", "EntryPage",
    "InternalServerError", "InvalidInputError", "MemoryClient", "NotFoundError", "PayloadTooLargeError",
    "PermissionDeniedError", "RateLimitError", "RekeyResponse", "Retrieval", "Scene", "ScorecardError",
    "ServiceUnavailableError", "StoreResponse", "UnsupportedMediaTypeError", "parse_address",
]  # fmt: skip
