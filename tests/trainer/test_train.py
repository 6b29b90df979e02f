import numpy as np
import torch
from test_encoders import _obs

from scorecard.trainer.checkpoint import load_agent, load_checkpoint
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.fake_env import make_fake_vector_env
from scorecard.trainer.train import load_pretrained, train

SMALL_AGENT = {"hidden_size": 32, "scan_features": 32, "human_dim": 16, "human_features": 16}


def _cfg(tmp_path, total, **ppo):
    return TrainConfig.model_validate({
        "agent": SMALL_AGENT,
        "ppo": {"num_envs": 8, "num_steps": 32, "total_steps": total, "learning_rate": 1e-3,
                "update_epochs": 4, "num_minibatches": 2, **ppo},
        "run": {"run_dir": str(tmp_path / "run"), "checkpoint_every": 8 * 32 * 4, "seed": 3},
    })


def _factory(n, rho, seed):
    return make_fake_vector_env(n, 16, seed)


def test_ppo_smoke_improves_trivial_task(tmp_path):
    # 20 updates of 256 steps: reward per step must rise well above chance (1/29 ~ 0.034);
    # 4 seeds measured 0.03-0.05 -> 0.16-0.19 (perfect play: 1.0).
    res = train(_cfg(tmp_path, 8 * 32 * 20), _factory, show_progress=False)
    per_step = [e["return"] / e["length"] for e in res.episodes]
    first, last = np.mean(per_step[:30]), np.mean(per_step[-30:])
    assert first < 0.08
    assert last > 2 * first and last > 0.1, (first, last)
    run = tmp_path / "run"
    for name in ("config.yaml", "meta.json", "scalars.csv", "last.pt", "model.pt"):
        assert (run / name).exists(), name


def test_checkpoint_round_trip_and_resume(tmp_path):
    res = train(_cfg(tmp_path, 8 * 32 * 2), _factory, show_progress=False)
    agent, cfg, ckpt = load_agent(res.run_dir / "model.pt")
    assert ckpt["global_step"] == 512 and "optimizer" not in ckpt
    assert cfg.agent.hidden_size == 32
    last = load_checkpoint(res.run_dir / "last.pt")
    for k, v in last["agent"].items():
        torch.testing.assert_close(agent.state_dict()[k], v)
    # Same inputs, same outputs after reload.
    obs = _obs(3)
    agent2, _, _ = load_agent(res.run_dir / "model.pt")
    h, start = torch.zeros(3, 32), torch.ones(3, dtype=torch.bool)
    torch.testing.assert_close(agent.step(obs, h, start).logits, agent2.step(obs, h, start).logits)
    # Resume continues from the saved step to the new budget.
    cfg2 = _cfg(tmp_path, 8 * 32 * 3)
    res2 = train(cfg2, _factory, resume=True, show_progress=False)
    assert res2.global_step == 768
    assert len(res2.episodes) < len(res.episodes) * 1.0 + 200  # only one more rollout ran


def test_fine_tune_with_grown_gru_input_starts_identical(tmp_path):
    res = train(_cfg(tmp_path, 8 * 32), _factory, show_progress=False)
    base, cfg, ckpt = load_agent(res.run_dir / "model.pt")
    grown_cfg = cfg.agent.model_copy(update={"extra_features": 6})
    from scorecard.trainer.agent import Agent

    grown = Agent(grown_cfg)
    load_pretrained(grown, ckpt["agent"])
    obs = _obs(4)
    h, start = torch.zeros(4, 32), torch.ones(4, dtype=torch.bool)
    out_base = base.step(obs, h, start)
    out_grown = grown.step(obs, h, start, extra=torch.randn(4, 6))
    torch.testing.assert_close(out_base.logits, out_grown.logits)

    # With a column gain the new columns start non-zero (scaled orthogonal init); old ones kept.
    fresh = Agent(grown_cfg)
    init = fresh.gru.weight_ih_l0.detach().clone()
    load_pretrained(fresh, ckpt["agent"], column_gain=0.5)
    w, old = fresh.gru.weight_ih_l0.detach(), ckpt["agent"]["gru.weight_ih_l0"]
    torch.testing.assert_close(w[:, : old.shape[1]], old)
    torch.testing.assert_close(w[:, old.shape[1]:], 0.5 * init[:, old.shape[1]:])
    assert w[:, old.shape[1]:].abs().sum() > 0
