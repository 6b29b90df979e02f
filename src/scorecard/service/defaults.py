"""Defaults that the service, the SDK and the command line share, in a module that imports
nothing: `scorecard serve --help` shows them without loading numpy or the web stack."""

DEFAULT_PORT = 8750
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$"  # a buffer's or a shard's name
