"""The command line's choices are the names the simulator, the trainer, the studies and the
service define (src/scorecard/cli/options.py repeats them to keep `scorecard --help` light)."""

from __future__ import annotations

from typing import get_args

from scorecard.cli import options


def test_choices_are_the_parts_own_names() -> None:
    from scorecard.service.config import Settings
    from scorecard.simulator.baselines import BASELINES
    from scorecard.simulator.episodes import SET_NAMES
    from scorecard.studies.curate_effect import Select
    from scorecard.studies.fleet_compare import Control
    from scorecard.studies.reproduce import MODES
    from scorecard.trainer.memory.deploy import BufferMode
    from scorecard.trainer.memory.evaluate import Setting
    from scorecard.trainer.memory.online import Labeling

    assert get_args(options.EpisodeSet) == SET_NAMES
    assert get_args(options.Setting) == get_args(Setting)
    assert get_args(options.Labels) == get_args(Labeling)
    assert set(get_args(options.FleetBufferMode)) == set(get_args(BufferMode)) - {"trained"}
    assert get_args(options.Control) == get_args(Control)
    assert get_args(options.ReproduceMode) == tuple(MODES)
    assert get_args(options.CurateSelect) == get_args(Select)
    assert get_args(options.Baseline) == tuple(BASELINES)
    assert get_args(options.LogLevel) == get_args(Settings.model_fields["log_level"].annotation)
