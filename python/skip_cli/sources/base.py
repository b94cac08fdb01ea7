"""The small interface every dataset reader implements, and the rules they share.

A :class:`Source` lists its episodes (names in source order) and reads one episode's arrays
by key. :meth:`Source.read` turns a :class:`KeySelection` (the ``--actions``, ``--eef``,
``--gripper`` selectors, or the format's defaults) into the :class:`EpisodeSignals` the
labeling functions take, applying the fallbacks of SPEC sections 1 and 7 (binary-like last
action column, finger-joint gripper keys reduced to one column) and the input checks of
SPEC section 6 (missing keys, wrong ranks, non-numbers, empty episodes, NaN or Inf), each
failing with a :class:`SourceError` that names the file, the episode and the key.

A new format subclasses :class:`Source`, implements :meth:`Source.sniff`,
:meth:`Source.episodes` and :meth:`Source.read_array` (and :meth:`Source.keys` for helpful
messages), and registers itself with :func:`skip_cli.sources.register`.
"""

from __future__ import annotations

import math
import os
import re
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, ClassVar

import numpy as np

from skip_cli.exceptions import DataError
from skip_cli.selectors import Columns, Selector

Array = np.ndarray[Any, Any]

FINGER_JOINT_KEYS = re.compile(r"^(robot\d+_)?gripper_(qpos|pos)$")
"""Gripper keys whose two columns are the finger joints of one gripper (robomimic
``robot0_gripper_qpos``, Isaac Lab ``gripper_pos``): reduced to their mean absolute value."""


def unread(dtype: Any, shape: tuple[int, ...]) -> Array:
    """A stand-in for an array that is not read because it cannot be a signal (strings,
    compounds, images, rank 0 or 3): its dtype and shape, for the caller's message, in no
    memory at all (one value broadcast), whatever the declared size. An array type (HDF5
    ``H5T_ARRAY``, a zarr v2 sub-array) stays one field: numpy would fold its element shape
    into the array's and give a numeric array of the wrong shape."""
    dtype = np.dtype(dtype)
    if dtype.subdtype is not None:
        dtype = np.dtype([("element", dtype)])
    return np.broadcast_to(np.zeros((), dtype=dtype), shape)


def too_large(shape: tuple[int, ...], dtype: Any) -> str:
    """The message for an array whose declared size does not fit in memory."""
    size = math.prod(shape) * np.dtype(dtype).itemsize
    return f"too large to read: shape {shape} of {np.dtype(dtype)} is {size / 2**30:,.1f} GiB"


def sum_is_finite(arr: Any) -> bool:
    """True when the float64 sum of ``arr`` is finite, so that it holds no NaN or Inf: one
    vectorised pass. False also where finite values overflow the sum, so a False calls for
    the exact check; numpy's overflow and invalid-value warnings are silenced."""
    with np.errstate(over="ignore", invalid="ignore"):
        return math.isfinite(arr.sum(dtype=np.float64))


class SourceError(DataError):
    """Bad input: one line that names the file, the episode and the key where they are known."""

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        episode: str | None = None,
        key: str | None = None,
    ) -> None:
        self.message = message
        self.file = file
        self.episode = episode
        self.key = key
        super().__init__(self._line())

    def _line(self) -> str:
        parts = []
        if self.file is not None:
            parts.append(self.file)
        if self.episode is not None:
            parts.append(f"episode {self.episode}")
        if self.key is not None:
            parts.append(f"key {self.key}")
        parts.append(self.message)
        return ": ".join(parts)

    def __str__(self) -> str:
        return self._line()

    def __reduce__(self) -> tuple[Any, ...]:
        # Pickled across worker processes: keep every field, not only the message.
        return (
            _rebuild_source_error,
            (self.message, self.file, self.episode, self.key),
        )


def check_waits(path: str | os.PathLike[str], *, source: str | None = None) -> None:
    """Refuse a local ``path`` that is a FIFO or a device: reading one waits, perhaps forever
    (a FIFO in place of a zarr chunk, of LeRobot's metadata or of the source file hung the
    command). Sockets, which refuse to open at once, and whatever the readers never open
    (anything not checked here) are no concern; each reader checks the files it reads."""
    import stat

    from skip_cli.sources.remote import is_url

    if is_url(path):
        return  # its filesystem has no FIFOs of this machine
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):
        return  # not there: the reader that needs it says so
    if stat.S_ISFIFO(mode) or stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        # Named where it lies inside the source (the source itself: named once).
        inside = "" if source is None else f"{os.fspath(path)} "
        raise SourceError(
            f"{inside}is a FIFO or a device, not a file (reading it could wait forever)",
            file=os.fspath(path) if source is None else source,
        )


