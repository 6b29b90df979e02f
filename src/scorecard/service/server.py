"""Run the service under uvicorn, refusing an unauthenticated bind beyond loopback."""

from __future__ import annotations

import sqlite3

import uvicorn

from .api import create_app
from .api.coalesce import CoalescingHttpToolsProtocol
from .auth import Keyring
from .config import Settings, is_loopback
from .engine import MemoryEngine


class StoreOpenError(RuntimeError):
    """The data directory could not be opened (locked by another process, corrupt, unreadable)."""


class UnsafeBindError(RuntimeError):
    """No API keys configured, yet asked to listen beyond loopback."""


def check_bind(settings: Settings, keyring: Keyring) -> None:
    if keyring.empty and not is_loopback(settings.host) and not settings.insecure:
        raise UnsafeBindError(
            f"refusing to listen on {settings.host!r} without API keys: give --keys-file or "
            "SCORECARD_API_KEYS, bind to 127.0.0.1, or pass --insecure to run open on purpose"
        )


def serve(settings: Settings) -> None:
    keyring = Keyring.load(settings.keys_file, settings.api_keys)
    check_bind(settings, keyring)
    try:  # open and lock the store before listening; its indexes load in the background
        engine = MemoryEngine(settings.data_dir, settings.durability, settings.blas_threads, load=False)
    except (sqlite3.Error, OSError, RuntimeError) as exc:  # RuntimeError covers StoreLockedError
        raise StoreOpenError(str(exc)) from None
    app = create_app(settings, engine=engine, keyring=keyring)
    try:
        uvicorn.run(
            app,
            host=settings.host,
            port=settings.port,
            loop="uvloop",
            http=CoalescingHttpToolsProtocol,  # httptools, each response in one write
            log_level=settings.log_level,
            access_log=settings.access_log,
            timeout_graceful_shutdown=10,
            # agents query at a few Hz for hours: keep their connections instead of re-dialling
            timeout_keep_alive=settings.keep_alive_s,
        )
    finally:
        engine.close()
    if app.state.load_error is not None:
        raise StoreOpenError(f"cannot load the store: {app.state.load_error}")
