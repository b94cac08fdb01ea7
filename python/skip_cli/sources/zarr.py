"""Diffusion Policy / UMI zarr: a ReplayBuffer (``data/*`` arrays, ``meta/episode_ends``).

Zarr v2 and v3 stores, as a folder or a ``.zarr.zip`` (SPEC section 7). Episode ``i`` spans
``[episode_ends[i-1], episode_ends[i])`` of every ``data/`` array and is named
``episode_{i}``; keys are paths from the store root (``data/action``, ``data/state[0:2]``).
Episodes are streamed: rows are read in chunk-aligned blocks, the last block of each array
is kept, so consecutive episodes decode each chunk once and memory stays bounded.
"""

from __future__ import annotations

import contextlib
import os
import sys
import warnings
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from skip_cli.exceptions import replay_warnings
from skip_cli.selectors import Selector
from skip_cli.sources.base import (
    FINGER_JOINT_KEYS,
    Array,
    EpisodeSignals,
    KeySelection,
    SignalsBlock,
    Source,
    SourceError,
    _last_column,
    binary_like_many,
    check_waits,
    sum_is_finite,
    unread,
)
from skip_cli.sources.remote import is_url, local_path

ENDS_KEY = "meta/episode_ends"
BLOCK_BYTES = 8 << 20
"""Rows are read in blocks of about this many bytes (whole chunks)."""
GROUP_ROWS = 1 << 16
"""Consecutive episodes are read and checked together up to this many rows."""
MAX_CACHED_CHUNK_BYTES = 256 << 20
"""Arrays whose chunks are larger than this are read episode by episode, uncached."""


def settle_zarr(timeout: float = 10.0) -> None:
    """Wait for the reads zarr still has in flight after one of them failed, and take their
    errors: left pending, zarr's exit hook destroyed them, and asyncio printed dozens of
    lines ("Task was destroyed but it is pending!", a traceback) after the one error line."""
    import asyncio

    try:
        from zarr.core import sync as zarr_sync
    except ImportError:  # pragma: no cover - zarr 3 has it
        return
    loop = zarr_sync.loop[0]
    if loop is None or loop.is_closed():
        return

    async def drain() -> None:
        me = asyncio.current_task()
        while others := [t for t in asyncio.all_tasks() if t is not me and not t.done()]:
            await asyncio.wait(others)
        for task in asyncio.all_tasks():
            if task is not me and task.done() and not task.cancelled():
                task.exception()  # taken: not "never retrieved"

    with contextlib.suppress(Exception):
        asyncio.run_coroutine_threadsafe(drain(), loop).result(timeout)


