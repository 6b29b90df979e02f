"""The memory engine: FIFO scorecard buffers, exact cosine top-K, SQLite durability."""

from .batch import EntryBatch
from .buffer import Buffer, QueryOutcome, StoreOutcome
from .engine import MemoryEngine
from .errors import Conflict, EngineError, InvalidInput, NotFound, NotReady
from .index import SearchResult, VectorIndex

__all__ = [
    "Buffer", "Conflict", "EngineError", "EntryBatch", "InvalidInput", "MemoryEngine", "NotFound",
    "NotReady", "QueryOutcome", "SearchResult", "StoreOutcome", "VectorIndex",
]  # fmt: skip
