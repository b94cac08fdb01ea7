"""labels.zarr schema v1 (SPEC section 5): the writer, the attributes, and ``labels.open``."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

import skip_cli
from fixtures.make_fixtures import make_fixtures
from skip_cli import labels
from skip_cli.commands.annotate import app
from skip_cli.labels import OutputError
from skip_cli.sources import SourceError
from tests.conftest import assert_exact, run_annotate


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return make_fixtures(tmp_path_factory.mktemp("fixtures"))


def annotate(*args: object) -> None:
    result = CliRunner().invoke(app, [str(a) for a in args] + ["--quiet", "--workers", "1"])
    assert result.exit_code == 0, result.output + result.stderr


@pytest.fixture(scope="module")
def store(fx: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("labels") / "labels.zarr"
    annotate(fx["robomimic"], "--out", out)
    return out


def _reject_constant(name: str) -> Any:
    raise ValueError(f"not strict JSON: {name}")


def test_group_is_zarr_v3_with_strict_json(store: Path) -> None:
    meta = json.loads((store / "zarr.json").read_text(), parse_constant=_reject_constant)
    assert meta["zarr_format"] == 3
    assert meta["node_type"] == "group"
    for sub in ("key", "episodes/name", "segments/bounds"):
        assert json.loads((store / sub / "zarr.json").read_text())["zarr_format"] == 3


def test_names_use_the_vlen_utf8_codec(store: Path) -> None:
    meta = json.loads((store / "episodes" / "name" / "zarr.json").read_text())
    assert meta["data_type"] == "string"
    assert meta["codecs"][0]["name"] == "vlen-utf8"


def test_arrays_dtypes_and_shapes(store: Path) -> None:
    lab = labels.open(store)
    n = lab.frames
    assert n == 350
    want = {
        "key": (np.bool_, (n,)),
        "ratio": (np.float32, (n,)),
        "bend": (np.float32, (n,)),
        "keyframe": (np.bool_, (n,)),
        "next_key_start": (np.int64, (n,)),
        "t_star": (np.int64, (n,)),
        "episodes/ends": (np.int64, (4,)),
        "episodes/threshold": (np.float64, (4,)),
        "segments/ends": (np.int64, (4,)),
    }
    for name, (dtype, shape) in want.items():
        arr = lab.array(name)
        assert arr.dtype == dtype, name
        assert arr.shape == shape, name
    bounds = lab.array("segments/bounds")
    assert bounds.dtype == np.int64 and bounds.shape == (int(lab.array("segments/ends")[-1]), 2)
    assert [str(s) for s in lab.array("episodes/name")] == ["demo_0", "demo_1", "demo_2", "demo_10"]
    # A group, or no name, is no array: one SourceError (zarr raised a TypeError).
    for name in ("episodes", "segments", "", "nope", "key/more"):
        with pytest.raises(SourceError, match=f"no array {name!r} in the labels"):
            lab.array(name)


def test_attribute_key_sets_are_the_documented_ones(store: Path) -> None:
    attrs = labels.open(store).attrs
    assert set(attrs) == set(labels.ATTR_KEYS)
    assert set(attrs["params"]) == set(labels.PARAM_KEYS)
    assert set(attrs["source"]) == set(labels.SOURCE_KEYS) == {"path", "format", "size", "sha256"}
    assert set(attrs["keys"]) == set(labels.KEYS_KEYS) == {"actions", "eef", "gripper", "dims"}
    assert set(attrs["stats"]) == set(labels.STATS_KEYS)
    assert attrs["schema"] == "skip-labels/1"
    assert attrs["tool"] == {"name": "skip-cli", "version": skip_cli.__version__}
    assert attrs["labeler"] == "msk"
    # every labeling keyword of the Python API is recorded, resolved
    assert {k: attrs["params"][k] for k in ("window", "q", "min_len", "use_bend", "labeler")} == {
        "window": 16,
        "q": 0.75,
        "min_len": 3,
        "use_bend": True,
        "labeler": "msk",
    }
    assert attrs["params"]["external"] is None and attrs["params"]["episodes"] is None


def test_source_attribute_of_a_file(store: Path, fx: dict[str, Path]) -> None:
    src = labels.open(store).source
    assert src["path"] == str(fx["robomimic"])
    assert src["format"] == "hdf5"
    assert src["size"] == fx["robomimic"].stat().st_size
    assert src["sha256"] == hashlib.sha256(fx["robomimic"].read_bytes()).hexdigest()


@pytest.mark.parametrize("name", ["act", "umi_v3"])
def test_source_attribute_of_a_folder(name: str, fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    annotate(fx[name], "--out", out)
    root = fx[name]
    files = sorted(
        (p.relative_to(root).as_posix(), p.stat().st_size) for p in root.rglob("*") if p.is_file()
    )
    listing = "".join(f"{rel}\t{size}\n" for rel, size in files)
    src = labels.open(out).source
    assert src["size"] == sum(size for _, size in files)
    assert src["sha256"] == hashlib.sha256(listing.encode()).hexdigest()


def test_created_is_utc_iso8601(store: Path) -> None:
    created = labels.open(store).created
    assert created.endswith("Z")
    when = datetime.fromisoformat(created.replace("Z", "+00:00"))
    assert when.tzinfo == timezone.utc
    assert abs((datetime.now(timezone.utc) - when).total_seconds()) < 24 * 3600


def test_stats_and_horizon_match_the_arrays(store: Path) -> None:
    lab = labels.open(store)
    key = lab.array("key")
    bounds = lab.array("segments/bounds")
    lengths = bounds[:, 1] - bounds[:, 0] + 1
    skip = []
    for ep in lab:
        t = np.arange(ep.frames)
        jumping = ~ep.key & (ep.next_key_start >= 0)
        skip.extend((ep.t_star - t)[jumping])
        assert (ep.t_star[jumping] == ep.next_key_start[jumping]).all()
    stats = lab.stats
    assert stats["episodes"] == 4
    assert stats["frames"] == len(key)
    assert stats["key_ratio"] == pytest.approx(key.mean())
    assert stats["segments_per_episode"] == pytest.approx(len(bounds) / 4)
    assert stats["mean_segment_length"] == pytest.approx(lengths.mean())
    assert stats["mean_skip_distance"] == pytest.approx(np.mean(skip))
    assert lab.horizon == int(lengths.max())


def test_nan_thresholds_stay_in_arrays_and_never_reach_attributes(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "labels.zarr"
    annotate(fx["robomimic"], "--out", out, "--labeler", "velocity")
    assert np.isnan(labels.open(out).array("episodes/threshold")).all()
    text = (out / "zarr.json").read_text()
    json.loads(text, parse_constant=_reject_constant)
    assert "NaN" not in text and "Infinity" not in text


def test_strict_json() -> None:
    value = {
        "a": math.nan,
        "b": [1.0, math.inf, np.float32(2.5)],
        "c": np.int64(3),
        "d": (True, None),
    }
    assert labels.strict_json(value) == {
        "a": None,
        "b": [1.0, None, 2.5],
        "c": 3,
        "d": [True, None],
    }
    json.dumps(labels.strict_json(value), allow_nan=False)


def test_reader_by_name_and_position(store: Path) -> None:
    lab = labels.open(store)
    by_name = lab.episode("demo_10")
    assert by_name.index == 3
    for which in (3, "3", "episode_3"):
        ep = lab.episode(which)
        assert ep.name == "demo_10"
        assert_exact(ep.key, by_name.key, "key")
    assert lab.select("1:3") == [1, 2]
    assert "demo_2" in lab and "demo_7" not in lab
    ep = lab.episode("demo_1")
    assert (ep.start, ep.stop) == (90, 160)
    assert_exact(ep.key, lab.array("key")[90:160], "key slice")
    for bad in ("demo_7", 4, "episode_9", "0:2"):
        with pytest.raises(SourceError):
            lab.episode(bad)


def test_positions_in_labels_of_some_episodes_are_the_sources(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """SPEC section 5: ``N``, ``episode_N`` and ``A:B`` are positions in source order. In
    labels of the ACT source's episodes 0 and 2, ``episode_1`` read episode_2."""
    from typer.testing import CliRunner

    from skip_cli.commands.annotate import app

    part = tmp_path / "part.zarr"
    done = CliRunner().invoke(
        app, [str(fx["act"]), "--out", str(part), "--episodes", "episode_0,episode_2", "--quiet"]
    )
    assert done.exit_code == 0, done.stderr
    lab = labels.open(part)
    assert lab.names == ["episode_0", "episode_2"] and not lab.holds_whole_source
    assert lab.episode("episode_2").name == "episode_2"  # a name
    assert lab.episode("2").name == "episode_2"  # the source's position 2
    assert lab.episode(1).name == "episode_2"  # an int: the store's own position
    assert lab.select("2:3") == [1] and lab.select("2,0") == [0, 1]
    for which in ("episode_1", "1", "0:2"):
        with pytest.raises(SourceError, match="the source's episode episode_1, which these"):
            lab.select(which)
    # The source's list may be given (skip-view has the source open).
    assert lab.select("1", ["x", "episode_2", "episode_0"]) == [1]
    # Without the source, positions cannot be resolved: said so, names still work.
    moved = Path(shutil.copytree(fx["act"], tmp_path / "act_moved"))
    shutil.rmtree(moved)
    gone = Path(shutil.copytree(part, tmp_path / "gone.zarr"))
    _edit_attrs(gone, lambda a: a["source"].update(path=str(moved)))
    lab = labels.open(gone)
    assert lab.episode("episode_0").name == "episode_0"
    assert lab.select("episode_2, episode_0") == [0, 1]  # names alone need no source
    with pytest.raises(SourceError, match=r"positions .* are the source's"):
        lab.episode("0")
    # A store that does not record its selection (another writer's) may hold some of the
    # source's episodes: its positions are the source's too, never taken as the store's.
    unrecorded = Path(shutil.copytree(part, tmp_path / "unrecorded.zarr"))
    _edit_attrs(unrecorded, lambda a: a.update(params={"window": 16}))
    lab = labels.open(unrecorded)
    assert not lab.holds_whole_source
    assert lab.episode("2").name == "episode_2"
    with pytest.raises(SourceError, match="the source's episode episode_1"):
        lab.episode("episode_1")


