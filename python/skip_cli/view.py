"""The Rerun recording of labeled episodes and its blueprint (``skip-view``, issue 5).

:func:`load_episode` gathers what one episode shows: its labels (SPEC section 5), the
source's actions and end-effector positions (read with the selectors the labels record),
per-frame times where the source has timestamps or an fps, and the image streams the source
carries. :func:`log_episode` sends it to a :class:`rerun.RecordingStream`, one recording per
episode (named after the episode), all on a ``frame`` timeline and, where known, a ``time``
timeline (seconds from the episode's first frame):

- ``signals/ratio``, ``signals/threshold`` (tau, msk only), ``signals/bend``,
  ``signals/key`` (0/1), ``signals/keyframe`` (0/1): scalars;
- ``actions/<i>``: one scalar series per action column;
- where positions exist: ``world/eef/path`` (static line strips, key and skip runs in two
  colours), ``world/eef/position`` (the current frame), ``world/eef/skip_target`` (an arrow
  from the current position to the position at ``t_star``), ``world/eef/keyframes``
  (static points at the step-7 keyframes);
- ``cameras/<name>``: the source's image streams.

:func:`make_blueprint` lays out a 3D view (only where positions exist) beside the cameras,
above a time series view of the signals and one of the actions. Rerun is imported inside
the functions that need it, so importing this module stays cheap.
"""

from __future__ import annotations

import json
import os
import re
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from skip_cli.exceptions import first_line
from skip_cli.sources.base import SourceError
from skip_cli.sources.hdf5 import H5_ERRORS

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

    from skip_cli.labels import LabeledEpisode, Labels
    from skip_cli.sources.base import KeySelection, Source

Array = np.ndarray[Any, Any]

APPLICATION_ID = "skip-view"
FRAME_TIMELINE = "frame"
TIME_TIMELINE = "time"

SIGNALS = "signals"
ACTIONS = "actions"
WORLD = "world"
EEF = "world/eef"
CAMERAS = "cameras"
SIGNAL_NAMES = ("ratio", "threshold", "bend", "key", "keyframe")

KEY_COLOUR = (230, 85, 13)
"""Key segments (refined step by step) and the key indicator."""
SKIP_COLOUR = (49, 130, 189)
"""Frames that skip ahead to the next key segment."""
KEYFRAME_COLOUR = (117, 40, 160)
RATIO_COLOUR = (230, 230, 230)
THRESHOLD_COLOUR = (150, 150, 150)
BEND_COLOUR = (44, 160, 44)
POSITION_COLOUR = (255, 200, 0)

TIMESTAMP_KEYS = (
    "timestamp",
    "timestamps",
    "data/timestamp",
    "obs/timestamp",
    "observations/timestamp",
)
"""Per-frame times (seconds) a source may carry, tried in turn."""
FPS_ATTRS = ("fps", "frame_rate", "control_freq", "control_frequency")
"""Attributes of a source that give its frame rate (robosuite writes ``control_freq``)."""
MIN_IMAGE_SIDE = 8
"""A per-frame 2-D array (grey or depth, no channel axis) is an image from this side up, so
that rotation and transform matrices are not taken for images."""
MIN_COLOUR_SIDE = 2
"""A per-frame array with a channel axis (1, 3 or 4) is an image from this side up."""
IMAGE_BLOCK_BYTES = 64 << 20
"""Image streams are read and sent in blocks of about this many bytes."""
SKIPPED_PREFIXES = ("next_obs/",)
"""robomimic's ``next_obs`` repeats ``obs`` one frame later: not a camera of its own."""


# -- what one episode shows -------------------------------------------------------------


@dataclass(frozen=True)
class Camera:
    """One image stream of an episode: ``frames`` images read on demand in blocks."""

    name: str
    """The entity name under ``cameras/`` (the key's last part, without ``_image``)."""
    key: str
    """The array's path in the source."""
    frames: int
    layout: str
    """``hwc``, ``chw`` or ``hw``: how the per-frame axes are laid out."""
    dtype: np.dtype[Any]
    read: Callable[[int, int], Array]
    """``read(lo, hi)``: frames ``lo..hi-1`` as stored."""
    frame_bytes: int


