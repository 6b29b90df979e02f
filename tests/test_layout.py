"""The folder layout is the architecture. The import rules are import-linter contracts in
pyproject.toml (`[tool.importlinter]`, run by tests/test_tools.py); this file checks that they
catch what they are meant to, and what a static import graph cannot see."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "scorecard"

# One import that each contract (by its id) forbids, written into a copy of the package (file, line).
BROKEN = {
    "layers": ("trainer/train.py", "import scorecard.cli.main"),
    "service": ("service/codec.py", "import torch"),
    "client": ("client/types.py", "from scorecard.service.api import create_app"),
    "simulator": ("simulator/metrics.py", "import torch"),
    "memory-layers": ("trainer/memory/runtime.py", "from .deploy import MemoryPolicy"),
    "studies": ("trainer/memory/runtime.py", "import scorecard.studies.reproduce"),
    "trainer-layers": ("trainer/ray_jobs.py", "from .memory.evaluate import run_job"),
    "trainer-memory": ("trainer/memory/runtime.py", "from scorecard.service.engine import topk"),
    "trainer-simulator": ("trainer/memory/deploy.py", "def f():\n    from ... import simulator"),
}

_LINT_COPY = """
import sys
from pathlib import Path
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path({src!r})]
sys.path.insert(0, {copy!r})
from importlinter.cli import lint_imports
sys.exit(lint_imports(config_filename={config!r}, limit_to_contracts=({contract!r},), no_cache=True, no_logo=True))
"""


@pytest.mark.parametrize("contract", sorted(BROKEN))
def test_a_broken_import_breaks_its_contract(contract: str, tmp_path: Path) -> None:
    """lint-imports, this contract alone, on a copy of the package with one import it forbids."""
    copy = tmp_path / "scorecard"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    file, line = BROKEN[contract]
    with open(copy / file, "a") as f:
        f.write("\n" + line + "\n")
    code = _LINT_COPY.format(
        src=str(PACKAGE.parent), copy=str(tmp_path), config=str(ROOT / "pyproject.toml"), contract=contract
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert out.returncode == 1 and "1 broken" in out.stdout, out.stdout + out.stderr


def test_only_the_gate_imports_by_name() -> None:
    """Imports spelled as a call (`importlib.import_module`, `__import__`) are invisible to the
    import graph: only the trainer's simulator gate uses them."""
    gate = PACKAGE / "trainer" / "envs.py"
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Call):
                func = node.func
                called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
                if called in ("import_module", "__import__") and path != gate:
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno} imports by name")
    assert not bad, "\n".join(bad)


def test_the_gate_exports_what_it_lists() -> None:
    from scorecard.trainer import envs

    missing = [name for name in envs.__all__ if getattr(envs, name, None) is None]
    assert not missing, missing


def test_client_import_does_not_pull_the_web_stack() -> None:
    code = (
        "import sys, scorecard.client; "
        "print(sorted(m for m in ('fastapi', 'uvicorn', 'starlette', 'torch') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_dockerfile_and_compose() -> None:
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    instructions = [line.split(None, 1) for line in dockerfile.splitlines() if line and not line.startswith(("#", " "))]
    keywords = [i[0] for i in instructions]
    user = [rest for kw, rest in instructions if kw == "USER"]
    assert user and user[-1].strip() not in ("root", "0"), "the service must not run as root"
    assert "HEALTHCHECK" in keywords and "/readyz" in dockerfile
    assert 'VOLUME ["/data"]' in dockerfile and '--data-dir", "/data"' in dockerfile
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
