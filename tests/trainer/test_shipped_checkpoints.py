"""Every shipped checkpoint (release models and the tables' runs) loads with the current code
(a removed config field breaks loading)."""

from pathlib import Path

import pytest
import yaml

from scorecard.trainer.checkpoint import load_checkpoint
from scorecard.trainer.config import TrainConfig

REPO = Path(__file__).resolve().parents[2]
ROOT = REPO / "checkpoints"
MODELS = REPO / "models"
SHIPPED = sorted(ROOT.rglob("model.pt")) + sorted(MODELS.rglob("model.pt"))


def test_checkpoints_are_shipped():
    assert len(SHIPPED) > 10 and (MODELS / "navigator" / "model.pt") in SHIPPED


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.parent.relative_to(REPO)))
def test_shipped_checkpoint_config_validates(path: Path):
    TrainConfig.model_validate(load_checkpoint(path)["config"])  # what load_agent validates
    beside = path.parent / "config.yaml"
    if beside.exists():
        TrainConfig.model_validate(yaml.safe_load(beside.read_text()))


def test_shipped_route_hint_agent_plays_with_its_hint(tmp_path):
    # The checkpoint records that it reads the simulator's route hint; eval rebuilds the agent
    # with the extra encoder and the simulator with the hint, from the checkpoint alone.
    import json

    from scorecard.trainer.checkpoint import load_agent
    from scorecard.trainer.evaluate import evaluate_checkpoint

    path = MODELS / "navigator-route-hint" / "model.pt"
    agent, cfg, _ = load_agent(path)
    assert cfg.env.sim["route_hint"] == 1.0 and agent.encoder.route is not None
    evaluate_checkpoint(path, "id", num_episodes=2, num_envs=2, out_dir=tmp_path)
    data = json.loads((tmp_path / "id.json").read_text())
    assert data["summary"]["n"] == 2
