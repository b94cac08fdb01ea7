"""LeRobot v2.1 and v3.0 datasets (SPEC section 7): read with pyarrow, labeled like HDF5."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from fixtures.make_fixtures_lerobot_mcap import EPISODES, make_arrays, make_bad, make_fixtures
from skip_cli import labels
from skip_cli.commands.annotate import app
from skip_cli.sources import KeySelection, SourceError, detect, open_source
from skip_cli.sources.lerobot import LeRobotSource
from tests.conftest import (
    DATA,
    GOLDEN,
    assert_store_matches_golden,
    need,
)

SO101 = DATA / "lerobot-so101-record-test"
LABEL_ARRAYS = ("key", "ratio", "bend", "keyframe", "next_key_start", "t_star", "segments")


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return make_fixtures(tmp_path_factory.mktemp("lerobot_fixtures"))


def annotate(source: Path, out: Path, *args: str) -> labels.Labels:
    result = CliRunner().invoke(
        app, [str(source), "--out", str(out), "--quiet", "--workers", "1", *args]
    )
    assert result.exit_code == 0, result.output
    return labels.open(out)


def refused(source: Path, out: Path, *names: str) -> str:
    """The CLI refuses ``source`` with one line holding ``names``, exit 2, nothing written."""
    result = CliRunner().invoke(app, [str(source), "--out", str(out), "--workers", "1"])
    assert result.exit_code == 2, result.output
    line = result.stderr.strip()
    assert "\n" not in line and line.startswith("skip-annotate: error: "), line
    for name in names:
        assert name in line, (name, line)
    assert not out.exists()
    return line


@pytest.mark.parametrize("name", ["lerobot_v21", "lerobot_v30"])
def test_episodes_and_columns(name: str, fx: dict[str, Path]) -> None:
    arrays = make_arrays()
    assert detect(fx[name]) is LeRobotSource
    with open_source(fx[name]) as src:
        assert src.format == "lerobot"
        assert src.episodes() == [f"episode_{i}" for i in range(len(EPISODES))]
        assert "action" in src.keys(0) and "observation.state" in src.keys(0)
        for i, ep in enumerate(arrays):
            sig = src.read(i)
            assert sig.actions.dtype == np.float32 and sig.actions.shape == (len(ep["actions"]), 7)
            np.testing.assert_array_equal(sig.actions, ep["actions"])
            # Joint space: no default eef; the binary last action column is the gripper.
            assert sig.positions is None
            assert sig.keys == {"actions": "action", "eef": None, "gripper": "action[-1]"}
            state = src.read_array(i, "observation.state")
            assert state is not None
            np.testing.assert_array_equal(state, np.concatenate([ep["eef"], ep["joints"]], 1))
            assert src.frames(i) == len(ep["actions"])
            assert src.read_array(i, "no.such.column") is None


@pytest.mark.parametrize("name", ["lerobot_v21", "lerobot_v30"])
def test_labels_equal_the_hdf5_fixtures(name: str, fx: dict[str, Path], tmp_path: Path) -> None:
    ref = annotate(fx["reference"], tmp_path / "ref.zarr")
    got = annotate(fx[name], tmp_path / "got.zarr", "--eef", "observation.state[0:3]")
    assert got.names == [f"episode_{i}" for i in range(len(EPISODES))]
    assert got.keys["eef"] == "observation.state[0:3]" and got.keys["gripper"] == "action[-1]"
    for a, b in zip(ref, got, strict=True):
        assert b.frames == a.frames
        for arr in LABEL_ARRAYS:
            np.testing.assert_array_equal(getattr(b, arr), getattr(a, arr), err_msg=arr)
        assert b.threshold == a.threshold


def test_v30_episodes_share_a_data_file(fx: dict[str, Path]) -> None:
    """Episodes 0 and 1 are rows of one file, found through dataset_from_index."""
    files = sorted((fx["lerobot_v30"] / "data").rglob("*.parquet"))
    assert [pq.read_metadata(f).num_rows for f in files] == [
        EPISODES[0][2] + EPISODES[1][2],
        EPISODES[2][2],
    ]
    with LeRobotSource(fx["lerobot_v30"]) as src:
        assert isinstance(src, LeRobotSource)
        assert src.episode_file(0) == src.episode_file(1) != src.episode_file(2)
        index = src.read_array(1, "episode_index")
        assert index is not None and set(index.reshape(-1).tolist()) == {1}


def test_v30_rows_out_of_order_are_refused(fx: dict[str, Path], tmp_path: Path) -> None:
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "shuffled")
    data = root / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(data)
    pq.write_table(table.take(np.arange(table.num_rows)[::-1].copy()), data)
    refused(root, tmp_path / "o.zarr", "file-000.parquet", "episode_0", "index")


def test_v30_rows_out_of_order_inside_an_episode_are_refused(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """The episode's first and last rows in place and the middle reversed: every row's
    index is checked, not only the ends (those frames were labeled out of time order)."""
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "middle")
    data = root / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(data)
    order = np.arange(table.num_rows)
    order[2:20] = order[2:20][::-1]
    pq.write_table(table.take(order), data)
    refused(root, tmp_path / "o.zarr", "file-000.parquet", "episode_0", "key index")


# -- bad input --------------------------------------------------------------------------


def test_metadata_listing_missing_files(tmp_path: Path) -> None:
    src = make_bad(tmp_path / "partial", "lerobot_missing_files")
    info = json.loads((src / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 100
    refused(src, tmp_path / "o.zarr", str(src), "lists 100 episodes", "97 of their data files")


def test_info_counts_more_episodes_than_listed(tmp_path: Path) -> None:
    src = make_bad(tmp_path / "partial", "lerobot_total_mismatch")
    refused(src, tmp_path / "o.zarr", "total_episodes", "info.json says 100", "lists 3")


def test_parquet_without_action(tmp_path: Path) -> None:
    src = make_bad(tmp_path / "noaction", "lerobot_no_action")
    line = refused(src, tmp_path / "o.zarr", "episode_000001.parquet", "episode_1", "action")
    assert "observation.state" in line  # the columns it does hold


def test_damaged_parquet(fx: dict[str, Path], tmp_path: Path) -> None:
    root = shutil.copytree(fx["lerobot_v21"], tmp_path / "damaged")
    path = root / "data" / "chunk-000" / "episode_000002.parquet"
    path.write_bytes(path.read_bytes()[:100])
    refused(root, tmp_path / "o.zarr", "episode_000002.parquet", "episode_2", "parquet")


def test_episode_metadata_without_its_columns(fx: dict[str, Path], tmp_path: Path) -> None:
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "nolength")
    (meta,) = sorted((root / "meta" / "episodes").rglob("*.parquet"))
    table = pq.read_table(meta)
    pq.write_table(table.drop_columns(["length"]), meta)
    line = refused(root, tmp_path / "o.zarr", meta.name, "lacks the episode columns", "length")
    assert "Traceback" not in line


def _edit_v30_metadata(root: Path, **columns: list[int]) -> Path:
    """Replace int64 columns of the v3.0 episode metadata; returns its file."""
    import pyarrow as pa

    (meta,) = sorted((root / "meta" / "episodes").rglob("*.parquet"))
    table = pq.read_table(meta)
    for name, values in columns.items():
        i = table.column_names.index(name)
        table = table.set_column(i, name, pa.array(values, type=pa.int64()))
    pq.write_table(table, meta)
    return meta


@pytest.mark.parametrize("column", ["episode_index", "length", "dataset_from_index"])
def test_v30_metadata_with_a_null_is_one_line(
    column: str, fx: dict[str, Path], tmp_path: Path
) -> None:
    import pyarrow as pa

    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "nulls")
    (meta,) = sorted((root / "meta" / "episodes").rglob("*.parquet"))
    table = pq.read_table(meta)
    values = table[column].to_pylist()
    values[1] = None
    i = table.column_names.index(column)
    pq.write_table(table.set_column(i, column, pa.array(values, type=pa.int64())), meta)
    refused(root, tmp_path / "o.zarr", meta.name, f"key {column}", "row 1", "None")


def test_v30_data_file_with_a_null_index_is_one_line(fx: dict[str, Path], tmp_path: Path) -> None:
    import pyarrow as pa

    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "nullindex")
    data = root / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(data)
    values = table["index"].to_pylist()
    values[0] = None
    i = table.column_names.index("index")
    pq.write_table(table.set_column(i, "index", pa.array(values, type=pa.int64())), data)
    refused(root, tmp_path / "o.zarr", "file-000.parquet", "episode_0", "key index", "None")


def test_v30_length_that_disagrees_with_its_index_range(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "longer")
    lengths = pq.read_table(next((root / "meta" / "episodes").rglob("*.parquet")))["length"]
    first = lengths.to_pylist()
    meta = _edit_v30_metadata(root, length=[first[0] + 5, *first[1:]])
    refused(root, tmp_path / "o.zarr", meta.name, "key length", f"length {first[0] + 5}")


def test_v30_episode_spanning_another_episodes_rows(fx: dict[str, Path], tmp_path: Path) -> None:
    # Lengths and ranges agree, the file's rows are all listed and the global index runs on:
    # only the rows' own episode_index shows that episode 0 takes 5 frames of episode 1
    # (the two share a data file).
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "overlap")
    table = pq.read_table(next((root / "meta" / "episodes").rglob("*.parquet")))
    length = table["length"].to_pylist()
    start = table["dataset_from_index"].to_pylist()
    end = table["dataset_to_index"].to_pylist()
    _edit_v30_metadata(
        root,
        length=[length[0] + 5, length[1] - 5, *length[2:]],
        dataset_from_index=[start[0], start[1] + 5, *start[2:]],
        dataset_to_index=[end[0] + 5, *end[1:]],
    )
    line = refused(root, tmp_path / "o.zarr", "episode_0", "key episode_index", "episode_index 1")
    assert f"frame {length[0]}" in line


def test_v30_episodes_that_leave_rows_of_their_file_out(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "shorter")
    table = pq.read_table(next((root / "meta" / "episodes").rglob("*.parquet")))
    length = table["length"].to_pylist()
    end = table["dataset_to_index"].to_pylist()
    _edit_v30_metadata(
        root, length=[length[0] - 5, *length[1:]], dataset_to_index=[end[0] - 5, *end[1:]]
    )
    refused(root, tmp_path / "o.zarr", "file-000.parquet", "episode_0", "frames in all")


def test_v30_episode_listed_twice(fx: dict[str, Path], tmp_path: Path) -> None:
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "twice")
    table = pq.read_table(next((root / "meta" / "episodes").rglob("*.parquet")))
    index = table["episode_index"].to_pylist()
    _edit_v30_metadata(root, episode_index=[index[0], index[0], *index[2:]])
    refused(root, tmp_path / "o.zarr", "key episode_index", f"episode_index {index[0]}", "twice")


def test_v21_rows_of_another_episode(fx: dict[str, Path], tmp_path: Path) -> None:
    import pyarrow as pa

    root = shutil.copytree(fx["lerobot_v21"], tmp_path / "moved")
    path = root / "data" / "chunk-000" / "episode_000001.parquet"
    table = pq.read_table(path)
    i = table.column_names.index("episode_index")
    wrong = pa.array(np.full(table.num_rows, 5, dtype=np.int64))
    pq.write_table(table.set_column(i, "episode_index", wrong), path)
    refused(root, tmp_path / "o.zarr", "episode_1", "key episode_index", "frame 0", "index 5")


@pytest.mark.parametrize("order", ["reversed", "shuffled"])
def test_v21_rows_out_of_frame_order_are_refused(
    order: str, fx: dict[str, Path], tmp_path: Path
) -> None:
    """v2.1 places an episode by its file alone: rows written out of frame order were
    labeled in file order, exit 0 (v3.0's index check refused them)."""
    import pyarrow as pa

    root = shutil.copytree(fx["lerobot_v21"], tmp_path / "unsorted")
    path = root / "data" / "chunk-000" / "episode_000000.parquet"
    table = pq.read_table(path)
    rows = (
        np.arange(table.num_rows)[::-1]
        if order == "reversed"
        else np.roll(np.arange(table.num_rows), 3)
    )
    pq.write_table(table.take(pa.array(rows)), path)
    refused(root, tmp_path / "o.zarr", "episode_0", "key frame_index", "unsorted data file")


def test_v21_frame_index_may_start_past_zero(fx: dict[str, Path], tmp_path: Path) -> None:
    """A trimmed v2.1 copy numbers an episode's rows from its first kept frame: rows that
    count up by one are in order, whatever the first number."""
    import pyarrow as pa

    root = shutil.copytree(fx["lerobot_v21"], tmp_path / "trimmed")
    path = root / "data" / "chunk-000" / "episode_000001.parquet"
    table = pq.read_table(path)
    i = table.column_names.index("frame_index")
    later = pa.array(np.arange(40, 40 + table.num_rows, dtype=np.int64))
    pq.write_table(table.set_column(i, "frame_index", later), path)
    got = annotate(root, tmp_path / "o.zarr")
    ref = annotate(fx["lerobot_v21"], tmp_path / "ref.zarr")
    assert got.names == ref.names
    for a, b in zip(ref, got, strict=True):
        assert b.frames == a.frames
        for name in LABEL_ARRAYS:
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)
    # A null is no frame number: one line (NumPy's cast warned twice before it).
    nulls = pa.array([0, 1, None, *range(3, table.num_rows)], type=pa.int64())
    pq.write_table(table.set_column(i, "frame_index", nulls), path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        refused(root, tmp_path / "null.zarr", "episode_1", "key frame_index", "unsorted data file")
    assert not caught, [str(w.message) for w in caught]
    # A gap is still out of order.
    gap = np.arange(table.num_rows, dtype=np.int64)
    gap[5:] += 1
    pq.write_table(table.set_column(i, "frame_index", pa.array(gap)), path)
    refused(root, tmp_path / "gap.zarr", "episode_1", "key frame_index", "unsorted data file")


def test_v21_episode_listed_twice(fx: dict[str, Path], tmp_path: Path) -> None:
    root = shutil.copytree(fx["lerobot_v21"], tmp_path / "twice")
    listing = root / "meta" / "episodes.jsonl"
    lines = listing.read_text().splitlines()
    listing.write_text("\n".join([*lines, lines[1]]) + "\n")
    info = json.loads((root / "meta" / "info.json").read_text())
    info["total_episodes"] = len(lines) + 1
    (root / "meta" / "info.json").write_text(json.dumps(info))
    refused(root, tmp_path / "o.zarr", "episodes.jsonl", "episode_index 1", "twice")


def _rewrite_column(path: Path, name: str, rows: list[Any]) -> None:
    """Replace one column of a parquet file by a variable-length list column of ``rows``."""
    import pyarrow as pa

    table = pq.read_table(path)
    column = pa.array(rows, type=pa.list_(pa.float32()))
    pq.write_table(table.set_column(table.column_names.index(name), name, column), path)


def test_variable_length_lists_of_one_width_read_as_fixed(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    # A list<float> column whose rows all have one length reads as the fixed-size one.
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "lists")
    for path in sorted((root / "data").rglob("*.parquet")):
        rows = pq.read_table(path).column("action").to_pylist()
        _rewrite_column(path, "action", rows)
        assert str(pq.read_schema(path).field("action").type).startswith("list<")
    got = annotate(root, tmp_path / "lists.zarr")
    want = annotate(fx["lerobot_v30"], tmp_path / "fixed.zarr")
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a.ratio, b.ratio)
        np.testing.assert_array_equal(a.key, b.key)
        np.testing.assert_array_equal(a.t_star, b.t_star)


