"""LeRobot datasets, v2.1 and v3.0, read with pyarrow only (SPEC section 7).

A dataset is a folder with ``meta/info.json``. Episodes are listed by the metadata in
``episode_index`` order and named ``episode_{episode_index}``:

- v2.x: ``meta/episodes.jsonl`` (one JSON object per episode, with ``episode_index`` and
  ``length``); each episode is one parquet file at ``info.json``'s ``data_path``
  (``data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet``);
- v3.0: ``meta/episodes/chunk-*/file-*.parquet`` (``episode_index``, ``length``,
  ``data/chunk_index``, ``data/file_index``, ``dataset_from_index``, ``dataset_to_index``);
  many episodes share one data file and are its rows whose global ``index`` lies in
  ``[dataset_from_index, dataset_to_index)``.

Keys are column names (``action``, ``observation.state``); vector features are fixed-size
lists, flattened to (T, d). Actions default to ``action``; LeRobot robots are joint-space, so
there is no default end effector, and the gripper falls back to the last action column where
it is binary-like. Metadata that lists episodes whose files are missing is an input error.
"""

from __future__ import annotations

import itertools
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from skip_cli.exceptions import first_line, install_hint
from skip_cli.sources.base import Array, KeySelection, Source, SourceError, check_waits
from skip_cli.sources.remote import filesystem, is_url

INFO = Path("meta") / "info.json"
V2_EPISODES = Path("meta") / "episodes.jsonl"
V3_EPISODES = Path("meta") / "episodes"
V2_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V3_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
NOT_SIGNALS = frozenset({"video", "image", "string"})
"""Feature dtypes that are never per-frame numeric arrays."""


@dataclass(frozen=True)
class Episode:
    """Where one episode's rows are: a data file and, for v3.0, the global index range."""

    index: int
    length: int
    file: Path
    start: int | None = None
    """v3.0: the episode's first global ``index`` (rows are found by it); v2.x: None."""


def _unreadable(path: Path, e: Exception) -> SourceError:
    return SourceError(f"cannot read as parquet (truncated or damaged?): {e}", file=str(path))


def _is_index(value: object) -> bool:
    """An episode table's entry that can be a count or a position: a non-negative integer
    (a float column holding integers too)."""
    if isinstance(value, bool):
        return False
    if isinstance(value, int):
        return value >= 0
    return isinstance(value, float) and value.is_integer() and value >= 0


