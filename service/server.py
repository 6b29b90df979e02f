"""Run the service under uvicorn, refusing an unauthenticated bind beyond loopback."""

from __future__ import annotations

import uvicorn

from .api import create_app
from .auth import Keyring
from .config import Settings, is_loopback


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
    app = create_app(settings)
    uvicorn.run(
        app,
        host=settings.host,
        port=settings.port,
        loop="uvloop",
        http="httptools",
        log_level=settings.log_level,
        access_log=settings.access_log,
        timeout_graceful_shutdown=10,
        # agents query at a few Hz for hours: keep their connections instead of re-dialling
        timeout_keep_alive=settings.keep_alive_s,
    )
