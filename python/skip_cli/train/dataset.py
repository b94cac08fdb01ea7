"""The training data: labels + source -> ``(obs, target chunk (H, d), mask (H,))`` samples.

:func:`read_demonstrations` reads what a labels store needs from its source once: the
observations (SPEC section 7 defaults, or ``--obs`` selectors), the full action vectors, and
the labels' ``t_star``, after the checks of SPEC section 6 (the source exists, its size is
unchanged or a warning is issued, and with ``strict`` its SHA-256 matches).
:class:`SkipChunkDataset` relabels them into chunks with :func:`skip_cli.relabel_chunks`
(SPEC section 4) in one of three modes:

- ``skip`` (default): ``t_star`` of the labels, the paper's SkiP targets;
- ``dense``: ``t_star[t] = t + 1``, the paper's dense baseline;
- ``subsample`` (``dense=True, stride=K``, K > 1): the action-subsampling baseline. The
  episode is subsampled to frames ``0, K, 2K, ...`` and relabeled densely, so the sample at
  frame ``t = jK`` has the targets ``a[t + K], a[t + 2K], ..., a[t + HK]`` (steps K frames
  apart, the first one K frames ahead); stride 1 is exactly ``dense``.

Samples whose mask is empty (the last frame of an episode) are left out. Observations and
actions are normalised to zero mean and unit variance per column with the statistics of the
dataset's own episodes, or with a given :class:`Normalizer` (the training episodes' one for a
validation set). Targets are stored as rows of the normalised actions and gathered per batch,
so memory grows with frames x action dims, not frames x horizon x action dims.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import torch
from torch.utils.data import Dataset

from skip_cli import relabel_chunks
from skip_cli.exceptions import ParameterError, first_line
from skip_cli.labels import Labels, relabel_problem
from skip_cli.selectors import Selector
from skip_cli.sources import KeySelection, Source, SourceError, as_source, open_source

Array = np.ndarray[Any, Any]
Mode = Literal["skip", "dense", "subsample"]
Sample = tuple[torch.Tensor, torch.Tensor, torch.Tensor]

STD_FLOOR = 1e-6
"""A column whose standard deviation is at most this is constant: it is centred, not scaled."""


class SourceChangedWarning(UserWarning):
    """The labels' source has another size than when it was labeled (SPEC section 6)."""


# -- reading ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Demonstrations:
    """Everything training reads from a labels store and its source, per labeled episode."""

    labels: Path
    """The labels store."""
    labels_horizon: int
    """The labels' ``horizon`` attribute (the longest key segment, 0 when none)."""
    labeler: str
    source: dict[str, Any]
    """The labels' ``source`` attribute, with ``path`` the path actually read."""
    obs_keys: tuple[str, ...]
    """The observation selectors, in the order their columns are concatenated."""
    obs_widths: tuple[int, ...]
    """Columns each observation selector contributes."""
    action_key: str
    """The selector of the full actions (the labels' ``keys.actions``)."""
    names: tuple[str, ...]
    """Episode names, in the labels' order."""
    obs: tuple[Array, ...]
    """Per episode (T, o) float32 observations."""
    actions: tuple[Array, ...]
    """Per episode (T, d) float64 full actions."""
    t_star: tuple[Array, ...]
    """Per episode (T,) int64 episode-local ``t_star`` of the labels."""

    def __len__(self) -> int:
        return len(self.names)

    @property
    def obs_dim(self) -> int:
        return int(self.obs[0].shape[1])

    @property
    def action_dim(self) -> int:
        return int(self.actions[0].shape[1])

    def positions(self, episodes: Sequence[int | str] | None) -> list[int]:
        """Positions of ``episodes`` (positions or exact names); all when None."""
        if episodes is None:
            return list(range(len(self)))
        if isinstance(episodes, str):  # its characters were read as names
            raise ParameterError(
                f"episodes is a sequence of positions or names, not one string: give [{episodes!r}]"
            )
        by_name = {name: i for i, name in enumerate(self.names)}
        out: list[int] = []
        for e in episodes:
            if isinstance(e, str):
                if e not in by_name:
                    raise SourceError(
                        f"no episode named {e!r} in the labels", file=str(self.labels)
                    )
                pos = by_name[e]
            else:
                if isinstance(e, (bool, np.bool_)) or not isinstance(e, (int, np.integer)):
                    # True trained on episode 1, 1.5 on episode 1.
                    raise ParameterError(f"an episode is a position or a name, not {e!r}")
                pos = int(e)
                if not 0 <= pos < len(self):
                    raise SourceError(
                        f"episode {pos} is out of range: the labels hold {len(self)} episodes",
                        file=str(self.labels),
                    )
            if pos not in out:
                out.append(pos)
        if not out:
            raise ParameterError("no episodes selected for training")
        return sorted(out)


