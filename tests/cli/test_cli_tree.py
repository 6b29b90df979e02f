"""The `scorecard` command tree: one mounting pattern, every command reachable with a working
--help and documented options, and help that loads none of the heavy parts."""

from __future__ import annotations

import importlib
import subprocess
import sys
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from scorecard.cli.main import app

# Command lines that README, docs, tests and CI use: they must keep working.
TOP_LEVEL = {"serve", "demo", "train", "eval", "compare", "outcomes", "plot", "table1", "reproduce", "fleet",
             "sim", "memory"}
GROUPS = {"sim": {"episodes", "render", "baselines"}, "memory": {"stats", "export", "import", "relabel"}}
HEAVY = ("torch", "pymunk", "numba", "gymnasium", "scipy", "fastapi", "uvicorn", "scorecard.simulator",
         "scorecard.trainer")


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
    for path, command in TREE:  # no raw-argument forwarding anywhere
        assert not command.context_settings.get("ignore_unknown_options"), path
        assert not command.context_settings.get("allow_extra_args"), path


@pytest.mark.parametrize("path", [p for p, _ in TREE], ids=lambda p: " ".join(p) or "scorecard")
def test_help_of_every_command(path: tuple[str, ...]) -> None:
    res = CliRunner().invoke(app, [*path, "--help"])
    assert res.exit_code == 0, res.output
    assert "Usage:" in res.output and "--help" in res.output


def test_every_command_and_option_says_what_it_is() -> None:
    missing = []
    for path, command in TREE:
        if not path:
            continue
        if not (command.help or "").strip():
            missing.append(" ".join(path))
        for param in command.params:
            if param.name not in ("help", "install_completion", "show_completion") and \
                    not (getattr(param, "help", None) or "").strip():
                missing.append(f"{' '.join(path)} {param.name}")
    assert not missing, missing


@pytest.mark.parametrize("args", [["--help"], ["serve", "--help"], ["sim", "--help"], ["train", "--help"]],
                         ids=" ".join)
def test_help_loads_no_heavy_module(args: list[str]) -> None:
    code = ("import sys\nfrom scorecard.cli.main import main\n"
            f"sys.argv = ['scorecard', *{args!r}]\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert "Usage:" in out.stdout
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout.strip().splitlines()[-1]
