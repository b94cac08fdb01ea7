"""robomimic / robosuite / Isaac Lab HDF5: a ``data`` group of episode groups (SPEC section 7).

Episodes are ``data/<name>`` in natural order (``demo_2`` before ``demo_10``; Isaac Lab names
have gaps); keys are paths inside the episode group (``actions``, ``obs/robot0_eef_pos``).
The robosuite v0 layout (``states`` and per-signal arrays such as ``joint_velocities`` but
no ``actions``) is read through selectors: ``--actions joint_velocities
--gripper gripper_actuations``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from skip_cli.sources.base import Array, KeySelection, Source, SourceError, natural_sorted

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
REOPEN_EVERY = 256
"""Episodes read between reopenings of the file (which bound HDF5's metadata caches)."""


def is_hdf5_file(path: Path) -> bool:
    """True for a file carrying the HDF5 signature (at 0 or after a user block)."""
    if not path.is_file():
        return False
    try:
        with path.open("rb") as f:
            for offset in (0, 512, 1024, 2048, 4096):
                f.seek(offset)
                if f.read(8) == HDF5_SIGNATURE:
                    return True
    except OSError:
        return False
    return False


def open_hdf5(path: str) -> Any:
    """``h5py.File(path, "r")``, or a :class:`SourceError` naming the file."""
    import h5py

    try:
        return h5py.File(path, "r")
    except FileNotFoundError:
        raise SourceError("no such file", file=path) from None
    except OSError as e:
        reason = str(e).split("(", 1)[-1].rstrip(")") if "(" in str(e) else str(e)
        raise SourceError(
            f"cannot read as HDF5 (truncated or damaged?): {reason}", file=path
        ) from None


def read_dataset(fid: Any, path: bytes) -> Any:
    """The low-level dataset id at ``path``, None when absent, ``False`` for a group.

    The low-level API halves the per-episode cost of h5py's high-level indexing.
    """
    import h5py

    try:
        return h5py.h5d.open(fid, path)
    except KeyError as e:
        return False if "not a dataset" in str(e) else None


def load(dsid: Any, fd: int | None = None) -> Array:
    """Read a whole dataset through its low-level id.

    With ``fd`` (the file opened by ``os.open``), an uncompressed contiguous dataset is read
    with one ``preadv`` at its file offset, bypassing HDF5's selection machinery (a third
    of the per-episode cost). Arrays that cannot be signals (strings, compounds, images)
    are not read: an empty array of the same dtype and shape lets the caller report them.
    """
    import h5py

    # Each property access on a low-level id makes new HDF5 objects: read them once.
    dtype = dsid.dtype
    shape = dsid.shape
    if dtype.kind not in "fiub" or len(shape) not in (1, 2):
        return np.empty(shape, dtype=dtype if dtype.kind != "O" else object)
    out = np.empty(shape, dtype=dtype)
    if not out.size:
        return out
    if fd is not None and dtype.fields is None and dtype.subdtype is None:
        offset = dsid.get_offset()
        # Contiguous storage of exactly the array's bytes: no chunks, filters or external files.
        if (
            offset is not None
            and dsid.get_storage_size() == out.nbytes
            and os.preadv(fd, [out.data], offset) == out.nbytes
        ):
            return out
    dsid.read(h5py.h5s.ALL, h5py.h5s.ALL, out)
    return out


def frames_from_shape(source: Any, episode: int, selection: KeySelection | None) -> int:
    """An episode's frame count from its actions dataset's shape, without reading it; the
    full read (and its precise error) where the actions are missing or unusual."""
    sel = selection.actions if selection is not None else None
    candidates = (sel.path,) if sel is not None else source.default_keys(episode, "actions")
    for key in candidates:
        dsid = source._dataset(episode, key)
        if dsid is not None:
            shape = dsid.shape
            if len(shape) in (1, 2) and shape[0] > 0:
                return int(shape[0])
            break
    return int(source.read(episode, selection).frames)


def list_arrays(group: Any) -> list[str]:
    """Paths of the datasets under ``group``, for error messages."""
    import h5py

    found: list[str] = []

    def visit(name: str, obj: Any) -> None:
        if isinstance(obj, h5py.Dataset):
            found.append(name)

    group.visititems(visit)
    return sorted(found)


class Hdf5Source(Source):
    """A robomimic-style HDF5 file."""

    format = "hdf5"
    default_actions = ("actions",)
    default_eef = ("obs/robot0_eef_pos", "obs/eef_pos")
    default_gripper = ()

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(path)
        import h5py

        self._file = open_hdf5(self.path)
        data = self._file.get("data")
        if not isinstance(data, h5py.Group):
            top = ", ".join(sorted(self._file.keys())) or "nothing"
            self._file.close()
            raise SourceError(
                f"no 'data' group of episodes (robomimic layout); the file holds: {top}",
                file=self.path,
            )
        # h5o.get_info tells groups from datasets without opening each object.
        group = h5py.h5o.TYPE_GROUP
        self._names = natural_sorted(
            [k for k in data if h5py.h5o.get_info(data.id, k.encode()).type == group]
        )
        if not self._names:
            self._file.close()
            raise SourceError("the 'data' group holds no episodes", file=self.path)
        self._fd: int | None = os.open(self.path, os.O_RDONLY)
        self._cache: dict[tuple[int, str], Any] = {}
        self._reopen()

    def _reopen(self) -> None:
        """Close and reopen the file: HDF5 keeps the metadata of every group it has opened
        until the file is closed (about 14 KB per episode), so a long read would grow."""
        self._cache.clear()
        self._file.close()
        self._file = open_hdf5(self.path)
        self._fid = self._file.id
        self._opened: set[int] = set()

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return is_hdf5_file(path)

    def episodes(self) -> list[str]:
        return list(self._names)

    def episode_name(self, episode: int) -> str:
        return self._names[episode]

    def _dataset(self, episode: int, key: str) -> Any:
        hit = self._cache.get((episode, key))
        if hit is not None:
            return hit
        if episode not in self._opened:
            if len(self._opened) >= REOPEN_EVERY:
                self._reopen()
            self._opened.add(episode)
        if len(self._cache) > 16:
            self._cache.clear()
        path = f"data/{self._names[episode]}/{key.lstrip('/')}".encode()
        dsid = read_dataset(self._fid, path)
        if dsid is False:
            raise self.error("is a group, not an array", episode=episode, key=key)
        if dsid is not None:
            self._cache[(episode, key)] = dsid
        return dsid

    def has(self, episode: int, key: str) -> bool:
        try:
            return self._dataset(episode, key) is not None
        except SourceError:
            return False

    def read_array(self, episode: int, key: str) -> Array | None:
        dsid = self._dataset(episode, key)
        if dsid is None:
            return None
        self._cache.pop((episode, key), None)
        return load(dsid, self._fd)

    def keys(self, episode: int) -> list[str]:
        return list_arrays(self._file["data"][self._names[episode]])

    def frames(self, episode: int, selection: KeySelection | None = None) -> int:
        return frames_from_shape(self, episode, selection)

    def filter(self, filter_key: str) -> list[int]:
        import h5py

        mask = self._file.get("mask")
        if not isinstance(mask, h5py.Group):
            raise SourceError(
                "no 'mask' group, so no filter keys", file=self.path, key=f"mask/{filter_key}"
            )
        if filter_key not in mask:
            have = ", ".join(sorted(mask.keys())) or "none"
            raise SourceError(
                f"no such filter key (the file has: {have})",
                file=self.path,
                key=f"mask/{filter_key}",
            )
        listed = [
            v.decode() if isinstance(v, bytes) else str(v)
            for v in np.asarray(mask[filter_key][()]).reshape(-1)
        ]
        position = {name: i for i, name in enumerate(self._names)}
        missing = [name for name in listed if name not in position]
        if missing:
            raise SourceError(
                f"lists episodes the data group lacks: {', '.join(missing[:5])}",
                file=self.path,
                key=f"mask/{filter_key}",
            )
        return sorted({position[name] for name in listed})

    def close(self) -> None:
        self._cache.clear()
        fd = getattr(self, "_fd", None)
        if fd is not None:
            os.close(fd)
            self._fd = None
        if getattr(self, "_file", None) is not None:
            self._file.close()
