"""skip-view (issue 5): the recording written with ``--save`` and read back with Rerun's own
reader, its blueprint, the other outputs (``--connect``, ``--web``), the error cases of SPEC
section 6, and a screenshot of the native viewer where Xvfb can run one."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import zarr
from typer.testing import CliRunner, Result

from fixtures.make_fixtures import ROBOMIMIC_DEMOS, make_fixtures
from skip_cli import labels as labels_mod
from skip_cli.commands.annotate import app as annotate_app
from skip_cli.commands.view import app as view_app
from tests.conftest import REPO

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

import skip_cli.view as view  # noqa: E402

SIGNAL_PATHS = [f"/signals/{name}" for name in view.SIGNAL_NAMES]
WORLD_PATHS = [
    "/world/eef/path",
    "/world/eef/position",
    "/world/eef/skip_target",
    "/world/eef/keyframes",
]
CAMERA_FRAMES = (40, 36)
CAMERA_HZ = 10.0


# -- helpers ----------------------------------------------------------------------------


def annotate(source: Path | str, out: Path, *extra: object) -> Path:
    args = [str(source), "--out", str(out), "--quiet", "--workers", "1", *map(str, extra)]
    result = CliRunner().invoke(annotate_app, args)
    assert result.exit_code == 0, result.output + result.stderr
    return out


def skip_view(*args: object) -> Result:
    return CliRunner().invoke(view_app, [str(a) for a in args])


def ok(*args: object) -> Result:
    result = skip_view(*args)
    assert result.exit_code == 0, result.output + result.stderr
    return result


def refused(*args: object, says: str) -> str:
    """Run skip-view expecting exit 2 with one error line that contains ``says``."""
    result = skip_view(*args)
    assert result.exit_code == 2, result.output + result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("skip-view: error: "), lines
    assert says in lines[0], lines[0]
    return lines[0]


@dataclass
class Recording:
    """One recording of a ``.rrd``, read back with ``rerun.chunk``."""

    name: str
    entities: list[str]
    chunks: list[Any] = field(default_factory=list)
    timelines: set[str] = field(default_factory=set)

    def batches(self, entity: str, *, static: bool) -> list[Any]:
        return [
            c.to_record_batch()
            for c in self.chunks
            if c.entity_path == entity and c.is_static == static
        ]

    def temporal(self, entity: str, component: str) -> tuple[np.ndarray, list[Any]]:
        """The ``frame`` index and the values of one component, sorted by frame."""
        frames: list[int] = []
        values: list[Any] = []
        for rb in self.batches(entity, static=False):
            if component not in rb.schema.names:
                continue
            frames.extend(rb.column("frame").to_pylist())
            values.extend(rb.column(component).to_pylist())
        order = np.argsort(frames, kind="stable")
        return np.asarray(frames)[order], [values[i] for i in order]

    def scalars(self, entity: str) -> tuple[np.ndarray, np.ndarray]:
        frames, values = self.temporal(entity, "Scalars:scalars")
        return frames, np.array([v[0] for v in values], dtype=np.float64)

    def static(self, entity: str, component: str) -> list[Any]:
        for rb in self.batches(entity, static=True):
            if component in rb.schema.names:
                return list(rb.column(component).to_pylist()[-1])
        raise AssertionError(f"no static {component} on {entity}")


def recordings(path: Path, *, footer: bool = True) -> dict[str, Recording]:
    """Every recording in the file by its name (the episode)."""
    reader = RrdReader(path)
    out: dict[str, Recording] = {}
    for entry in reader.recordings():
        if footer:
            store = reader.store(store=entry)
            chunks = store.stream().to_chunks()
            entities = list(store.schema().entity_paths())
        else:
            chunks = reader.stream(store=entry).to_chunks()
            entities = sorted({c.entity_path for c in chunks if c.entity_path != "/__properties"})
        name = None
        timelines: set[str] = set()
        for c in chunks:
            timelines.update(c.timeline_names)
            rb = c.to_record_batch()
            if c.entity_path == "/__properties" and "RecordingInfo:name" in rb.schema.names:
                name = rb.column("RecordingInfo:name").to_pylist()[-1][0]
        assert name is not None, "every recording is named after its episode"
        out[name] = Recording(name, entities, chunks, timelines)
    return out


def time_axis(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The ``frame`` and ``time`` (seconds) of the one recording's ratio series."""
    (rec,) = recordings(path).values()
    assert rec.timelines == {"frame", "time"}
    rb = rec.batches("/signals/ratio", static=False)[0]
    seconds = rb.column("time").to_numpy().astype("timedelta64[ns]").astype(np.float64) / 1e9
    return np.asarray(rb.column("frame").to_pylist()), seconds


def blueprint_views(path: Path) -> list[tuple[str, str]]:
    """``(class identifier, space origin)`` of every view in the saved blueprint store."""
    reader = RrdReader(path)
    blueprints = reader.blueprints()
    assert len(blueprints) == 1
    found: dict[str, dict[str, str]] = {}
    for c in reader.store(store=blueprints[0]).stream().to_chunks():
        rb = c.to_record_batch()
        for column, what in (
            ("ViewBlueprint:class_identifier", "class"),
            ("ViewBlueprint:space_origin", "origin"),
        ):
            if column in rb.schema.names:
                found.setdefault(c.entity_path, {})[what] = rb.column(column).to_pylist()[-1][0]
    return sorted((v["class"], v.get("origin", "")) for v in found.values() if "class" in v)


def make_camera_zarr(path: Path) -> Path:
    """A Diffusion Policy style zarr with what the shared fixtures lack: float 0..255 colour
    images (``data/img``, as PushT stores them), a 16-bit depth stream, and timestamps."""
    rng = np.random.default_rng(5)
    n = sum(CAMERA_FRAMES)
    t = np.linspace(0.0, 1.0, n)
    action = np.stack([np.sin(6 * t), np.cos(4 * t)], axis=1) * 100 + rng.normal(0, 2, (n, 2))
    stamps = np.concatenate(
        [1.7e9 + 30.0 * e + np.arange(f) / CAMERA_HZ for e, f in enumerate(CAMERA_FRAMES)]
    )
    root = zarr.open_group(str(path), mode="w", zarr_format=3)
    arrays = {
        "data/action": action.astype(np.float32),
        "data/img": rng.uniform(0, 255, (n, 16, 16, 3)).astype(np.float32),
        "data/depth": rng.integers(0, 4000, (n, 12, 12), dtype=np.uint16),
        "data/timestamp": stamps,
        "meta/episode_ends": np.cumsum(CAMERA_FRAMES).astype(np.int64),
    }
    for key, value in arrays.items():
        root.create_array(key, data=value, chunks=(32, *value.shape[1:]))
    return path


