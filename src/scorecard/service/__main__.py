"""`python -m scorecard.service` (or `scorecard-memory`, or `scorecard serve`): run the memory
service.

The service's one entry point: it needs only the `service` extra (no CLI layer, no simulator or
trainer), and `scorecard serve` hands its arguments to `main` here, so all three take the same
flags. Every flag is a field of `Settings` and falls back to its SCORECARD_* variable, so
`--port 9000` and `SCORECARD_PORT=9000` are the same; `--help` lists them. The web stack is
imported once the flags are parsed, so that `--help` loads only pydantic-settings.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from pydantic import Field, ValidationError, model_validator
from pydantic_settings import CliApp, CliSettingsSource, SettingsConfigDict

from .config import Settings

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


def parse_settings(argv: Sequence[str], prog: str = PROG) -> Settings:
    """The settings that these flags give: flags win, then SCORECARD_* variables, then the
    defaults. `--help` prints the flags and exits (SystemExit 0), an unknown flag exits 2;
    a bad value raises ValidationError. `prog` names the command in the help."""
    source: CliSettingsSource[Any] = CliSettingsSource(ServeSettings, cli_prog_name=prog)
    return CliApp.run(ServeSettings, cli_args=list(argv), cli_settings_source=source).settings()


def main(argv: Sequence[str] | None = None, prog: str = PROG) -> int:
    """Parse the flags and serve until stopped; 2: bad settings or an unsafe bind, 1: the store."""
    try:
        settings = parse_settings(sys.argv[1:] if argv is None else argv, prog)
    except ValidationError as exc:
        print(f"error: invalid setting: {exc}", file=sys.stderr)
        return 2
    from .auth import KeyringError
    from .server import StoreOpenError, UnsafeBindError, serve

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