def _low_dim(src: Source, episode: int, key: str, ranks: tuple[int, ...] = (1, 2)) -> bool:
    """True for a float array of one of the ``ranks`` (shape (T,) or (T, k) by default): a
    low-dim observation, not an image."""
    try:
        raw = src.read_array(episode, key)
    except SourceError:
        return False
    return raw is not None and raw.dtype.kind == "f" and raw.ndim in ranks


def default_obs(src: Source, episode: int = 0) -> list[str]:
    """The observation keys SPEC section 7 gives the source's format, found in ``episode``.

    robomimic HDF5: the 2-D float arrays under ``obs/`` (images are not low-dim; a 1-D array
    is taken only when ``--obs`` names it);
    ACT: ``observations/qpos``; zarr: ``data/state``, else the ``data/robot0_*`` arrays;
    LeRobot: ``observation.state``. Empty where the format has none (MCAP) or none is found.
    """
    fmt = src.format
    if fmt == "hdf5":
        return [
            k for k in src.keys(episode) if k.startswith("obs/") and _low_dim(src, episode, k, (2,))
        ]
    if fmt == "act":
        return [k for k in ("observations/qpos",) if src.has(episode, k)]
    if fmt == "zarr":
        if src.has(episode, "data/state"):
            return ["data/state"]
        return [
            k
            for k in src.keys(episode)
            if k.startswith("data/robot0_") and _low_dim(src, episode, k)
        ]
    if fmt == "lerobot":
        return [k for k in ("observation.state",) if src.has(episode, k)]
    return []


def _float32_problem(arr: Array) -> str | None:
    """Where the (T, k) ``arr`` first holds a value that is not finite or that float32, in
    which training runs, cannot hold (``1e+39 at frame 7, column 2, ...``); None where
    every value fits."""
    values = np.asarray(arr)
    if values.dtype.kind != "f":
        values = values.astype(np.float64)
    finite = np.isfinite(values)
    if not finite.all():
        t, c = (int(i) for i in np.argwhere(~finite)[0])
        return f"a non-finite value (NaN or Inf) at frame {t}, column {c}"
    if values.dtype.itemsize > 4:
        big = np.abs(values) > np.finfo(np.float32).max
        if big.any():
            t, c = (int(i) for i in np.argwhere(big)[0])
            return (
                f"{values[t, c]:.6g} at frame {t}, column {c}, past the range of float32, "
                "in which training runs"
            )
    return None


