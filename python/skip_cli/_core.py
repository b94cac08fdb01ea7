"""The public labeling API: numpy arrays in, :class:`EpisodeLabels` out."""

from __future__ import annotations

import operator
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from skip_cli import _msk
from skip_cli._msk import Stop
from skip_cli.exceptions import DataError, ParameterError

KEYWORDS = (
    "window",
    "q",
    "min_len",
    "bend_cutoff",
    "bend_q",
    "bend_expand",
    "keyframe_radius",
    "exclude_head",
    "stop_frac",
    "use_bend",
    "use_keyframes",
    "labeler",
)
"""The labeling keywords of :func:`annotate` and :func:`annotate_many` (SPEC sections 2-3)."""

LABELERS = ("msk", "keyframes", "velocity", "low-velocity", "random-stride", "external")

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class EpisodeLabels:
    """The labels of one episode (SPEC sections 2-4); per-frame arrays have T entries."""

    ratio: FloatArray
    """High-frequency ratio r (msk), else 0."""
    bend: FloatArray
    """Bend score b where the bend term is used, else 0."""
    keyframe: BoolArray
    """Step-7 keyframes before dilation where that term is used, else False."""
    key: BoolArray
    """The key mask."""
    next_key_start: IntArray
    """First key-segment start after t, or -1."""
    t_star: IntArray
    """The frame whose chunk frame t is trained on."""
    segments: IntArray
    """(M, 2) inclusive [start, end] of each key segment."""
    threshold: float
    """tau of step 5 for msk, NaN for every other labeler."""

    def __len__(self) -> int:
        return len(self.key)


_NATIVE_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


def c_aligned(x: Any, dtype: npt.DTypeLike) -> npt.NDArray[Any]:
    """``x`` as a C-contiguous, aligned, native-endian array of ``dtype``, copying only when
    it must: the core takes its arrays as slices, which an unaligned array (a view at an odd
    byte offset of a buffer or a memory map) cannot be."""
    return np.require(x, dtype=np.dtype(dtype).newbyteorder("="), requirements=("C", "A"))


def _signal(name: str, x: Any) -> npt.NDArray[Any]:
    """A C-contiguous f32/f64 (T, d) view of ``x``, copying only when it must."""
    if (
        type(x) is np.ndarray
        and x.ndim == 2
        and x.dtype in _NATIVE_FLOATS
        and x.flags.c_contiguous
        and x.flags.aligned
    ):
        return x  # the common case, without the checks below
    if x is None:
        raise DataError(f"{name} is required")
    try:
        arr = np.asarray(x)
    except ValueError as e:  # a ragged list
        raise DataError(f"{name} cannot be read as an array: {e}") from None
    if arr.dtype.kind not in "fiub":
        raise DataError(f"{name} must be numeric, got dtype {arr.dtype}")
    if arr.ndim == 1:
        arr = arr.reshape(-1, 1)
    elif arr.ndim != 2:
        raise DataError(f"{name} must have shape (T,) or (T, d), got {arr.shape}")
    dtype = arr.dtype if arr.dtype in (np.float32, np.float64) else np.float64
    return c_aligned(arr, dtype)


def _optional(name: str, x: Any) -> npt.NDArray[Any] | None:
    return None if x is None else _signal(name, x)


def _mask(x: Any) -> FloatArray:
    """The external mask as float64 (T,): one entry per frame, shape (T,) or (T, 1)."""
    try:
        arr = np.asarray(x)
    except ValueError as e:
        raise DataError(f"external mask cannot be read as an array: {e}") from None
    if arr.dtype.kind not in "fiub":
        raise DataError(f"external mask must be numeric or boolean, got dtype {arr.dtype}")
    if not (arr.ndim == 1 or (arr.ndim == 2 and arr.shape[1] == 1)):
        raise DataError(f"external mask must have shape (T,), got {arr.shape}")
    return c_aligned(arr.reshape(-1), np.float64)


_I64 = 2**63