def _rebuild_source_error(
    message: str, file: str | None, episode: str | None, key: str | None
) -> SourceError:
    return SourceError(message, file=file, episode=episode, key=key)


@dataclass(frozen=True)
class KeySelection:
    """Which arrays give a, p and g: a selector each, or None for the format's default."""

    actions: Selector | None = None
    eef: Selector | None = None
    gripper: Selector | None = None
    dims: Columns | None = None
    """Action columns used for the spectrum only (``--dims``); all when None."""
    read_eef: bool = True
    """Read the end-effector positions (``eef``, else the format's default). False where
    nothing uses them (SPEC section 6 refuses NaN or Inf in used signals only): no array
    is read or checked, and the keys record none."""
    read_gripper: bool = True
    """The same for the gripper signal, the binary-like last action column included."""

    @staticmethod
    def parse(
        actions: str | None = None,
        eef: str | None = None,
        gripper: str | None = None,
        dims: str | None = None,
    ) -> KeySelection:
        """Parse the command-line strings; raises :class:`~skip_cli.ParameterError`."""
        from skip_cli.exceptions import ParameterError
        from skip_cli.selectors import parse_dims

        def parse(option: str, text: str | None) -> Selector | None:
            try:
                return None if text is None else Selector.parse(text)
            except ParameterError as e:
                raise ParameterError(f"--{option}: {e}") from None

        try:
            columns = parse_dims(dims)
        except ParameterError as e:
            raise ParameterError(f"--dims: {e}") from None
        return KeySelection(
            actions=parse("actions", actions),
            eef=parse("eef", eef),
            gripper=parse("gripper", gripper),
            dims=columns,
        )


@dataclass(frozen=True)
class EpisodeSignals:
    """One episode's signals as SPEC section 1 names them, and the selectors that gave them."""

    name: str
    actions: Array
    """The full actions (T, d): all columns the actions selector took."""
    positions: Array | None
    """End-effector positions (T, m), or None."""
    gripper: Array | None
    """Gripper signal (T, k), or None."""
    keys: dict[str, str | None] = field(default_factory=dict)
    """The selectors that gave ``actions``, ``eef`` and ``gripper`` (None where absent)."""

    @property
    def frames(self) -> int:
        return int(self.actions.shape[0])

    def spectrum_actions(self, dims: Columns | None) -> Array:
        """The action columns used for the spectrum (``--dims``), as (T, k)."""
        if dims is None:
            return self.actions
        cols = dims.resolve(self.actions.shape[1])
        return self.actions[:, cols]


@dataclass(frozen=True)
class SignalsBlock:
    """Consecutive episodes' signals end to end, as a ReplayBuffer stores them: episode
    ``e`` spans rows ``[ends[e-1], ends[e])`` of each array. The same signals as
    :class:`EpisodeSignals` episode by episode, without a Python object per episode."""

    names: list[str]
    actions: Array
    """(N, d): every column the actions selector took."""
    positions: Array | None
    gripper: Array | None
    """(N, k), or None where no episode has a gripper signal."""
    gripper_episodes: Array | None
    """Bool (E,): the episodes whose gripper signal is ``gripper`` (None: all of them)."""
    ends: Array
    """Int64 (E,): cumulative frame ends within the block."""
    keys: list[dict[str, str | None]]
    """Per episode, the selectors that gave its signals (shared dicts)."""

    def spectrum_actions(self, dims: Columns | None) -> Array:
        """The action columns used for the spectrum (``--dims``), as (N, k)."""
        if dims is None:
            return self.actions
        return self.actions[:, dims.resolve(self.actions.shape[1])]

    def episode(self, i: int) -> EpisodeSignals:
        """Episode ``i`` of the block (views of its rows), as :meth:`Source.read` gives it."""
        a = int(self.ends[i - 1]) if i > 0 else 0
        b = int(self.ends[i])
        mask = self.gripper_episodes
        uses = mask is None or bool(mask[i])
        return EpisodeSignals(
            name=self.names[i],
            actions=self.actions[a:b],
            positions=None if self.positions is None else self.positions[a:b],
            gripper=self.gripper[a:b] if uses and self.gripper is not None else None,
            keys=dict(self.keys[i]),
        )

    @staticmethod
    def of(signals: Sequence[EpisodeSignals]) -> SignalsBlock | None:
        """The block of ``signals`` (copied end to end), or None where the episodes do not
        share one layout (action or position widths, gripper widths) or there are none."""
        if not signals:
            return None
        first = signals[0]
        width = first.actions.shape[1]
        has_p = first.positions is not None
        p_width = None if first.positions is None else first.positions.shape[1]
        g_widths = {s.gripper.shape[1] for s in signals if s.gripper is not None}
        if len(g_widths) > 1:
            return None
        for s in signals:
            if s.actions.shape[1] != width or (s.positions is not None) != has_p:
                return None
            if s.positions is not None and s.positions.shape[1] != p_width:
                return None
        lengths = np.fromiter((s.frames for s in signals), dtype=np.int64, count=len(signals))
        gripper = None
        mask = None
        if g_widths:
            present = np.fromiter(
                (s.gripper is not None for s in signals), dtype=bool, count=len(signals)
            )
            (k,) = g_widths
            parts = [
                s.gripper if s.gripper is not None else np.zeros((s.frames, k)) for s in signals
            ]
            gripper = np.concatenate(parts)
            mask = None if present.all() else present

        def joined(parts: list[Array]) -> Array:
            return parts[0] if len(parts) == 1 else np.concatenate(parts)

        return SignalsBlock(
            names=[s.name for s in signals],
            actions=joined([s.actions for s in signals]),
            positions=None
            if not has_p
            else joined([s.positions for s in signals if s.positions is not None]),
            gripper=gripper,
            gripper_episodes=mask,
            ends=np.cumsum(lengths),
            keys=[s.keys for s in signals],
        )


