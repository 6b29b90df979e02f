"""HTTP layer of the memory service (FastAPI)."""

from .app import create_app

__all__ = ["create_app"]
