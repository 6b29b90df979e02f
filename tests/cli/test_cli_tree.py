"""The `scorecard` command tree: one mounting pattern, every command reachable with a working
--help and documented options, and help that loads none of the heavy parts."""

from __future__ import annotations

import importlib
import os
import re
import subprocess
import sys
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from scorecard.cli.main import app

# Command lines that README, docs, tests and CI use: they must keep working.
TOP_LEVEL = {
    "serve",
    "demo",
    "train",
    "eval",
    "compare",
    "outcomes",
    "plot",
    "table1",
    "reproduce",
    "curate-effect",
    "fleet",
    "sim",
    "memory",
    "models",
    "shards",
}
GROUPS = {
    "fleet": {"run", "compare", "pool"},
    "sim": {"episodes", "render", "baselines"},
    "memory": {"stats", "export", "import", "relabel"},
}
FORWARDING = {("serve",)}  # hands its arguments to the service's own parser (python -m scorecard.service)
HEAVY = (
    "torch",
    "pymunk",
    "numba",
    "gymnasium",
    "scipy",
    "fastapi",
    "uvicorn",
    "scorecard.simulator",
    "scorecard.trainer",
)


def command_paths(command: Any, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], Any]]:
    """Every command and group (click objects; a group has `commands`) of the tree with the words
    that reach it."""
    out = [(path, command)]
    if hasattr(command, "commands"):
        for name, sub in sorted(command.commands.items()):
            out += command_paths(sub, path + (name,))
    return out


TREE = command_paths(typer.main.get_command(app))


def test_every_part_is_mounted_one_way() -> None:
    # The root holds no commands of its own and splices none: each part is a module's typer app,
    # mounted with add_typer (named: a group; unnamed: its commands at the top level).
    assert app.registered_commands == []
    for group in app.registered_groups:
        module = importlib.import_module(group.typer_instance.registered_commands[0].callback.__module__)
        assert module.__name__.startswith("scorecard.cli.") and module.app is group.typer_instance
    top = typer.main.get_command(app)
    assert TOP_LEVEL <= set(top.commands)
    for name, commands in GROUPS.items():
        assert commands <= set(top.commands[name].commands), name
    for path, command in TREE:  # no raw-argument forwarding but serve's
        forwards = path in FORWARDING
        assert bool(command.context_settings.get("ignore_unknown_options")) is forwards, path
        assert bool(command.context_settings.get("allow_extra_args")) is forwards, path


@pytest.mark.parametrize("path", [p for p, _ in TREE], ids=lambda p: " ".join(p) or "scorecard")
def test_help_of_every_command(path: tuple[str, ...]) -> None:
    res = CliRunner().invoke(app, [*path, "--help"])
    assert res.exit_code == 0, res.output
    assert "usage:" in res.output.lower() and "--help" in res.output


def test_every_command_and_option_says_what_it_is() -> None:
    missing = []
    for path, command in TREE:
        if not path:
            continue
        if not (command.help or "").strip():
            missing.append(" ".join(path))
        for param in command.params:
            if (
                param.name not in ("help", "install_completion", "show_completion")
                and not (getattr(param, "help", None) or "").strip()
            ):
                missing.append(f"{' '.join(path)} {param.name}")
    assert not missing, missing


@pytest.mark.parametrize(
    "args",
    [["--help"], ["serve", "--help"], ["sim", "--help"], ["train", "--help"], ["fleet", "run", "--help"]],
    ids=" ".join,
)
def test_help_loads_no_heavy_module(args: list[str]) -> None:
    code = (
        "import sys\nfrom scorecard.cli.main import main\n"
        f"sys.argv = ['scorecard', *{args!r}]\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert "usage:" in out.stdout.lower()
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout.strip().splitlines()[-1]


def test_serve_takes_the_flags_of_the_service_entry_point() -> None:
    # One parser: `scorecard serve --help` is `python -m scorecard.service --help` but for its name.
    env = {k: v for k, v in os.environ.items() if not k.startswith("SCORECARD_")}
    outputs = [
        subprocess.run(
            [sys.executable, "-m", *module, "--help"], capture_output=True, text=True, check=True, timeout=60, env=env
        ).stdout
        for module in (["scorecard.cli.main", "serve"], ["scorecard.service"])
    ]
    flags = [set(re.findall(r"--[a-z][a-z-]*", out)) for out in outputs]
    assert flags[0] == flags[1]
    for flag in (
        "--host",
        "--port",
        "--data-dir",
        "--in-memory",
        "--keys-file",
        "--api-keys",
        "--insecure",
        "--durability",
        "--log-level",
        "--access-log",
        "--shard",
        "--blas-threads",
        "--otel",
    ):
        assert flag in outputs[0], flag
    assert outputs[0].startswith("usage: scorecard serve")
    bad = subprocess.run(
        [sys.executable, "-m", "scorecard.cli.main", "serve", "--no-such-flag"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert bad.returncode == 2 and "--no-such-flag" in bad.stderr
    bad = subprocess.run(
        [sys.executable, "-m", "scorecard.cli.main", "serve", "--in-memory", "--durability", "sometimes"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert bad.returncode == 2 and "invalid setting" in bad.stderr and "durability" in bad.stderr
