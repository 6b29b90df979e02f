"""`scorecard reproduce`: the paper's Tables II-V and the query-latency figure, regenerated on
our simulator from the shipped checkpoints, into results/<mode>/ as markdown, JSON and PNG.

  quick  seed 1, Tables II and III only, 100 episodes, the memory probe: the README demo
         (about five minutes on 2 cores)
  full   every seed and table, 500 episodes per seed and column

Every cell pools the episodes of all seeds (same episode set for each seed) and shows mean
[95% CI]; per-seed success rates are listed under each table. The evaluations are independent
jobs run side by side in worker processes (or on Ray actors, `--ray`); they reach memory through
the client SDK at one address (`--memory serve` starts a local memory service that all workers
share). Every cell's records are kept under records/, and the tables list paired,
seed-matched comparisons of their columns.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import nullcontext
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, TypedDict

from scorecard.trainer.evaluate import count_outcomes, markdown_table, summarize
from scorecard.trainer.memory.evaluate import EvalJob, Setting, run_job
from scorecard.trainer.memory.online import Labeling, OnlineConfig
from scorecard.trainer.rundir import RunDir

CHECKPOINTS = Path("checkpoints")


@dataclass(frozen=True)
class Column:
    label: str
    run: str  # checkpoint folder under checkpoints/, "{seed}" filled in
    setting: Setting
    labels: Labeling = "rule"  # online labelling strategy


@dataclass(frozen=True)
class TableSpec:
    name: str
    title: str
    episode_set: str
    columns: tuple[Column, ...]
    paper: str  # the paper's numbers, for the caption
    full_only: bool = False
    seeds: tuple[int, ...] | None = None  # None: every seed of the mode
    # Paired comparisons (column label, column label), seed-matched on the same episodes.
    # None: every column against the "baseline" column, if the table has one.
    pairs: tuple[tuple[str, str], ...] | None = None

    def paired(self) -> tuple[tuple[str, str], ...]:
        if self.pairs is not None:
            return self.pairs
        base = [c.label for c in self.columns if c.setting == "baseline"]
        return tuple((c.label, base[0]) for c in self.columns if base and c.label != base[0])


MEM = "memory/seed{seed}"
BASE = "continue_baseline/seed{seed}"


def id_columns(base: str, memory: str) -> tuple[Column, ...]:
    """Table II's columns: a control, and a memory agent without and with its trained buffer."""
    return (
        Column("baseline", base, "baseline"),
        Column("context = 0", memory, "context0"),
        Column("context = m_hat (trained buffer)", memory, "trained"),
    )


def ood_columns(base: str, memory: str) -> tuple[Column, ...]:
    """Table III's columns: a control, and a memory agent with its trained or an online buffer."""
    return (
        Column("baseline", base, "baseline"),
        Column("trained buffer", memory, "trained"),
        Column("online buffer", memory, "online"),
    )


def table4_columns(root: str, memory: str) -> tuple[Column, ...]:
    """Table IV's columns: the query feature ablations (seed 1), all with their trained buffer."""
    return (
        Column("hidden state + L_orth", memory, "trained"),
        Column("hidden state", root + "ablations/no_orth/seed{seed}", "trained"),
        Column("all obs", root + "ablations/query_obs/seed{seed}", "trained"),
        Column("human feats", root + "ablations/query_human/seed{seed}", "trained"),
        Column("hidden + L_orth + rekey (ours)", root + "ablations/rekey/seed{seed}", "trained"),
    )


def table5_columns(memory: str) -> tuple[Column, ...]:
    """Table V's columns: one memory agent, its trained buffer against three online labellings."""
    return (
        Column("trained buffer", memory, "trained"),
        Column("online: rule-based", memory, "online", "rule"),
        Column("online: predicted value", memory, "online", "value"),
        Column("online: sgn(R)", memory, "online", "sign_return"),
    )