def _int(name: str, value: Any) -> int:
    """An integer parameter the core can take (a signed 64-bit value)."""
    if type(value) is int and -_I64 <= value < _I64:
        return value  # the common case, without the checks below
    if isinstance(value, (str, bytes)) or _is_bool(value):  # True is no window of 1 frame
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    try:
        v = operator.index(value)  # int, numpy integers
    except TypeError:
        try:
            f = float(value)
        except (TypeError, ValueError):
            raise ParameterError(f"{name} must be an integer, got {value!r}") from None
        if not f.is_integer():  # 2.7, inf and nan are not counts
            raise ParameterError(f"{name} must be an integer, got {value!r}") from None
        v = int(f)
    if -_I64 <= v < _I64:
        return v
    if v < 0:
        raise ParameterError(f"{name} must be non-negative, got {v}")
    if name in _FRAME_COUNTS:
        return _I64 - 1  # a count this large acts as any count past the episode's length
    raise ParameterError(f"{name} must be below 2**63, got {v}")


_FRAME_COUNTS = frozenset({"min_len", "bend_expand", "keyframe_radius"})
"""The integer parameters that only compare with frame counts: past 2**63 they act alike."""


_NOT_REAL = (str, bytes, complex, np.complexfloating)
"""What float() would take but is no level or ratio: True as 1.0, 0.75+1j as 0.75."""


def _is_bool(value: Any) -> bool:
    """A bool: Python's, numpy's, or a 0-d numpy array of one."""
    return isinstance(value, (bool, np.bool_)) or (
        isinstance(value, np.ndarray) and value.dtype.kind == "b"
    )