def test_rows_of_different_list_lengths_name_the_episode(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "ragged")
    path = sorted((root / "data").rglob("*.parquet"))[0]
    table = pq.read_table(path)
    rows = table.column("action").to_pylist()
    episodes = table.column("episode_index").to_pylist()
    episode = episodes[-1]  # the file's last episode: the ones before it read as usual
    bad = episodes.index(episode) + 3  # its fourth frame
    rows[bad] = rows[bad][:-1]
    _rewrite_column(path, "action", rows)
    line = refused(
        root, tmp_path / "o.zarr", f"episode_{episode}", "key action", "different lengths"
    )
    assert "at frame 3" in line


def test_a_null_action_is_a_non_finite_value(fx: dict[str, Path], tmp_path: Path) -> None:
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "null")
    path = sorted((root / "data").rglob("*.parquet"))[0]
    table = pq.read_table(path)
    rows = table.column("action").to_pylist()
    episode = table.column("episode_index").to_pylist()[-1]
    rows[table.column("episode_index").to_pylist().index(episode) + 5][2] = None
    _rewrite_column(path, "action", rows)
    refused(root, tmp_path / "o.zarr", f"episode_{episode}", "action", "non-finite", "frame 5")


@pytest.mark.parametrize("name", ["lerobot_v21", "lerobot_v30"])
@pytest.mark.parametrize("fixed", [True, False])
def test_a_null_action_row_is_one_line(
    name: str, fixed: bool, fx: dict[str, Path], tmp_path: Path
) -> None:
    """A whole null row (not a null inside a row) in a fixed-size or variable list column."""
    import pyarrow as pa

    root = shutil.copytree(fx[name], tmp_path / "null_row")
    path = sorted((root / "data").rglob("*.parquet"))[-1]
    table = pq.read_table(path)
    kind = table.schema.field("action").type
    rows = table.column("action").to_pylist()
    episode = table.column("episode_index").to_pylist()[-1]
    rows[table.column("episode_index").to_pylist().index(episode) + 3] = None
    column = pa.array(rows, type=kind if fixed else pa.list_(pa.float32()))
    pq.write_table(table.set_column(table.column_names.index("action"), "action", column), path)
    line = refused(root, tmp_path / "o.zarr", f"episode_{episode}", "key action", "null")
    assert "at frame 3" in line