TABLE4_PAPER = (
    "paper: SR 81.28 / 77.00 / 73.84 / 73.72; SPL 70.33 / 66.49 / 64.68 / 64.30; "
    "#HC 3.33 / 2.73 / 2.51 / 2.24; #EC 5.21 / 5.15 / 4.38 / 4.61"
)
TABLE5_PAPER = (
    "paper: SR 56.40 / 60.00 / 59.60 / 56.40; SPL 48.39 / 52.16 / 51.45 / 49.12; "
    "#HC 3.64 / 3.24 / 4.00 / 3.23; #EC 3.78 / 3.84 / 4.10 / 3.70"
)
TABLE2_PAPER = (
    "paper: SR 76.16 / 79.60 / 81.28; SPL 65.65 / 69.48 / 70.33; "
    "SCT 28.50 / 29.56 / 30.45; #HC 2.67 / 3.12 / 3.33; #EC 5.35 / 5.18 / 5.21"
)
TABLE3_PAPER = (
    "paper: SR 54.00 / 56.40 / 60.00; SPL 46.92 / 48.39 / 52.16; "
    "SCT 20.41 / 20.72 / 23.12; #HC 3.32 / 3.64 / 3.24; #EC 4.26 / 3.78 / 3.84"
)
TABLE5_PAIRS = (
    ("online: rule-based", "trained buffer"),
    ("online: predicted value", "online: rule-based"),
    ("online: sgn(R)", "online: rule-based"),
)

# The memory agents of the headline tables: configs/memory_signal.yaml, fine-tuned from the
# paper-faithful teacher model; their control is the same fine-tune without memory.
SIGNAL = "memory_signal/seed{seed}"
CONTROL = "continue_teacher/seed{seed}"
SIGNAL_AGENTS = (
    "Memory agents: configs/memory_signal.yaml fine-tuned from the paper-faithful "
    "teacher model; baseline: the same fine-tune without memory "
    "(configs/continue_baseline.yaml)"
)
SIGNAL_NO_NORM = "memory_signal_no_norm/seed{seed}"
NO_NORM = "configs/memory_signal.yaml without the RMS norm of m_hat (memory.input_norm false)"
NO_NORM_NOTE = "the paper has no such row: input_norm is our departure from its recipe"
PAPER_AGENTS = (
    "the paper's memory recipe (configs/memory.yaml) fine-tuned from the "
    "memory-free baseline (checkpoints/baseline), and its control"
)

TABLES = (
    TableSpec(
        "table2",
        "Table II (in-distribution): explicit memory. " + SIGNAL_AGENTS,
        "id",
        id_columns(CONTROL, SIGNAL),
        TABLE2_PAPER,
        pairs=(
            ("context = m_hat (trained buffer)", "baseline"),
            ("context = 0", "baseline"),
            ("context = m_hat (trained buffer)", "context = 0"),
        ),
    ),
    TableSpec(
        "table3",
        "Table III (OOD: density 0.2, grouping, idling, wild): online "
        "adaptation, and the memory agent with context = 0 (not in the paper). " + SIGNAL_AGENTS,
        "ood",
        ood_columns(CONTROL, SIGNAL) + (Column("context = 0", SIGNAL, "context0"),),
        TABLE3_PAPER,
        pairs=(
            ("trained buffer", "baseline"),
            ("online buffer", "baseline"),
            ("online buffer", "trained buffer"),
            ("online buffer", "context = 0"),
        ),
    ),
    TableSpec(
        "table5",
        "Table V (OOD): online labelling strategies. " + SIGNAL_AGENTS,
        "ood",
        table5_columns(SIGNAL),
        TABLE5_PAPER,
        full_only=True,
        pairs=TABLE5_PAIRS,
    ),
    TableSpec(
        "table2_no_norm",
        "Ablation, Table II with " + NO_NORM,
        "id",
        id_columns(CONTROL, SIGNAL_NO_NORM),
        NO_NORM_NOTE,
        full_only=True,
        seeds=(1,),
    ),
    TableSpec(
        "table3_no_norm",
        "Ablation, Table III with " + NO_NORM,
        "ood",
        ood_columns(CONTROL, SIGNAL_NO_NORM),
        NO_NORM_NOTE,
        full_only=True,
        seeds=(1,),
    ),
    TableSpec(
        "table2_paper_recipe",
        "Table II with " + PAPER_AGENTS,
        "id",
        id_columns(BASE, MEM),
        TABLE2_PAPER,
        full_only=True,
    ),
    TableSpec(
        "table3_paper_recipe",
        "Table III with " + PAPER_AGENTS,
        "ood",
        ood_columns(BASE, MEM),
        TABLE3_PAPER,
        full_only=True,
    ),
    TableSpec(
        "table4",
        "Table IV (in-distribution): memory query features",
        "id",
        table4_columns("", MEM),
        TABLE4_PAPER,
        full_only=True,
        seeds=(1,),
    ),
    TableSpec(
        "table5_paper_recipe",
        "Table V (OOD): online labelling strategies, with " + PAPER_AGENTS,
        "ood",
        table5_columns(MEM),
        TABLE5_PAPER,
        full_only=True,
        pairs=TABLE5_PAIRS,
    ),
)