@dataclass(frozen=True)
class EpisodeData:
    """Everything the recording of one episode holds."""

    name: str
    labels: LabeledEpisode
    actions: Array
    """(T, d) float64: the actions the labels were computed from (all their columns)."""
    positions: Array | None
    """(T, 3) float64 end-effector positions, or None."""
    times: Array | None
    """(T,) seconds from the episode's first frame, or None."""
    cameras: list[Camera] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    """What the recording leaves out, and why (a warning each)."""

    @property
    def frames(self) -> int:
        return self.labels.frames


def selection_from_keys(keys: dict[str, Any]) -> KeySelection:
    """The selectors of the labels' ``keys`` attribute, for reading the same arrays again.

    A selector that resolved differently across episodes (a list) or never (null) is left
    to the format's defaults, which is what gave it at labeling time. The view shows no
    gripper signal, so none is read (nor its finiteness checked).
    """
    from skip_cli.sources.base import KeySelection

    def one(value: Any) -> str | None:
        return value if isinstance(value, str) else None

    parsed = KeySelection.parse(actions=one(keys.get("actions")), eef=one(keys.get("eef")))
    return replace(parsed, read_gripper=False)


def as_points3d(positions: Array) -> Array:
    """(T, m) positions as (T, 3): the first three columns, zero-padded when m < 3."""
    p = np.asarray(positions, dtype=np.float64).reshape(len(positions), -1)
    if p.shape[1] >= 3:
        return np.ascontiguousarray(p[:, :3])
    out = np.zeros((len(p), 3), dtype=np.float64)
    out[:, : p.shape[1]] = p
    return out


def load_episode(
    labels: Labels,
    which: int,
    source: Source,
    *,
    selection: KeySelection,
    cameras: CameraFinder | None = None,
) -> EpisodeData:
    """The labels of the episode at position ``which`` in ``labels`` and the matching episode
    of ``source`` (found by name). A source without that episode, or with another frame
    count, has changed since labeling: a :class:`SourceError`."""
    ep = labels.episode(which)
    names = source.episodes()
    try:
        position = names.index(ep.name)
    except ValueError:
        raise SourceError(
            "the source has no such episode (it changed since labeling?)",
            file=source.path,
            episode=ep.name,
        ) from None
    notes = []
    try:
        signals = source.read(position, selection)
    except SourceError as e:
        if selection.eef is not None or not selection.read_eef:
            raise
        # The labels read no positions (their keys record no eef): a default eef array
        # that cannot be read only leaves the trajectory out.
        signals = source.read(position, replace(selection, read_eef=False))
        notes.append(f"the trajectory is not shown: {e}")
    if signals.frames != ep.frames:
        raise SourceError(
            f"the source has {signals.frames} frames, the labels {ep.frames} "
            "(it changed since labeling?)",
            file=source.path,
            episode=ep.name,
            key=signals.keys.get("actions"),
        )
    positions = None if signals.positions is None else as_points3d(signals.positions)
    return EpisodeData(
        name=ep.name,
        labels=ep,
        actions=np.asarray(signals.actions, dtype=np.float64),
        positions=positions,
        times=frame_times(source, position, ep.frames),
        cameras=[] if cameras is None else cameras.find(position, ep.name, ep.frames),
        notes=notes,
    )


# -- times ------------------------------------------------------------------------------


def frame_times(source: Source, position: int, frames: int) -> Array | None:
    """Seconds from the first frame: the source's timestamps where it has a usable array
    of them (float, one per frame, finite, non-decreasing), else the format's own clock
    (MCAP log times), else ``frame / fps`` where the source records a frame rate, else
    None."""

    def usable(t: Array) -> bool:
        return bool(np.isfinite(t).all()) and not (np.diff(t) < 0).any()

    for key in TIMESTAMP_KEYS:
        try:
            if not source.has(position, key):
                continue
            raw = source.read_array(position, key)
        except SourceError:
            continue
        if raw is None:
            continue
        t = np.asarray(raw)
        if t.dtype.kind != "f" or t.size != frames or (t.ndim == 2 and t.shape[1] != 1):
            continue
        t = t.reshape(-1).astype(np.float64)
        if not usable(t):
            continue
        since_start: Array = t - t[0]
        return since_start
    try:
        own = source.frame_times(position)
    except SourceError:
        own = None
    if own is not None and own.size == frames and usable(own):
        return own
    fps = source_fps(source)
    if fps is not None:
        return np.arange(frames, dtype=np.float64) / fps
    return None