def _float(name: str, value: Any) -> float:
    if isinstance(value, _NOT_REAL) or _is_bool(value):
        raise ParameterError(f"{name} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None


def _bool(name: str, value: Any) -> bool:
    """A switch: True or False (numpy's too, and the integers 1 and 0); ``"false"`` is no
    False, so a string is refused rather than read as True."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    try:
        v = operator.index(value)
    except TypeError:
        v = None
    if v not in (0, 1):
        raise ParameterError(f"{name} must be True or False, got {value!r}")
    return bool(v)


def _params(
    window: int,
    q: float,
    min_len: int,
    bend_cutoff: float,
    bend_q: float,
    bend_expand: int,
    keyframe_radius: int,
    exclude_head: float,
    stop_frac: float,
    use_bend: bool,
    use_keyframes: bool,
    labeler: str,
) -> _msk._Params:
    return {
        "window": _int("window", window),
        "q": _float("q", q),
        "min_len": _int("min_len", min_len),
        "bend_cutoff": _float("bend_cutoff", bend_cutoff),
        "bend_q": _float("bend_q", bend_q),
        "bend_expand": _int("bend_expand", bend_expand),
        "keyframe_radius": _int("keyframe_radius", keyframe_radius),
        "exclude_head": _float("exclude_head", exclude_head),
        "stop_frac": _float("stop_frac", stop_frac),
        "use_bend": _bool("use_bend", use_bend),
        "use_keyframes": _bool("use_keyframes", use_keyframes),
        "labeler": str(labeler),
    }


def params_of(params: Mapping[str, Any]) -> _msk._Params:
    """The core's parameter mapping from the keywords of :func:`annotate` (all of
    :data:`KEYWORDS`)."""
    return _params(*(params[k] for k in KEYWORDS))


signal = _signal
"""A C-contiguous f32/f64 (T, d) view of an array, copying only when it must."""
optional = _optional
""":data:`signal`, or None for None."""
mask = _mask
"""An external mask as the core takes it (float64, one entry per frame)."""


_LABEL_FIELDS = tuple(f.name for f in fields(EpisodeLabels))


def _labels(t: _msk._Labels) -> EpisodeLabels:
    """The core's tuple as :class:`EpisodeLabels`. Filled through the instance dictionary:
    the frozen dataclass's ``__init__`` (one ``object.__setattr__`` per field) cost more than
    labeling a short episode."""
    out = object.__new__(EpisodeLabels)
    out.__dict__.update(zip(_LABEL_FIELDS, t, strict=True))
    return out


def annotate(
    actions: Any,
    positions: Any = None,
    gripper: Any = None,
    *,
    window: int = 16,
    q: float = 0.75,
    min_len: int = 3,
    bend_cutoff: float = 0.30,
    bend_q: float = 0.90,
    bend_expand: int = 2,
    keyframe_radius: int = 5,
    exclude_head: float = 0.20,
    stop_frac: float = 0.1,
    use_bend: bool = True,
    use_keyframes: bool = True,
    labeler: str = "msk",
    external: Any = None,
) -> EpisodeLabels:
    """Label one episode.

    ``actions`` is (T, d) or (T,); ``positions`` (T, m) end-effector positions or None;
    ``gripper`` (T,) or (T, k) or None; ``external`` the 0/1 mask of the external labeler.
    Raises :class:`~skip_cli.exceptions.ParameterError` or
    :class:`~skip_cli.exceptions.DataError` (both ``ValueError``).
    """
    params = _params(
        window, q, min_len, bend_cutoff, bend_q, bend_expand, keyframe_radius,
        exclude_head, stop_frac, use_bend, use_keyframes, labeler,
    )  # fmt: skip
    _external_used(params, external)
    result = _msk.annotate(
        _signal("actions", actions),
        _optional("positions", positions),
        _optional("gripper", gripper),
        params,
        None if external is None else _mask(external),
    )
    return _labels(result)


def annotate_many(
    episodes: Sequence[tuple[Any, Any, Any]],
    *,
    window: int = 16,
    q: float = 0.75,
    min_len: int = 3,
    bend_cutoff: float = 0.30,
    bend_q: float = 0.90,
    bend_expand: int = 2,
    keyframe_radius: int = 5,
    exclude_head: float = 0.20,
    stop_frac: float = 0.1,
    use_bend: bool = True,
    use_keyframes: bool = True,
    labeler: str = "msk",
    external: Sequence[Any] | None = None,
    stop: Stop | None = None,
) -> list[EpisodeLabels]:
    """Label many ``(actions, positions or None, gripper or None)`` episodes on all cores.

    Results come in input order. With the external labeler, ``external`` holds one mask per
    episode. An error names the episode's index.

    A Ctrl-C (on the main thread) stops the batch within a fraction of a second and raises
    ``KeyboardInterrupt``; from any other thread, :meth:`Stop.set` on the ``stop`` given
    makes it raise :class:`~skip_cli.exceptions.Stopped`. Either way no labels come back.
    """
    params = _params(
        window, q, min_len, bend_cutoff, bend_q, bend_expand, keyframe_radius,
        exclude_head, stop_frac, use_bend, use_keyframes, labeler,
    )  # fmt: skip
    _external_used(params, external)
    _check_stop(stop)
    not_episodes = DataError(
        "episodes must be a sequence of (actions, positions, gripper) tuples, got "
        + ("an array" if isinstance(episodes, np.ndarray) else type(episodes).__name__)
    )
    if isinstance(episodes, (np.ndarray, str, bytes)):
        raise not_episodes
    try:
        eps = list(episodes)
    except TypeError:  # None, a number
        raise not_episodes from None
    ext = None
    if external is not None:
        if isinstance(external, (str, bytes)) or not isinstance(external, Iterable):
            raise DataError(
                "external must be a sequence of one mask per episode, got "
                + type(external).__name__
            )
        ext = list(external)  # read twice where an episode is refused

    def each(items: list[Any], convert: Callable[[Any], Any]) -> list[Any]:
        """``convert`` of every item; the first refused is reported as the first refused
        episode in input order (:func:`_first_refused`)."""
        out = []
        for i, item in enumerate(items):
            try:
                out.append(convert(item))
            except DataError as e:
                raise _first_refused(eps, ext, params, i, e) from None
        return out

    each(eps, _as_tuple)
    masks = None if ext is None else each(ext, _mask)
    try:
        # The fast path: tuples of C-contiguous native f32/f64 arrays, taken as they are.
        raw = _msk.annotate_many(eps, params, masks, stop)
    except _msk.NotNative:
        raw = _msk.annotate_many(each(eps, _episode_signals), params, masks, stop)
    return [_labels(t) for t in raw]


def _as_tuple(ep: Any) -> Any:
    """``ep`` where it is a tuple (or list) of an episode's signals."""
    if not isinstance(ep, (tuple, list)):
        raise DataError(f"expected a tuple (actions, positions, gripper), got {type(ep).__name__}")
    return ep


