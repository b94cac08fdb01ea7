"""Sources given as fsspec URLs (``file:///data/pusht.zarr``, ``s3://bucket/lerobot``).

A SOURCE with a ``protocol://`` prefix is read through fsspec: detection, listing, reading,
size and SHA-256 go through the URL's filesystem, so any protocol fsspec knows takes the
same code (only zarr stores and LeRobot folders read from URLs). Workers on a cluster
open the URL themselves. Paths inside the filesystem are POSIX paths without the protocol.
"""

from __future__ import annotations

import re
from typing import Any

URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*://")
"""``protocol://``: a source read through fsspec."""


def is_url(path: object) -> bool:
    """True when ``path`` is an fsspec URL rather than a local path."""
    return isinstance(path, str) and URL.match(path) is not None


def filesystem(url: str) -> tuple[Any, str]:
    """The fsspec filesystem of ``url`` and the path inside it (no trailing slash)."""
    from urllib.parse import urlsplit

    from skip_cli.exceptions import install_hint
    from skip_cli.sources.base import SourceError

    parts = urlsplit(url)
    if parts.scheme.lower() in ("file", "local") and parts.netloc:
        # fsspec reads file://demo/x as the relative path demo/x, and file://localhost/x
        # as localhost/x: what a host means would depend on where the workers run.
        raise SourceError(
            f"a file URL names a path after three slashes (file:///abs/path), not the host "
            f"{parts.netloc!r}; or give the path itself",
            file=url,
        )
    try:
        from fsspec.core import url_to_fs
    except ImportError:
        raise SourceError(f"a URL source needs fsspec: {install_hint('cli')}", file=url) from None
    try:
        fs, root = url_to_fs(url)
    except (ImportError, ValueError) as e:
        raise SourceError(f"cannot open the URL through fsspec: {e}", file=url) from None
    root = str(root)
    return fs, root.rstrip("/") or root


def folder_files(fs: Any, root: str) -> list[tuple[str, int]]:
    """``(relative/posix/path, size)`` of every file under ``root`` in ``fs``, sorted."""
    prefix = root.rstrip("/") + "/"
    out = []
    for path, info in fs.find(root, detail=True).items():
        path = str(path)
        if info.get("type") == "directory":
            continue
        rel = path[len(prefix) :] if path.startswith(prefix) else path
        out.append((rel, int(info["size"])))
    return sorted(out)


def local_path(url: str) -> str | None:
    """The local path of a ``file://`` URL; None for other protocols."""
    fs, root = filesystem(url)
    protocol = fs.protocol if isinstance(fs.protocol, str) else fs.protocol[0]
    return root if protocol in ("file", "local") else None