class LeRobotSource(Source):
    """A LeRobot v2.1 or v3.0 dataset folder."""

    format = "lerobot"
    default_actions = ("action",)
    default_eef = ()
    default_gripper = ()

    def __init__(self, path: str | os.PathLike[str]) -> None:
        super().__init__(path)
        try:
            import pyarrow.parquet  # noqa: F401
        except ImportError:
            raise SourceError(
                f"reading LeRobot needs pyarrow: {install_hint('lerobot')}", file=self.path
            ) from None
        self._fs: Any = None
        """The fsspec filesystem of a SOURCE given as a URL; None for a local folder."""
        if is_url(self.path):
            self._fs, root = filesystem(self.path)
            self._root = Path(root)
        else:
            self._root = Path(self.path)
        info_path = self._root / INFO
        try:
            self._info: dict[str, Any] = json.loads(self._read_text(info_path))
        except FileNotFoundError:
            raise SourceError("no meta/info.json: not a LeRobot dataset", file=self.path) from None
        except (OSError, ValueError, RecursionError) as e:  # UnicodeDecodeError is a ValueError
            raise SourceError(
                f"cannot read as JSON: {first_line(e)}", file=str(info_path)
            ) from None
        if not isinstance(self._info, dict):
            raise SourceError("must hold a JSON object", file=str(info_path))
        features = self._info.get("features")
        if features is not None and not isinstance(features, dict):
            raise SourceError(
                f"features is a {type(features).__name__}, not an object of feature names",
                file=str(info_path),
                key="features",
            )
        self.version = str(self._info.get("codebase_version", ""))
        if self.version.startswith("v3"):
            episodes = self._v3_episodes()
        elif self.version.startswith("v2"):
            episodes = self._v2_episodes()
        else:
            raise SourceError(
                f"codebase_version {self.version or 'missing'!r}: this version reads LeRobot "
                "v2.x and v3.0 datasets",
                file=str(info_path),
                key="codebase_version",
            )
        if not episodes:
            raise SourceError("the metadata lists no episodes", file=self.path)
        self._check_complete(episodes)
        self._episodes = episodes
        self._names = [f"episode_{e.index}" for e in episodes]
        self._features: dict[str, Any] = dict(self._info.get("features") or {})
        self._tables: dict[Path, tuple[set[str], Any]] = {}
        self._whole: dict[tuple[Path, str], Array | None] = {}
        """Whole columns of the current data file as arrays (None: converted per episode)."""
        self._offsets: dict[Path, int] = {}
        self._rows_checked: set[int] = set()
        """Episodes whose rows' episode_index has been checked against the metadata."""

    # -- metadata ----------------------------------------------------------------------

    def _data_path(self, default: str, fields: tuple[str, ...]) -> str:
        """info.json's ``data_path``: a template of ``fields``, each with at most a width
        (``{episode_index:06d}``); any other format spec is refused before it is filled in
        (``{episode_index:999999999}`` made a line of a gigabyte, a larger one a
        MemoryError)."""
        import string

        template = self._info.get("data_path") or default
        if not isinstance(template, str):
            raise SourceError(
                f"data_path is {template!r}, not a path template",
                file=str(self._root / INFO),
                key="data_path",
            )
        try:
            parts = list(string.Formatter().parse(template))
        except ValueError as e:
            parts, problem = [], str(e)
        else:
            problem = ""
        for _, name, spec, conversion in parts:
            if name is None or problem:
                continue
            if name not in fields:
                problem = f"{{{name}}} is none of {', '.join('{' + f + '}' for f in fields)}"
            elif conversion is not None or not re.fullmatch(r"0?[0-9]{0,2}d?", spec or ""):
                problem = f"{{{name}}} takes at most a width of two digits (as in :06d)"
        if problem:
            raise SourceError(
                f"data_path {template!r} cannot be filled in: {problem}",
                file=str(self._root / INFO),
                key="data_path",
            )
        return template

    def _inside(self, rel: str) -> Path:
        """The data file ``rel`` (a filled-in ``data_path``) below the dataset folder; one
        that leads out of it (absolute, or through ``..``) is an input error."""
        path = Path(rel)
        if path.is_absolute() or ".." in path.parts:
            raise SourceError(
                f"data_path gives {rel!r}, outside the dataset folder",
                file=str(self._root / INFO),
                key="data_path",
            )
        return self._root / path

    def _v2_episodes(self) -> list[Episode]:
        listing = self._root / V2_EPISODES
        try:
            lines = self._read_text(listing).splitlines()
        except FileNotFoundError:
            raise SourceError("no meta/episodes.jsonl (LeRobot v2.x)", file=self.path) from None
        except (OSError, UnicodeDecodeError) as e:
            raise SourceError(f"cannot read: {first_line(e)}", file=str(listing)) from None
        chunks = self._info.get("chunks_size")
        chunks = 1000 if chunks is None else chunks  # LeRobot's default; 0 is no size
        if not _is_index(chunks) or chunks == 0:
            raise SourceError(
                f"chunks_size is {chunks!r}, not a positive integer",
                file=str(self._root / INFO),
                key="chunks_size",
            )
        chunks = int(chunks)
        template = self._data_path(V2_DATA_PATH, ("episode_chunk", "episode_index"))
        out = []
        for number, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
                index, length = row["episode_index"], row["length"]
            except (ValueError, KeyError, TypeError, RecursionError) as e:
                raise SourceError(
                    f"line {number} is not an episode record with episode_index and length "
                    f"({first_line(e)})",
                    file=str(listing),
                ) from None
            for name, value in (("episode_index", index), ("length", length)):
                if not _is_index(value):
                    raise SourceError(
                        f"line {number}: {name} is {value!r}, not a non-negative integer",
                        file=str(listing),
                        key=name,
                    )
            index, length = int(index), int(length)
            try:
                rel = template.format(episode_chunk=index // chunks, episode_index=index)
            except (KeyError, IndexError, ValueError, AttributeError) as e:
                raise SourceError(
                    f"data_path {template!r} cannot be filled in: {e}",
                    file=str(self._root / INFO),
                    key="data_path",
                ) from None
            out.append(Episode(index=index, length=length, file=self._inside(rel)))
        return sorted(out, key=lambda e: e.index)

    def _v3_episodes(self) -> list[Episode]:
        import pyarrow.parquet as pq

        folder = self._root / V3_EPISODES
        files = self._glob(folder, "chunk-*/file-*.parquet")
        if not files:
            raise SourceError(
                "no meta/episodes/chunk-*/file-*.parquet (LeRobot v3.0)", file=self.path
            )
        template = self._data_path(V3_DATA_PATH, ("chunk_index", "file_index"))
        columns = [
            "episode_index",
            "length",
            "data/chunk_index",
            "data/file_index",
            "dataset_from_index",
        ]
        out = []
        for meta in files:
            try:
                if self._fs is None:
                    check_waits(meta, source=str(self.path))
                names = set(pq.read_schema(meta, **self._parquet()).names)
                wanted = [*columns, "dataset_to_index"] if "dataset_to_index" in names else columns
                table = self._read_parquet(meta, wanted)
            except (OSError, ValueError) as e:
                if "No match for" in str(e) or "not in schema" in str(e).lower():
                    raise SourceError(
                        f"lacks the episode columns ({', '.join(columns)})", file=str(meta)
                    ) from None
                raise _unreadable(meta, e) from None
            cols = {c: table.column(c).to_pylist() for c in columns}
            ends = (
                table.column("dataset_to_index").to_pylist()
                if "dataset_to_index" in table.column_names
                else [None] * table.num_rows
            )
            for row, values in enumerate(zip(*cols.values(), strict=True)):
                for column, value in zip(columns, values, strict=True):
                    if not _is_index(value):
                        raise SourceError(
                            f"row {row}: {column} is {value!r}, not a non-negative integer",
                            file=str(meta),
                            key=column,
                        )
            for index, length, chunk, file, start, end in zip(*cols.values(), ends, strict=True):
                if end is not None and not _is_index(end):
                    raise SourceError(
                        f"episode {index}: dataset_to_index is {end!r}, not a non-negative integer",
                        file=str(meta),
                        key="dataset_to_index",
                    )
                if end is not None and int(end) - int(start) != int(length):
                    raise SourceError(
                        f"episode {index}: length {length} but dataset_from_index {start} and "
                        f"dataset_to_index {end} span {int(end) - int(start)} rows",
                        file=str(meta),
                        key="length",
                    )
                try:
                    rel = template.format(chunk_index=int(chunk), file_index=int(file))
                except (KeyError, IndexError, ValueError, AttributeError) as e:
                    raise SourceError(
                        f"data_path {template!r} cannot be filled in: {e}",
                        file=str(self._root / INFO),
                        key="data_path",
                    ) from None
                out.append(
                    Episode(
                        index=int(index),
                        length=int(length),
                        file=self._inside(rel),
                        start=int(start),
                    )
                )
        return sorted(out, key=lambda e: e.index)

    def _check_complete(self, episodes: list[Episode]) -> None:
        """Every episode is listed once, its data file exists, and info.json agrees on the
        count."""
        for before, after in itertools.pairwise(episodes):
            if before.index == after.index:
                listing = V3_EPISODES if self.version.startswith("v3") else V2_EPISODES
                raise SourceError(
                    f"episode_index {after.index} is listed twice",
                    file=str(self._root / listing),
                    key="episode_index",
                )
        missing = sorted({e.file for e in episodes if not self._is_file(e.file)})
        if missing:
            have = len({e.file for e in episodes}) - len(missing)
            first = missing[0].relative_to(self._root).as_posix()
            raise SourceError(
                f"the metadata lists {len(episodes)} episodes but {len(missing)} of their data "
                f"files are missing ({have} present; first missing: {first}): a partial download?",
                file=self.path,
            )
        # Within a data file, the episodes' rows (v3.0) must not overlap: with the file's
        # row count equal to their lengths' sum, they then tile it.
        placed: dict[Path, list[Episode]] = {}
        for e in episodes:
            if e.start is not None:
                placed.setdefault(e.file, []).append(e)
        for file, in_file in placed.items():
            in_file.sort(key=lambda e: e.start or 0)
            for before, after in itertools.pairwise(in_file):
                assert before.start is not None and after.start is not None
                if after.start < before.start + before.length:
                    raise SourceError(
                        f"episodes {before.index} and {after.index} overlap in "
                        f"{file.relative_to(self._root).as_posix()}: rows "
                        f"{before.start}:{before.start + before.length} and "
                        f"{after.start}:{after.start + after.length}",
                        file=str(self._root / V3_EPISODES),
                        key="dataset_from_index",
                    )
        total = self._info.get("total_episodes")
        if total is not None and not _is_index(total):
            raise SourceError(
                f"total_episodes is {total!r}, not a non-negative integer",
                file=str(self._root / INFO),
                key="total_episodes",
            )
        if total is not None and int(total) != len(episodes):
            listing = V3_EPISODES if self.version.startswith("v3") else V2_EPISODES
            raise SourceError(
                f"info.json says {int(total)} episodes but {listing.as_posix()} lists "
                f"{len(episodes)}: a partial download?",
                file=self.path,
                key="total_episodes",
            )

    @classmethod
    def sniff(cls, path: Path) -> bool:
        return path.is_dir() and (path / INFO).is_file()

    @classmethod
    def sniff_url(cls, fs: Any, root: str) -> bool:
        return bool(fs.isfile(f"{root}/{INFO.as_posix()}"))

    # -- files, local or through fsspec ------------------------------------------------

    def _read_text(self, path: Path) -> str:
        if self._fs is None:
            check_waits(path, source=str(self.path))
            return path.read_text()
        data: bytes = self._fs.cat_file(path.as_posix())
        return data.decode()

    def _is_file(self, path: Path) -> bool:
        return path.is_file() if self._fs is None else bool(self._fs.isfile(path.as_posix()))

    def _glob(self, folder: Path, pattern: str) -> list[Path]:
        if self._fs is None:
            return sorted(folder.glob(pattern))
        return sorted(Path(p) for p in self._fs.glob(f"{folder.as_posix()}/{pattern}"))

    def _parquet(self) -> dict[str, Any]:
        """pyarrow's ``filesystem=`` for a URL (a local file needs none)."""
        return {} if self._fs is None else {"filesystem": self._fs}

    def _read_parquet(self, path: Any, columns: list[str]) -> Any:
        """The ``columns`` of a parquet file as a table; a column the file lacks raises
        ``ValueError`` ("not in schema"). A local file is read by ``ParquetFile``, which
        spares ``pyarrow.dataset`` (about 0.1 s of imports) that ``read_table`` needs."""
        import pyarrow.parquet as pq

        if self._fs is not None:
            return pq.read_table(path, columns=columns, filesystem=self._fs)
        check_waits(path, source=str(self.path))
        with pq.ParquetFile(path) as f:
            missing = sorted(set(columns) - set(f.schema_arrow.names))
            if missing:
                raise ValueError(f"columns {missing} not in schema")
            return f.read(columns=columns)

    # -- episodes ----------------------------------------------------------------------

    def episodes(self) -> list[str]:
        return list(self._names)

    def episode_name(self, episode: int) -> str:
        return self._names[episode]

    def episode_file(self, episode: int) -> str:
        """The parquet file that holds the episode's rows, as errors name it."""
        return str(self._episodes[episode].file)

    def frames(self, episode: int, selection: KeySelection | None = None) -> int:
        return self._episodes[episode].length

    def _columns(self, episode: int) -> set[str]:
        return self._table(episode, None)[0]

    def _table(self, episode: int, key: str | None) -> tuple[set[str], Any]:
        """The column names of the episode's file and, with ``key``, the file's table holding
        at least that column (one data file at a time is kept, its columns read on demand)."""
        import pyarrow.parquet as pq

        path = self._episodes[episode].file
        cached = self._tables.get(path)
        if cached is None:
            self._tables.clear()
            self._whole.clear()
            try:
                if self._fs is None:
                    check_waits(path, source=str(self.path))
                names = set(pq.read_schema(path, **self._parquet()).names)
            except (OSError, ValueError) as e:
                raise self.error(
                    f"cannot read as parquet (truncated or damaged?): {e}", episode=episode
                ) from None
            cached = (names, None)
            self._tables[path] = cached
        names, table = cached
        if key is None or key not in names or (table is not None and key in table.column_names):
            return names, table
        have = set() if table is None else set(table.column_names)
        wanted = {key} | ({"episode_index"} & names)
        if self._episodes[episode].start is not None:
            wanted.add("index")
        else:
            wanted |= {"frame_index"} & names  # v2.1: a file per episode, in frame order
        try:
            # Only the columns not read yet: a file's columns are each decoded once.
            more = self._read_parquet(path, sorted((wanted - have) & names))
        except (OSError, ValueError) as e:
            raise self.error(
                f"cannot read as parquet (truncated or damaged?): {e}", episode=episode
            ) from None
        if table is None:
            table = more
        else:
            for name in more.column_names:
                table = table.append_column(name, more.column(name))
        self._tables[path] = (names, table)
        return names, table

    def _rows(self, episode: int, table: Any) -> tuple[int, int]:
        """The episode's rows ``[start, stop)`` in its data file's table, checked against
        the rows' own ``episode_index`` where the file has that column."""
        start, stop = self._row_range(episode, table)
        if episode in self._rows_checked:
            return start, stop
        if self._episodes[episode].start is None and "frame_index" in table.column_names:
            # v2.1 places an episode by its file alone: rows out of order (a file written
            # unsorted) would be labeled out of time order, as v3.0's index check refuses.
            # LeRobot's writer numbers from 0; a trimmed copy may start later, so the
            # check is that the rows count up by one from the first.
            frames = table.column("frame_index")
            in_order = frames.null_count == 0  # a null (NaN as int64) is no frame number
            try:
                if in_order:
                    held = np.asarray(frames.to_numpy(), dtype=np.int64)
                    in_order = np.array_equal(
                        held, held[:1] + np.arange(stop - start, dtype=np.int64)
                    )
            except (TypeError, ValueError):
                in_order = False
            if not in_order:
                raise self.error(
                    "the rows' frame_index column does not count up by one (unsorted data file?)",
                    episode=episode,
                    key="frame_index",
                )
        if "episode_index" in table.column_names:
            index = self._episodes[episode].index
            column = table.column("episode_index").slice(start, stop - start)
            held = column.to_numpy()  # int64 (a null becomes a float NaN: never equal)
            wrong = np.flatnonzero(held != index)
            if wrong.size:
                t = int(wrong[0])
                raise self.error(
                    f"frame {t} is a row of episode_index {held[t]}, but the metadata places "
                    f"episode {index} at these rows",
                    episode=episode,
                    key="episode_index",
                )
        self._rows_checked.add(episode)
        return start, stop

    def _row_range(self, episode: int, table: Any) -> tuple[int, int]:
        """The episode's rows ``[start, stop)`` as the metadata places them."""
        ep = self._episodes[episode]
        if ep.start is None:
            if table.num_rows != ep.length:
                raise self.error(
                    f"holds {table.num_rows} rows but the metadata says {ep.length}",
                    episode=episode,
                )
            return 0, table.num_rows
        if "index" not in table.column_names:
            raise self.error(
                "no 'index' column to find the episode's rows", episode=episode, key="index"
            )
        first = self._offsets.get(ep.file)
        if first is None:
            listed = sum(e.length for e in self._episodes if e.file == ep.file)
            if table.num_rows != listed:
                raise self.error(
                    f"holds {table.num_rows} rows but the metadata's episodes in it have "
                    f"{listed} frames in all",
                    episode=episode,
                )
            column = table.column("index")
            value = column[0].as_py() if len(column) else 0
            if not _is_index(value):
                raise self.error(
                    f"the index column's first row is {value!r}, not a non-negative integer",
                    episode=episode,
                    key="index",
                )
            first = int(value)
            self._offsets[ep.file] = first
        start = ep.start - first
        stop = start + ep.length
        if start < 0 or stop > table.num_rows:
            raise self.error(
                f"dataset_from_index {ep.start} places the episode at rows {start}:{stop}, "
                f"but the file's rows start at index {first} and number {table.num_rows}",
                key="index",
                episode=episode,
            )
        # Every row, not only the ends: rows out of order inside the episode would be
        # labeled out of time order.
        rows = table.column("index").slice(start, ep.length)
        try:
            in_order = rows.null_count == 0 and np.array_equal(
                np.asarray(rows.to_numpy(), dtype=np.int64),
                np.arange(ep.start, ep.start + ep.length, dtype=np.int64),
            )
        except (TypeError, ValueError):
            in_order = False
        if not in_order:
            raise self.error(
                "the rows' index column does not match the metadata's dataset_from_index "
                "(unsorted data file?)",
                episode=episode,
                key="index",
            )
        return start, stop

    def has(self, episode: int, key: str) -> bool:
        return key.lstrip("/") in self._columns(episode)

    def keys(self, episode: int) -> list[str]:
        names = self._columns(episode)
        return sorted(
            name
            for name in names
            if str((self._features.get(name) or {}).get("dtype", "")) not in NOT_SIGNALS
        )

    def read_array(self, episode: int, key: str) -> Array | None:
        column_name = key.lstrip("/")
        names, table = self._table(episode, column_name)
        if column_name not in names:
            return None
        start, stop = self._rows(episode, table)
        whole = self._whole_column(episode, table, column_name)
        if whole is not None:
            return whole[start:stop]
        column = table.column(column_name).slice(start, stop - start)
        return self._to_numpy(column, episode, key)

    def _whole_column(self, episode: int, table: Any, column_name: str) -> Array | None:
        """The data file's whole column as one array, converted once for all the episodes it
        holds; None where it holds nulls, lists of different lengths or non-numbers (each
        episode is then converted, and checked, on its own)."""
        import pyarrow as pa
        import pyarrow.compute as pc

        cache = (self._episodes[episode].file, column_name)
        if cache in self._whole:
            return self._whole[cache]
        column = table.column(column_name)
        kind = column.type
        out: Array | None = None
        rows = len(column)
        is_list = pa.types.is_list(kind) or pa.types.is_large_list(kind)
        if column.null_count == 0 and (pa.types.is_fixed_size_list(kind) or is_list):
            if is_list:
                lengths = pc.list_value_length(column).to_numpy(zero_copy_only=False)
                width = int(lengths[0]) if rows else 0
                same = not rows or bool((lengths == width).all())
            else:
                width, same = int(kind.list_size), True
            values = pc.list_flatten(column)
            if same and _numeric(values.type) and values.null_count == 0:
                flat = values.to_numpy(zero_copy_only=False)
                out = np.ascontiguousarray(flat.reshape(rows, width))
        elif column.null_count == 0 and _numeric(kind):
            out = np.asarray(column.to_numpy(zero_copy_only=False))
        self._whole[cache] = out
        return out

    def _to_numpy(self, column: Any, episode: int, key: str) -> Array:
        """A (T,) or (T, d) array from a scalar or (fixed-size) list column."""
        import pyarrow as pa
        import pyarrow.compute as pc

        rows = len(column)
        kind = column.type
        if (
            pa.types.is_fixed_size_list(kind)
            or pa.types.is_list(kind)
            or pa.types.is_large_list(kind)
        ):
            if column.null_count:
                missing = pc.is_null(column).to_numpy(zero_copy_only=False)
                raise self.error(
                    f"has no value (null) at frame {int(np.argmax(missing))}",
                    episode=episode,
                    key=key,
                )
            if pa.types.is_fixed_size_list(kind):
                width = int(kind.list_size)
            else:
                lengths = pc.list_value_length(column).to_numpy(zero_copy_only=False)
                width = int(lengths[0]) if rows else 0
                if rows and (lengths != width).any():
                    t = int(np.argmax(lengths != width))
                    raise self.error(
                        f"rows hold lists of different lengths ({width} at frame 0, "
                        f"{int(lengths[t])} at frame {t})",
                        episode=episode,
                        key=key,
                    )
            values = pc.list_flatten(column)
            if not _numeric(values.type):
                return np.empty((rows, width), dtype=object)
            if values.null_count:
                values = values.cast(pa.float64()).fill_null(float("nan"))
            flat = values.to_numpy(zero_copy_only=False)
            return np.ascontiguousarray(flat.reshape(rows, width))
        if not _numeric(kind):
            return np.empty(rows, dtype=object)
        if column.null_count:
            column = column.cast(pa.float64()).fill_null(float("nan"))
        return np.asarray(column.to_numpy(zero_copy_only=False))

    def close(self) -> None:
        self._tables = {}
        self._whole = {}
        self._offsets = {}
        self._rows_checked = set()


def _numeric(kind: Any) -> bool:
    import pyarrow as pa

    return bool(
        pa.types.is_floating(kind) or pa.types.is_integer(kind) or pa.types.is_boolean(kind)
    )