class Mode(TypedDict):
    seeds: tuple[int, ...]  # training seeds whose checkpoints are evaluated
    episodes: int  # per seed and column


# Evaluation is cheap next to training, so the full mode plays 500 episodes per seed: 1,500 per
# cell, SR CI about +-2.5.
MODES: dict[str, Mode] = {"quick": {"seeds": (1,), "episodes": 100}, "full": {"seeds": (1, 2, 3), "episodes": 500}}


def check_table_names(names: tuple[str, ...]) -> None:
    unknown = sorted(set(names) - {t.name for t in TABLES})
    if unknown:
        raise ValueError(f"unknown tables {unknown}; known: {[t.name for t in TABLES]}")


def plan(
    mode: str,
    episodes: int | None,
    seeds: tuple[int, ...] | None,
    memory: str,
    checkpoints: Path = CHECKPOINTS,
    tables: tuple[str, ...] | None = None,
    set_seed: int = 0,
) -> list[tuple[TableSpec, Column, int, EvalJob]]:
    """Every evaluation the mode's tables need (`tables`: only these, by name; `set_seed`: which
    list of the named sets' episodes, 0 the standard one)."""
    m = MODES[mode]
    n = episodes or m["episodes"]
    check_table_names(tables or ())
    out = []
    for table in TABLES:
        if tables is not None and table.name not in tables:
            continue
        if tables is None and table.full_only and mode != "full":
            continue
        for col in table.columns:
            for seed in table.seeds or seeds or m["seeds"]:
                ckpt = RunDir(checkpoints / col.run.format(seed=seed)).model
                job = EvalJob(
                    checkpoint=str(ckpt),
                    setting=col.setting,
                    episode_set=table.episode_set,
                    episodes=n,
                    memory=memory,
                    set_seed=set_seed,
                    online=OnlineConfig(labels=col.labels),
                    agent_id=f"{table.name}-s{seed}",
                    label=col.label,
                )
                out.append((table, col, seed, job))
    return out


def _job_key(job: EvalJob) -> str:
    # The memory address is left out: every job fills and reads buffers of its own.
    return job.model_dump_json(exclude={"agent_id", "label", "memory"})


def kept_results(out: Path, unique: dict[str, EvalJob]) -> dict[str, dict[str, Any]]:
    """Results of jobs an earlier run of the same tables wrote under `out`/records/ (`--resume`),
    by job key; only for jobs asked for again, identical in every setting."""
    kept: dict[str, dict[str, Any]] = {}
    for path in sorted((out / "records").glob("*/*.json")):
        payload = json.loads(path.read_text())
        key = _job_key(EvalJob.model_validate(payload["job"]))
        if key in unique:
            kept.setdefault(key, payload)
    return kept


