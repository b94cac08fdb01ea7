"""labels.zarr, schema v1 (SPEC section 5): the ordered writer and the reader.

:class:`LabelsWriter` appends episodes in source order into ``<out>.partial/`` (a zarr v3
group), writing whole chunks only, and on :meth:`LabelsWriter.finish` writes the attributes
and renames the store to ``<out>`` (SPEC section 6): a finished store only ever appears by
rename. :func:`open` reads a finished store back for ``skip-view`` and ``skip-train``.

Attributes, all strict JSON (NaN written as null):

- ``schema`` ``"skip-labels/1"``; ``tool`` ``{"name", "version"}``; ``labeler``;
- ``params``: exactly :data:`PARAM_KEYS` (the labeling keywords of
  :func:`skip_cli.annotate`, plus ``external`` (the mask file as given, or null),
  ``filter_key`` and ``episodes`` (the selection as given, or null));
- ``horizon``: the longest key segment over the dataset, 0 when there is none;
- ``source``: exactly :data:`SOURCE_KEYS` (``path`` as given, ``format``, ``size``, ``sha256``);
- ``keys``: exactly :data:`KEYS_KEYS`: the selectors that gave a, p and g, and ``dims``. A
  default that resolved differently across episodes is a list of the selectors used, in
  order of first use; one that never resolved (no eef, no gripper) is null;
- ``created``: UTC ISO-8601 (``2025-01-31T12:00:00Z``);
- ``stats``: exactly :data:`STATS_KEYS`. ``mean_skip_distance`` is the mean of
  ``t_star[t] - t`` over the frames that skip (not key, with a later key segment), 0 when
  none does.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
import uuid
import weakref
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol

import numpy as np

from skip_cli._core import KEYWORDS, annotate
from skip_cli.exceptions import DataError, ParameterError, first_line
from skip_cli.selectors import select_episodes
from skip_cli.sources.base import SourceError

SCHEMA = "skip-labels/1"
PARAM_KEYS = (*KEYWORDS, "external", "filter_key", "episodes")
SOURCE_KEYS = ("path", "format", "size", "sha256")
KEYS_KEYS = ("actions", "eef", "gripper", "dims")
STATS_KEYS = (
    "episodes",
    "frames",
    "key_ratio",
    "segments_per_episode",
    "mean_segment_length",
    "mean_skip_distance",
)
ATTR_KEYS = ("schema", "tool", "labeler", "params", "horizon", "source", "keys", "created", "stats")

FRAME_ARRAYS: dict[str, str] = {
    "key": "bool",
    "ratio": "float32",
    "bend": "float32",
    "keyframe": "bool",
    "next_key_start": "int64",
    "t_star": "int64",
}
"""Per-frame arrays and their stored dtypes."""
_INDEX_DTYPES: dict[str, str] = {
    "episodes/name": "str",
    "episodes/ends": "int64",
    "episodes/threshold": "float64",
    "segments/bounds": "int64",
    "segments/ends": "int64",
}
"""The episode and segment arrays' stored dtypes."""
FRAME_CHUNK = 1 << 18
EPISODE_CHUNK = 1 << 16
SEGMENT_CHUNK = 1 << 16


class EpisodeArrays(Protocol):
    """What the writer takes per episode (:class:`skip_cli.EpisodeLabels` is one)."""

    @property
    def ratio(self) -> Any: ...
    @property
    def bend(self) -> Any: ...
    @property
    def keyframe(self) -> Any: ...
    @property
    def key(self) -> Any: ...
    @property
    def next_key_start(self) -> Any: ...
    @property
    def t_star(self) -> Any: ...
    @property
    def segments(self) -> Any: ...
    @property
    def threshold(self) -> float: ...


