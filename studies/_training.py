"""Trainings a study needs before it can evaluate: run the missing ones, a few at a time."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path


def train_missing(runs: list[tuple[list[str], str | Path, Path]], jobs: int) -> None:
    """Run each (command, checkpoint it writes, log) whose checkpoint is missing, `jobs` side by
    side; `command` starts with a console script of this interpreter's environment."""
    todo = [(cmd, log) for cmd, ckpt, log in runs if not Path(ckpt).exists()]
    running: list[subprocess.Popen] = []
    bin_dir = Path(sys.executable).parent
    for cmd, log in todo:
        while len(running) >= jobs:
            running = [p for p in running if p.poll() is None]
            time.sleep(5)
        log.parent.mkdir(parents=True, exist_ok=True)
        print(f"training: {' '.join(cmd)} (log {log})", flush=True)
        running.append(
            subprocess.Popen([str(bin_dir / cmd[0]), *cmd[1:]], stdout=log.open("w"), stderr=subprocess.STDOUT)
        )
    failed = [p for p in running if p.wait() != 0]
    if failed:
        raise SystemExit(f"{len(failed)} training(s) failed; see the logs above")