def _run_all(jobs: list[EvalJob], workers: int, progress: bool, on_ray: bool = False) -> list[dict[str, Any]]:
    """Every job, `workers` at a time: in local processes, or on the connected Ray cluster's
    actors (`on_ray`). Results in job order."""
    from rich.progress import Progress

    results: list[dict[str, Any] | None] = [None] * len(jobs)
    # Expensive jobs first, so the pool does not end on one long straggler.
    order = sorted(range(len(jobs)), key=lambda i: jobs[i].episode_set != "ood")
    with Progress(disable=not progress) as bar:
        task = bar.add_task("evaluations", total=len(jobs))
        if on_ray:
            from scorecard.trainer.ray_jobs import pooled_calls

            for k, result in pooled_calls(run_job, [(jobs[i],) for i in order], workers):
                results[order[k]] = result
                bar.advance(task)
        else:
            ctx = get_context("spawn")  # torch and numba threads do not survive fork well
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futures = {pool.submit(run_job, jobs[i]): i for i in order}
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    bar.advance(task)
    return [r for r in results if r is not None]


def build_tables(
    planned: list[tuple[TableSpec, Column, int, EvalJob]], results: list[dict[str, Any]]
) -> tuple[dict[str, str], dict[str, Any]]:
    """Pool each column's records over seeds: markdown per table, and the pooled summaries
    per table and column (what the plots draw)."""
    out: dict[str, str] = {}
    summaries: dict[str, Any] = {}
    for table in TABLES:
        rows = [(c, s, r) for (t, c, s, _), r in zip(planned, results) if t.name == table.name]
        if not rows:
            continue
        columns: dict[str, Any] = {}
        per_seed: dict[str, list[str]] = {}
        failures: list[str] = []
        for col in table.columns:
            mine = [(s, r) for c, s, r in rows if c == col]
            records = [rec for _, r in mine for rec in r["records"]]
            columns[col.label] = summarize(records)
            ends = count_outcomes(records)
            failures.append(
                f"{col.label}: {ends['failed_stop']} STOP away from the goal, {ends['timed_out']} out of decisions"
            )
            per_seed[col.label] = [f"seed {s}: {100 * r['summary']['success']['mean']:.1f}" for s, r in mine]
        seeds = sorted({s for _, s, _ in rows})
        n = rows[0][2]["job"]["episodes"]
        set_seed = rows[0][2]["job"].get("set_seed", 0)
        listed = "" if not set_seed else f" (set seed {set_seed})"
        text = (
            f"{table.title}; set `{table.episode_set}`{listed}, first {n} episodes per seed, "
            f"seeds {seeds}, deterministic actions; cells are mean [95% CI] over the pooled "
            f"episodes.\n\n"
            + markdown_table(columns)
            + "\nSR per seed: "
            + "; ".join(f"{k}: {', '.join(v)}" for k, v in per_seed.items())
            + "\n\nFailed episodes: "
            + "; ".join(failures)
            + f"\n\n({table.paper})\n"
        )
        out[table.name] = text + paired_text(table, rows)
        summaries[table.name] = columns
    return out, summaries


PAIRED_METRICS = ("success", "spl", "human_collisions", "env_collisions")


def paired_text(table: TableSpec, rows: list[tuple[Column, int, dict[str, Any]]]) -> str:
    """The table's paired comparisons: per-episode differences of two columns, each seed of
    one against the same seed of the other on the same episodes, pooled over seeds."""
    from scorecard.trainer.envs import format_paired, paired_difference
    from scorecard.trainer.evaluate import seed_matched_records

    def by_seed(label: str) -> dict[int, list[dict[str, Any]]]:
        return {s: r["records"] for c, s, r in rows if c.label == label}

    parts = []
    for first, second in table.paired():
        a, b = by_seed(first), by_seed(second)
        seeds = sorted(a.keys() & b.keys())
        if not seeds:
            continue
        ra = seed_matched_records({s: a[s] for s in seeds})
        rb = seed_matched_records({s: b[s] for s in seeds})
        diffs = [paired_difference(ra, rb, key) for key in PAIRED_METRICS]
        parts.append(
            f"Paired, {first} minus {second} (seeds {seeds} matched, same episodes):\n\n"
            + format_paired(diffs, first, second)
            + "\n"
        )
        if len(seeds) > 1:
            parts.append(seed_level_text(first, second, {s: a[s] for s in seeds}, {s: b[s] for s in seeds}))
    return ("\n" + "\n".join(parts)) if parts else ""