def test_reader_opens_the_recorded_source(store: Path, fx: dict[str, Path]) -> None:
    lab = labels.open(store)
    assert lab.check_source(strict=True) == []
    with lab.open_source() as src:
        assert src.episodes() == lab.names
        assert src.read(1).frames == lab.episode(1).frames


def test_check_source_gone_changed_and_strict(fx: dict[str, Path], tmp_path: Path) -> None:
    copy = tmp_path / "copy.hdf5"
    shutil.copyfile(fx["robomimic"], copy)
    out = tmp_path / "labels.zarr"
    annotate(copy, "--out", out)
    lab = labels.open(out)
    data = bytearray(copy.read_bytes())
    data[-1] ^= 0xFF  # same size, other bytes
    copy.write_bytes(bytes(data))
    assert lab.check_source() == []
    with pytest.raises(SourceError, match="SHA-256"):
        lab.check_source(strict=True)
    copy.write_bytes(bytes(data) + b"\0")
    warnings = lab.check_source()
    assert len(warnings) == 1 and "size" in warnings[0]
    copy.unlink()
    with pytest.raises(SourceError, match="gone"):
        lab.check_source()


def test_open_refuses_what_is_not_labels(fx: dict[str, Path], tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="no such labels"):
        labels.open(tmp_path / "missing.zarr")
    with pytest.raises(SourceError, match="a zarr dataset, not a labels store"):
        labels.open(fx["umi_v3"])
    other = tmp_path / "other.zarr"  # a zarr group that is no dataset either
    import zarr

    zarr.open_group(str(other), mode="w").attrs["schema"] = "something/2"
    with pytest.raises(SourceError, match="not a skip-labels/1 store"):
        labels.open(other)