def _fps_from_attrs(attrs: Any) -> float | None:
    for name in FPS_ATTRS:
        if name in attrs:
            try:
                value = float(np.asarray(attrs[name]).reshape(-1)[0])
            except (TypeError, ValueError, IndexError):
                continue
            if np.isfinite(value) and value > 0:
                return value
    env_args = attrs.get("env_args") if hasattr(attrs, "get") else None
    if env_args is not None:
        # robomimic: data.attrs["env_args"] is JSON with env_kwargs.control_freq.
        try:
            parsed = json.loads(env_args if isinstance(env_args, str) else bytes(env_args))
            kwargs = parsed.get("env_kwargs", {}) if isinstance(parsed, dict) else {}
            return _fps_from_attrs(kwargs) if isinstance(kwargs, dict) else None
        except (TypeError, ValueError):
            return None
    return None


def source_fps(source: Source) -> float | None:
    """The frame rate a source records in its attributes (HDF5 file or ``data`` group,
    zarr root), or None."""
    path = source.path
    try:
        if source.format == "hdf5":
            import h5py

            with h5py.File(path, "r") as f:
                data = f.get("data")
                for attrs in (f.attrs, data.attrs if data is not None else {}):
                    found = _fps_from_attrs(dict(attrs))
                    if found is not None:
                        return found
        elif source.format == "zarr":
            with _zarr_root(path) as root:
                return _fps_from_attrs(dict(root.attrs))
    except (KeyError, ValueError, *H5_ERRORS):  # a damaged file: no fps
        return None
    return None


# -- cameras ----------------------------------------------------------------------------


def image_layout(shape: Sequence[int]) -> str | None:
    """How one frame of an array is laid out as an image (``hwc``, ``chw``, ``hw``), or
    None when it is not an image."""
    if len(shape) == 2:
        h, w = shape
        return "hw" if min(h, w) >= MIN_IMAGE_SIDE else None
    if len(shape) == 3:
        if shape[2] in (1, 3, 4) and min(shape[0], shape[1]) >= MIN_COLOUR_SIDE:
            return "hwc"
        if shape[0] in (1, 3, 4) and min(shape[1], shape[2]) >= MIN_COLOUR_SIDE:
            return "chw"
    return None


def camera_name(key: str) -> str:
    """``obs/agentview_image`` -> ``agentview``, ``observations/images/top`` -> ``top``."""
    last = key.strip("/").rsplit("/", 1)[-1]
    stem = re.sub(r"_image$", "", last)
    return stem or last


def _cameras(
    found: list[tuple[str, tuple[int, ...], np.dtype[Any], Callable[[int, int], Array]]],
    frames: int,
) -> list[Camera]:
    out: list[Camera] = []
    names: dict[str, int] = {}
    for key, shape, dtype, read in found:
        layout = image_layout(shape)
        if layout is None or dtype.kind not in "uif":
            continue
        name = camera_name(key)
        names[name] = names.get(name, 0) + 1
        frame_bytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        out.append(Camera(name, key, frames, layout, dtype, read, frame_bytes))
    # Two streams with one short name keep their whole keys, so neither hides the other.
    return [
        c
        if names[c.name] == 1
        else Camera(c.key.strip("/"), c.key, c.frames, c.layout, c.dtype, c.read, c.frame_bytes)
        for c in out
    ]


