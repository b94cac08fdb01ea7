"""Motion Spectrum Keying in vectorised NumPy: SPEC sections 2 and 4, labeler ``msk``.

An independent implementation of the same mathematics as the Rust core, used as the
baseline of ``benchmarks/bench_core.py`` and checked against ``skip_cli.annotate`` by
``tests/test_numpy_reference.py``. It is meant to be an honest baseline: every step is
vectorised over frames (Python runs once per episode and step, never once per frame), the
DCT-II basis is built once per window size, only its high half is applied (one matrix product
over all windows of the episode) and the total energy comes from Parseval, as SPEC step 4
allows.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import as_strided

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

__all__ = [
    "Labels",
    "annotate",
    "bend_score",
    "dct2_matrix",
    "dilate",
    "drop_short_runs",
    "high_ratio",
    "high_ratio_direct",
    "high_ratio_folded",
    "high_ratio_naive",
    "keyframes",
    "median",
    "next_key_start",
    "quantile",
    "segments",
    "t_star",
    "velocities",
]


@dataclass(frozen=True)
class Labels:
    """The labels of one episode, with the fields of ``skip_cli.EpisodeLabels``."""

    ratio: FloatArray
    bend: FloatArray
    keyframe: BoolArray
    key: BoolArray
    next_key_start: IntArray
    t_star: IntArray
    segments: IntArray
    threshold: float


def _as_2d(x: Any) -> FloatArray:
    """``x`` as a (T, d) float64 array; (T,) is read as (T, 1) (SPEC section 1)."""
    arr = np.asarray(x, dtype=np.float64)
    return arr.reshape(-1, 1) if arr.ndim == 1 else arr


# --- step 1 and 2: velocities and clamped windows ------------------------------------------


def velocities(a: FloatArray) -> FloatArray:
    """Step 1: ``v[0] = 0``, ``v[t] = a[t] - a[t-1]``."""
    v = np.empty_like(a)
    v[:1] = 0.0
    np.subtract(a[1:], a[:-1], out=v[1:])
    return v


@lru_cache(maxsize=1024)
def _pad_index(t_len: int, w: int) -> IntArray:
    """Rows ``clamp(i - floor(W/2), 0, T-1)``, i < T+W-1: window t is rows t..t+W-1 of it."""
    idx = np.clip(np.arange(t_len + w - 1) - w // 2, 0, t_len - 1)
    idx.setflags(write=False)
    return idx


def _window_view(padded: FloatArray, w: int) -> FloatArray:
    """Step 2 over a padded (T+W-1, d) signal: a read-only (T, d, W) view whose
    ``[t, :, n]`` is frame ``j(t, n)`` (``sliding_window_view`` without its overhead)."""
    s0, s1 = padded.strides
    shape = (padded.shape[0] - w + 1, padded.shape[1], w)
    return as_strided(padded, shape=shape, strides=(s0, s1, s0), writeable=False)


def _window_sums(x: FloatArray, w: int) -> FloatArray:
    """``out[t] = sum_{n < w} x[t + n]`` for a 1-D ``x`` of length T+w-1."""
    return np.convolve(x, np.ones(w), mode="valid")


def quantile(x: FloatArray, q: float) -> float:
    """``numpy.quantile(x, q)`` (method "linear"), with NumPy's own arithmetic but without
    its generic machinery: a partition around the two neighbours and NumPy's ``_lerp``."""
    n = len(x)
    virtual = (n - 1) * q  # NumPy's virtual index of the "linear" method
    if virtual >= n - 1:
        return float(x.max())
    prev = max(int(np.floor(virtual)), 0)
    part = np.partition(x, (prev, prev + 1))
    a, b, gamma = float(part[prev]), float(part[prev + 1]), virtual - prev
    diff = b - a
    return b - diff * (1 - gamma) if gamma >= 0.5 else a + diff * gamma


def median(x: FloatArray) -> float:
    """``numpy.median(x)`` for a non-empty 1-D ``x``."""
    n = len(x)
    half = n // 2
    if n % 2 == 1:
        return float(np.partition(x, half)[half])
    part = np.partition(x, (half - 1, half))
    return float((part[half - 1] + part[half]) / 2)


# --- steps 3 and 4: DCT-II and the high-frequency ratio -------------------------------------


