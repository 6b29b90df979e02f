"""The `scorecard` command line."""
