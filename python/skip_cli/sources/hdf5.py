"""robomimic / robosuite / Isaac Lab HDF5: a ``data`` group of episode groups (SPEC section 7).

Episodes are ``data/<name>`` in natural order (``demo_2`` before ``demo_10``; Isaac Lab names
have gaps); keys are paths inside the episode group (``actions``, ``obs/robot0_eef_pos``).
The robosuite v0 layout (``states`` and per-signal arrays such as ``joint_velocities`` but
no ``actions``) is read through selectors: ``--actions joint_velocities
--gripper gripper_actuations``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from skip_cli.exceptions import first_line
from skip_cli.selectors import Selector
from skip_cli.sources.base import (
    FINGER_JOINT_KEYS,
    Array,
    EpisodeSignals,
    KeySelection,
    Source,
    SourceError,
    _last_column,
    binary_like_many,
    natural_sorted,
    sum_is_finite,
    too_large,
    unread,
)

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
REOPEN_EVERY = 256
"""Episodes read between reopenings of the file (which bound HDF5's metadata caches)."""
READ_GROUP = 64
"""Episodes read into one block per signal by :meth:`Hdf5Source.read_many`."""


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

    if os.path.isdir(path):
        raise SourceError("is a folder, not an HDF5 file", file=path)
    try:
        return h5py.File(path, "r")
    except FileNotFoundError:
        raise SourceError("no such file", file=path) from None
    except OSError as e:
        reason = str(e).split("(", 1)[-1].rstrip(")") if "(" in str(e) else str(e)
        raise SourceError(
            f"cannot read as HDF5 (truncated or damaged?): {reason}", file=path
        ) from None


H5_ERRORS = (RuntimeError, OSError, UnicodeDecodeError)
"""What h5py raises on a damaged file: ``RuntimeError`` for metadata it cannot parse (or an
external link to a missing file), ``OSError`` for a chunk that does not decode,
``UnicodeDecodeError`` for a name whose bytes were overwritten."""


def damaged(e: BaseException) -> str:
    """The message of an :data:`H5_ERRORS` error, for one line."""
    return f"cannot read (damaged file or broken link?): {first_line(e)}"


def read_dataset(fid: Any, path: bytes) -> Any:
    """The low-level dataset id at ``path``, None when absent, ``False`` for a group.

    The low-level API halves the per-episode cost of h5py's high-level indexing.
    """
    import h5py

    try:
        return h5py.h5d.open(fid, path)
    except KeyError as e:
        return False if "not a dataset" in str(e) else None


class MissingStorage(OSError):
    """A dataset whose values lie in files that are not there: a virtual dataset's source
    file or dataset, or external raw storage cut short. HDF5 reads such parts as the fill
    value (zeros, as a rule) without an error."""


def _candidates(name: str, folder: str, env: str, *, beside: bool) -> list[str]:
    """Where HDF5 may find the file ``name`` that a dataset refers to: the name itself
    (absolute, or from the working folder), then its file name under the prefixes in
    ``env`` (``${ORIGIN}`` is the dataset's ``folder``) and, with ``beside``, in that
    folder (a virtual dataset's sources, as HDF5 looks for them)."""
    base = os.path.basename(name) if os.path.isabs(name) else name
    prefixes = [p.replace("${ORIGIN}", folder) for p in os.environ.get(env, "").split(":") if p]
    if beside:
        prefixes.append(folder)
    return [name, *(os.path.join(p, base) for p in prefixes), base]


def check_storage(dsid: Any, needed: int, seen: dict[tuple[str, str], bool]) -> None:
    """Raise :class:`MissingStorage` where the dataset's ``needed`` bytes are surely not all
    stored: a virtual dataset's source file or dataset missing, or external raw files
    shorter than the data. Where HDF5 may look elsewhere (a name pattern), nothing is
    said; a missing external file HDF5 reports itself. ``seen`` keeps what was found of
    each virtual source (file, dataset), so a file mapped by every episode is opened once.

    Only datasets stored outside their file (a storage size of 0, or of exactly the data's
    bytes) are looked at: chunked, compressed storage in the file costs nothing here."""
    import h5py

    size = dsid.get_storage_size()
    if size not in (0, needed):
        return
    dcpl = dsid.get_create_plist()
    own = os.fsdecode(h5py.h5i.get_file_id(dsid).name)
    folder = os.path.dirname(os.path.abspath(own))
    if dcpl.get_layout() == h5py.h5d.VIRTUAL:
        for i in range(dcpl.get_virtual_count()):
            name, dset = dcpl.get_virtual_filename(i), dcpl.get_virtual_dsetname(i)
            if "%" in name:  # a pattern (%b, %%): HDF5's to expand
                continue
            places = (
                [own] if name == "." else _candidates(name, folder, "HDF5_VDS_PREFIX", beside=True)
            )
            where = next((p for p in places if os.path.isfile(p)), None)
            if where is None:
                raise MissingStorage(
                    f"the file {name} that this virtual dataset maps is missing "
                    "(HDF5 would read its part as fill values)"
                )
            key = (os.path.abspath(where), dset)
            if key not in seen:
                try:
                    with h5py.File(where, "r") as f:
                        seen[key] = isinstance(f.get(dset), h5py.Dataset)
                except OSError:
                    seen[key] = False
            if not seen[key]:
                raise MissingStorage(
                    f"the dataset {dset} of {name} that this virtual dataset maps is "
                    "missing or unreadable (HDF5 would read its part as fill values)"
                )
        return
    count = dcpl.get_external_count()
    have = 0
    for i in range(count):
        name, offset, length = dcpl.get_external(i)
        name = os.fsdecode(name)
        places = _candidates(name, folder, "HDF5_EXTFILE_PREFIX", beside=False)
        where = next((p for p in places if os.path.isfile(p)), None)
        if where is None:
            return  # HDF5's own error names it
        have += max(0, min(length, os.path.getsize(where) - offset))
        if have >= needed:
            return
    if count:
        raise MissingStorage(
            f"its external raw data files hold {have} of its {needed} bytes "
            "(HDF5 would read the rest as fill values)"
        )


_plugins_loaded: bool | None = None


def load_filter_plugins() -> bool:
    """Import ``hdf5plugin`` (blosc, lz4, zstd, bitshuffle and other compression filters
    h5py lacks) once, where it is installed; True the first time it is imported. Imported
    only when a dataset needs a missing filter: it costs a tenth of a second."""
    global _plugins_loaded
    if _plugins_loaded is not None:
        return False
    try:
        import hdf5plugin  # noqa: F401
    except ImportError:
        _plugins_loaded = False
        return False
    _plugins_loaded = True
    return True


def missing_filter(dsid: Any) -> str | None:
    """Why a dataset cannot be decoded where a compression filter it uses is not available
    here (HDF5 itself says only that its plugin folder cannot be opened), else None."""
    import h5py

    try:
        dcpl = dsid.get_create_plist()
        for i in range(dcpl.get_nfilters()):
            code, _flags, _values, name = dcpl.get_filter(i)
            if not h5py.h5z.filter_avail(code):
                label = name.decode("utf-8", "replace").strip("\0 ") or "unnamed"
                hint = (
                    "hdf5plugin, installed, lacks it"
                    if _plugins_loaded
                    else "pip install hdf5plugin, which provides the common ones"
                )
                return (
                    f"is compressed with HDF5 filter {code} ({label}), not available here: {hint}"
                )
    except H5_ERRORS:
        return None
    return None


def own_fd(dsid: Any, fd: int | None, home: Any) -> int | None:
    """``fd`` (a file opened by ``os.open``) where ``dsid`` lies in that file, whose HDF5
    file number is ``home``; None for a dataset an external link reaches, whose offsets
    are another file's."""
    return fd if fd is not None and dsid.fileno == home else None


def load(dsid: Any, fd: int | None, seen: dict[tuple[str, str], bool]) -> Array:
    """Read a whole dataset through its low-level id (see :func:`_read_into`). Arrays that
    cannot be signals (strings, compounds, images) are not read: an empty array of the
    same dtype and shape lets the caller report them.
    """
    # Each property access on a low-level id makes new HDF5 objects: read them once.
    dtype = dsid.dtype
    shape = dsid.shape
    if dtype.kind not in "fiub" or dtype.subdtype is not None or len(shape) not in (1, 2):
        return unread(dtype if dtype.kind != "O" else object, shape)
    try:
        out = np.empty(shape, dtype=dtype)
    except MemoryError:
        raise MemoryError(too_large(shape, dtype)) from None
    _read_into(dsid, out, fd, seen)
    return out


def _read_into(dsid: Any, out: Array, fd: int | None, seen: dict[tuple[str, str], bool]) -> None:
    """Read a whole numeric dataset into the C-contiguous ``out`` (of its dtype and shape).

    With ``fd`` (see :func:`own_fd`), an uncompressed contiguous dataset is read with one
    ``preadv`` at its file offset, bypassing HDF5's selection machinery (a third of the
    per-episode cost). Any other is read by HDF5 (which raises ``OSError`` for a chunk that
    does not decode), once :func:`check_storage`, given what it has ``seen``, found all of
    it stored."""
    import h5py

    if not out.size:
        return
    if fd is not None:
        offset = dsid.get_offset()
        # Contiguous storage of exactly the array's bytes: no chunks, filters or external files.
        if (
            offset is not None
            and dsid.get_storage_size() == out.nbytes
            and os.preadv(fd, [out.data], offset) == out.nbytes
        ):
            return
    check_storage(dsid, out.nbytes, seen)
    dsid.read(h5py.h5s.ALL, h5py.h5s.ALL, out)


def dataset_of(source: Source, episode: int, key: str, fid: Any, path: bytes) -> Any:
    """The low-level id of the dataset at ``path`` in the file ``fid``, None where there is
    none, for the readers of HDF5 files; a group, an empty dataset (``h5py.Empty``, no
    dataspace) or a damaged one is one line of ``source``'s naming the episode and key."""
    try:
        dsid = read_dataset(fid, path)
    except H5_ERRORS as e:
        raise source.error(damaged(e), episode=episode, key=key) from None
    if dsid is False:
        raise source.error("is a group, not an array", episode=episode, key=key)
    if dsid is not None and dsid.shape is None:
        raise source.error(
            "is an empty HDF5 dataset (no dataspace), not an array", episode=episode, key=key
        )
    return dsid


def read_whole(
    source: Source,
    episode: int,
    key: str,
    dsid: Any,
    fd: int | None,
    seen: dict[tuple[str, str], bool],
) -> Array:
    """:func:`load` for the readers of HDF5 files (``fd`` given by :func:`own_fd`), with a
    compression filter missing here taken from ``hdf5plugin`` where it is installed, and
    every error one line of ``source``'s naming the episode and key."""
    try:
        try:
            return load(dsid, fd, seen)
        except OSError:
            if missing_filter(dsid) is None or not load_filter_plugins():
                raise
            return load(dsid, fd, seen)  # hdf5plugin's filters now
    except MissingStorage as e:
        raise source.error(str(e), episode=episode, key=key) from None
    except H5_ERRORS as e:  # a chunk that does not decode (damaged file or filter)
        reason = missing_filter(dsid) or damaged(e)
        raise source.error(reason, episode=episode, key=key) from None
    except MemoryError as e:
        raise source.error(str(e), episode=episode, key=key) from None


def _checked(block: Array, sel: Selector) -> Array | None:
    """The selected columns of a (rows, width) block, or None where :meth:`Source.read` would
    raise (columns out of range or none, a NaN or Inf): the exact error comes from there."""
    if sel.columns is not None:
        try:
            block = sel.take(block)
        except ValueError:
            return None
    if block.shape[1] == 0:
        return None
    if block.dtype.kind == "f" and not sum_is_finite(block):
        return None
    return block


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

    try:
        group.visititems(visit)
    except KeyError as e:  # an object listed under the group that cannot be opened
        raise RuntimeError(str(e)) from None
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
        try:
            data = self._file.get("data")
            top = "" if isinstance(data, h5py.Group) else ", ".join(sorted(self._file.keys()))
        except H5_ERRORS as e:
            self._file.close()
            raise SourceError(damaged(e), file=self.path) from None
        if not isinstance(data, h5py.Group):
            top = top or "nothing"
            self._file.close()
            raise SourceError(
                f"no 'data' group of episodes (robomimic layout); the file holds: {top}",
                file=self.path,
            )
        # h5o.get_info tells groups from datasets without opening each object.
        group = h5py.h5o.TYPE_GROUP
        names = []
        key = "data"
        try:
            for k in data:
                # h5py gives bytes for a name it cannot decode: kept as the OS gives such a
                # file name (surrogate escapes), so it is refused only where selected.
                raw = k if isinstance(k, bytes) else k.encode()
                name = raw.decode("utf-8", "surrogateescape")
                key = f"data/{name!r}" if isinstance(k, bytes) else f"data/{name}"
                if h5py.h5o.get_info(data.id, raw).type == group:
                    names.append(name)
        except H5_ERRORS as e:
            self._file.close()
            raise SourceError(damaged(e), file=self.path, key=key) from None
        self._names = natural_sorted(names)
        if not self._names:
            self._file.close()
            raise SourceError("the 'data' group holds no episodes", file=self.path)
        self._fd: int | None = os.open(self.path, os.O_RDONLY)
        self._cache: dict[tuple[int, str], Any] = {}
        self._seen: dict[tuple[str, str], bool] = {}  # virtual datasets' sources found
        self._reopen()

    def _reopen(self) -> None:
        """Close and reopen the file: HDF5 keeps the metadata of every group it has opened
        until the file is closed (about 14 KB per episode), so a long read would grow."""
        self._cache.clear()
        self._file.close()
        self._file = open_hdf5(self.path)
        self._fid = self._file.id
        self._home = self._fid.fileno  # an external link's target has another
        self._opened: set[int] = set()

    def _fd_of(self, dsid: Any) -> int | None:
        return own_fd(dsid, self._fd, self._home)

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return is_hdf5_file(path)

    def episodes(self) -> list[str]:
        return list(self._names)

    def episode_name(self, episode: int) -> str:
        return self._names[episode]

    def _raw_name(self, episode: int) -> bytes:
        """The episode group's name as the file holds it."""
        return self._names[episode].encode("utf-8", "surrogateescape")

    def _path(self, episode: int, key: str) -> bytes:
        return b"data/" + self._raw_name(episode) + b"/" + key.lstrip("/").encode()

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
        dsid = dataset_of(self, episode, key, self._fid, self._path(episode, key))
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
        return read_whole(self, episode, key, dsid, self._fd_of(dsid), self._seen)

    def broken_link(self, episode: int, key: str) -> str | None:
        import h5py

        try:
            link = self._file.get(self._path(episode, key).decode("utf-8", "surrogateescape"),
                                  getlink=True)  # fmt: skip
        except (KeyError, *H5_ERRORS):  # a group on the way that is itself a broken link
            return None
        if isinstance(link, h5py.SoftLink):
            return f"is a soft link to {link.path}, which does not exist"
        if isinstance(link, h5py.ExternalLink):
            return f"is an external link to {link.filename}:{link.path}, which cannot be opened"
        return None

    def keys(self, episode: int) -> list[str]:
        try:
            return list_arrays(self._file["data"][self._raw_name(episode)])
        except (KeyError, *H5_ERRORS) as e:  # KeyError: listed, but no longer opens (cut)
            raise self.error(damaged(e), episode=episode) from None

    def read_many(
        self, episodes: Sequence[int], selection: KeySelection | None = None
    ) -> list[EpisodeSignals]:
        """Episodes whose arrays resolve alike (same keys, dtypes and widths; contiguous
        numbers) are read straight into one block per signal, checked at once (NaN / Inf,
        columns, the binary-like gripper column) and cut into per-episode views; anything
        unusual is read episode by episode, which gives the same signals and the exact
        error."""
        sel = selection or KeySelection()
        out: list[EpisodeSignals] = []
        for i in range(0, len(episodes), READ_GROUP):
            group = episodes[i : i + READ_GROUP]
            try:
                fast = self._read_group(group, sel) if len(group) > 1 else None
            except H5_ERRORS:  # damaged: each episode's own read names where
                fast = None
            out.extend(fast if fast is not None else super().read_many(group, sel))
        return out

    def _read_group(
        self, episodes: Sequence[int], sel: KeySelection
    ) -> list[EpisodeSignals] | None:
        eps = [int(e) for e in episodes]
        if any(not 0 <= e < len(self._names) for e in eps):
            return None
        if len(self._opened) + len(eps) > REOPEN_EVERY:
            self._reopen()  # once, before the group: its dataset ids stay valid while it is read
        self._opened.update(eps)
        opened: dict[tuple[int, str], Any] = {}

        def dataset(e: int, key: str) -> Any:
            hit = opened.get((e, key))
            if hit is None:
                path = self._path(e, key)
                hit = opened[(e, key)] = read_dataset(self._fid, path)
            return hit

        def resolve(e: int, given: Selector | None, what: str) -> Selector | None:
            if given is not None:
                return given
            for key in self.default_keys(e, what):
                found = dataset(e, key)
                if found is not None and found is not False:
                    return Selector(key)
            return None

        # Every episode of the group must resolve to the same selectors.
        chosen: list[Selector | None] = []
        wanted = {"actions": True, "eef": sel.read_eef, "gripper": sel.read_gripper}
        for what, given in (("actions", sel.actions), ("eef", sel.eef), ("gripper", sel.gripper)):
            if not wanted[what]:
                chosen.append(None)
                continue
            picks = [resolve(e, given, what) for e in eps]
            if any(pick != picks[0] for pick in picks[1:]):
                return None
            chosen.append(picks[0])
        actions_sel, eef_sel, gripper_sel = chosen
        if actions_sel is None:
            return None

        # Pass 1: the datasets' dtypes and shapes, alike across the group.
        rows: list[int] | None = None
        plans: list[tuple[list[Any], np.dtype[Any], tuple[int, ...]] | None] = []
        for what_sel in chosen:
            if what_sel is None:
                plans.append(None)
                continue
            found = [dataset(e, what_sel.path) for e in eps]
            if any(d is None or d is False for d in found):
                return None
            plan = self._plan(found, rows)
            if plan is None:
                return None
            rows = plan[2]
            plans.append((found, plan[0], plan[1]))
        assert rows is not None
        if min(rows) == 0:
            return None
        bounds = [0]
        for r in rows:
            bounds.append(bounds[-1] + r)

        # Pass 2: each signal read into one block, at the datasets' file offsets.
        blocks: list[tuple[Array, int] | None] = []
        for what_sel, planned in zip(chosen, plans, strict=True):
            if what_sel is None or planned is None:
                blocks.append(None)
                continue
            found, dtype, shape_tail = planned
            width = shape_tail[0] if shape_tail else 1
            try:
                block = np.empty((bounds[-1], width), dtype=dtype)
            except MemoryError:  # the episode's own read names it in the error
                return None
            for j, dsid in enumerate(found):
                part = block[bounds[j] : bounds[j + 1]]
                try:
                    _read_into(
                        dsid, part.reshape(rows[j], *shape_tail), self._fd_of(dsid), self._seen
                    )
                except OSError:  # the episode's own read names it in the error
                    return None
            taken = _checked(block, what_sel)
            if taken is None:
                return None
            blocks.append((taken, width))
        actions_block = blocks[0]
        assert actions_block is not None
        actions, raw_width = actions_block
        if sel.dims is not None:
            try:
                sel.dims.resolve(actions.shape[1])
            except ValueError:
                return None
        positions = None if blocks[1] is None else blocks[1][0]
        gripper = None if blocks[2] is None else blocks[2][0]
        binary = None
        starts = np.asarray(bounds[:-1], dtype=np.int64)
        if gripper_sel is not None:
            assert gripper is not None
            if gripper.shape[1] == 2 and FINGER_JOINT_KEYS.match(
                gripper_sel.path.rsplit("/", 1)[-1]
            ):
                gripper = np.abs(gripper.astype(np.float64)).mean(axis=1, keepdims=True)
        elif sel.read_gripper:
            binary = binary_like_many(actions[:, -1], starts)
        keys = {
            "actions": str(actions_sel),
            "eef": None if eef_sel is None else str(eef_sel),
            "gripper": None if gripper_sel is None else str(gripper_sel),
        }
        last_keys = {**keys, "gripper": str(_last_column(actions_sel, raw_width))}
        out = []
        for j, e in enumerate(eps):
            a, b = bounds[j], bounds[j + 1]
            acts = actions[a:b]
            if binary is not None and binary[j]:
                g: Array | None = acts[:, -1:]
                ks = last_keys
            else:
                g = None if gripper is None else gripper[a:b]
                ks = keys
            out.append(
                EpisodeSignals(
                    name=self._names[e],
                    actions=acts,
                    positions=None if positions is None else positions[a:b],
                    gripper=g,
                    keys=dict(ks),
                )
            )
        return out

    def _plan(
        self, ids: list[Any], rows: list[int] | None
    ) -> tuple[np.dtype[Any], tuple[int, ...], list[int]] | None:
        """The common dtype and trailing shape of a group's datasets and their row counts
        (which must equal ``rows`` where given), or None where they differ or are unusual."""
        dtype = None
        tail = None
        counts = []
        first_type = None
        for dsid in ids:
            tid = dsid.get_type()
            if first_type is None:
                first_type = tid
                dtype = tid.dtype
            elif not first_type.equal(tid):
                return None
            shape = dsid.shape
            if shape is None or len(shape) not in (1, 2):  # None: h5py.Empty
                return None
            if tail is None:
                tail = tuple(shape[1:])
            elif tuple(shape[1:]) != tail:
                return None
            counts.append(int(shape[0]))
        assert dtype is not None and tail is not None
        if dtype.kind not in "fiub" or dtype.fields is not None or dtype.subdtype is not None:
            return None
        if (tail and tail[0] == 0) or (rows is not None and counts != rows):
            return None
        return dtype, tail, counts

    def frames(self, episode: int, selection: KeySelection | None = None) -> int:
        return frames_from_shape(self, episode, selection)

    def filter(self, filter_key: str) -> list[int]:
        try:
            return self._filter(filter_key)
        except (KeyError, *H5_ERRORS) as e:  # KeyError: a link that does not resolve
            raise SourceError(damaged(e), file=self.path, key=f"mask/{filter_key}") from None

    def _filter(self, filter_key: str) -> list[int]:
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
        names = mask[filter_key]
        wrong = not isinstance(names, h5py.Dataset) or names.dtype.kind not in "SOU"
        if wrong or names.shape is None:
            if isinstance(names, h5py.Group):
                what = "a group"
            elif names.shape is None:
                what = "an empty HDF5 dataset (no dataspace)"
            else:
                what = f"of dtype {names.dtype}"
            raise SourceError(
                f"is {what}, not a list of demo names",
                file=self.path,
                key=f"mask/{filter_key}",
            )
        listed = [
            v.decode("utf-8", "surrogateescape") if isinstance(v, bytes) else str(v)
            for v in np.asarray(names[()]).reshape(-1)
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