@lru_cache(maxsize=64)
def dct2_matrix(w: int) -> FloatArray:
    """The W x W orthonormal DCT-II: row k is ``alpha_k cos(pi (2n+1) k / (2W))``.

    Built with its exact symmetry, entry (k, W-1-n) = (-1)^k (k, n) and 0 at the middle
    sample of odd k, so that mirrored windows give bit-identical energies, as they do in the
    Rust core's folded basis (mathematically equal ratios then stay equal, see the tests).
    """
    half = (w + 1) // 2
    n = np.arange(half)
    k = np.arange(w)[:, None]
    left = np.cos(np.pi * (2 * n[None, :] + 1) * k / (2 * w)) * np.sqrt(2.0 / w)
    left[0] = np.sqrt(1.0 / w)
    if w % 2 == 1:
        left[1::2, -1] = 0.0
    sign = np.where(np.arange(w) % 2 == 0, 1.0, -1.0)[:, None]
    basis = np.concatenate([left, sign * left[:, : w // 2][:, ::-1]], axis=1)
    basis.setflags(write=False)
    return basis


@lru_cache(maxsize=64)
def _high_basis_t(w: int) -> FloatArray:
    """The rows k >= ceil(W/2) of the basis, transposed to W x K (C-contiguous)."""
    out = np.ascontiguousarray(dct2_matrix(w)[(w + 1) // 2 :].T)
    out.setflags(write=False)
    return out


def _ratio_from_energies(high: FloatArray, total: FloatArray) -> FloatArray:
    """``high / total`` with both zero rules of step 4."""
    r = np.zeros_like(total)
    max_total = total.max(initial=0.0)
    if max_total > 0.0:
        np.divide(high, total, out=r, where=total > 1e-12 * max_total)
        r[r <= 1e-12] = 0.0
    return r


def _high_ratio_v(v: FloatArray, w: int) -> FloatArray:
    padded = v[_pad_index(len(v), w)]
    coef = _window_view(padded, w) @ _high_basis_t(w)  # (T, d, K): the DCT-II's high half
    high = np.einsum("tdk,tdk->t", coef, coef)
    total = _window_sums(np.einsum("td,td->t", padded, padded), w)  # Parseval
    return _ratio_from_energies(high, total)


def high_ratio(actions: Any, *, window: int = 16) -> FloatArray:
    """Step 4: the high-frequency ratio r[t] of (T, d) or (T,) actions."""
    a = _as_2d(actions)
    if len(a) == 0:
        return np.zeros(0)
    return _high_ratio_v(velocities(a), window)


@lru_cache(maxsize=64)
def _folded_high_basis(w: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The high rows of the basis folded on their symmetry, as the Rust core folds them:
    (W/2 x Ke) for the even rows, applied to ``x[n] + x[W-1-n]``, (W/2 x Ko) for the odd
    ones, applied to ``x[n] - x[W-1-n]``, and the even rows' middle entries (odd W)."""
    high = dct2_matrix(w)[(w + 1) // 2 :]
    even = np.arange((w + 1) // 2, w) % 2 == 0
    h = w // 2
    middle = high[even][:, h] if w % 2 else np.zeros(int(even.sum()))
    out = (
        np.ascontiguousarray(high[even][:, :h].T),
        np.ascontiguousarray(high[~even][:, :h].T),
        np.ascontiguousarray(middle),
    )
    for arr in out:
        arr.setflags(write=False)
    return out


def high_ratio_folded(actions: Any, *, window: int = 16, block: int = 256) -> FloatArray:
    """Step 4 with the basis folded on its symmetry (half the multiply-adds of
    :func:`high_ratio`'s product) and the windows taken ``block`` frames at a time (their
    folded halves copied once per block, then two matrix products): the faster NumPy at
    long windows, where :func:`high_ratio` re-reads the whole basis for every frame."""
    a = _as_2d(actions)
    w = window
    if w < 2 or block < 1:
        raise ValueError(f"window must be at least 2 and block at least 1, got {w} and {block}")
    if len(a) == 0:
        return np.zeros(0)
    v = velocities(a)
    padded = v[_pad_index(len(v), w)]
    windows = _window_view(padded, w)  # (T, d, W), a view
    even, odd, middle = _folded_high_basis(w)
    h = w // 2
    high = np.empty(len(v))
    for start in range(0, len(v), block):
        x = windows[start : start + block]
        left, right = x[..., :h], x[..., ::-1][..., :h]
        ce = (left + right).reshape(-1, h) @ even
        co = (left - right).reshape(-1, h) @ odd
        if w % 2:
            ce += x[..., h].reshape(-1, 1) * middle
        energy = np.einsum("ik,ik->i", ce, ce) + np.einsum("ik,ik->i", co, co)
        high[start : start + block] = energy.reshape(len(x), -1).sum(axis=1)
    total = _window_sums(np.einsum("td,td->t", padded, padded), w)
    return _ratio_from_energies(high, total)


def high_ratio_direct(actions: Any, *, window: int = 16) -> FloatArray:
    """Step 4 transcribed as SPEC section 2 writes it, vectorised over frames: the windows of
    the edge-padded velocities (``sliding_window_view``), the full orthonormal DCT-II of each
    by one matrix product, the energy of every coefficient, the high ones over the sum of
    all. No folding, no Parseval: the NumPy a user writes first from the spec."""
    a = _as_2d(actions)
    w = window
    if len(a) == 0:
        return np.zeros(0)
    v = velocities(a)
    padded = np.pad(v, ((w // 2, w - 1 - w // 2), (0, 0)), mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, w, axis=0)  # (T, d, W)
    coef = windows @ dct2_matrix(w).T  # (T, d, W): c[t, k] per action dim
    energy = (coef**2).sum(axis=1)  # (T, W): E[t, k]
    return _ratio_from_energies(energy[:, (w + 1) // 2 :].sum(axis=1), energy.sum(axis=1))


def high_ratio_naive(actions: Any, *, window: int = 16) -> FloatArray:
    """Step 4 the slow way: per frame, the full DCT-II of its window, energies summed over k."""
    a = _as_2d(actions)
    t_len, w = len(a), window
    if t_len == 0:
        return np.zeros(0)
    v = velocities(a)
    basis = dct2_matrix(w)
    high, total = np.zeros(t_len), np.zeros(t_len)
    for t in range(t_len):
        j = np.clip(t - w // 2 + np.arange(w), 0, t_len - 1)
        energy = ((basis @ v[j]) ** 2).sum(axis=1)
        total[t], high[t] = energy.sum(), energy[(w + 1) // 2 :].sum()
    return _ratio_from_energies(high, total)


# --- step 6: bend score ---------------------------------------------------------------------


def bend_score(positions: Any, *, window: int = 16) -> FloatArray:
    """Step 6: the mean distance of each window's positions from its chord over its mean step."""
    p = _as_2d(positions)
    t_len, w = len(p), window
    if t_len == 0:
        return np.zeros(0)
    padded = p[_pad_index(t_len, w)]
    p0 = padded[:t_len]  # p_0 and p_{W-1} of every window
    chord = np.einsum("tm,w->tmw", padded[w - 1 :] - p0, np.arange(w) / (w - 1))
    chord += p0[..., None]  # l_n
    dev = np.subtract(_window_view(padded, w), chord, out=chord)
    deviation = np.sqrt(np.einsum("tmw,tmw->tw", dev, dev)).sum(axis=1) / w
    step = np.diff(padded, axis=0)
    step_len = np.sqrt(np.einsum("im,im->i", step, step))
    mean_step = _window_sums(step_len, w - 1) / (w - 1)
    b = np.zeros(t_len)
    max_step = mean_step.max()
    if max_step > 0.0:
        np.divide(deviation, mean_step, out=b, where=mean_step > 1e-12 * max_step)
    return b


# --- step 7: keyframes ----------------------------------------------------------------------


def _speed(diffs: FloatArray) -> FloatArray:
    """``speed[t] = ||diffs[t]||``; with velocities as diffs, ``speed[0] = 0``."""
    return np.sqrt(np.einsum("td,td->t", diffs, diffs))


def keyframes(speed: FloatArray, gripper: Any = None, *, stop_frac: float = 0.1) -> BoolArray:
    """Step 7 before dilation: gripper changes, stop entries and the last frame."""
    t_len = len(speed)
    kf = np.zeros(t_len, dtype=bool)
    if t_len == 0:
        return kf
    if gripper is not None:
        g = _as_2d(gripper)
        lo, hi = g.min(axis=0), g.max(axis=0)
        moving = hi - lo > 1e-6
        if moving.any():
            closed = g[:, moving] > (lo[moving] + hi[moving]) / 2
            kf[1:] |= (closed[1:] != closed[:-1]).any(axis=1)
    if t_len >= 3:
        slow = speed <= stop_frac * median(speed[1:])
        kf[2:] |= slow[2:] & ~slow[1:-1]
    kf[-1] = True
    return kf


# --- runs, dilation, segments, section 4 ----------------------------------------------------


def _run_bounds(mask: BoolArray) -> tuple[IntArray, IntArray]:
    """Starts and exclusive ends of the maximal runs of ``mask``."""
    padded = np.zeros(len(mask) + 2, dtype=bool)
    padded[1:-1] = mask
    changes = np.flatnonzero(padded[1:] != padded[:-1])  # alternately a start and an end
    return changes[::2], changes[1::2]


def drop_short_runs(mask: BoolArray, min_len: int) -> BoolArray:
    """Step 5: ``mask`` without its maximal runs shorter than ``min_len`` frames."""
    if min_len <= 1:
        return mask.copy()
    starts, ends = _run_bounds(mask)
    keep = ends - starts >= min_len
    delta = np.zeros(len(mask) + 1, dtype=np.int8)
    delta[starts[keep]] = 1
    delta[ends[keep]] = -1
    return np.cumsum(delta[:-1], dtype=np.int8).astype(bool)


def dilate(mask: BoolArray, radius: int) -> BoolArray:
    """Every true frame of ``mask`` widened by ``radius`` frames on both sides."""
    t_len = len(mask)
    counts = np.concatenate(([0], np.cumsum(mask, dtype=np.int64)))
    t = np.arange(t_len)
    hi = np.minimum(t + radius + 1, t_len)
    lo = np.maximum(t - radius, 0)
    return counts[hi] > counts[lo]


def segments(key: BoolArray) -> IntArray:
    """Step 9: the maximal runs of ``key`` as inclusive (M, 2) ``[start, end]`` pairs."""
    starts, ends = _run_bounds(key)
    return np.stack([starts, ends - 1], axis=1).astype(np.int64)


def next_key_start(starts: IntArray, t_len: int) -> IntArray:
    """``min{s : s > t}`` over the segment starts, or -1."""
    if len(starts) == 0:
        return np.full(t_len, -1, dtype=np.int64)
    i = np.searchsorted(starts, np.arange(t_len), side="right")
    ext = np.append(starts, -1).astype(np.int64)
    return ext[i]


def t_star(key: BoolArray, nks: IntArray) -> IntArray:
    """``t + 1`` inside key segments and where no segment follows, else ``next_key_start``."""
    t1 = np.arange(1, len(key) + 1, dtype=np.int64)
    return np.where(key | (nks < 0), t1, nks)


# --- the whole pipeline ---------------------------------------------------------------------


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
    direct: bool = False,
) -> Labels:
    """SPEC sections 2 and 4 for one episode with labeler ``msk``; the keywords of
    ``skip_cli.annotate``. ``direct`` takes the ratio from :func:`high_ratio_direct` and the
    thresholds from ``numpy.quantile`` (the version written straight from the spec)."""
    a = _as_2d(actions)
    t_len = len(a)
    ratio = np.zeros(t_len)
    bend = np.zeros(t_len)
    keyframe = np.zeros(t_len, dtype=bool)
    if t_len == 0:
        none = np.zeros(0, dtype=np.int64)
        return Labels(
            ratio, bend, keyframe, keyframe.copy(), none, none.copy(), none.reshape(0, 2), np.nan
        )
    p = None if positions is None else _as_2d(positions)
    v = velocities(a)

    level = (lambda x, lv: float(np.quantile(x, lv))) if direct else quantile
    ratio = high_ratio_direct(a, window=window) if direct else _high_ratio_v(v, window)
    threshold = level(ratio, q)
    key = drop_short_runs(ratio > threshold, min_len)

    if use_bend and p is not None:
        bend = bend_score(p, window=window)
        cut = max(bend_cutoff, level(bend, bend_q))
        key |= dilate(bend > cut, bend_expand)

    if use_keyframes:
        speed = _speed(v if p is None else velocities(p))
        keyframe = keyframes(speed, gripper, stop_frac=stop_frac)
        key |= dilate(keyframe, keyframe_radius)

    key[: min(int(np.floor(exclude_head * t_len)), t_len)] = False
    segs = segments(key)
    nks = next_key_start(segs[:, 0], t_len)
    return Labels(ratio, bend, keyframe, key, nks, t_star(key, nks), segs, threshold)
