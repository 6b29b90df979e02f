import copy
import importlib
import json

import numpy as np
import torch
from helpers import SMALL_AGENT, fake_obs

from scorecard.trainer.checkpoint import load_agent, load_checkpoint
from scorecard.trainer.config import TrainConfig
from scorecard.trainer.fake_env import make_fake_vector_env
from scorecard.trainer.rundir import RunDir
from scorecard.trainer.scalars import read_scalars
from scorecard.trainer.train import load_pretrained, train

train_module = importlib.import_module("scorecard.trainer.train")  # the module, for its loop


def _cfg(tmp_path, total, **ppo):
    return TrainConfig.model_validate(
        {
            "agent": SMALL_AGENT,
            "ppo": {
                "num_envs": 8,
                "num_steps": 32,
                "total_steps": total,
                "learning_rate": 1e-3,
                "update_epochs": 4,
                "num_minibatches": 2,
                **ppo,
            },
            "run": {"run_dir": str(tmp_path / "run"), "checkpoint_every": 8 * 32 * 4, "seed": 3},
        }
    )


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
    # A plain run's folder holds exactly the files RunDir names, under the names that the
    # shipped runs use (and source.diff when the package's tree has uncommitted source changes).
    run = RunDir(tmp_path / "run")
    dirty = "source_diff" in json.loads(run.meta.read_text())
    assert sorted(p.name for p in run.path.iterdir()) == sorted(
        p.name for p in (run.config, run.meta, run.scalars, run.last, run.model) + ((run.source_diff,) if dirty else ())
    )
    assert sorted(p.name for p in run.path.iterdir()) == sorted(
        ["config.yaml", "last.pt", "meta.json", "model.pt", "scalars.csv"] + (["source.diff"] if dirty else [])
    )


def test_checkpoint_round_trip_and_resume(tmp_path, monkeypatch):
    res = train(_cfg(tmp_path, 8 * 32 * 2), _factory, show_progress=False)
    agent, cfg, ckpt = load_agent(res.run_dir / "model.pt")
    assert ckpt["global_step"] == 512 and "optimizer" not in ckpt
    assert cfg.agent.hidden_size == 32
    last = load_checkpoint(res.run_dir / "last.pt")
    assert last["global_step"] == 512
    for k, v in last["agent"].items():
        torch.testing.assert_close(agent.state_dict()[k], v)
    # Same inputs, same outputs after reload.
    obs = fake_obs(3)
    agent2, _, _ = load_agent(res.run_dir / "model.pt")
    h, start = torch.zeros(3, 32), torch.ones(3, dtype=torch.bool)
    torch.testing.assert_close(agent.step(obs, h, start).logits, agent2.step(obs, h, start).logits)

    # Resume: the first update of the resumed run starts from exactly what last.pt holds (step,
    # weights, Adam moments and step counts, torch RNG), runs only the one missing rollout and
    # appends to the run's scalars. The worlds restart with a step-derived seed, so the resumed
    # run is equivalent to an uninterrupted one, not bit-identical: compared state, not curves.
    seen = []

    def first_iteration(loop, global_step):
        if not seen:
            seen.append(
                {
                    "step": global_step,
                    "agent": copy.deepcopy(loop.agent.state_dict()),
                    "optimizer": copy.deepcopy(loop.optimizer.state_dict()),
                    "rng": torch.get_rng_state(),
                }
            )
        return iteration(loop, global_step)

    iteration = train_module._iteration
    monkeypatch.setattr(train_module, "_iteration", first_iteration)
    res2 = train(_cfg(tmp_path, 8 * 32 * 3), _factory, resume=True, show_progress=False)
    assert res2.global_step == 768 and len(seen) == 1
    resumed = seen[0]
    assert resumed["step"] == 512
    for k, v in last["agent"].items():
        torch.testing.assert_close(resumed["agent"][k], v, rtol=0, atol=0, msg=k)
    saved_opt = last["optimizer"]["state"]
    assert saved_opt and resumed["optimizer"]["state"].keys() == saved_opt.keys()
    for i, moments in saved_opt.items():
        for name in ("step", "exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(
                resumed["optimizer"]["state"][i][name], moments[name], rtol=0, atol=0, msg=f"{i} {name}"
            )
    torch.testing.assert_close(resumed["rng"], last["rng"], rtol=0, atol=0)
    # One rollout ran (its 4 epochs x 2 minibatches of Adam steps on top of the 16 restored).
    last2 = load_checkpoint(res2.run_dir / "last.pt")
    assert last2["global_step"] == 768
    updates_per_rollout = 4 * 2
    assert float(saved_opt[0]["step"]) == 2 * updates_per_rollout
    assert float(last2["optimizer"]["state"][0]["step"]) == 3 * updates_per_rollout
    assert all(e["length"] > 0 for e in res2.episodes) and len(res2.episodes) < len(res.episodes)
    logged_steps = read_scalars(res2.run_dir / "scalars.csv")["charts/learning_rate"][0]
    assert logged_steps == [256, 512, 768]
    assert json.loads((res2.run_dir / "meta.json").read_text())["resumed_from_step"] == 512


def test_fine_tune_with_grown_gru_input_starts_identical(tmp_path):
    res = train(_cfg(tmp_path, 8 * 32), _factory, show_progress=False)
    base, cfg, ckpt = load_agent(res.run_dir / "model.pt")
    grown_cfg = cfg.agent.model_copy(update={"extra_features": 6})
    from scorecard.trainer.agent import Agent

    grown = Agent(grown_cfg)
    load_pretrained(grown, ckpt["agent"])
    obs = fake_obs(4)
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
    torch.testing.assert_close(w[:, old.shape[1] :], 0.5 * init[:, old.shape[1] :])
    assert w[:, old.shape[1] :].abs().sum() > 0
