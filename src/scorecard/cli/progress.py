"""Progress bars of the long commands (rich, as the trainer's own bar).

Bars draw on stderr and only when it is a terminal: piped or captured output holds the tables
alone, as it always did.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import typer

ProgressFlag = typer.Option(True, "--progress/--no-progress", help="Live progress bar (on a terminal).")


@contextmanager
def episode_bar(label: str, total: int, enabled: bool = True) -> Iterator[Callable[[Any], None]]:
    """A bar counting finished episodes; yields the callback to hand on as `on_episode`."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    console = Console(stderr=True)
    with Progress(
        TextColumn(f"[bold]{label}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=True,
        disable=not (enabled and console.is_terminal),
    ) as bar:
        task = bar.add_task(label, total=total)
        yield lambda _record: bar.advance(task)
