"""Dataset readers behind one interface (:class:`~skip_cli.sources.base.Source`).

``open_source(path)`` detects the format (SPEC section 7) and opens it read-only;
``open_source(path, format="zarr")`` skips detection (the labels record the format). Readers
import their heavy dependencies (h5py, zarr, pyarrow, mcap) only when used. New formats call
:func:`register`.
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from skip_cli.sources import remote
from skip_cli.sources.base import (
    EpisodeSignals,
    KeySelection,
    Source,
    SourceError,
    binary_like,
    check_waits,
    natural_sorted,
)
from skip_cli.sources.remote import filesystem, is_url

__all__ = [
    "EpisodeSignals",
    "KeySelection",
    "Source",
    "SourceError",
    "as_source",
    "binary_like",
    "detect",
    "folder_files",
    "formats",
    "natural_sorted",
    "open_source",
    "register",
    "source_exists",
    "source_mtime",
    "source_sha256",
    "source_size",
    "source_stamp",
]

_LOADERS: dict[str, Callable[[], type[Source]]] = {}


def register(format: str, loader: Callable[[], type[Source]]) -> None:
    """Add a format; ``loader`` imports and returns its :class:`Source` class. Formats are
    tried in registration order, so more specific layouts register first."""
    _LOADERS[format] = loader


def formats() -> list[str]:
    """The registered format names, in detection order."""
    return list(_LOADERS)


def _zarr() -> type[Source]:
    from skip_cli.sources.zarr import ZarrSource

    return ZarrSource


def _act() -> type[Source]:
    from skip_cli.sources.act import ActSource

    return ActSource


def _hdf5() -> type[Source]:
    from skip_cli.sources.hdf5 import Hdf5Source

    return Hdf5Source


def _lerobot() -> type[Source]:
    from skip_cli.sources.lerobot import LeRobotSource

    return LeRobotSource


def _mcap() -> type[Source]:
    from skip_cli.sources.mcap import McapSource

    return McapSource


register("zarr", _zarr)
register("lerobot", _lerobot)
register("mcap", _mcap)
register("act", _act)
register("hdf5", _hdf5)


def detect(path: str | os.PathLike[str]) -> type[Source]:
    """The :class:`Source` class that reads ``path``; a :class:`SourceError` when none does."""
    if is_url(path):
        return _detect_url(str(path))
    p = Path(path)
    if not p.exists():
        raise SourceError("no such file or folder", file=str(path))
    if p.is_dir() and not any(p.iterdir()):
        raise SourceError("the folder is empty: no episodes to read", file=str(path))
    if not os.access(p, os.R_OK):
        raise SourceError("permission denied", file=str(path))
    for loader in _LOADERS.values():
        cls = loader()
        if cls.sniff(p):
            return cls
    if p.is_dir() and ((p / ".zgroup").is_file() or (p / "zarr.json").is_file()):
        hint = "a zarr store without meta/episode_ends"
    elif p.is_dir():
        hint = (
            "a folder with no episode_*.hdf5 or *.mcap files, no zarr meta/episode_ends "
            "and no LeRobot meta/info.json"
        )
    else:
        hint = "neither an HDF5 file, an MCAP file nor a .zarr.zip"
    raise SourceError(
        f"unknown layout: {hint} (expected robomimic HDF5, an ACT folder of episode_*.hdf5, "
        "a Diffusion Policy zarr store, a LeRobot dataset or MCAP files)",
        file=str(path),
    )


def _detect_url(url: str) -> type[Source]:
    """:func:`detect` for an fsspec URL (zarr stores and LeRobot folders)."""
    fs, root = filesystem(url)
    _check_url(fs, root, url)
    for loader in _LOADERS.values():
        cls = loader()
        if cls.sniff_url(fs, root):
            return cls
    raise SourceError(
        "unknown layout: through a URL this version reads a Diffusion Policy zarr store "
        "(meta/episode_ends) or a LeRobot dataset (meta/info.json)",
        file=url,
    )


def _check_url(fs: Any, root: str, url: str) -> None:
    try:
        found = fs.exists(root)
    except OSError as e:
        raise SourceError(f"cannot reach: {e}", file=url) from None
    if not found:
        raise SourceError("no such file or folder", file=url)


def as_source(path: str | os.PathLike[str]) -> str | Path:
    """A source as the readers take it: an fsspec URL stays a string (``Path`` would fold
    ``file:///x`` into ``file:/x``), anything else becomes a :class:`~pathlib.Path`."""
    return str(path) if is_url(path) else Path(path)


def source_exists(path: str | os.PathLike[str]) -> bool:
    """Whether the source is there: through fsspec for a URL (a :class:`SourceError` when
    its filesystem cannot be reached), else on the local filesystem."""
    if is_url(path):
        fs, root = filesystem(str(path))
        try:
            return bool(fs.exists(root))
        except OSError as e:
            raise SourceError(f"cannot reach: {e}", file=str(path)) from None
    return Path(path).exists()


def open_source(path: str | os.PathLike[str], format: str | None = None) -> Source:
    """Open ``path`` read-only, detecting its format unless ``format`` names one."""
    if format is None:
        check_waits(path)
        return detect(path)(path)
    if format not in _LOADERS:
        raise SourceError(
            f"unknown source format {format!r} (known: {', '.join(_LOADERS)})", file=str(path)
        )
    if is_url(path):
        _check_url(*filesystem(str(path)), str(path))
    elif not Path(path).exists():
        raise SourceError("no such file or folder", file=str(path))
    check_waits(path)
    return _LOADERS[format]()(path)


def folder_files(root: Path) -> list[tuple[str, int]]:
    """``(relative/posix/path, size)`` of every file under ``root``, sorted by path. Links
    are followed, to files and to folders (a dataset's ``data/`` may be one), each folder
    listed once however many links lead to it."""
    return [(rel, size) for rel, size, _ in folder_stats(root)]


def folder_stats(root: Path) -> list[tuple[str, int, int]]:
    """:func:`folder_files` with each file's modification time (ns)."""
    out = []
    seen = {os.path.realpath(root)}
    for dirpath, dirs, files in os.walk(root, followlinks=True):
        keep = []
        for name in sorted(dirs):  # sorted: the same link wins in every run
            real = os.path.realpath(os.path.join(dirpath, name))
            if real not in seen:
                seen.add(real)
                keep.append(name)
        dirs[:] = keep
        for name in files:
            full = Path(dirpath) / name
            st = full.stat()
            out.append((full.relative_to(root).as_posix(), st.st_size, st.st_mtime_ns))
    return sorted(out)


def _local(path: str | os.PathLike[str]) -> str | os.PathLike[str]:
    """A ``file://`` URL as its local path, so that both spellings of a source have one
    size and one SHA-256; anything else as it is."""
    if is_url(path):
        return remote.local_path(str(path)) or path
    return path


def source_size(path: str | os.PathLike[str]) -> int:
    """Bytes of the file, or summed over a folder's files (SPEC section 5)."""
    path = _local(path)
    if is_url(path):
        fs, root = filesystem(str(path))
        if fs.isdir(root):
            return sum(size for _, size in remote.folder_files(fs, root))
        return int(fs.size(root))
    p = Path(path)
    if p.is_dir():
        return sum(size for _, size in folder_files(p))
    return p.stat().st_size


def source_mtime(path: str | os.PathLike[str]) -> int | None:
    """The modification time (ns) of a local file; None for a folder or a remote URL. A
    resume manifest records it beside the size, for a run interrupted before the file's
    SHA-256 was known."""
    path = _local(path)
    if is_url(path):
        return None
    try:
        st = Path(path).stat()
    except OSError:
        return None
    return st.st_mtime_ns if Path(path).is_file() else None


def source_stamp(path: str | os.PathLike[str]) -> str | None:
    """For a local folder, the SHA-256 of its sorted ``relative/path<TAB>size<TAB>mtime_ns``
    lines: what shows ``--resume`` that no file of the folder changed in place since the
    interrupted run (the folder's SHA-256, of its listing alone as SPEC section 5 defines
    it, cannot); None for a file (whose SHA-256 is of its bytes) or a URL."""
    path = _local(path)
    if is_url(path) or not Path(path).is_dir():
        return None
    digest = hashlib.sha256()
    try:
        for rel, size, mtime in folder_stats(Path(path)):
            digest.update(f"{rel}\t{size}\t{mtime}\n".encode("utf-8", "surrogateescape"))
    except OSError:
        return None
    return digest.hexdigest()


def source_sha256(path: str | os.PathLike[str], stop: threading.Event | None = None) -> str:
    """SHA-256 of the file's bytes; for a folder, of its sorted ``relative/path<TAB>size``
    lines, each ended by a newline (SPEC section 5). Setting ``stop`` abandons a long hash
    (the result is then meaningless)."""
    digest = hashlib.sha256()
    path = _local(path)
    if is_url(path):
        fs, root = filesystem(str(path))
        if fs.isdir(root):
            for rel, size in remote.folder_files(fs, root):
                digest.update(f"{rel}\t{size}\n".encode())
            return digest.hexdigest()
        opened = fs.open(root, "rb")
    else:
        p = Path(path)
        if p.is_dir():
            for rel, size in folder_files(p):
                # A name that is not UTF-8 (its bytes as os gives them) hashes as those bytes.
                digest.update(f"{rel}\t{size}\n".encode("utf-8", "surrogateescape"))
            return digest.hexdigest()
        opened = p.open("rb")
    with opened as f:
        while block := f.read(1 << 22):
            if stop is not None and stop.is_set():
                break
            digest.update(block)
    return digest.hexdigest()
