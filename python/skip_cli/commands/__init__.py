"""The skip-cli commands, one Typer app per module (``skip-annotate``, ...).

Each module imports its heavy dependencies inside the command, so ``--help`` is instant.
"""

from __future__ import annotations

import sys
from typing import NoReturn

import typer


def fail(command: str, message: str, code: int = 2) -> NoReturn:
    """Print one clear error line on stderr and exit with ``code`` (2: usage or input)."""
    print(f"{command}: error: {message}", file=sys.stderr)
    raise typer.Exit(code)