def _read_obs(
    src: Source, episode: int, sel: Selector, frames: int, *, chosen: bool = True
) -> Array:
    """One observation selector's (T, k) float32 columns, with SPEC section 6's checks;
    ``chosen`` says whether the user named it (``--obs``) or it is a format default."""
    key = str(sel)
    raw = src.read_array(episode, sel.path)
    if raw is None:
        held = src.keys(episode)
        hint = f" (it holds: {', '.join(held)})" if held else ""
        what = "for --obs" if chosen else "(a default observation, found in the first episode)"
        raise src.error(f"no such array {what}{hint}", episode=episode, key=sel.path)
    arr = np.asarray(raw)
    if arr.dtype.kind not in "fiub":
        raise src.error(
            f"observations must hold numbers, got dtype {arr.dtype}", episode=episode, key=key
        )
    if arr.ndim not in (1, 2):
        raise src.error(
            f"observations must have shape (T,) or (T, k), got {tuple(arr.shape)} "
            "(images are not low-dim observations)",
            episode=episode,
            key=key,
        )
    try:
        arr = sel.take(arr)
    except ValueError as e:
        raise src.error(f"--obs {e}", episode=episode, key=key) from None
    if arr.shape[0] != frames:
        raise src.error(
            f"observations have {arr.shape[0]} frames but the actions have {frames}",
            episode=episode,
            key=key,
        )
    problem = _float32_problem(arr.reshape(len(arr), -1))
    if problem is not None:
        raise src.error(f"observations hold {problem}", episode=episode, key=key)
    return np.ascontiguousarray(arr, dtype=np.float32)


