"""`scorecard demo`, the memory demo: a local service filled with real scorecards from an agent's
episodes, queried, relabelled, inspected, then left open for the curator console.

The SDK, numpy and the agent are imported when the demo runs, so that mounting the command costs
`scorecard --help` nothing.
"""

from __future__ import annotations

import secrets
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from scorecard.cli.models import DEFAULT_MEMORY_AGENT, SITE_MEMORY_AGENT

if TYPE_CHECKING:
    from rich.console import Console

    from scorecard.client import MemoryClient

DEMO_BUFFER = "demo"
DEMO_AGENTS = 2

app = typer.Typer(help="The memory demo.")


@app.command("demo")
def demo(
    memory: Annotated[
        str,
        typer.Option(
            help="Memory address: 'serve' starts a local server; or http://host:port, embedded:PATH, memory://."
        ),
    ] = "serve",
    episodes: Annotated[int, typer.Option(min=1, help="Episodes the memory agent plays to fill the buffer.")] = 8,
    checkpoint: Annotated[Path, typer.Option(help="A memory agent's checkpoint.")] = DEFAULT_MEMORY_AGENT,
    wait: Annotated[bool, typer.Option(help="Keep the local service up for the console until Ctrl-C.")] = True,
    site: Annotated[
        bool,
        typer.Option(
            help="The site-memory demo instead: a fleet of 4 on a building with blind "
            "doors and glass, round by round, with its shared buffer and without "
            "memory; the per-round table, a PNG, and the console on the site's "
            "buffer."
        ),
    ] = False,
    site_checkpoint: Annotated[Path, typer.Option(help="The site-memory agent (with --site).")] = SITE_MEMORY_AGENT,
    rounds: Annotated[int, typer.Option(min=1, max=6, help="Rounds of the site demo's deployment.")] = 4,
    out: Annotated[Path, typer.Option(help="Where the site demo writes its PNG and table.")] = Path(
        "results/site_demo"
    ),
) -> None:
    """The main demo: start the memory service, fill a buffer with the scorecards of a memory agent's
    episodes (each with its scene), query it, relabel an entry, print stats, open the console."""
    try:
        if site:
            run_site_demo(memory, site_checkpoint, rounds, out, wait)
            return
        run_memory_demo(memory, episodes, checkpoint, wait)
    except FileNotFoundError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


def run_memory_demo(
    memory: str = "serve",
    episodes: int = 8,
    checkpoint: Path = DEFAULT_MEMORY_AGENT,
    wait: bool = True,
    console: Console | None = None,
) -> str | None:
    """Fill, query, relabel, print stats; with `memory="serve"` end on the console's address and
    (with `wait`) keep the service up until Ctrl-C. Returns that address (None without a server)."""
    from rich.console import Console

    from scorecard.client import MemoryClient

    console = console or Console()
    if not Path(checkpoint).exists():
        raise FileNotFoundError(
            f"the demo plays a memory agent's checkpoint, not found: {checkpoint} "
            "(run from the repository root, or pass --checkpoint)"
        )
    if memory != "serve":
        _exercise(MemoryClient(memory), episodes, checkpoint, console)
        return None
    with demo_service(console, "scorecard-demo-") as (url, admin, curator):
        _exercise(MemoryClient(url, api_key=admin), episodes, checkpoint, console)
        address = f"{url}/ui/"
        console.print(
            f"\n[bold]curator console[/]: {address}\n  sign in with the curator key "
            f"[bold]{curator}[/] (it lasts as long as this demo)"
        )
        hold_open(console, wait)
        return address


@contextmanager
def demo_service(console: Console, prefix: str) -> Iterator[tuple[str, str, str]]:
    """A local memory service on a temporary data dir with fresh admin and curator keys, for as
    long as the demo runs: yields (url, admin key, curator key)."""
    from scorecard.client.local import local_service

    admin, curator = secrets.token_urlsafe(12), secrets.token_urlsafe(12)
    keys = f"admin:demo:{admin},curator:curator:{curator}"
    with tempfile.TemporaryDirectory(prefix=prefix) as tmp, local_service(Path(tmp) / "data", api_keys=keys) as url:
        console.print(f"[bold]memory service[/] started at {url}")
        yield url, admin, curator