class CameraFinder:
    """Finds the image streams of a source's episodes by opening the source's files
    directly: the :class:`~skip_cli.sources.base.Source` readers do not read arrays of rank
    above 2 (they return an empty placeholder). Knows robomimic HDF5 (``data/<ep>/...``),
    ACT (``observations/images/<cam>`` in each episode file) and zarr (``data/<key>``
    arrays of rank 3 or more, split at ``meta/episode_ends``). Other formats have none."""

    def __init__(self, source: Source) -> None:
        self.source = source
        self._handles: list[Any] = []
        self._hdf5_files: dict[Path, Any] = {}
        self._zarr_root: Any = None

    def find(self, position: int, name: str, frames: int) -> list[Camera]:
        """The image streams of episode ``name`` (at ``position`` in the source); reading
        one fails as one :class:`SourceError` naming the file, the episode and the key (a
        damaged image chunk is found only here: skip-annotate never reads images)."""
        try:
            found = self._find(position, name, frames)
        except (KeyError, *H5_ERRORS) as e:  # a damaged HDF5 file
            raise SourceError(
                f"cannot list the image streams: {first_line(e)}",
                file=self.source.path,
                episode=name,
            ) from None
        return [
            replace(c, read=_read_or_fail(c.read, self.source.path, name, c.key)) for c in found
        ]

    def _find(self, position: int, name: str, frames: int) -> list[Camera]:
        fmt = self.source.format
        if fmt == "hdf5":
            return _cameras(self._hdf5(Path(self.source.path), f"data/{name}", frames), frames)
        if fmt == "act":
            path = Path(self.source.path)
            file = path / f"{name}.hdf5" if path.is_dir() else path
            return _cameras(self._hdf5(file, "", frames), frames)
        if fmt == "zarr":
            return _cameras(self._zarr(position, frames), frames)
        return []

    def _hdf5(
        self, file: Path, group_path: str, frames: int
    ) -> list[tuple[str, tuple[int, ...], np.dtype[Any], Callable[[int, int], Array]]]:
        import h5py

        f = self._hdf5_files.get(file)
        if f is None:
            # One handle per file, kept until close(): the streams read from it lazily.
            f = self._hdf5_files[file] = h5py.File(file, "r")
            self._handles.append(f)
        group = f[group_path] if group_path else f
        found: list[tuple[str, tuple[int, ...], np.dtype[Any], Callable[[int, int], Array]]] = []

        def visit(key: str, obj: Any) -> None:
            if not isinstance(obj, h5py.Dataset) or key.startswith(SKIPPED_PREFIXES):
                return
            if obj.ndim >= 3 and obj.shape[0] == frames:

                def read(lo: int, hi: int, ds: Any = obj) -> Array:
                    return np.asarray(ds[lo:hi])

                found.append((key, tuple(obj.shape[1:]), np.dtype(obj.dtype), read))

        group.visititems(visit)
        return sorted(found, key=lambda item: item[0])

    def _zarr(
        self, position: int, frames: int
    ) -> list[tuple[str, tuple[int, ...], np.dtype[Any], Callable[[int, int], Array]]]:
        import zarr

        span = getattr(self.source, "span", None)
        if span is None:
            return []
        start, stop = span(position)
        if stop - start != frames:
            return []
        if self._zarr_root is None:
            self._zarr_root = _open_zarr_root(self.source.path, self._handles)
        data = self._zarr_root.get("data")
        if data is None:
            return []
        found: list[tuple[str, tuple[int, ...], np.dtype[Any], Callable[[int, int], Array]]] = []
        for key, node in sorted(data.members(max_depth=None)):
            if not isinstance(node, zarr.Array) or node.ndim < 3 or node.shape[0] < stop:
                continue
            if not isinstance(node.dtype, np.dtype):
                continue

            def read(lo: int, hi: int, arr: Any = node, base: int = start) -> Array:
                return np.asarray(arr[base + lo : base + hi])

            found.append((f"data/{key}", tuple(node.shape[1:]), node.dtype, read))
        return found

    def close(self) -> None:
        for handle in self._handles:
            handle.close()
        self._handles = []
        self._hdf5_files = {}
        self._zarr_root = None

    def __enter__(self) -> CameraFinder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _read_or_fail(
    read: Callable[[int, int], Array], file: str, episode: str, key: str
) -> Callable[[int, int], Array]:
    def guarded(lo: int, hi: int) -> Array:
        try:
            return read(lo, hi)
        except Exception as e:  # h5py's filter errors, zarr's and numcodecs' decode errors
            raise SourceError(
                f"cannot read the images: {first_line(e)}", file=file, episode=episode, key=key
            ) from None

    return guarded


def _open_zarr_root(path: str | Path, handles: list[Any]) -> Any:
    """The root group of a zarr store: a folder, a zip file or an fsspec URL (zarr opens
    that itself)."""
    import zarr

    from skip_cli.sources.remote import is_url

    if not is_url(path) and Path(path).is_file():
        store = zarr.storage.ZipStore(str(path), mode="r")
        handles.append(store)
        return zarr.open_group(store, mode="r")
    return zarr.open_group(str(path), mode="r")