def read_demonstrations(
    labels: str | os.PathLike[str] | Labels,
    source: str | os.PathLike[str] | None = None,
    *,
    obs: Sequence[str] | None = None,
    strict: bool = False,
) -> Demonstrations:
    """Read a labels store and, from its source, every labeled episode's observations and
    full actions.

    ``source`` replaces the recorded source path (a moved dataset); it is checked against the
    recorded size and, with ``strict``, SHA-256 (SPEC section 6). A size change is issued as a
    :class:`SourceChangedWarning`. ``obs`` are selectors (``obs/robot0_eef_pos``,
    ``data/state[0:2]``); None takes the format's defaults (:func:`default_obs`). Bad input
    raises :class:`~skip_cli.sources.SourceError` or :class:`~skip_cli.ParameterError`.
    """
    from skip_cli import labels as labels_module

    lab = labels if isinstance(labels, Labels) else labels_module.open(labels)
    path = lab.source_path() if source is None else as_source(source)
    for message in lab.check_source(path, strict=strict):
        warnings.warn(message, SourceChangedWarning, stacklevel=2)
    if isinstance(obs, str):  # its characters were read as selectors
        raise ParameterError(f"obs is a sequence of selectors, not one string: give [{obs!r}]")
    obs_selectors = None if obs is None else [Selector.parse(s) for s in obs]
    if obs_selectors is not None and not obs_selectors:
        raise ParameterError("--obs names no observations")
    recorded = lab.keys.get("actions")
    # A default that resolved differently across episodes is a list: resolve it again.
    action_sel = Selector.parse(recorded) if isinstance(recorded, str) else None
    # Training reads the full actions and the observations only: an eef or gripper array
    # it never uses is not read, so its damage cannot stop training.
    selection = KeySelection(actions=action_sel, read_eef=False, read_gripper=False)

    t_star_all = np.asarray(lab.array("t_star"), dtype=np.int64)
    key_all = np.asarray(lab.array("key"), dtype=bool)
    src = open_source(path, format=lab.source.get("format"))
    try:
        position = {name: i for i, name in enumerate(src.episodes())}
        missing = [n for n in lab.names if n not in position]
        if missing:
            raise SourceError(
                f"the source lacks episodes the labels {lab.path} hold: {', '.join(missing[:5])}",
                file=str(path),
            )
        if obs_selectors is None:
            first = position[lab.names[0]]
            found = default_obs(src, first)
            if not found:
                held = src.keys(first)
                hint = f" (it holds: {', '.join(held)})" if held else ""
                raise src.error(
                    f"no default low-dim observations for a {src.format} source{hint}; "
                    "choose them with --obs",
                    episode=first,
                )
            obs_selectors = [Selector(k) for k in found]
        chosen = obs is not None
        obs_list: list[Array] = []
        actions_list: list[Array] = []
        t_star_list: list[Array] = []
        widths: tuple[int, ...] = ()
        action_key = str(action_sel) if action_sel is not None else ""
        for i, name in enumerate(lab.names):
            pos = position[name]
            start, stop = int(lab.starts[i]), int(lab.ends[i])
            signals = src.read(pos, selection)
            frames = signals.frames
            if frames != stop - start:
                raise src.error(
                    f"the episode has {frames} frames but the labels {lab.path} have "
                    f"{stop - start}: the source changed since labeling (or the labels were "
                    "edited)",
                    episode=pos,
                    key=signals.keys.get("actions"),
                )
            parts = [_read_obs(src, pos, sel, frames, chosen=chosen) for sel in obs_selectors]
            part_widths = tuple(int(p.shape[1]) for p in parts)
            if widths and part_widths != widths:
                raise src.error(
                    f"observations have {sum(part_widths)} columns here, {sum(widths)} in the "
                    "episodes before",
                    episode=pos,
                    key=", ".join(str(s) for s in obs_selectors),
                )
            widths = part_widths
            if actions_list and signals.actions.shape[1] != actions_list[0].shape[1]:
                raise src.error(
                    f"actions have {signals.actions.shape[1]} columns here, "
                    f"{actions_list[0].shape[1]} in the episodes before",
                    episode=pos,
                    key=signals.keys.get("actions"),
                )
            action_key = action_key or str(signals.keys.get("actions"))
            # Finite, as the labeling checked; also within float32 (a 1e39 became inf in the
            # targets, and the policy's normaliser garbage, exit 0).
            overflow = _float32_problem(signals.actions)
            if overflow is not None:
                raise src.error(
                    f"actions hold {overflow}",
                    episode=pos,
                    key=signals.keys.get("actions"),
                )
            obs_list.append(np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0])
            actions_list.append(np.ascontiguousarray(signals.actions, dtype=np.float64))
            t_star = t_star_all[start:stop]
            # SPEC section 4: t < t_star[t] <= T (t + 1 inside segments, a start after t),
            # and in range, the targets the key mask gives (a skip frame pointed at another
            # frame than the next segment's start was trained on without a word).
            wrong = np.flatnonzero((t_star <= np.arange(frames)) | (t_star > frames))
            detail = None
            if wrong.size:
                t = int(wrong[0])
                detail = f"t_star[{t}] = {int(t_star[t])} lies outside ({t}, {frames}]"
            elif (problem := relabel_problem(key_all[start:stop], t_star)) is not None:
                detail = f"t_star disagrees with the key mask at frame {problem[1]}"
            if detail is not None:
                raise SourceError(
                    f"{detail}: a damaged labels store",
                    file=str(lab.path),
                    episode=name,
                    key="t_star",
                )
            t_star_list.append(t_star)
    finally:
        src.close()
    return Demonstrations(
        labels=lab.path,
        labels_horizon=lab.horizon,
        labeler=lab.labeler,
        source={**lab.source, "path": str(path)},
        obs_keys=tuple(str(s) for s in obs_selectors),
        obs_widths=widths,
        action_key=action_key,
        names=tuple(lab.names),
        obs=tuple(obs_list),
        actions=tuple(actions_list),
        t_star=tuple(t_star_list),
    )


# -- options ---------------------------------------------------------------------------


def resolve_horizon(horizon: int | str, *, labels: Path, labels_horizon: int) -> int:
    """``auto`` -> the labels' ``horizon`` attribute (SPEC section 4), else a whole number
    >= 1; anything else is a :class:`ParameterError`."""
    if isinstance(horizon, str):
        text = horizon.strip().lower()
        if text == "auto":
            if labels_horizon < 1:
                raise ParameterError(
                    f"{labels}: the labels' horizon is 0 (no episode has a key segment), so "
                    "--horizon auto has nothing to take; pass --horizon N"
                )
            return labels_horizon
        try:
            value = int(text)
        except ValueError:
            raise ParameterError(
                f"--horizon must be auto or a whole number, got {horizon!r}"
            ) from None
    elif isinstance(horizon, (int, np.integer)) and not isinstance(horizon, bool):
        value = int(horizon)
    else:
        raise ParameterError(f"--horizon must be auto or a whole number, got {horizon!r}")
    if value < 1:
        raise ParameterError(f"--horizon must be at least 1, got {value}")
    return value


