"""Command-line mistakes (an unknown option, a missing argument, a value of the wrong type, an
unknown subcommand) are told on one line, as every other error is, and exit 2."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from tests.conftest import REPO

CASES = [
    ("annotate", ["--bogus", "x"], "No such option: --bogus"),
    ("annotate", [], "Missing argument 'source'"),
    (
        "annotate",
        ["x", "--window", "abc"],
        "Invalid value for '--window': 'abc' is not a valid int",
    ),
    ("annotate", ["x", "--window"], "Option '--window' requires an argument"),
    ("annotate", ["x", "y"], "Got unexpected extra argument(s) (y)"),
    ("annotate", ["x", "--q", "high"], "Invalid value for '--q'"),
    ("view", ["--bogus"], "No such option: --bogus"),
    ("view", ["--connect"], "Option '--connect' requires an argument"),
    ("train", ["--labels", "l.zarr", "--steps", "many"], "Invalid value for '--steps'"),
    ("train", ["--bogus"], "No such option: --bogus"),
    ("bench", ["nope"], "No such command 'nope'"),
    ("bench", ["run", "--seeds", "three"], "Invalid value for '--seeds'"),
    ("bench", ["demos", "--bogus"], "No such option: --bogus"),
]


def app_of(module: str) -> object:
    commands = importlib.import_module(f"skip_cli.commands.{module}")
    return commands.main if module == "bench" else commands.app


@pytest.mark.parametrize(("module", "args", "message"), CASES)
def test_a_usage_error_is_one_line(module: str, args: list[str], message: str) -> None:
    command = f"skip-{module}"
    result = CliRunner().invoke(app_of(module), args, prog_name=command)
    assert result.exit_code == 2, result.output
    assert result.stdout == ""
    line = result.stderr.strip()
    assert "\n" not in line, line
    assert line.startswith(f"{command}: error: {message}"), line
    # Every one ends with where to look, also those Click raises without a context (an
    # option missing its value).
    sub = f" {args[0]}" if module == "bench" and args[0] in ("run", "demos") else ""
    assert line.endswith(f"; see '{command}{sub} -h'"), line
    assert "Traceback" not in result.stderr and "╭" not in result.stderr


def test_the_hint_names_the_subcommand() -> None:
    result = CliRunner().invoke(app_of("bench"), ["run", "--bogus"], prog_name="skip-bench")
    assert result.exit_code == 2
    assert result.stderr.strip().endswith("; see 'skip-bench run -h'"), result.stderr


def test_help_and_a_bare_group_still_show_the_help() -> None:
    for module in ("annotate", "view", "train", "bench"):
        result = CliRunner().invoke(app_of(module), ["-h"], prog_name=f"skip-{module}")
        assert result.exit_code == 0, result.output
        assert f"Usage: skip-{module}" in result.stdout
    bare = CliRunner().invoke(app_of("bench"), [], prog_name="skip-bench")
    assert bare.exit_code == 2
    assert "Usage: skip-bench" in bare.stdout and "demos" in bare.stdout


def test_the_console_script_reports_on_one_line() -> None:
    """skip-annotate's own entry point, which parses simple command lines itself, hands a
    mistake to the same one-line report."""
    result = subprocess.run(
        [sys.executable, "-c", "from skip_cli.commands.annotate import main; main()", "--bogus"],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=60,
    )
    assert result.returncode == 2, result.stderr
    assert result.stdout == ""
    line = result.stderr.strip()
    assert "\n" not in line and line.startswith("skip-annotate: error: No such option: --bogus")
