"""Batches read and labeled as one block: the same labels as episode by episode.

:func:`skip_cli.annotate_job.annotate_tasks` reads consecutive episodes end to end
(``Source.read_block``), labels them in one call of the core (``_msk.annotate_block``) and
returns one concatenated array per field (``ResultBatch``); the writer copies those as they
are. Everything here is checked against :func:`annotate_episode`, the per-episode function.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import zarr

import skip_cli
from fixtures.make_fixtures import make_fixtures
from fixtures.make_fixtures_lerobot_mcap import make_fixtures as make_more_fixtures
from skip_cli import _core, _msk
from skip_cli.annotate_job import (
    EpisodeResult,
    Job,
    ResultBatch,
    Task,
    annotate_episode,
    annotate_tasks,
    default_params,
    label_many,
    prepare_many,
)
from skip_cli.exceptions import DataError, ParameterError
from skip_cli.labels import LabelsWriter
from skip_cli.sources import KeySelection, SourceError, open_source
from tests.conftest import store_contents

FIELDS = ("ratio", "bend", "keyframe", "key", "next_key_start", "t_star", "segments")


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("fixtures")
    paths = make_fixtures(out)
    paths.update(make_more_fixtures(out / "more"))
    return paths


def same_result(got: EpisodeResult, want: EpisodeResult) -> None:
    assert got.name == want.name and got.position == want.position
    for name in FIELDS:
        a, b = getattr(got, name), getattr(want, name)
        assert a.dtype == b.dtype, name
        np.testing.assert_array_equal(a, b, err_msg=f"{want.name} {name}")
    assert got.threshold == want.threshold or (np.isnan(got.threshold) and np.isnan(want.threshold))
    assert got.keys == want.keys


def check_source(path: Path, job: Job, *, block: bool) -> None:
    with open_source(path) as src:
        n = len(src.episodes())
        tasks = [Task(i) for i in range(n)]
        batch = annotate_tasks(src, tasks, job)
        assert isinstance(batch, ResultBatch) is block
        assert len(batch) == n
        for got, task in zip(batch, tasks, strict=True):
            same_result(got, annotate_episode(src, task, job))


@pytest.mark.parametrize(
    "name", ["robomimic", "act", "pusht_v2", "umi_v3", "umi_zip", "lerobot_v30", "ros2", "json"]
)
@pytest.mark.parametrize(
    "params",
    [
        {},
        {"labeler": "keyframes"},
        {"labeler": "velocity"},
        {"labeler": "random-stride", "exclude_head": 0.0},
        {"use_bend": False, "window": 7, "q": 0.5},
    ],
)
def test_block_labels_equal_episode_labels(
    name: str, params: dict[str, Any], fx: dict[str, Path]
) -> None:
    if name not in fx:
        pytest.fail(f"fixture {name} is not made by the fixture scripts: {sorted(fx)}")
    job = Job(source=str(fx[name]), format="", params={**default_params(), **params})
    check_source(fx[name], job, block=True)


def test_selectors_and_dims_go_through_the_block(fx: dict[str, Path]) -> None:
    sel = KeySelection.parse(eef="data/state[0:2]", dims="0")
    job = Job(source=str(fx["pusht_v2"]), format="zarr", selection=sel)
    check_source(fx["pusht_v2"], job, block=True)


def write_replay_buffer(path: Path, episodes: list[dict[str, np.ndarray]]) -> Path:
    root = zarr.open_group(str(path), mode="w", zarr_format=3)
    for key in episodes[0]:
        data = np.concatenate([e[key] for e in episodes])
        root.create_array(f"data/{key}", data=data, chunks=(64, data.shape[1]))
    ends = np.cumsum([len(e["action"]) for e in episodes])
    root.create_array("meta/episode_ends", data=ends.astype(np.int64))
    return path


def walk(rng: np.random.Generator, frames: int, dims: int) -> np.ndarray:
    return np.cumsum(rng.normal(0.0, 0.01, (frames, dims)), axis=0)


def test_gripper_from_the_last_action_column_of_some_episodes(tmp_path: Path) -> None:
    # No gripper key: episodes whose last action column is binary-like use it as g, the
    # others have no gripper; one block holds both kinds.
    rng = np.random.default_rng(4)
    episodes = []
    for i in range(9):
        frames = int(rng.integers(20, 90))
        a = walk(rng, frames, 4)
        if i % 3 != 1:
            a[:, -1] = np.where(np.arange(frames) > frames // 2, 1.0, -1.0)
        episodes.append({"action": a, "robot0_eef_pos": walk(rng, frames, 3)})
    path = write_replay_buffer(tmp_path / "mixed.zarr", episodes)
    with open_source(path) as src:
        block = src.read_block(range(9))
        assert block is not None and block.gripper_episodes is not None
        assert block.gripper_episodes.tolist() == [i % 3 != 1 for i in range(9)]
        assert {k["gripper"] for k in block.keys} == {None, "data/action[-1]"}
    check_source(path, Job(source=str(path), format="zarr"), block=True)


def test_episodes_of_different_layouts_are_labeled_one_by_one(tmp_path: Path) -> None:
    # HDF5 demos with and without positions cannot share a block: the batch falls back to
    # the per-episode path, with the same labels.
    rng = np.random.default_rng(5)
    path = tmp_path / "mixed.hdf5"
    with h5py.File(path, "w") as f:
        for i in range(4):
            g = f.create_group(f"data/demo_{i}")
            g.create_dataset("actions", data=walk(rng, 60 + i, 3))
            if i != 2:
                g.create_dataset("obs/robot0_eef_pos", data=walk(rng, 60 + i, 3))
    with open_source(path) as src:
        assert src.read_block(range(4)) is None
        assert src.read_block([0, 1]) is not None
    check_source(path, Job(source=str(path), format="hdf5"), block=False)


def test_external_labeler_is_labeled_one_by_one(fx: dict[str, Path], tmp_path: Path) -> None:
    from skip_cli.annotate_job import External

    with open_source(fx["robomimic"]) as src:
        masks = {n: (np.arange(src.frames(i)) % 5 == 0) for i, n in enumerate(src.episodes())}
    np.savez(tmp_path / "masks.npz", **masks)
    job = Job(
        source=str(fx["robomimic"]),
        format="hdf5",
        params={**default_params(), "labeler": "external"},
        external=External.from_path(str(tmp_path / "masks.npz")),
    )
    with open_source(fx["robomimic"]) as src:
        tasks = [Task(i) for i in range(len(src.episodes()))]
        ext = job.external.open() if job.external is not None else None
        batch = annotate_tasks(src, tasks, job, ext)
        assert not isinstance(batch, ResultBatch)
        for got, task in zip(batch, tasks, strict=True):
            same_result(got, annotate_episode(src, task, job, ext))


def test_a_bad_episode_in_a_block_is_reported_as_alone(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    episodes = [{"action": walk(rng, 40, 3)} for _ in range(5)]
    path = write_replay_buffer(tmp_path / "nan.zarr", episodes)
    root = zarr.open_group(str(path), mode="r+")
    action = root["data/action"][...]
    action[3 * 40 + 7, 1] = np.nan
    root["data/action"][...] = action
    job = Job(source=str(path), format="zarr")
    with open_source(path) as src:
        tasks = [Task(i) for i in range(5)]
        with pytest.raises(SourceError) as alone:
            annotate_episode(src, tasks[3], job)
        with pytest.raises(SourceError) as batched:
            annotate_tasks(src, tasks, job)
    assert str(batched.value) == str(alone.value)
    assert "episode episode_3" in str(alone.value) and "data/action" in str(alone.value)


def test_result_batch_is_a_sequence_of_results(fx: dict[str, Path]) -> None:
    job = Job(source=str(fx["umi_v3"]), format="zarr")
    with open_source(fx["umi_v3"]) as src:
        tasks = [Task(i) for i in range(len(src.episodes()))]
        batch = annotate_tasks(src, tasks, job)
        singles = label_many(src, prepare_many(src, tasks, job), job)
    assert isinstance(batch, ResultBatch) and len(batch) == len(singles) >= 3
    for got, want in zip(batch, singles, strict=True):
        same_result(got, want)
    same_result(batch[-1], singles[-1])
    same_result(batch[1:3][1], singles[2])
    with pytest.raises(IndexError):
        batch[len(batch)]
    assert int(batch.ends[-1]) == batch.frames == sum(r.frames for r in singles)
    again = pickle.loads(pickle.dumps(batch))
    for got, want in zip(again, singles, strict=True):
        same_result(got, want)


def test_writer_stores_a_batch_as_it_stores_its_episodes(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    job = Job(source=str(fx["umi_v3"]), format="zarr")
    with open_source(fx["umi_v3"]) as src:
        tasks = [Task(i) for i in range(len(src.episodes()))]
        batch = annotate_tasks(src, tasks, job)
    assert isinstance(batch, ResultBatch)
    stores = []
    for i, how in enumerate(("batch", "episodes")):
        out = tmp_path / f"{how}.zarr"
        writer = LabelsWriter(out)
        if how == "batch":
            writer.append_results(batch[:1])
            writer.append_results(
                ResultBatch(
                    positions=batch.positions[1:],
                    names=batch.names[1:],
                    ends=batch.ends[1:] - batch.ends[0],
                    ratio=batch.ratio[batch.ends[0] :],
                    bend=batch.bend[batch.ends[0] :],
                    keyframe=batch.keyframe[batch.ends[0] :],
                    key=batch.key[batch.ends[0] :],
                    next_key_start=batch.next_key_start[batch.ends[0] :],
                    t_star=batch.t_star[batch.ends[0] :],
                    segments=batch.segments[batch.segment_counts[0] :],
                    segment_counts=batch.segment_counts[1:],
                    threshold=batch.threshold[1:],
                    keys=batch.keys[1:],
                )
            )
        else:
            for r in batch:
                writer.append(r.name, r, r.keys)
        writer.finish(
            labeler="msk",
            params=default_params(),
            source={"path": "x", "format": "zarr", "size": 1, "sha256": "0"},
            dims=None,
            created="2026-01-01T00:00:00Z",
        )
        stores.append(store_contents(out))
        assert i == len(stores) - 1
    (attrs_a, arr_attrs_a, arrays_a), (attrs_b, arr_attrs_b, arrays_b) = stores
    assert attrs_a == attrs_b and arr_attrs_a == arr_attrs_b
    assert arrays_a.keys() == arrays_b.keys()
    for name in arrays_a:
        np.testing.assert_array_equal(arrays_a[name], arrays_b[name], err_msg=name)


def test_writer_refuses_a_batch_of_wrong_lengths(fx: dict[str, Path], tmp_path: Path) -> None:
    job = Job(source=str(fx["umi_v3"]), format="zarr")
    with open_source(fx["umi_v3"]) as src:
        batch = annotate_tasks(src, [Task(0), Task(1)], job)
    assert isinstance(batch, ResultBatch)
    from dataclasses import replace

    short = replace(batch, key=batch.key[:-1])
    writer = LabelsWriter(tmp_path / "out.zarr")
    with pytest.raises(DataError, match="key has shape"):
        writer.append_results(short)
    writer.abort()
    assert not (tmp_path / "out.zarr").exists()


def core_block(**overrides: Any) -> Any:
    rng = np.random.default_rng(7)
    args: dict[str, Any] = {
        "actions": walk(rng, 100, 3),
        "positions": None,
        "gripper": None,
        "ends": np.array([40, 100], dtype=np.int64),
        "params": _core.params_of(default_params()),
        "gripper_episodes": None,
    }
    args.update(overrides)
    return _msk.annotate_block(**args)


def test_core_block_equals_annotate_on_each_episode() -> None:
    rng = np.random.default_rng(8)
    a = walk(rng, 100, 3).astype(np.float32)
    p = walk(rng, 100, 3)
    g = (np.arange(100) % 30 > 12).astype(np.float64)[:, None]
    out = core_block(actions=a, positions=p, gripper=g, gripper_episodes=np.array([False, True]))
    ratio, bend, keyframe, key, nks, t_star, segments, counts, threshold = out
    assert ratio.dtype == np.float32 and bend.dtype == np.float32
    firsts = np.cumsum(counts) - counts
    for e, (lo, hi) in enumerate([(0, 40), (40, 100)]):
        want = skip_cli.annotate(a[lo:hi], p[lo:hi], g[lo:hi] if e == 1 else None)
        np.testing.assert_array_equal(ratio[lo:hi], want.ratio.astype(np.float32))
        np.testing.assert_array_equal(bend[lo:hi], want.bend.astype(np.float32))
        np.testing.assert_array_equal(keyframe[lo:hi], want.keyframe)
        np.testing.assert_array_equal(key[lo:hi], want.key)
        np.testing.assert_array_equal(nks[lo:hi], want.next_key_start)
        np.testing.assert_array_equal(t_star[lo:hi], want.t_star)
        np.testing.assert_array_equal(segments[firsts[e] : firsts[e] + counts[e]], want.segments)
        assert threshold[e] == want.threshold


@pytest.mark.parametrize(
    ("overrides", "error", "match"),
    [
        ({"ends": np.array([40, 90], dtype=np.int64)}, DataError, "end at the block's 100"),
        ({"ends": np.array([60, 40, 100], dtype=np.int64)}, DataError, "40 after 60"),
        ({"ends": np.array([-1, 100], dtype=np.int64)}, DataError, "negative end"),
        (
            {"gripper_episodes": np.array([True])},
            DataError,
            "gripper_episodes has 1 entries for 2 episodes",
        ),
        ({"positions": np.zeros((99, 3))}, DataError, "positions has 99 frames"),
        (
            {"params": _core.params_of({**default_params(), "window": 1})},
            ParameterError,
            "window",
        ),
        (
            {"params": _core.params_of({**default_params(), "labeler": "external"})},
            DataError,
            "needs a mask",
        ),
    ],
)
def test_core_block_errors(overrides: dict[str, Any], error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        core_block(**overrides)
