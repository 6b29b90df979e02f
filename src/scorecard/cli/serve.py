"""`scorecard serve`: the memory service (FastAPI under uvicorn).

The settings (pydantic-settings) and the web stack are imported only when the server starts,
so that `scorecard serve --help` stays fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from scorecard.service.defaults import DEFAULT_PORT

if TYPE_CHECKING:
    from scorecard.service.config import Settings

app = typer.Typer(help="The memory service.")


@app.command()
def serve(
    host: Annotated[str | None, typer.Option(help="Address to bind; beyond loopback needs API keys.",
                                                show_default="127.0.0.1")] = None,
    port: Annotated[int | None, typer.Option(help="TCP port.", show_default=str(DEFAULT_PORT))] = None,
    data_dir: Annotated[Path | None, typer.Option(help="SQLite store directory.", show_default="data")] = None,
    in_memory: Annotated[bool, typer.Option("--in-memory", help="Keep nothing on disk.")] = False,
    keys_file: Annotated[Path | None, typer.Option(help="YAML file of API keys with roles.")] = None,
    insecure: Annotated[bool, typer.Option("--insecure", help="Allow a non-loopback bind without keys.")] = False,
    durability: Annotated[str | None, typer.Option(help="SQLite sync: full (fsync each commit), normal, off.",
                                                      show_default="full")] = None,
    log_level: Annotated[str | None, typer.Option(help="Log level.", show_default="info")] = None,
    access_log: Annotated[bool, typer.Option("--access-log", help="Log every request.")] = False,
    shard: Annotated[str | None, typer.Option(help="This server's shard name (sent as X-Scorecard-Shard).")] = None,
) -> None:
    """Run the memory service (FastAPI under uvicorn). Each flag falls back to its SCORECARD_*
    environment variable, then to the default shown."""
    from pydantic import ValidationError

    from scorecard.service.auth import KeyringError
    from scorecard.service.server import StoreOpenError, UnsafeBindError, serve as run_server

    try:
        settings = serve_settings(host=host, port=port, data_dir=data_dir, in_memory=in_memory, keys_file=keys_file,
                                  insecure=insecure, durability=durability, log_level=log_level,
                                  access_log=access_log, shard=shard)  # fmt: skip
    except ValidationError as exc:
        typer.echo(f"error: invalid setting: {exc}", err=True)
        raise typer.Exit(2) from None
    try:
        run_server(settings)
    except (UnsafeBindError, KeyringError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    except StoreOpenError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None


def serve_settings(*, in_memory: bool = False, insecure: bool = False, access_log: bool = False,
                   **flags: object) -> Settings:  # fmt: skip
    """Settings from the flags given on the command line; the rest come from SCORECARD_* or the
    defaults (pydantic-settings gives init arguments precedence, so absent flags are left out)."""
    from scorecard.service.config import Settings

    given: dict[str, Any] = {name: value for name, value in flags.items() if value is not None}
    if in_memory:
        given["data_dir"] = None
    given.update({name: True for name, on in (("insecure", insecure), ("access_log", access_log)) if on})
    return Settings(**given)