@contextmanager
def _zarr_root(path: str | Path) -> Iterator[Any]:
    handles: list[Any] = []
    try:
        yield _open_zarr_root(path, handles)
    finally:
        for h in handles:
            h.close()


def to_display(block: Array, layout: str, *, scale: float | None) -> tuple[str, Array]:
    """A block of stored frames as ``(kind, (n, H, W[, C]) array)`` for Rerun: ``rgb``,
    ``rgba`` or ``l`` as uint8 images, or ``depth`` (one float or uint16 channel).
    ``scale`` multiplies float colour images (255 for values in [0, 1], 1 for 0..255)."""
    if layout == "chw":
        block = np.moveaxis(block, 1, -1)
    if layout == "hw":
        block = block[..., None]
    channels = block.shape[-1]
    if channels == 1 and block.dtype.kind == "f":
        return "depth", np.ascontiguousarray(block[..., 0], dtype=np.float32)
    if channels == 1 and block.dtype.kind in "ui" and block.dtype.itemsize > 1:
        return "depth", np.ascontiguousarray(block[..., 0].astype(np.uint16))
    if block.dtype.kind == "f":
        pixels = np.clip(np.nan_to_num(block) * (scale or 1.0), 0, 255).astype(np.uint8)
    elif block.dtype.itemsize > 1:
        pixels = np.clip(block.astype(np.int64) >> (8 * (block.dtype.itemsize - 1)), 0, 255)
        pixels = pixels.astype(np.uint8)
    else:
        pixels = block.astype(np.uint8, copy=False)
    kind = {1: "l", 3: "rgb", 4: "rgba"}[channels]
    pixels = pixels[..., 0] if channels == 1 else pixels
    return kind, np.ascontiguousarray(pixels)


# -- the recording ----------------------------------------------------------------------


def path_runs(key: Array) -> list[tuple[int, int, bool]]:
    """Maximal runs ``(start, stop, is_key)`` of ``key`` (``stop`` exclusive)."""
    k = np.asarray(key, dtype=bool)
    if k.size == 0:
        return []
    edges = np.flatnonzero(k[1:] != k[:-1]) + 1
    starts = np.concatenate([[0], edges])
    stops = np.concatenate([edges, [k.size]])
    return [(int(a), int(b), bool(k[a])) for a, b in zip(starts, stops, strict=True)]


def skip_targets(t_star: Array, frames: int) -> Array:
    """``t_star`` clipped into the episode: the last frame's target (T) is the last frame."""
    return np.clip(np.asarray(t_star, dtype=np.int64), 0, frames - 1)


def _extent(points: Array) -> float:
    span = float(np.max(np.ptp(points, axis=0))) if len(points) else 0.0
    return span if span > 0 else 1.0


def log_episode(rec: rr.RecordingStream, ep: EpisodeData) -> None:
    """Send one episode to ``rec`` (see the module docstring for what goes where)."""
    import rerun as rr

    frames = ep.frames
    lab = ep.labels
    rec.send_recording_name(ep.name)

    def indexes(lo: int = 0, hi: int = frames) -> list[rr.TimeColumn]:
        out = [rr.TimeColumn(FRAME_TIMELINE, sequence=np.arange(lo, hi, dtype=np.int64))]
        if ep.times is not None:
            out.append(rr.TimeColumn(TIME_TIMELINE, duration=ep.times[lo:hi]))
        return out

    def series(
        path: str, values: Array, name: str, colour: tuple[int, int, int], width: float
    ) -> None:
        rec.log(path, rr.SeriesLines(colors=[colour], names=[name], widths=[width]), static=True)
        rec.send_columns(
            path,
            indexes=indexes(),
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
        )

    series(f"{SIGNALS}/ratio", lab.ratio, "high-frequency ratio r", RATIO_COLOUR, 1.5)
    if np.isfinite(lab.threshold):
        series(
            f"{SIGNALS}/threshold",
            np.full(frames, lab.threshold),
            "threshold tau",
            THRESHOLD_COLOUR,
            1.0,
        )
    series(f"{SIGNALS}/bend", lab.bend, "bend score b", BEND_COLOUR, 1.5)
    series(f"{SIGNALS}/key", lab.key.astype(np.float64), "key (1) / skip (0)", KEY_COLOUR, 3.0)
    series(f"{SIGNALS}/keyframe", lab.keyframe.astype(np.float64), "keyframe", KEYFRAME_COLOUR, 1.0)

    for col in range(ep.actions.shape[1]):
        colour = _palette(col)
        series(f"{ACTIONS}/{col}", ep.actions[:, col], f"a[{col}]", colour, 1.5)

    if ep.positions is not None:
        _log_world(rec, ep, indexes())

    for cam in ep.cameras:
        _log_camera(rec, cam, indexes)


