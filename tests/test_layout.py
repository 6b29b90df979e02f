"""The folder layout is the architecture: these import rules keep it so."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "scorecard"

FORBIDDEN = {
    "service": ("scorecard.trainer", "scorecard.simulator", "scorecard.client", "torch"),
    "client": ("scorecard.trainer", "scorecard.simulator", "fastapi", "uvicorn", "starlette", "scorecard.service.api"),
    "simulator": ("scorecard.trainer", "scorecard.service", "scorecard.client", "torch"),
    "trainer": ("scorecard.service",),  # memory only through scorecard.client
}


# The trainer reaches the simulator through this one module (it re-exports what the rest needs).
SIMULATOR_GATE = PACKAGE / "trainer" / "envs.py"


def module_name(path: Path) -> str:
    """The dotted name a project file installs as: src/scorecard/trainer/memory/fleet.py -> scorecard.trainer.memory.fleet."""
    parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(["scorecard", *parts])


def imports_of(path: Path) -> set[str]:
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    return imports_in(path.read_text(), package, str(path))


def imports_in(source: str, package: str, filename: str = "<source>") -> set[str]:
    """Every module the source imports, relative imports resolved against `package` and
    `from A import B` counted as A and A.B (B may be a module: `from scorecard import simulator`);
    `importlib.import_module` and `__import__` with a literal name count too."""
    tree = ast.parse(source, filename=filename)
    parts = package.split(".")
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else [])) \
                if node.level else (node.module or "")
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names if alias.name != "*")
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if called in ("import_module", "__import__"):
                names.add(node.args[0].value)
    return names


def _imports(names: set[str], prefix: str) -> bool:
    return any(name == prefix or name.startswith(prefix + ".") for name in names)


@pytest.mark.parametrize("folder", sorted(FORBIDDEN))
def test_forbidden_imports(folder: str) -> None:
    bad = []
    for path in sorted((PACKAGE / folder).rglob("*.py")):
        for name in imports_of(path):
            if any(name == f or name.startswith(f + ".") for f in FORBIDDEN[folder]):
                bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not bad, "\n".join(bad)


def test_the_trainer_reaches_the_simulator_through_one_module() -> None:
    bad = [f"{path.relative_to(ROOT)} imports the simulator (go through src/scorecard/trainer/envs.py)"
           for path in sorted((PACKAGE / "trainer").rglob("*.py"))
           if path != SIMULATOR_GATE and _imports(imports_of(path), "scorecard.simulator")]
    assert not bad, "\n".join(bad)
    assert _imports(imports_of(SIMULATOR_GATE), "scorecard.simulator")


def test_the_gate_exports_what_it_lists() -> None:
    from scorecard.trainer import envs

    missing = [name for name in envs.__all__ if getattr(envs, name, None) is None]
    assert not missing, missing


def test_the_import_scan_sees_every_spelling() -> None:
    """The rules above hold only if the scan catches each way of spelling an import."""
    spellings = ["import scorecard.simulator", "from scorecard.simulator.metrics import aggregate",
                 "from scorecard import simulator", "from ...simulator import SimConfig",
                 "def f():\n    from ... import simulator", "importlib.import_module('scorecard.simulator.vector_env')"]
    for code in spellings:  # as if in trainer/memory/
        assert _imports(imports_in(code, "scorecard.trainer.memory"), "scorecard.simulator"), code
    assert not _imports(imports_in("from ..envs import get_episode_set", "scorecard.trainer.memory"),
                        "scorecard.simulator")
    assert not _imports(imports_of(PACKAGE / "trainer" / "train.py"), "scorecard.simulator")


def test_client_import_does_not_pull_the_web_stack() -> None:
    code = "import sys, scorecard.client; print(sorted(m for m in ('fastapi', 'uvicorn', 'starlette', 'torch') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_dockerfile_and_compose() -> None:
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    instructions = [line.split(None, 1) for line in dockerfile.splitlines() if line and not line.startswith(("#", " "))]
    keywords = [i[0] for i in instructions]
    user = [rest for kw, rest in instructions if kw == "USER"]
    assert user and user[-1].strip() not in ("root", "0"), "the service must not run as root"
    assert "HEALTHCHECK" in keywords and "/readyz" in dockerfile
    assert 'VOLUME ["/data"]' in dockerfile and "--data-dir\", \"/data\"" in dockerfile
    for kw, rest in instructions:
        if kw == "COPY":
            for src in rest.split()[:-1]:
                assert (ROOT / src).exists(), f"COPY source {src} does not exist"
    # the healthcheck's inline Python must at least compile
    health_line = next(line for line in dockerfile.splitlines() if 'CMD python -c "' in line)
    health = health_line.split('CMD python -c "', 1)[1].rsplit('"', 1)[0]
    compile(health, "healthcheck", "exec")

    compose = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    service = compose["services"]["memory"]
    assert any(v.endswith(":/data") for v in service["volumes"])
    assert service["volumes"][0].split(":")[0] in compose["volumes"]
    assert service["build"]["dockerfile"] == "docker/Dockerfile"


def test_serve_accepts_the_docker_entrypoint_flags() -> None:
    out = subprocess.run([sys.executable, "-m", "scorecard.cli.main", "serve", "--help"], capture_output=True,
                         text=True, check=True)  # fmt: skip
    for flag in ("--host", "--port", "--data-dir", "--keys-file", "--insecure"):
        assert flag in out.stdout, flag