def test_unknown_codebase_version(fx: dict[str, Path], tmp_path: Path) -> None:
    root = shutil.copytree(fx["lerobot_v21"], tmp_path / "old")
    info = json.loads((root / "meta" / "info.json").read_text())
    info["codebase_version"] = "v1.6"
    (root / "meta" / "info.json").write_text(json.dumps(info))
    refused(root, tmp_path / "o.zarr", "codebase_version", "v1.6")


@pytest.mark.parametrize(
    ("name", "field", "value"),
    [("lerobot_v21", "data_path", 5), ("lerobot_v30", "data_path", ["a"]),
     ("lerobot_v21", "chunks_size", "many"), ("lerobot_v21", "chunks_size", -2),
     # 0 was taken as unset (1000); a features list failed in dict() with a TypeError.
     ("lerobot_v21", "chunks_size", 0), ("lerobot_v30", "features", [1, 2])],
)  # fmt: skip
def test_info_fields_of_the_wrong_kind_are_one_line(
    name: str, field: str, value: object, fx: dict[str, Path], tmp_path: Path
) -> None:
    root = shutil.copytree(fx[name], tmp_path / "info")
    info = json.loads((root / "meta" / "info.json").read_text())
    info[field] = value
    (root / "meta" / "info.json").write_text(json.dumps(info))
    shown = repr(value) if field != "features" else "is a list"
    refused(root, tmp_path / "o.zarr", "info.json", f"key {field}", shown)


