import pytest
from pydantic import ValidationError

from scorecard.trainer.config import TrainConfig, load_config
from scorecard.trainer.curriculum import Curriculum


def test_yaml_toml_and_overrides(tmp_path):
    y = tmp_path / "c.yaml"
    y.write_text("ppo:\n  num_envs: 8\n  num_minibatches: 4\nrun:\n  seed: 7\n")
    cfg = load_config(y, ["ppo.learning_rate=1e-3", "agent.hidden_size=64"])
    assert cfg.ppo.num_envs == 8 and cfg.run.seed == 7
    assert cfg.ppo.learning_rate == 1e-3 and cfg.agent.hidden_size == 64
    t = tmp_path / "c.toml"
    t.write_text("[ppo]\nnum_envs = 4\nnum_minibatches = 2\n")
    assert load_config(t).ppo.num_envs == 4


def test_config_rejects_typos_and_bad_shapes():
    with pytest.raises(ValidationError):
        TrainConfig.model_validate({"ppo": {"lerning_rate": 1.0}})
    with pytest.raises(ValidationError):
        TrainConfig.model_validate({"ppo": {"num_envs": 6, "num_minibatches": 4}})


def test_shipped_configs_validate():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "configs"
    paths = sorted(root.glob("*.yaml"))
    assert {p.name for p in paths} >= {"baseline.yaml", "baseline_finetune.yaml", "smoke.yaml"}
    for path in paths:
        load_config(path)  # raises on any invalid field


def test_curriculum_stages_and_ramp():
    cfg = TrainConfig.model_validate(
        {
            "env": {
                "curriculum": [
                    {"name": "nocrowd", "steps": 100, "rho_max": 0.0},
                    {"name": "ramp", "steps": 400, "rho_max": 0.05, "rho_max_end": 0.2},
                    {"name": "final", "steps": 100, "rho_max": 0.2},
                ]
            }
        }
    )
    c = Curriculum(cfg.env.curriculum)
    assert c.total_steps == 600
    assert c.rho_max_at(0) == 0.0 and c.rho_max_at(99) == 0.0
    assert c.rho_max_at(100) == 0.05
    assert c.rho_max_at(300) == pytest.approx(0.125)
    assert c.rho_max_at(499) == pytest.approx(0.2)
    assert c.rho_max_at(10_000) == 0.2
    values = [c.rho_max_at(s) for s in range(100, 500, 7)]
    assert values == sorted(values) and len(set(values)) <= 7  # quantised, monotone


def test_curriculum_stop_stage():
    cfg = TrainConfig.model_validate(
        {
            "env": {
                "curriculum": [
                    {"name": "nav", "steps": 10, "rho_max": 0.0, "allow_stop": False},
                    {"name": "nocrowd", "steps": 10, "rho_max": 0.0},
                ]
            }
        }
    )
    c = Curriculum(cfg.env.curriculum)
    assert not c.allow_stop_at(0) and not c.allow_stop_at(9)
    assert c.allow_stop_at(10) and c.allow_stop_at(1000)
    assert Curriculum([]).allow_stop_at(5) and Curriculum([]).rho_max_at(5) is None
