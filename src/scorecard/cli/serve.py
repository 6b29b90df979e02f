"""`scorecard serve`: the memory service, started through the service's own entry point.

Every argument goes on to `scorecard.service.__main__.main`, the parser of `python -m
scorecard.service` and `scorecard-memory`, so the three take the same flags and `scorecard serve
--help` prints that parser's help. The service is imported only when the command runs, so that
`scorecard --help` loads none of it.
"""

from __future__ import annotations

import typer

app = typer.Typer(help="The memory service.")


@app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": True}, add_help_option=False)
def serve(ctx: typer.Context) -> None:
    """Run the memory service (FastAPI under uvicorn) with the flags of `python -m
    scorecard.service`: `scorecard serve --help` lists them. Each flag falls back to its
    SCORECARD_* environment variable, then to its default."""
    from scorecard.service.__main__ import main

    raise typer.Exit(main(ctx.args, prog="scorecard serve"))
