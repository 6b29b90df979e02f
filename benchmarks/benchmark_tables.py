"""The tables of BENCHMARKS.md, rendered from the raw files the benchmarks wrote (benchmarks/results/).

Each table sits in BENCHMARKS.md between `<!-- table NAME -->` and `<!-- end table -->`; NAME is a
key of TABLES below, which names the raw files the table reads. No figure on that page is typed
by hand: this script writes every block again, and `--check` (tests/test_benchmark_tables.py)
fails where a block differs from what its raw files give.

    .venv/bin/python benchmarks/benchmark_tables.py            # rewrite the blocks of BENCHMARKS.md
    .venv/bin/python benchmarks/benchmark_tables.py --check    # exit 1 naming the blocks that are out of date
"""

from __future__ import annotations

import argparse
import json
import math
import re
import statistics
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PAGE = ROOT / "BENCHMARKS.md"
RESULTS = "benchmarks/results"
sys.path.insert(0, str(HERE))

import fleet_scale  # noqa: E402  (benchmarks/: their own formatting of their raw files)
import memory_training_bench  # noqa: E402
import shard_bench  # noqa: E402
from simulator_bench import _fmt_share, _without_options  # noqa: E402

BLOCK = re.compile(r"(<!-- table (\S+) -->\n)(.*?)(<!-- end table -->)", re.DOTALL)


def load(name: str) -> dict[str, Any]:
    return json.loads((ROOT / RESULTS / name).read_text())


def _med(values: list[float]) -> float:
    return float(statistics.median(values))


def _sps(value: float) -> str:
    return f"{value:,.0f}"


def _range(e: dict[str, Any], key: str, fmt: str = ",.0f") -> str:
    return f"{format(e[f'{key}_median'], fmt)} ({format(e[f'{key}_min'], fmt)}-{format(e[f'{key}_max'], fmt)})"


def _scenario(name: str) -> str:
    """ "16 | random-29 warm" as a table cell: "16 worlds, random-29 warm"."""
    worlds, rest = name.split(" | ")
    return f"{worlds} worlds, {rest}"


