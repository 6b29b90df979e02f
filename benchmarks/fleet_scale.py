"""A fleet at scale: `scorecard fleet run --ray` with many latency-bound robots against a memory
service, one robot process killed (SIGKILL) mid-episode.

Each robot is a Ray actor on a local Ray instance, reserving a fraction of a CPU, stepping its
world at a control period (`--step-period`, 1 s by default), reading and filling the buffer of
its site (`--buffers`: robot i on buffer i mod n). The script runs the real CLI in a child
process, waits until every robot has stored an episode (read from the service's buffer list),
kills one robot's process that is still playing with SIGKILL, and lets Ray restart it: the
restarted robot replays its episodes (the ones it stored before are answered from their
idempotency records), and the buffers' check of `scorecard fleet run` says whether any entry was
stored twice or lost.
The figures are the CLI's own (`scorecard fleet run --save`): query and store latency p50/p99 over
every robot's requests and requests per second.

    python benchmarks/fleet_scale.py --memory http://127.0.0.1:8750      # a running service
    python benchmarks/fleet_scale.py --shards 2    # N shards behind nginx, started here
    python benchmarks/fleet_scale.py --robots 32 --json benchmarks/results/fleet_scale.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from pathlib import Path
from typing import Any

from scorecard.client import MemoryClient, ScorecardError

ROBOT_TASK = "JobRunner.call"  # the process title of a Ray actor playing a robot's episodes


def robot_pids() -> list[int]:
    """Processes of Ray actors that are playing a robot's episodes right now."""
    out = subprocess.run(["pgrep", "-f", ROBOT_TASK], capture_output=True, text=True)
    return sorted(int(p) for p in out.stdout.split())


# The service's URL, the shard a buffer name maps to, and how many shards there are.
Located = tuple[str, Callable[[str], str] | None, int]


def site_prefix(buffers: int, shard_of: Callable[[str], str] | None, shards: int) -> str:
    """Names for the fleet's site buffers (`{prefix}-{b}`), chosen on a sharded service so that
    the sites spread over the shards as evenly as they can."""
    for k in range(1000):
        prefix = f"bench-site{k}"
        if shard_of is None or buffers < 2:
            return prefix
        held: dict[str, int] = {}
        for b in range(buffers):
            shard = shard_of(f"{prefix}-{b}")
            held[shard] = held.get(shard, 0) + 1
        if len(held) == min(buffers, shards) and max(held.values()) - min(held.values()) <= 1:
            return prefix
    raise SystemExit("no site names spread evenly over the shards")


def fleet_buffers(mem: MemoryClient, prefix: str) -> list[Any]:
    """The fleet's buffers as the service lists them (every shard's, through the proxy); none
    while a shard does not answer."""
    try:
        return [b for b in mem.list_buffers() if b.name.startswith(prefix + "-")]
    except ScorecardError:
        return []


def memory_service(args: argparse.Namespace) -> AbstractContextManager[Located]:
    """The service the robots use: the one at --memory, or --shards shards behind nginx (with
    the shard each buffer name maps to)."""
    if args.memory:
        return nullcontext((args.memory, None, 1))
    if args.shards:
        return sharded_service(args.shards)
    raise SystemExit("give --memory URL or --shards N")


@contextmanager
def sharded_service(count: int) -> Iterator[Located]:
    """`count` shards on loopback, each with a data dir of its own, behind nginx."""
    from scorecard.client.local import free_loopback_port
    from scorecard.service.sharding import Proxy, Shard, ShardMap, shard_for
    from scorecard.service.sharding.fleet import Fleet

    with tempfile.TemporaryDirectory() as tmp:
        shards = [
            Shard(name=f"shard{i}", address=f"127.0.0.1:{free_loopback_port()}", data_dir=Path(tmp) / f"shard{i}")
            for i in range(count)
        ]
        proxy = Proxy(listen=f"127.0.0.1:{free_loopback_port()}")
        shard_map = ShardMap(proxy=proxy, shards=shards)
        with Fleet(shard_map, run_dir=Path(tmp) / "nginx") as fleet:
            yield fleet.url, lambda name: shard_for(shard_map, name), count


