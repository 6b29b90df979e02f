"""studies/map_revisits.py --from-json: the committed tables come again from the committed
results, playing nothing; a file that lacks a job asked for, or whose summary is not its
records', is refused by name."""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESULT = ROOT / "results" / "map_revisits" / "map_revisits"
SCRIPT = ROOT / "studies" / "map_revisits.py"


def rebuild(source: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            sys.executable,
            str(SCRIPT),
            "--seeds",
            "1,2",
            "--neighbours",
            "--from-json",
            str(source),
            "--out",
            str(out),
            *extra,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
    )


def test_the_committed_tables_are_the_committed_results(tmp_path: Path) -> None:
    done = rebuild(RESULT.with_suffix(".json.gz"), tmp_path / "again")
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "again.md").read_text() == RESULT.with_suffix(".md").read_text()
    committed = json.loads(gzip.decompress(RESULT.with_suffix(".json.gz").read_bytes()))
    again = json.loads(gzip.decompress((tmp_path / "again.json.gz").read_bytes()))
    assert again["paired"] == committed["paired"] and again["results"] == committed["results"]
    assert again["played"] == 0 and again["command"].endswith(f"--out {tmp_path / 'again'}")


def test_a_missing_job_or_an_edited_summary_is_refused(tmp_path: Path) -> None:
    done = rebuild(RESULT.with_suffix(".json.gz"), tmp_path / "x", "--sets", "ood,id,nocrowd")
    assert done.returncode != 0 and "lacks 16 of the jobs asked for" in done.stderr and "nocrowd" in done.stderr
    data = json.loads(gzip.decompress(RESULT.with_suffix(".json.gz").read_bytes()))
    label = "pool maps | seed 2 | id | control"
    data["results"][label]["summary"]["success"]["mean"] += 0.01
    edited = tmp_path / "edited.json.gz"
    edited.write_bytes(gzip.compress(json.dumps(data).encode()))
    done = rebuild(edited, tmp_path / "y")
    assert done.returncode != 0 and f"{label}: its summary's success" in done.stderr
    assert not (tmp_path / "y.md").exists()
