"""`python -m scorecard.service` (or `scorecard-memory`): run the memory service on its own.

The service's own entry point: it needs only the `service` extra (no CLI layer, no simulator or
trainer). Every flag is a field of `Settings` and falls back to its SCORECARD_* variable, so
`--port 9000` and `SCORECARD_PORT=9000` are the same; `--help` lists them.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from pydantic import Field, ValidationError, model_validator
from pydantic_settings import CliApp, SettingsConfigDict

from .auth import KeyringError
from .config import Settings
from .server import StoreOpenError, UnsafeBindError, serve

PROG = "python -m scorecard.service"


class ServeSettings(Settings):
    """The server's settings as command-line flags (kebab-case, `--flag/--no-flag` for switches)."""

    model_config = SettingsConfigDict(cli_kebab_case=True, cli_implicit_flags=True, cli_prog_name=PROG)

    in_memory: bool = Field(default=False, description="Keep nothing on disk (overrides --data-dir).")

    @model_validator(mode="after")
    def _no_disk(self) -> ServeSettings:
        if self.in_memory:
            self.data_dir = None
        return self

    def settings(self) -> Settings:
        return Settings(**self.model_dump(exclude={"in_memory"}))


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the flags and serve until stopped; 2: bad settings or an unsafe bind, 1: the store."""
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        settings = CliApp.run(ServeSettings, cli_args=args).settings()
    except ValidationError as exc:
        print(f"error: invalid setting: {exc}", file=sys.stderr)
        return 2
    try:
        serve(settings)
    except (UnsafeBindError, KeyringError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except StoreOpenError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