def binary_like(column: Array) -> bool:
    """SPEC section 1: range above 1e-6 and >= 95% of values within 5% of it from an end (a
    column holding NaN or Inf is no gripper). The core's rule, as :func:`binary_like_many`."""
    return bool(binary_like_many(column, np.zeros(1, dtype=np.int64))[0])


def binary_like_many(column: Array, starts: Array) -> Array:
    """:func:`binary_like` of each part ``column[starts[i] : starts[i + 1]]`` (the last part
    runs to the end) of a 1-D column, as a boolean array, in the core
    (``msk_core::keyframes::binary_like``: no GIL, one pass per part)."""
    from skip_cli import _msk
    from skip_cli._core import c_aligned

    col = c_aligned(np.asarray(column).reshape(-1), np.float64)
    return _msk.binary_like_many(col, c_aligned(starts, np.int64))


def natural_key(name: str) -> tuple[Any, ...]:
    """Sort key that puts ``demo_2`` before ``demo_10``."""
    # isdecimal, not isdigit: "²" is a digit to isdigit but no number to int() (a
    # traceback), and \d leaves it as text.
    return tuple(
        (0, int(part), "") if part.isdecimal() else (1, 0, part)
        for part in re.split(r"(\d+)", name)
        if part
    )


def natural_sorted(names: Sequence[str]) -> list[str]:
    """``names`` in natural order (never by range: Isaac Lab names have gaps); names of one
    natural key (``episode_1``, ``episode_01``) by their text, not the listing's order."""
    return sorted(names, key=lambda name: (natural_key(name), name))


