"""`scorecard shards ...`: the memory service sharded by buffer behind nginx (docs/sharding.md).

Every command reads a shard map (YAML: the proxy's address and each shard's name, address and
data dir); the service's sharding module is imported inside the commands.
"""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from scorecard.cli.options import LogLevel

if TYPE_CHECKING:
    from scorecard.service.sharding import ShardMap

app = typer.Typer(help="Shards of the memory service behind an nginx proxy.", no_args_is_help=True)
MapPath = Annotated[Path, typer.Argument(help="Shard map (YAML).", exists=True, dir_okay=False)]


def _load(path: Path) -> ShardMap:
    from scorecard.service.sharding import ShardMapError, load_shard_map

    try:
        return load_shard_map(path)
    except ShardMapError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


@app.command("nginx-config")
def nginx_config(
    shard_map: MapPath,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Write nginx.conf and shards.js into this folder (else print nginx.conf).",
            file_okay=False,
        ),
    ] = None,
) -> None:
    """Write the proxy's nginx config from a shard map."""
    from scorecard.service.sharding import nginx_config as render, write_proxy_dir

    loaded = _load(shard_map)
    if out is None:
        typer.echo(render(loaded, str(shard_map)), nl=False)
        return
    conf = write_proxy_dir(loaded, out, str(shard_map))
    typer.echo(f"wrote {conf} and {conf.parent / 'shards.js'}; run: nginx -p {out}/ -c {conf} -g 'daemon off;'")


@app.command("compose")
def compose(
    shard_map: MapPath,
    nginx_conf: Annotated[str, typer.Option(help="nginx.conf, relative to the compose file.")] = "./nginx.sharded.conf",
    js_module: Annotated[
        str, typer.Option(help="shards.js, relative to the compose file.")
    ] = "../src/scorecard/service/sharding/shards.js",
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Write here (else print).", dir_okay=False)] = None,
) -> None:
    """Write a docker compose file: nginx's image and one memory service per shard."""
    from scorecard.service.sharding import ShardMapError
    from scorecard.service.sharding.compose import compose_file

    try:
        text = compose_file(_load(shard_map), nginx_conf, js_module, str(shard_map))
    except ShardMapError as exc:
        typer.echo(f"error: {shard_map}: {exc}", err=True)
        raise typer.Exit(2) from None
    if out is None:
        typer.echo(text, nl=False)
    else:
        out.write_text(text)


@app.command("which")
def which(shard_map: MapPath, buffers: Annotated[list[str], typer.Argument(help="Buffer names.")]) -> None:
    """Print the shard that holds each buffer (nginx's consistent hash, computed here)."""
    from scorecard.service.sharding import shard_for

    loaded = _load(shard_map)
    for name in buffers:
        typer.echo(f"{name}\t{shard_for(loaded, name)}")


def _interrupt(signum: int, frame: object) -> None:
    """SIGTERM stops the fleet as Ctrl-C does."""
    raise KeyboardInterrupt


@app.command("run")
def run(
    shard_map: MapPath,
    run_dir: Annotated[
        Path | None,
        typer.Option(help="Folder for nginx's config, pid and temp files (default: a temporary one).", file_okay=False),
    ] = None,
    nginx: Annotated[str | None, typer.Option(help="nginx binary.", show_default="nginx on PATH")] = None,
    log_level: Annotated[LogLevel, typer.Option(help="The shards' log level.")] = "warning",
) -> None:
    """Start every shard and the nginx proxy in the foreground; Ctrl-C stops them all."""
    from scorecard.service.sharding.fleet import Fleet, FleetError

    loaded = _load(shard_map)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        fleet = Fleet(loaded, run_dir, nginx, log_level).start()
    except FleetError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    except KeyboardInterrupt:
        raise typer.Exit(130) from None
    # Once up, Ctrl-C and SIGTERM only set a flag: an exception raised in the middle of polling
    # the children (inside subprocess, holding its locks) could leave stop() waiting forever.
    asked = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: asked.set())
    typer.echo(f"proxy at {fleet.url} over {len(loaded.shards)} shards: "
               + ", ".join(f"{s.name} {s.address}" for s in loaded.shards), err=True)  # fmt: skip
    code = 0
    try:
        while not asked.wait(0.5):
            stopped = fleet.stopped()
            if stopped is not None:
                typer.echo(f"error: {stopped} stopped; stopping the rest", err=True)
                code = 1
                break
    finally:
        fleet.stop()
    raise typer.Exit(code)