def _first_refused(
    eps: Sequence[Any],
    external: Sequence[Any] | None,
    params: _msk._Params,
    index: int,
    error: DataError,
) -> DataError:
    """Episode ``index``'s ``error``, named; or, where an episode before it is refused too
    (its NaN, say, found only by the core's checks, which come later), the first such one's:
    the error names the first refused episode in input order, whichever check finds it."""
    for j in range(min(index, len(eps))):
        try:
            a, p, g = _episode_signals(_as_tuple(eps[j]))
            mask = None if external is None or j >= len(external) else _mask(external[j])
            _msk.check_episode(a, p, g, params, mask)
        except DataError as e:
            return DataError(f"episode {j}: {e}")
    return DataError(f"episode {index}: {error}")


def _check_stop(stop: Any) -> None:
    """``stop`` must be None or a :class:`Stop` (pyo3 raised a TypeError)."""
    if stop is not None and not isinstance(stop, Stop):
        raise ParameterError(f"stop must be a skip_cli.Stop or None, got {stop!r}")


def _external_used(params: Mapping[str, Any], external: Any) -> None:
    """Masks given to any labeler but ``external`` would be ignored: refused instead."""
    if external is not None and params["labeler"] != "external":
        raise ParameterError(
            f"external masks are only read by labeler='external', not {params['labeler']!r}"
        )


def _episode_signals(ep: Sequence[Any]) -> tuple[Any, Any, Any]:
    """One episode's tuple as :func:`_signal` arrays."""
    if len(ep) != 3:
        raise DataError(f"expected (actions, positions, gripper), got {len(ep)} items")
    a, p, g = ep
    return _signal("actions", a), _optional("positions", p), _optional("gripper", g)


def high_ratio(actions: Any, *, window: int = 16) -> FloatArray:
    """The high-frequency ratio r[t] of SPEC step 4 for (T, d) or (T,) actions."""
    return _msk.high_ratio(_signal("actions", actions), _int("window", window))


def bend_score(positions: Any, *, window: int = 16) -> FloatArray:
    """The bend score b[t] of SPEC step 6 for (T, m) positions."""
    return _msk.bend_score(_signal("positions", positions), _int("window", window))


def relabel_chunks(actions: Any, t_star: Any, horizon: int) -> tuple[FloatArray, BoolArray]:
    """Chunk targets (T, H, d) and masks (T, H): ``target[t, h] = actions[t_star[t] + h]``
    where that frame exists (SPEC section 4)."""
    a = _signal("actions", actions)
    bad = np.argwhere(~np.isfinite(a))
    if len(bad):
        frame, column = (int(i) for i in bad[0])
        raise DataError(
            f"actions holds a non-finite value (NaN or Inf) at frame {frame}, column {column}"
        )
    try:
        ts = np.asarray(t_star)
    except ValueError as e:
        raise DataError(f"t_star cannot be read as an array: {e}") from None
    if ts.ndim == 1 and ts.size == 0:
        ts = ts.astype(np.int64)  # an empty list is float64 to NumPy, and no episode's t_star
    if ts.ndim != 1 or ts.dtype.kind not in "iu":
        raise DataError(f"t_star must be a 1-D integer array, got {ts.dtype} of shape {ts.shape}")
    if ts.dtype.kind == "u" and len(ts) and int(ts.max()) >= _I64:
        raise DataError(f"t_star holds {int(ts.max())}, past any frame")
    ts = c_aligned(ts, np.int64)
    h = _int("horizon", horizon)
    frames, dims = a.shape
    need = frames * max(h, 0) * (dims * 8 + 1)
    free = available_memory()
    if free is not None and need > free:
        # The kernel would grant it (overcommit) and the OOM killer end the process later.
        raise ParameterError(
            f"chunk targets of {frames} frames x horizon {h} x {dims} dims do not fit in memory: "
            f"{need / 2**30:.1f} GiB, {free / 2**30:.1f} GiB available"
        )
    return _msk.relabel_chunks(a, ts, h)


def available_memory() -> int | None:
    """Bytes of memory the kernel says are available without swapping (Linux's
    ``MemAvailable``); None where it does not say."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None
