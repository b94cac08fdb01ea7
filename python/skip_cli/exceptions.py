"""The exceptions skip-cli raises for bad parameters and bad data.

Every one is a ``ValueError``; the Rust core's errors arrive as :class:`ParameterError` or
:class:`DataError`. :class:`Stopped` (a ``RuntimeError``) is no input error: a batch given up
because its :class:`skip_cli.Stop` was set.
"""

import warnings
from collections.abc import Sequence

from skip_cli._msk import DataError, ParameterError, SkipError, Stopped


def first_line(e: BaseException) -> str:
    """The first line of ``e``'s message (a library's may run to many), or the name of its
    type where it has none: the detail a one-line error quotes."""
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def install_hint(extras: str) -> str:
    """How to install ``extras`` (``"view"``, ``"bench,train"``), from the package index or
    from a clone of the repository, for the one line that says what is missing."""
    return (
        f"pip install 'skip-cli[{extras}]' (from a clone of the repository: "
        f"pip install '.[{extras}]')"
    )


def replay_warnings(held: Sequence[warnings.WarningMessage]) -> None:
    """Issue again warnings recorded while they were held back (until the inputs were
    accepted, say), each text from one place once, as Python's default filter shows them."""
    seen: set[tuple[str, type[Warning], str, int]] = set()
    for w in held:
        where = (str(w.message), w.category, w.filename, w.lineno)
        if where not in seen:
            seen.add(where)
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


__all__ = [
    "DataError",
    "ParameterError",
    "SkipError",
    "Stopped",
    "first_line",
    "install_hint",
    "replay_warnings",
]