def capacity(data: dict[str, Any]) -> str:
    cap = data["fleet_capacity"]
    lines = [
        f"{data['cpu_count']} cores, 1-minute load {data['load_1min']:.1f}; one process, a buffer of "
        f"{cap['buffer_capacity']} entries ({cap['key_dim']}-d keys), robots at {cap['hz']:g} Hz storing "
        f"{cap['entries_per_episode']} entries per {cap['decisions_per_episode']}-decision episode",
        "",
        "| | |",
        "|---|---:|",
        f"| batch-1 queries/s | {cap['query_requests_per_s']:,.0f} |",
        f"| durable stores/s (one episode's entries) | {cap['store_requests_per_s']:,.0f} |",
        f"| robots one process serves | {cap['robots_per_process']:,.0f} |",
        "",
        "| load | robots | query p50 | query p99 | store p50 | store p99 |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for load_, row in cap["latency_at_load"].items():
        lines.append(
            f"| {load_} of capacity | {row['robots']:.0f} | {row['query_p50_ms']:.3g} ms | "
            f"{row['query_p99_ms']:.3g} ms | {row['store_p50_ms']:.3g} ms | {row['store_p99_ms']:.3g} ms |"
        )
    return "\n".join(lines)


def simulator(data: dict[str, Any]) -> str:
    """The current code's scenarios: steps/s (median over repeats), each option against the
    same scenario without it in the same repeat, the episode start, and where the time goes."""
    runs = data["runs"]["current"]
    scenarios = data.get("scenarios") or list(runs[0])  # earlier runs did not save the list
    lines = [
        f"{len(runs)} repeats of {data['steps']} steps, rho_max {data['rho_max']}, {data['threads']} "
        "kernel thread; medians over the repeats",
        "",
        "| scenario | steps/s | with the option / without, per repeat | episode start ms, median / p99 |",
        "|---|---:|---|---|",
    ]
    for scen in scenarios:
        base = _without_options(scen)
        ratio = (
            ", ".join(f"{run[scen]['steps_per_s'] / run[base]['steps_per_s']:.2f}x" for run in runs)
            if base != scen and base in runs[0]
            else "-"
        )
        start = _med([run[scen]["start_ms_median"] for run in runs])
        st = "-" if math.isnan(start) else f"{start:.1f} / {_med([run[scen]['start_ms_p99'] for run in runs]):.1f}"
        lines.append(
            f"| {_scenario(scen)} | {_sps(_med([run[scen]['steps_per_s'] for run in runs]))} | {ratio} | {st} |"
        )
    for scen in scenarios:
        if "prefetch_hits" in runs[0][scen]:
            lines += [
                "",
                f"{_scenario(scen)}, episode starts the helper prepared (of which it was still finishing) / "
                "computed by the env, per repeat: "
                + ", ".join(
                    f"{r[scen]['prefetch_hits']} ({r[scen].get('prefetch_waits', 0)}) / {r[scen]['prefetch_misses']}"
                    for r in runs
                ),
            ]
    lines += ["", "| scenario | time shares (median over repeats, stages of 2% or more) |", "|---|---|"]
    for scen in scenarios:
        shares = [run[scen]["shares"] for run in runs]
        lines.append(f"| {_scenario(scen)} | {_fmt_share({k: _med([s[k] for s in shares]) for k in shares[0]})} |")
    return "\n".join(lines)


def env_limit(data: dict[str, Any]) -> str:
    """The current simulator's variants, each against the current default in the same repeat."""
    runs = {k: v for k, v in data["runs"].items() if k.startswith("current")}
    lines = ["| simulator | steps/s per repeat | median | / current, per repeat |", "|---|---|---:|---|"]
    for name, values in runs.items():
        ratio = "-" if name == "current" else ", ".join(f"{v / c:.2f}x" for v, c in zip(values, runs["current"]))
        lines.append(f"| {name} | {', '.join(_sps(v) for v in values)} | {_sps(_med(values))} | {ratio} |")
    return "\n".join(lines)


def _env_rows(data: dict[str, Any]) -> list[float]:
    return [r["env_sps"] for r in data["results"] if "env_sps" in r]


def _row(data: dict[str, Any], collector: str) -> dict[str, Any]:
    return next(r for r in data["results"] if r.get("collector") == collector and "total_sps" in r)


def trainer_pair(runs: dict[str, dict[str, Any]], columns: tuple[str, ...]) -> str:
    """Two single trainer_bench runs, a row each: the environment alone (first and last) and the
    rollout / update / total steps/s of each collector in `columns` (inline, pipeline)."""
    names = {"inline": "inline", "pipeline": "pipelined"}
    head = " | ".join(f"{names[c]}: rollout / update / total steps/s" for c in columns)
    lines = [f"| run | environment alone, first / last | {head} |", "|---|---:|" + "---:|" * len(columns)]
    for label, data in runs.items():
        env = _env_rows(data)
        cells = [
            " / ".join(_sps(_row(data, c)[k]) for k in ("rollout_sps", "update_sps", "total_sps")) for c in columns
        ]
        lines.append(f"| {label} | {_sps(env[0])} / {_sps(env[-1])} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def trainer_summary(data: dict[str, Any], target: float) -> str:
    """trainer_bench's summary over repeats, and which rows reach `target` of the environment alone."""
    lines = [
        f"{data['args']['repeats']} repeats of the order {data['args']['order']}; medians (lowest-highest)",
        "",
        "| run | rollout | update | total steps/s | of the environment alone | compiled / eager, same repeat |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    met = []
    for e in data["summary"]:
        if "rollout_sps_median" not in e:
            lines.append(f"| {e['name']} | | | {_range(e, 'total_sps')} | 1 | |")
            continue
        vs = _range(e, "vs_eager", ".2f") if "vs_eager_median" in e else ""
        lines.append(
            f"| {e['name']} | {_sps(e['rollout_sps_median'])} | {_sps(e['update_sps_median'])} | "
            f"{_range(e, 'total_sps')} | {_range(e, 'of_env', '.2f')} | {vs} |"
        )
        if e["of_env_median"] >= target:
            met.append(f"{e['name']} ({e['of_env_median']:.2f}; lowest repeat {e['of_env_min']:.2f})")
    lines += [
        "",
        f"Target {target:g} of the environment alone, met in the median by: " + ("; ".join(met) if met else "none"),
    ]
    return "\n".join(lines)


def acting_forward(data: dict[str, Any]) -> str:
    e = data["summary"][0]
    return "\n".join(
        [
            f"| {e['name']} | ms per decision (median of {e['runs']} repeats) |",
            "|---|---:|",
            f"| eager (inference mode) | {e['forward_ms_eager']:.2f} |",
            f"| compiled (`run.compile_acting`) | {e['forward_ms_compiled']:.2f} ({e['compiled_over_eager']:.2f}x) |",
        ]
    )


def latency_workers(data: dict[str, Any], target: float) -> str:
    """Weak scaling of latency-bound Ray workers, and up to how many workers `target` of linear holds."""
    first = {r["name"]: r for r in reversed(data["results"]) if r.get("collector") == "ray"}
    lines = [
        f"{data['args']['repeats']} repeats; medians (lowest-highest); broadcast `ray.put` "
        f"{data['broadcast'][0]['put_s'] * 1e3:.1f} ms (1 actor)",
        "",
        "| workers | worlds | rollout steps/s | update steps/s | total steps/s | of linear |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    met, below = 0, False  # the most workers up to which every row holds the target
    for e in sorted(data["summary"], key=lambda e: first[e["name"]]["workers"]):
        r = first[e["name"]]
        lines.append(
            f"| {r['workers']} | {r['workers'] * r['worlds_per_worker']} | {_sps(e['rollout_sps_median'])} | "
            f"{_sps(e['update_sps_median'])} | {_range(e, 'total_sps')} | {_range(e, 'of_linear', '.2f')} |"
        )
        below = below or e["of_linear_median"] < target
        met = met if below else r["workers"]
    lines += ["", f"Target {target:g} of linear per added worker, met in the median up to {met} workers"]
    return "\n".join(lines)


def scaling(data: dict[str, Any]) -> str:
    """trainer_bench's scaling model (same JSON): what it assumes, then its rows."""
    m = data["scaling_model"]
    steps = m["worlds_per_worker"] * m["rollout_len"]
    collect_s = m.get("collect_s", steps / m["worker_rollout_sps"])  # as trainer_bench.scaling_model,
    at_cap = m.get("workers_at_cap", collect_s * m["learner_update_sps"] / steps)  # for runs that predate them
    measured_at = m.get("learner_measured_at_workers", 1)
    lines = [
        f"Each worker {m['worlds_per_worker']} worlds x {m['rollout_len']} steps at "
        f"{_sps(m['worker_rollout_sps'])} steps/s ({collect_s:.2f} s a rollout); the learner updates at "
        f"{_sps(m['learner_update_sps'])} steps/s (measured in the {measured_at}-worker row; the update is the "
        f"limit from {at_cap:.1f} workers); weights "
        f"{m['weight_bytes'] / 1e6:.2f} MB, `ray.put` {m['put_s'] * 1e3:.1f} ms + "
        f"{m['per_actor_receive_s'] * 1e3:.1f} ms per receiving actor; rollouts "
        f"{m['rollout_bytes_per_step'] / 1e3:.1f} kB per step over {m['link_gbps']:g} Gb/s links, "
        f"{m['workers_per_node']} workers per node; budget {m['budget_steps']:.0e} steps",
        "",
        "| workers | nodes | collect s | update s | broadcast s | transfer s | steps/s | of linear | limit "
        "| hours for the budget |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for r in m["rows"]:
        lines.append(
            f"| {r['workers']} | {r['nodes']} | {r['collect_s']:.2f} | {r['update_s']:.2f} | "
            f"{r['broadcast_s']:.3f} | {r['gather_s']:.2f} | {_sps(r['sps'])} | {r['of_linear']:.2f} | "
            f"{r['limit']} | {r['budget_hours']:.1f} |"
        )
    return "\n".join(lines)


# name -> (raw files it reads, renderer)
def memory_training(data: dict[str, Any]) -> str:
    """memory_training_bench's rows: medians, each repeat's ratio to inline and to the ref row."""
    first = next(iter(data["runs"].values()))[0]
    return (
        f"{data['repeats']} repeats of {len(first['seconds'])} timed iterations of "
        f"{first['steps_per_rollout']:,} steps, `{data['recipe']}`; medians over the repeats\n\n"
        + memory_training_bench.table(memory_training_bench.summarize(data["runs"]), data["ref"])
    )


TABLES: dict[str, tuple[tuple[str, ...], Callable[..., str]]] = {
    "memory_fleet_capacity": (("memory_fleet_capacity.json",), capacity),
    "shard_bench": (("shard_bench.json",), lambda d: shard_bench.report(d).strip()),
    "fleet_scale": (("fleet_scale.json",), fleet_scale.summary),
    "simulator_bench": (("simulator_bench.json",), simulator),
    "simulator_prefetch": (("simulator_prefetch.json",), simulator),
    "env_limit": (("env_limit.json",), env_limit),
    "trainer_goals": (
        ("trainer_goals_any.json", "trainer_goals_g16.json"),
        lambda a, b: trainer_pair({"goals at any cell (the default)": a, "`goals_per_map: 16`": b}, ("pipeline",)),
    ),
    "trainer_prefetch": (
        ("trainer_prefetch_off.json", "trainer_prefetch_on.json"),
        lambda a, b: trainer_pair({"`run.sim_prefetch` off (the default)": a, "on": b}, ("inline", "pipeline")),
    ),
    "trainer_ray": (("trainer_ray.json",), lambda d: trainer_summary(d, target=0.9)),
    "acting_forward": (("acting_forward.json",), acting_forward),
    "trainer_ray_scaling": (("trainer_ray.json",), scaling),
    "trainer_latency": (("trainer_latency.json",), lambda d: latency_workers(d, target=0.8)),
    "trainer_latency_scaling": (("trainer_latency.json",), scaling),
    "memory_training": (("memory_training.json",), memory_training),
}


def render(name: str) -> str:
    """Block NAME's text, from its raw files, with the line that names them."""
    if name not in TABLES:
        raise KeyError(
            f"BENCHMARKS.md has a block {name!r} that benchmarks/benchmark_tables.py does not know; "
            f"known: {sorted(TABLES)}"
        )
    files, fn = TABLES[name]
    raw = ", ".join(f"[{RESULTS}/{f}]({RESULTS}/{f})" for f in files)
    return f"{fn(*(load(f) for f in files))}\n\nRaw figures: {raw}.\n"


def blocks(text: str) -> list[tuple[str, str]]:
    """(name, text) of every block in the page."""
    return [(m.group(2), m.group(3)) for m in BLOCK.finditer(text)]


def rewrite(text: str) -> str:
    return BLOCK.sub(lambda m: m.group(1) + render(m.group(2)) + m.group(4), text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if a block is out of date")
    args = ap.parse_args()
    text = PAGE.read_text()
    stale = [name for name, body in blocks(text) if body != render(name)]
    if args.check:
        if stale:
            raise SystemExit(
                f"BENCHMARKS.md blocks out of date with their raw files: {stale} "
                "(python benchmarks/benchmark_tables.py writes them)"
            )
        return
    PAGE.write_text(rewrite(text))
    print(f"rewrote {len(stale)} of {len(blocks(text))} blocks: {stale}")


if __name__ == "__main__":
    main()