def hold_open(console: Console, wait: bool) -> None:
    """With `wait`, keep the demo's service up for the console until Ctrl-C."""
    if not wait:
        return
    console.print("  Ctrl-C stops the service.")
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        console.print("stopped")


def run_site_demo(
    memory: str = "serve",
    checkpoint: Path = SITE_MEMORY_AGENT,
    rounds: int = 4,
    out: Path = Path("results/site_demo"),
    wait: bool = True,
    console: Console | None = None,
    sites: int = 1,
) -> str | None:
    """A fleet of 4 on a site it has never seen, round by round: the shared buffer against
    context = 0 on the same episodes; prints the per-round table, writes a PNG, and (with
    `memory="serve"`) leaves the site's buffer on the service for the console. Returns the
    console's address (None without a server)."""
    from rich.console import Console

    from scorecard.client import MemoryClient

    console = console or Console()
    if not Path(checkpoint).exists():
        raise FileNotFoundError(
            f"the site demo plays a site-memory agent, not found: {checkpoint} "
            "(run from the repository root, or pass --site-checkpoint)"
        )
    if memory != "serve":
        with MemoryClient(memory) as mem:
            _site_round_trip(mem, checkpoint, rounds, out, console, sites)
        return None
    with demo_service(console, "scorecard-site-demo-") as (url, admin, curator):
        with MemoryClient(url, api_key=admin) as mem:
            buffers = _site_round_trip(mem, checkpoint, rounds, out, console, sites)
        address = f"{url}/ui/"
        console.print(
            f"\n[bold]curator console[/]: {address}\n  sign in with the curator key [bold]{curator}[/] "
            f"and open buffer [bold]{buffers[0]}[/]: entries labelled -1 near the red (active) "
            "doors are the hazards the fleet learnt"
        )
        hold_open(console, wait)
        return address


def _site_round_trip(
    mem: MemoryClient, checkpoint: Path, rounds: int, out: Path, console: Console, sites: int
) -> list[str]:
    from rich.table import Table

    from scorecard.studies.site_report import markdown_rounds, per_round, plot_rounds
    from scorecard.trainer.memory.site_deploy import SiteJob, run_site_job

    start = time.perf_counter()
    runs = {
        arm: run_site_job(
            SiteJob(
                checkpoint=str(checkpoint), arm=arm, deployments=sites, rounds=rounds, keep_buffers=arm == "shared"
            ),
            client=mem,
        )
        for arm in ("shared", "context0")
    }
    curves = {arm: per_round(r["records"]) for arm, r in runs.items()}
    console.print(
        f"played {sum(len(r['records']) for r in runs.values())} episodes ({sites} site of `site-ood`, "
        f"4 robots, {rounds} rounds, 2 arms) in {time.perf_counter() - start:.0f} s"
    )
    table = Table(title="per round: SR % / human collisions / glass collisions (mean over the fleet's episodes)")
    table.add_column("round", justify="right")
    for arm in curves:
        table.add_column("shared buffer" if arm == "shared" else "context = 0", justify="right")
    for i, point in enumerate(curves["shared"]):
        cells = [
            f"{c[i]['success']['mean'] * 100:.0f} / {c[i]['human_collisions']['mean']:.1f} / "
            f"{c[i]['glass_collisions']['mean']:.1f}"
            for c in curves.values()
        ]
        table.add_row(str(point["round"]), *cells)
    console.print(table)
    out.mkdir(parents=True, exist_ok=True)
    png = plot_rounds(curves, out / "site_demo.png", f"{checkpoint}: a fleet of 4 on an unseen site")
    (out / "site_demo.md").write_text(markdown_rounds(curves) + "\n")
    console.print(f"wrote {png} and {out / 'site_demo.md'}")
    buffers = runs["shared"]["buffers"]
    hazards = sum(1 for e in mem.iter_entries(buffers[0]) if e.q < 0 and e.position is not None)
    console.print(
        f"the site's shared buffer {buffers[0]!r} holds {mem.get_buffer(buffers[0]).size} scorecards, "
        f"{hazards} of them labelled bad"
    )
    return buffers


