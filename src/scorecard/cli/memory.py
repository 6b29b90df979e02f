"""`scorecard memory ...`: operator and curator commands against any memory address.

The SDK is imported when a command opens its client, so that mounting the group costs
`scorecard --help` nothing.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    from scorecard.client import MemoryClient

app = typer.Typer(help="Inspect and curate scorecard buffers (service or embedded).", no_args_is_help=True)
Address = Annotated[
    str,
    typer.Option(
        "--memory",
        "-m",
        envvar="SCORECARD_MEMORY",
        help="Memory address: http://host:port, embedded:PATH or memory://.",
    ),
]
ApiKey = Annotated[str | None, typer.Option(envvar="SCORECARD_API_KEY", help="API key.")]
BufferName = Annotated[str, typer.Argument(help="Name of the buffer.")]


def _print(*objects: object) -> None:
    from rich.console import Console

    Console().print(*objects)


@contextmanager
def _client(memory: str, api_key: str | None) -> Iterator[MemoryClient]:
    """An open client; an SDK error ends the command with its message and exit status 1."""
    from scorecard.client import MemoryClient, ScorecardError

    try:
        with MemoryClient(memory, api_key=api_key) as mem:
            yield mem
    except ScorecardError as exc:
        _print(f"[red]error:[/] {exc}")
        raise typer.Exit(1) from None


@app.command()
def stats(memory: Address = "http://127.0.0.1:8750", api_key: ApiKey = None) -> None:
    """Print every buffer's statistics."""
    from rich.table import Table

    with _client(memory, api_key) as mem:
        buffers = mem.list_buffers()
    table = Table(title=f"buffers at {memory}")
    for col in ("name", "dim", "actions", "size", "capacity", "inserted", "evicted", "relabeled", "queries"):
        table.add_column(col, justify="right" if col != "name" else "left")
    for b in buffers:
        table.add_row(b.name, str(b.dim), str(b.num_actions), str(b.size), str(b.capacity), str(b.inserted_total),
                      str(b.evicted_total), str(b.relabeled_total), str(b.queries_total))  # fmt: skip
    _print(table)


@app.command()
def export(
    buffer: BufferName,
    out: Annotated[Path, typer.Argument(help="Snapshot file to write.")],
    memory: Address = "http://127.0.0.1:8750",
    api_key: ApiKey = None,
) -> None:
    """Export BUFFER to the snapshot file OUT."""
    with _client(memory, api_key) as mem:
        data = mem.export_buffer(buffer, out)
    _print(f"wrote {out} ({len(data)} bytes)")


@app.command("import")
def import_(
    snapshot: Annotated[Path, typer.Argument(help="Snapshot file (from `scorecard memory export`).")],
    name: Annotated[str | None, typer.Option(help="Import under this name.")] = None,
    replace: Annotated[bool, typer.Option(help="Overwrite a buffer of that name.")] = False,
    memory: Address = "http://127.0.0.1:8750",
    api_key: ApiKey = None,
) -> None:
    """Import the snapshot file SNAPSHOT."""
    with _client(memory, api_key) as mem:
        stats = mem.import_buffer(snapshot, name=name, replace=replace)
    _print(f"imported {stats.name!r}: {stats.size} entries")


@app.command()
def relabel(
    buffer: BufferName,
    entry_id: Annotated[int, typer.Argument(help="Id of the entry.")],
    q: Annotated[float, typer.Option("--q", help="New label in [-1, 1] (an option, so -1 parses).")],
    reason: Annotated[str, typer.Option(help="Why (kept in the audit history).")] = "",
    memory: Address = "http://127.0.0.1:8750",
    api_key: ApiKey = None,
) -> None:
    """Relabel one entry (curator override)."""
    with _client(memory, api_key) as mem:
        entry = mem.relabel(buffer, entry_id, q, reason)
    last = entry.history[-1]
    _print(f"entry {entry.id}: {last.old_q:+.3f} -> {last.new_q:+.3f} by {last.who!r}")
