"""`scorecard models`: the release models under models/, one folder each, with a model card.

A release folder holds README.md, the model card: a YAML front matter (name, task,
observation, config, steps, wall time, base model, headline, metrics) and then prose; results/;
and the run's files (src/scorecard/trainer/rundir.py: model.pt, config.yaml, meta.json,
buffer.scorecard for memory agents). A card whose run ships under checkpoints/ names that folder
as `weights` instead of holding a second copy of it (checkpoints/manifest.yaml lists both).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

if TYPE_CHECKING:  # `scorecard --help` loads no trainer module: RunDir is imported where used
    from scorecard.trainer.rundir import RunDir

MODELS_DIR = Path("models")  # relative to the repository root, like checkpoints/

# The checkpoints that commands take when none is given: every default of the command tree is
# one of these three (`scorecard models` prints them, README.md "Which model to use" lists them).
# The best paper-faithful release model: `scorecard eval` and `scorecard table1`.
DEFAULT_MODEL = "navigator"
# Each is a release model's weights, spelled out so that the command tree loads without the
# trainer (tests/cli/test_models_cli.py checks each against its card).
DEFAULT_CHECKPOINT = MODELS_DIR / DEFAULT_MODEL / "model.pt"
# The memory agent, for the commands that need one (`scorecard demo`, `scorecard fleet run` and
# `compare`, `scorecard curate-effect`): the release model navigator-memory, the headline tables'
# memory agent (configs/memory_signal.yaml on models/navigator), seed 1, whose weights are that
# run's folder.
DEFAULT_MEMORY_AGENT = Path("checkpoints/memory_signal/seed1/model.pt")
# The site-memory agent (site-pose observation), for `scorecard demo --site`: the release model
# site-memory, whose weights are seed 1 of the site-memory runs.
SITE_MEMORY_AGENT = Path("checkpoints/site_memory/seed1/model.pt")
DEFAULTS = (
    (DEFAULT_CHECKPOINT, "eval, table1"),
    (DEFAULT_MEMORY_AGENT, "demo, fleet run, fleet compare, curate-effect"),
    (SITE_MEMORY_AGENT, "demo --site"),
)
# site-pose: the paper-faithful observation, plus the robot's pose on the site's map for its memory
OBSERVATIONS = ("paper-faithful", "route-hint", "site-pose")
# Result metrics in the order of the paper's tables: (card key, summary key, scale).
CARD_METRICS = (
    ("SR", "success", 100.0),
    ("SPL", "spl", 100.0),
    ("SCT", "sct", 100.0),
    ("HC", "human_collisions", 1.0),
    ("EC", "env_collisions", 1.0),
)


class CardError(ValueError):
    """A model folder without a readable card, or a name that is not a release model."""


@dataclass(frozen=True)
class ReleaseModel:
    name: str
    folder: Path
    card: dict[str, Any]  # the front matter
    text: str  # the whole README.md
    run: RunDir  # where its weights are: the folder itself, or the run the card names as `weights`

    @property
    def checkpoint(self) -> Path:
        return self.run.model


def model_path(name: str = DEFAULT_MODEL, root: Path = MODELS_DIR) -> Path:
    """The checkpoint of a release model, by name."""
    return find_model(name, root).checkpoint


def read_card(folder: Path) -> ReleaseModel:
    """Parse a release folder's README.md: front matter between two `---` lines, then prose."""
    import yaml

    from scorecard.trainer.rundir import RunDir

    readme = RunDir(folder).card
    if not readme.is_file():
        raise CardError(f"{folder} has no README.md (model card)")
    text = readme.read_text()
    parts = text.split("\n---\n", 1)
    if not text.startswith("---\n") or len(parts) != 2:
        raise CardError(f"{readme} does not start with a YAML front matter between --- lines")
    card = yaml.safe_load(parts[0].removeprefix("---\n"))
    if not isinstance(card, dict) or card.get("name") != folder.name:
        raise CardError(f"{readme}: the front matter's name must be the folder's, {folder.name!r}")
    if card.get("observation") not in OBSERVATIONS:
        raise CardError(f"{readme}: observation must be one of {OBSERVATIONS}")
    weights = card.get("weights")
    if weights is not None and not isinstance(weights, str):
        raise CardError(f"{readme}: weights must be a run folder relative to the repository root")
    # `weights` is relative to the repository root, the folder that holds the models folder.
    run = RunDir(folder.parent.parent / weights) if weights else RunDir(folder)
    return ReleaseModel(folder.name, folder, card, text, run)


