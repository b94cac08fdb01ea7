"""The golden per-episode labels of the real datasets in ../shared/data, reproduced by the
core from arrays read with a small loader (SPEC section 7's default selectors)."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import skip_cli
from tests.conftest import DATA, GOLDEN, assert_close, assert_exact, need

Episode = tuple[str, np.ndarray, np.ndarray | None, np.ndarray | None]


def natural(name: str) -> list[Any]:
    return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", name)]


def binary_like(x: np.ndarray) -> bool:
    lo, hi = float(x.min()), float(x.max())
    span = hi - lo
    if span <= 1e-6:
        return False
    near = (np.abs(x - lo) <= 0.05 * span) | (np.abs(x - hi) <= 0.05 * span)
    return bool(near.mean() >= 0.95)


def last_column_gripper(a: np.ndarray) -> np.ndarray | None:
    col = a[:, -1] if a.ndim == 2 else a
    return col if binary_like(col) else None


def hdf5_episodes(path: Path) -> Iterator[Episode]:
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "r") as f:
        for name in sorted(f["data"], key=natural):
            g = f["data"][name]
            a = g["actions"][()]
            p = None
            for key in ("obs/robot0_eef_pos", "obs/eef_pos"):
                if key in g:
                    p = g[key][()]
                    break
            yield name, a, p, last_column_gripper(a)


def zarr_episodes(path: Path) -> Iterator[Episode]:
    zarr = pytest.importorskip("zarr")
    root = zarr.open(str(path), mode="r")
    ends = root["meta/episode_ends"][()]
    a_all = root["data/action"][()]
    starts = np.concatenate([[0], ends[:-1]])
    for i, (s, e) in enumerate(zip(starts, ends, strict=True)):
        a = a_all[s:e]
        yield f"episode_{i}", a, None, last_column_gripper(a)


def lerobot_episodes(path: Path) -> Iterator[Episode]:
    pq = pytest.importorskip("pyarrow.parquet")
    info = json.loads((path / "meta" / "info.json").read_text())
    assert str(info["codebase_version"]).startswith("v3")
    tables = [pq.read_table(f) for f in sorted((path / "data").rglob("*.parquet"))]
    index = np.concatenate([t.column("episode_index").to_numpy() for t in tables])
    action = np.concatenate(
        [np.stack(t.column("action").to_numpy(zero_copy_only=False)) for t in tables]
    )
    for e in np.unique(index):
        a = action[index == e]
        yield f"episode_{int(e)}", a, None, last_column_gripper(a)


DATASETS = {
    "robosuite-lift-panda": (lambda: hdf5_episodes(DATA / "robosuite-lift-panda/demo.hdf5")),
    "isaaclab-indy7": (lambda: hdf5_episodes(DATA / "isaaclab-indy7/dataset.hdf5")),
    "pusht-1ep": (lambda: zarr_episodes(DATA / "pusht-1ep.zarr")),
    "lerobot-so101-record-test": (lambda: lerobot_episodes(DATA / "lerobot-so101-record-test")),
}


@pytest.mark.parametrize("dataset", sorted(DATASETS))
def test_dataset(dataset: str) -> None:
    want = np.load(need(GOLDEN / f"{dataset}.npz"))
    need(DATA / (dataset + ".zarr" if dataset == "pusht-1ep" else dataset))
    episodes = list(DATASETS[dataset]())
    assert [e[0] for e in episodes] == list(want["episodes"])
    labels = skip_cli.annotate_many([(a, p, g) for _, a, p, g in episodes])
    for (name, _, p, g), got in zip(episodes, labels, strict=True):
        assert_exact(np.array([p is not None, g is not None]), want[f"{name}/uses"], "uses")
        for key in ("ratio", "bend"):
            assert_close(getattr(got, key), want[f"{name}/{key}"], f"{name}/{key}")
        for key in ("keyframe", "key", "next_key_start", "t_star", "segments"):
            assert_exact(getattr(got, key), want[f"{name}/{key}"], f"{name}/{key}")
        assert_close(np.float64(got.threshold), want[f"{name}/threshold"], f"{name}/threshold")
