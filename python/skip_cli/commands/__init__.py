"""The skip-cli commands, one Typer app per module (``skip-annotate``, ...).

Each module imports its heavy dependencies inside the command, so ``--help`` is instant.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any, NoReturn

import typer


def new_app(**settings: Any) -> typer.Typer:
    """A Typer app with what every skip-cli command shares: ``-h``, no shell completion,
    and plain tracebacks for the bugs that are not input errors."""
    return typer.Typer(
        add_completion=False,
        context_settings={"help_option_names": ["-h", "--help"]},
        pretty_exceptions_enable=False,
        **settings,
    )


def summary_table(title: str, rows: Iterable[tuple[str, str]]) -> None:
    """Print a two-column summary table (name, value) on stdout."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column("", style="bold")
    table.add_column("", justify="right")
    for name, value in rows:
        table.add_row(name, value)
    Console(soft_wrap=True).print(table)


def fail(command: str, message: str, code: int = 2) -> NoReturn:
    """Print one clear error line on stderr and exit with ``code`` (2: usage or input).
    A message that arrives with line breaks (HDF5's, for one) is folded onto one line."""
    line = " ".join(part.strip() for part in message.splitlines() if part.strip())
    print(f"{command}: error: {line}", file=sys.stderr)
    raise typer.Exit(code)