def release_models(root: Path = MODELS_DIR) -> list[ReleaseModel]:
    if not root.is_dir():
        raise CardError(f"no release models folder at {root} (run from the repository root, or pass --root)")
    return [read_card(d) for d in sorted(root.iterdir()) if d.is_dir()]


def find_model(name: str, root: Path = MODELS_DIR) -> ReleaseModel:
    models = {m.name: m for m in release_models(root)}
    if name not in models:
        raise CardError(f"no release model {name!r}; the release models are: " + ", ".join(sorted(models)))
    return models[name]


def format_cell(stat: dict[str, Any], scale: float) -> str:
    """One metric as the cards and the results tables print it: mean [95% CI]."""
    lo, hi = stat["ci95"]
    return f"{stat['mean'] * scale:.2f} [{lo * scale:.2f}, {hi * scale:.2f}]"


def card_metrics(results: Path) -> dict[str, dict[str, dict[str, Any]]]:
    """The card's `metrics` block from a results folder: results/seedK/<set>.json (what
    `scorecard eval ... --set-seed K --out results/seedK` writes) -> set_seed_K -> set -> cells."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    order = {"id": 0, "ood": 1, "nocrowd": 2}  # the paper's order, then any other file
    for path in sorted(results.glob("seed*/*.json"), key=lambda p: (p.parent.name, order.get(p.stem, 3), p.stem)):
        cells = summary_cells(json.loads(path.read_text())["summary"], path.stem)
        out.setdefault(f"set_seed_{path.parent.name.removeprefix('seed')}", {})[path.stem] = cells
    return out


def summary_cells(summary: dict[str, Any], episode_set: str) -> dict[str, Any]:
    """One results file's summary as the card's cells: episodes, then mean [95% CI] per metric."""
    cells: dict[str, Any] = {"episodes": summary["n"]}
    cells.update({key: format_cell(summary[name], scale) for key, name, scale in CARD_METRICS})
    if episode_set == "nocrowd":
        cells["HC"] = "n.a."  # nobody to collide with
    return cells


# A memory agent's arms in its card's `records` (arm -> set_seed_K -> set -> records file): the
# evaluation setting each arm's records must have been played with.
RECORD_ARMS = {"memory": "trained", "context0": "context0", "control": "baseline"}


def record_metrics(
    records: dict[str, dict[str, dict[str, str]]], repo: Path = Path(".")
) -> dict[str, dict[str, dict[str, dict[str, Any]]]]:
    """The card's `metrics` block from the committed evaluation records its `records` names
    (`scorecard reproduce`'s records/<table>/<column>-seedS.json, relative to `repo`): arm ->
    set_seed_K -> set -> cells. A file whose job is not that arm's setting, set seed or set is
    a CardError naming it."""
    out: dict[str, dict[str, dict[str, dict[str, Any]]]] = {}
    for arm, seeds in records.items():
        if arm not in RECORD_ARMS:
            raise CardError(f"records: unknown arm {arm!r}; the arms are {list(RECORD_ARMS)}")
        for set_seed, sets in seeds.items():
            for name, file in sets.items():
                payload = json.loads((repo / file).read_text())
                job = payload["job"]
                found = (job["setting"], f"set_seed_{job.get('set_seed', 0)}", job["episode_set"])
                if found != (RECORD_ARMS[arm], set_seed, name):
                    raise CardError(f"records.{arm}.{set_seed}.{name}: {file} holds {found}")
                out.setdefault(arm, {}).setdefault(set_seed, {})[name] = summary_cells(payload["summary"], name)
    return out


def results_table(block: dict[str, dict[str, dict[str, Any]]]) -> str:
    """The card's results table: one row per set seed and set, the metrics' cells."""
    keys = [key for key, *_ in CARD_METRICS]
    lines = [
        "| set seed | set | episodes | " + " | ".join(f"{k} {'↓' if k in ('HC', 'EC') else '↑'}" for k in keys) + " |",
        "|---|---|---:|" + "---|" * len(keys),
    ]
    for seed, sets in block.items():
        for name, cells in sets.items():
            lines.append(
                f"| {seed.removeprefix('set_seed_')} | `{name}` | {cells['episodes']} | "
                + " | ".join(str(cells[k]) for k in keys)
                + " |"
            )
    return "\n".join(lines) + "\n"


def records_table(block: dict[str, dict[str, dict[str, dict[str, Any]]]]) -> str:
    """A memory agent's results table: one row per arm, set seed and set."""
    keys = [key for key, *_ in CARD_METRICS]
    lines = [
        "| arm | set seed | set | episodes | "
        + " | ".join(f"{k} {'↓' if k in ('HC', 'EC') else '↑'}" for k in keys)
        + " |",
        "|---|---|---|---:|" + "---|" * len(keys),
    ]
    for arm, seeds in block.items():
        for seed, sets in seeds.items():
            for name, cells in sets.items():
                lines.append(
                    f"| {arm} | {seed.removeprefix('set_seed_')} | `{name}` | {cells['episodes']} | "
                    + " | ".join(str(cells[k]) for k in keys)
                    + " |"
                )
    return "\n".join(lines) + "\n"


app = typer.Typer(
    help="The release models: which to use, their cards and results.",
    invoke_without_command=True,
    no_args_is_help=False,
)

Root = Annotated[Path, typer.Option(help="The release models folder.")]


def _fail(exc: CardError) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(2)


@app.callback(invoke_without_command=True)
def list_models(ctx: typer.Context, root: Root = MODELS_DIR) -> None:
    """List the release models: name, observation and headline result."""
    if ctx.invoked_subcommand is not None:
        return
    from rich.console import Console
    from rich.table import Table

    try:
        models = release_models(root)
    except CardError as exc:
        _fail(exc)
    table = Table(
        "name",
        "observation",
        "headline",
        "weights",
        title=f"release models ({root}/NAME, the card's weights where it names them)",
    )
    for m in models:
        name = m.name + (" (default)" if m.name == DEFAULT_MODEL else "")
        table.add_row(name, m.card["observation"], str(m.card.get("headline", "")), str(m.checkpoint))
    Console(width=160).print(table)
    typer.echo("defaults: " + "; ".join(f"{path} ({commands})" for path, commands in DEFAULTS))
    typer.echo("`scorecard models show NAME` prints a model's card.")


@app.command()
def show(name: Annotated[str, typer.Argument(help="A release model's name.")], root: Root = MODELS_DIR) -> None:
    """Print a release model's card (its README.md)."""
    try:
        model = find_model(name, root)
    except CardError as exc:
        _fail(exc)
    typer.echo(model.text)


@app.command()
def metrics(
    results: Annotated[
        Path,
        typer.Argument(
            exists=True, help="A release model's results folder, or its card (README.md) that names records."
        ),
    ],
) -> None:
    """Print the card's `metrics:` block (YAML, for the front matter) and its results table
    (markdown), from a folder of `scorecard eval` output (results/seedK/<set>.json), or from the
    evaluation records a memory agent's card names (`records:`, paths from the repository root)."""
    import yaml

    if results.is_file():
        try:
            model = read_card(results.parent)
            if "records" not in model.card:
                raise CardError(f"{results} names no records")
            records = record_metrics(model.card["records"])
        except CardError as exc:
            _fail(exc)
        typer.echo(yaml.safe_dump({"metrics": records}, sort_keys=False, width=120, allow_unicode=True))
        typer.echo(records_table(records), nl=False)
        return
    block = card_metrics(results)
    if not block:
        typer.echo(f"error: no results/seedK/<set>.json files under {results}", err=True)
        raise typer.Exit(2)
    typer.echo(yaml.safe_dump({"metrics": block}, sort_keys=False, width=120, allow_unicode=True))
    typer.echo(results_table(block), nl=False)


@app.command()
def runs(
    manifest: Annotated[
        Path | None,
        typer.Option(
            exists=True, dir_okay=False, help="The manifest of the shipped runs (default: checkpoints/manifest.yaml)."
        ),
    ] = None,
) -> None:
    """Print the shipped runs (checkpoints/manifest.yaml: each run's role, recipe, base, control
    and seeds) and what a recorded init_from names when it is not a shipped folder, as markdown
    tables (checkpoints/README.md shows them)."""
    from pydantic import ValidationError

    from scorecard.trainer.manifest import MANIFEST, bases_table, load_manifest, runs_table

    manifest = manifest or MANIFEST
    try:
        loaded = load_manifest(manifest)
    except ValidationError as exc:
        typer.echo(f"error: {manifest}: {exc}", err=True)
        raise typer.Exit(2) from exc
    typer.echo(runs_table(loaded) + "\n" + bases_table(loaded), nl=False)
