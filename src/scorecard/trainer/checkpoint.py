"""Checkpoints: weights (+ optimizer and progress for resume) with the resolved config,
git revision, seed and command written beside them, so every file says how it was made."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import torch

from .agent import Agent
from .config import TrainConfig, dump_config
from .rundir import RunDir


def git_revision(cwd: str | Path | None = None) -> str:
    """Commit hash (+ "-dirty" when the tree has changes), or "unknown" outside git."""
    try:
        res = subprocess.run(
            ["git", "rev-parse", "--verify", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd, capture_output=True, text=True, timeout=5
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    rev = res.stdout.strip() if res.returncode == 0 else ""  # no commit yet: unknown
    return (rev or "unknown") + ("-dirty" if rev and dirty else "")


# What a run's code is made of: the uncommitted changes to these are kept beside a run trained
# from a dirty tree (results and docs do not change what a run computes).
SOURCE_PATHS = ("src", "configs", "pyproject.toml")


def uncommitted_changes(cwd: str | Path | None = None) -> str:
    """`git diff HEAD` of the tree's SOURCE_PATHS ("" when they are clean or outside git)."""
    try:
        res = subprocess.run(
            ["git", "diff", "HEAD", "--", *(f":(top){p}" for p in SOURCE_PATHS)],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=30,
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return res.stdout if res.returncode == 0 else ""


def write_run_metadata(
    run_dir: str | Path, cfg: TrainConfig, extra: dict[str, Any] | None = None, source: str | Path | None = None
) -> None:
    """config.yaml and meta.json; from a dirty tree also source.diff, its uncommitted changes,
    so that the run can be made again. `source`: the git tree the code runs from (default: the
    package's own)."""
    run = RunDir(run_dir)
    run.path.mkdir(parents=True, exist_ok=True)
    dump_config(cfg, run.config)
    source = Path(__file__).parent if source is None else Path(source)
    revision = git_revision(source)
    diff = uncommitted_changes(source) if revision.endswith("-dirty") else ""
    argv = list(sys.argv)
    if argv:  # never record this machine's paths: name the entry point, not where it lives
        if argv[0].endswith(("cli/main.py", "scorecard")):
            argv[0] = "scorecard"
        else:
            argv[0] = Path(argv[0]).name
    meta = {
        "git_revision": revision,
        "seed": cfg.run.seed,
        "command": " ".join(argv),
        "python": sys.version.split()[0],
        "torch": torch.__version__,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if diff:
        run.source_diff.write_text(diff)
        meta["source_diff"] = RunDir.SOURCE_DIFF
        meta["source_diff_sha256"] = hashlib.sha256(diff.encode()).hexdigest()
    else:  # a resume from a clean tree: no diff of an earlier start applies to it
        run.source_diff.unlink(missing_ok=True)
    meta.update(extra or {})
    run.meta.write_text(json.dumps(meta, indent=2))


def save_checkpoint(
    path: str | Path,
    agent: Agent,
    cfg: TrainConfig,
    global_step: int,
    optimizer: torch.optim.Optimizer | None = None,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Save to `path`; without optimizer the file is weights-only (small, for shipping)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": "scorecard-ppo-gru-v1",
        "agent": agent.state_dict(),
        "config": cfg.model_dump(mode="json"),
        "global_step": global_step,
        "git_revision": git_revision(Path(__file__).parent),
        "seed": cfg.run.seed,
        "extra": extra or {},
    }
    if optimizer is not None:
        payload["optimizer"] = optimizer.state_dict()
        payload["rng"] = torch.get_rng_state()
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)  # atomic: a crash mid-save never leaves a truncated checkpoint
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    return torch.load(Path(path), map_location="cpu", weights_only=False)


def load_agent(path: str | Path) -> tuple[Agent, TrainConfig, dict[str, Any]]:
    """Rebuild the agent a checkpoint was trained with and load its weights."""
    ckpt = load_checkpoint(path)
    cfg = TrainConfig.model_validate(ckpt["config"])
    agent = Agent(cfg.agent, **ckpt.get("extra", {}).get("obs_dims", {}), memory=cfg.memory)
    agent.load_state_dict(ckpt["agent"])
    return agent, cfg, ckpt