# -- fixtures ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return make_fixtures(tmp_path_factory.mktemp("fixtures"))


@pytest.fixture(scope="module")
def robomimic_labels(fx: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    return annotate(fx["robomimic"], tmp_path_factory.mktemp("labels") / "labels.zarr")


@pytest.fixture(scope="module")
def demo_10(robomimic_labels: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rrd") / "demo_10.rrd"
    ok("demo_10", "--labels", robomimic_labels, "--save", out)
    return out


@pytest.fixture(scope="module")
def camera_zarr(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    src = make_camera_zarr(tmp_path_factory.mktemp("cam") / "cam.zarr")
    return src, annotate(src, src.parent / "labels.zarr")


@pytest.fixture()
def own_copy(fx: dict[str, Path], tmp_path: Path) -> tuple[Path, Path]:
    """A private copy of the robomimic fixture and its labels, free to change or delete."""
    src = tmp_path / "data" / "robomimic.hdf5"
    src.parent.mkdir()
    shutil.copy(fx["robomimic"], src)
    return src, annotate(src, tmp_path / "labels.zarr")


def robomimic_positions(fx: dict[str, Path], name: str) -> np.ndarray:
    with h5py.File(fx["robomimic"], "r") as f:
        return np.asarray(f[f"data/{name}/obs/robot0_eef_pos"][()], dtype=np.float64)


# -- the recording ----------------------------------------------------------------------


def test_labels_of_a_url_source_are_viewed_from_it(fx: dict[str, Path], tmp_path: Path) -> None:
    """skip-annotate records a ``file://`` source as the URL it was given; skip-view opens
    that URL (and one given with --source), rather than a path ``Path`` folds it into."""
    url = fx["pusht_v2"].resolve().as_uri()
    store = annotate(url, tmp_path / "url.labels.zarr")
    assert labels_mod.open(store).source["path"] == url
    ok("0", "--labels", store, "--save", tmp_path / "a.rrd")
    ok("0", "--labels", store, "--source", url, "--save", tmp_path / "b.rrd")
    assert set(recordings(tmp_path / "a.rrd")) == set(recordings(tmp_path / "b.rrd"))
    refused("0", "--labels", store, "--source", f"{url}-moved", "--save", tmp_path / "c.rrd",
            says="is gone")  # fmt: skip
    assert not (tmp_path / "c.rrd").exists()


def test_signals_the_labels_did_not_read_do_not_stop_the_view(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """A labeler that reads no gripper or eef accepts a NaN in them (SPEC section 6); the
    view shows no gripper, and an eef it cannot read leaves out the trajectory, saying so."""
    umi = shutil.copytree(fx["umi_v3"], tmp_path / "umi_v3.zarr")
    width = zarr.open_array(str(umi / "data" / "robot0_gripper_width"), mode="r+")
    width[10, 0] = np.nan
    ok("--all", "--labels", annotate(umi, tmp_path / "umi.zarr", "--labeler", "velocity"),
       "--save", tmp_path / "umi.rrd")  # fmt: skip
    src = tmp_path / "robomimic.hdf5"
    shutil.copy(fx["robomimic"], src)
    with h5py.File(src, "r+") as f:
        f["data/demo_0/obs/robot0_eef_pos"][5, 1] = np.nan
    lab = annotate(src, tmp_path / "rm.zarr", "--labeler", "velocity")
    out = tmp_path / "rm.rrd"
    result = ok("demo_0", "demo_1", "--labels", lab, "--save", out)
    (line,) = [x for x in result.stderr.splitlines() if "warning" in x]
    assert line.startswith("skip-view: warning: the trajectory is not shown: "), line
    assert "episode demo_0" in line and "obs/robot0_eef_pos" in line, line
    recs = recordings(out)
    assert "/world/eef/path" not in recs["demo_0"].entities
    assert "/world/eef/path" in recs["demo_1"].entities
    # Labels that read the positions were refused for the NaN: nothing to view there.
    refused_line = CliRunner().invoke(annotate_app, [str(src), "--out", str(tmp_path / "m.zarr")])
    assert refused_line.exit_code == 2
    assert "obs/robot0_eef_pos" in refused_line.stderr and "non-finite" in refused_line.stderr


def test_save_holds_the_issue_entity_paths(demo_10: Path) -> None:
    (rec,) = recordings(demo_10).values()
    assert rec.name == "demo_10"
    want = SIGNAL_PATHS + WORLD_PATHS + [f"/actions/{i}" for i in range(7)]
    assert set(want) <= set(rec.entities), sorted(set(want) - set(rec.entities))
    assert "/cameras/agentview" in rec.entities
    assert rec.timelines == {"frame"}, "the fixture records neither timestamps nor an fps"


def test_frame_count_and_key_equal_the_labels(demo_10: Path, robomimic_labels: Path) -> None:
    ep = labels_mod.open(robomimic_labels).episode("demo_10")
    (rec,) = recordings(demo_10).values()
    assert ep.frames == dict(ROBOMIMIC_DEMOS)["demo_10"]
    for path in SIGNAL_PATHS:
        frames, _ = rec.scalars(path)
        np.testing.assert_array_equal(frames, np.arange(ep.frames), err_msg=path)
    _, key = rec.scalars("/signals/key")
    np.testing.assert_array_equal(key, ep.key.astype(np.float64))
    assert 0 < key.sum() < ep.frames, "demo_10 has key and skip frames"
    _, ratio = rec.scalars("/signals/ratio")
    np.testing.assert_allclose(ratio, ep.ratio, rtol=0, atol=0)
    _, bend = rec.scalars("/signals/bend")
    np.testing.assert_allclose(bend, ep.bend, rtol=0, atol=0)
    _, keyframe = rec.scalars("/signals/keyframe")
    np.testing.assert_array_equal(keyframe, ep.keyframe.astype(np.float64))
    _, threshold = rec.scalars("/signals/threshold")
    np.testing.assert_allclose(threshold, np.full(ep.frames, ep.threshold))


def test_actions_are_the_source_columns(demo_10: Path, fx: dict[str, Path]) -> None:
    with h5py.File(fx["robomimic"], "r") as f:
        actions = f["data/demo_10/actions"][()]
    (rec,) = recordings(demo_10).values()
    for col in range(actions.shape[1]):
        frames, values = rec.scalars(f"/actions/{col}")
        np.testing.assert_array_equal(frames, np.arange(len(actions)))
        np.testing.assert_allclose(values, actions[:, col], err_msg=f"actions/{col}")
    assert f"/actions/{actions.shape[1]}" not in rec.entities


def test_world_follows_the_eef_and_points_at_t_star(
    demo_10: Path, fx: dict[str, Path], robomimic_labels: Path
) -> None:
    ep = labels_mod.open(robomimic_labels).episode("demo_10")
    p = robomimic_positions(fx, "demo_10")
    (rec,) = recordings(demo_10).values()
    frames, position = rec.temporal("/world/eef/position", "Points3D:positions")
    np.testing.assert_array_equal(frames, np.arange(ep.frames))
    np.testing.assert_allclose(np.array([v[0] for v in position]), p, rtol=1e-6)
    _, origins = rec.temporal("/world/eef/skip_target", "Arrows3D:origins")
    _, vectors = rec.temporal("/world/eef/skip_target", "Arrows3D:vectors")
    target = np.minimum(ep.t_star, ep.frames - 1)
    np.testing.assert_allclose(np.array([v[0] for v in origins]), p, rtol=1e-6)
    tips = np.array([v[0] for v in origins]) + np.array([v[0] for v in vectors])
    np.testing.assert_allclose(tips, p[target], atol=1e-6)
    skipping = ~ep.key & (ep.next_key_start >= 0)
    jumps = target[skipping] - np.flatnonzero(skipping)
    assert skipping.any() and (jumps >= 1).all() and jumps.max() > 10, "skip arrows jump ahead"
    keyframes = np.array(rec.static("/world/eef/keyframes", "Points3D:positions"))
    np.testing.assert_allclose(keyframes, p[ep.keyframe], rtol=1e-6)


def test_path_has_key_and_skip_runs_in_two_colours(
    demo_10: Path, fx: dict[str, Path], robomimic_labels: Path
) -> None:
    ep = labels_mod.open(robomimic_labels).episode("demo_10")
    p = robomimic_positions(fx, "demo_10")
    (rec,) = recordings(demo_10).values()
    strips = [np.array(s) for s in rec.static("/world/eef/path", "LineStrips3D:strips")]
    colours = rec.static("/world/eef/path", "LineStrips3D:colors")
    runs = view.path_runs(ep.key)
    assert len(strips) == len(runs) == len(colours) > 2
    for (lo, hi, is_key), strip, colour in zip(runs, strips, colours, strict=True):
        np.testing.assert_allclose(strip, p[lo : min(hi + 1, ep.frames)], rtol=1e-6)
        assert bool(ep.key[lo]) is is_key
        want = view.KEY_COLOUR if is_key else view.SKIP_COLOUR
        assert colour >> 8 == (want[0] << 16) | (want[1] << 8) | want[2]
    assert len({c for c in colours}) == 2


def test_cameras_carry_the_source_images(demo_10: Path, fx: dict[str, Path]) -> None:
    with h5py.File(fx["robomimic"], "r") as f:
        images = f["data/demo_10/obs/agentview_image"][()]
    (rec,) = recordings(demo_10).values()
    frames, buffers = rec.temporal("/cameras/agentview", "Image:buffer")
    np.testing.assert_array_equal(frames, np.arange(len(images)))
    np.testing.assert_array_equal(np.array(buffers[7][0], dtype=np.uint8), images[7].reshape(-1))
    assert not any(e.startswith("/cameras/") and "next_obs" in e for e in rec.entities)


def test_blueprint_has_time_series_3d_and_camera_views(demo_10: Path) -> None:
    views = blueprint_views(demo_10)
    assert ("3D", "/world") in views
    assert ("2D", "/cameras/agentview") in views
    assert ("TimeSeries", "/signals") in views
    assert ("TimeSeries", "/actions") in views


def test_episode_without_positions_has_no_world_and_no_3d_view(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    lab = annotate(fx["pusht_v2"], tmp_path / "labels.zarr")
    out = tmp_path / "pusht.rrd"
    ok("episode_1", "--labels", lab, "--save", out)
    (rec,) = recordings(out).values()
    assert rec.name == "episode_1"
    assert not [e for e in rec.entities if e.startswith("/world")]
    assert not [e for e in rec.entities if e.startswith("/cameras")]
    assert {"/actions/0", "/actions/1", "/signals/key"} <= set(rec.entities)
    frames, key = rec.scalars("/signals/key")
    ep = labels_mod.open(lab).episode(1)
    assert len(frames) == ep.frames
    np.testing.assert_array_equal(key, ep.key)
    views = blueprint_views(out)
    assert ("TimeSeries", "/signals") in views
    assert not [v for v in views if v[0] == "3D"]


def test_an_image_chunk_that_does_not_decode_is_one_line(tmp_path: Path) -> None:
    """skip-annotate never reads images, so a damaged image chunk is first met here: one
    line naming the store, the episode and the key, and no recording left behind."""
    src = make_camera_zarr(tmp_path / "cam.zarr")
    lab = annotate(src, tmp_path / "labels.zarr")
    chunk = src / "data" / "img" / "c" / "1" / "0" / "0" / "0"  # frames 32..63: episode 0
    chunk.write_bytes(bytes(chunk.stat().st_size))
    out = tmp_path / "cam.rrd"
    line = refused("0", "--labels", lab, "--save", out, says="cannot read the images")
    assert str(src) in line and "episode_0" in line and "data/img" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cam.zarr", "labels.zarr"]


def test_zarr_images_depth_and_time_from_timestamps(
    camera_zarr: tuple[Path, Path], tmp_path: Path
) -> None:
    src, lab = camera_zarr
    out = tmp_path / "cam.rrd"
    ok("1", "--labels", lab, "--save", out)
    (rec,) = recordings(out).values()
    assert rec.name == "episode_1"
    assert {"/cameras/img", "/cameras/depth"} <= set(rec.entities)
    assert rec.timelines == {"frame", "time"}
    frames = CAMERA_FRAMES[1]
    start = CAMERA_FRAMES[0]
    root = zarr.open_group(str(src), mode="r")
    img = np.asarray(root["data/img"][start : start + frames])
    got_frames, buffers = rec.temporal("/cameras/img", "Image:buffer")
    np.testing.assert_array_equal(got_frames, np.arange(frames))
    want = np.clip(img[3], 0, 255).astype(np.uint8).reshape(-1)
    np.testing.assert_array_equal(np.array(buffers[3][0], dtype=np.uint8), want)
    _, depth = rec.temporal("/cameras/depth", "DepthImage:buffer")
    raw = np.asarray(root["data/depth"][start + 5]).astype(np.uint16)
    np.testing.assert_array_equal(
        np.array(depth[5][0], dtype=np.uint8).view(np.uint16), raw.ravel()
    )
    for rb in rec.batches("/signals/key", static=False):
        seconds = rb.column("time").to_numpy().astype("timedelta64[ns]").astype(np.float64) / 1e9
        idx = np.asarray(rb.column("frame").to_pylist())
        np.testing.assert_allclose(seconds, idx / CAMERA_HZ, atol=1e-6)
    views = blueprint_views(out)
    assert ("2D", "/cameras/img") in views and ("2D", "/cameras/depth") in views
    assert not [v for v in views if v[0] == "3D"]


def test_act_cameras_and_no_world(fx: dict[str, Path], tmp_path: Path) -> None:
    act = tmp_path / "act"
    shutil.copytree(fx["act"], act)
    rng = np.random.default_rng(3)
    with h5py.File(act / "episode_1.hdf5", "a") as f:
        frames = len(f["action"])
        top = rng.integers(0, 255, (frames, 10, 12, 3), dtype=np.uint8)
        f.create_dataset("observations/images/top", data=top)
        f.create_dataset("observations/images/wrist", data=top[:, :, :, ::-1])
    lab = annotate(act, tmp_path / "labels.zarr")
    out = tmp_path / "act.rrd"
    ok("episode_1", "--labels", lab, "--save", out)
    (rec,) = recordings(out).values()
    assert {"/cameras/top", "/cameras/wrist"} <= set(rec.entities)
    assert not [e for e in rec.entities if e.startswith("/world")]
    assert {f"/actions/{i}" for i in range(14)} <= set(rec.entities)
    _, buffers = rec.temporal("/cameras/top", "Image:buffer")
    np.testing.assert_array_equal(np.array(buffers[4][0], dtype=np.uint8), top[4].reshape(-1))
    views = blueprint_views(out)
    assert ("2D", "/cameras/top") in views and ("2D", "/cameras/wrist") in views
    assert not [v for v in views if v[0] == "3D"]


def test_threshold_only_where_the_labeler_has_one(fx: dict[str, Path], tmp_path: Path) -> None:
    lab = annotate(fx["robomimic"], tmp_path / "labels.zarr", "--labeler", "velocity")
    out = tmp_path / "velocity.rrd"
    ok("demo_0", "--labels", lab, "--save", out)
    (rec,) = recordings(out).values()
    assert "/signals/threshold" not in rec.entities, "tau is NaN for every labeler but msk"
    assert {"/signals/ratio", "/signals/key", "/world/eef/path"} <= set(rec.entities)
    _, key = rec.scalars("/signals/key")
    np.testing.assert_array_equal(key, labels_mod.open(lab).episode("demo_0").key)


def test_time_from_a_recorded_fps(fx: dict[str, Path], tmp_path: Path) -> None:
    src = tmp_path / "robomimic.hdf5"
    shutil.copy(fx["robomimic"], src)
    with h5py.File(src, "a") as f:
        f["data"].attrs["env_args"] = json.dumps(
            {"env_name": "Lift", "env_kwargs": {"control_freq": 20}}
        )
    lab = annotate(src, tmp_path / "labels.zarr")
    out = tmp_path / "fps.rrd"
    ok("demo_2", "--labels", lab, "--save", out)
    frames, seconds = time_axis(out)
    np.testing.assert_allclose(seconds, frames / 20.0)


def test_time_from_mcap_log_times(tmp_path: Path) -> None:
    """MCAP records when each action message was logged: the view's time axis."""
    pytest.importorskip("mcap_ros2")
    from fixtures.make_fixtures_lerobot_mcap import PERIOD_NS
    from fixtures.make_fixtures_lerobot_mcap import make_fixtures as make_mcap_fixtures

    folder = make_mcap_fixtures(tmp_path / "fx")["ros2"]
    lab = annotate(folder, tmp_path / "labels.zarr")
    out = tmp_path / "mcap.rrd"
    ok("1", "--labels", lab, "--save", out)
    frames, seconds = time_axis(out)
    np.testing.assert_allclose(seconds, frames * PERIOD_NS / 1e9)


def test_several_episodes_are_one_recording_each(robomimic_labels: Path, tmp_path: Path) -> None:
    out = tmp_path / "two.rrd"
    result = ok("demo_2", "episode_0", "demo_2", "--labels", robomimic_labels, "--save", out)
    assert "2 episodes" in result.output
    recs = recordings(out)
    assert set(recs) == {"demo_0", "demo_2"}
    lab = labels_mod.open(robomimic_labels)
    for name, rec in recs.items():
        frames, key = rec.scalars("/signals/key")
        assert len(frames) == lab.episode(name).frames
        np.testing.assert_array_equal(key, lab.episode(name).key)
    assert ("3D", "/world") in blueprint_views(out)
    assert not list(tmp_path.glob(".two.rrd*")), "no temporary parts are left behind"


def test_ranges_and_lists_select_as_episodes_does(robomimic_labels: Path, tmp_path: Path) -> None:
    """SPEC section 5: ``skip-view EPISODE`` takes what ``--episodes`` takes (A:B, lists)."""
    names = [name for name, _ in ROBOMIMIC_DEMOS]
    out = tmp_path / "range.rrd"
    ok("1:3", "--labels", robomimic_labels, "--save", out)
    assert set(recordings(out)) == set(names[1:3])
    ok("0,demo_10", "--labels", robomimic_labels, "--save", out, "--overwrite")
    assert set(recordings(out)) == {names[0], "demo_10"}


def test_positions_are_the_sources_in_labels_of_some_episodes(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """SPEC section 5: N, episode_N and A:B are positions in source order. In labels of the
    source's episodes 1 and 2, ``episode_0`` (and ``0``) showed episode_1, silently."""
    part = annotate(fx["pusht_v2"], tmp_path / "part.zarr", "--episodes", "1:3")
    lab = labels_mod.open(part)
    assert lab.names == ["episode_1", "episode_2"]
    out = tmp_path / "x.rrd"
    for which in ("episode_0", "0", "0:2"):
        line = refused(which, "--labels", part, "--save", out, says="not hold")
        assert "the source's episode episode_0" in line, line
        assert "they hold 2 of the source's 3" in line, line
    assert not out.exists()
    picks = {"1": {"episode_1"}, "episode_2": {"episode_2"}, "1:": {"episode_1", "episode_2"}}
    for which, names in picks.items():
        ok(which, "--labels", part, "--save", out, "--overwrite")
        recs = recordings(out)
        assert set(recs) == names
        for name in names:
            _, key = recs[name].scalars("/signals/key")
            np.testing.assert_array_equal(key, lab.episode(name).key)


def test_a_name_with_spaces_is_found_as_given(tmp_path: Path) -> None:
    """An exact name wins, spaces and all (the argument was stripped first)."""
    src = tmp_path / "spaced.hdf5"
    walk = np.cumsum(np.random.default_rng(3).normal(size=(80, 7)), axis=0)
    with h5py.File(src, "w") as f:
        f["data/ sp/actions"] = walk
        f["data/sp/actions"] = walk[::-1].copy()
    lab = annotate(src, tmp_path / "spaced.zarr")
    out = tmp_path / "s.rrd"
    ok(" sp", "--labels", lab, "--save", out)
    assert set(recordings(out)) == {" sp"}
    ok("sp", "--labels", lab, "--save", out, "--overwrite")
    assert set(recordings(out)) == {"sp"}


def test_all_episodes(robomimic_labels: Path, tmp_path: Path) -> None:
    out = tmp_path / "all.rrd"
    ok("--all", "--labels", robomimic_labels, "--save", out)
    assert set(recordings(out)) == {name for name, _ in ROBOMIMIC_DEMOS}


def test_source_option_overrides_the_recorded_one(
    own_copy: tuple[Path, Path], tmp_path: Path
) -> None:
    src, lab = own_copy
    moved = tmp_path / "elsewhere.hdf5"
    src.rename(moved)
    out = tmp_path / "moved.rrd"
    ok("demo_0", "--labels", lab, "--source", moved, "--save", out)
    assert "/world/eef/path" in recordings(out)["demo_0"].entities


# -- errors (SPEC section 6) --------------------------------------------------------------


def test_unknown_episode(robomimic_labels: Path, tmp_path: Path) -> None:
    out = tmp_path / "x.rrd"
    refused(
        "demo_99", "--labels", robomimic_labels, "--save", out, says="no episode named 'demo_99'"
    )
    refused("episode_4", "--labels", robomimic_labels, "--save", out, says="out of range")
    refused("7", "--labels", robomimic_labels, "--save", out, says="out of range")
    line = refused(" ", "--labels", robomimic_labels, "--save", out, says="selection is empty")
    assert str(robomimic_labels) in line, line
    assert not out.exists()


def test_save_where_nothing_can_be_written(robomimic_labels: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    out = blocker / "x.rrd"
    refused("demo_0", "--labels", robomimic_labels, "--save", out, says="cannot write")
    assert blocker.read_text() == "not a folder"


def test_a_save_name_that_is_not_utf8(robomimic_labels: Path, tmp_path: Path) -> None:
    """Rerun takes the name as str: a traceback after every episode was read, and the
    folders above it left made."""
    out = tmp_path / "nd" / "sub" / os.fsdecode(b"bad\xff.rrd")
    for episodes in (["demo_0"], ["0:2"]):
        refused(*episodes, "--labels", robomimic_labels, "--save", out, says="not valid UTF-8")
    assert not (tmp_path / "nd").exists()


def test_labels_that_do_not_exist(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.zarr"
    refused(
        "demo_0",
        "--labels",
        missing,
        "--save",
        tmp_path / "x.rrd",
        says=f"{missing}: no such labels store",
    )


def test_source_gone(own_copy: tuple[Path, Path], tmp_path: Path) -> None:
    src, lab = own_copy
    src.unlink()
    out = tmp_path / "x.rrd"
    line = refused("demo_0", "--labels", lab, "--save", out, says="gone")
    assert str(src) in line
    refused(
        "demo_0",
        "--labels",
        lab,
        "--source",
        tmp_path / "no.hdf5",
        "--save",
        out,
        says="no.hdf5: the source of the labels",
    )
    assert not out.exists()


def test_source_size_change_is_a_warning(own_copy: tuple[Path, Path], tmp_path: Path) -> None:
    src, lab = own_copy
    with h5py.File(src, "a") as f:
        f.attrs["note"] = "x" * 4096
    out = tmp_path / "x.rrd"
    result = ok("demo_0", "--labels", lab, "--save", out)
    assert "skip-view: warning:" in result.stderr and "size" in result.stderr
    assert out.exists()


def test_strict_sha_mismatch_is_an_error(own_copy: tuple[Path, Path], tmp_path: Path) -> None:
    src, lab = own_copy
    pristine = tmp_path / "pristine.hdf5"
    shutil.copy(src, pristine)
    with h5py.File(src, "a") as f:
        actions = f["data/demo_0/actions"]
        actions[0, 0] = actions[0, 0] + 1.0  # same size, other bytes
    assert src.stat().st_size == pristine.stat().st_size
    result = ok("demo_0", "--labels", lab, "--save", tmp_path / "x.rrd")
    assert "warning" not in result.stderr, "without --strict only the size is checked"
    out = tmp_path / "y.rrd"
    refused("demo_0", "--labels", lab, "--save", out, "--strict", says="SHA-256")
    assert not out.exists()
    ok("demo_0", "--labels", lab, "--source", pristine, "--save", out, "--strict")
    assert set(recordings(out)) == {"demo_0"}


def test_source_whose_episode_changed(own_copy: tuple[Path, Path], tmp_path: Path) -> None:
    src, lab = own_copy
    with h5py.File(src, "a") as f:
        actions = f["data/demo_1/actions"][()]
        del f["data/demo_1/actions"]
        f["data/demo_1"].create_dataset("actions", data=actions[:50])
        for key in list(f["data/demo_1/obs"]):
            values = f[f"data/demo_1/obs/{key}"][()]
            del f[f"data/demo_1/obs/{key}"]
            f["data/demo_1/obs"].create_dataset(key, data=values[:50])
        f["data"].move("demo_2", "demo_2_renamed")
    out = tmp_path / "x.rrd"
    refused("demo_1", "--labels", lab, "--save", out, says="50 frames")
    refused("demo_2", "--labels", lab, "--save", out, says="no such episode")
    assert not out.exists()


def test_no_display_and_no_save_or_web(
    robomimic_labels: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    line = refused("demo_0", "--labels", robomimic_labels, says="no display")
    assert "--save" in line and "--web" in line


def test_usage_errors(robomimic_labels: Path, tmp_path: Path) -> None:
    out = tmp_path / "x.rrd"
    refused("--labels", robomimic_labels, "--save", out, says="--all")
    refused("demo_0", "--all", "--labels", robomimic_labels, "--save", out, says="not both")
    refused("demo_0", "--labels", robomimic_labels, "--save", out, "--web", says="--web")
    refused("demo_0", "--labels", robomimic_labels, "--connect", "9", "--web", says="--connect")


def test_without_rerun_installed(
    robomimic_labels: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun now raises ImportError
    out = tmp_path / "x.rrd"
    refused("demo_0", "--labels", robomimic_labels, "--save", out, says="skip-cli[view]")
    assert not out.exists()


def test_existing_output_needs_overwrite(robomimic_labels: Path, tmp_path: Path) -> None:
    out = tmp_path / "x.rrd"
    out.write_text("keep me")
    refused("demo_0", "--labels", robomimic_labels, "--save", out, says="--overwrite")
    assert out.read_text() == "keep me"
    # A file that is no recording (a dataset, notes named .rrd): --overwrite leaves it.
    refused("demo_0", "--labels", robomimic_labels, "--save", out, "--overwrite",
            says="is not a Rerun recording")  # fmt: skip
    assert out.read_text() == "keep me"
    out.unlink()
    ok("demo_0", "--labels", robomimic_labels, "--save", out)
    ok("demo_2", "--labels", robomimic_labels, "--save", out, "--overwrite")
    assert set(recordings(out)) == {"demo_2"}
    # A folder is no recording: --overwrite leaves it.
    folder = tmp_path / "keep"
    folder.mkdir()
    (folder / "file.txt").write_text("mine")
    refused("demo_0", "--labels", robomimic_labels, "--save", folder, "--overwrite",
            says="is not a Rerun recording")  # fmt: skip
    assert (folder / "file.txt").read_text() == "mine"


@pytest.mark.parametrize(
    ("address", "says"),
    [
        ("65536", "Port out of range"),
        ("127.0.0.1:70000", "Port out of range"),
        ("host:abc", "could not be cast"),
        ("0", "port 0"),
        ("http://127.0.0.1:9876/proxy", "rerun+http://"),
        ("rerun+http://:9876/proxy", "no host"),
        ("rerun+http://127.0.0.1:9876", "names the path /proxy"),
        ("rerun://127.0.0.1:9876/other", "names the path /proxy"),
        ("", "needs an address"),
    ],
)
def test_connect_to_no_address_is_a_usage_error(address: str, says: str, tmp_path: Path) -> None:
    """Told before anything is read: the labels store here does not even exist."""
    line = refused("demo_0", "--labels", tmp_path / "none.zarr", "--connect", address, says=says)
    assert "--connect" in line


def test_connect_to_nothing_is_one_line(robomimic_labels: Path) -> None:
    port = free_port()
    result = skip_view("demo_0", "--labels", robomimic_labels, "--connect", port)
    assert result.exit_code == 1
    assert result.stderr.strip().startswith("skip-view: error: no Rerun viewer")
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("server", ["silent", "http/1"])
def test_connect_to_a_port_that_is_no_viewer_is_one_line(
    server: str, robomimic_labels: Path
) -> None:
    """Something that accepts the connection but is no gRPC server (a service that says
    nothing, an HTTP/1 server): the flush waited for ever, printing Rerun's warnings."""
    import threading

    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        port = listener.getsockname()[1]

        def answer() -> None:
            conn, _ = listener.accept()
            with conn:
                conn.recv(64)
                conn.sendall(b"HTTP/1.0 400 Bad Request\r\n\r\n")

        if server == "http/1":
            threading.Thread(target=answer, daemon=True).start()
        result = skip_view("demo_0", "--labels", robomimic_labels, "--connect", port)
    assert result.exit_code == 1, result.output
    assert result.stderr == (
        f"skip-view: error: something listens at rerun+http://127.0.0.1:{port}/proxy, but no "
        "Rerun viewer or server: it does not answer gRPC (another service on that port?)\n"
    )


def test_web_on_a_port_in_use_is_one_line(
    robomimic_labels: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Rerun logged four lines, then skip-view blamed the viewer it could not reach."""
    import skip_cli.commands.view as command

    with socket.socket() as taken:
        taken.bind(("0.0.0.0", 0))
        taken.listen()
        port = taken.getsockname()[1]
        monkeypatch.setattr(command, "GRPC_PORT", port)
        result = skip_view("demo_0", "--labels", robomimic_labels, "--web")
    assert result.exit_code == 1, result.output
    assert result.stderr == (
        f"skip-view: error: port {port}, which Rerun's gRPC server serves on, is in use "
        "(another viewer or skip-view --web?): Address already in use\n"
    )


def test_a_port_in_time_wait_is_free_for_web() -> None:
    """Only closed connections (TIME_WAIT, left by a viewer of a --web run just ended) were
    taken for a port in use, which Rerun's own server binds."""
    from skip_cli.commands.view import check_ports_free

    with socket.socket() as server:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("0.0.0.0", 0))
        server.listen()
        port = server.getsockname()[1]
        client = socket.create_connection(("127.0.0.1", port))
        conn, _ = server.accept()
        conn.close()  # the server's side closes first: it keeps the TIME_WAIT
        client.close()
    check_ports_free((port, "a test server"))


# -- the helpers of skip_cli.view ---------------------------------------------------------


def test_image_layouts_and_names() -> None:
    assert view.image_layout((84, 84, 3)) == "hwc"
    assert view.image_layout((3, 96, 96)) == "chw"
    assert view.image_layout((64, 48)) == "hw"
    assert view.image_layout((3, 3)) is None, "a rotation matrix is no image"
    assert view.image_layout((4, 4)) is None, "nor a transform"
    assert view.image_layout((7,)) is None
    assert view.camera_name("obs/agentview_image") == "agentview"
    assert view.camera_name("observations/images/top") == "top"
    assert view.camera_name("data/img") == "img"
    assert view.camera_name("obs/_image") == "_image"


def test_to_display_scales_float_images_and_keeps_depth() -> None:
    unit = np.full((2, 8, 8, 3), 0.5, dtype=np.float32)
    kind, pixels = view.to_display(unit, "hwc", scale=255.0)
    assert kind == "rgb" and pixels.dtype == np.uint8 and int(pixels[0, 0, 0, 0]) == 127
    chw = np.zeros((1, 3, 10, 8), dtype=np.uint8)
    chw[0, 1] = 200
    kind, pixels = view.to_display(chw, "chw", scale=None)
    assert pixels.shape == (1, 10, 8, 3) and int(pixels[0, 0, 0, 1]) == 200
    kind, pixels = view.to_display(np.ones((1, 9, 9), dtype=np.float64), "hw", scale=None)
    assert kind == "depth" and pixels.dtype == np.float32
    kind, pixels = view.to_display(np.full((1, 9, 9, 1), 7, np.uint8), "hwc", scale=None)
    assert kind == "l" and pixels.shape == (1, 9, 9)


def test_small_helpers() -> None:
    assert view.grpc_url("9877") == "rerun+http://127.0.0.1:9877/proxy"
    assert view.grpc_url("host:1") == "rerun+http://host:1/proxy"
    assert view.grpc_url("host:1/proxy") == "rerun+http://host:1/proxy"  # not /proxy/proxy
    assert view.grpc_url("host:1/proxy/") == "rerun+http://host:1/proxy"
    assert view.grpc_url("rerun+https://x/proxy") == "rerun+https://x/proxy"
    assert view.path_runs(np.array([0, 0, 1, 1, 1, 0], bool)) == [
        (0, 2, False),
        (2, 5, True),
        (5, 6, False),
    ]
    np.testing.assert_array_equal(view.skip_targets(np.array([1, 5, 6]), 6), [1, 5, 5])
    np.testing.assert_array_equal(view.as_points3d(np.ones((2, 2))), [[1, 1, 0], [1, 1, 0]])
    np.testing.assert_array_equal(view.as_points3d(np.ones((2, 7)))[0], [1, 1, 1])


def test_help_is_quick_and_does_not_import_rerun() -> None:
    code = (
        "import sys; from skip_cli.commands import view; "
        "assert 'rerun' not in sys.modules, 'rerun imported at import time'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)
    done = subprocess.run(
        [sys.executable, "-m", "skip_cli.commands.view", "--help"],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    for option in ("--labels", "--source", "--save", "--web", "--connect", "--all", "--strict"):
        assert option in done.stdout


# -- the other outputs ----------------------------------------------------------------------


def free_port() -> int:
    return free_ports(1)[0]


def free_ports(n: int) -> list[int]:
    """``n`` distinct ports free now (each held until all are drawn)."""
    held = [socket.socket() for _ in range(n)]
    try:
        for s in held:
            s.bind(("127.0.0.1", 0))
        return [int(s.getsockname()[1]) for s in held]
    finally:
        for s in held:
            s.close()


def port_busy(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def view_on_ports(grpc: int, web: int) -> list[str]:
    """skip-view run with its gRPC and web ports (Rerun's defaults, 9876 and 9090) moved to
    ``grpc`` and ``web``, so that a test needs no fixed port free."""
    code = f"import skip_cli.commands.view as v\nv.GRPC_PORT, v.WEB_PORT = {grpc}, {web}\nv.main()"
    return [sys.executable, "-c", code]


def rerun_cli() -> list[str]:
    """The rerun binary itself: ``python -m rerun_cli`` would leave it running when the
    wrapper alone is interrupted."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if not exe.exists():
        pytest.skip(f"no rerun binary at {exe}")
    return [str(exe)]


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_connect_sends_to_a_running_server(robomimic_labels: Path, tmp_path: Path) -> None:
    port = free_port()
    got = tmp_path / "got.rrd"
    env = {**os.environ, "RERUN_APP_ONLY": "true"}
    server = subprocess.Popen(
        [*rerun_cli(), "--port", str(port), "--save", str(got)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    try:
        deadline = time.monotonic() + 20
        while not port_busy(port):
            assert time.monotonic() < deadline, "the rerun server did not start"
            time.sleep(0.1)
        ok("demo_1", "demo_10", "--labels", robomimic_labels, "--connect", f"127.0.0.1:{port}")
        wait_until_stable(got)
    finally:
        server.terminate()
        server.wait(timeout=20)
    recs = recordings(got, footer=False)
    assert set(recs) == {"demo_1", "demo_10"}
    assert set(SIGNAL_PATHS + WORLD_PATHS) <= set(recs["demo_10"].entities)
    frames, _ = recs["demo_1"].scalars("/signals/key")
    assert len(frames) == dict(ROBOMIMIC_DEMOS)["demo_1"]


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_web_serves_the_viewer_and_the_recordings(robomimic_labels: Path, tmp_path: Path) -> None:
    GRPC_PORT, WEB_PORT = free_ports(2)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    args = ["demo_1", "demo_10", "--labels", str(robomimic_labels), "--web"]
    proc = subprocess.Popen(
        [*view_on_ports(GRPC_PORT, WEB_PORT), *args],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=REPO,
    )
    got = tmp_path / "served.rrd"
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()
        assert "serving 2 episode" in line and f"localhost:{WEB_PORT}" in line, line
        page = urllib.request.urlopen(f"http://127.0.0.1:{WEB_PORT}/", timeout=10).read()
        assert b"Rerun" in page and b"re_viewer" in page
        # A client of the gRPC server (as the web viewer is) receives both recordings.
        client = subprocess.Popen(
            [
                *rerun_cli(),
                f"rerun+http://127.0.0.1:{GRPC_PORT}/proxy",
                "--port",
                str(free_port()),
                "--save",
                str(got),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env={**env, "RERUN_APP_ONLY": "true"},
        )
        try:
            wait_until_stable(got)
        finally:
            client.terminate()
            client.wait(timeout=20)
    finally:
        proc.terminate()  # SIGTERM ends it like Ctrl-C (SIGINT may be ignored in CI shells)
        rc = proc.wait(timeout=20)
    assert rc == 0
    recs = recordings(got, footer=False)
    assert set(recs) == {"demo_1", "demo_10"}
    assert "/world/eef/skip_target" in recs["demo_10"].entities


def wait_until_stable(path: Path, *, limit_s: float = 20.0) -> None:
    """Until ``path`` exists and has not grown for a second."""
    deadline = time.monotonic() + limit_s
    last = -1
    while time.monotonic() < deadline:
        size = path.stat().st_size if path.exists() else -1
        if size > 0 and size == last:
            return
        last = size
        time.sleep(1.0)
    raise AssertionError(f"{path} did not settle within {limit_s} s")


# -- as a person sees it --------------------------------------------------------------------


@pytest.fixture()
def xvfb(tmp_path: Path) -> Any:
    """An X display of its own (Xvfb), for the native viewer."""
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb mesa-vulkan-drivers)")
    display = f":{100 + os.getpid() % 400}"
    server = subprocess.Popen(
        [exe, display, "-screen", "0", "1280x800x24"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    time.sleep(1.0)
    try:
        yield {"DISPLAY": display, "XDG_RUNTIME_DIR": str(tmp_path)}
    finally:
        server.terminate()
        server.wait(timeout=10)


def colour_share(png: Path, colour: tuple[int, int, int]) -> float:
    image_mod = pytest.importorskip("PIL.Image")
    pixels = np.asarray(image_mod.open(png).convert("RGB")).reshape(-1, 3).astype(np.int64)
    return float((np.abs(pixels - np.array(colour)).sum(axis=1) < 40).mean())


def listening_pid(port: int) -> int | None:
    psutil = pytest.importorskip("psutil")
    for conn in psutil.net_connections(kind="tcp"):
        if conn.laddr and conn.laddr.port == port and conn.status == "LISTEN" and conn.pid:
            return int(conn.pid)
    return None


def native_viewer_starts(env: dict[str, str]) -> None:
    """Skip the test where Rerun's native viewer itself cannot start on the display (no
    Vulkan or GL driver): found by starting it alone, before skip-view runs, so that a
    failure of skip-view's own is never taken for one of the machine's."""
    port = free_port()
    viewer = subprocess.Popen(
        [*rerun_cli(), "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        deadline = time.monotonic() + 30
        while not port_busy(port) and viewer.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        if not port_busy(port):
            viewer.kill()
            said = (viewer.communicate()[1] or "").strip().splitlines()
            reason = said[-1] if said else f"exit {viewer.returncode}"
            pytest.skip(f"Rerun's native viewer does not start on this display: {reason}")
    finally:
        if viewer.poll() is None:
            viewer.terminate()
            viewer.wait(timeout=20)


def test_default_spawns_the_native_viewer(
    robomimic_labels: Path, xvfb: dict[str, str], tmp_path: Path
) -> None:
    """``skip-view demo_10 demo_2`` on a display spawns the native viewer and fills it: its
    own screenshot shows the key (orange) and skip (blue) colours of the path and series."""
    GRPC_PORT, web_port = free_ports(2)
    env = {**os.environ, **xvfb}
    native_viewer_starts(env)
    args = ["demo_10", "demo_2", "--labels", str(robomimic_labels)]
    log = tmp_path / "stderr.txt"
    # Files, not pipes: the detached viewer inherits them and would hold a pipe open.
    with log.open("w") as err:
        rc = subprocess.call(
            [*view_on_ports(GRPC_PORT, web_port), *args],
            stdout=subprocess.DEVNULL,
            stderr=err,
            env=env,
            cwd=REPO,
            timeout=60,
        )
    viewer = listening_pid(GRPC_PORT)
    shot = tmp_path / "viewer.png"
    try:
        assert rc == 0, log.read_text()
        assert viewer is not None, "a viewer listens on the gRPC port"
        from rerun.experimental import ViewerClient

        time.sleep(1.0)
        ViewerClient(f"rerun+http://127.0.0.1:{GRPC_PORT}/proxy").save_screenshot(str(shot))
    finally:
        if viewer is not None:
            os.kill(viewer, signal.SIGTERM)
    assert colour_share(shot, view.KEY_COLOUR) > 1e-3, "the key colour is on screen"
    assert colour_share(shot, view.SKIP_COLOUR) > 1e-4, "the skip colour is on screen"


def test_save_never_replaces_an_input(fx: dict[str, Path], tmp_path: Path) -> None:
    source = Path(shutil.copy(fx["robomimic"], tmp_path / "demos.hdf5"))
    store = annotate(source, tmp_path / "labels.zarr")
    before = source.read_bytes()
    for out in (source, store, store / "x.rrd", tmp_path):
        refused("demo_0", "--labels", store, "--save", out, "--overwrite",
                says="must not be an input")  # fmt: skip
    assert source.read_bytes() == before and (store / "zarr.json").exists()


def test_damaged_labels_are_one_line(robomimic_labels: Path, tmp_path: Path) -> None:
    import zarr

    short = Path(shutil.copytree(robomimic_labels, tmp_path / "short.zarr"))
    key = zarr.open_array(str(short / "key"), mode="r+")
    key.resize((key.shape[0] - 10,))
    refused("demo_0", "--labels", short, "--save", tmp_path / "a.rrd", says="key has shape")
    corrupt = Path(shutil.copytree(robomimic_labels, tmp_path / "corrupt.zarr"))
    (corrupt / "t_star" / "c" / "0").write_bytes(b"garbage" * 9)
    refused("demo_0", "--labels", corrupt, "--save", tmp_path / "b.rrd", says="cannot read t_star")
    assert not (tmp_path / "a.rrd").exists() and not (tmp_path / "b.rrd").exists()


def test_source_of_another_kind_is_one_line(
    robomimic_labels: Path, fx: dict[str, Path], tmp_path: Path
) -> None:
    """HDF5 labels pointed at a zarr folder: one line (HDF5's own message has line breaks)."""
    out = tmp_path / "x.rrd"
    result = skip_view("demo_0", "--labels", robomimic_labels, "--source", fx["umi_v3"],
                       "--save", out)  # fmt: skip
    assert result.exit_code == 2 and "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if ": error: " in line]
    assert len(errors) == 1 and "is a folder, not an HDF5 file" in errors[0], result.stderr
    assert result.stderr.rstrip("\n").splitlines()[-1] == errors[0]  # after the size warning
    assert not out.exists()