@pytest.mark.parametrize(
    ("name", "template", "says"),
    [
        # An attribute of a field: an AttributeError traceback.
        ("lerobot_v21", "data/chunk-{episode_chunk.foo}/x.parquet", "cannot be filled in"),
        ("lerobot_v30", "data/chunk-{chunk_index.real.foo}/x.parquet", "cannot be filled in"),
        # A file outside the dataset folder was read.
        ("lerobot_v21", "/etc/hostname", "outside the dataset folder"),
        # A width of a gigabyte (a line of that size), or past memory (a MemoryError).
        ("lerobot_v21", "{episode_index:999999999}", "at most a width of two digits"),
        ("lerobot_v30", "{file_index:4611686018427387904}", "at most a width of two digits"),
        ("lerobot_v21", "data/{episode_index!r}.parquet", "at most a width of two digits"),
        ("lerobot_v30", "data/{chunk}.parquet", "is none of {chunk_index}, {file_index}"),
        ("lerobot_v21", "data/{episode_index", "cannot be filled in"),
        ("lerobot_v30", "../../{chunk_index}/{file_index}.parquet", "outside the dataset folder"),
    ],
)
def test_a_data_path_that_cannot_give_a_file_of_the_dataset_is_one_line(
    name: str, template: str, says: str, fx: dict[str, Path], tmp_path: Path
) -> None:
    root = shutil.copytree(fx[name], tmp_path / "info")
    info = json.loads((root / "meta" / "info.json").read_text())
    info["data_path"] = template
    (root / "meta" / "info.json").write_text(json.dumps(info))
    refused(root, tmp_path / "o.zarr", "info.json", "key data_path", says)