def run(args: argparse.Namespace) -> dict[str, Any]:
    with memory_service(args) as (url, shard_of, shards), tempfile.TemporaryDirectory() as tmp:
        saved = Path(tmp) / "fleet.json"
        prefix = site_prefix(args.buffers, shard_of, shards)
        cmd = [
            sys.executable,
            "-m",
            "scorecard.cli.main",
            "fleet",
            "run",
            *([args.checkpoint] if args.checkpoint else []),
            "--agents",
            str(args.robots),
            "--episodes",
            str(args.episodes),
            "-e",
            args.set,
            "--envs",
            "1",
            "--buffers",
            str(args.buffers),
            "--step-period",
            str(args.step_period),
            "--cpus-per-robot",
            str(args.cpus_per_robot),
            "--ray",
            "local",
            "--memory",
            url,
            "--buffer-prefix",
            prefix,
            "--save",
            str(saved),
        ]
        started = time.time()
        log = open(Path(tmp) / "fleet.log", "w")  # a file, not a pipe: nothing blocks the CLI
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True)
        kill: dict[str, Any] = {"killed_pid": None}
        loads = [os.getloadavg()[0]]  # sampled while it runs: other work on the cores shows here
        with MemoryClient(url) as mem:
            while proc.poll() is None and kill["killed_pid"] is None:
                loads.append(os.getloadavg()[0])
                robots = {agent for b in fleet_buffers(mem, prefix) for agent in b.by_agent}
                pids = robot_pids()
                if len(robots) >= args.robots and pids:  # every robot has stored: kill one
                    os.kill(pids[0], signal.SIGKILL)
                    kill |= {"killed_pid": pids[0], "killed_at_s": time.time() - started, "robots_playing": len(pids)}
                time.sleep(1.0)
        deadline = started + args.timeout
        while proc.poll() is None:
            if time.time() > deadline:
                proc.kill()
            loads.append(os.getloadavg()[0])
            time.sleep(5.0)
        log.close()
        # The save file and the proxy are this run's own temporary places: named, not kept.
        out = (Path(tmp) / "fleet.log").read_text().replace(str(saved), "FILE").replace(url, "URL")
        if proc.returncode != 0:
            raise SystemExit(f"scorecard fleet run failed ({proc.returncode}):\n{out[-4000:]}")
        result = json.loads(saved.read_text())
        for b in result["buffers"]:
            b["shard"] = shard_of(b["name"]) if shard_of else None
    shown = [("FILE" if c == str(saved) else "URL" if c == url else c) for c in cmd[2:]]
    return {
        "command": " ".join(shown),
        "memory": "given" if args.memory else f"{args.shards} shards behind nginx",
        "kill": kill,
        "output": out,
        "machine": {
            "cores": os.cpu_count(),
            "cpu": platform.processor() or platform.machine(),
            "load_1min": os.getloadavg()[0],
            "load_1min_max": max(loads),
            "load_1min_median": sorted(loads)[len(loads) // 2],
        },
        "wall_s": time.time() - started,
        "fleet": {k: result[k] for k in ("setup", "load", "check", "buffers", "table", "wall_s")},
    }


def summary(data: dict[str, Any]) -> str:
    load, check, kill = data["fleet"]["load"], data["fleet"]["check"], data["kill"]
    setup = data["fleet"]["setup"]
    rows = [
        ("robots (Ray actors)", setup["agents"]),
        ("buffers (sites)", setup["buffers"]),
        ("step period (s)", setup["step_period"]),
        ("memory", data["memory"]),
        ("query requests", load["query_requests"]),
        ("query p50 / p99 (ms)", f"{load['query_ms_p50']:.1f} / {load['query_ms_p99']:.1f}"),
        ("queries per second, while all robots play", f"{load['fleet_query_requests_per_s']:.0f}"),
        ("queries per second, over the whole run", f"{load['query_requests_per_s']:.0f}"),
        ("store requests (episodes)", load["store_requests"]),
        ("store p50 / p99 (ms)", f"{load['store_ms_p50']:.1f} / {load['store_ms_p99']:.1f}"),
        ("stores per second, while all robots play", f"{load['fleet_store_requests_per_s']:.2f}"),
        ("stores per second, over the whole run", f"{load['store_requests_per_s']:.2f}"),
        ("robot process killed at (s)", f"{kill.get('killed_at_s', float('nan')):.0f}"),
        ("stores answered by their idempotency record", check["stores_replayed"]),
        ("entries in the buffers", check["entries"]),
        ("entries missing / unexpected", f"{check['entries_missing']} / {check['entries_unexpected']}"),
        ("episodes mismatched", check["episodes_mismatched"]),
        ("entries evicted (FIFO)", check["entries_evicted"]),
        ("wall (s)", f"{data['wall_s']:.0f}"),
    ]
    rows[4:4] = [
        (
            f"buffer {b['name'][-1]}",
            f"{b['size']} entries, {len(b['by_agent'])} robots" + (f", on {b['shard']}" if b.get("shard") else ""),
        )
        for b in data["fleet"]["buffers"]
    ]
    lines = [f"`{data['command']}`, {data['machine']['cores']} cores", "", "| | |", "|---|---|"] + [
        f"| {k} | {v} |" for k, v in rows
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "checkpoint", nargs="?", default=None, help="a memory agent (default: the one `scorecard fleet run` takes)"
    )
    ap.add_argument("--memory", default=None, help="a running service (http://host:port)")
    ap.add_argument("--shards", type=int, default=None, help="start N shards behind nginx here")
    ap.add_argument("--robots", type=int, default=32)
    ap.add_argument("--episodes", type=int, default=64, help="in all, split over the robots")
    ap.add_argument("--set", default="ood")
    ap.add_argument("--buffers", type=int, default=4)
    ap.add_argument(
        "--step-period",
        type=float,
        default=1.0,
        help="s per step of a robot's world: at 1 s, 32 robots wait on 2 cores",
    )
    ap.add_argument("--cpus-per-robot", type=float, default=None, help="default: this machine's cores over the robots")
    ap.add_argument("--timeout", type=float, default=3600.0, help="s before the CLI is killed")
    ap.add_argument("--json", default=None)
    ap.add_argument("--md", default=None)
    args = ap.parse_args()
    if args.cpus_per_robot is None:
        args.cpus_per_robot = round((os.cpu_count() or 1) / args.robots, 4)
    data = run(args)
    text = summary(data)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps(data, indent=1))
    if args.md:
        Path(args.md).write_text(text + "\n")


if __name__ == "__main__":
    main()
