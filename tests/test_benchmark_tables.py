"""BENCHMARKS.md holds no figure typed by hand: each of its tables is a block that
benchmarks/benchmark_tables.py renders from a raw file under benchmarks/results/, and the printed outputs
committed beside the raw files are what their scripts print from them."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
sys.path.insert(0, str(ROOT / "benchmarks"))

import benchmark_tables as tables  # noqa: E402
import env_limit_bench  # noqa: E402
import fleet_scale  # noqa: E402
import shard_bench  # noqa: E402
import simulator_bench  # noqa: E402

PAGE = (ROOT / "BENCHMARKS.md").read_text()


def test_every_block_matches_its_raw_files() -> None:
    found = tables.blocks(PAGE)
    names = sorted(name for name, _ in found)
    assert names == sorted(tables.TABLES), "a table of benchmark_tables.py missing from the page, or there twice"
    stale = [name for name, body in found if body != tables.render(name)]
    assert not stale, f"out of date (python benchmarks/benchmark_tables.py writes them): {stale}"


def test_a_changed_figure_is_caught() -> None:
    name, body = tables.blocks(PAGE)[0]
    figure = re.search(r"\d[\d,.]*", body.split("\n\n", 1)[1]).group(0)
    edited = PAGE.replace(body, body.replace(figure, figure + "1", 1), 1)
    assert [n for n, b in tables.blocks(edited) if b != tables.render(n)] == [name]


def test_every_table_on_the_page_is_a_block() -> None:
    outside = tables.BLOCK.sub("", PAGE)
    rows = [line for line in outside.splitlines() if line.startswith("|")]
    assert not rows, f"tables typed into BENCHMARKS.md: {rows[:3]}"


def test_every_linked_result_file_exists() -> None:
    links = re.findall(r"\]\(([^)#]+)\)", PAGE)
    missing = [link for link in links if not link.startswith("http") and not (ROOT / link).exists()]
    assert links and not missing, missing


def test_an_unknown_block_is_named() -> None:
    with pytest.raises(KeyError, match="'nope'"):
        tables.render("nope")


def _raw(name: str) -> dict:
    return json.loads((RESULTS / name).read_text())


@pytest.mark.parametrize("name", ["simulator_bench", "simulator_prefetch"])
def test_simulator_printed_output_is_its_raw_file(name: str) -> None:
    data = _raw(f"{name}.json")
    scenarios = data.get("scenarios") or list(data["runs"]["current"][0])
    text = simulator_bench.report(data["runs"], scenarios, data["ref"])
    assert (RESULTS / f"{name}.md").read_text() == text + "\n"


def test_other_printed_outputs_are_their_raw_files() -> None:
    assert (RESULTS / "env_limit.md").read_text() == env_limit_bench.table(_raw("env_limit.json")) + "\n"
    assert (RESULTS / "shard_bench.md").read_text() == shard_bench.report(_raw("shard_bench.json"))
    assert (RESULTS / "fleet_scale.md").read_text() == fleet_scale.summary(_raw("fleet_scale.json")) + "\n"