def _edit_attrs(root: Path, edit: Any) -> None:
    import zarr

    group = zarr.open_group(str(root), mode="r+")
    attrs = dict(group.attrs.asdict())
    edit(attrs)
    group.attrs.clear()
    group.attrs.update(attrs)


def _edit_array(root: Path, name: str, edit: Any) -> None:
    import zarr

    edit(zarr.open_array(str(root / name), mode="r+"))


def _set(name: str, values: Any) -> Any:
    def edit(arr: Any) -> None:
        arr[...] = values(arr[...])

    return lambda root: _edit_array(root, name, edit)


def _replace(name: str, values: Any) -> Any:
    """Rewrite array ``name`` as ``values(old)``: another dtype or rank; None makes it a group."""

    def edit(root: Path) -> None:
        import zarr

        group = zarr.open_group(str(root), mode="r+")
        old = group[name][...]
        del group[name]
        new = values(old)
        if new is None:
            group.create_group(name)
        elif new.dtype.kind == "U":  # as the writer stores names: variable-length strings
            group.create_array(name, shape=new.shape, dtype=str)[...] = new
        else:
            group.create_array(name, data=new)

    return edit


def _write(name: str, text: str) -> Any:
    return lambda root: (root / name).write_text(text)


HAND_EDITS: dict[str, tuple[Any, str]] = {
    # Tracebacks before: a TypeError, a JSONDecodeError, an AttributeError, a TypeError.
    "ends of rank 2": (_replace("episodes/ends", lambda v: v.reshape(-1, 1)), "rank 2"),
    "t_star metadata unreadable": (_write("t_star/zarr.json", "{bad"), "cannot be opened"),
    "t_star a group": (_replace("t_star", lambda v: None), "t_star is a group"),
    "names a group": (_replace("episodes/name", lambda v: None), "episodes/name is a group"),
    # Cast without a word before: t_star 30.9 was read, and trained on, as 30.
    "t_star float": (_replace("t_star", lambda v: v.astype(np.float64) - 0.1), "t_star is float64"),
    "key int8": (_replace("key", lambda v: v.astype(np.int8)), "key is int8"),
    "ends float": (_replace("episodes/ends", lambda v: v + 0.5), "episodes/ends is float64"),
    "names twice": (
        _replace("episodes/name", lambda v: np.array([str(x) for x in [v[0], v[0], *v[2:]]])),
        "holds 'demo_0' twice",
    ),
    "no horizon": (lambda r: _edit_attrs(r, lambda a: a.pop("horizon")), "'horizon'"),
    "horizon text": (lambda r: _edit_attrs(r, lambda a: a.update(horizon="big")), "'horizon'"),
    "negative horizon": (lambda r: _edit_attrs(r, lambda a: a.update(horizon=-2)), "negative"),
    "no keys": (lambda r: _edit_attrs(r, lambda a: a.pop("keys")), "'keys'"),
    "keys null": (lambda r: _edit_attrs(r, lambda a: a.update(keys=None)), "'keys'"),
    "no labeler": (lambda r: _edit_attrs(r, lambda a: a.pop("labeler")), "'labeler'"),
    "unknown labeler": (
        lambda r: _edit_attrs(r, lambda a: a.update(labeler="bogus")),
        "labeler 'bogus' is none of msk",
    ),
    "no source": (lambda r: _edit_attrs(r, lambda a: a.pop("source")), "'source'"),
    "no stats": (lambda r: _edit_attrs(r, lambda a: a.pop("stats")), "'stats'"),
    "no tool": (lambda r: _edit_attrs(r, lambda a: a.pop("tool")), "'tool'"),
    "size text": (
        lambda r: _edit_attrs(r, lambda a: a["source"].update(size=str(a["source"]["size"]))),
        "source.size is '",
    ),
    "sha256 a number": (
        lambda r: _edit_attrs(r, lambda a: a["source"].update(sha256=12)),
        "source.sha256 is 12",
    ),
    "names short": (
        lambda r: _edit_array(r, "episodes/name", lambda a: a.resize((a.shape[0] - 1,))),
        "episodes/name has 3 entries",
    ),
    "ends decreasing": (_set("episodes/ends", lambda v: v[::-1].copy()), "non-decreasing"),
    "ends negative": (_set("episodes/ends", lambda v: v - v[1]), "non-negative"),
    "key short": (
        lambda r: _edit_array(r, "key", lambda a: a.resize((a.shape[0] - 10,))),
        "key has shape",
    ),
    "segment ends past the bounds": (
        _set("segments/ends", lambda v: v + 1000),
        "segments/bounds has shape",
    ),
    "t_star gone": (lambda r: shutil.rmtree(r / "t_star"), "'t_star' is missing"),
    # skip-train's auto horizon trusts it: 0 said "no episode has a key segment", falsely.
    "horizon 0 with segments": (
        lambda r: _edit_attrs(r, lambda a: a.update(horizon=0)),
        "horizon 0 is not the longest key segment",
    ),
    "horizon one too long": (
        lambda r: _edit_attrs(r, lambda a: a.update(horizon=a["horizon"] + 1)),
        "is not the longest key segment",
    ),
    # skip-view failed on it only later; SPEC 6 makes an empty episode bad input.
    "empty episode": (
        _set("episodes/ends", lambda v: np.concatenate([[0], v[1:]])),
        "has no frames",
    ),
    "segment inverted": (
        _set("segments/bounds", lambda v: v[:, ::-1].copy()),
        "ends before it starts",
    ),
    # skip-view blamed an option it does not have ("--actions: selector ...").
    "keys selector malformed": (
        lambda r: _edit_attrs(r, lambda a: a["keys"].update(actions="[[[")),
        "keys.actions '[[[' is no selector",
    ),
    "keys selector a number": (
        lambda r: _edit_attrs(r, lambda a: a["keys"].update(eef=5)),
        "keys.eef holds 5, not a selector",
    ),
    # skip-train raised an IndexError, skip-view wrote an empty recording.
    "no episodes": (lambda r: _empty(r), "holds no episodes"),
}


