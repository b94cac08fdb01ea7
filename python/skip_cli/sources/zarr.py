"""Diffusion Policy / UMI zarr: a ReplayBuffer (``data/*`` arrays, ``meta/episode_ends``).

Zarr v2 and v3 stores, as a folder or a ``.zarr.zip`` (SPEC section 7). Episode ``i`` spans
``[episode_ends[i-1], episode_ends[i])`` of every ``data/`` array and is named
``episode_{i}``; keys are paths from the store root (``data/action``, ``data/state[0:2]``).
Episodes are streamed: rows are read in chunk-aligned blocks, the last block of each array
is kept, so consecutive episodes decode each chunk once and memory stays bounded.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from skip_cli.sources.base import Array, KeySelection, Source, SourceError

ENDS_KEY = "meta/episode_ends"
BLOCK_BYTES = 8 << 20
"""Rows are read in blocks of about this many bytes (whole chunks)."""
MAX_CACHED_CHUNK_BYTES = 256 << 20
"""Arrays whose chunks are larger than this are read episode by episode, uncached."""


def _is_zarr_dir(path: Path) -> bool:
    ends = path / "meta" / "episode_ends"
    return (ends / ".zarray").is_file() or (ends / "zarr.json").is_file()


def _is_zarr_zip(path: Path) -> bool:
    if not path.is_file() or not zipfile.is_zipfile(path):
        return False
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False
    return f"{ENDS_KEY}/.zarray" in names or f"{ENDS_KEY}/zarr.json" in names


class ZarrSource(Source):
    """A Diffusion Policy ReplayBuffer in zarr (v2 or v3, folder or zip)."""

    format = "zarr"
    default_actions = ("data/action",)
    default_eef = ("data/robot0_eef_pos",)
    default_gripper = ("data/robot0_gripper_width",)

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(path)
        import zarr

        self._store: Any = None
        try:
            if Path(self.path).is_file():
                self._store = zarr.storage.ZipStore(self.path, mode="r")
                self._root = zarr.open_group(self._store, mode="r")
            else:
                self._root = zarr.open_group(self.path, mode="r")
            ends_node = self._root[ENDS_KEY]
        except (KeyError, FileNotFoundError):
            self.close()
            raise SourceError("no meta/episode_ends array", file=self.path, key=ENDS_KEY) from None
        except (OSError, ValueError, zipfile.BadZipFile) as e:
            self.close()
            raise SourceError(f"cannot read as a zarr store: {e}", file=self.path) from None
        if not isinstance(ends_node, zarr.Array):
            self.close()
            raise SourceError("is a group, not an array", file=self.path, key=ENDS_KEY)
        ends = np.asarray(ends_node[...])
        if ends.ndim != 1 or ends.dtype.kind not in "iu":
            self.close()
            raise SourceError(
                f"must be a 1-D integer array, got {ends.dtype} {ends.shape}",
                file=self.path,
                key=ENDS_KEY,
            )
        ends = ends.astype(np.int64)
        if ends.size == 0:
            self.close()
            raise SourceError("lists no episodes", file=self.path, key=ENDS_KEY)
        if ends[0] < 0 or (np.diff(ends) < 0).any():
            self.close()
            raise SourceError(
                "must be non-negative and non-decreasing", file=self.path, key=ENDS_KEY
            )
        self._ends = ends
        self._starts = np.concatenate([[0], ends[:-1]]).astype(np.int64)
        self._names = [f"episode_{i}" for i in range(len(ends))]
        self._arrays: dict[str, Any] = {}
        self._blocks: dict[str, tuple[int, int, Array]] = {}

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return _is_zarr_dir(path) if path.is_dir() else _is_zarr_zip(path)

    def episodes(self) -> list[str]:
        return list(self._names)

    def episode_name(self, episode: int) -> str:
        return self._names[episode]

    def span(self, episode: int) -> tuple[int, int]:
        """The episode's rows ``[start, stop)`` in the concatenated arrays."""
        return int(self._starts[episode]), int(self._ends[episode])

    def frames(self, episode: int, selection: KeySelection | None = None) -> int:
        start, stop = self.span(episode)
        return stop - start

    def _array(self, key: str, episode: int | None = None) -> Any:
        import zarr

        if key not in self._arrays:
            try:
                node = self._root[key.strip("/")]
            except KeyError:
                node = None
            if node is not None and not isinstance(node, zarr.Array):
                raise self.error("is a group, not an array", episode=episode, key=key)
            self._arrays[key] = node
        return self._arrays[key]

    def has(self, episode: int, key: str) -> bool:
        try:
            return self._array(key, episode) is not None
        except SourceError:
            return False

    def read_array(self, episode: int, key: str) -> Array | None:
        arr = self._array(key, episode)
        if arr is None:
            return None
        start, stop = self.span(episode)
        kind = np.dtype(arr.dtype).kind if isinstance(arr.dtype, np.dtype) else "O"
        if kind not in "fiub" or arr.ndim not in (1, 2):
            # Report dtype and rank without reading (strings, images).
            return np.empty(
                (stop - start, *arr.shape[1:]), dtype=arr.dtype if kind != "O" else object
            )
        if arr.shape[0] < stop:
            raise self.error(
                f"holds {arr.shape[0]} rows but meta/episode_ends reaches {stop}",
                episode=episode,
                key=key,
            )
        return self._rows(key, arr, start, stop)

    def _rows(self, key: str, arr: Any, start: int, stop: int) -> Array:
        block = self._blocks.get(key)
        if block is not None and block[0] <= start and stop <= block[1]:
            return block[2][start - block[0] : stop - block[0]]
        chunk = int(arr.chunks[0]) or 1
        row_bytes = int(np.prod(arr.shape[1:], dtype=np.int64)) * np.dtype(arr.dtype).itemsize
        if chunk * row_bytes > MAX_CACHED_CHUNK_BYTES:
            return np.asarray(arr[start:stop])
        per_block = max(chunk, (BLOCK_BYTES // max(row_bytes, 1)) // chunk * chunk)
        lo = start // chunk * chunk
        hi = min(int(arr.shape[0]), max(-(-stop // chunk) * chunk, lo + per_block))
        data = np.asarray(arr[lo:hi])
        self._blocks[key] = (lo, hi, data)
        return data[start - lo : stop - lo]

    def keys(self, episode: int) -> list[str]:
        import zarr

        return sorted(
            name
            for name, node in self._root.members(max_depth=None)
            if isinstance(node, zarr.Array)
        )

    def close(self) -> None:
        self._blocks = {}
        self._arrays = {}
        if self._store is not None:
            self._store.close()
            self._store = None
