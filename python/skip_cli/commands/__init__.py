"""The skip-cli commands, one Typer app per module (``skip-annotate``, ...).

Each module imports its heavy dependencies inside the command, so ``--help`` is instant.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

import typer
from typer.core import TyperCommand, TyperGroup

try:  # Typer 0.2x carries its own copy of Click
    from typer._click.exceptions import UsageError
    from typer._click.utils import PacifyFlushWrapper
except ImportError:  # pragma: no cover - an older Typer, on Click itself
    from click.exceptions import UsageError  # type: ignore[assignment, no-redef, unused-ignore]
    from click.utils import PacifyFlushWrapper  # type: ignore[assignment, no-redef, unused-ignore]

__all__ = ["PacifyFlushWrapper", "fail", "new_app", "on_terminal", "summary_table"]


def new_app(command: str, **settings: Any) -> typer.Typer:
    """A Typer app with what every skip-cli command shares: ``-h``, no shell completion,
    plain tracebacks for the bugs that are not input errors, and a command-line mistake
    (an unknown option, a missing argument, a value of the wrong type) told on one line,
    as every other error is."""
    return _App(
        command,
        cls=_one_line_usage(TyperGroup, command),
        add_completion=False,
        context_settings={"help_option_names": ["-h", "--help"]},
        pretty_exceptions_enable=False,
        **settings,
    )


class _App(typer.Typer):
    """A Typer app whose commands report usage errors with :func:`fail`."""

    def __init__(self, command: str, **settings: Any) -> None:
        super().__init__(**settings)
        self._command_cls = _one_line_usage(TyperCommand, command)

    def command(self, *args: Any, **kwargs: Any) -> Callable[[Any], Any]:
        kwargs.setdefault("cls", self._command_cls)
        return super().command(*args, **kwargs)


def _one_line_usage(base: type[Any], command: str) -> type[Any]:
    """``base`` (a Typer command or group class) with its usage errors on one line.

    Click raises them while it parses the command line (``make_context``) and, for a group,
    while it looks up the subcommand (``invoke``); both are caught there, before Typer would
    draw them as a box of five lines. A group called with no arguments still shows its help.
    """

    @contextmanager
    def on_one_line(path: str) -> Iterator[None]:
        try:
            yield
        except UsageError as e:
            if type(e).__name__ == "NoArgsIsHelpError":
                raise
            message = e.format_message().strip().rstrip(".")
            # Click gives some errors (an option missing its value) no context.
            message += f"; see '{e.ctx.command_path if e.ctx is not None else path} -h'"
            fail(command, message, e.exit_code)

    class OneLineUsage(base):  # type: ignore[misc]
        def make_context(
            self, info_name: str | None, args: list[str], parent: Any = None, **extra: Any
        ) -> Any:
            path = " ".join(n for n in (parent and parent.command_path, info_name) if n)
            with on_one_line(path or command):
                return super().make_context(info_name, args, parent=parent, **extra)

        def invoke(self, ctx: Any) -> Any:
            with on_one_line(ctx.command_path):
                return super().invoke(ctx)

    OneLineUsage.__name__ = OneLineUsage.__qualname__ = f"OneLineUsage{base.__name__}"
    return OneLineUsage


def on_terminal() -> bool:
    """Whether progress is drawn: standard error is a terminal, and not a CI job's (``CI``
    set, as GitHub Actions, GitLab and most others set it; some give the job a terminal
    whose every redraw ends up in the log)."""
    import os

    ci = os.environ.get("CI", "").strip().lower()
    return sys.stderr.isatty() and ci in ("", "0", "false", "no")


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
