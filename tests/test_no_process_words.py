"""No product file names a work session or an issue number: the docs, code, strings, config
headers and the captions the code writes say what is true now, not when or why it was done."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# A work session by number (a range, a hyphen, any case) or an issue by number (with or without #);
# the examples below are written in parts so that this file holds none.
PROCESS_WORDS = re.compile(r"\b(sessions?[\s-]+\d+|issues?\s+#?\d+)", re.IGNORECASE)


def tracked_text_files() -> list[Path]:
    """Every file git tracks that exists and reads as UTF-8 text (weights and images do not)."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: no tracked files to read")
    files = []
    for name in out.stdout.decode().split("\0"):
        path = ROOT / name
        if not name or not path.is_file():
            continue
        try:
            path.read_bytes().decode("utf-8")
        except UnicodeDecodeError:
            continue
        files.append(path)
    return files


def hits(text: str) -> list[str]:
    return [m.group(0) for m in PROCESS_WORDS.finditer(text)]


S, ISS = "sess" + "ion", "iss" + "ue"


@pytest.mark.parametrize(
    "text",
    [
        f"{S} 7",
        f"{S.title()} 8, {ISS} 4:",
        f"{S}s 10-11",
        f"the {S}-11 control",
        f"{ISS} 5",
        f"{ISS} #4",
        f"{ISS.upper()} 12",
        f"{ISS}s 4 and 5",
        f"({S} 12)",
    ],
)
def test_the_pattern_catches_process_words(text: str):
    assert hits(text), text


@pytest.mark.parametrize(
    "text",
    [
        "a memory session of 8 agents",
        "the HTTP session",
        "an issue with",
        "sessionless",
        "tissue 5",
        "issues",
        "GitHub issues page",
    ],
)
def test_the_pattern_leaves_ordinary_words(text: str):
    assert not hits(text), text


def test_the_scan_reads_every_tracked_product_file():
    names = {p.relative_to(ROOT).as_posix() for p in tracked_text_files()}
    for expected in (
        "README.md",
        "RESULTS.md",
        "BENCHMARKS.md",
        "src/scorecard/trainer/config.py",
        "src/scorecard/studies/reproduce.py",
        "configs/memory.yaml",
        "docs/service.md",
        "models/navigator/README.md",
    ):
        assert expected in names, expected


def test_no_tracked_file_names_a_session_or_an_issue():
    found = []
    for path in tracked_text_files():
        for number, line in enumerate(path.read_text().splitlines(), 1):
            for hit in hits(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {hit!r}")
    assert not found, "process words in product files:\n" + "\n".join(found)


def test_reproduce_captions_name_no_issue():
    from scorecard.studies.reproduce import TABLES

    for table in TABLES:
        for text in (table.title, table.paper, *(c.label for c in table.columns)):
            assert not hits(text), (table.name, text)
