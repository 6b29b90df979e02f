"""RESULTS.md cites only files in the tree: every path it names under the repository's folders
exists, but for placeholders (`results/<study>/`, `seedS`) and the runs that are not shipped
(`runs/`)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PATH = re.compile(r"\b((?:results|checkpoints|models|configs|studies|docs|benchmarks|src|scripts|tests)/[\w./<>{}*-]*)")
PLACEHOLDER = re.compile(r"[<>{}*]|seedS\b")


def cited(text: str) -> set[str]:
    return {m.group(1).rstrip(".") for m in PATH.finditer(text) if not PLACEHOLDER.search(m.group(1))}


def test_the_pattern_finds_paths_and_skips_placeholders() -> None:
    text = (
        "see [a](results/memory/table2.md), `checkpoints/memory/seed1/model.pt`. Every study under "
        "`results/<study>/`, `checkpoints/memory_signal/seedS`, runs/map_repeat/x"
    )
    assert cited(text) == {"results/memory/table2.md", "checkpoints/memory/seed1/model.pt"}


def test_every_path_in_results_md_exists() -> None:
    paths = cited((ROOT / "RESULTS.md").read_text())
    missing = sorted(p for p in paths if not (ROOT / p).exists())
    assert len(paths) > 20 and not missing, missing
