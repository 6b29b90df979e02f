"""`scorecard`: one entry point for the service, the demo and (as they land) simulator and trainer."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from scorecard.service.config import DEFAULT_PORT, Settings

from scorecard.cli.memory import app as memory_app
from scorecard.cli.models import app as models_app
from scorecard.trainer.cli import app as trainer_app

app = typer.Typer(help="Scorecard: advantage-driven explicit memory for social navigation.", no_args_is_help=True)
app.add_typer(memory_app, name="memory")
app.add_typer(models_app, name="models")
# The trainer's commands (train, eval, plot, ...) sit at the top level: `scorecard train ...`.
for command in trainer_app.registered_commands:
    app.registered_commands.append(command)


@app.command()
def serve(
    host: Annotated[Optional[str], typer.Option(help="Address to bind; beyond loopback needs API keys.",
                                                show_default="127.0.0.1")] = None,
    port: Annotated[Optional[int], typer.Option(help="TCP port.", show_default=str(DEFAULT_PORT))] = None,
    data_dir: Annotated[Optional[Path], typer.Option(help="SQLite store directory.", show_default="data")] = None,
    in_memory: Annotated[bool, typer.Option("--in-memory", help="Keep nothing on disk.")] = False,
    keys_file: Annotated[Optional[Path], typer.Option(help="YAML file of API keys with roles.")] = None,
    insecure: Annotated[bool, typer.Option("--insecure", help="Allow a non-loopback bind without keys.")] = False,
    durability: Annotated[Optional[str], typer.Option(help="SQLite sync: full (fsync each commit), normal, off.",
                                                      show_default="full")] = None,
    log_level: Annotated[Optional[str], typer.Option(help="Log level.", show_default="info")] = None,
    access_log: Annotated[bool, typer.Option("--access-log", help="Log every request.")] = False,
) -> None:
    """Run the memory service (FastAPI under uvicorn). Each flag falls back to its SCORECARD_*
    environment variable, then to the default shown."""
    from pydantic import ValidationError

    from scorecard.service.auth import KeyringError
    from scorecard.service.server import StoreOpenError, UnsafeBindError, serve as run_server

    try:
        settings = serve_settings(host=host, port=port, data_dir=data_dir, in_memory=in_memory, keys_file=keys_file,
                                  insecure=insecure, durability=durability, log_level=log_level,
                                  access_log=access_log)  # fmt: skip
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
    given: dict[str, object] = {name: value for name, value in flags.items() if value is not None}
    if in_memory:
        given["data_dir"] = None
    given.update({name: True for name, on in (("insecure", insecure), ("access_log", access_log)) if on})
    return Settings(**given)


@app.command("demo")
def demo(
    memory: Annotated[str, typer.Option(help="Memory address: 'serve' starts a local server; or http://host:port, "
                                        "embedded:PATH, memory://")] = "serve",  # fmt: skip
    episodes: Annotated[int, typer.Option(min=1, help="Episodes the memory agent plays to fill the buffer.")] = 8,
    checkpoint: Annotated[Path, typer.Option(help="A memory agent's checkpoint.")] = Path("checkpoints/memory/seed1/model.pt"),
    wait: Annotated[bool, typer.Option(help="Keep the local service up for the console until Ctrl-C.")] = True,
) -> None:
    """The main demo: start the memory service, fill a buffer with the scorecards of a memory agent's
    episodes (each with its scene), query it, relabel an entry, print stats, open the console."""
    from scorecard.cli.demo import run_memory_demo

    try:
        run_memory_demo(memory, episodes, checkpoint, wait)
    except FileNotFoundError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


@app.command(
    context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
    add_help_option=False,
)
def sim(ctx: typer.Context) -> None:
    """The crowd navigation simulator: episode sets, rendering, baselines (`scorecard sim --help`)."""
    # Imported on use: the simulator pulls pymunk and gymnasium, which `serve` has no need of.
    from scorecard.simulator.cli import app as sim_app

    sim_app(ctx.args, prog_name="scorecard sim")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