def resolve_mode(*, dense: bool, stride: int) -> Mode:
    """``skip``, ``dense`` or ``subsample`` (``dense`` with ``stride`` > 1)."""
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ParameterError(f"--stride must be a whole number >= 1, got {stride!r}")
    if stride > 1 and not dense:
        raise ParameterError(
            "--stride K is the action-subsampling baseline of dense chunks: add --dense"
        )
    return "subsample" if stride > 1 else "dense" if dense else "skip"


# -- normalisation -----------------------------------------------------------------------


@dataclass(frozen=True)
class Normalizer:
    """Per-column mean and standard deviation of observations and actions (float32)."""

    obs_mean: Array
    obs_std: Array
    action_mean: Array
    action_std: Array

    @staticmethod
    def fit(obs: Sequence[Array], actions: Sequence[Array]) -> Normalizer:
        """Statistics over all frames of the given episodes; constant columns keep std 1."""

        def stats(parts: Sequence[Array]) -> tuple[Array, Array]:
            x = np.concatenate([np.asarray(p, dtype=np.float64) for p in parts], axis=0)
            mean = x.mean(axis=0)
            std = x.std(axis=0)
            std = np.where(std > STD_FLOOR, std, 1.0)
            return mean.astype(np.float32), std.astype(np.float32)

        obs_mean, obs_std = stats(obs)
        action_mean, action_std = stats(actions)
        return Normalizer(obs_mean, obs_std, action_mean, action_std)

    def normalize_obs(self, obs: Array) -> Array:
        return ((np.asarray(obs, dtype=np.float32) - self.obs_mean) / self.obs_std).astype(
            np.float32
        )

    def normalize_actions(self, actions: Array) -> Array:
        return (
            (np.asarray(actions, dtype=np.float32) - self.action_mean) / self.action_std
        ).astype(np.float32)

    def denormalize_actions(self, actions: Array) -> Array:
        """Normalised actions (..., d) back in action units."""
        return (np.asarray(actions, dtype=np.float32) * self.action_std + self.action_mean).astype(
            np.float32
        )

    def state(self) -> dict[str, torch.Tensor]:
        """As tensors, for ``policy.pt``."""
        return {
            "obs_mean": torch.from_numpy(self.obs_mean.copy()),
            "obs_std": torch.from_numpy(self.obs_std.copy()),
            "action_mean": torch.from_numpy(self.action_mean.copy()),
            "action_std": torch.from_numpy(self.action_std.copy()),
        }

    @staticmethod
    def from_state(state: Mapping[str, Any]) -> Normalizer:
        def arr(name: str) -> Array:
            value = state[name]
            if isinstance(value, torch.Tensor):
                value = value.detach().cpu().numpy()
            return np.asarray(value, dtype=np.float32)

        return Normalizer(arr("obs_mean"), arr("obs_std"), arr("action_mean"), arr("action_std"))


# -- the dataset -------------------------------------------------------------------------


