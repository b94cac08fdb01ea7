"""Diffusion Policy / UMI zarr stores: v2 and v3, folders and .zarr.zip (SPEC section 7)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zarr

from fixtures.make_fixtures import make_fixtures
from skip_cli.sources import KeySelection, SourceError, detect, open_source
from skip_cli.sources import zarr as zarr_source
from skip_cli.sources.zarr import ZarrSource
from tests.conftest import DATA, need


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return make_fixtures(tmp_path_factory.mktemp("fixtures"))


def tree(root: Path) -> dict[str, str]:
    """Every file under ``root`` with the SHA-256 of its bytes."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("name", ["pusht_v2", "umi_v3", "umi_zip"])
def test_detected_and_split_at_episode_ends(name: str, fx: dict[str, Path]) -> None:
    path = fx[name]
    assert detect(path) is ZarrSource
    store: Any = zarr.storage.ZipStore(str(path), mode="r") if path.is_file() else str(path)
    root = zarr.open_group(store, mode="r")
    ends = root["meta/episode_ends"][:]
    action = root["data/action"][:]
    with open_source(path) as src:
        assert src.format == "zarr"
        assert src.episodes() == [f"episode_{i}" for i in range(len(ends))]
        start = 0
        for i, end in enumerate(ends):
            sig = src.read(i)
            assert np.array_equal(sig.actions, action[start:end])
            assert src.frames(i) == end - start
            start = end


def test_v2_store_keeps_its_metadata(fx: dict[str, Path]) -> None:
    before = tree(fx["pusht_v2"])
    assert "data/action/.zarray" in before
    with open_source(fx["pusht_v2"]) as src:
        for i in range(len(src.episodes())):
            src.read(i, KeySelection.parse(eef="data/state[0:2]"))
    after = tree(fx["pusht_v2"])
    assert after == before
    assert not any(name.endswith("zarr.json") for name in after)


def test_umi_defaults(fx: dict[str, Path]) -> None:
    with open_source(fx["umi_v3"]) as src:
        sig = src.read(1)
        assert sig.keys == {
            "actions": "data/action",
            "eef": "data/robot0_eef_pos",
            "gripper": "data/robot0_gripper_width",
        }
        assert sig.positions is not None and sig.positions.shape == (90, 3)
        assert sig.gripper is not None and sig.gripper.shape == (90, 1)


def test_real_pusht_store_is_read_in_place() -> None:
    path = need(DATA / "pusht-1ep.zarr")
    before = tree(path)
    with open_source(path) as src:
        sig = src.read(0, KeySelection.parse(eef="data/state[0:2]"))
        assert sig.actions.shape == (763, 2)
        assert sig.positions is not None and sig.positions.shape == (763, 2)
        assert sig.gripper is None
    assert tree(path) == before


def _store(path: Path, ends: list[int], chunk: int, zarr_format: int) -> np.ndarray[Any, Any]:
    rng = np.random.default_rng(7)
    action = rng.normal(size=(ends[-1], 3))
    root = zarr.open_group(str(path), mode="w", zarr_format=zarr_format)  # type: ignore[arg-type]
    root.create_array("data/action", data=action, chunks=(chunk, 3))
    root.create_array(
        "meta/episode_ends", data=np.asarray(ends, dtype=np.int64), chunks=(len(ends),)
    )
    return action


@pytest.mark.parametrize("zarr_format", [2, 3])
def test_block_reads_straddling_chunks(
    zarr_format: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Episodes that straddle chunk boundaries, read in order and out of order, equal slices."""
    monkeypatch.setattr(zarr_source, "BLOCK_BYTES", 7 * 3 * 8 * 2)  # two chunks per block
    ends = [5, 6, 19, 40, 41, 77, 90]
    action = _store(tmp_path / "s.zarr", ends, chunk=7, zarr_format=zarr_format)
    starts = [0, *ends[:-1]]
    with open_source(tmp_path / "s.zarr") as src:
        for order in (range(len(ends)), [6, 0, 3, 2, 5, 1, 4]):
            for i in order:
                assert np.array_equal(src.read(i).actions, action[starts[i] : ends[i]]), i


@pytest.mark.parametrize(
    ("ends", "match"),
    [
        ([10, 5], "non-decreasing"),
        ([], "no episodes"),
    ],
)
def test_bad_episode_ends(ends: list[int], match: str, tmp_path: Path) -> None:
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    root.create_array("data/action", data=np.zeros((10, 2)))
    root.create_array(
        "meta/episode_ends", data=np.asarray(ends, dtype=np.int64), chunks=(max(1, len(ends)),)
    )
    with pytest.raises(SourceError, match=match):
        open_source(tmp_path / "s.zarr")


def test_episode_ends_beyond_the_data(tmp_path: Path) -> None:
    _store(tmp_path / "s.zarr", [10, 20], chunk=8, zarr_format=3)
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="a")
    root["meta/episode_ends"][:] = [10, 25]
    with open_source(tmp_path / "s.zarr") as src:
        assert src.read(0).frames == 10
        with pytest.raises(SourceError, match=r"episode_1: key data/action: holds 20 rows.*25"):
            src.read(1)


def test_zip_is_opened_read_only(fx: dict[str, Path]) -> None:
    before = fx["umi_zip"].read_bytes()
    with open_source(fx["umi_zip"]) as src:
        src.read(2)
    assert fx["umi_zip"].read_bytes() == before
    assert os.access(fx["umi_zip"], os.R_OK)
