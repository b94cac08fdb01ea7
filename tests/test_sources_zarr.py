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


def test_unsigned_episode_ends_past_any_frame_count(tmp_path: Path) -> None:
    """uint64 ends past 2**63 wrapped to negative int64 and were called an empty episode."""
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    root.create_array("data/action", data=np.zeros((100, 2)))
    root.create_array("meta/episode_ends", data=np.array([50, 100, 2**63 + 5], dtype=np.uint64))
    with pytest.raises(SourceError, match=r"episode_ends: holds 9223372036854775813, past any"):
        open_source(tmp_path / "s.zarr")


def test_episode_ends_beyond_the_data(tmp_path: Path) -> None:
    _store(tmp_path / "s.zarr", [10, 20], chunk=8, zarr_format=3)
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="a")
    root["meta/episode_ends"][:] = [10, 25]
    with open_source(tmp_path / "s.zarr") as src:
        assert src.read(0).frames == 10
        with pytest.raises(SourceError, match=r"episode_1: key data/action: holds 20 rows.*25"):
            src.read(1)


def test_data_past_the_last_episode_end_is_refused(tmp_path: Path) -> None:
    """A ReplayBuffer's arrays end where its episodes do: 5 rows past the last end were left
    out of the labels without a word."""
    _store(tmp_path / "s.zarr", [10, 25], chunk=8, zarr_format=3)
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="a")
    root["meta/episode_ends"][:] = [10, 20]
    with (
        open_source(tmp_path / "s.zarr") as src,
        pytest.raises(
            SourceError, match=r"data/action: holds 25 rows but meta/episode_ends ends at 20: rows"
        ),
    ):
        src.read_many([0, 1])


def test_a_huge_declared_array_is_one_error(tmp_path: Path) -> None:
    """Its rows' block was a MemoryError traceback (zarr's own read path caught it)."""
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    root.create_array("data/action", shape=(10**12, 2), dtype="f4", chunks=(10**6, 2))
    root.create_array("meta/episode_ends", data=np.array([10**12]))
    with (
        open_source(tmp_path / "s.zarr") as src,
        pytest.raises(SourceError, match=r"cannot read rows 0:1000000000000 \(MemoryError"),
    ):
        src.read(0)


def test_a_damaged_shard_is_one_line_without_asyncio_after_it(tmp_path: Path) -> None:
    """zarr's other reads of a block were still in flight when one failed: its exit hook
    destroyed them, and asyncio printed up to 75 lines after the error line."""
    from tests.conftest import run_annotate

    rng = np.random.default_rng(3)
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w", zarr_format=3)
    action = np.cumsum(rng.normal(size=(763, 2)), axis=0).astype(np.float32)
    root.create_array("data/action", data=action, chunks=(10, 2), shards=(100, 2))
    root.create_array("meta/episode_ends", data=np.array([200, 400, 763]))
    shard = tmp_path / "s.zarr" / "data" / "action" / "c" / "1" / "0"
    shard.write_bytes(shard.read_bytes()[:-10])
    for _ in range(4):  # the lines came in some runs only
        done = run_annotate(tmp_path / "s.zarr", "--out", tmp_path / "o.zarr")
        assert done.returncode == 2
        assert done.stderr.count("\n") == 1, done.stderr
        assert "key data/action: cannot read rows" in done.stderr


def test_zip_is_opened_read_only(fx: dict[str, Path]) -> None:
    before = fx["umi_zip"].read_bytes()
    with open_source(fx["umi_zip"]) as src:
        src.read(2)
    assert fx["umi_zip"].read_bytes() == before
    assert os.access(fx["umi_zip"], os.R_OK)


def _codec_array(root: Any, name: str, data: np.ndarray, codec: str, chunk: int) -> Any:
    """``data`` stored under ``name`` with the codec (and zarr format) ``codec`` names."""
    from zarr.codecs import BloscCodec, ZstdCodec

    kwargs: dict[str, Any] = {"chunks": (chunk, *data.shape[1:])}
    if codec == "v3-zstd":
        kwargs["compressors"] = ZstdCodec(level=1)
    elif codec == "v3-blosc":
        kwargs["compressors"] = BloscCodec(cname="lz4", shuffle="bitshuffle")
    elif codec == "v3-raw":
        kwargs["compressors"] = None
    elif codec == "v2-blosc":
        import numcodecs

        kwargs["compressors"] = numcodecs.Blosc(cname="zstd", shuffle=numcodecs.Blosc.BITSHUFFLE)
    elif codec == "v2-raw":
        kwargs["compressors"] = None
    arr = root.create_array(name, shape=data.shape, dtype=data.dtype, fill_value=0, **kwargs)
    arr[...] = data
    return arr