def _empty(root: Path) -> None:
    """Every array of the store cut to no rows: a store of zero episodes."""
    import zarr

    group = zarr.open_group(str(root), mode="r+")
    for _, arr in group.arrays():
        arr.resize((0, *arr.shape[1:]))
    for sub in ("episodes", "segments"):
        for _, arr in group[sub].arrays():
            arr.resize((0, *arr.shape[1:]))


@pytest.mark.parametrize("edit", sorted(HAND_EDITS))
def test_a_store_edited_by_hand_is_refused_on_open(edit: str, store: Path, tmp_path: Path) -> None:
    change, says = HAND_EDITS[edit]
    broken = Path(shutil.copytree(store, tmp_path / "broken.zarr"))
    change(broken)
    with pytest.raises(SourceError, match="damaged labels store") as info:
        labels.open(broken)
    assert says in str(info.value), str(info.value)
    assert str(broken) in str(info.value) and "\n" not in str(info.value)


def test_the_writer_refuses_what_the_reader_would(tmp_path: Path) -> None:
    """A name twice and an unknown labeler were written, then refused on open; labels of
    the wrong kind were an AttributeError."""
    ep = _random_episode(np.random.default_rng(0), 30)
    writer = labels.LabelsWriter(tmp_path / "twice.zarr")
    writer.append("ep", ep)
    with pytest.raises(OutputError, match="episode ep: appended twice"):
        writer.append("ep", ep)
    with pytest.raises(OutputError, match="episode b: appended twice"):
        writer.append_many([("b", ep, None), ("b", ep, None)])
    with pytest.raises(OutputError, match="no episode's labels"):
        writer.append("c", None)  # type: ignore[arg-type]
    odd = os.fsdecode(b"demo_\xff")  # as an HDF5 reader names such a group
    with pytest.raises(OutputError, match="is not valid UTF-8"):
        writer.append(odd, ep)
    for bounds, says in (
        ([[5, 3]], r"segment \[5, 3\] is no run of frames 0..29"),
        ([[0, 30]], r"segment \[0, 30\] is no run"),
        ([[0, 3], [4, 6]], r"segments \[0, 3\] and \[4, 6\] overlap, touch"),
        ([[8, 9], [0, 3]], "out of order"),
    ):
        wrong = dataclasses.replace(ep, segments=np.array(bounds))
        with pytest.raises(OutputError, match=says):
            writer.append("d", wrong)
    empty = skip_cli.annotate(np.zeros((0, 3)))
    with pytest.raises(OutputError, match="episode e has no frames"):
        writer.append("e", empty)
    with pytest.raises(OutputError, match="labeler 'nope' is none of msk"):
        writer.finish(labeler="nope", params={}, source={"path": "x"}, dims=None)
    writer.finish(labeler="msk", params={}, source={"path": "x"}, dims=None)
    assert labels.open(tmp_path / "twice.zarr").names == ["ep"]


