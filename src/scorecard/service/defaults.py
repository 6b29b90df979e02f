"""Defaults that the service, the SDK and the command line share, in a module that imports
nothing: `scorecard serve --help` shows them without loading pydantic-settings."""

DEFAULT_PORT = 8750
