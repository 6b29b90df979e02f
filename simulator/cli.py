"""`scorecard sim ...` commands: episodes, render, baselines, bench."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import typer

app = typer.Typer(help="Crowd navigation simulator.", no_args_is_help=True)


@app.command()
def episodes(out: Path = typer.Option(Path("episodes"), help="output folder"), n: int = 200, seed: int = 0,
             sets: str = "id,ood,nocrowd") -> None:
    """Generate the fixed evaluation sets as JSON files."""
    from .config import SimConfig
    from .episodes import generate_set, save_episodes

    cfg = SimConfig()
    for name in sets.split(","):
        p = save_episodes(out / f"{name}_{n}_s{seed}.json", generate_set(name, n, seed, cfg), cfg, name)
        typer.echo(f"wrote {p}")


@app.command()
def render(out: Path = Path("episode.gif"), set_name: str = "id", index: int = 0, policy: str = "avoider",
           max_steps: int = 300, fps: int = 6) -> None:
    """Play one episode of a set with a scripted baseline and write it to GIF (or MP4 with ffmpeg)."""
    from .baselines import BASELINES
    from .episodes import get_episode_set
    from .render import render_world, write_animation
    from .vector_env import make_vector_env

    ep = get_episode_set(set_name, index + 1)[index]
    env = make_vector_env(1, episodes=[ep])
    obs, _ = env.reset()
    pol = BASELINES[policy]()
    frames, trail = [], [env.world.pos[0].copy()]
    for _ in range(max_steps):
        frames.append(render_world(env.world, 0, np.asarray(trail)))
        obs, _, term, trunc, info = env.step(pol(obs, env))
        trail.append(env.world.pos[0].copy())
        if term[0] or trunc[0]:
            break
    for record in env.records:
        typer.echo(json.dumps(dataclasses.asdict(record), default=str))
    typer.echo(f"wrote {write_animation(frames, out, fps)}")


@app.command()
def baselines(set_name: str = "id", n: int = 100, num_envs: int = 16, seed: int = 0, out: Path | None = None,
              threads: int = typer.Option(1, min=1, help="kernel threads; more than 1 only pays on an idle machine"),
              policies: str = typer.Option("", help="comma-separated subset of the baselines (default: all)"),
              records_dir: Path | None = typer.Option(None, help="also write <dir>/<policy>.json with the "
                                                      "per-episode records (for `scorecard compare`)")) -> None:
    """Evaluate the scripted baselines on a set; print SR/SPL/SCT/collisions with 95% CIs."""
    from .baselines import BASELINES
    from .episodes import get_episode_set
    from .kernels import set_threads
    from .metrics import aggregate, format_table, outcomes
    from .vector_env import run_episodes

    chosen = [p.strip() for p in policies.split(",") if p.strip()] or list(BASELINES)
    unknown = sorted(set(chosen) - set(BASELINES))
    if unknown:
        raise typer.BadParameter(f"unknown baselines {unknown}; expected some of {sorted(BASELINES)}",
                                 param_hint="--policies")
    set_threads(threads)
    eps = get_episode_set(set_name, n, seed)
    results = {}
    for name in chosen:
        cls = BASELINES[name]
        recs = run_episodes(cls(), eps, num_envs)
        results[f"{name}@{set_name}"] = aggregate(recs)
        if records_dir is not None:  # the same layout as `scorecard eval`'s <set>.json
            records_dir.mkdir(parents=True, exist_ok=True)
            payload = {"policy": name, "episode_set": set_name, "episodes": n, "seed": seed,
                       "summary": results[f"{name}@{set_name}"], "outcomes": outcomes(recs),
                       "records": [r.to_dict() for r in recs]}
            (records_dir / f"{name}.json").write_text(json.dumps(payload, indent=1, default=str))
    typer.echo(format_table(results))
    if out:
        out.write_text(json.dumps(results, indent=1, default=str))