class _DirectRows:
    """Reads whole chunks of a local zarr array (a regular grid chunked along rows only,
    plain codecs) straight from their files and decodes them with numcodecs into the
    result: the bytes zarr itself would decode, without its asynchronous machinery per
    chunk or the copy out of each chunk. A missing chunk is the fill value. Anything else
    is read by zarr (:meth:`open` returns None), and so is any chunk this reader cannot
    decode (:meth:`read` returns None)."""

    def __init__(self, arr: Any, root: Path, codec: Any, dtype: np.dtype[Any]) -> None:
        self.metadata = arr.metadata
        self.root = root
        self.codec = codec
        self.dtype = dtype
        self.rows = int(arr.chunks[0])
        self.tail = tuple(int(n) for n in arr.shape[1:])
        self.fill = arr.metadata.fill_value

    @staticmethod
    def open(arr: Any) -> _DirectRows | None:
        try:
            import numcodecs
            from numcodecs.abc import Codec
            from zarr.codecs import BloscCodec, BytesCodec, ZstdCodec
            from zarr.storage import LocalStore

            md = arr.metadata
            store = arr.store_path.store
            dtype = np.dtype(arr.dtype)
            little = sys.byteorder == "little"
            if not (
                type(store) is LocalStore
                and arr.ndim in (1, 2)
                and tuple(arr.chunks[1:]) == tuple(arr.shape[1:])
                and int(arr.chunks[0]) > 0
                and dtype.kind in "biuf"
                and dtype.isnative
                and (dtype.itemsize == 1 or little)
                and arr.order == "C"
                and md.fill_value is not None  # zarr's own default fills the holes
            ):
                return None
            codec: Any
            if md.zarr_format == 3:
                codecs = tuple(md.codecs)
                if not codecs or type(codecs[0]) is not BytesCodec:
                    return None
                endian = codecs[0].endian
                if dtype.itemsize > 1 and endian is not None and endian.value != sys.byteorder:
                    return None
                if len(codecs) == 1:
                    codec = None
                elif len(codecs) == 2 and type(codecs[1]) is ZstdCodec:
                    codec = numcodecs.Zstd()
                elif len(codecs) == 2 and type(codecs[1]) is BloscCodec:
                    codec = numcodecs.Blosc()
                else:
                    return None
            elif md.zarr_format == 2:
                if md.filters or not (md.compressor is None or isinstance(md.compressor, Codec)):
                    return None
                endianness = getattr(md.dtype, "endianness", None)
                if dtype.itemsize > 1 and endianness != sys.byteorder:
                    return None
                codec = md.compressor
            else:
                return None
            return _DirectRows(arr, Path(store.root) / arr.store_path.path, codec, dtype)
        except Exception:  # any other zarr: its own read path
            return None

    def read(self, lo: int, hi: int) -> Array | None:
        """Rows ``[lo, hi)``; ``lo`` is a multiple of the chunk rows. Chunks are decoded on
        :data:`DECODE_THREADS` threads (numcodecs releases the GIL while it decodes)."""
        c = self.rows
        first, last = lo // c, -(-hi // c)
        out = np.empty(((last - first) * c, *self.tail), dtype=self.dtype)
        jobs = [(out[j * c : (j + 1) * c], i) for j, i in enumerate(range(first, last))]
        if len(jobs) > 1:
            done = list(_decode_pool().map(self._chunk, *zip(*jobs, strict=True)))
        else:
            done = [self._chunk(*job) for job in jobs]
        return out[: hi - lo] if all(done) else None

    def _chunk(self, part: Array, i: int) -> bool:
        """Decode chunk ``i`` into ``part``; False where zarr should read it instead."""
        index = (0,) * len(self.tail)
        try:
            data = (self.root / self.metadata.encode_chunk_key((i, *index))).read_bytes()
        except FileNotFoundError:
            part[...] = self.fill
            return True
        except OSError:
            return False
        try:
            # Decoded on its own (not into ``part``): a codec writing into a buffer accepts
            # a chunk that decodes short, and would leave rows unwritten.
            raw = data if self.codec is None else self.codec.decode(data)
            flat = np.frombuffer(raw, dtype=self.dtype)
            if flat.size != part.size:
                return False  # zarr reports the chunk
            part.reshape(-1)[...] = flat
        except Exception:  # a chunk zarr reads otherwise, or reports itself
            return False
        return True


DECODE_THREADS = 2
_pool: Any = None