@pytest.mark.parametrize(
    ("damage", "says"),
    [
        (b"\xff\xfe not text\n", "cannot read"),  # a UnicodeDecodeError traceback
        (b'["' * 100_000 + b"\n", "line 4"),  # json's RecursionError
        (b'{"episode_index": 2.7, "length": 10}\n', "episode_index is 2.7"),  # truncated to 2
    ],
)
def test_a_damaged_v21_episode_listing_is_one_line(
    damage: bytes, says: str, fx: dict[str, Path], tmp_path: Path
) -> None:
    root = shutil.copytree(fx["lerobot_v21"], tmp_path / "listing")
    listing = root / "meta" / "episodes.jsonl"
    listing.write_bytes(listing.read_bytes() + damage)
    refused(root, tmp_path / "o.zarr", "episodes.jsonl", says)


def test_selected_column_missing_is_an_error(fx: dict[str, Path]) -> None:
    with open_source(fx["lerobot_v21"]) as src, pytest.raises(SourceError, match="no such array"):
        src.read(0, KeySelection.parse(eef="observation.eef"))


# -- the real dataset ---------------------------------------------------------------------


def test_so101_golden_through_the_cli(tmp_path: Path) -> None:
    need(SO101)
    golden = np.load(need(GOLDEN / "lerobot-so101-record-test.npz"))
    store = annotate(SO101, tmp_path / "so101.zarr")
    assert store.keys == {"actions": "action", "eef": None, "gripper": None, "dims": None}
    assert_store_matches_golden(store, golden, "so101")


