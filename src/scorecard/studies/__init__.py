"""Studies of the scorecard memory: the questions asked of the method, each with its report.

The method (`scorecard.trainer`, its memory in `scorecard.trainer.memory`) never imports these
(an import contract in pyproject.toml); the CLI and the scripts in the repository's `studies/`
folder call them. What each study asks, how to run it and where its results go:
studies/README.md.
"""
