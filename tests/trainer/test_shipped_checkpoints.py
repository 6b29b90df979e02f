"""Every shipped checkpoint loads with the current code (a removed config field breaks loading)."""

from pathlib import Path

import pytest
import yaml

from scorecard.trainer.checkpoint import load_checkpoint
from scorecard.trainer.config import TrainConfig

ROOT = Path(__file__).resolve().parents[2] / "checkpoints"
SHIPPED = sorted(ROOT.rglob("model.pt"))


def test_checkpoints_are_shipped():
    assert len(SHIPPED) > 10


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.parent.relative_to(ROOT)))
def test_shipped_checkpoint_config_validates(path: Path):
    TrainConfig.model_validate(load_checkpoint(path)["config"])  # what load_agent validates
    beside = path.parent / "config.yaml"
    if beside.exists():
        TrainConfig.model_validate(yaml.safe_load(beside.read_text()))
