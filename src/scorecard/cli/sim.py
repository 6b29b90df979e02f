"""`scorecard sim ...`: episode sets, rendering and the scripted baselines of the simulator.

The simulator (pymunk, gymnasium, numba) is imported inside each command, so that mounting this
group costs `scorecard --help` nothing.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from scorecard.cli.options import Baseline, EpisodeSet
from scorecard.cli.progress import ProgressFlag, episode_bar

app = typer.Typer(help="Crowd navigation simulator: episode sets, rendering, scripted baselines.", no_args_is_help=True)


@app.command()
def episodes(
    out: Path = typer.Option(Path("episodes"), help="Output folder."),
    n: int = typer.Option(200, min=1, help="Episodes per set."),
    seed: int = typer.Option(0, help="Seed of the sets."),
    sets: str = typer.Option("id,ood,nocrowd", help="Comma-separated set names."),
    progress: bool = ProgressFlag,
) -> None:
    """Generate the fixed evaluation sets as JSON files (OUT/<set>_<n>_s<seed>.json)."""
    from scorecard.simulator.config import SimConfig
    from scorecard.simulator.episodes import generate_set, save_episodes

    cfg = SimConfig()
    for name in sets.split(","):
        with episode_bar(f"{name} set", n, progress) as on_episode:
            drawn = generate_set(name, n, seed, cfg, on_episode=on_episode)
        typer.echo(f"wrote {save_episodes(out / f'{name}_{n}_s{seed}.json', drawn, cfg, name)}")


@app.command()
def render(
    out: Path = typer.Option(Path("episode.gif"), help="GIF (or MP4, with ffmpeg) to write."),
    set_name: EpisodeSet = typer.Option("id", help="Episode set."),
    index: int = typer.Option(0, min=0, help="Episode of the set."),
    policy: Baseline = typer.Option("avoider", help="Scripted baseline that plays it."),
    max_steps: int = typer.Option(300, min=1, help="Decisions at most."),
    fps: int = typer.Option(6, min=1, help="Frames per second of the animation."),
) -> None:
    """Play one episode of a set with a scripted baseline and write it to GIF (or MP4 with ffmpeg)."""
    import dataclasses

    import numpy as np

    from scorecard.simulator.baselines import BASELINES
    from scorecard.simulator.episodes import get_episode_set
    from scorecard.simulator.render import render_world, write_animation
    from scorecard.simulator.vector_env import make_vector_env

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
def baselines(
    set_name: EpisodeSet = typer.Option("id", help="Episode set."),
    n: int = typer.Option(100, min=1, help="First N episodes of the set."),
    num_envs: int = typer.Option(16, min=1, help="Parallel worlds."),
    seed: int = typer.Option(0, help="Seed of the set."),
    out: Path | None = typer.Option(None, help="Also write the summaries to this JSON file."),
    threads: int = typer.Option(1, min=1, help="Kernel threads; more than 1 only pays on an idle machine."),
    policies: str = typer.Option("", help="Comma-separated subset of the baselines (default: all)."),
    records_dir: Path | None = typer.Option(
        None, help="Also write <dir>/<policy>.json with the per-episode records (for `scorecard compare`)."
    ),
    progress: bool = ProgressFlag,
) -> None:
    """Evaluate the scripted baselines on a set; print SR/SPL/SCT/collisions with 95% CIs."""
    from scorecard.simulator.baselines import BASELINES
    from scorecard.simulator.episodes import get_episode_set
    from scorecard.simulator.kernels import set_threads
    from scorecard.simulator.metrics import aggregate, format_table, outcomes
    from scorecard.simulator.vector_env import run_episodes

    chosen = [p.strip() for p in policies.split(",") if p.strip()] or list(BASELINES)
    unknown = sorted(set(chosen) - set(BASELINES))
    if unknown:
        raise typer.BadParameter(
            f"unknown baselines {unknown}; expected some of {sorted(BASELINES)}", param_hint="--policies"
        )
    set_threads(threads)
    eps = get_episode_set(set_name, n, seed)
    results = {}
    with episode_bar(f"baselines@{set_name}", n * len(chosen), progress) as on_episode:
        for name in chosen:
            cls = BASELINES[name]
            recs = run_episodes(cls(), eps, num_envs, on_episode=on_episode)
            results[f"{name}@{set_name}"] = aggregate(recs)
            if records_dir is not None:  # the same layout as `scorecard eval`'s <set>.json
                records_dir.mkdir(parents=True, exist_ok=True)
                payload = {
                    "policy": name,
                    "episode_set": set_name,
                    "episodes": n,
                    "seed": seed,
                    "summary": results[f"{name}@{set_name}"],
                    "outcomes": outcomes(recs),
                    "records": [r.to_dict() for r in recs],
                }
                (records_dir / f"{name}.json").write_text(json.dumps(payload, indent=1, default=str))
    typer.echo(format_table(results))
    if out:
        out.write_text(json.dumps(results, indent=1, default=str))