def test_so101_defaults_find_what_the_golden_used() -> None:
    golden = np.load(need(GOLDEN / "lerobot-so101-record-test.npz"))
    with open_source(need(SO101)) as src:
        assert src.format == "lerobot"
        assert src.episodes() == [str(n) for n in golden["episodes"]]
        for i, ep in enumerate(src.episodes()):
            sig = src.read(i)
            uses = golden[f"{ep}/uses"]
            assert (sig.positions is not None) == bool(uses[0])
            # The SO-101 gripper is continuous (0-100): no binary-like fallback.
            assert (sig.gripper is not None) == bool(uses[1])
            assert sig.actions.shape == (src.frames(i), 6)


@pytest.mark.parametrize(
    ("name", "victim", "says"),
    [
        ("lerobot_v21", "meta/episodes.jsonl", "FIFO"),
        ("lerobot_v21", "data/chunk-000/episode_000001.parquet", "missing"),  # no file
        ("lerobot_v30", "meta/info.json", "unknown layout"),  # no LeRobot dataset then
    ],
)
def test_a_fifo_where_a_file_is_read_is_refused_not_waited_on(
    name: str, victim: str, says: str, fx: dict[str, Path], tmp_path: Path
) -> None:
    """Reading a FIFO waits for a writer, forever: the command hung."""
    import os

    root = shutil.copytree(fx[name], tmp_path / "fifo")
    (root / victim).unlink()
    os.mkfifo(root / victim)
    refused(root, tmp_path / "o.zarr", victim, says)