def test_what_appeared_at_the_output_meanwhile_is_not_replaced(tmp_path: Path) -> None:
    """--overwrite replaced a user's folder put at the output while the run went on; and
    the run's clean-up removed a folder made at <out>.partial after its own was taken."""
    ep = _random_episode(np.random.default_rng(1), 40)
    out = tmp_path / "l.zarr"
    writer = labels.LabelsWriter(out, overwrite=True)
    writer.append("a", ep)
    out.mkdir()
    (out / "precious.txt").write_text("mine")
    with pytest.raises(OutputError, match="exists and is not a labels store"):
        writer.finish(labeler="msk", params={}, source={"path": "x"}, dims=None)
    writer.abort()
    assert (out / "precious.txt").read_text() == "mine"
    shutil.rmtree(out)
    writer = labels.LabelsWriter(out)
    writer.append("a", ep)
    shutil.rmtree(writer.partial)
    writer.partial.mkdir()
    (writer.partial / "mine.txt").write_text("mine")
    writer.abort()
    assert (writer.partial / "mine.txt").read_text() == "mine"


def test_a_source_cut_after_it_was_opened_is_one_error(tmp_path: Path) -> None:
    """h5py's KeyError for a group the listing named (the file cut while read) was a
    traceback."""
    from fixtures.make_fixtures import make_robomimic_many
    from skip_cli.sources import open_source

    path = make_robomimic_many(tmp_path / "many.hdf5", 60)
    with open_source(path) as src:
        os.truncate(path, path.stat().st_size // 3)
        with pytest.raises(SourceError, match="episode demo_50: cannot read"):
            src.read(50)


def test_a_zarr_v2_group_is_no_labels_store(store: Path, tmp_path: Path) -> None:
    """SPEC section 5: a zarr v3 group. A v2 group of the same attributes was read."""
    import zarr

    v2 = zarr.open_group(str(tmp_path / "v2.zarr"), mode="w", zarr_format=2)
    v2.attrs.update(dict(zarr.open_group(str(store), mode="r").attrs.asdict()))
    with pytest.raises(SourceError, match="a zarr v2 group, not a skip-labels/1 store"):
        labels.open(tmp_path / "v2.zarr")


def test_a_source_recorded_without_size_or_sha256(store: Path, tmp_path: Path) -> None:
    """Said "changed size (None -> 86448 bytes)"; --strict compared with None."""
    lab = labels.open(store)
    source = lab.source_path()
    bare = Path(shutil.copytree(store, tmp_path / "bare.zarr"))
    _edit_attrs(bare, lambda a: a["source"].update(size=None, sha256=None))
    [warning] = labels.open(bare).check_source(source)
    assert "record no size for their source, so it cannot be checked" in warning, warning
    assert "--strict" not in warning
    with pytest.raises(SourceError, match=r"--strict: the labels .* record no SHA-256"):
        labels.open(bare).check_source(source, strict=True)
    assert lab.check_source(source, strict=True) == []


def test_root_attributes_that_are_no_mapping_are_one_error(store: Path, tmp_path: Path) -> None:
    broken = Path(shutil.copytree(store, tmp_path / "broken.zarr"))
    meta = json.loads((broken / "zarr.json").read_text())
    meta["attributes"] = [1]
    (broken / "zarr.json").write_text(json.dumps(meta))
    with pytest.raises(SourceError, match="not a zarr labels store"):
        labels.open(broken)


@pytest.mark.parametrize(
    ("name", "edit", "at"),
    [
        # A skip frame pointed at another frame than the next segment's start.
        ("t_star", lambda v, e: v.__setitem__(e.start + 1, e.start + 4), "frame 1"),
        ("next_key_start", lambda v, e: v.__setitem__(e.start, 5000), "frame 0"),
        ("segments/bounds", lambda v, e: v.__setitem__((0, 1), v[0, 1] + 3), "segment 0"),
    ],
)
def test_targets_that_disagree_with_the_key_mask_are_refused(
    name: str, edit: Any, at: str, store: Path, tmp_path: Path
) -> None:
    """Every labeler's targets follow from its key mask (SPEC sections 2 and 4): a store
    whose stored targets do not is damaged, and reading the episode says so."""
    import zarr

    broken = Path(shutil.copytree(store, tmp_path / "broken.zarr"))
    first = labels.open(broken).episode(0)
    assert not first.key[1], "the test needs frame 1 of the first episode to be a skip frame"
    arr = zarr.open_array(str(broken / name), mode="r+")
    values = arr[...]
    edit(values, first)
    arr[...] = values
    reopened = labels.open(broken)
    with pytest.raises(SourceError, match=f"{name} disagrees with the key mask at {at}"):
        reopened.episode(0)
    reopened.episode(1)  # the other episodes read as before


def test_an_interrupted_runs_store_is_not_read_as_labels(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """``<out>.partial`` of a run killed before its rename holds every array: it was read
    (and trained on) as a finished store."""
    out = tmp_path / "labels.zarr"
    killed = run_annotate(fx["robomimic"], "--out", out, kill="before-rename")
    assert killed.returncode != 0
    with pytest.raises(SourceError, match=r"interrupted skip-annotate run.*--resume"):
        labels.open(labels.partial_path(out))
    # A finished store that kept its manifest (killed between the rename and removing it).
    labels.partial_path(out).rename(out)
    assert (out / labels.MANIFEST).exists()
    store = labels.open(out)
    assert store.episode(0).frames > 0


def test_a_chunk_that_does_not_decode_is_one_error(store: Path, tmp_path: Path) -> None:
    broken = Path(shutil.copytree(store, tmp_path / "broken.zarr"))
    (broken / "t_star" / "c" / "0").write_bytes(b"not zstd at all" * 8)
    lab = labels.open(broken)  # the index arrays are intact
    for read in (lambda: lab.episode(0), lambda: lab.array("t_star")):
        with pytest.raises(SourceError, match="cannot read t_star") as info:
            read()
        assert str(broken) in str(info.value)


def test_a_damaged_chunk_that_still_decodes_is_one_error(store: Path, tmp_path: Path) -> None:
    """The chunks carry zstd's checksum: bytes overwritten inside a ratio chunk decoded to
    a ratio of 2.8e29, shown and trained on."""
    broken = Path(shutil.copytree(store, tmp_path / "broken.zarr"))
    chunk = broken / "ratio" / "c" / "0"
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 16] = b"\xff" * 16
    chunk.write_bytes(bytes(data))
    lab = labels.open(broken)
    with pytest.raises(SourceError, match="cannot read ratio"):
        lab.episode(0)


def _random_episode(rng: np.random.Generator, frames: int) -> skip_cli.EpisodeLabels:
    return skip_cli.annotate(
        np.cumsum(rng.normal(size=(frames, 3)), axis=0), rng.normal(size=(frames, 3))
    )


@settings(
    max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(frames=st.lists(st.integers(1, 60), min_size=1, max_size=12), seed=st.integers(0, 2**32 - 1))
def test_writer_round_trip_across_chunks(
    frames: list[int],
    seed: int,
    tmp_path_factory: pytest.TempPathFactory,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Tiny chunks: episodes straddle chunk boundaries, the last chunk is partial."""
    for name, size in (("FRAME_CHUNK", 16), ("EPISODE_CHUNK", 3), ("SEGMENT_CHUNK", 4)):
        monkeypatch.setattr(labels, name, size)
    rng = np.random.default_rng(seed)
    eps = [_random_episode(rng, n) for n in frames]
    out = tmp_path_factory.mktemp("rt") / "labels.zarr"
    writer = labels.LabelsWriter(out)
    for i, ep in enumerate(eps):
        writer.append(f"ep_{i}", ep, {"actions": "a", "eef": "p", "gripper": None})
        assert writer.partial.is_dir() and not out.exists()
    writer.finish(labeler="msk", params={}, source={"path": "x"}, dims=None)
    assert out.is_dir() and not writer.partial.exists()
    lab = labels.open(out)
    assert lab.names == [f"ep_{i}" for i in range(len(eps))]
    assert_exact(lab.ends, np.cumsum(frames), "ends")
    assert lab.keys == {"actions": "a", "eef": "p", "gripper": None, "dims": None}
    # The stats the writer derives from the segments equal the arrays' own.
    key = np.concatenate([e.key for e in eps])
    jumps = np.concatenate(
        [(e.t_star - np.arange(len(e)))[~e.key & (e.next_key_start >= 0)] for e in eps]
    )
    lengths = np.concatenate([e.segments[:, 1] - e.segments[:, 0] + 1 for e in eps])
    assert lab.stats["key_ratio"] == pytest.approx(key.mean())
    assert lab.stats["mean_skip_distance"] == pytest.approx(jumps.mean() if len(jumps) else 0.0)
    assert lab.horizon == (int(lengths.max()) if len(lengths) else 0)
    for ep, want in zip(lab, eps, strict=True):
        assert_exact(ep.ratio, want.ratio.astype(np.float32), "ratio")
        assert_exact(ep.t_star, want.t_star, "t_star")
        assert_exact(ep.key, want.key, "key")
        assert_exact(ep.segments, want.segments, "segments")
        assert ep.threshold == want.threshold


def test_writer_refuses_existing_output_and_abort_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    out.mkdir()
    with pytest.raises(labels.OutputError, match="--overwrite"):
        labels.LabelsWriter(out)
    os.rmdir(out)
    writer = labels.LabelsWriter(out)
    writer.append("a", _random_episode(np.random.default_rng(0), 20))
    writer.abort()
    assert list(tmp_path.iterdir()) == []


def test_writer_overwrite_replaces_a_store(tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    rng = np.random.default_rng(1)
    for n in (30, 12):
        writer = labels.LabelsWriter(out, overwrite=True)
        writer.append("only", _random_episode(rng, n))
        writer.finish(
            labeler="msk", params={}, source={}, dims=None, created="2020-01-01T00:00:00Z"
        )
    lab = labels.open(out)
    assert lab.frames == 12
    assert lab.created == "2020-01-01T00:00:00Z"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labels.zarr"]


def test_a_relative_source_path_missing_from_here_says_it_is_relative(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The source is recorded as given (SPEC section 5); read from another folder a relative
    path is not found, and the line says why rather than only that the source is gone."""
    make_fixtures(tmp_path / "fx")
    monkeypatch.chdir(tmp_path)
    args = ["fx/robomimic.hdf5", "--out", "labels.zarr", "--quiet", "--workers", "1"]
    assert CliRunner().invoke(app, args).exit_code == 0
    lab = labels.open(tmp_path / "labels.zarr")
    assert lab.check_source() == []
    monkeypatch.chdir(tmp_path / "fx")
    with pytest.raises(SourceError, match="relative to the folder skip-annotate ran in"):
        lab.check_source()
    # The commands pass the path they read: the recorded one, unless --source gives another.
    with pytest.raises(SourceError, match="relative to the folder skip-annotate ran in"):
        lab.check_source(lab.source_path())
    from skip_cli.commands.view import app as view_app

    result = CliRunner().invoke(view_app, ["0", "--labels", "../labels.zarr", "--save", "x.rrd"])
    assert result.exit_code == 2 and "relative to the folder skip-annotate" in result.stderr
    with pytest.raises(SourceError, match="is gone; pass --source") as given:
        lab.check_source("elsewhere.hdf5")
    assert "relative to the folder" not in str(given.value)


def test_a_filesystem_without_locks_writes_unguarded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """flock fails with ENOLCK on some network filesystems: the run goes on without the
    lock that refuses a second run (it failed before any write)."""
    import errno
    import fcntl

    def no_locks(fd: int, operation: int) -> None:
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_locks)
    fx = make_fixtures(tmp_path / "fx")
    out = tmp_path / "labels.zarr"
    result = CliRunner().invoke(app, [str(fx["robomimic"]), "--out", str(out), "--quiet",
                                      "--workers", "1"])  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert len(labels.open(out)) == 4


def test_a_dataset_given_as_labels_is_said_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--labels demos.hdf5`` (the dataset for the labels) showed zarr's own words, "No
    group found in store ... at path ''"."""
    from fixtures.make_fixtures import make_fixtures

    paths = make_fixtures(tmp_path / "fx")
    for name, kind in (("robomimic", "an HDF5"), ("act", "an ACT"), ("umi_v3", "a zarr")):
        with pytest.raises(SourceError) as raised:
            labels.open(paths[name])
        assert str(raised.value) == (
            f"{paths[name]}: {kind} dataset, not a labels store: label it with skip-annotate first"
        )
    (tmp_path / "empty").mkdir()
    with pytest.raises(SourceError, match=r"not a labels store \(a zarr v3 group holds a zarr"):
        labels.open(tmp_path / "empty")
    # A Diffusion Policy zarr v2 dataset, the commonest mix-up, was "a zarr v2 group".
    with pytest.raises(SourceError, match=r"pusht_v2.zarr: a zarr dataset, not a labels store"):
        labels.open(paths["pusht_v2"])
    # A folder that cannot be read (a traceback of PermissionError): as a user without root
    # meets it, whom os.access answers so; root reads any folder.
    monkeypatch.setattr(os, "access", lambda *args, **kwargs: False)
    with pytest.raises(SourceError, match=r"empty: cannot read the labels store: permission"):
        labels.open(tmp_path / "empty")