def _log_world(rec: rr.RecordingStream, ep: EpisodeData, index: list[rr.TimeColumn]) -> None:
    import rerun as rr

    assert ep.positions is not None
    p = ep.positions
    frames = ep.frames
    lab = ep.labels
    size = _extent(p)
    strips: list[Array] = []
    colours: list[tuple[int, int, int]] = []
    labels: list[str] = []
    for lo, hi, is_key in path_runs(lab.key):
        # Each run ends at the next run's first point, so the path has no gaps.
        strips.append(p[lo : min(hi + 1, frames)])
        colours.append(KEY_COLOUR if is_key else SKIP_COLOUR)
        labels.append("key" if is_key else "skip")
    rec.log(
        f"{EEF}/path",
        rr.LineStrips3D(
            strips, colors=colours, radii=[0.003 * size], labels=labels, show_labels=False
        ),
        static=True,
    )
    keyframes = p[np.asarray(lab.keyframe, dtype=bool)]
    rec.log(
        f"{EEF}/keyframes",
        rr.Points3D(keyframes, colors=[KEYFRAME_COLOUR], radii=[0.012 * size]),
        static=True,
    )
    rec.log(
        f"{EEF}/position",
        rr.Points3D.from_fields(colors=[POSITION_COLOUR], radii=[0.018 * size]),
        static=True,
    )
    rec.send_columns(f"{EEF}/position", indexes=index, columns=rr.Points3D.columns(positions=p))
    target = skip_targets(lab.t_star, frames)
    skipping = ~np.asarray(lab.key, dtype=bool) & (np.asarray(lab.next_key_start) >= 0)
    arrow_colours = np.where(skipping[:, None], SKIP_COLOUR, KEY_COLOUR).astype(np.uint8)
    rec.log(f"{EEF}/skip_target", rr.Arrows3D.from_fields(radii=[0.006 * size]), static=True)
    rec.send_columns(
        f"{EEF}/skip_target",
        indexes=index,
        columns=rr.Arrows3D.columns(origins=p, vectors=p[target] - p, colors=arrow_colours),
    )


def _log_camera(
    rec: rr.RecordingStream, cam: Camera, indexes: Callable[[int, int], list[rr.TimeColumn]]
) -> None:
    import rerun as rr

    path = f"{CAMERAS}/{rr.escape_entity_path_part(cam.name)}"
    step = max(1, IMAGE_BLOCK_BYTES // max(cam.frame_bytes, 1))
    scale: float | None = None
    fmt_sent = False
    for lo in range(0, cam.frames, step):
        hi = min(cam.frames, lo + step)
        block = cam.read(lo, hi)
        if scale is None and block.dtype.kind == "f":
            # Float colour images hold either [0, 1] or 0..255 values: judged once per stream.
            scale = 255.0 if float(np.nanmax(block, initial=0.0)) <= 1.0 else 1.0
        kind, pixels = to_display(block, cam.layout, scale=scale)
        height, width = int(pixels.shape[1]), int(pixels.shape[2])
        if kind == "depth":
            if not fmt_sent:
                datatype: Literal["F32", "U16"] = "F32" if pixels.dtype == np.float32 else "U16"
                fmt = rr.components.ImageFormat(
                    width=width, height=height, channel_datatype=datatype
                )
                rec.log(path, rr.DepthImage.from_fields(format=fmt, meter=1.0), static=True)
            columns = rr.DepthImage.columns(buffer=pixels.view(np.uint8).reshape(hi - lo, -1))
        else:
            if not fmt_sent:
                model = _COLOUR_MODELS[kind]
                fmt = rr.components.ImageFormat(
                    width=width, height=height, color_model=model, channel_datatype="U8"
                )
                rec.log(path, rr.Image.from_fields(format=fmt), static=True)
            columns = rr.Image.columns(buffer=pixels.reshape(hi - lo, -1))
        fmt_sent = True
        rec.send_columns(path, indexes=indexes(lo, hi), columns=columns)


_COLOUR_MODELS: dict[str, Literal["L", "RGB", "RGBA"]] = {"l": "L", "rgb": "RGB", "rgba": "RGBA"}

_PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)


