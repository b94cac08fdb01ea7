"""Folders a command makes for its output, and takes away again when it writes nothing."""

from __future__ import annotations

from pathlib import Path


def missing_folders(folder: Path) -> list[Path]:
    """``folder`` and those of its parents that do not exist yet, deepest first: what
    ``folder.mkdir(parents=True)`` will make."""
    return [p for p in (folder, *folder.parents) if not p.exists() and not p.is_symlink()]


def remove_empty(folders: list[Path]) -> None:
    """Remove ``folders`` (deepest first, as :func:`missing_folders` lists them) while they
    are empty: a run that wrote nothing leaves no folder it made."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            return
