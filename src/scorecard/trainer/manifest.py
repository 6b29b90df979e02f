"""The shipped runs: checkpoints/manifest.yaml names every run folder under checkpoints/ and
models/ with its role, recipe, base and seeds, so a reader finds a run by what it is for and
follows a recorded `init_from` to the run it names today.

A run's `path` may hold `{seed}` (one folder per seed); `base` and `control` name other runs of
the manifest by path (`{seed}` filled with the same seed), or a base that is not shipped
(`unshipped`). A recorded `init_from` resolves through `moved` (folders renamed since the run was
trained) to a run of the manifest.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .rundir import RunDir

MANIFEST = Path("checkpoints/manifest.yaml")  # relative to the repository root

Role = Literal["release model", "baseline", "memory agent", "control", "ablation"]


class Run(BaseModel):
    """One shipped run, or one per seed (`{seed}` in its path)."""

    model_config = ConfigDict(extra="forbid")

    path: str = Field(description="the run folder, relative to the repository root; {seed}: one per seed")
    role: Role
    what: str = Field(description="one line: what the run is")
    recipe: str = Field(description="the configs/*.yaml it was trained with")
    overrides: list[str] = Field([], description="`--set KEY=VALUE` on the recipe")
    seeds: list[int] = Field(min_length=1)
    base: str | None = Field(description="the run it was fine-tuned from; None: from scratch")
    control: str | None = Field(None, description="the run it is compared against")
    weights: str | None = Field(
        None, description="a release card whose weights are another run's folder (kept once in the tree)"
    )
    read_by: str = Field(description="what reads it: tables, commands, studies")

    @model_validator(mode="after")
    def _one_folder_per_seed(self) -> Run:
        if len(self.seeds) > 1 and "{seed}" not in self.path:
            raise ValueError(f"runs[{self.path}]: several seeds need {{seed}} in the path")
        return self

    def folders(self) -> list[str]:
        return [self.path.format(seed=s) for s in self.seeds]

    def of_seed(self, field: str | None, seed: int) -> str | None:
        """`base`, `control` or `weights` for one seed."""
        return None if field is None else field.format(seed=seed)

    def weights_dir(self, seed: int) -> RunDir:
        """The folder that holds this run's model.pt: its own, or the run its card names."""
        return RunDir(self.of_seed(self.weights, seed) or self.path.format(seed=seed))


class Unshipped(BaseModel):
    """A base that is not in the tree: how it was made, and the path its runs recorded."""

    model_config = ConfigDict(extra="forbid")

    name: str
    recorded: str = Field(description="the run folder the runs trained from it record")
    what: str
    recipe: str
    overrides: list[str] = []
    seed: int
    base: str | None
    history: str | None = Field(
        None, description="REV:FOLDER, where git history keeps its run folder (`git show REV:FOLDER/model.pt`)"
    )


class Manifest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    moved: dict[str, str] = Field({}, description="recorded run folder -> the shipped run it is now")
    unshipped: list[Unshipped] = []
    runs: list[Run]

    @model_validator(mode="after")
    def _names_resolve(self) -> Manifest:
        paths = {r.path for r in self.runs}
        if len(paths) != len(self.runs):
            raise ValueError("runs: a path is listed twice")
        names = {u.name for u in self.unshipped}
        for run in self.runs:
            for field in ("base", "control", "weights"):
                target = getattr(run, field)
                if target is not None and target not in paths and target not in names:
                    raise ValueError(
                        f"runs[{run.path}].{field}: {target!r} is neither a run of the manifest nor an unshipped base"
                    )
        for base in self.unshipped:
            if base.base is not None and base.base not in paths and base.base not in names:
                raise ValueError(
                    f"unshipped[{base.name}].base: {base.base!r} is neither a run of the manifest nor an unshipped base"
                )
        for old, new in self.moved.items():
            if new not in paths:
                raise ValueError(f"moved[{old}]: {new!r} is not a run of the manifest")
        return self

    def run(self, path: str) -> Run:
        for run in self.runs:
            if path in (run.path, *run.folders()):
                return run
        raise KeyError(f"{path} is not a run of the manifest")

    def resolve(self, recorded: str) -> str:
        """A recorded `init_from` (a model.pt or its folder) as the folder it names today: a run
        of the manifest, or an unshipped base's name."""
        folder = str(Path(recorded).parent) if recorded.endswith(".pt") else recorded
        folder = self.moved.get(folder, folder)
        for base in self.unshipped:
            if base.recorded == folder:
                return base.name
        return folder


def load_manifest(path: str | Path = MANIFEST) -> Manifest:
    import yaml

    return Manifest.model_validate(yaml.safe_load(Path(path).read_text()))


def _recipe(recipe: str, overrides: list[str]) -> str:
    return " ".join([f"`{recipe}`", *(f"`--set {o}`" for o in overrides)])


def _name(manifest: Manifest, target: str | None, seeds: list[int] | None = None) -> str:
    if target is None:
        return "-"
    if seeds is not None and len(seeds) == 1:
        target = target.format(seed=seeds[0])
    shipped = target in {r.path for r in manifest.runs}
    return f"`{target}`" if shipped else f"{target} (not shipped)"


def runs_table(manifest: Manifest) -> str:
    """The markdown table of the shipped runs (checkpoints/README.md shows it)."""
    lines = [
        "| folder | role | what | recipe | base | control | seeds | read by |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for run in manifest.runs:
        weights = run.weights
        if weights and len(run.seeds) == 1:
            weights = weights.format(seed=run.seeds[0])
        folder = f"`{run.path}`" + (f" (weights: `{weights}`)" if weights else "")
        lines.append(
            f"| {folder} | {run.role} | {run.what} | {_recipe(run.recipe, run.overrides)} | "
            f"{_name(manifest, run.base, run.seeds)} | {_name(manifest, run.control, run.seeds)} | "
            f"{', '.join(map(str, run.seeds))} | {run.read_by} |"
        )
    return "\n".join(lines) + "\n"


def bases_table(manifest: Manifest) -> str:
    """The markdown table of what a recorded init_from names that is not a shipped folder: the
    bases not shipped, and the folders renamed since."""
    lines = ["| recorded init_from | is | how it was made | in git history |", "|---|---|---|---|"]
    for old, new in manifest.moved.items():
        lines.append(f"| `{old}` | `{new}` (renamed; the same model.pt) | | |")
    for base in manifest.unshipped:
        lines.append(
            f"| `{base.recorded}` | {base.name} (not shipped): {base.what} | "
            f"{_recipe(base.recipe, base.overrides)}, seed {base.seed}, from "
            f"{_name(manifest, base.base) if base.base else 'scratch'} | "
            + (f"`{base.history}`" if base.history else "-")
            + " |"
        )
    return "\n".join(lines) + "\n"