def _as_index(index: Any, length: int) -> torch.Tensor:
    """A batch index as 1-D int64 positions: a slice (any step), integers, or a boolean
    mask of ``length`` entries (as NumPy takes one; torch.long read it as 0s and 1s)."""
    if isinstance(index, slice):
        return torch.from_numpy(np.ascontiguousarray(np.arange(length, dtype=np.int64)[index]))
    held = index.detach().cpu().numpy() if isinstance(index, torch.Tensor) else np.asarray(index)
    if held.ndim != 1:
        raise IndexError(f"a batch index must be 1-D, got shape {tuple(held.shape)}")
    if held.dtype == np.bool_:
        if len(held) != length:
            raise IndexError(f"a boolean batch index must have {length} entries, got {len(held)}")
        return torch.from_numpy(np.flatnonzero(held).astype(np.int64))
    if held.size and held.dtype.kind not in "iu":
        # 1.9 was cut to 1 without a word.
        raise IndexError(f"a batch index must hold integers, got {held.dtype}")
    if held.size and held.dtype.kind == "u" and int(held.max()) >= length:
        # Past int64 it would wrap to a negative index, and read from the end.
        raise IndexError(f"sample {int(held.max())} is out of range for {length} samples")
    return torch.from_numpy(held.astype(np.int64))