@pytest.mark.parametrize("codec", ["v3-zstd", "v3-blosc", "v3-raw", "v2-blosc", "v2-raw"])
@pytest.mark.parametrize("dtype", ["float64", "float32", "int16", "bool"])
def test_direct_chunk_reads_equal_zarr(codec: str, dtype: str, tmp_path: Path) -> None:
    # Local stores of plain codecs are decoded straight from their chunk files: the rows
    # equal zarr's, missing chunks (all fill value) included.
    rng = np.random.default_rng(11)
    data = (rng.normal(0, 3, (200, 3)) * (rng.random((200, 1)) > 0.1)).astype(dtype)
    data[70:105] = 0  # whole chunks of the fill value are not stored
    fmt = 2 if codec.startswith("v2") else 3
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w", zarr_format=fmt)
    arr = _codec_array(root, "data/x", data, codec, chunk=16)
    assert not (tmp_path / "s.zarr/data/x" / arr.metadata.encode_chunk_key((5, 0))).exists()
    direct = zarr_source._DirectRows.open(arr)
    assert direct is not None
    for lo, hi in [(0, 200), (16, 40), (64, 112), (192, 200), (0, 1)]:
        got = direct.read(lo, hi)
        assert got is not None and got.dtype == data.dtype
        np.testing.assert_array_equal(got, data[lo:hi])


def test_direct_reads_leave_other_layouts_to_zarr(fx: dict[str, Path], tmp_path: Path) -> None:
    from zarr.codecs import GzipCodec

    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    data = np.arange(60.0).reshape(20, 3)
    cols = root.create_array("by_columns", data=data, chunks=(5, 1))
    gzip = root.create_array("gzip", data=data, chunks=(5, 3), compressors=GzipCodec())
    sharded = root.create_array("sharded", data=data, chunks=(5, 3), shards=(10, 3))
    v2 = zarr.open_group(str(tmp_path / "v2.zarr"), mode="w", zarr_format=2)
    no_fill = v2.create_array("x", shape=(20, 3), chunks=(5, 3), dtype="f8", fill_value=None)
    no_fill[:5] = 1.0
    for arr in (cols, gzip, sharded, no_fill):
        assert zarr_source._DirectRows.open(arr) is None
    with zarr.storage.ZipStore(str(fx["umi_zip"]), mode="r") as store:
        zipped = zarr.open_group(store, mode="r")["data/action"]
        assert zarr_source._DirectRows.open(zipped) is None


def test_a_corrupt_chunk_is_left_to_zarr(tmp_path: Path) -> None:
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    arr = root.create_array("data/action", data=np.ones((40, 2)), chunks=(10, 2))
    direct = zarr_source._DirectRows.open(arr)
    assert direct is not None
    chunk = tmp_path / "s.zarr/data/action" / arr.metadata.encode_chunk_key((1, 0))
    chunk.write_bytes(b"not zstd")
    assert direct.read(0, 40) is None
    np.testing.assert_array_equal(direct.read(20, 40), np.ones((20, 2)))
    # A valid frame of fewer rows than the chunk is refused too (never half-filled rows).
    import numcodecs

    chunk.write_bytes(numcodecs.Zstd().encode(np.full((5, 2), 2.0)))
    assert direct.read(0, 40) is None
    with pytest.raises(ValueError):
        arr[0:40]


def test_a_file_that_is_no_zip_opened_as_zarr_is_one_error(tmp_path: Path) -> None:
    """skip-view opens its --source in the format the labels record: a file that is no zip
    raised an AttributeError from closing the zip store that never opened."""
    from skip_cli.sources import SourceError, open_source

    path = tmp_path / "notzip.zarr.zip"
    path.write_text("not a zip")
    with pytest.raises(SourceError, match="cannot read as a zarr store"):
        open_source(path, format="zarr")
