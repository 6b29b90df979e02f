"""The choices and options that several commands share.

The choices are `Literal` types, so `--help` lists them and typer refuses any other value (exit
status 2, naming the option). They repeat names that the simulator and the trainer define,
because importing those would load numpy and torch into `scorecard --help`;
tests/cli/test_options.py checks that both lists stay the same.
"""

from __future__ import annotations

from typing import Literal

import typer

# The simulator's fixed episode sets (scorecard.simulator.episodes.SET_NAMES).
EpisodeSet = Literal["id", "ood", "nocrowd", "site-id", "site-ood"]
# A memory agent's evaluation settings (scorecard.trainer.memory.evaluate.Setting).
Setting = Literal["baseline", "context0", "trained", "online", "both"]
# How online entries are labelled (scorecard.trainer.memory.online.Labeling).
Labels = Literal["rule", "value", "sign_return", "event"]
# What a fleet's shared buffers start from (the online modes of scorecard.trainer.memory.deploy.BufferMode).
FleetBufferMode = Literal["online", "both"]
# The no-online-memory arm of a fleet comparison (scorecard.studies.fleet_compare.Control).
Control = Literal["context0", "trained"]
# Where an evaluation's start/goal pairs come from.
SetSampling = Literal["standard", "config"]
# `scorecard reproduce`'s modes (scorecard.studies.reproduce.MODES).
ReproduceMode = Literal["quick", "full"]
# Which entries a curator relabels (scorecard.studies.curate_effect.Select).
CurateSelect = Literal["retrieved", "scene"]
# The simulator's scripted baselines (scorecard.simulator.baselines.BASELINES).
Baseline = Literal["follower", "field_follower", "lookahead", "lookahead_cv", "avoider"]
# The memory service's log levels (scorecard.service.config.Settings.log_level).
LogLevel = Literal["critical", "error", "warning", "info", "debug"]

RayAddress = typer.Option(
    None,
    "--ray",
    help="Run on Ray: the cluster's head host:port, "
    "auto (RAY_ADDRESS or a cluster on this machine), or local (start "
    "one here); see docs/cluster.md.",
)
ServeMemory = typer.Option(
    "serve",
    "--memory",
    "-m",
    envvar="SCORECARD_MEMORY",
    help="Memory address: serve (start a local memory service), http://host:port, embedded:PATH or memory://.",
)