class Source(ABC):
    """A dataset of episodes, opened read-only.

    Subclasses set :attr:`format` and the default keys, and implement :meth:`sniff`,
    :meth:`episodes` and :meth:`read_array`. Sources are opened inside each worker process
    (never shared across ``fork``) and are context managers.
    """

    format: ClassVar[str] = ""
    """Short name written to the labels' ``source.format`` attribute."""
    default_actions: ClassVar[tuple[str, ...]] = ()
    """Keys tried in turn for the actions."""
    default_eef: ClassVar[tuple[str, ...]] = ()
    """Keys tried in turn for the end-effector positions (absent when none exists)."""
    default_gripper: ClassVar[tuple[str, ...]] = ()
    """Keys tried in turn for the gripper, before the binary-like last action column."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = str(path)
        """The path as the user gave it."""

    # -- what a format implements ------------------------------------------------------

    @classmethod
    @abstractmethod
    def sniff(cls, path: Path) -> bool:
        """True when ``path`` looks like this format (cheap: no full parse)."""

    @classmethod
    def sniff_url(cls, fs: Any, root: str) -> bool:
        """:meth:`sniff` for ``root`` in the fsspec filesystem ``fs`` (a SOURCE given as a
        URL); False unless the format reads through fsspec."""
        return False

    @abstractmethod
    def episodes(self) -> list[str]:
        """Episode names in source order (SPEC section 5)."""

    @abstractmethod
    def read_array(self, episode: int, key: str) -> Array | None:
        """The raw array stored under ``key`` for the episode at position ``episode``, or
        None when the episode has no such key. Raises :class:`SourceError` when the key
        exists but cannot be read as an array."""

    def keys(self, episode: int) -> list[str]:
        """The array keys this episode holds, for error messages (may be empty)."""
        return []

    def default_keys(self, episode: int, what: str) -> tuple[str, ...]:
        """The keys tried in turn for ``what`` (``actions``, ``eef`` or ``gripper``) when no
        selector is given: the class defaults; a format whose defaults depend on the
        episode's content (an MCAP topic ending in ``action``) overrides this."""
        return {
            "actions": self.default_actions,
            "eef": self.default_eef,
            "gripper": self.default_gripper,
        }[what]

    def filter(self, filter_key: str) -> list[int]:
        """Positions of the episodes a filter key lists (robomimic ``mask/K``)."""
        raise SourceError(
            f"--filter-key applies to robomimic HDF5 files (mask/K); this source is {self.format}",
            file=self.path,
        )

    def close(self) -> None:  # noqa: B027 - formats without handles need not override it
        """Release file handles; the source may be reopened by creating a new one."""

    def __enter__(self) -> Source:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- shared behaviour --------------------------------------------------------------

    def error(
        self, message: str, *, episode: int | None = None, key: str | None = None
    ) -> SourceError:
        """A :class:`SourceError` naming the file (the episode's own, where given: see
        :meth:`episode_file`) and, where given, the episode and key."""
        if episode is None:
            return SourceError(message, file=self.path, key=key)
        return SourceError(
            message, file=self.episode_file(episode), episode=self.episode_name(episode), key=key
        )

    def episode_name(self, episode: int) -> str:
        return self.episodes()[episode]

    def episode_file(self, episode: int) -> str:
        """The file that holds the episode, as errors name it (the source itself, unless a
        format keeps episodes in files of their own)."""
        return self.path

    def frame_times(self, episode: int) -> Array | None:
        """Seconds of each frame from the episode's first, by the format's own clock where
        it has one (MCAP: the action messages' log times); None by default."""
        return None

    def read(self, episode: int, selection: KeySelection | None = None) -> EpisodeSignals:
        """The signals of the episode at position ``episode`` (SPEC sections 1 and 7)."""
        sel = selection or KeySelection()
        actions_sel = sel.actions or self._default(
            episode, self.default_keys(episode, "actions"), "actions"
        )
        actions, raw_width = self._take(episode, actions_sel, "actions")
        frames = actions.shape[0]
        if sel.dims is not None:
            try:
                sel.dims.resolve(actions.shape[1])
            except ValueError as e:
                raise self.error(
                    f"--dims {sel.dims}: {e}", episode=episode, key=str(actions_sel)
                ) from None

        eef_sel = None
        if sel.read_eef:
            eef_sel = sel.eef or self._first_present(episode, self.default_keys(episode, "eef"))
        positions = None
        if eef_sel is not None:
            positions, _ = self._take(episode, eef_sel, "eef", frames=frames)

        gripper_sel = None
        if sel.read_gripper:
            gripper_sel = sel.gripper or self._first_present(
                episode, self.default_keys(episode, "gripper")
            )
        gripper = None
        if gripper_sel is not None:
            gripper, _ = self._take(episode, gripper_sel, "gripper", frames=frames)
            if gripper.shape[1] == 2 and FINGER_JOINT_KEYS.match(
                gripper_sel.path.rsplit("/", 1)[-1]
            ):
                gripper = np.abs(gripper.astype(np.float64)).mean(axis=1, keepdims=True)
        elif sel.read_gripper and binary_like(actions[:, -1]):
            gripper = actions[:, -1:]
            gripper_sel = _last_column(actions_sel, raw_width)

        return EpisodeSignals(
            name=self.episode_name(episode),
            actions=actions,
            positions=positions,
            gripper=gripper,
            keys={
                "actions": str(actions_sel),
                "eef": None if eef_sel is None else str(eef_sel),
                "gripper": None if gripper_sel is None else str(gripper_sel),
            },
        )

    def read_many(
        self, episodes: Sequence[int], selection: KeySelection | None = None
    ) -> list[EpisodeSignals]:
        """:meth:`read` of each of ``episodes``, in order (the first error raised is the one
        :meth:`read` raises). A format may override it with a faster batched read that gives
        the same signals and errors."""
        return [self.read(episode, selection) for episode in episodes]

    def read_block(
        self, episodes: Sequence[int], selection: KeySelection | None = None
    ) -> SignalsBlock | None:
        """The signals of consecutive ``episodes`` as one :class:`SignalsBlock` (the same
        signals and the same first error as :meth:`read_many`), or None where they do not
        share one layout. A format that stores episodes end to end reads the block
        directly."""
        return SignalsBlock.of(self.read_many(episodes, selection))

    def frames(self, episode: int, selection: KeySelection | None = None) -> int:
        """The episode's frame count (a format may answer from metadata alone)."""
        return self.read(episode, selection).frames

    def _default(self, episode: int, candidates: tuple[str, ...], what: str) -> Selector:
        found = self._first_present(episode, candidates)
        if found is None:
            held = self.keys(episode)
            for key in candidates:
                if key in held:  # there, but no array (an empty HDF5 dataset): say why
                    self.read_array(episode, key)
                broken = self.broken_link(episode, key)
                if broken is not None:
                    raise self.error(broken, episode=episode, key=key)
            hint = f" (it holds: {', '.join(held)})" if held else ""
            raise self.error(
                f"no {what} found{hint}; choose an array with --{what}",
                episode=episode,
                key=" or ".join(candidates) if candidates else what,
            )
        return found

    def _first_present(self, episode: int, candidates: tuple[str, ...]) -> Selector | None:
        for key in candidates:
            if self.has(episode, key):
                return Selector(key)
        return None

    def broken_link(self, episode: int, key: str) -> str | None:
        """Why ``key``, which no array answers, is a link that leads nowhere (HDF5's soft
        and external links), for the error line; None where it is no link."""
        return None

    def has(self, episode: int, key: str) -> bool:
        """True when the episode holds an array under ``key``."""
        return key in self.keys(episode)

    def _take(
        self,
        episode: int,
        sel: Selector,
        what: str,
        *,
        frames: int | None = None,
    ) -> tuple[Array, int]:
        """The selected (T, k) array and the column count of the stored array."""
        raw = self.read_array(episode, sel.path)
        if raw is None:
            broken = self.broken_link(episode, sel.path)
            if broken is not None:
                raise self.error(broken, episode=episode, key=sel.path)
            held = self.keys(episode)
            hint = f" (it holds: {', '.join(held)})" if held else ""
            raise self.error(f"no such array for --{what}{hint}", episode=episode, key=sel.path)
        arr = raw if isinstance(raw, np.ndarray) else np.asarray(raw)
        kind = arr.dtype.kind
        if kind not in "fiub":
            raise self.error(
                f"{what} must hold numbers, got dtype {arr.dtype}", episode=episode, key=str(sel)
            )
        if arr.ndim == 1:
            arr = arr.reshape(-1, 1)
        elif arr.ndim != 2:
            raise self.error(
                f"{what} must have shape (T,) or (T, d), got rank {arr.ndim} {tuple(arr.shape)}",
                episode=episode,
                key=str(sel),
            )
        rows, width = arr.shape
        if rows == 0 and frames is None:  # the actions: before their columns, which may be
            # unknown without a frame (an MCAP topic with no messages)
            raise self.error("the episode is empty (no frames)", episode=episode, key=str(sel))
        if sel.columns is not None:
            try:
                arr = sel.take(arr)
            except ValueError as e:
                raise self.error(f"{what} {e}", episode=episode, key=str(sel)) from None
        if arr.shape[1] == 0:
            raise self.error(f"{what} has no columns", episode=episode, key=str(sel))
        if frames is not None and rows != frames:
            raise self.error(
                f"{what} has {rows} frames but the actions have {frames}",
                episode=episode,
                key=str(sel),
            )
        if kind == "f" and not sum_is_finite(arr):
            bad = ~np.isfinite(arr)
            if bad.any():
                t, c = (int(i) for i in np.argwhere(bad)[0])
                raise self.error(
                    f"{what} holds a non-finite value (NaN or Inf) at frame {t}, column {c}",
                    episode=episode,
                    key=str(sel),
                )
        return arr, width


def _last_column(actions_sel: Selector, width: int) -> Selector:
    """The selector of the last column the actions selector took."""
    if actions_sel.columns is None:
        return Selector(actions_sel.path, Columns(indices=(-1,)))
    last = actions_sel.columns.resolve(width)[-1]
    return Selector(actions_sel.path, Columns(indices=(last,)))


class FilePerEpisode(Source):
    """A source of one file per episode (a folder of them, or one file): episode names are
    the files' stems, and errors name the episode's own file. Subclasses fill
    :attr:`_files` (in source order) and :attr:`_names`."""

    _files: list[Path]
    _names: list[str]

    def episodes(self) -> list[str]:
        return list(self._names)

    def episode_name(self, episode: int) -> str:
        return self._names[episode]

    def episode_file(self, episode: int) -> str:
        """The path of the episode's file, as errors name it."""
        return str(self._files[episode])
