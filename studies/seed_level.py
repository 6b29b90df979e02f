"""The paper tables' paired comparisons with intervals over training seeds as well as episodes.

`scorecard reproduce` keeps every cell's per-episode records under <out>/records/<table>/. For
every table there with at least two seeds, and every pair of columns the table compares, this
writes the pooled paired difference (episodes of all seeds, seed s against seed s, Student-t)
beside the stratified bootstrap over seeds and episodes (src/scorecard/trainer/stats.py) and each seed's own
difference: what three seeds say about a fourth.

    .venv/bin/python studies/seed_level.py results/memory_signal
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

METRICS = ("success", "human_collisions")


def _slug(label: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in label).strip("_")


def _records(folder: Path, label: str) -> dict[int, list[dict[str, Any]]]:
    out = {}
    for path in sorted(folder.glob(f"{_slug(label)}-seed*.json")):
        out[int(path.stem.rsplit("seed", 1)[1])] = json.loads(path.read_text())["records"]
    return out


def _interval(row: dict[str, Any], scale: float) -> str:
    lo, hi = row["diff_ci95"]
    return f"{row['diff_mean'] * scale:+.2f} [{lo * scale:+.2f}, {hi * scale:+.2f}]"


def seed_level_tables(results: Path) -> tuple[str, list[dict[str, Any]]]:
    from scorecard.simulator.metrics import paired_difference
    from scorecard.studies.reproduce import TABLES
    from scorecard.trainer.evaluate import episode_records, seed_matched_records
    from scorecard.trainer.stats import seed_level_difference

    rows: list[dict[str, Any]] = []
    for table in TABLES:
        folder = results / "records" / table.name
        if not folder.is_dir():
            continue
        for first, second in table.paired():
            a, b = _records(folder, first), _records(folder, second)
            seeds = sorted(a.keys() & b.keys())
            if len(seeds) < 2:
                continue
            for key in METRICS:
                pooled = paired_difference(
                    seed_matched_records({s: a[s] for s in seeds}), seed_matched_records({s: b[s] for s in seeds}), key
                )
                level = seed_level_difference(
                    {s: episode_records(a[s]) for s in seeds}, {s: episode_records(b[s]) for s in seeds}, key
                )
                rows.append(
                    {
                        "table": table.name,
                        "comparison": f"{first} minus {second}",
                        "metric": key,
                        "seeds": seeds,
                        "episodes": level["episodes"],
                        "pooled": pooled,
                        "seed_level": level,
                    }
                )
    lines = [
        "| table | comparison | metric | seeds x episodes | pooled episodes [95% t CI] | "
        "over seeds and episodes [95% CI] | per seed |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        scale = 100.0 if r["metric"] == "success" else 1.0
        p, s = r["pooled"], r["seed_level"]
        per = ", ".join(f"{x['diff_mean'] * scale:+.2f}" for x in s["per_seed"])
        lines.append(
            f"| {r['table']} | {r['comparison']} | {r['metric']} | {len(r['seeds'])} x {r['episodes']} | "
            f"{_interval(p, scale)} | {_interval(s, scale)} | {per} |"
        )
    return "\n".join(lines) + "\n", rows


def main(
    results: Path = typer.Argument(
        ..., exists=True, file_okay=False, help="A `scorecard reproduce` output folder with records/."
    ),
) -> None:
    """Write <results>/seed_level.md and .json."""
    table, rows = seed_level_tables(results)
    head = (
        f"# `studies/seed_level.py {results.as_posix()}`\n\nSuccess in SR points, human collisions per "
        "episode; memory seed s against control seed s on the same episodes.\n\n"
    )
    (results / "seed_level.md").write_text(head + table)
    (results / "seed_level.json").write_text(json.dumps(rows, indent=1))
    typer.echo(head + table)


if __name__ == "__main__":
    typer.run(main)
