"""`scorecard memory ...`: operator and curator commands against any memory address."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from scorecard.client import MemoryClient, ScorecardError

app = typer.Typer(help="Inspect and curate scorecard buffers (service or embedded).", no_args_is_help=True)
console = Console()
Address = Annotated[str, typer.Option("--memory", "-m", envvar="SCORECARD_MEMORY",
                                      help="http://host:port, embedded:PATH or memory://")]  # fmt: skip
ApiKey = Annotated[Optional[str], typer.Option(envvar="SCORECARD_API_KEY", help="API key.")]


def _client(memory: str, api_key: str | None) -> MemoryClient:
    return MemoryClient(memory, api_key=api_key)


def _fail(exc: ScorecardError) -> None:
    console.print(f"[red]error:[/] {exc}")
    raise typer.Exit(1)


@app.command()
def stats(memory: Address = "http://127.0.0.1:8750", api_key: ApiKey = None) -> None:
    """Print every buffer's statistics."""
    try:
        with _client(memory, api_key) as mem:
            buffers = mem.list_buffers()
    except ScorecardError as exc:
        _fail(exc)
    table = Table(title=f"buffers at {memory}")
    for col in ("name", "dim", "actions", "size", "capacity", "inserted", "evicted", "relabeled", "queries"):
        table.add_column(col, justify="right" if col != "name" else "left")
    for b in buffers:
        table.add_row(b.name, str(b.dim), str(b.num_actions), str(b.size), str(b.capacity), str(b.inserted_total),
                      str(b.evicted_total), str(b.relabeled_total), str(b.queries_total))  # fmt: skip
    console.print(table)


@app.command()
def export(buffer: str, out: Path, memory: Address = "http://127.0.0.1:8750", api_key: ApiKey = None) -> None:
    """Export BUFFER to the snapshot file OUT."""
    try:
        with _client(memory, api_key) as mem:
            data = mem.export_buffer(buffer, out)
    except ScorecardError as exc:
        _fail(exc)
    console.print(f"wrote {out} ({len(data)} bytes)")


@app.command("import")
def import_(
    snapshot: Path,
    name: Annotated[Optional[str], typer.Option(help="Import under this name.")] = None,
    replace: Annotated[bool, typer.Option(help="Overwrite a buffer of that name.")] = False,
    memory: Address = "http://127.0.0.1:8750",
    api_key: ApiKey = None,
) -> None:
    """Import the snapshot file SNAPSHOT."""
    try:
        with _client(memory, api_key) as mem:
            stats = mem.import_buffer(snapshot, name=name, replace=replace)
    except ScorecardError as exc:
        _fail(exc)
    console.print(f"imported {stats.name!r}: {stats.size} entries")


@app.command()
def relabel(
    buffer: str,
    entry_id: int,
    q: Annotated[float, typer.Option("--q", help="New label in [-1, 1] (an option, so -1 parses).")],
    reason: Annotated[str, typer.Option(help="Why (kept in the audit history).")] = "",
    memory: Address = "http://127.0.0.1:8750",
    api_key: ApiKey = None,
) -> None:
    """Relabel one entry (curator override)."""
    try:
        with _client(memory, api_key) as mem:
            entry = mem.relabel(buffer, entry_id, q, reason)
    except ScorecardError as exc:
        _fail(exc)
    last = entry.history[-1]
    console.print(f"entry {entry.id}: {last.old_q:+.3f} -> {last.new_q:+.3f} by {last.who!r}")
