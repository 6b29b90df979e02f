"""`scorecard demo`: a buffer of a memory agent's real scorecards, then the console's address."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_demo_fills_a_buffer_from_episodes_and_ends_on_the_console_address():
    out = subprocess.run(
        [sys.executable, "-m", "scorecard.cli.main", "demo", "--episodes", "4", "--no-wait"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    text = out.stdout
    stored = int(re.search(r"stored (\d+) scorecards with their scenes", text).group(1))
    assert stored > 0 and "curator relabelled entry" in text
    last = [line for line in text.strip().splitlines() if line.strip()][-2:]
    assert re.search(r"curator console.*http://127\.0\.0\.1:\d+/ui/", last[0]) and "curator key" in last[1]