def seed_level_text(
    first: str, second: str, a: dict[int, list[dict[str, Any]]], b: dict[int, list[dict[str, Any]]]
) -> str:
    """The same comparison with an interval over training seeds as well as episodes (stratified
    bootstrap, src/scorecard/trainer/stats.py) and each seed's own difference."""
    from scorecard.trainer.evaluate import episode_records
    from scorecard.trainer.stats import format_seed_level, seed_level_difference

    ra = {s: episode_records(r) for s, r in a.items()}
    rb = {s: episode_records(r) for s, r in b.items()}
    rows = [seed_level_difference(ra, rb, key) for key in PAIRED_METRICS]
    return (
        f"Over seeds and episodes, {first} minus {second} (what another seed of each recipe would "
        "give):\n\n" + format_seed_level(rows) + "\n"
    )


def write_records(
    planned: list[tuple[TableSpec, Column, int, EvalJob]], results: list[dict[str, Any]], out: Path
) -> None:
    """Every cell's evaluation as `scorecard eval` writes it (job, summary, per-episode records),
    under records/<table>/, so `scorecard compare` can pair any two of them."""
    for (table, col, seed, _), res in zip(planned, results):
        slug = "".join(ch if ch.isalnum() else "_" for ch in col.label).strip("_")
        path = out / "records" / table.name / f"{slug}-seed{seed}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({k: res[k] for k in ("job", "summary", "records", "memory", "global_step")}))


def plot_table(name: str, columns: dict[str, Any], out: Path) -> Path:
    from scorecard.trainer.plots import headless_pyplot, save_figure

    plt = headless_pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    labels = list(columns)
    for ax, key, title, scale in (
        (axes[0], "success", "SR (%)", 100),
        (axes[1], "human_collisions", "#HC per episode", 1),
    ):
        means = [columns[k][key]["mean"] * scale for k in labels]
        lo = [m - columns[k][key]["ci95"][0] * scale for m, k in zip(means, labels)]
        hi = [columns[k][key]["ci95"][1] * scale - m for m, k in zip(means, labels)]
        ax.bar(range(len(labels)), means, yerr=[lo, hi], capsize=4, color="#6a9fd4")
        ax.set_xticks(range(len(labels)), labels, rotation=20, ha="right", fontsize=8)
        ax.set_title(title)
    fig.suptitle(name)
    return save_figure(fig, out, dpi=110)


