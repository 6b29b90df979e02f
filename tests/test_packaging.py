"""Packaging by role: the memory service and the SDK install and run without the training stack.

Each role runs in a fresh interpreter in which the training stack, and every other library that
the role's install would not bring, cannot be imported (as if it were not installed): the service
builds its app through its own entry point's module, the SDK
stores and queries (embedded) and builds its async client. Then every library that the run
loaded must come from what `pip install 'scorecard[<role>]'` installs: the base, that extra,
and their own requirements.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from importlib.metadata import PackageNotFoundError, distribution, packages_distributions
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
TRAINING_STACK = ("torch", "pymunk", "numba", "llvmlite", "gymnasium", "scipy", "skfmm", "matplotlib", "PIL")

_PRELUDE = """
import json, sys
BLOCKED = {blocked!r}

class NotInstalled:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)

sys.meta_path.insert(0, NotInstalled())
AT_START = set(sys.modules)  # what site hooks (.pth files) load in any interpreter
"""

_EPILOGUE = """
loaded = sorted({name.split(".")[0] for name in set(sys.modules) - AT_START} - set(sys.stdlib_module_names))
print(json.dumps(loaded))
"""

ROLES = {
    "service": """
import scorecard.service.__main__  # what `python -m scorecard.service` (and the Docker image) runs
from scorecard.service.api import create_app
from scorecard.service.config import Settings
app = create_app(Settings(data_dir=None))
assert "/readyz" in app.openapi()["paths"]
""",
    "client": """
import numpy as np
from scorecard.client import AsyncMemoryClient, MemoryClient
with MemoryClient("memory://") as mem:
    mem.create_buffer("b", dim=2, num_actions=3)
    mem.store("b", np.eye(2), [0, 1], [0.5, -0.5])
    assert mem.query("b", [1.0, 0.0], k=1).ids.tolist() == [[1]]
AsyncMemoryClient("http://127.0.0.1:1")  # builds its session on first use: no network here
""",
}


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _installed_by(extras: set[str]) -> set[str]:
    """Distributions `pip install 'scorecard[extras]'` brings: the declared ones and their own needs."""
    project = _project()
    todo = [Requirement(f"scorecard[{','.join(sorted(extras))}]")]
    seen: set[tuple[str, frozenset[str]]] = set()
    names: set[str] = set()
    while todo:
        req = todo.pop()
        name = canonicalize_name(req.name)
        if (name, frozenset(req.extras)) in seen:
            continue
        seen.add((name, frozenset(req.extras)))
        names.add(name)
        if name == "scorecard":
            needs = list(project["dependencies"])
            needs += [r for extra in req.extras for r in project["optional-dependencies"][extra]]
        else:
            try:
                needs = distribution(name).requires or []
            except PackageNotFoundError:  # an optional dependency of a dependency, not installed here
                continue
        for text in needs:
            need = Requirement(text)
            if need.marker is None or any(need.marker.evaluate({"extra": e}) for e in (req.extras or {""})):
                todo.append(need)
    return names


def _not_installed_by(installed: set[str], owners: dict[str, list[str]]) -> set[str]:
    """Top-level modules of this environment that the role's install would not have: the
    training stack, and every module no distribution of `installed` ships (packages such as a
    test tool's bring modules that others import only when present)."""
    foreign = {
        module
        for module, dists in owners.items()
        if module != "scorecard" and not {canonicalize_name(d) for d in dists} & installed
    }
    return foreign | set(TRAINING_STACK)


@pytest.mark.parametrize("role", sorted(ROLES))
def test_role_runs_without_the_training_stack_and_declares_what_it_loads(role: str) -> None:
    installed = _installed_by({role})
    assert not installed & {"torch", "pymunk", "numba", "gymnasium", "scipy", "matplotlib"}, installed
    owners = packages_distributions()
    prelude = _PRELUDE.format(blocked=tuple(sorted(_not_installed_by(installed, owners))))
    run = subprocess.run([sys.executable, "-c", prelude + ROLES[role] + _EPILOGUE],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    loaded = set(json.loads(run.stdout.splitlines()[-1]))
    assert not loaded & set(TRAINING_STACK)
    for module in loaded - {"scorecard"}:
        dists = {canonicalize_name(d) for d in owners.get(module, [])}
        if dists:  # modules that no distribution ships are extension internals (cython_runtime, ...)
            assert dists & installed, f"the {role} loads {module!r} ({dists}), which scorecard[{role}] does not install"


def test_training_extra_installs_the_whole_stack() -> None:
    assert {"torch", "pymunk", "numba", "gymnasium", "fastapi", "aiohttp"} <= _installed_by({"train"})
    assert _installed_by({"all"}) >= _installed_by({"train"})


def test_docker_image_installs_the_service_with_the_compiled_top_k_and_checks_readiness() -> None:
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    installs = [line for line in dockerfile.splitlines() if "pip install" in line]
    assert installs == ["RUN pip install '.[service,fast]'"], installs
    image = _installed_by({"service", "fast"})
    assert "numba" in image and not image & {"torch", "pymunk", "gymnasium"}, image
    assert "torch" not in dockerfile.replace("no torch", "")
    entrypoint_line = next(line for line in dockerfile.splitlines() if line.startswith("ENTRYPOINT"))
    entrypoint = json.loads(entrypoint_line.split(None, 1)[1])
    assert entrypoint[:3] == ["python", "-m", "scorecard.service"]
    health = next(line for line in dockerfile.splitlines() if "CMD python -c" in line)
    assert "http://127.0.0.1:8750/readyz" in health and entrypoint[entrypoint.index("--port") + 1] == "8750"
