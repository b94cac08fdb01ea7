"""ACT / ALOHA: a folder of ``episode_*.hdf5`` files, each with ``/action`` (SPEC section 7).

One file is one episode, named by its stem, in natural order; keys are paths inside the file
(``action``, ``observations/qpos``). A single such file is read as a one-episode source.
Errors name the episode's own file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from skip_cli.sources.base import (
    Array,
    FilePerEpisode,
    KeySelection,
    SourceError,
    natural_sorted,
)
from skip_cli.sources.hdf5 import (
    H5_ERRORS,
    damaged,
    dataset_of,
    frames_from_shape,
    is_hdf5_file,
    list_arrays,
    open_hdf5,
    own_fd,
    read_whole,
)

EPISODE_GLOB = "episode_*.hdf5"


def _has_root_action(path: Path) -> bool:
    """True for an HDF5 file with a root ``action`` dataset and no robomimic ``data`` group."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return isinstance(f.get("action"), h5py.Dataset) and "data" not in f
    except (OSError, RuntimeError):
        return False


class ActSource(FilePerEpisode):
    """A folder of ACT episode files (or one such file)."""

    format = "act"
    default_actions = ("action",)
    default_eef = ()
    default_gripper = ()

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(path)
        root = Path(self.path)
        if root.is_dir():
            files = [p for p in root.glob(EPISODE_GLOB) if p.is_file()]
            if not files:
                raise SourceError(f"no {EPISODE_GLOB} files in the folder", file=self.path)
            self._files = [root / name for name in natural_sorted([p.name for p in files])]
        else:
            self._files = [root]
        self._names = [p.stem for p in self._files]
        self._open_index: int | None = None  # the episode whose file is open (-1 is one)
        self._open: Any = None
        self._fd: int | None = None
        self._seen: dict[tuple[str, str], bool] = {}  # virtual datasets' sources found

    @classmethod
    def sniff(cls, path: Path) -> bool:
        if path.is_dir():
            return any(p.is_file() for p in path.glob(EPISODE_GLOB))
        return is_hdf5_file(path) and _has_root_action(path)

    def _handle(self, episode: int) -> Any:
        episode = range(len(self._files))[episode]  # -1 is the last, as for every format
        if self._open_index != episode or self._open is None:
            self.close()
            self._open = open_hdf5(self.episode_file(episode))
            self._fd = os.open(self.episode_file(episode), os.O_RDONLY)
            self._open_index = episode
        return self._open

    def _dataset(self, episode: int, key: str) -> Any:
        try:
            f = self._handle(episode)
        except SourceError as e:
            raise self.error(e.message, episode=episode) from None
        return dataset_of(self, episode, key, f.id, key.lstrip("/").encode())

    def has(self, episode: int, key: str) -> bool:
        try:
            return self._dataset(episode, key) is not None
        except SourceError:
            return False

    def read_array(self, episode: int, key: str) -> Array | None:
        dsid = self._dataset(episode, key)
        if dsid is None:
            return None
        fd = own_fd(dsid, self._fd, self._open.id.fileno)
        return read_whole(self, episode, key, dsid, fd, self._seen)

    def keys(self, episode: int) -> list[str]:
        f = self._handle(episode)
        try:
            return list_arrays(f)
        except H5_ERRORS as e:
            raise self.error(damaged(e), episode=episode) from None

    def frames(self, episode: int, selection: KeySelection | None = None) -> int:
        return frames_from_shape(self, episode, selection)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._open is not None:
            self._open.close()
        self._open = None
        self._open_index = None
