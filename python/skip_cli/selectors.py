"""Signal selectors (SPEC section 7) and episode selections (SPEC section 5).

A selector names a per-frame array and optionally some of its last-axis columns::

    obs/robot0_eef_pos        the whole array
    data/state[0:2]           a Python slice of the columns
    actions[-1]               one column (negative counts from the end)
    action[6,13]              a comma list of columns
    /joint_states.position[0:7]

The grammar is ``PATH [ "[" COLUMNS "]" ]``: only a trailing bracket is parsed, the path is
kept as the user wrote it and each source reader interprets it (an HDF5 or zarr key path, a
LeRobot column such as ``observation.state``, an MCAP ``/topic.field``). Column ranges are
checked against the array when it is read, so that a selector naming columns that do not
exist is an input error and never silently clamped.

An MCAP path is a topic and an optional field path: ``/robot_state.ee_pose[0:3]`` is topic
``/robot_state``, field ``ee_pose``, columns 0 to 2; :func:`split_topic` splits it against
the topics a file holds (the longest topic that prefixes the path at a ``.`` wins, since
topic names may hold dots), and a field path component that is a number indexes a list
(``/tf.transforms.0.transform.translation``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from skip_cli.exceptions import DataError, ParameterError

_INT = r"[+-]?\d+"
_SLICE_RE = re.compile(rf"^\s*({_INT})?\s*:\s*({_INT})?\s*(?::\s*({_INT})?\s*)?$")
_LIST_RE = re.compile(rf"^\s*{_INT}\s*(,\s*{_INT}\s*)*,?\s*$")


@dataclass(frozen=True)
class Columns:
    """A choice of last-axis columns: a slice (``start:stop:step``) or a list of indices."""

    indices: tuple[int, ...] | None = None
    """The listed columns (may be negative), or None for a slice."""
    start: int | None = None
    stop: int | None = None
    step: int | None = None

    @staticmethod
    def parse(text: str) -> Columns:
        """Parse ``0:3``, ``::2``, ``-1`` or ``6,13`` (no brackets)."""
        m = _SLICE_RE.match(text)
        if m is not None:
            start, stop, step = (None if g is None else int(g) for g in m.groups())
            if step == 0:
                raise ParameterError(f"column slice {text!r} has a zero step")
            return Columns(start=start, stop=stop, step=step)
        if _LIST_RE.match(text):
            items = tuple(int(s) for s in text.split(",") if s.strip())
            return Columns(indices=items)
        raise ParameterError(
            f"cannot read columns {text!r}: expected a slice such as 0:3, "
            "an index such as -1, or a comma list such as 6,13"
        )

    @property
    def is_slice(self) -> bool:
        return self.indices is None

    def resolve(self, width: int) -> list[int]:
        """The column indices this choice takes from ``width`` columns, all in range.

        Raises :class:`ValueError` with a short reason when a column does not exist or the
        choice is empty; callers add the file, episode and key.
        """
        if self.indices is not None:
            out = []
            for i in self.indices:
                if not -width <= i < width:
                    raise ValueError(f"column {i} is out of range for {width} columns")
                out.append(i % width)
            return out
        for name, bound in (("start", self.start), ("stop", self.stop)):
            if bound is not None and not -width <= bound <= width:
                raise ValueError(f"slice {name} {bound} is out of range for {width} columns")
        cols = list(range(width))[slice(self.start, self.stop, self.step)]
        if not cols:
            raise ValueError(f"selects no columns of {width}")
        return cols

    def __str__(self) -> str:
        if self.indices is not None:
            return ",".join(str(i) for i in self.indices)
        text = (
            f"{'' if self.start is None else self.start}:{'' if self.stop is None else self.stop}"
        )
        if self.step is not None:
            text += f":{self.step}"
        return text


@dataclass(frozen=True)
class Selector:
    """A parsed selector: the path of an array and optional columns."""

    path: str
    columns: Columns | None = None

    @staticmethod
    def parse(text: str) -> Selector:
        """Parse ``path`` or ``path[columns]``; raises :class:`ParameterError` when malformed."""
        raw = text.strip()
        if not raw:
            raise ParameterError("empty selector")
        columns = None
        path = raw
        if raw.endswith("]"):
            open_at = raw.rfind("[")
            if open_at <= 0:
                raise ParameterError(f"selector {text!r} has no path before its '['")
            path = raw[:open_at].rstrip()
            try:
                columns = Columns.parse(raw[open_at + 1 : -1])
            except ParameterError as e:
                raise ParameterError(f"selector {text!r}: {e}") from None
        if "[" in path or "]" in path:
            raise ParameterError(f"selector {text!r} has unbalanced brackets")
        return Selector(path=path, columns=columns)

    def take(self, array: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
        """The selected columns of a (T,) or (T, d) array, as (T, k); raises ValueError."""
        arr = array.reshape(-1, 1) if array.ndim == 1 else array
        if self.columns is None:
            return arr
        cols = self.columns.resolve(arr.shape[-1])
        if self.columns.is_slice and cols == list(range(cols[0], cols[-1] + 1)):
            return arr[:, cols[0] : cols[-1] + 1]
        return arr[:, cols]

    @cached_property
    def text(self) -> str:
        """The canonical spelling (``path`` or ``path[columns]``), computed once."""
        return self.path if self.columns is None else f"{self.path}[{self.columns}]"

    def __str__(self) -> str:
        return self.text


def split_topic(path: str, topics: Iterable[str]) -> tuple[str, tuple[str, ...]] | None:
    """The topic and field path an MCAP selector path names, or None when no topic matches.

    ``topics`` are the topics a file holds. The longest topic equal to ``path`` or followed
    in it by ``.`` wins; a path without its leading ``/`` also matches (``action`` for
    ``/action``), where no topic matches it as written (a topic ``action`` beside
    ``/action`` is taken by ``action``). Raises :class:`ParameterError` for an empty field
    path component (``/a..b``, ``/a.``).
    """
    names = list(topics)
    candidates = [path] if path.startswith("/") else [path, "/" + path]
    best: tuple[str, str] | None = None
    for text in candidates:
        for topic in names:
            if (text == topic or text.startswith(topic + ".")) and (
                best is None or len(topic) > len(best[0])
            ):
                best = (topic, text)
        if best is not None:
            break
    if best is None:
        return None
    topic, text = best
    rest = text[len(topic) + 1 :] if len(text) > len(topic) else ""
    if len(text) > len(topic) and not rest:
        raise ParameterError(f"selector path {path!r} ends in '.' (expected a field name)")
    fields = tuple(rest.split(".")) if rest else ()
    if any(not f.strip() for f in fields):
        raise ParameterError(f"selector path {path!r} has an empty field name")
    return topic, tuple(f.strip() for f in fields)


def parse_dims(text: str | None) -> Columns | None:
    """The ``--dims`` option: columns of the actions used for the spectrum only."""
    if text is None:
        return None
    if not text.strip():
        raise ParameterError("names no columns (leave --dims out to use every column)")
    inner = text.strip()
    if inner.startswith("[") and inner.endswith("]"):
        inner = inner[1:-1]
    return Columns.parse(inner)


def select_episodes(
    names: Sequence[str], spec: str | None, *, holder: str = "the source"
) -> list[int]:
    """Positions (in source order, without repeats) of the episodes ``spec`` selects.

    ``spec`` is a comma list whose items are resolved as SPEC section 5 says: an exact name
    match wins (the whole of ``spec`` first, so that a name holding ``,`` or ``:`` is found);
    otherwise ``episode_N``, a bare integer ``N`` or a range ``A:B`` (either end may be left
    out; an end past the last episode stops there, as a slice does) are 0-based positions.
    ``None`` selects every episode. An item that selects nothing or lies outside ``holder``
    (what the messages call the episodes' owner) is a :class:`DataError`.
    """
    count = len(names)
    if spec is None:
        return list(range(count))
    by_name = {name: i for i, name in enumerate(names)}
    for whole in (spec, spec.strip()):
        if whole in by_name:
            return [by_name[whole]]
    chosen: set[int] = set()
    items = [s.strip() for s in spec.split(",")]
    if not any(items):
        raise ParameterError("the episode selection is empty")
    for item in items:
        if not item:
            continue
        chosen.update(_select_one(item, by_name, count, holder))
    return sorted(chosen)


_EPISODE_N = re.compile(r"^episode_(\d+)$")
_RANGE = re.compile(r"^(\d*)\s*:\s*(\d*)$")


def _select_one(item: str, by_name: dict[str, int], count: int, holder: str) -> list[int]:
    if item in by_name:
        return [by_name[item]]
    m = _EPISODE_N.match(item) or (re.match(r"^(\d+)$", item))
    if m is not None:
        pos = int(m.group(1))
        if pos >= count:
            raise DataError(f"episode {item!r} is out of range: {holder} holds {count} episodes")
        return [pos]
    m = _RANGE.match(item)
    if m is not None:
        start = int(m.group(1)) if m.group(1) else 0
        # A range's end past the last episode stops there, as a Python slice does.
        stop = min(int(m.group(2)) if m.group(2) else count, count)
        if start >= stop:
            raise DataError(
                f"episode range {item!r} selects no episode: {holder} holds {count} episodes"
            )
        return list(range(start, stop))
    names = [repr(n) for n in sorted(by_name, key=by_name.__getitem__)]
    shown = ", ".join(names if len(names) <= 6 else [*names[:4], "...", names[-1]])
    raise DataError(
        f"no episode named {item!r} (and it is not a position such as 3, 0:50); "
        f"{holder} holds {count}" + (f": {shown}" if names else "")
    )