def test_v30_episodes_whose_rows_overlap_are_refused(fx: dict[str, Path], tmp_path: Path) -> None:
    """Episode 1 placed 5 rows early overlaps episode 0 (their lengths still sum to the
    file's rows, and the global index runs on): with no episode_index column in the data
    to show it, the 5 rows were labeled twice and the file's last 5 in none, exit 0."""
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "overlap")
    data = root / "data" / "chunk-000" / "file-000.parquet"
    pq.write_table(pq.read_table(data).drop_columns(["episode_index"]), data)
    table = pq.read_table(next((root / "meta" / "episodes").rglob("*.parquet")))
    start = table["dataset_from_index"].to_pylist()
    end = table["dataset_to_index"].to_pylist()
    length = table["length"].to_pylist()
    meta = _edit_v30_metadata(
        root,
        dataset_from_index=[start[0], start[1] - 5, *start[2:]],
        dataset_to_index=[end[0], end[1] - 5, *end[2:]],
    )
    first, second = f"{start[0]}:{start[0] + length[0]}", f"{start[1] - 5}:{end[1] - 5}"
    refused(root, tmp_path / "o.zarr", meta.parent.parent.name, "key dataset_from_index",
            "episodes 0 and 1 overlap in data/chunk-000/file-000.parquet",
            f"rows {first} and {second}")  # fmt: skip


def test_v30_indices_stored_as_floats_are_read(fx: dict[str, Path], tmp_path: Path) -> None:
    """Integral floats are taken for the metadata's counts and positions, as in v2.1; a
    float chunk_index or file_index failed to fill the data path in."""
    import pyarrow as pa

    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "floats")
    (meta,) = sorted((root / "meta" / "episodes").rglob("*.parquet"))
    table = pq.read_table(meta)
    for name in ["data/chunk_index", "data/file_index", "length"]:
        i = table.column_names.index(name)
        table = table.set_column(i, name, table[name].cast(pa.float64()))
    pq.write_table(table, meta)
    want = annotate(fx["lerobot_v30"], tmp_path / "want.zarr")
    got = annotate(root, tmp_path / "got.zarr")
    assert got.names == want.names and len(got.names) == len(EPISODES)
    np.testing.assert_array_equal(got.array("key"), want.array("key"))


@pytest.mark.parametrize("total", ["5", True, 2.5, -1])
def test_a_total_episodes_that_is_no_count_is_one_line(
    total: object, fx: dict[str, Path], tmp_path: Path
) -> None:
    """A string or a float skipped the partial-download check; ``true`` was "True episodes"."""
    root = shutil.copytree(fx["lerobot_v30"], tmp_path / "total")
    info = json.loads((root / "meta" / "info.json").read_text())
    info["total_episodes"] = total
    (root / "meta" / "info.json").write_text(json.dumps(info))
    refused(root, tmp_path / "o.zarr", "info.json", "key total_episodes",
            f"total_episodes is {total!r}, not a non-negative integer")  # fmt: skip
