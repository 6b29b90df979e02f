"""A fleet's learning curve without gradient steps, and its report: success and human
collisions against the episode index, per arm (shared buffer, own buffers, no online memory),
with 95% intervals, the arms' paired differences over all episodes, as JSON, markdown and PNG.

The episode index is the episode's position in the set: with N robots, robot i plays episodes
i, i + N, ... in that order, so a block of N * k episodes is k episodes of every robot.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

ARM_LABELS = {"shared": "shared buffer", "own": "own buffers", "none": "no online memory"}
CURVE_METRICS = ("success", "human_collisions")
PAIRED_METRICS = ("success", "human_collisions", "spl")
PAIRS = (("shared", "own"), ("shared", "none"), ("own", "none"))


def learning_curve(records: list[dict[str, Any]], block: int) -> list[dict[str, Any]]:
    """Per block of `block` episodes (in set order): the first and last index, n, the success
    rate with a Wilson 95% interval and the mean human collisions with a Student-t one."""
    from scorecard.trainer.envs import t_interval, wilson

    if block < 1:
        raise ValueError(f"block must be at least 1 episode, got {block}")
    points = []
    for first in range(0, len(records), block):
        part = records[first : first + block]
        wins = sum(bool(r["success"]) for r in part)
        hc = np.array([float(r["human_collisions"]) for r in part])
        points.append(
            {
                "first": first,
                "last": first + len(part) - 1,
                "n": len(part),
                "success": {"mean": wins / len(part), "ci95": wilson(wins, len(part))},
                "human_collisions": {"mean": float(hc.mean()), "ci95": t_interval(hc)},
            }
        )
    return points


def paired_rows(arms: dict[str, list[dict[str, Any]]]) -> dict[str, list[dict[str, Any]]]:
    """`a - b` per episode with a paired t 95% interval, for each pair of arms that both ran."""
    from scorecard.trainer.envs import paired_difference
    from scorecard.trainer.evaluate import episode_records

    out = {}
    for a, b in PAIRS:
        if a in arms and b in arms:
            ra, rb = episode_records(arms[a]), episode_records(arms[b])
            out[f"{a}-{b}"] = [paired_difference(ra, rb, key) for key in PAIRED_METRICS]
    return out


def load_payload(path: str | Path) -> dict[str, Any]:
    """A saved comparison: fleet_compare.json, or the same gzipped (.json.gz)."""
    import gzip
    import json

    path = Path(path)
    raw = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
    payload = json.loads(raw)
    if not {"setup", "episode_ids", "records"} <= set(payload):
        raise ValueError(f"{path} is not a saved fleet comparison (no setup, episode_ids, records)")
    return payload


# Set-up fields that runs must share to be pooled: the same episodes, robots and arms.
_POOLED_ALIKE = ("robots", "episodes", "episode_set", "envs", "buffer_mode", "labels", "control", "block", "arms")


def pool_payloads(payloads: list[dict[str, Any]], sources: list[str]) -> dict[str, Any]:
    """Several comparisons on the same episodes (one per checkpoint, e.g. per seed) as one: the
    paired differences over every (run, episode) pair, the curve per block of the set with every
    run's episodes of that block, and the arms' summaries over all of them."""
    from scorecard.trainer.evaluate import markdown_table, summarize

    if len(payloads) < 2:
        raise ValueError("pooling needs at least two saved comparisons")
    first = payloads[0]
    for src, p in zip(sources[1:], payloads[1:]):
        if p["episode_ids"] != first["episode_ids"]:
            raise ValueError(f"{src} played other episodes than {sources[0]}")
        differ = [k for k in _POOLED_ALIKE if p["setup"].get(k) != first["setup"].get(k)]
        if differ:
            raise ValueError(f"{src} differs from {sources[0]} in {', '.join(differ)}")
    runs, arms = len(payloads), first["setup"]["arms"]
    n = len(first["episode_ids"])
    # Ids prefixed with the run keep each pair within its run; ordered by set position, then
    # run, a block of the curve holds the same positions of every run.
    records = {
        arm: [
            dict(p["records"][arm][i], episode_id=f"{r}:{p['records'][arm][i]['episode_id']}")
            for i in range(n)
            for r, p in enumerate(payloads)
        ]
        for arm in arms
    }
    block = first["setup"]["block"]
    curve = {}
    for arm, recs in records.items():
        points = learning_curve(recs, block * runs)
        for point in points:  # back to positions in the set
            point["first"], point["last"] = point["first"] // runs, point["last"] // runs
        curve[arm] = points
    summaries = {ARM_LABELS[a]: summarize(r) for a, r in records.items()}
    setup = dict(
        first["setup"], checkpoint=", ".join(p["setup"]["checkpoint"] for p in payloads), runs=runs, sources=sources
    )
    return {
        "setup": setup,
        "episode_ids": first["episode_ids"],
        "summary": summaries,
        "table": markdown_table(summaries),
        "curve": curve,
        "paired": paired_rows(records),
        "records": records,
    }


def _cell(point: dict[str, Any], key: str) -> str:
    scale = 100.0 if key == "success" else 1.0
    lo, hi = point[key]["ci95"]
    return f"{point[key]['mean'] * scale:.1f} [{lo * scale:.1f}, {hi * scale:.1f}]"


def curve_markdown(curves: dict[str, list[dict[str, Any]]]) -> str:
    """One row per block, one column per arm and metric: "mean [95% CI]" (SR in %)."""
    arms = list(curves)
    head = " | ".join(
        f"{'SR (%)' if k == 'success' else '#HC'} {ARM_LABELS.get(a, a)}" for k in CURVE_METRICS for a in arms
    )
    lines = [f"| episodes | n | {head} |", "|---|---|" + "---|" * (len(arms) * len(CURVE_METRICS))]
    for i, point in enumerate(curves[arms[0]]):
        cells = [_cell(curves[a][i], k) for k in CURVE_METRICS for a in arms]
        lines.append(f"| {point['first']}-{point['last']} | {point['n']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def report_markdown(payload: dict[str, Any]) -> str:
    """The whole comparison as markdown: set-up, summary table, curve, paired differences."""
    from scorecard.trainer.envs import format_paired

    s = payload["setup"]
    pooled = (
        f" Pooled over {s['runs']} runs (every run's episodes of a block together; pairs "
        f"within a run): {', '.join(s['sources'])}."
        if "runs" in s
        else ""
    )
    text = [
        f"Fleet of {s['robots']} robots, `{s['checkpoint']}`, {s['episodes']} `{s['episode_set']}` "
        f"episodes (the same list in every arm), {s['envs']} worlds per robot, buffer mode "
        f"`{s['buffer_mode']}`, labels `{s['labels']}`, control `{s['control']}`; "
        f"memory over {s['memory_kind']}. Blocks of {s['block']} episodes.{pooled}",
        "",
        payload["table"],
        "Learning curve (no gradient step; episode index = position in the set):",
        "",
        curve_markdown(payload["curve"]),
    ]
    for pair, rows in payload["paired"].items():
        a, b = pair.split("-")
        text += [f"Paired, {ARM_LABELS[a]} - {ARM_LABELS[b]}, over all episodes:", "", format_paired(rows, a, b), ""]
    return "\n".join(text)


def plot_curves(curves: dict[str, list[dict[str, Any]]], out: str | Path, title: str = "") -> Path:
    """Success and human collisions against the episode index, one line per arm with its
    95% interval as a band (matplotlib, headless)."""
    from scorecard.trainer.plots import headless_pyplot, save_figure

    plt = headless_pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key in zip(axes, CURVE_METRICS):
        scale = 100.0 if key == "success" else 1.0
        for arm, points in curves.items():
            x = [(p["first"] + p["last"]) / 2 for p in points]
            y = np.array([p[key]["mean"] for p in points]) * scale
            lo = np.array([p[key]["ci95"][0] for p in points]) * scale
            hi = np.array([p[key]["ci95"][1] for p in points]) * scale
            ax.plot(x, y, marker="o", label=ARM_LABELS.get(arm, arm))
            ax.fill_between(x, lo, hi, alpha=0.15)
        ax.set_xlabel("episode index (position in the set)")
        ax.set_ylabel("success rate (%)" if key == "success" else "human collisions per episode")
        ax.grid(alpha=0.3)
    axes[0].legend()
    if title:
        fig.suptitle(title)
    return save_figure(fig, out, dpi=110)


def write_report(payload: dict[str, Any], out_dir: str | Path, name: str = "fleet_compare") -> dict[str, Path]:
    """NAME.json (everything, per-episode records included), NAME.md and NAME.png."""
    from scorecard.trainer.evaluate import write_results

    out = Path(out_dir)
    paths = {"json": out / f"{name}.json", "md": out / f"{name}.md", "png": out / f"{name}.png"}
    write_results(out, name, payload, report_markdown(payload))
    s = payload["setup"]
    plot_curves(
        payload["curve"],
        paths["png"],
        title=f"{s['robots']} robots, {s['episodes']} {s['episode_set']} episodes, no gradient step",
    )
    return paths