def _decode_pool() -> Any:
    global _pool
    if _pool is None:
        from concurrent.futures import ThreadPoolExecutor

        _pool = ThreadPoolExecutor(max_workers=DECODE_THREADS, thread_name_prefix="zarr-decode")
    return _pool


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

    def _v2_agrees(self, ends_v3: Any) -> bool:
        """Whether the v2 metadata beside the v3 give the same episode ends (v2 metadata that
        cannot be read are no rival reading: the v3 ones are read, as zarr does)."""
        import zarr

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                store = self._store if self._store is not None else self.path
                v2: Any = zarr.open_group(store, mode="r", zarr_format=2)[ENDS_KEY]
                return bool(np.array_equal(np.asarray(v2[...]), np.asarray(ends_v3[...])))
        except Exception:  # no readable v2 metadata, or no episode ends in them
            return True

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(path)
        import zarr

        self._store: Any = None
        self._checked: set[str] = set()
        try:
            with warnings.catch_warnings(record=True) as said:
                warnings.simplefilter("always")
                if is_url(self.path):
                    # zarr opens fsspec URLs itself (an FsspecStore), on every worker too.
                    self._root = zarr.open_group(self.path, mode="r")
                elif Path(self.path).is_file():
                    self._store = zarr.storage.ZipStore(self.path, mode="r")
                    self._root = zarr.open_group(self._store, mode="r")
                else:
                    self._root = zarr.open_group(self.path, mode="r")
            both = any("Both zarr.json" in str(w.message) for w in said)
            # zarr reads v3 there and warns in two lines of its own: checked below instead.
            replay_warnings([w for w in said if "Both zarr.json" not in str(w.message)])
            ends_node = self._root[ENDS_KEY]
            if both and not self._v2_agrees(ends_node):
                # `zarr migrate v3` keeps the v2 metadata beside the v3 by default, and the
                # two then agree; a stale one that places other episodes is refused.
                self.close()
                raise SourceError(
                    "holds both zarr v3 (zarr.json) and v2 (.zgroup) metadata, and their "
                    "episode ends disagree: remove the stale one (zarr remove-metadata)",
                    file=self.path,
                    key=ENDS_KEY,
                )
        except SourceError:
            raise
        except (KeyError, FileNotFoundError):
            self.close()
            raise SourceError("no meta/episode_ends array", file=self.path, key=ENDS_KEY) from None
        except (OSError, ValueError, zipfile.BadZipFile) as e:
            self.close()
            raise SourceError(f"cannot read as a zarr store: {e}", file=self.path) from None
        if not isinstance(ends_node, zarr.Array):
            self.close()
            raise SourceError("is a group, not an array", file=self.path, key=ENDS_KEY)
        try:
            self._check_chunks(ENDS_KEY)
        except SourceError:
            self.close()
            raise
        try:
            ends = np.asarray(ends_node[...])
        except Exception as e:  # a chunk that does not decode: zarr's and numcodecs' errors
            self.close()
            raise SourceError(
                f"cannot read: {type(e).__name__}: {e}", file=self.path, key=ENDS_KEY
            ) from None
        if ends.ndim != 1 or ends.dtype.kind not in "iu":
            self.close()
            raise SourceError(
                f"must be a 1-D integer array, got {ends.dtype} {ends.shape}",
                file=self.path,
                key=ENDS_KEY,
            )
        if ends.dtype.kind == "u" and ends.size and int(ends.max()) >= 2**63:
            # Past any frame count (as int64 it would wrap to a negative end).
            self.close()
            raise SourceError(
                f"holds {int(ends.max())}, past any frame count", file=self.path, key=ENDS_KEY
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
        self._groups: set[str] = set()
        """Keys found to be groups, which :meth:`has` does not count as arrays."""
        self._blocks: dict[str, tuple[int, int, Array]] = {}
        self._direct: dict[str, _DirectRows | None] = {}

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return _is_zarr_dir(path) if path.is_dir() else _is_zarr_zip(path)

    @classmethod
    def sniff_url(cls, fs: Any, root: str) -> bool:
        ends = f"{root}/{ENDS_KEY}"
        return bool(fs.isfile(f"{ends}/.zarray") or fs.isfile(f"{ends}/zarr.json"))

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
            except Exception as e:  # metadata that does not parse (zarr's own errors)
                raise self._unreadable(e, episode, key) from None
            if node is not None and not isinstance(node, zarr.Array):
                self._groups.add(key)
                raise self.error("is a group, not an array", episode=episode, key=key)
            self._arrays[key] = node
        return self._arrays[key]

    def has(self, episode: int, key: str) -> bool:
        """True where ``key`` is an array; a group is none, metadata that does not parse is
        an error."""
        try:
            return self._array(key, episode) is not None
        except SourceError:
            if key in self._groups:
                return False
            raise

    def _unreadable(self, e: Exception, episode: int | None, key: str | None) -> SourceError:
        detail = str(e).strip().splitlines()[0] if str(e).strip() else ""
        return self.error(
            f"cannot read its metadata: {type(e).__name__}: {detail}".rstrip(": "),
            episode=episode,
            key=key,
        )

    def read_array(self, episode: int, key: str) -> Array | None:
        arr = self._array(key, episode)
        if arr is None:
            return None
        start, stop = self.span(episode)
        numpy_dtype = isinstance(arr.dtype, np.dtype)
        kind = arr.dtype.kind if numpy_dtype else "O"
        sub = numpy_dtype and arr.dtype.subdtype is not None
        if kind not in "fiub" or sub or arr.ndim not in (1, 2):
            # Report dtype and rank without reading (strings, images, rank 0).
            shape = (stop - start, *arr.shape[1:]) if arr.ndim else ()
            return unread(arr.dtype if kind != "O" else object, shape)
        if arr.shape[0] < stop:
            raise self.error(
                f"holds {arr.shape[0]} rows but meta/episode_ends reaches {stop}",
                episode=episode,
                key=key,
            )
        return self._rows(key, arr, start, stop, episode)

    def read_many(
        self, episodes: Sequence[int], selection: KeySelection | None = None
    ) -> list[EpisodeSignals]:
        """Consecutive episodes are read as one block of rows per array, checked at once
        (dtype, shape, columns, NaN / Inf, the binary-like gripper column) and cut into
        per-episode views; anything unusual is read episode by episode, which gives the
        same signals and the exact error."""
        sel = selection or KeySelection()
        out: list[EpisodeSignals] = []
        i = 0
        while i < len(episodes):
            # A run of consecutive episodes of at most GROUP_ROWS rows (one episode at least).
            j = i + 1
            first = int(episodes[i])
            while (
                j < len(episodes)
                and int(episodes[j]) == first + (j - i)
                and first >= 0
                and first + (j - i) < len(self._ends)
                and self._ends[first + (j - i)] - self._starts[first] <= GROUP_ROWS
            ):
                j += 1
            group = episodes[i:j]
            fast = self._read_consecutive(group, sel) if len(group) > 1 else None
            out.extend(fast if fast is not None else super().read_many(group, sel))
            i = j
        return out

    def read_block(
        self, episodes: Sequence[int], selection: KeySelection | None = None
    ) -> SignalsBlock | None:
        """Consecutive episodes read as one block of rows per array, without a copy or a
        Python object per episode; anything unusual goes through :meth:`read_many`."""
        sel = selection or KeySelection()
        block = self._read_block(episodes, sel) if len(episodes) > 0 else None
        return block if block is not None else super().read_block(episodes, sel)

    def _read_consecutive(
        self, episodes: Sequence[int], sel: KeySelection
    ) -> list[EpisodeSignals] | None:
        block = self._read_block(episodes, sel)
        if block is None:
            return None
        return [block.episode(i) for i in range(len(block.names))]

    def _read_block(self, episodes: Sequence[int], sel: KeySelection) -> SignalsBlock | None:
        """The block of consecutive ``episodes``, checked at once (dtype, shape, columns,
        NaN / Inf, the binary-like gripper column), or None where :meth:`Source.read` would
        raise or needs its exact check."""
        first = int(episodes[0])
        n = len(episodes)
        if (
            first < 0
            or first + n > len(self._ends)
            or list(episodes) != list(range(first, first + n))
        ):
            return None
        starts = self._starts[first : first + n]
        ends = self._ends[first : first + n]
        if not (ends > starts).all():
            return None  # an empty episode: the exact error comes from read()
        lo, hi = int(starts[0]), int(ends[-1])
        if not (starts[1:] == ends[:-1]).all():
            return None
        actions_sel = sel.actions or self._first_present(first, self.default_keys(first, "actions"))
        if actions_sel is None:
            return None
        taken = self._block(actions_sel, lo, hi)
        if taken is None:
            return None
        actions, raw_width = taken
        if sel.dims is not None:
            try:
                sel.dims.resolve(actions.shape[1])
            except ValueError:
                return None
        eef_sel = None
        if sel.read_eef:
            eef_sel = sel.eef or self._first_present(first, self.default_keys(first, "eef"))
        positions = None
        if eef_sel is not None:
            taken = self._block(eef_sel, lo, hi)
            if taken is None:
                return None
            positions = taken[0]
        gripper_sel = None
        if sel.read_gripper:
            gripper_sel = sel.gripper or self._first_present(
                first, self.default_keys(first, "gripper")
            )
        keys = {
            "actions": str(actions_sel),
            "eef": None if eef_sel is None else str(eef_sel),
            "gripper": None if gripper_sel is None else str(gripper_sel),
        }
        gripper = None
        mask = None
        per_episode = [keys] * n
        if gripper_sel is not None:
            taken = self._block(gripper_sel, lo, hi)
            if taken is None:
                return None
            gripper = taken[0]
            if gripper.shape[1] == 2 and FINGER_JOINT_KEYS.match(
                gripper_sel.path.rsplit("/", 1)[-1]
            ):
                gripper = np.abs(gripper.astype(np.float64)).mean(axis=1, keepdims=True)
        elif sel.read_gripper:
            binary = binary_like_many(actions[:, -1], starts - lo)
            if binary.any():
                last_keys = dict(keys)
                last_keys["gripper"] = str(_last_column(actions_sel, raw_width))
                gripper = actions[:, -1:]
                mask = None if binary.all() else binary
                per_episode = [last_keys if b else keys for b in binary.tolist()]
        return SignalsBlock(
            names=self._names[first : first + n],
            actions=actions,
            positions=positions,
            gripper=gripper,
            gripper_episodes=mask,
            ends=ends - lo,
            keys=per_episode,
        )

    def _block(self, sel: Selector, lo: int, hi: int) -> tuple[Array, int] | None:
        """Rows ``[lo, hi)`` of the selected columns as (rows, k) and the stored column
        count, or None where :meth:`Source.read` would raise (or needs its exact check)."""
        try:
            arr = self._array(sel.path)
        except SourceError:
            return None
        if arr is None or not isinstance(arr.dtype, np.dtype):
            return None
        kind = arr.dtype.kind
        if kind not in "fiub" or arr.ndim not in (1, 2) or arr.shape[0] < hi:
            return None
        block = self._rows(sel.path, arr, lo, hi)
        if block.ndim == 1:
            block = block.reshape(-1, 1)
        width = int(block.shape[1])
        if sel.columns is not None:
            try:
                block = sel.take(block)
            except ValueError:
                return None
        if block.shape[1] == 0:
            return None
        if kind == "f" and not sum_is_finite(block):
            return None
        return block, width

    def _rows(self, key: str, arr: Any, start: int, stop: int, episode: int | None = None) -> Array:
        """Rows ``[start, stop)`` of ``arr``, through the cached block of whole chunks. Where
        the block cannot be read, the rows alone are read again, so that a bad chunk is
        reported by the episode that holds it."""
        try:
            return self._cached_rows(key, arr, start, stop)
        except SourceError:
            self._blocks.pop(key, None)
            return self._zarr_rows(key, arr, start, stop, episode)

    def _cached_rows(self, key: str, arr: Any, start: int, stop: int) -> Array:
        block = self._blocks.get(key)
        if block is not None and block[0] <= start and stop <= block[1]:
            return block[2][start - block[0] : stop - block[0]]
        chunk = int(arr.chunks[0]) or 1
        row_bytes = int(np.prod(arr.shape[1:], dtype=np.int64)) * np.dtype(arr.dtype).itemsize
        if chunk * row_bytes > MAX_CACHED_CHUNK_BYTES:
            return self._zarr_rows(key, arr, start, stop, None)
        per_block = max(chunk, (BLOCK_BYTES // max(row_bytes, 1)) // chunk * chunk)
        if block is not None and block[0] <= start < block[1] < stop:
            # Reading on past the block's end (which is chunk-aligned): the next block
            # starts there, and only the rows spanning the two blocks are copied.
            lo = block[1]
            hi = min(int(arr.shape[0]), max(-(-stop // chunk) * chunk, lo + per_block))
            data = self._read_rows(key, arr, lo, hi)
            self._blocks[key] = (lo, hi, data)
            return np.concatenate([block[2][start - block[0] :], data[: stop - lo]])
        lo = start // chunk * chunk
        hi = min(int(arr.shape[0]), max(-(-stop // chunk) * chunk, lo + per_block))
        data = self._read_rows(key, arr, lo, hi)
        self._blocks[key] = (lo, hi, data)
        return data[start - lo : stop - lo]

    def _check_chunks(self, key: str) -> None:
        """Refuse a FIFO (or device) among the files of the array ``key`` of a local store,
        before anything reads them: zarr would wait on one forever. Only the arrays read
        are looked at (not, say, a million image chunks beside them)."""
        if key in self._checked or self._store is not None:
            return
        # A file:// URL is a local folder too (fsspec would wait on a FIFO as zarr does).
        root = local_path(self.path) if is_url(self.path) else self.path
        if root is None:
            return
        for folder, _, files in os.walk(Path(root) / key.strip("/")):
            for name in files:
                check_waits(Path(folder) / name, source=str(self.path))
        self._checked.add(key)  # refused again on every read, until it is gone

    def _check_length(self, key: str, arr: Any, episode: int | None) -> None:
        """Refuse a ``data/`` array longer than the episodes: its rows past the last end
        were left out without a word (a ReplayBuffer's arrays end where its episodes do,
        so a store written part-way, or ends of another store)."""
        total = int(self._ends[-1]) if len(self._ends) else 0
        if arr.ndim and arr.shape[0] > total:
            raise self.error(
                f"holds {arr.shape[0]} rows but meta/episode_ends ends at {total}: rows past "
                "the last episode (a store written part-way?)",
                episode=episode,
                key=key,
            )

    def _read_rows(self, key: str, arr: Any, lo: int, hi: int) -> Array:
        """Rows ``[lo, hi)`` (``lo`` chunk-aligned) of ``arr``: straight from the chunk files
        where :class:`_DirectRows` can, else through zarr."""
        self._check_chunks(key)
        self._check_length(key, arr, None)
        if key not in self._direct:
            self._direct[key] = _DirectRows.open(arr)
        direct = self._direct[key]
        try:
            data = None if direct is None else direct.read(lo, hi)
        except MemoryError as e:  # the rows' block itself (a huge declared array)
            raise self.error(f"cannot read rows {lo}:{hi} (MemoryError: {e})", key=key) from None
        return self._zarr_rows(key, arr, lo, hi, None) if data is None else data

    def _zarr_rows(self, key: str, arr: Any, lo: int, hi: int, episode: int | None) -> Array:
        """Rows ``[lo, hi)`` read by zarr; a chunk it cannot read or decode (a truncated or
        corrupt file) is one :class:`SourceError` naming the key and the rows."""
        self._check_chunks(key)
        self._check_length(key, arr, episode)
        try:
            return np.asarray(arr[lo:hi])
        except Exception as e:
            settle_zarr()
            raise self.error(
                f"cannot read rows {lo}:{hi} ({type(e).__name__}: {e})", episode=episode, key=key
            ) from None

    def keys(self, episode: int) -> list[str]:
        import zarr

        try:
            members = self._root.members(max_depth=None)
        except Exception as e:  # some array's metadata does not parse
            raise self._unreadable(e, episode, None) from None
        return sorted(name for name, node in members if isinstance(node, zarr.Array))

    def close(self) -> None:
        self._blocks = {}
        self._arrays = {}
        store, self._store = self._store, None
        if store is not None:
            # AttributeError: zarr's ZipStore of a file that never opened as a zip.
            with contextlib.suppress(AttributeError):
                store.close()