def fill_from_episodes(
    mem: MemoryClient, buffer: str, checkpoint: Path, episodes: int, agents: int = DEMO_AGENTS, top_p: float = 0.2
) -> dict[str, int]:
    """Play `episodes` out-of-distribution episodes with the memory agent, shared among `agents`
    robots, each storing its episodes' scorecards (with scene snapshots) as online entries."""
    from scorecard.trainer.checkpoint import load_agent
    from scorecard.trainer.memory.deploy import open_eval_buffer
    from scorecard.trainer.memory.evaluate import EvalJob, run_job
    from scorecard.trainer.memory.online import OnlineConfig

    agent, _, _ = load_agent(str(checkpoint))
    open_eval_buffer(mem, agent, "online", None, name=buffer)
    stored = {}
    for i in range(agents):
        job = EvalJob(
            checkpoint=str(checkpoint),
            setting="online",
            episode_set="ood",
            episodes=episodes,
            envs=max(1, min(8, episodes // agents)),
            buffer=buffer,
            agent_id=f"robot-{i}",
            online=OnlineConfig(top_p=top_p),
            shard=(i, agents),
        )
        stored[job.agent_id] = run_job(job, mem)["memory"].get("online_stored", 0)
    return stored


def _exercise(mem: MemoryClient, episodes: int, checkpoint: Path, console: Console) -> None:
    import numpy as np
    from rich.table import Table

    with mem:
        start = time.perf_counter()
        stored = fill_from_episodes(mem, DEMO_BUFFER, checkpoint, episodes)
        console.print(
            f"played {episodes} episodes of {checkpoint.parent} (ood set, {len(stored)} robots) in "
            f"{time.perf_counter() - start:.1f} s; stored {sum(stored.values())} scorecards with their "
            "scenes"
        )
        sample = mem.list_entries(DEMO_BUFFER, limit=8).entries
        if not sample:
            console.print("no scorecards were stored")
            return
        queries = np.stack([np.asarray(e.key) for e in sample])
        start = time.perf_counter()
        hits = mem.query(DEMO_BUFFER, queries, k=5)
        console.print(f"queried a batch of {len(sample)} stored keys in {(time.perf_counter() - start) * 1e3:.2f} ms")
        table = Table(title=f"top-5 for entry {sample[0].id}'s key (alpha = softmax of cosine / tau over the top-K)")
        for col in ("id", "cosine", "alpha", "action", "Q_bar"):
            table.add_column(col, justify="right")
        for j in range(hits.k):
            table.add_row(str(hits.ids[0, j]), f"{hits.similarities[0, j]:.3f}", f"{hits.weights[0, j]:.3f}",
                          str(hits.actions[0, j]), f"{hits.q[0, j]:+.3f}")  # fmt: skip
        console.print(table)

        target = int(hits.ids[0, 1 if hits.k > 1 else 0])
        mem.relabel(DEMO_BUFFER, target, -1.0, reason="curator: this led to a human collision")
        after = mem.query(DEMO_BUFFER, queries[:1], k=5)
        console.print(f"curator relabelled entry {target} to -1: pooled Q_bar {hits.pooled_q[0]:+.3f} -> "
                      f"{after.pooled_q[0]:+.3f}")  # fmt: skip
        entry = mem.get_entry(DEMO_BUFFER, target)
        console.print(f"audit: {entry.history[-1].old_q:+.3f} -> {entry.history[-1].new_q:+.3f} by "
                      f"{entry.history[-1].who!r} ({entry.history[-1].reason})")  # fmt: skip

        stats = mem.get_buffer(DEMO_BUFFER)
        summary = Table(title=f"buffer {stats.name!r}")
        summary.add_column("stat")
        summary.add_column("value", justify="right")
        for key in ("size", "capacity", "inserted_total", "evicted_total", "relabeled_total", "queries_total",
                    "oldest_id", "newest_id"):  # fmt: skip
            summary.add_row(key, str(getattr(stats, key)))
        summary.add_row("by_agent", ", ".join(f"{k}={v}" for k, v in sorted(stats.by_agent.items())))
        summary.add_row("q histogram", " ".join(str(c) for c in stats.q_histogram.counts))
        console.print(summary)