def influence_table(checkpoints: list[str], episodes: int = 30) -> str:
    """`memory_influence` of every memory checkpoint evaluated (first 30 `id` episodes)."""
    from .influence import memory_influence

    lines = [
        "| run | decisions | greedy action changed by m_hat | mean KL(with, without) | "
        "input share | alpha entropy / top weight | GRU memory / observation column norm | "
        "last grad norm f_c / f_m / GRU memory columns |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for ckpt in checkpoints:
        d = memory_influence(ckpt, episodes=episodes)
        run = "/".join(Path(ckpt).parts[-3:-1])
        grads = " / ".join(
            f"{d[k]:.2e}" if k in d else "n.a."
            for k in ("grad_norm/f_c", "grad_norm/f_m", "grad_norm/gru_memory_columns")
        )
        lines.append(
            f"| {run} | {d['decisions']:.0f} | {100 * d['greedy_action_changed']:.2f}% | "
            f"{d['mean_kl']:.2e} | {100 * d['input_share']:.2f}% | "
            f"{d['alpha_entropy']:.3f} / {d['top_alpha']:.3f} | "
            f"{d['gru_memory_column_norm']:.3f} / "
            f"{d['gru_observation_column_norm']:.3f} | {grads} |"
        )
    return (
        "Each decision of the memory agent with its trained buffer against the same decision "
        f"with m_hat zeroed (first {episodes} `id` episodes, same h and o). Input share: "
        "||W_mem m_hat|| / ||W_obs x|| at the GRU input. Alpha: the service's weights over "
        "the top K (uniform: entropy log K, top weight 1/K). Grad norms: the last update "
        "the run logged, before clipping (n.a.: a run from before they were logged).\n\n" + "\n".join(lines) + "\n"
    )


def query_latencies(
    address: str, sizes: tuple[int, ...], dim: int = 64, queries: int = 300
) -> dict[int, tuple[float, float]]:
    """(median, p90) ms of single queries (batch 1, K = 5, the agent's key size) per size."""
    import numpy as np

    from scorecard.client import MemoryClient

    rng = np.random.default_rng(0)
    out = {}
    with MemoryClient(address) as mem:
        for n in sizes:
            name = f"latency-{n}-{rng.integers(1 << 30)}"
            mem.create_buffer(name, dim=dim, num_actions=29, capacity=n)
            try:
                for chunk in np.array_split(np.arange(n), max(1, n // 1024)):
                    mem.store(
                        name,
                        rng.normal(size=(len(chunk), dim)),
                        rng.integers(0, 29, len(chunk)),
                        np.tanh(rng.normal(size=len(chunk))),
                    )
                q = rng.normal(size=(queries, dim)).astype(np.float32)
                times = []
                for i in range(queries):
                    t0 = time.perf_counter()
                    mem.query(name, q[i], k=5)
                    times.append((time.perf_counter() - t0) * 1e3)
            finally:
                mem.delete_buffer(name)
            out[n] = (float(np.median(times)), float(np.percentile(times, 90)))
    return out


PROBE_CHECKPOINT = RunDir("models/memory-probe").model  # the release probe agent


def probe_table(checkpoint: Path, address: str, instances: int = 8) -> str:
    """The memory probe (src/scorecard/studies/probe.py): the shipped probe agent on fresh instances
    through the client at `address`, with its memory, with context = 0, and with the buffer's
    labels shuffled by curator relabels. 1 = the optimal return, 0 = chance."""
    import torch

    from scorecard.trainer.checkpoint import load_agent

    from .probe import evaluate_probe

    torch.set_num_threads(1)
    agent, cfg, _ = load_agent(checkpoint)
    res = evaluate_probe(agent, cfg, address=address, instances=instances, modes=("memory", "context0", "shuffled"))
    cells = " | ".join(
        f"{res[m]['mean']:.3f} ± {res[m]['ci95']:.3f} ({100 * res[m]['hit_rate']:.0f}%)"
        for m in ("memory", "context0", "shuffled")
    )
    return (
        f"Return as a fraction of the optimal (0 = chance; hit rate in brackets, chance "
        f"{100 * res['chance_hit_rate']:.0f}%), mean ± 95% half-width (t) over {instances} fresh "
        f"instances, `{checkpoint}` through the client at `{address}`\n\n"
        "| memory | context = 0 | labels shuffled | input share | greedy actions changed by m_hat |\n"
        "|---:|---:|---:|---:|---:|\n"
        f"| {cells} | {100 * res['usage']['input_share']:.1f}% | "
        f"{100 * res['usage']['greedy_action_changed']:.1f}% |\n"
    )


def latency_table(http_address: str | None, sizes: tuple[int, ...] = (512, 1024, 2048, 4096)) -> str:
    """Query latency vs buffer size: embedded engine, and the service over HTTP if running."""
    backends = {"embedded": query_latencies("memory://", sizes)}
    if http_address:
        backends["service over HTTP"] = query_latencies(http_address, sizes)
    head = "| buffer size | " + " | ".join(f"{b}: median / p90 (ms)" for b in backends) + " |"
    lines = [head, "|---|" + "---|" * len(backends)]
    for n in sizes:
        cells = [f"{v[n][0]:.3f} / {v[n][1]:.3f}" for v in backends.values()]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def reproduce(
    mode: str = "quick",
    out_dir: str | Path | None = None,
    memory: str = "serve",
    episodes: int | None = None,
    seeds: tuple[int, ...] | None = None,
    workers: int = 2,
    checkpoints: Path = CHECKPOINTS,
    progress: bool = True,
    echo: Any = print,
    influence_episodes: int = 30,
    tables: tuple[str, ...] | None = None,
    on_ray: bool = False,
    probe_instances: int = 8,
    resume: bool = False,
    probe: Path | None = PROBE_CHECKPOINT,
    set_seed: int = 0,
) -> dict[str, str]:
    """Evaluate every column of the tables and write them under `out_dir`. `on_ray`: the jobs
    run on actors of the connected Ray cluster, `workers` of them; their buffers must then be
    reachable from every node (`memory://`: in each actor; http://: a shared service).
    `resume`: jobs whose records an earlier run left under `out_dir` are not run again.
    `probe`: the memory probe agent scored on fresh instances (None: no probe table)."""
    from scorecard.client.local import local_service

    if on_ray and memory == "serve":
        raise ValueError(
            "memory 'serve' starts a service on this machine's loopback, which the "
            "cluster's other nodes cannot reach: use memory:// (each evaluation "
            "keeps its buffer in its actor) or a service's http:// address"
        )

    out = Path(out_dir or f"results/{mode}")
    out.mkdir(parents=True, exist_ok=True)
    start = time.time()
    server = local_service() if memory == "serve" else nullcontext(memory)
    with server as address:
        if memory == "serve":
            echo(f"memory service started at {address}")
        planned = plan(mode, episodes, seeds, address, checkpoints, tables, set_seed)
        missing = sorted({j.checkpoint for *_, j in planned if not Path(j.checkpoint).exists()})
        if missing:
            raise FileNotFoundError("missing checkpoints: " + ", ".join(missing))
        # Tables share columns (Table V's first two are Table III's): run each job once.
        unique: dict[str, EvalJob] = {}
        for *_, job in planned:
            unique.setdefault(_job_key(job), job)
        done = kept_results(out, unique) if resume else {}
        todo = [key for key in unique if key not in done]
        where = ("Ray actor" if on_ray else "worker") + ("s" if workers != 1 else "")
        echo(
            f"{len(unique)} evaluations ({len(planned)} table cells), {len(done)} kept from "
            f"an earlier run, {workers} {where}"
        )
        done.update(zip(todo, _run_all([unique[k] for k in todo], workers, progress, on_ray)))
        results = [done[_job_key(j)] for *_, j in planned]
        latency = latency_table(address if address.startswith("http") else None)
    texts, summaries = build_tables(planned, results)
    write_records(planned, results, out)
    for name, columns in summaries.items():
        plot_table(name, columns, out / f"{name}.png")
    memory_runs = sorted({j.checkpoint for *_, j in planned if j.setting != "baseline"})
    texts["influence"] = influence_table(memory_runs, influence_episodes)
    if probe is not None:  # the probe agent ships as a release model; a missing one is an error
        texts["probe"] = probe_table(probe, "memory://", probe_instances)
    for name, text in texts.items():
        (out / f"{name}.md").write_text(text)
    latency = (
        "Query latency through the client SDK (batch 1, K = 5, key size 64, "
        "300 queries per size; paper: 0.10-0.125 ms, flat)\n\n" + latency
    )
    (out / "latency.md").write_text(latency)
    (out / "results.json").write_text(
        json.dumps(
            [
                {
                    "table": t.name,
                    "column": c.label,
                    "seed": s,
                    **{k: r[k] for k in ("job", "summary", "memory", "global_step")},
                }
                for (t, c, s, _), r in zip(planned, results)
            ],
            indent=1,
        )
    )
    minutes = (time.time() - start) / 60
    texts["latency"] = latency
    command = (
        f"scorecard reproduce --mode {mode}"
        + (f" --tables {','.join(tables)}" if tables else "")
        + (f" --episodes {episodes}" if episodes else "")
        + (f" --seeds {','.join(map(str, seeds))}" if seeds else "")
        + (f" --set-seed {set_seed}" if set_seed else "")
        + (f" --out {out_dir}" if out_dir else "")
        + (" --resume" if resume else "")
    )
    (out / "README.md").write_text(
        f"# `{command}`\n\nWall time {minutes:.1f} min, {workers} {where}.\n\n"
        + "\n".join(texts[k] for k in texts if k not in ("latency", "influence", "probe"))
        + "\n## How much the memory moves the policy\n\n"
        + texts["influence"]
        + ("\n## The memory probe\n\n" + texts["probe"] if "probe" in texts else "")
        + "\n## Query latency\n\n"
        + latency
    )
    return texts