def strict_json(value: Any) -> Any:
    """``value`` as plain JSON types, with NaN and infinities written as None."""
    if isinstance(value, Mapping):
        return {str(k): strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return [strict_json(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def utc_now() -> str:
    """The current time as UTC ISO-8601 with a ``Z``, to the second."""
    return datetime.now(timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")


def is_partial_run(path: Path) -> bool:
    """Whether ``path`` is what a run leaves in ``<out>.partial``: a folder holding its
    manifest, or, killed before the first one, only a zarr group of the store's own arrays
    (or nothing)."""
    if not path.is_dir():
        return False
    try:
        names = {p.name for p in path.iterdir()}
    except OSError:
        return False
    if MANIFEST in names:
        return True
    own = {"zarr.json", *(n.split("/")[0] for n in (*FRAME_ARRAYS, *_INDEX_DTYPES))}
    return names <= own


def partial_path(out: str | os.PathLike[str]) -> Path:
    """Where a run builds ``out`` before the rename: the sibling ``<out>.partial``."""
    p = Path(out)
    return p.parent / (p.name + ".partial")  # "." has no name to change: check_output says so


class OutputError(DataError):
    """The output cannot be written (exists without --overwrite, or a write failed)."""


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _lock(folder: Path) -> int | None:
    """An exclusive lock on ``folder``: ``flock`` on a descriptor of it, released when the
    descriptor is closed or the process ends, however it ends. None where there is no lock
    to take: no ``flock`` on the platform, or a filesystem without locks (some network
    filesystems), where runs go unguarded as before. An :class:`OutputError` where
    another process holds it."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on the platforms this project supports
        return None
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise OutputError(
            f"{folder}: another run is writing it; wait for that run to end, or give another --out"
        ) from None
    except OSError:  # ENOLCK, EOPNOTSUPP: the filesystem keeps no locks
        os.close(fd)
        return None
    return fd


def lock_folder(folder: Path) -> int | None:
    """:func:`_lock` for another command's output folder (held until the process ends)."""
    return _lock(folder)


def unlock_folder(fd: int | None) -> None:
    """Let go of a lock :func:`lock_folder` took."""
    _unlock(fd)


def _unlock(fd: int | None) -> None:
    if fd is not None:
        os.close(fd)


def check_not_in_use(out: str | os.PathLike[str]) -> None:
    """An :class:`OutputError` where another run is writing ``<out>.partial`` (two runs to
    one output would write into one store)."""
    partial = partial_path(out)
    if partial.is_dir():  # a folder, or a link to one (the lock is on the folder)
        _unlock(_lock(partial))


_HELD: dict[str, weakref.finalize[Any, Any]] = {}
"""The lock each live :class:`LabelsWriter` of this process holds, by its store's real
path: a new writer of the same store supersedes an old one (a cell run again in a
notebook), which would otherwise hold the lock until collected."""


def put_in_place(partial: Path, out: Path, *, then: Callable[[], object] | None = None) -> None:
    """Rename the finished folder ``partial`` to ``out``, an old ``out`` moved aside first
    (``os.replace`` cannot replace a non-empty folder) and removed after; ``then`` runs
    right after the rename. The renames are not stopped half-way: a Ctrl-C meanwhile is
    taken after them, as :class:`InterruptedAfterWriting` (``out`` is complete), and so is
    one while the old folder is being removed."""
    from skip_cli._interrupt import InterruptedAfterWriting, sigint_deferred

    aside = None
    with sigint_deferred() as interrupted:
        if out.exists() or out.is_symlink():
            aside = out.with_name(f"{out.name}.old-{uuid.uuid4().hex[:8]}")
            os.replace(out, aside)
        os.replace(partial, out)
        if then is not None:
            then()
    leftover = None if aside is None else str(aside)
    if interrupted:
        raise InterruptedAfterWriting(leftover)
    if aside is not None:
        try:
            _remove(aside)
        except KeyboardInterrupt:
            raise InterruptedAfterWriting(leftover) from None


class _DirectChunks:
    """Writes whole chunks of a 1-D local zarr v3 array (codecs ``bytes`` then ``zstd``)
    as zarr itself does: the chunk padded with the fill value, encoded by the same numcodecs
    Zstd, written to a temporary file and renamed to its key; a chunk equal to the fill
    value is not stored (``write_empty_chunks`` false). Byte for byte zarr's chunk, without
    zarr's asynchronous machinery per chunk."""

    def __init__(self, array: Any, root: Path, codec: Any) -> None:
        from zarr.core.buffer import default_buffer_prototype

        self.array = array
        self.root = root
        self.codec = codec
        self.fill = array.metadata.fill_value
        self.prototype = default_buffer_prototype()
        self.nd_buffer = self.prototype.nd_buffer
        self.made: set[Path] = set()

    def metadata(self, rows: int) -> bytes:
        """The array's ``zarr.json`` at ``rows`` rows, serialised by zarr itself."""
        new = self.array.metadata.update_shape((rows,))
        data: bytes = new.to_buffer_dict(self.prototype)["zarr.json"].to_bytes()
        return data

    def resize(self, rows: int) -> None:
        """What ``array.resize((rows,))`` writes when the array grows: its metadata."""
        self._put(self.root / "zarr.json", self.metadata(rows))

    @staticmethod
    def open(array: Any) -> _DirectChunks | None:
        """The direct writer of ``array``, or None where it is not exactly that layout."""
        try:
            import sys

            import numcodecs
            from zarr.codecs import BytesCodec, ZstdCodec
            from zarr.storage import LocalStore

            md = array.metadata
            codecs = tuple(md.codecs)
            store = array.store_path.store
            dtype = np.dtype(array.dtype)
            if not (
                md.zarr_format == 3
                and len(md.shape) == 1
                and len(codecs) == 2
                and type(codecs[0]) is BytesCodec
                and type(codecs[1]) is ZstdCodec
                and (codecs[0].endian is None or codecs[0].endian.value == sys.byteorder)
                and dtype.isnative
                and dtype.kind in "biuf"
                and type(store) is LocalStore
                and array.order == "C"
                and not array.async_array.config.write_empty_chunks
                and md.encode_chunk_key((7,)) == "c/7"
            ):
                return None
            codec = numcodecs.Zstd(level=codecs[1].level, checksum=codecs[1].checksum)
            direct = _DirectChunks(array, Path(store.root) / array.store_path.path, codec)
            # The metadata zarr wrote is the one this writer would write.
            if (direct.root / "zarr.json").read_bytes() != direct.metadata(md.shape[0]):
                return None
            return direct
        except Exception:  # any other zarr: its own write path
            return None

    def write(self, index: int, block: np.ndarray[Any, Any], chunk: int) -> None:
        if len(block) < chunk:
            full = np.full(chunk, self.fill, dtype=block.dtype)
            full[: len(block)] = block
        else:
            full = np.ascontiguousarray(block)
        path = self.root / self.array.metadata.encode_chunk_key((index,))
        if self.nd_buffer.from_numpy_array(full).all_equal(self.fill):
            path.unlink(missing_ok=True)
            return
        if path.parent not in self.made:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.made.add(path.parent)
        self._put(path, self.codec.encode(full))

    @staticmethod
    def _put(path: Path, data: Any) -> None:
        """Write a file whole, by a temporary file renamed into place (as zarr's store)."""
        tmp = path.with_suffix(f".{uuid.uuid4().hex}.partial")
        try:
            with tmp.open("wb") as f:
                f.write(data)
            tmp.replace(path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise


class _Column:
    """One growing zarr array, filled through a chunk-sized buffer and written in whole
    chunks, in order, by the writer's background thread (so labeling never waits on
    compression); at most :data:`_IN_FLIGHT` chunks per array are queued."""

    def __init__(
        self,
        array: Any,
        chunk: int,
        dtype: Any,
        executor: ThreadPoolExecutor,
        direct: _DirectChunks | None = None,
    ) -> None:
        self.array = array
        self.direct = direct
        self.chunk = chunk
        self.dtype = dtype
        self.tail = tuple(array.shape[1:])
        self.executor = executor
        self.buffer = np.empty((chunk, *self.tail), dtype=dtype)
        self.fill = 0
        self.rows = 0
        """Rows handed to the writer thread so far."""
        self.queued: deque[Future[None]] = deque()

    def add(self, values: np.ndarray[Any, Any]) -> None:
        n = len(values)
        done = 0
        while done < n:
            take = min(n - done, self.chunk - self.fill)
            self.buffer[self.fill : self.fill + take] = values[done : done + take]
            self.fill += take
            done += take
            if self.fill == self.chunk:
                self._hand_over()

    def add_many(self, parts: Sequence[np.ndarray[Any, Any]], total: int) -> None:
        """:meth:`add` of ``parts`` one after the other (``total`` rows in all), copied
        straight into the chunk buffer by one ``np.concatenate`` where they fit."""
        if not parts:
            return
        if self.fill + total > self.chunk or len(parts) == 1:
            self.add(parts[0] if len(parts) == 1 else np.concatenate(parts))
            return
        np.concatenate(parts, out=self.buffer[self.fill : self.fill + total], casting="same_kind")
        self.fill += total
        if self.fill == self.chunk:
            self._hand_over()

    def add_one(self, value: Any) -> None:
        self.buffer[self.fill] = value
        self.fill += 1
        if self.fill == self.chunk:
            self._hand_over()

    def _hand_over(self) -> None:
        block = self.buffer[: self.fill]
        start = self.rows
        self.rows += self.fill
        self.queued.append(self.executor.submit(self._write, block, start))
        while len(self.queued) > _IN_FLIGHT:
            self.queued.popleft().result()
        self.buffer = np.empty((self.chunk, *self.tail), dtype=self.dtype)
        self.fill = 0

    def _write(self, block: np.ndarray[Any, Any], start: int) -> None:
        if self.direct is not None:
            self.direct.resize(start + len(block))
            self.direct.write(start // self.chunk, block, self.chunk)
        else:
            self.array.resize((start + len(block), *self.tail))
            self.array[start : start + len(block)] = block

    def finish(self) -> None:
        """Write the last, partial chunk and wait for every write."""
        if self.fill:
            self._hand_over()
        while self.queued:
            self.queued.popleft().result()

    @property
    def total(self) -> int:
        """Rows added so far (written or still in the chunk buffer)."""
        return self.rows + self.fill

    def flush(self) -> None:
        """Wait for every queued write and write the rows still buffered as a partial chunk
        (kept in the buffer: the whole chunk is written again once full)."""
        if self.fill:
            block = self.buffer[: self.fill].copy()
            self.queued.append(self.executor.submit(self._write, block, self.rows))
        while self.queued:
            self.queued.popleft().result()

    def _chunk_dir(self) -> Path | None:
        store = self.array.store_path.store
        root = getattr(store, "root", None)
        return None if root is None else Path(root) / self.array.store_path.path

    def _chunk_key(self, i: int) -> str:
        key: str = self.array.metadata.encode_chunk_key((i, *(0 for _ in self.tail)))
        return key

    def sync(self, start: int) -> None:
        """fsync the metadata and the chunk files holding rows ``start`` onwards."""
        root = self._chunk_dir()
        if root is None:
            return
        paths = [root / "zarr.json"]
        for i in range(start // self.chunk, -(-self.total // self.chunk)):
            paths.append(root / self._chunk_key(i))
        for path in {*paths, *(q.parent for q in paths)}:
            _fsync(path)

    def stored(self) -> dict[str, int]:
        """The chunk files holding the rows written so far, by path inside the store: the
        size of each whole chunk (written once), -1 for a last, partial one (written again
        as it grows). A chunk of fill values has no file and is not listed."""
        root = self._chunk_dir()
        if root is None:
            return {}
        whole = self.total // self.chunk
        files = {}
        for i in range(-(-self.total // self.chunk)):
            rel = f"{self.array.store_path.path}/{self._chunk_key(i)}"
            try:
                size = (root / self._chunk_key(i)).stat().st_size
            except FileNotFoundError:
                continue
            files[rel] = size if i < whole else -1
        return files

    def restore(self, rows: int) -> None:
        """Resume at ``rows`` durable rows: drop what lies past them (chunk files, temporary
        files, the shape) and reload the last partial chunk into the buffer."""
        if self.direct is not None:
            self.direct.resize(rows)
        else:
            self.array.resize((rows, *self.tail))
        root = self._chunk_dir()
        keep = -(-rows // self.chunk)
        if root is not None and (root / "c").is_dir():
            for entry in (root / "c").iterdir():
                if not entry.name.isdigit() or int(entry.name) >= keep:
                    _remove(entry)
        base = rows // self.chunk * self.chunk
        if rows > base:
            try:
                self.buffer[: rows - base] = np.asarray(self.array[base:rows])
            except Exception as e:  # a chunk changed by hand: zarr's own decode errors
                where = root / self._chunk_key(base // self.chunk) if root else self.array
                raise OutputError(
                    f"{where}: a chunk the interrupted run wrote does not decode "
                    f"({type(e).__name__}); run without --resume to start again"
                ) from None
        self.rows = base
        self.fill = rows - base


def _fsync(path: Path) -> None:
    """fsync one file or folder, where it exists."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_text_durably(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` by write, fsync, rename of a file beside it, fsync of the
    folder: a reader sees the old file or the new one, never a part."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        with tmp.open("w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync(path.parent)


def write_json_durably(path: Path, value: Any) -> None:
    """Write ``value`` as JSON to ``path`` with :func:`write_text_durably`."""
    write_text_durably(path, json.dumps(strict_json(value), indent=1))


MANIFEST = "skip-resume.json"
"""The resume manifest inside ``<out>.partial/`` (removed from the finished store)."""
MANIFEST_SCHEMA = "skip-resume/1"
CHECKPOINT_SECONDS = 2.0
"""Least time between two checkpoints of a run (each flushes partial chunks and fsyncs)."""
KILL_ENV = "SKIP_CLI_TEST_KILL_AFTER"
"""Test hook, read only here: ``N`` kills this process with SIGKILL right after the N-th
durable checkpoint (0: the empty store's), ``unrecorded-N`` once the N-th checkpoint's data
is written but not yet its manifest (chunks past the recorded counts), ``before-rename``
just before the final rename. While it is set, every batch is checkpointed."""


def _test_kill(point: str) -> None:
    if os.environ.get(KILL_ENV) == point:
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


def read_manifest(out: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The resume manifest of ``<out>.partial``, or None where there is none."""
    path = partial_path(out) / MANIFEST
    try:
        with path.open() as f:
            value = json.load(f)
    except (OSError, ValueError):
        return None
    if not isinstance(value, dict) or value.get("schema") != MANIFEST_SCHEMA:
        return None
    return value


def kept_episodes(manifest: Mapping[str, Any] | None) -> int:
    """Episodes a resume manifest records as durable (0 without a manifest, or where it
    records no count: :func:`unresumable` says what is wrong with it)."""
    done = (manifest or {}).get("done")
    kept = done.get("episodes") if isinstance(done, Mapping) else None
    return kept if isinstance(kept, int) and not isinstance(kept, bool) and kept > 0 else 0


def _bounds_problem(bounds: np.ndarray[Any, Any], frames: int) -> str | None:
    """What is wrong with one episode's (M, 2) inclusive segment bounds, or None: each
    inside [0, frames), ending at or after its start, in order and apart (SPEC section 2,
    step 9: maximal runs)."""
    if not len(bounds):
        return None
    starts, ends = bounds[:, 0], bounds[:, 1]
    bad = np.flatnonzero((starts < 0) | (ends < starts) | (ends >= frames))
    if bad.size:
        s, e = (int(v) for v in bounds[bad[0]])
        return f"segment [{s}, {e}] is no run of frames 0..{frames - 1}"
    apart = np.flatnonzero(starts[1:] <= ends[:-1] + 1)
    if apart.size:
        i = int(apart[0])
        pair = f"{bounds[i].tolist()} and {bounds[i + 1].tolist()}"
        return f"segments {pair} overlap, touch or are out of order (not maximal runs)"
    return None


def segment_state(bounds: np.ndarray[Any, Any], counts: np.ndarray[Any, Any]) -> list[int]:
    """What the statistics sum over the segments ``bounds`` ((M, 2), episode-local) of
    consecutive episodes holding ``counts`` of them each: key frames, the longest segment,
    and the skip frames and the sum of their skip distances (a frame skips to the next
    segment's start; each episode's first gap starts at frame 0, the others after the
    previous segment of the same episode)."""
    if not len(bounds):
        return [0, 0, 0, 0]
    starts = bounds[:, 0]
    seg_lengths = bounds[:, 1] - starts + 1
    previous = np.empty_like(starts)
    previous[0] = 0
    previous[1:] = bounds[:-1, 1] + 1
    firsts = np.cumsum(counts) - counts
    previous[firsts[counts > 0]] = 0
    gaps = starts - previous
    return [
        int(seg_lengths.sum()),
        int(seg_lengths.max()),
        int(gaps.sum()),
        int((gaps * (gaps + 1) // 2).sum()),
    ]


def unresumable(out: str | os.PathLike[str], manifest: Mapping[str, Any]) -> str | None:
    """What keeps ``--resume`` from taking up the interrupted run in ``<out>.partial`` as its
    manifest records it, or None: progress counts that are no counts or disagree with the
    stored episodes, statistics that disagree with the stored segments, a store that cannot
    be read up to the durable rows (a chunk whose zstd checksum fails: damaged bytes of the
    same size, which :func:`missing_chunk` cannot see). Each chunk is decoded once, at
    about the speed of reading the store."""
    import zarr

    partial = partial_path(out)
    done = manifest.get("done")
    if not isinstance(done, Mapping):
        return f"{partial}: the manifest records no progress"

    def count(value: Any) -> bool:
        return isinstance(value, int) and not isinstance(value, bool) and value >= 0

    counts = [done.get(k) for k in ("episodes", "frames", "segments")]
    state = done.get("state")
    keys = done.get("keys")
    names = [n.lstrip("_") for n in LabelsWriter._STATE]
    if not all(count(c) for c in counts):
        return f"{partial}: the manifest's progress is damaged (done: {counts})"
    if not (isinstance(state, Mapping) and all(count(state.get(n)) for n in names)):
        return f"{partial}: the manifest's statistics are damaged"
    if not (
        isinstance(keys, Mapping)
        and all(isinstance(v, list) and all(isinstance(x, str) for x in v) for v in keys.values())
    ):
        return f"{partial}: the manifest's selectors are damaged"
    episodes, frames, segments = (int(c or 0) for c in counts)  # counts, checked above

    def chunks(name: str, n: int) -> Iterator[np.ndarray[Any, Any]]:
        """Rows ``[0, n)`` of ``name``, decoded a chunk at a time: memory stays flat, and a
        chunk that fails leaves no other read of zarr's pending, to be reported at exit."""
        node = group[name]
        if not isinstance(node, zarr.Array):
            raise KeyError(name)
        step = int(node.chunks[0]) or 1
        for lo in range(0, min(n, int(node.shape[0])), step):
            yield np.asarray(node[lo : min(lo + step, n)])

    def stored(name: str, n: int) -> np.ndarray[Any, Any]:
        parts = list(chunks(name, n))
        return np.concatenate(parts) if parts else np.zeros(0)

    try:
        group = zarr.open_group(str(partial), mode="r", zarr_format=3)
        ends = stored("episodes/ends", episodes)
        segment_ends = stored("segments/ends", episodes)
        held = {
            "episodes/name": len(stored("episodes/name", episodes)),
            "episodes/threshold": len(stored("episodes/threshold", episodes)),
            "episodes/ends": len(ends),
            "segments/ends": len(segment_ends),
        }
        for name in FRAME_ARRAYS:
            held[name] = sum(len(part) for part in chunks(name, frames))
        bounds = stored("segments/bounds", segments)
    except KeyError as e:
        return f"{partial}: an array the interrupted run wrote is missing ({e})"
    except (ValueError, TypeError, RuntimeError, OSError) as e:
        text = " ".join(str(e).split()) or type(e).__name__
        return f"{partial}: a chunk the interrupted run wrote does not decode ({text})"
    want = {name: episodes for name in held} | {name: frames for name in FRAME_ARRAYS}
    for name, rows in held.items():
        if rows != want[name]:
            return f"{partial}: {name} holds {rows} rows, the manifest records {want[name]}"
    last_end = int(ends[-1]) if episodes else 0
    last_segment = int(segment_ends[-1]) if episodes else 0
    if last_end != frames or last_segment != segments or len(bounds) != segments:
        return (
            f"{partial}: the manifest records {frames} frames and {segments} segments, the "
            f"stored episodes end at {last_end} and {last_segment}"
        )
    per_episode = np.diff(segment_ends, prepend=0)
    key_frames, horizon, skip_frames, skip_sum = segment_state(bounds, per_episode)
    recomputed = dict(
        zip(names, [key_frames, key_frames, horizon, skip_frames, skip_sum], strict=True)
    )
    if any(state[n] != recomputed[n] for n in names):
        return f"{partial}: the manifest's statistics disagree with the stored segments"
    return None


def missing_chunk(out: str | os.PathLike[str], manifest: Mapping[str, Any]) -> str | None:
    """What is wrong with the first chunk file the manifest records in ``<out>.partial``
    (gone, or another size than when it was made durable), or None where all are there."""
    partial = partial_path(out)
    chunks = manifest.get("chunks")
    for rel, size in (chunks if isinstance(chunks, dict) else {}).items():
        path = partial / rel
        try:
            have = path.stat().st_size if path.is_file() else None
        except OSError:
            have = None
        if have is None:
            return f"{path}: a chunk the interrupted run wrote is missing"
        if isinstance(size, int) and size >= 0 and have != size:
            return (
                f"{path}: a chunk the interrupted run wrote has changed ({have} bytes, was {size})"
            )
    return None


_IN_FLIGHT = 2


class LabelsWriter:
    """The single ordered writer of a labels store.

    ``LabelsWriter(out, overwrite=False)`` refuses an existing ``out`` and starts an empty
    ``<out>.partial/`` (replacing a stale one). :meth:`append` takes episodes in source
    order; :meth:`finish` writes the attributes and renames; :meth:`abort` removes the
    partial store (bad input leaves nothing behind).
    """

    def __init__(
        self,
        out: str | os.PathLike[str],
        *,
        overwrite: bool = False,
        run: Mapping[str, Any] | None = None,
        resume: Mapping[str, Any] | None = None,
    ) -> None:
        self.out = Path(out)
        self.partial = partial_path(self.out)
        self.overwrite = overwrite
        self.run: dict[str, Any] | None = None if run is None else dict(run)
        """What identifies the run (parameters, source, selectors, episodes, ``created``):
        with it, a resume manifest is written after each durable checkpoint."""
        self._checkpoints = 0
        self._last_checkpoint = time.monotonic()
        self._synced: list[int] = []
        """Rows of each column durable at the last checkpoint."""
        check_output(self.out, overwrite=overwrite)
        stale = _HELD.pop(os.path.realpath(self.partial), None)
        if stale is not None:
            stale()
        if resume is None:
            if (self.partial.exists() or self.partial.is_symlink()) and not is_partial_run(
                self.partial
            ):
                # A user's file or folder of that name was removed without a word.
                raise OutputError(
                    f"{self.partial}: exists and is not an interrupted skip-annotate run, "
                    "which a fresh start would replace; remove it yourself if it should go"
                )
            if self.partial.is_dir():
                # Another run's store (or the folder a link points to) is never removed
                # under it.
                old = _lock(self.partial)
                try:
                    _remove(self.partial)
                finally:
                    _unlock(old)
            elif self.partial.exists() or self.partial.is_symlink():
                _remove(self.partial)
            self.partial.parent.mkdir(parents=True, exist_ok=True)
            try:
                # Made here, not by zarr (whose mode "w" would remove a folder another run
                # made and locked meanwhile): one run makes it, the other is refused.
                os.mkdir(self.partial)
            except FileExistsError:
                raise OutputError(
                    f"{self.partial}: another run is writing it; wait for that run to end, or "
                    "give another --out"
                ) from None
        # Held until the store is in place or abandoned (or this process ends): a second
        # run to the same output is refused instead of writing into this store.
        self.release = weakref.finalize(self, _unlock, _lock(self.partial))
        """Let go of the store's lock (once; finish and abort do)."""
        held = os.stat(self.partial)
        self._identity = (held.st_dev, held.st_ino)
        """The folder this writer made (or resumed): abort removes only that one."""
        _HELD[os.path.realpath(self.partial)] = self.release
        try:
            self._open(resume)
        except BaseException:
            # Whatever stopped it (a damaged manifest, a full disk, Ctrl-C): the lock and
            # the writing thread go with the half-opened writer.
            executor = self.__dict__.get("_executor")
            if executor is not None:
                executor.shutdown(wait=True)
            self.release()
            raise

    def _open(self, resume: Mapping[str, Any] | None) -> None:
        """Open the store (create its arrays, or take up the interrupted run's)."""
        import zarr
        from zarr.codecs import ZstdCodec

        if resume is None:
            group = zarr.open_group(str(self.partial), mode="w-", zarr_format=3)
        else:
            group = zarr.open_group(str(self.partial), mode="r+", zarr_format=3)
        self._group = group
        # One thread writes every chunk, in order; no zarr array is written concurrently.
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="labels-writer")

        def column(
            parent: Any, name: str, dtype: Any, chunk: int, width: int = 0, direct: bool = False
        ) -> _Column:
            shape = (0, width) if width else (0,)
            chunks = (chunk, width) if width else (chunk,)
            kwargs: dict[str, Any] = {"fill_value": np.nan} if dtype == "float64" else {}
            # zstd's own checksum of each chunk: a damaged chunk that still decodes (16 bytes
            # overwritten inside a ratio chunk read as 2.8e29) is an error, not labels.
            kwargs["compressors"] = ZstdCodec(level=0, checksum=True)
            if resume is not None:
                array = parent[name]
            else:
                array = parent.create_array(name, shape=shape, dtype=dtype, chunks=chunks, **kwargs)
            return _Column(
                array,
                chunk,
                object if dtype is str else dtype,
                self._executor,
                _DirectChunks.open(array) if direct else None,
            )

        # The 1-D numeric arrays (nearly all the bytes) have their chunks written directly.
        self._frames = {
            name: column(group, name, dtype, FRAME_CHUNK, direct=True)
            for name, dtype in FRAME_ARRAYS.items()
        }
        episodes = group["episodes"] if resume is not None else group.create_group("episodes")
        self._names = column(episodes, "name", str, EPISODE_CHUNK)
        self._ends = column(episodes, "ends", "int64", EPISODE_CHUNK, direct=True)
        self._thresholds = column(episodes, "threshold", "float64", EPISODE_CHUNK, direct=True)
        segments = group["segments"] if resume is not None else group.create_group("segments")
        self._bounds = column(segments, "bounds", "int64", SEGMENT_CHUNK, width=2)
        self._segment_ends = column(segments, "ends", "int64", EPISODE_CHUNK, direct=True)
        self.episodes = 0
        self.frames = 0
        self.segments = 0
        # The names appended by this writer: a name twice makes a store the reader refuses.
        # (A resumed run's earlier names come from the same source listing, unique.)
        self._seen: set[str] = set()
        self._key_frames = 0
        self._segment_frames = 0
        self._horizon = 0
        self._skip_frames = 0
        self._skip_sum = 0
        self._keys: dict[str, list[str]] = {"actions": [], "eef": [], "gripper": []}
        if resume is not None:
            self._restore(resume)
        elif self.run is not None:
            self.checkpoint(force=True)

    # -- resuming ----------------------------------------------------------------------

    _STATE = ("_key_frames", "_segment_frames", "_horizon", "_skip_frames", "_skip_sum")

    def _durable(self) -> dict[str, Any]:
        return {
            "episodes": self.episodes,
            "frames": self.frames,
            "segments": self.segments,
            "state": {name.lstrip("_"): getattr(self, name) for name in self._STATE},
            "keys": self._keys,
        }

    def _restore(self, manifest: Mapping[str, Any]) -> None:
        done = manifest["done"]
        self.episodes = int(done["episodes"])
        self.frames = int(done["frames"])
        self.segments = int(done["segments"])
        for name in self._STATE:
            setattr(self, name, int(done["state"][name.lstrip("_")]))
        self._keys = {k: list(v) for k, v in done["keys"].items()}
        for column in self._frames.values():
            column.restore(self.frames)
        for column in (self._names, self._ends, self._thresholds, self._segment_ends):
            column.restore(self.episodes)
        self._bounds.restore(self.segments)
        self._synced = [c.total for c in self._columns()]
        self._checkpoints = int(manifest.get("checkpoints", -1)) + 1

    def checkpoint(self, *, force: bool = False) -> None:
        """Make what was appended so far durable and record it in the manifest (write,
        fsync, rename), at most every :data:`CHECKPOINT_SECONDS` unless ``force``."""
        if self.run is None:
            return
        testing = os.environ.get(KILL_ENV) is not None
        if not (force or testing) and time.monotonic() - self._last_checkpoint < CHECKPOINT_SECONDS:
            return
        columns = self._columns()
        for column in columns:
            column.flush()
        # Every chunk written since the last checkpoint (handed over or flushed) is synced.
        synced = self._synced or [0] * len(columns)
        for column, start in zip(columns, synced, strict=True):
            column.sync(start)
        _fsync(self.partial / "zarr.json")
        _test_kill(f"unrecorded-{self._checkpoints}")
        manifest = {
            "schema": MANIFEST_SCHEMA,
            **self.run,
            "checkpoints": self._checkpoints,
            "done": self._durable(),
            "chunks": {rel: size for c in columns for rel, size in c.stored().items()},
        }
        write_json_durably(self.partial / MANIFEST, manifest)
        self._last_checkpoint = time.monotonic()
        self._synced = [c.total for c in columns]
        _test_kill(str(self._checkpoints))
        self._checkpoints += 1

    def append(
        self, name: str, labels: EpisodeArrays, keys: Mapping[str, str | None] | None = None
    ) -> None:
        """Add the next episode (in source order) and the selectors that gave its signals."""
        self.append_many([(name, labels, keys)])

    def append_many(
        self,
        episodes: Sequence[tuple[str, EpisodeArrays, Mapping[str, str | None] | None]],
    ) -> None:
        """:meth:`append` of consecutive ``(name, labels, keys)`` episodes, with one copy per
        array for the whole batch and the statistics computed over the batch at once."""
        frame_parts: dict[str, list[np.ndarray[Any, Any]]] = {n: [] for n in FRAME_ARRAYS}
        bound_parts: list[np.ndarray[Any, Any]] = []
        lengths: list[int] = []
        counts: list[int] = []
        for i, (name, labels, _keys) in enumerate(episodes):
            missing = [
                a for a in (*FRAME_ARRAYS, "segments", "threshold") if not hasattr(labels, a)
            ]
            if missing:
                self.append_many(episodes[:i])
                raise OutputError(
                    f"episode {name}: {type(labels).__name__} is no episode's labels (it has "
                    f"no {missing[0]}; an EpisodeLabels has)"
                )
            key = np.asarray(labels.key, dtype=bool)
            frames = len(key)
            if frames == 0:
                self.append_many(episodes[:i])
                raise OutputError(
                    f"episode {name} has no frames (SPEC section 6: an empty episode is bad input)"
                )
            columns = (
                ("key", key),
                ("ratio", np.asarray(labels.ratio, dtype=np.float32)),
                ("bend", np.asarray(labels.bend, dtype=np.float32)),
                ("keyframe", np.asarray(labels.keyframe, dtype=bool)),
                ("next_key_start", np.asarray(labels.next_key_start, dtype=np.int64)),
                ("t_star", np.asarray(labels.t_star, dtype=np.int64)),
            )
            for col_name, values in columns:
                if values.shape != (frames,):
                    # The good episodes before this one are kept, as if appended one by one.
                    self.append_many(episodes[:i])
                    raise OutputError(
                        f"episode {name}: {col_name} has shape {values.shape}, expected ({frames},)"
                    )
                frame_parts[col_name].append(values)
            bounds = np.asarray(labels.segments, dtype=np.int64).reshape(-1, 2)
            problem = _bounds_problem(bounds, frames)
            if problem is not None:
                self.append_many(episodes[:i])
                raise OutputError(f"episode {name}: {problem}")
            bound_parts.append(bounds)
            lengths.append(frames)
            counts.append(len(bounds))
        if not episodes:
            return
        self._append(
            names=[name for name, _, _ in episodes],
            columns=frame_parts,
            lengths=np.asarray(lengths, dtype=np.int64),
            bound_parts=bound_parts,
            counts=np.asarray(counts, dtype=np.int64),
            thresholds=np.asarray([labels.threshold for _, labels, _ in episodes]),
            keys=[keys for _, _, keys in episodes],
        )

    def append_results(self, batch: Sequence[Any]) -> None:
        """Append a batch of results in order: a
        :class:`~skip_cli.annotate_job.ResultBatch` (its concatenated arrays copied as they
        are), or a sequence of per-episode results with ``name`` and ``keys``."""
        if getattr(batch, "segment_counts", None) is None:
            self.append_many([(r.name, r, r.keys) for r in batch])
            return
        whole: Any = batch
        n = len(whole)
        if not n:
            return
        ends = np.asarray(whole.ends, dtype=np.int64)
        frames = int(ends[-1])
        columns: dict[str, list[np.ndarray[Any, Any]]] = {}
        for col_name, dtype in FRAME_ARRAYS.items():
            values = np.asarray(getattr(batch, col_name), dtype=dtype)
            if values.shape != (frames,):
                raise OutputError(
                    f"a batch of {n} episodes from {whole.names[0]}: {col_name} has shape "
                    f"{values.shape}, expected ({frames},)"
                )
            columns[col_name] = [values]
        counts = np.asarray(whole.segment_counts, dtype=np.int64)
        self._append(
            names=list(whole.names),
            columns=columns,
            lengths=np.diff(ends, prepend=0),
            bound_parts=[np.asarray(whole.segments, dtype=np.int64).reshape(-1, 2)],
            counts=counts,
            thresholds=np.asarray(whole.threshold, dtype=np.float64),
            keys=whole.keys,
        )

    def _append(
        self,
        *,
        names: list[str],
        columns: Mapping[str, list[np.ndarray[Any, Any]]],
        lengths: np.ndarray[Any, np.dtype[np.int64]],
        bound_parts: list[np.ndarray[Any, Any]],
        counts: np.ndarray[Any, np.dtype[np.int64]],
        thresholds: np.ndarray[Any, Any],
        keys: Sequence[Mapping[str, str | None] | None],
    ) -> None:
        """Add consecutive episodes: per-frame columns (as parts, in order), frame counts,
        segment bounds (as parts) and counts, thresholds and the selectors per episode."""
        batch: set[str] = set()
        for name in names:
            if not isinstance(name, str) or not name:
                raise OutputError(f"an episode name must be a non-empty string, got {name!r}")
            try:
                name.encode("utf-8")
            except UnicodeEncodeError:  # a file name of other bytes, as the OS gives it
                raise OutputError(
                    f"the episode name {name!r} is not valid UTF-8, as labels.zarr stores names"
                ) from None
            if name in self._seen or name in batch:
                raise OutputError(f"episode {name}: appended twice (episode names are unique)")
            batch.add(name)
        self._seen.update(batch)
        total = int(lengths.sum())
        for col_name, parts in columns.items():
            self._frames[col_name].add_many(parts, total)
        n = len(names)
        ends = self.frames + np.cumsum(lengths)
        segment_ends = self.segments + np.cumsum(counts)
        self.episodes += n
        self.frames = int(ends[-1])
        self.segments = int(segment_ends[-1])
        name_array = np.empty(n, dtype=object)
        name_array[:] = names
        self._names.add(name_array)
        self._ends.add(ends)
        self._thresholds.add(thresholds)
        self._segment_ends.add(segment_ends)
        segments = int(counts.sum())
        if segments:
            bounds = np.concatenate(bound_parts) if len(bound_parts) > 1 else bound_parts[0]
            self._bounds.add(bounds)
            key_frames, horizon, skip_frames, skip_sum = segment_state(bounds, counts)
            self._key_frames += key_frames
            self._segment_frames += key_frames
            self._horizon = max(self._horizon, horizon)
            self._skip_frames += skip_frames
            self._skip_sum += skip_sum
        last: Mapping[str, str | None] | None = None
        for k in keys:
            if k is None or k is last or k == last:
                continue
            last = k
            for what, selector in k.items():
                used = self._keys.setdefault(what, [])
                if selector is not None and selector not in used:
                    used.append(selector)

    @property
    def horizon(self) -> int:
        """The longest key segment so far (SPEC section 4's ``auto``), 0 when none."""
        return self._horizon

    def stats(self) -> dict[str, Any]:
        """The ``stats`` attribute for the episodes appended so far."""
        return {
            "episodes": self.episodes,
            "frames": self.frames,
            "key_ratio": self._key_frames / self.frames if self.frames else 0.0,
            "segments_per_episode": self.segments / self.episodes if self.episodes else 0.0,
            "mean_segment_length": self._segment_frames / self.segments if self.segments else 0.0,
            "mean_skip_distance": self._skip_sum / self._skip_frames if self._skip_frames else 0.0,
        }

    def keys(self, dims: str | None) -> dict[str, Any]:
        """The ``keys`` attribute: the selectors the appended episodes used."""
        out: dict[str, Any] = {}
        for what in ("actions", "eef", "gripper"):
            used = self._keys.get(what, [])
            out[what] = None if not used else used[0] if len(used) == 1 else list(used)
        out["dims"] = dims
        return out

    def finish(
        self,
        *,
        labeler: str,
        params: Mapping[str, Any],
        source: Mapping[str, Any],
        dims: str | None,
        created: str | None = None,
        tool_version: str | None = None,
    ) -> Path:
        """Write the remaining chunks and the attributes, then rename to ``out``."""
        if self.episodes == 0:
            raise OutputError("no episodes to write")
        from skip_cli._core import LABELERS

        if labeler not in LABELERS:  # a store the reader would refuse
            raise OutputError(f"labeler {labeler!r} is none of {', '.join(LABELERS)}")
        try:
            for column in self._columns():
                column.finish()
        finally:
            self._executor.shutdown(wait=True)
        if tool_version is None:
            from skip_cli import __version__ as tool_version
        attrs = {
            "schema": SCHEMA,
            "tool": {"name": "skip-cli", "version": tool_version},
            "labeler": labeler,
            "params": {k: params.get(k) for k in PARAM_KEYS},
            "horizon": self._horizon,
            "source": {k: source.get(k) for k in SOURCE_KEYS},
            "keys": self.keys(dims),
            "created": created or utc_now(),
            "stats": self.stats(),
        }
        self._group.update_attributes(strict_json(attrs))
        if self.run is not None:
            self.checkpoint(force=True)
        _test_kill("before-rename")
        # Again at the end, of the kind too: a user's folder or file put at the output while
        # the run went on was replaced by --overwrite, though it is no labels store.
        check_output(
            self.out, overwrite=self.overwrite, replaces=("a labels store", is_labels_store)
        )
        try:
            put_in_place(
                self.partial, self.out, then=lambda: (self.out / MANIFEST).unlink(missing_ok=True)
            )
        finally:
            self.release()
        return self.out

    def _columns(self) -> list[_Column]:
        return [
            *self._frames.values(),
            self._names,
            self._ends,
            self._thresholds,
            self._bounds,
            self._segment_ends,
        ]

    def leave(self) -> None:
        """Stop writing and keep ``<out>.partial`` as its manifest records it, for
        ``--resume`` (a run that failed on no fault of its input)."""
        self._executor.shutdown(wait=True, cancel_futures=True)
        self.release()

    def abort(self) -> None:
        """Remove ``<out>.partial`` (nothing is left behind on bad input)."""
        self._executor.shutdown(wait=True, cancel_futures=True)
        try:
            try:
                now = os.stat(self.partial)
            except OSError:
                return  # gone already
            # A folder made at that name since (the user's, after this one was removed
            # under the run) is not this run's to remove.
            if (now.st_dev, now.st_ino) == self._identity:
                _remove(self.partial)
        finally:
            self.release()


def is_labels_store(path: Path) -> bool:
    """True for a labels store (a zarr group whose ``schema`` is this schema's) or an empty
    folder: what ``skip-annotate --overwrite`` may replace."""
    if not path.is_dir() or path.is_symlink():
        return False
    if not any(path.iterdir()):
        return True
    try:
        meta = json.loads((path / "zarr.json").read_text())
    except (OSError, ValueError):
        return False
    attrs = meta.get("attributes") if isinstance(meta, dict) else None
    return isinstance(attrs, dict) and attrs.get("schema") == SCHEMA


def check_output(
    out: Path,
    *,
    overwrite: bool,
    inputs: Sequence[str | os.PathLike[str]] = (),
    replaces: tuple[str, Callable[[Path], bool]] | None = None,
    scratch: Sequence[Path] = (),
) -> None:
    """Refuse an ``out`` that is one of the command's ``inputs``, lies inside one or holds
    one (inputs are never modified, not even with ``--overwrite``), and an existing ``out``
    unless ``overwrite`` (SPEC section 6). ``inputs`` may be fsspec URLs. With ``replaces``
    (what the command writes, and a test of it), ``--overwrite`` replaces only such an
    output: a folder of something else is never removed. ``scratch``: the other paths the
    command writes and removes (skip-annotate's ``<out>.partial``), held to the same rule."""
    from skip_cli.sources.remote import is_url, local_path

    if out.name in ("", ".", ".."):
        # "." and "/" have no name to build a working copy beside (a traceback before).
        raise OutputError(f"{out}: name the output itself (a file or folder name), not '{out}'")
    for given in inputs:
        source = str(given)
        if is_url(source):
            local = local_path(source)
            if local is None:
                continue  # another filesystem: a local output cannot touch it
            source = local
        src = Path(source).resolve()
        for path in (out, *scratch):
            dst = path.resolve()
            if dst == src or src in dst.parents or dst in src.parents:
                what = "the output" if path == out else f"the output's working copy {path}"
                raise OutputError(
                    f"{out}: {what} must not be an input ({given}), lie inside one or hold one"
                )
    if (out.exists() or out.is_symlink()) and not overwrite:
        raise OutputError(f"{out}: the output exists; pass --overwrite to replace it")
    if replaces is not None and (out.exists() or out.is_symlink()):
        what, test = replaces
        if not test(out):
            raise OutputError(
                f"{out}: exists and is not {what}; --overwrite replaces only that "
                "(remove it yourself if it should go)"
            )


# -- reading ---------------------------------------------------------------------------


@dataclass(frozen=True)
class LabeledEpisode:
    """One episode of a labels store; per-frame arrays have ``frames`` entries."""

    name: str
    index: int
    """Position in the store (source order of the labeled episodes)."""
    start: int
    """First row of the episode in the concatenated per-frame arrays."""
    stop: int
    key: np.ndarray[Any, np.dtype[np.bool_]]
    ratio: np.ndarray[Any, np.dtype[np.float32]]
    bend: np.ndarray[Any, np.dtype[np.float32]]
    keyframe: np.ndarray[Any, np.dtype[np.bool_]]
    next_key_start: np.ndarray[Any, np.dtype[np.int64]]
    t_star: np.ndarray[Any, np.dtype[np.int64]]
    segments: np.ndarray[Any, np.dtype[np.int64]]
    """(M, 2) episode-local inclusive ``[start, end]``."""
    threshold: float
    """tau of step 5 for msk, NaN for other labelers."""

    @property
    def frames(self) -> int:
        return self.stop - self.start


def relabel_problem(
    key: np.ndarray[Any, Any],
    t_star: np.ndarray[Any, Any],
    next_key_start: np.ndarray[Any, Any] | None = None,
    segments: np.ndarray[Any, Any] | None = None,
) -> tuple[str, int] | None:
    """The first of an episode's stored ``segments/bounds``, ``next_key_start`` and
    ``t_star`` that disagrees with its ``key`` under SPEC sections 2 (step 9) and 4, with the
    first frame (or segment) where it does; None where all agree. Every labeler's targets
    follow from its key mask, so a store whose targets do not is damaged. The targets the
    mask gives are the core's own: its external labeler, given the mask, with no head."""
    k = np.asarray(key, dtype=bool)
    want = annotate(
        np.zeros((len(k), 1)), labeler="external", external=k.astype(np.float64), exclude_head=0.0
    )
    if segments is not None:
        got = np.asarray(segments).reshape(-1, 2)
        if got.shape != want.segments.shape:
            return "segments/bounds", min(len(got), len(want.segments))
        wrong = np.flatnonzero((got != want.segments).any(axis=1))
        if wrong.size:
            return "segments/bounds", int(wrong[0])
    fields = [("t_star", t_star, want.t_star)]
    if next_key_start is not None:
        fields.insert(0, ("next_key_start", next_key_start, want.next_key_start))
    for name, got_field, want_field in fields:
        wrong = np.flatnonzero(np.asarray(got_field) != want_field)
        if wrong.size:
            return name, int(wrong[0])
    return None


def _not_labels(path: str | os.PathLike[str], why: str) -> SourceError:
    """The error for ``path``, which is no labels store for ``why``; where it is a dataset
    skip-annotate reads (a likely mix-up of ``--labels`` and ``--source``), that is said
    instead."""
    from skip_cli.exceptions import SkipError
    from skip_cli.sources import detect

    try:
        fmt = detect(path).format
    except (SkipError, OSError):
        return SourceError(why, file=str(path))
    kind = {"hdf5": "an HDF5", "act": "an ACT", "lerobot": "a LeRobot", "mcap": "an MCAP"}
    return SourceError(
        f"{kind.get(fmt, 'a ' + fmt)} dataset, not a labels store: label it with "
        "skip-annotate first",
        file=str(path),
    )


class Labels:
    """A finished labels store opened read-only (see :func:`open`)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        import zarr

        self.path = Path(path)
        if not self.path.exists():
            raise SourceError("no such labels store", file=str(path))
        if self.path.is_dir() and not os.access(self.path, os.R_OK | os.X_OK):
            raise SourceError("cannot read the labels store: permission denied", file=str(path))
        # Only a <out>.partial: a finished store may keep its manifest (a kill between
        # putting the store in place and removing the manifest), and is complete.
        if self.path.name.endswith(".partial") and (self.path / MANIFEST).exists():
            raise SourceError(
                "the unfinished store of an interrupted skip-annotate run; finish it with the "
                "same command and --resume, then read the store it puts in place",
                file=str(path),
            )
        if not (self.path / "zarr.json").is_file() and (self.path / ".zgroup").is_file():
            raise _not_labels(
                path,
                f"a zarr v2 group, not a {SCHEMA} store (SPEC section 5: a zarr v3 group)",
            )
        try:
            group: Any = zarr.open_group(str(self.path), mode="r")
            self.attrs: dict[str, Any] = dict(group.attrs.asdict())
        except (FileNotFoundError, ValueError, OSError, KeyError, TypeError) as e:
            why = (
                f"not a zarr labels store: {first_line(e)}"
                if (self.path / "zarr.json").exists()
                else "not a labels store (a zarr v3 group holds a zarr.json; this has none)"
            )
            raise _not_labels(path, why) from None
        self._group: Any = group
        if self.attrs.get("schema") != SCHEMA:
            raise _not_labels(path, f"not a {SCHEMA} store (schema {self.attrs.get('schema')!r})")
        self._check_arrays()
        try:
            self.names: list[str] = [str(n) for n in self._group["episodes/name"][...]]
            self.ends = np.asarray(self._group["episodes/ends"][...], dtype=np.int64)
            self.thresholds = np.asarray(self._group["episodes/threshold"][...], dtype=np.float64)
            self.segment_ends = np.asarray(self._group["segments/ends"][...], dtype=np.int64)
        except KeyError as e:
            raise SourceError(f"the store lacks {e}", file=str(path)) from None
        except (RuntimeError, ValueError, OSError) as e:  # a chunk that does not decode
            raise SourceError(f"cannot read the episode index: {e}", file=str(path)) from None
        if not self.names:
            # skip-annotate writes none such (it refuses an empty selection): readers found
            # nothing to train on or show only after work (skip-train, an IndexError).
            raise self._damaged("the store holds no episodes", "episodes/name")
        self._check_structure()
        self.starts = np.concatenate([[0], self.ends[:-1]]).astype(np.int64)
        self._by_name = {name: i for i, name in enumerate(self.names)}
        self._source_episodes: list[str] | None = None

    def _check_arrays(self) -> None:
        """Every array of SPEC section 5 is there, an array (not a group, with metadata that
        reads), of its rank and of its kind of dtype: a float ``t_star`` was cast to whole
        frames, and trained on, without a word."""
        import zarr

        # The kind of dtype each stored dtype admits: another implementation's int32 reads.
        kinds_of = {"bool": "b", "float32": "f", "float64": "f", "int64": "iu", "str": "TUO"}
        wanted = {
            name: (kinds_of[dtype], 2 if name == "segments/bounds" else 1)
            for name, dtype in {**FRAME_ARRAYS, **_INDEX_DTYPES}.items()
        }
        for name, (kinds, rank) in wanted.items():
            try:
                node = self._group[name]
            except KeyError:
                raise self._damaged(f"the array {name!r} is missing", name) from None
            except (ValueError, TypeError, OSError) as e:  # its zarr.json does not read
                raise self._damaged(
                    f"the array {name!r} cannot be opened: {first_line(e)}", name
                ) from None
            if not isinstance(node, zarr.Array):
                raise self._damaged(f"{name} is a group, not an array", name)
            kind = getattr(node.dtype, "kind", "O")
            if kind not in kinds or len(node.shape) != rank:
                raise self._damaged(
                    f"{name} is {node.dtype} of rank {len(node.shape)}; SPEC section 5 stores "
                    f"it as {FRAME_ARRAYS.get(name) or _INDEX_DTYPES[name]} of rank {rank}",
                    name,
                )

    def _damaged(self, what: str, key: str | None = None) -> SourceError:
        return SourceError(f"damaged labels store: {what}", file=str(self.path), key=key)

    def _check_structure(self) -> None:
        """The attributes and array shapes SPEC section 5 fixes, so that a store edited by
        hand is refused here, in one line, rather than read wrongly."""
        bad = self._damaged

        kinds: dict[str, tuple[type, str]] = {
            "labeler": (str, "string"),
            "params": (dict, "mapping"),
            "horizon": (int, "whole number"),
            "source": (dict, "mapping"),
            "keys": (dict, "mapping"),
            "stats": (dict, "mapping"),
            "created": (str, "string"),
            "tool": (dict, "mapping"),
        }
        for name, (kind, called) in kinds.items():
            value = self.attrs.get(name)
            if not isinstance(value, kind) or isinstance(value, bool):
                raise bad(f"the attribute {name!r} is missing or not a {called}", name)
        if self.attrs["horizon"] < 0:
            raise bad(f"horizon {self.attrs['horizon']} is negative", "horizon")
        from skip_cli._core import LABELERS

        if self.attrs["labeler"] not in LABELERS:
            # skip-train and skip-view would show and train on labels of no known kind.
            raise bad(
                f"labeler {self.attrs['labeler']!r} is none of {', '.join(LABELERS)}", "labeler"
            )
        source = self.attrs["source"]
        size, digest = source.get("size"), source.get("sha256")
        if size is not None and (not isinstance(size, int) or isinstance(size, bool) or size < 0):
            # Compared with the source's size now: a string said "86448 -> 86448 bytes".
            raise bad(f"source.size is {size!r}, not a count of bytes", "source")
        if digest is not None and not isinstance(digest, str):
            raise bad(f"source.sha256 is {digest!r}, not a string", "source")
        from skip_cli.exceptions import ParameterError
        from skip_cli.selectors import Selector

        for signal in ("actions", "eef", "gripper"):
            chosen = self.attrs["keys"].get(signal)
            # A selector, a list of them (a default that resolved differently across
            # episodes: each episode's), or null (none).
            for one in chosen if isinstance(chosen, list) else [chosen]:
                if one is None:
                    continue
                if not isinstance(one, str):
                    raise bad(f"keys.{signal} holds {one!r}, not a selector", "keys")
                try:
                    Selector.parse(one)
                except ParameterError as e:
                    raise bad(f"keys.{signal} {one!r} is no selector: {e}", "keys") from None
        count = len(self.ends)
        for name, arr in (
            ("episodes/name", self.names),
            ("episodes/threshold", self.thresholds),
            ("segments/ends", self.segment_ends),
        ):
            if len(arr) != count:
                raise bad(f"{name} has {len(arr)} entries, episodes/ends {count}", name)
        for name, ends in (("episodes/ends", self.ends), ("segments/ends", self.segment_ends)):
            if count and (ends[0] < 0 or bool((np.diff(ends) < 0).any())):
                raise bad(f"{name} must be non-negative and non-decreasing", name)
        empty = np.flatnonzero(np.diff(self.ends, prepend=0) == 0)
        if empty.size:
            # SPEC section 6: an empty episode is bad input (skip-view failed on it later).
            raise bad(f"episode {self.names[int(empty[0])]} has no frames", "episodes/ends")
        seen: set[str] = set()
        for name in self.names:
            if name in seen:
                raise bad(f"episodes/name holds {name!r} twice", "episodes/name")
            seen.add(name)
        frames = int(self.ends[-1]) if count else 0
        segments = int(self.segment_ends[-1]) if count else 0
        shapes: dict[str, tuple[int, ...]] = {name: (frames,) for name in FRAME_ARRAYS}
        shapes["segments/bounds"] = (segments, 2)
        for name, shape in shapes.items():
            held = tuple(self._group[name].shape)  # there, an array: _check_arrays
            if held != shape:
                raise bad(f"{name} has shape {held}, the episodes need {shape}", name)
        # The horizon is the longest key segment (SPEC section 4): skip-train's auto horizon
        # trusts it, and a wrong one trained another chunk length without a word.
        bounds = np.asarray(self._read("segments/bounds"), dtype=np.int64).reshape(-1, 2)
        inverted = np.flatnonzero(bounds[:, 1] < bounds[:, 0])
        if inverted.size:
            lo, hi = (int(v) for v in bounds[inverted[0]])
            raise bad(f"segment [{lo}, {hi}] ends before it starts", "segments/bounds")
        longest = int((bounds[:, 1] - bounds[:, 0] + 1).max()) if len(bounds) else 0
        if self.attrs["horizon"] != longest:
            raise bad(
                f"horizon {self.attrs['horizon']} is not the longest key segment, {longest}",
                "horizon",
            )

    def _read(self, name: str, sel: Any = Ellipsis) -> np.ndarray[Any, Any]:
        """``self._group[name][sel]``, a chunk that does not decode as a SourceError."""
        import zarr

        try:
            node = self._group[name] if name else None
            if not isinstance(node, zarr.Array):  # a group (``episodes``), or no name at all
                raise KeyError(name)
            return np.asarray(node[sel])
        except KeyError:
            raise SourceError(f"no array {name!r} in the labels", file=str(self.path)) from None
        except (RuntimeError, ValueError, OSError) as e:
            from skip_cli.sources.zarr import settle_zarr

            settle_zarr()  # the chunks still in flight: no asyncio lines after the error
            raise SourceError(
                f"cannot read {name} (a damaged chunk?): {e}", file=str(self.path), key=name
            ) from None

    # attributes
    @property
    def schema(self) -> str:
        return str(self.attrs["schema"])

    @property
    def labeler(self) -> str:
        return str(self.attrs["labeler"])

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.attrs["params"])

    @property
    def horizon(self) -> int:
        return int(self.attrs["horizon"])

    @property
    def source(self) -> dict[str, Any]:
        return dict(self.attrs["source"])

    @property
    def keys(self) -> dict[str, Any]:
        return dict(self.attrs["keys"])

    @property
    def stats(self) -> dict[str, Any]:
        return dict(self.attrs["stats"])

    @property
    def created(self) -> str:
        return str(self.attrs["created"])

    @property
    def frames(self) -> int:
        return int(self.ends[-1]) if len(self.ends) else 0

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[LabeledEpisode]:
        for i in range(len(self)):
            yield self.episode(i)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    # episodes
    def index(self, which: str | int, source_names: Sequence[str] | None = None) -> int:
        """The position in the store of one episode: an int is that position; a string is
        an exact name, else ``episode_N`` or ``N``, a position in the *source's* order
        (SPEC section 5; see :meth:`select`)."""
        if isinstance(which, (int, np.integer)) and not isinstance(which, bool):
            if not 0 <= int(which) < len(self):
                raise SourceError(
                    f"episode {which} is out of range: the labels hold {len(self)} episodes",
                    file=str(self.path),
                )
            return int(which)
        if not isinstance(which, str):
            raise SourceError(
                f"an episode is a name or a position, not {which!r}", file=str(self.path)
            )
        if which in self._by_name or which.strip() in self._by_name:
            return self._by_name[which if which in self._by_name else which.strip()]
        if ":" in which or "," in which:
            raise SourceError(
                f"{which!r} names several episodes; use select()", file=str(self.path)
            )
        return self.select(which, source_names)[0]

    def select(self, spec: str | None, source_names: Sequence[str] | None = None) -> list[int]:
        """Positions in the store of the episodes a selection (names, ``N``, ``episode_N``,
        ``A:B``, comma lists) names, as ``--episodes`` takes it (SPEC section 5): an exact
        name wins, and positions are in the source's order. Where the store holds some of
        its source's episodes (labeled with ``--episodes`` or ``--filter-key``) they are
        resolved against ``source_names`` (the source's :meth:`~Source.episodes`), or
        against the recorded source, opened for its list; an episode so named that the
        store does not hold is an error, never another episode."""
        if spec is None:
            return list(range(len(self)))
        for whole in (spec, spec.strip()):
            if whole in self._by_name:
                return [self._by_name[whole]]
        items = [item.strip() for item in spec.split(",") if item.strip()]
        if items and all(item in self._by_name for item in items):
            # Names only: no position to resolve, so no need of the source's list.
            return sorted({self._by_name[item] for item in items})
        names = source_names
        if names is None:
            names = self.names if self.holds_whole_source else self._source_names()
        try:
            picked = [names[p] for p in select_episodes(names, spec, holder="its source")]
        except (DataError, ParameterError) as e:  # ParameterError: an empty selection
            raise SourceError(str(e), file=str(self.path)) from None
        missing = [n for n in picked if n not in self._by_name]
        if missing:
            held = ", ".join(self.names[:3]) + (", ..." if len(self) > 3 else "")
            raise SourceError(
                f"{spec!r} selects the source's episode {missing[0]}, which these labels do "
                f"not hold (they hold {len(self)} of the source's {len(names)}: {held})",
                file=str(self.path),
            )
        return [self._by_name[n] for n in picked]

    @property
    def holds_whole_source(self) -> bool:
        """Whether the store was labeled from every episode of its source, in its order
        (no ``--episodes`` or ``--filter-key`` recorded): then the store's positions are the
        source's."""
        params = self.attrs.get("params") or {}
        # Recorded as null, both: a store that does not record them (another writer's)
        # may hold some episodes, and its positions are then resolved against the source.
        recorded = "episodes" in params and "filter_key" in params
        return recorded and params["episodes"] is None and params["filter_key"] is None

    def _source_names(self) -> list[str]:
        """The recorded source's episode names (opened once), for positions in its order."""
        if self._source_episodes is None:
            from skip_cli.sources import source_exists

            where = self.source_path()
            if not source_exists(where):
                raise SourceError(
                    "positions (N, episode_N, A:B) are the source's, and these labels hold "
                    f"some of its episodes: its list is needed, but it is not at {where}; "
                    "name the episodes, or pass the source's episode list",
                    file=str(self.path),
                )
            with self.open_source() as src:
                self._source_episodes = list(src.episodes())
        return self._source_episodes

    def episode(self, which: str | int) -> LabeledEpisode:
        """One episode's labels, by name or position (SPEC section 5)."""
        i = self.index(which)
        start, stop = int(self.starts[i]), int(self.ends[i])
        seg_start = int(self.segment_ends[i - 1]) if i else 0
        seg_stop = int(self.segment_ends[i])
        rows = slice(start, stop)
        episode = LabeledEpisode(
            name=self.names[i],
            index=i,
            start=start,
            stop=stop,
            key=self._read("key", rows).astype(bool, copy=False),
            ratio=self._read("ratio", rows).astype(np.float32, copy=False),
            bend=self._read("bend", rows).astype(np.float32, copy=False),
            keyframe=self._read("keyframe", rows).astype(bool, copy=False),
            next_key_start=self._read("next_key_start", rows).astype(np.int64, copy=False),
            t_star=self._read("t_star", rows).astype(np.int64, copy=False),
            segments=self._read("segments/bounds", slice(seg_start, seg_stop))
            .astype(np.int64, copy=False)
            .reshape(-1, 2),
            threshold=float(self.thresholds[i]),
        )
        problem = relabel_problem(
            episode.key, episode.t_star, episode.next_key_start, episode.segments
        )
        if problem is not None:
            name, at = problem
            where = "segment" if name == "segments/bounds" else "frame"
            raise SourceError(
                f"damaged labels store: {name} disagrees with the key mask at {where} {at}",
                file=str(self.path),
                episode=episode.name,
                key=name,
            )
        return episode

    def array(self, name: str) -> np.ndarray[Any, Any]:
        """A whole stored array by its path (``key``, ``episodes/ends``, ``segments/bounds``)."""
        return self._read(name)

    # the source
    def source_path(self) -> Path | str:
        """The recorded source path (as given at annotation time, so relative to the cwd); a
        source given as an fsspec URL stays that URL, a string."""
        path = self.source.get("path")
        if not isinstance(path, str) or not path:
            raise SourceError(
                "the labels record no source path; pass --source PATH",
                file=str(self.path),
                key="source",
            )
        from skip_cli.sources import as_source

        return as_source(path)

    def check_source(
        self, path: str | os.PathLike[str] | None = None, *, strict: bool = False
    ) -> list[str]:
        """SPEC section 6 for the labels' source, or for ``path`` given in its place (a moved
        copy): it must exist (else :class:`SourceError`); a size other than the recorded one
        is returned as a warning; with ``strict`` the SHA-256 is recomputed and any mismatch
        with the recorded one is a :class:`SourceError`."""
        from skip_cli.sources import as_source, source_exists, source_sha256, source_size

        src = self.source
        where = self.source_path() if path is None else as_source(path)
        if not source_exists(where):
            recorded = self.source.get("path")
            relative = (
                isinstance(where, Path)
                and not where.is_absolute()
                and isinstance(recorded, str)
                and as_source(recorded) == where
            )
            hint = (
                " (the path recorded is relative to the folder skip-annotate ran in)"
                if relative
                else ""
            )
            raise SourceError(
                f"the source of the labels {self.path} is gone{hint}; pass --source PATH if "
                "it moved",
                file=str(where),
            )
        warnings = []
        size = source_size(where)
        if src.get("size") is None:
            warnings.append(
                f"{where}: the labels {self.path} record no size for their source, so it "
                "cannot be checked"
                + ("" if src.get("sha256") is None else "; pass --strict to check its SHA-256")
            )
        elif size != src.get("size"):
            warnings.append(
                f"{where}: the source has changed size since labeling "
                f"({src.get('size')} -> {size} bytes); pass --strict to check its SHA-256"
            )
        if strict:
            if src.get("sha256") is None:
                raise SourceError(
                    f"--strict: the labels {self.path} record no SHA-256 for their source",
                    file=str(where),
                )
            digest = source_sha256(where)
            if digest != src.get("sha256"):
                raise SourceError(
                    f"the source's SHA-256 differs from the one the labels {self.path} recorded "
                    f"({digest[:12]}... != {str(src.get('sha256'))[:12]}...)",
                    file=str(where),
                )
        return warnings

    def open_source(self) -> Any:
        """The recorded source, opened with its recorded format (a
        :class:`~skip_cli.sources.base.Source`)."""
        from skip_cli.sources import open_source

        return open_source(self.source_path(), format=self.source.get("format"))

    def close(self) -> None:
        """Nothing is held open between reads; kept for symmetry with sources."""

    def __enter__(self) -> Labels:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def open(path: str | os.PathLike[str]) -> Labels:
    """Open a labels store read-only: ``labels.open("labels.zarr").episode("demo_3")``."""
    return Labels(path)


__all__ = [
    "ATTR_KEYS",
    "KEYS_KEYS",
    "MANIFEST",
    "PARAM_KEYS",
    "SCHEMA",
    "SOURCE_KEYS",
    "STATS_KEYS",
    "EpisodeArrays",
    "LabeledEpisode",
    "Labels",
    "LabelsWriter",
    "OutputError",
    "check_output",
    "is_labels_store",
    "kept_episodes",
    "missing_chunk",
    "open",
    "partial_path",
    "read_manifest",
    "strict_json",
    "utc_now",
]