def _palette(i: int) -> tuple[int, int, int]:
    return _PALETTE[i % len(_PALETTE)]


# -- the blueprint ----------------------------------------------------------------------


def make_blueprint(*, positions: bool, cameras: Sequence[str]) -> rrb.Blueprint:
    """The layout: a 3D view of the end-effector (only with ``positions``) beside the
    cameras, above two time series views of the signals, both with the 0/1 ``key`` series
    so that the key segments show (the spectral ratio, its threshold and the keyframes in
    one, the bend score, on its own scale, in the other), and one of the actions."""
    import rerun as rr
    import rerun.blueprint as rrb

    top: list[rrb.Container | rrb.View] = []
    if positions:
        top.append(rrb.Spatial3DView(origin=f"/{WORLD}", name="end-effector: key and skip"))
    views = [
        rrb.Spatial2DView(origin=f"/{CAMERAS}/{rr.escape_entity_path_part(c)}", name=c)
        for c in cameras
    ]
    if len(views) == 1:
        top.append(views[0])
    elif views:
        top.append(rrb.Grid(*views, name="cameras"))
    rows: list[rrb.Container | rrb.View] = []
    shares: list[float] = []
    if top:
        rows.append(rrb.Horizontal(*top) if len(top) > 1 else top[0])
        shares.append(3.0)
    legend = rrb.PlotLegend(corner="LeftTop", visible=True)
    rows.append(
        rrb.TimeSeriesView(
            origin=f"/{SIGNALS}",
            contents=["+ $origin/**", f"- /{SIGNALS}/bend"],
            name="key segments: ratio, threshold, key, keyframe",
            plot_legend=legend,
        )
    )
    rows.append(
        rrb.TimeSeriesView(
            origin=f"/{SIGNALS}",
            contents=[f"+ /{SIGNALS}/bend", f"+ /{SIGNALS}/key"],
            name="bend score and key",
            plot_legend=legend,
        )
    )
    rows.append(rrb.TimeSeriesView(origin=f"/{ACTIONS}", name="actions", plot_legend=legend))
    shares.extend([2.0, 1.2, 1.5])
    return rrb.Blueprint(
        rrb.Vertical(*rows, row_shares=shares),
        rrb.TimePanel(timeline=FRAME_TIMELINE, state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False,
    )


def blueprint_for(episodes: Sequence[EpisodeData]) -> rrb.Blueprint:
    """One blueprint for every recording of the run (they share an application id): a 3D
    view where any episode has positions, a view per camera name any episode carries."""
    cams: list[str] = []
    for ep in episodes:
        for cam in ep.cameras:
            if cam.name not in cams:
                cams.append(cam.name)
    return make_blueprint(positions=any(ep.positions is not None for ep in episodes), cameras=cams)


def new_recording() -> rr.RecordingStream:
    """A fresh recording of the ``skip-view`` application (one per episode)."""
    import uuid

    import rerun as rr

    return rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(), send_properties=True)


# -- the labels' source -----------------------------------------------------------------


def has_display() -> bool:
    """True where a native window can open: macOS and Windows, or X11 / Wayland set."""
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def grpc_url(addr: str) -> str:
    """``--connect`` as a Rerun gRPC URL: a full ``rerun+http://...`` URL as is,
    ``host:port`` or a bare port on localhost as ``rerun+http://host:port/proxy``."""
    text = addr.strip()
    if "://" in text:
        return text
    if text.isdigit():
        text = f"127.0.0.1:{text}"
    return f"rerun+http://{text.removesuffix('/').removesuffix('/proxy')}/proxy"


__all__ = [
    "APPLICATION_ID",
    "Camera",
    "CameraFinder",
    "EpisodeData",
    "as_points3d",
    "blueprint_for",
    "camera_name",
    "frame_times",
    "grpc_url",
    "has_display",
    "image_layout",
    "load_episode",
    "log_episode",
    "make_blueprint",
    "new_recording",
    "path_runs",
    "selection_from_keys",
    "skip_targets",
    "source_fps",
    "to_display",
]