class SkipChunkDataset(Dataset[Sample]):
    """Relabeled chunk samples ``(obs (o,), target (H, d), mask (H,))`` over labels + source.

    ``SkipChunkDataset("labels.zarr")`` reads the labels' recorded source;
    ``SkipChunkDataset("labels.zarr", "moved/data.hdf5", obs=["obs/robot0_eef_pos"],
    horizon=16, dense=True, episodes=[0, 1, 2])`` chooses each part. Observations and targets
    are normalised (:attr:`normalizer`; pass the training set's to a validation set); the
    mask is a bool tensor, and targets are 0 where it is False.

    ``dataset[i]`` gives one sample; ``dataset[indices]`` (a list, array, 1-D tensor or slice)
    gives a batch ``(obs (B, o), target (B, H, d), mask (B, H))`` in one gather, so a
    ``DataLoader(dataset, sampler=BatchSampler(RandomSampler(dataset), 256, False),
    batch_size=None)`` or :meth:`batches` feeds a training loop without per-sample collation.
    """

    def __init__(
        self,
        labels: str | os.PathLike[str] | Labels | Demonstrations,
        source: str | os.PathLike[str] | None = None,
        *,
        obs: Sequence[str] | None = None,
        horizon: int | str = "auto",
        dense: bool = False,
        stride: int = 1,
        episodes: Sequence[int | str] | None = None,
        normalizer: Normalizer | None = None,
        strict: bool = False,
        allow_empty: bool = False,
    ) -> None:
        if isinstance(labels, Demonstrations):
            if source is not None or obs is not None or strict:
                raise ParameterError(
                    "source, obs and strict are read_demonstrations' arguments; "
                    "pass them there, not with Demonstrations"
                )
            demos = labels
        else:
            demos = read_demonstrations(labels, source, obs=obs, strict=strict)
        self.demonstrations = demos
        self.mode: Mode = resolve_mode(dense=dense, stride=stride)
        self.stride = int(stride)
        self.horizon = resolve_horizon(
            horizon, labels=demos.labels, labels_horizon=demos.labels_horizon
        )
        self.episodes = demos.positions(episodes)
        """Positions (in the labels) of the episodes the samples come from."""
        self.normalizer = normalizer or Normalizer.fit(
            [demos.obs[e] for e in self.episodes], [demos.actions[e] for e in self.episodes]
        )
        norm = self.normalizer
        if norm.obs_mean.shape != (demos.obs_dim,) or norm.action_mean.shape != (demos.action_dim,):
            raise ParameterError(
                f"the normalizer is for {self.normalizer.obs_mean.shape[0]}-d observations and "
                f"{self.normalizer.action_mean.shape[0]}-d actions, the data has "
                f"{demos.obs_dim} and {demos.action_dim}"
            )
        self._build(allow_empty=allow_empty)

    def _build(self, *, allow_empty: bool = False) -> None:
        demos, k, h = self.demonstrations, self.stride, self.horizon
        obs_parts: list[Array] = []
        action_parts: list[Array] = []
        starts: list[Array] = []
        counts: list[Array] = []
        sample_episode: list[Array] = []
        sample_frame: list[Array] = []
        self._offsets: dict[int, int] = {}
        offset = 0
        for e in self.episodes:
            self._offsets[e] = offset
            actions = demos.actions[e][::k]
            frames = len(actions)
            if self.mode == "skip":
                t_star = demos.t_star[e]
            else:
                t_star = np.arange(1, frames + 1, dtype=np.int64)
            # The chunk of frame t targets rows t_star[t] + j, j < H, masked past the episode
            # (SPEC section 4): its valid steps are a prefix of min(H, T - t_star[t]) rows,
            # which are gathered per batch. (Relabeling the frame indices took T x H values.)
            t_star = np.asarray(t_star, dtype=np.int64)
            if (t_star < 0).any():
                relabel_chunks(np.zeros((frames, 1)), t_star, 1)  # the core's one-line error
            count = np.clip(frames - t_star, 0, h)
            keep = count > 0
            starts.append(t_star[keep] + offset)
            counts.append(count[keep])
            obs_parts.append(self.normalizer.normalize_obs(demos.obs[e][::k][keep]))
            action_parts.append(self.normalizer.normalize_actions(actions))
            sample_episode.append(np.full(int(keep.sum()), e, dtype=np.int64))
            # The episode-local frames of the samples (a product by a huge K overflowed).
            sample_frame.append(np.arange(len(demos.t_star[e]), dtype=np.int64)[::k][keep])
            offset += frames
        self.sample_episode: Array = np.concatenate(sample_episode)
        """Per sample, the position of its episode in the labels."""
        self.sample_frame: Array = np.concatenate(sample_frame)
        """Per sample, the episode-local frame of its observation."""
        if len(self.sample_frame) == 0 and not allow_empty:
            lengths = [len(demos.t_star[e]) for e in self.episodes]
            why = (
                "every episode has a single frame"
                if max(lengths, default=0) <= 1
                else f"with --stride {self.stride}, an episode needs more than {self.stride} frames"
            )
            raise SourceError(
                f"no training samples: no episode of the training split has a frame with a "
                f"target ({why})",
                file=str(demos.labels),
            )
        # NumPy arrays are the store; batches on CPU are gathered with np.take, which on a
        # busy 2-core machine is several times faster than torch's threaded indexing.
        self._obs_np = np.concatenate(obs_parts)
        self._actions_np = np.concatenate(action_parts)
        self._start_np = np.concatenate(starts)
        self._count_np = np.concatenate(counts)
        from skip_cli._core import available_memory

        free = available_memory()
        if free is not None and h * 8 > free:  # granted by overcommit, then filled
            raise ParameterError(
                f"horizon {h} does not fit in memory: {h * 8 / 2**30:.1f} GiB for its steps "
                f"alone, {free / 2**30:.1f} GiB available; choose a --horizon near the "
                "episodes' lengths"
            )
        try:
            self._steps_np = np.arange(h, dtype=np.int64)
        except (MemoryError, ValueError) as e:  # ValueError: past NumPy's largest array
            raise ParameterError(
                f"horizon {h} does not fit in memory: {first_line(e)}; choose a --horizon "
                "near the episodes' lengths"
            ) from None
        self._device = torch.device("cpu")
        self._tensors: tuple[torch.Tensor, ...] = ()

    # -- what a user reads ---------------------------------------------------------------

    @property
    def obs_dim(self) -> int:
        return int(self._obs_np.shape[1])

    @property
    def action_dim(self) -> int:
        return int(self._actions_np.shape[1])

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return self.demonstrations.obs_keys

    @property
    def episode_names(self) -> list[str]:
        return [self.demonstrations.names[e] for e in self.episodes]

    @property
    def device(self) -> torch.device:
        return self._device

    def mask_counts(self) -> Array:
        """Per sample, the number of valid target steps (1..H)."""
        return self._count_np.copy()

    def target_frames(self, i: int) -> Array:
        """The episode-local frames of sample ``i``'s valid target steps."""
        local = int(self._start_np[i]) - self._offsets[int(self.sample_episode[i])]
        return (local + np.arange(int(self._count_np[i]), dtype=np.int64)) * self.stride

    def to(self, device: str | torch.device) -> SkipChunkDataset:
        """Move the stored tensors (to gather batches on a GPU); returns self."""
        self._device = torch.device(device)
        self._tensors = () if self._device.type == "cpu" else self._make_tensors(self._device)
        return self

    def _make_tensors(self, device: torch.device) -> tuple[torch.Tensor, ...]:
        """The store as tensors on ``device``, for the torch gather (used off the CPU)."""
        arrays = (self._obs_np, self._actions_np, self._start_np, self._count_np, self._steps_np)
        return tuple(torch.from_numpy(x).to(device) for x in arrays)

    # -- torch Dataset ---------------------------------------------------------------------

    def __len__(self) -> int:
        return int(self._start_np.shape[0])

    def __getitem__(self, index: Any) -> Sample:
        if isinstance(index, (int, np.integer)) and not isinstance(index, bool):
            i = int(index)
            if not -len(self) <= i < len(self):
                raise IndexError(f"sample {i} is out of range for {len(self)} samples")
            o, t, m = self.gather(torch.tensor([i % len(self)], device=self.device))
            return o[0], t[0], m[0]
        return self.gather(_as_index(index, len(self)).to(self.device))

    def gather(self, idx: torch.Tensor) -> Sample:
        """The batch of samples ``idx`` (a 1-D long tensor on :attr:`device`), on
        :attr:`device`."""
        if not self._tensors:
            i = idx.numpy()
            count_np = self._count_np[i]
            steps_np = self._steps_np[None, :]
            mask_np = steps_np < count_np[:, None]
            rows_np = self._start_np[i][:, None] + np.minimum(steps_np, count_np[:, None] - 1)
            target_np = np.take(self._actions_np, rows_np, axis=0)
            target_np *= mask_np[:, :, None]
            return (
                torch.from_numpy(np.take(self._obs_np, i, axis=0)),
                torch.from_numpy(target_np),
                torch.from_numpy(mask_np),
            )
        obs, actions, starts, counts, steps_all = self._tensors
        start = starts[idx]
        count = counts[idx]
        steps = steps_all.unsqueeze(0)
        mask = steps < count.unsqueeze(1)
        rows = start.unsqueeze(1) + torch.minimum(steps, (count - 1).unsqueeze(1))
        target = actions[rows] * mask.unsqueeze(2).to(actions.dtype)
        return obs[idx], target, mask

    def batches(
        self,
        batch_size: int,
        *,
        shuffle: bool = True,
        generator: torch.Generator | None = None,
        drop_last: bool = False,
    ) -> Iterator[Sample]:
        """One pass over the samples in batches (shuffled with ``generator`` when given)."""
        if (
            isinstance(batch_size, (bool, np.bool_))
            or not isinstance(batch_size, (int, np.integer))
            or batch_size < 1
        ):
            raise ParameterError(f"--batch-size must be a whole number >= 1, got {batch_size!r}")
        n = len(self)
        order = torch.randperm(n, generator=generator) if shuffle else torch.arange(n)
        order = order.to(self.device)
        stop = n - n % batch_size if drop_last else n
        for lo in range(0, stop, batch_size):
            yield self.gather(order[lo : min(lo + batch_size, stop)])

    def denormalize(self, target: torch.Tensor | Array) -> Array:
        """Normalised targets (..., d) in action units (NumPy)."""
        if isinstance(target, torch.Tensor):
            target = target.detach().cpu().numpy()
        return self.normalizer.denormalize_actions(cast(Array, target))


__all__ = [
    "Demonstrations",
    "Mode",
    "Normalizer",
    "Sample",
    "SkipChunkDataset",
    "SourceChangedWarning",
    "default_obs",
    "read_demonstrations",
    "resolve_horizon",
    "resolve_mode",
]
