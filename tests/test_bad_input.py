"""Bad input (SPEC section 6): one line naming file, episode and key, exit 2, no traceback,
nothing written, the input byte-identical."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner, Result

from fixtures.make_fixtures import make_bad, make_fixtures
from skip_cli import labels
from skip_cli.commands.annotate import app
from skip_cli.sources import open_source
from tests.conftest import DATA, REPO, need


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return make_fixtures(tmp_path_factory.mktemp("fixtures"))


def fingerprint(path: Path) -> dict[str, str]:
    """SHA-256 of every file at or under ``path`` (empty when it does not exist)."""
    if path.is_file():
        return {path.name: hashlib.sha256(path.read_bytes()).hexdigest()}
    if not path.exists():
        return {}
    return {
        str(p.relative_to(path)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


def refused(source: Path, *args: object, out: Path, names: tuple[str, ...]) -> str:
    """Run the CLI on bad input; check every rule of SPEC section 6; return the error line."""
    before = fingerprint(source)
    result = CliRunner().invoke(
        app, [str(source), "--out", str(out), "--workers", "1", *map(str, args)]
    )
    assert result.exit_code == 2, result.output + result.stderr
    assert result.stdout == ""
    line = result.stderr.strip()
    assert "\n" not in line, line
    assert line.startswith("skip-annotate: error: "), line
    assert "Traceback" not in result.stderr
    for name in names:
        assert name in line, (name, line)
    assert not out.exists(), "an output was written"
    assert not Path(str(out) + ".partial").exists(), "a partial output was left"
    assert fingerprint(source) == before, "the input changed"
    return line


def test_missing_file(tmp_path: Path) -> None:
    refused(tmp_path / "nope.hdf5", out=tmp_path / "o.zarr", names=("nope.hdf5", "no such file"))


@pytest.mark.parametrize(
    ("kind", "names"),
    [
        ("truncated", ("bad.hdf5", "truncated")),
        ("not_hdf5", ("bad.hdf5", "unknown layout")),
        ("nan", ("bad.hdf5", "episode demo_1", "key actions", "NaN", "frame 7, column 2")),
        ("inf", ("bad.hdf5", "episode demo_1", "key actions", "Inf", "frame 9, column 0")),
        ("empty", ("bad.hdf5", "episode demo_1", "key actions", "empty")),
        ("rank3", ("bad.hdf5", "episode demo_1", "key actions", "rank 3")),
        ("strings", ("bad.hdf5", "episode demo_1", "key actions", "numbers")),
        ("corrupt_chunk", ("bad.hdf5", "episode demo_1", "key actions", "cannot read")),
    ],
)
def test_broken_hdf5(kind: str, names: tuple[str, ...], tmp_path: Path) -> None:
    bad = make_bad(tmp_path / "bad.hdf5", kind)
    refused(bad, out=tmp_path / "o.zarr", names=names)


def test_corrupt_chunk_in_an_act_folder(fx: dict[str, Path], tmp_path: Path) -> None:
    folder = shutil.copytree(fx["act"], tmp_path / "act")
    path = sorted(folder.glob("*.hdf5"))[1]
    with h5py.File(path, "r+") as f:
        action = f["action"][()]
        del f["action"]
        f.create_dataset("action", data=action, chunks=(8, action.shape[1]), compression="gzip")
        info = f["action"].id.get_chunk_info(2)
    with path.open("r+b") as out:
        out.seek(info.byte_offset + info.size // 2)
        out.write(b"\xff" * min(16, info.size // 2))
    refused(folder, out=tmp_path / "o.zarr", names=(path.name, "key action", "cannot read"))


def test_an_external_link_to_a_missing_file_is_one_line(tmp_path: Path) -> None:
    """h5py raises RuntimeError (not OSError) for a link it cannot follow: named, exit 2."""
    src = tmp_path / "links.hdf5"
    with h5py.File(src, "w") as f:
        for i in range(2):
            f.create_dataset(
                f"data/demo_{i}/actions", data=np.random.default_rng(i).random((30, 4))
            )
        f["data/demo_2"] = h5py.ExternalLink("gone.hdf5", "/data/demo_2")
    refused(src, out=tmp_path / "o.zarr", names=("links.hdf5", "key data/demo_2", "broken link"))


@pytest.mark.parametrize("episodes", [None, "demo_1"], ids=["batched", "one"])
@pytest.mark.parametrize("link", ["dataset", "group"])
def test_an_external_link_is_read_from_the_file_it_names(
    tmp_path: Path, link: str, episodes: str | None
) -> None:
    """An episode reached through an external link (as tools that merge datasets without
    copying make) was read at its offset in the other file, but from this file's bytes:
    another episode's values, labeled, exit 0."""
    import skip_cli

    rng = np.random.default_rng(1)
    here, there = rng.normal(size=(2, 80, 7)).cumsum(1)
    other = tmp_path / "other.hdf5"
    with h5py.File(other, "w") as f:
        f["data/demo_0/actions"] = there
    src = tmp_path / "merged.hdf5"
    with h5py.File(src, "w") as f:
        f["data/demo_0/actions"] = here
        if link == "dataset":
            f.create_group("data/demo_1")
            f["data/demo_1/actions"] = h5py.ExternalLink(str(other), "/data/demo_0/actions")
        else:
            f["data/demo_1"] = h5py.ExternalLink(str(other), "/data/demo_0")
    with open_source(src) as source:
        np.testing.assert_array_equal(source.read_array(1, "actions"), there)
    out = tmp_path / "labels.zarr"
    args = ["--episodes", episodes] if episodes else []
    result = CliRunner().invoke(app, [str(src), "--out", str(out), "--quiet", *args])
    assert result.exit_code == 0, result.stderr
    stored = labels.open(out)
    want = skip_cli.annotate(there)
    got = stored.episode("demo_1")
    np.testing.assert_array_equal(got.key, want.key)
    np.testing.assert_allclose(got.ratio, want.ratio.astype(np.float32))


def test_a_virtual_dataset_whose_source_is_missing_is_refused(tmp_path: Path) -> None:
    """HDF5 reads the part of a virtual dataset whose source file (or dataset) is missing
    as its fill value: an episode of zeros was labeled, exit 0."""
    a = np.random.default_rng(0).normal(size=(60, 7)).cumsum(0)
    kept = tmp_path / "kept.hdf5"
    with h5py.File(kept, "w") as f:
        f["x"] = a
    src = tmp_path / "vds.hdf5"
    with h5py.File(src, "w", libver="latest") as f:
        f["data/demo_0/actions"] = a
        for i, (name, dset) in enumerate([(kept, "x"), (tmp_path / "gone.hdf5", "x"), (kept, "y")]):
            layout = h5py.VirtualLayout(shape=a.shape, dtype="f8")
            layout[:] = h5py.VirtualSource(str(name), dset, shape=a.shape)
            f.create_group(f"data/demo_{i + 1}").create_virtual_dataset("actions", layout)
    with open_source(src) as source:  # a virtual dataset whose sources are there is read
        np.testing.assert_array_equal(source.read_array(1, "actions"), a)
    refused(src, out=tmp_path / "o.zarr",
            names=("vds.hdf5", "demo_2", "gone.hdf5", "is missing", "fill values"))  # fmt: skip
    refused(src, "--episodes", "demo_3", out=tmp_path / "o.zarr",
            names=("demo_3", "the dataset y of", "is missing"))  # fmt: skip


def test_external_raw_storage_cut_short_is_refused(tmp_path: Path) -> None:
    """External raw data files shorter than the dataset: HDF5 reads the rest as zeros."""
    a = np.random.default_rng(0).normal(size=(60, 7)).cumsum(0)
    whole, short = tmp_path / "whole.bin", tmp_path / "short.bin"
    a.astype("<f8").tofile(whole)
    a[:10].astype("<f8").tofile(short)
    src = tmp_path / "external.hdf5"
    with h5py.File(src, "w") as f:
        for i, raw in enumerate([whole, short]):
            f.create_dataset(f"data/demo_{i}/actions", shape=a.shape, dtype="<f8",
                             external=[(str(raw), 0, h5py.h5f.UNLIMITED)])  # fmt: skip
    with open_source(src) as source:
        np.testing.assert_array_equal(source.read_array(0, "actions"), a)
    refused(src, out=tmp_path / "o.zarr",
            names=("demo_1", "external raw data files hold 560 of its 3360 bytes"))  # fmt: skip


def _filtered(path: Path, **compression: Any) -> Path:
    """An HDF5 file of two demos, ``demo_1``'s actions written with ``compression``."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(60, 3)).cumsum(0)
    with h5py.File(path, "w") as f:
        f["data/demo_0/actions"] = a
        f.create_dataset("data/demo_1/actions", data=a, chunks=(20, 3), **compression)
    return path


def test_a_compression_filter_missing_here_is_named(tmp_path: Path) -> None:
    """HDF5 says only "can't open directory (/usr/local/lib/plugin)" for a dataset compressed
    with a filter it lacks: the line names the filter and what provides the common ones."""
    import importlib.util

    src = _filtered(tmp_path / "odd.hdf5", compression="gzip")
    # The pipeline message (version 1) of demo_1's deflate filter, given an id no library
    # registers (32500).
    raw = src.read_bytes()
    deflate = b"\x01\x00\x08\x00\x01\x00\x01\x00deflate\x00"
    assert raw.count(deflate) == 1
    src.write_bytes(raw.replace(deflate, (32500).to_bytes(2, "little") + deflate[2:]))
    installed = importlib.util.find_spec("hdf5plugin") is not None
    hint = "hdf5plugin, installed, lacks it" if installed else "pip install hdf5plugin"
    said = "compressed with HDF5 filter 32500 (deflate), not available here"
    refused(src, out=tmp_path / "o.zarr",
            names=("odd.hdf5", "episode demo_1", "key actions", said, hint))  # fmt: skip


def test_a_blosc_dataset_is_read_through_hdf5plugin(tmp_path: Path) -> None:
    """blosc, lz4 and zstd are not h5py's own: hdf5plugin (the cli extra) is imported for a
    dataset that needs one, in a process that had not imported it."""
    hdf5plugin = pytest.importorskip("hdf5plugin")
    src = _filtered(tmp_path / "blosc.hdf5", **hdf5plugin.Blosc(cname="lz4"))
    out = tmp_path / "o.zarr"
    code = "from skip_cli.commands.annotate import main; main()"
    done = subprocess.run([sys.executable, "-c", code, str(src), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, cwd=REPO, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    stored = labels.open(out)
    np.testing.assert_array_equal(stored.episode(1).key, stored.episode(0).key)
    np.testing.assert_array_equal(stored.episode(1).ratio, stored.episode(0).ratio)


def test_a_link_to_nothing_is_named_as_one(tmp_path: Path) -> None:
    """A dangling soft link, or an external link to a missing file, as the actions was "no
    actions found (it holds: ...)", whatever its name."""
    src = tmp_path / "links.hdf5"
    with h5py.File(src, "w") as f:
        f["data/demo_0/actions"] = np.random.default_rng(0).normal(size=(30, 3))
        f["data/demo_1/actions"] = h5py.SoftLink("/nowhere")
        f["data/demo_2/actions"] = h5py.ExternalLink("gone.hdf5", "/x")
    soft = ("episode demo_1", "key actions", "is a soft link to /nowhere, which does not exist")
    refused(src, out=tmp_path / "o.zarr", names=soft)
    refused(src, "--actions", "actions", "--episodes", "demo_1", out=tmp_path / "o.zarr",
            names=soft)  # fmt: skip
    refused(src, "--episodes", "demo_2", out=tmp_path / "o.zarr",
            names=("is an external link to gone.hdf5:/x, which cannot be opened",))  # fmt: skip


def test_an_empty_hdf5_dataset_is_one_line(tmp_path: Path) -> None:
    """``h5py.Empty`` (a dataset of no dataspace) was a TypeError traceback."""
    a = np.random.default_rng(0).normal(size=(60, 7)).cumsum(0)
    src = tmp_path / "empty.hdf5"
    with h5py.File(src, "w") as f:
        for i in range(3):
            f[f"data/demo_{i}/actions"] = a
            f.create_dataset(f"data/demo_{i}/obs/robot0_eef_pos", data=h5py.Empty("f8"))
        f.create_dataset("mask/train", data=h5py.Empty("S5"))
    names = ("demo_0", "obs/robot0_eef_pos", "empty HDF5 dataset (no dataspace)")
    eef = ("--eef", "obs/robot0_eef_pos")
    refused(src, *eef, out=tmp_path / "o.zarr", names=names)  # the batched read, then one
    refused(src, *eef, "--episodes", "demo_2", out=tmp_path / "o.zarr", names=names[1:])
    refused(src, "--filter-key", "train", out=tmp_path / "o.zarr",
            names=("mask/train", "is an empty HDF5 dataset"))  # fmt: skip
    with h5py.File(src, "r+") as f:
        del f["data/demo_1/actions"]
        f.create_dataset("data/demo_1/actions", data=h5py.Empty("f8"))
    refused(src, "--episodes", "demo_1", out=tmp_path / "o.zarr",
            names=("demo_1", "key actions", "empty HDF5 dataset"))  # fmt: skip


def test_damaged_hdf5_is_one_line_or_read(fx: dict[str, Path], tmp_path: Path) -> None:
    """1 KiB overwritten at each KiB of the file in turn: skip-annotate labels it (the
    damage missed what it reads) or fails with one line (h5py's RuntimeErrors and
    UnicodeDecodeErrors for damaged metadata were tracebacks), and so does skip-view --save
    (with --filter-key, the mask groups are read too)."""
    from skip_cli.commands.view import app as view_app

    data = fx["robomimic"].read_bytes()
    outcomes = set()
    for at in range(0, len(data) - 1024, 1024):
        bad = tmp_path / f"damaged_{at}.hdf5"
        bad.write_bytes(data[:at] + bytes(range(256)) * 4 + data[at + 1024 :])
        out = tmp_path / f"o_{at}.zarr"
        runs = [
            (app, [str(bad), "--out", str(out), "--workers", "1", "--quiet", "--filter-key",
                   "train"]),
            (view_app, ["--all", "--labels", str(out), "--save", f"{out}.rrd"]),
        ]  # fmt: skip
        for command, args in runs:
            if command is view_app and not out.exists():
                continue
            result = CliRunner().invoke(command, args)
            assert "Traceback" not in result.stderr, (at, args, result.stderr)
            assert result.exception is None or isinstance(result.exception, SystemExit), (
                at,
                args,
                repr(result.exception),
            )
            assert result.exit_code in (0, 2), (at, args, result.stderr)
            if result.exit_code == 2:
                lines = [x for x in result.stderr.splitlines() if "warning" not in x]
                assert len(lines) == 1 and str(bad) in lines[0], (at, args, result.stderr)
            outcomes.add(result.exit_code)
        bad.unlink()
    assert outcomes == {0, 2}


def test_file_with_no_actions_real(tmp_path: Path) -> None:
    path = need(DATA / "robosuite-v0-BaxterLift" / "demo.hdf5")
    line = refused(
        path, out=tmp_path / "o.zarr", names=(str(path), "episode demo_1", "key actions", "states")
    )
    assert "--actions" in line


def test_file_with_no_actions_fixture(fx: dict[str, Path], tmp_path: Path) -> None:
    refused(
        fx["robosuite_v0"],
        out=tmp_path / "o.zarr",
        names=("robosuite_v0.hdf5", "demo_1", "joint_velocities"),
    )


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (("--eef", "obs/nope"), ("episode demo_0", "key obs/nope", "no such array")),
        (("--actions", "nothing"), ("episode demo_0", "key nothing")),
        (("--actions", "actions[0:9]"), ("episode demo_0", "key actions[0:9]", "out of range")),
        (("--gripper", "actions[7]"), ("episode demo_0", "key actions[7]", "out of range")),
        (("--eef", "obs/agentview_image"), ("episode demo_0", "key obs/agentview_image", "rank 4")),
        (("--dims", "5:9"), ("episode demo_0", "--dims", "out of range")),
    ],
)
def test_selector_that_names_nothing(
    args: tuple[str, ...], names: tuple[str, ...], fx: dict[str, Path], tmp_path: Path
) -> None:
    refused(fx["robomimic"], *args, out=tmp_path / "o.zarr", names=("robomimic.hdf5", *names))


def test_selector_in_a_zarr_store(fx: dict[str, Path], tmp_path: Path) -> None:
    refused(
        fx["pusht_v2"],
        "--eef",
        "data/state[5]",
        out=tmp_path / "o.zarr",
        names=("pusht_v2.zarr", "episode episode_0", "key data/state[5]", "out of range"),
    )


def test_empty_folder(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    refused(empty, out=tmp_path / "o.zarr", names=("empty: the folder is empty: no episodes",))


def test_unknown_folder_layout(tmp_path: Path) -> None:
    folder = tmp_path / "stuff"
    folder.mkdir()
    (folder / "readme.txt").write_text("hello")
    refused(folder, out=tmp_path / "o.zarr", names=("stuff", "unknown layout"))


def test_empty_episode_in_a_zarr_store(tmp_path: Path) -> None:
    import zarr

    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    root.create_array("data/action", data=np.random.default_rng(0).normal(size=(40, 2)))
    root.create_array("meta/episode_ends", data=np.array([20, 20, 40]))
    refused(
        tmp_path / "s.zarr", out=tmp_path / "o.zarr", names=("s.zarr", "episode episode_1", "empty")
    )


@pytest.mark.parametrize("codec", ["zstd", "gzip", "zstd-short"])
def test_corrupt_chunk_in_a_zarr_store(codec: str, tmp_path: Path) -> None:
    # A chunk that does not decode (read straight from its file, or by zarr for gzip), or
    # decodes to fewer rows than a chunk, is reported by the episode whose rows it holds.
    import numcodecs
    import zarr
    from zarr.codecs import GzipCodec, ZstdCodec

    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    compressor = GzipCodec() if codec == "gzip" else ZstdCodec()
    data = np.random.default_rng(0).normal(size=(400, 3))
    arr = root.create_array("data/action", data=data, chunks=(64, 3), compressors=compressor)
    root.create_array("meta/episode_ends", data=np.array([100, 200, 400]))
    chunk = tmp_path / "s.zarr/data/action" / arr.metadata.encode_chunk_key((2, 0))
    chunk.write_bytes(numcodecs.Zstd().encode(data[:10]) if codec == "zstd-short" else b"?")
    line = refused(
        tmp_path / "s.zarr",
        out=tmp_path / "o.zarr",
        names=("s.zarr", "episode episode_1", "key data/action", "cannot read rows 100:200"),
    )
    assert "episode_0" not in line


@pytest.mark.parametrize("damage", ["actions-metadata", "ends-chunk"])
def test_damaged_zarr_metadata_or_episode_ends(
    damage: str, fx: dict[str, Path], tmp_path: Path
) -> None:
    """Metadata that does not parse, or an episode_ends chunk that does not decode, is one
    line naming the key (both were zarr's tracebacks)."""
    import shutil

    src = tmp_path / "s.zarr"
    shutil.copytree(fx["pusht_v2"], src)
    if damage == "actions-metadata":
        meta = src / "data" / "action" / ".zarray"
        meta.write_text(meta.read_text()[:10])
        names: tuple[str, ...] = ("key data/action", "cannot read its metadata")
    else:
        chunk = src / "meta" / "episode_ends" / "0"
        chunk.write_bytes(chunk.read_bytes()[:3])
        names = ("key meta/episode_ends", "cannot read")
    refused(src, out=tmp_path / "o.zarr", names=("s.zarr", *names))


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (("--window", "1"), ("window", "at least 2")),
        (("--window", "99999999999999999999"), ("window", "below 2**63")),
        (("--min-len", "-99999999999999999999"), ("min_len", "non-negative")),
        (("--q", "1.5"), ("q", "[0, 1]")),
        (("--bend-q", "-0.1"), ("bend_q must lie in [0, 1]",)),
        (("--exclude-head", "1"), ("exclude_head must lie in [0, 1), got 1",)),
        (("--min-len", "-1"), ("min_len must be non-negative",)),
        (("--keyframe-radius", "-2"), ("keyframe_radius must be non-negative",)),
        (("--stop-frac", "nan"), ("stop_frac must be a finite non-negative number",)),
        (("--labeler", "oracle"), ("unknown labeler", "oracle")),
        (("--workers", "0"), ("--workers must be at least 1",)),
        (("--labeler", "external"), ("needs --external FILE",)),
        (("--filter-key", "test"), ("mask/test", "train, valid")),
        (("--episodes", "4:9"), ("4:9", "selects no episode")),
        (
            ("--episodes", "demo_99"),
            ("no episode named 'demo_99'", "holds 4: 'demo_0', 'demo_1', 'demo_2', 'demo_10'"),
        ),
        (("--actions", "actions[1:"), ("--actions", "actions[1:", "unbalanced")),
        (("--gripper", "actions[x]"), ("--gripper", "cannot read columns 'x'")),
        (("--dims", "a:b"), ("--dims", "cannot read columns 'a:b'")),
        (("--dims", " "), ("--dims", "no columns")),
    ],
)
def test_out_of_range_parameters(
    args: tuple[str, ...], names: tuple[str, ...], fx: dict[str, Path], tmp_path: Path
) -> None:
    refused(fx["robomimic"], *args, out=tmp_path / "o.zarr", names=names)


def _masks(fx: dict[str, Path]) -> dict[str, np.ndarray]:
    with h5py.File(fx["robomimic"], "r") as f:
        return {n: np.zeros(len(f["data"][n]["actions"]), dtype=np.uint8) for n in f["data"]}


@pytest.mark.parametrize(
    ("make", "names"),
    [
        (
            lambda m: {**m, "demo_2": m["demo_2"][:-3]},
            ("masks.npz", "episode demo_2", "107 entries", "110 frames"),
        ),
        (
            lambda m: {**m, "demo_1": np.full(len(m["demo_1"]), 2)},
            ("masks.npz", "episode demo_1", "holds 2"),
        ),
        (
            lambda m: {k: v for k, v in m.items() if k != "demo_10"},
            (
                "masks.npz",
                "episode demo_10",
                "key --external",
                "no mask",
                "holds: demo_0, demo_1, demo_2",
            ),
        ),
        (
            lambda m: {**m, "demo_2": m["demo_2"][None, :]},
            ("masks.npz", "episode demo_2", "shape (T,)", "(1, 110)"),
        ),
    ],
)
def test_external_npz_of_wrong_length_or_values(
    make: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]],
    names: tuple[str, ...],
    fx: dict[str, Path],
    tmp_path: Path,
) -> None:
    np.savez(tmp_path / "masks.npz", **make(_masks(fx)))
    refused(
        fx["robomimic"],
        "--labeler",
        "external",
        "--external",
        tmp_path / "masks.npz",
        out=tmp_path / "o.zarr",
        names=names,
    )


def test_a_concatenated_mask_may_be_a_column(fx: dict[str, Path], tmp_path: Path) -> None:
    """(N, 1) as an npz member may be (T, 1): the same labels as (N,); (N, 2) is refused."""
    from skip_cli import labels

    flat = (np.arange(350) % 5 < 2).astype(np.uint8)
    stores = []
    for name, mask in (("flat", flat), ("column", flat[:, None])):
        np.save(tmp_path / f"{name}.npy", mask)
        out = tmp_path / f"{name}.zarr"
        args = [str(fx["robomimic"]), "--out", str(out), "--workers", "1", "--quiet",
                "--labeler", "external", "--external", str(tmp_path / f"{name}.npy")]  # fmt: skip
        assert CliRunner().invoke(app, args).exit_code == 0
        stores.append(labels.open(out))
    for a, b in zip(*stores, strict=True):
        np.testing.assert_array_equal(a.key, b.key)
    np.save(tmp_path / "two.npy", np.stack([flat, flat], axis=1))
    refused(fx["robomimic"], "--labeler", "external", "--external", tmp_path / "two.npy",
            out=tmp_path / "o.zarr", names=("two.npy", "(N,) or (N, 1)", "(350, 2)"))  # fmt: skip


def test_external_npy_of_wrong_length(fx: dict[str, Path], tmp_path: Path) -> None:
    np.save(tmp_path / "masks.npy", np.zeros(349, dtype=np.uint8))
    refused(
        fx["robomimic"],
        "--labeler",
        "external",
        "--external",
        tmp_path / "masks.npy",
        out=tmp_path / "o.zarr",
        names=("masks.npy", "349 entries", "350 frames"),
    )


def _zip_with_a_flipped_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    at = data.index(b"\x93NUMPY") + 200  # inside the first member's array bytes
    data[at] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "damage", ["truncated", "not-a-zip", "bad-crc", "objects", "zarr-chunk", "not-npy"]
)
def test_external_masks_that_do_not_read(damage: str, fx: dict[str, Path], tmp_path: Path) -> None:
    """numpy's, zipfile's and zarr's own errors of a damaged mask file are one line too."""
    masks = _masks(fx)
    path = tmp_path / "masks.npz"
    np.savez(path, **masks)
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "not-a-zip":
        path.write_bytes(b"PK\x03\x04" + b"garbage" * 10)
    elif damage == "bad-crc":
        _zip_with_a_flipped_byte(path)
    elif damage == "objects":
        np.savez(path, **{**masks, "demo_1": np.array([None] * len(masks["demo_1"]))})
    elif damage == "not-npy":  # numpy called it pickled data, and advised allow_pickle
        path = tmp_path / "masks.npy"
        path.write_text("hello\n")
    else:
        import zarr

        path = tmp_path / "masks.zarr"
        whole = (np.arange(sum(map(len, masks.values()))) % 3 == 0).astype(np.uint8)
        zarr.create_array(str(path), data=whole, chunks=(64,))
        (path / "c" / "1").write_bytes(b"not a chunk")
    line = refused(
        fx["robomimic"],
        "--labeler",
        "external",
        "--external",
        path,
        out=tmp_path / "o.zarr",
        names=(path.name, "key --external", "cannot read the external masks"),
    )
    if damage != "objects":  # numpy's advice to allow pickles, for a file that is no zip
        assert "allow_pickle" not in line, line


def test_a_source_rewritten_while_it_is_labeled_is_refused(
    fx: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Rewritten in place (same size) during the run: exit 0 before, the labels of a
    mixture and a SHA-256 of neither. Here the modification time moves between the start
    and the end of the run."""
    import skip_cli.sources as sources

    real = sources.source_mtime
    calls: list[int] = []

    def moving(path: object) -> int | None:
        calls.append(1)
        t = real(path)  # type: ignore[arg-type]
        return None if t is None else t + len(calls)

    monkeypatch.setattr(sources, "source_mtime", moving)
    out = tmp_path / "o.zarr"
    result = CliRunner().invoke(app, [str(fx["robomimic"]), "--out", str(out), "--quiet"])
    assert result.exit_code == 2, result.output
    assert result.stderr.strip() == (
        f"skip-annotate: error: {fx['robomimic']}: the source changed while it was labeled "
        "(its size or modification time); nothing was written: run again once it is complete"
    )
    assert not out.exists() and not Path(f"{out}.partial").exists()


@pytest.mark.parametrize("out", [".", "", "/"])
def test_an_output_named_dot_or_root_is_one_line(
    out: str, fx: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A ValueError traceback ("has an empty name"), exit 1."""
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, [str(fx["robomimic"]), "--out", out, "--quiet"])
    assert result.exit_code == 2, result.output
    line = result.stderr.strip()
    assert line.startswith("skip-annotate: error: ") and "\n" not in line, line
    assert "name the output itself (a file or folder name)" in line, line
    assert sorted(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kind", ["folder", "file"])
def test_a_partial_name_holding_something_else_is_refused(
    kind: str, fx: dict[str, Path], tmp_path: Path
) -> None:
    """A user's folder or file at <out>.partial was removed without a word, exit 0."""
    partial = tmp_path / "notes.zarr.partial"
    if kind == "folder":
        partial.mkdir()
        (partial / "my_notes.txt").write_text("precious")
    else:
        partial.write_text("precious")
    result = CliRunner().invoke(app, [str(fx["robomimic"]), "--out", str(tmp_path / "notes.zarr")])
    assert result.exit_code == 2, result.output
    line = result.stderr.strip()
    assert "\n" not in line and line.startswith("skip-annotate: error: "), line
    assert f"{partial}: exists and is not an interrupted skip-annotate run" in line, line
    assert not (tmp_path / "notes.zarr").exists()
    held = partial / "my_notes.txt" if kind == "folder" else partial
    assert held.read_text() == "precious"
    # What a run leaves (here one killed before its first manifest) is replaced.
    if kind == "folder":
        (partial / "my_notes.txt").unlink()
        (partial / "zarr.json").write_text("{}")
        (partial / "key").mkdir()
        ok = CliRunner().invoke(
            app, [str(fx["robomimic"]), "--out", str(tmp_path / "notes.zarr"), "--quiet"]
        )
        assert ok.exit_code == 0, ok.stderr
        assert not partial.exists()


def test_infinities_of_both_signs_are_one_line_without_numpy_warnings(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    import shutil

    src = tmp_path / "inf.hdf5"
    shutil.copy(fx["robomimic"], src)
    with h5py.File(src, "r+") as f:
        f["data/demo_1/actions"][50, 0] = np.inf
        f["data/demo_1/actions"][51, 1] = -np.inf
    refused(src, out=tmp_path / "o.zarr", names=("episode demo_1", "frame 50", "non-finite"))
    # Finite values whose sum overflows are no error and print nothing.
    with h5py.File(src, "r+") as f:
        f["data/demo_1/actions"][50, :2] = 1e308
        f["data/demo_1/actions"][51, :2] = 1e308
    result = CliRunner().invoke(
        app, [str(src), "--out", str(tmp_path / "big.zarr"), "--workers", "1", "--quiet"]
    )
    assert result.exit_code == 0, result.output + result.stderr
    assert result.stderr == ""


def test_external_file_missing_or_unused(fx: dict[str, Path], tmp_path: Path) -> None:
    refused(
        fx["robomimic"],
        "--labeler",
        "external",
        "--external",
        tmp_path / "none.npz",
        out=tmp_path / "o.zarr",
        names=("none.npz", "no such"),
    )
    np.savez(tmp_path / "m.npz", **_masks(fx))
    refused(
        fx["robomimic"],
        "--external",
        tmp_path / "m.npz",
        out=tmp_path / "o.zarr",
        names=("--labeler external",),
    )


def test_existing_output_without_overwrite(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    out.mkdir()
    (out / "precious").write_text("keep me")
    before = fingerprint(out)
    result = CliRunner().invoke(app, [str(fx["robomimic"]), "--out", str(out), "--workers", "1"])
    assert result.exit_code == 2
    line = result.stderr.strip()
    assert "\n" not in line and str(out) in line and "--overwrite" in line
    assert fingerprint(out) == before
    assert not Path(str(out) + ".partial").exists()


def test_overwrite_replaces_only_a_labels_store(fx: dict[str, Path], tmp_path: Path) -> None:
    """A folder of something else, a file, or a zarr store that is no labels store, given as
    --out, is never removed, not even with --overwrite; a labels store is replaced."""
    folder, file, dataset = tmp_path / "keep", tmp_path / "file.txt", tmp_path / "data.zarr"
    folder.mkdir()
    (folder / "precious").write_text("mine")
    file.write_text("mine")
    dataset.mkdir()
    (dataset / "zarr.json").write_text('{"zarr_format": 3, "node_type": "group"}')

    def run(out: Path) -> Result:
        args = [str(fx["robomimic"]), "--out", str(out), "--workers", "1", "--overwrite"]
        return CliRunner().invoke(app, args)

    for out in (folder, file, dataset):
        before = fingerprint(out)
        result = run(out)
        assert result.exit_code == 2, result.output
        line = result.stderr.strip()
        assert "\n" not in line and "is not a labels store" in line, line
        assert fingerprint(out) == before
    labels_out = tmp_path / "labels.zarr"
    for _ in range(2):  # the second run replaces the first run's store
        assert run(labels_out).exit_code == 0


def test_output_inside_the_source_is_refused(fx: dict[str, Path], tmp_path: Path) -> None:
    store = tmp_path / "umi.zarr"
    shutil.copytree(fx["umi_v3"], store)
    refused(store, out=store / "labels.zarr", names=("must not be an input",))


def test_output_holding_the_source_or_the_masks_is_refused(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """An output that would replace the source's folder, or the masks file, is refused even
    with --overwrite, and both stay as they were."""
    folder = tmp_path / "data"
    folder.mkdir()
    source = Path(shutil.copy(fx["robomimic"], folder / "demos.hdf5"))
    masks = folder / "masks.npz"
    np.savez(masks, **_masks(fx))
    before = {p: fingerprint(p) for p in (source, masks)}
    for out, extra in ((folder, []), (masks, ["--labeler", "external", "--external", masks])):
        argv = [source, "--out", out, "--overwrite", "--workers", "1", *extra]
        result = CliRunner().invoke(app, [str(a) for a in argv])
        assert result.exit_code == 2, result.output + result.stderr
        line = result.stderr.strip()
        assert "\n" not in line and "must not be an input" in line and str(out) in line, line
    assert {p: fingerprint(p) for p in before} == before


def test_error_in_a_worker_process_leaves_nothing(tmp_path: Path) -> None:
    """A bad last episode, found by a spawned worker: same line, exit 2, no output."""
    path = tmp_path / "late.hdf5"
    with h5py.File(path, "w") as f:
        rng = np.random.default_rng(3)
        for i in range(12):
            a = rng.normal(size=(30, 3))
            if i == 11:
                a[4, 1] = np.nan
            f[f"data/demo_{i}/actions"] = a
    before = fingerprint(path)
    out = tmp_path / "o.zarr"
    env = {**os.environ, "PYTHONPATH": str(REPO / "python")}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "skip_cli.commands.annotate",
            str(path),
            "--out",
            str(out),
            "--workers",
            "2",
        ],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert proc.returncode == 2
    line = proc.stderr.strip()
    assert "\n" not in line and "Traceback" not in line
    for name in ("late.hdf5", "episode demo_11", "key actions", "frame 4, column 1"):
        assert name in line, (name, line)
    assert not out.exists() and not Path(str(out) + ".partial").exists()
    assert fingerprint(path) == before


@pytest.mark.parametrize("episodes", [12, 1])
def test_a_bad_episode_is_found_at_once_whatever_the_window(tmp_path: Path, episodes: int) -> None:
    """The episode a batch failed on is found by the core's checks alone: the episodes
    before it were labeled again one by one, which at a window of 2^40 takes hours each."""
    path = tmp_path / "late.hdf5"
    with h5py.File(path, "w") as f:
        rng = np.random.default_rng(3)
        for i in range(episodes):
            a = rng.normal(size=(30, 3))
            if i == episodes - 1:
                a[4, 1] = np.nan
            f[f"data/demo_{i}/actions"] = a
    out = tmp_path / "o.zarr"
    argv = [str(path), "--out", str(out), "--workers", "1", "--window", str(2**40)]
    code = "from skip_cli.commands.annotate import main; main()"
    proc = subprocess.run(
        [sys.executable, "-c", code, *argv],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip()
    assert "\n" not in line and f"episode demo_{episodes - 1}" in line and "NaN" in line, line
    assert not out.exists() and not Path(str(out) + ".partial").exists()


def test_label_many_finds_the_bad_episode_without_labeling_the_others(
    fx: dict[str, Path],
) -> None:
    """The per-episode path (sources read episode by episode) finds it the same way."""
    from skip_cli.annotate_job import Job, Prepared, Task, default_params, label_many, prepare
    from skip_cli.sources import SourceError, open_source

    params = {**default_params(), "window": 2**40}
    job = Job(source=str(fx["robomimic"]), format="hdf5", params=params)
    with open_source(fx["robomimic"]) as src:
        preps = [prepare(src, Task(i), job) for i in range(3)]
        bad = preps[2].spectrum.copy()
        bad[3, 0] = np.inf
        preps[2] = Prepared(preps[2].task, preps[2].signals, bad, None)
        with pytest.raises(SourceError, match="Inf"):
            label_many(src, preps, job)


@pytest.mark.parametrize(
    ("kind", "blocked", "extra"),
    [("lerobot", "pyarrow", "skip-cli[lerobot]"), ("ros2", "mcap", "skip-cli[mcap]")],
)
def test_a_format_without_its_extra_names_the_extra(
    kind: str, blocked: str, extra: str, tmp_path: Path
) -> None:
    """LeRobot needs pyarrow and MCAP the mcap packages, which the `cli` extra leaves out."""
    import subprocess
    import sys

    from fixtures.make_fixtures_lerobot_mcap import make_arrays, make_lerobot_v30, make_mcap_folder

    episodes = make_arrays()
    source = (
        make_lerobot_v30(tmp_path / "lerobot", episodes)
        if kind == "lerobot"
        else make_mcap_folder(tmp_path / "ros2", episodes, "ros2")
    )
    code = (
        "import sys\n"
        f"for name in ({blocked!r}, {blocked + '.parquet'!r}, {blocked + '.reader'!r}):\n"
        "    sys.modules[name] = None\n"
        "from skip_cli.commands.annotate import main\n"
        "main()\n"
    )
    out = tmp_path / "o.zarr"
    done = subprocess.run(
        [sys.executable, "-c", code, str(source), "--out", str(out)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and extra in done.stderr, done.stderr
    # The index's name and a clone's path both: the project is installed from either.
    assert f"pip install '.[{extra.split('[')[1]}'" in done.stderr, done.stderr
    assert not out.exists()


@pytest.mark.parametrize("name", ["robomimic", "umi_v3"])
def test_a_nan_in_an_unused_signal_is_no_error(
    name: str, fx: dict[str, Path], tmp_path: Path
) -> None:
    """SPEC section 6 refuses NaN or Inf in used signals: the eef positions of a labeler
    that reads none are not read at all (a NaN there refused the run), while msk, which
    reads them, and a selector given by name still refuse it."""
    import zarr

    from skip_cli import labels

    src = tmp_path / fx[name].name
    key = "obs/robot0_eef_pos" if name == "robomimic" else "data/robot0_eef_pos"
    if name == "robomimic":
        shutil.copy(fx[name], src)
        with h5py.File(src, "r+") as f:
            f[f"data/demo_1/{key}"][4, 1] = np.nan
    else:
        shutil.copytree(fx[name], src)
        eef = zarr.open_array(str(src / key), mode="r+")
        eef[40, 1] = np.nan
    ok = tmp_path / "ok.zarr"
    for args in (["--labeler", "velocity"], ["--no-bend", "--no-keyframes"]):
        result = CliRunner().invoke(
            app, [str(src), "--out", str(ok), "--workers", "1", "--quiet", "--overwrite", *args]
        )
        assert result.exit_code == 0, (args, result.stderr)
        store = labels.open(ok)
        assert store.keys["eef"] is None, store.keys
        clean = tmp_path / "clean.zarr"
        done = CliRunner().invoke(app, [str(fx[name]), "--out", str(clean), "--workers", "1",
                                        "--quiet", "--overwrite", *args])  # fmt: skip
        assert done.exit_code == 0, (args, done.stderr)
        for a, b in zip(store, labels.open(clean), strict=True):
            np.testing.assert_array_equal(a.key, b.key)
            np.testing.assert_array_equal(a.t_star, b.t_star)
    refused(src, out=tmp_path / "o.zarr", names=(f"key {key}", "non-finite"))
    refused(src, "--labeler", "velocity", "--eef", key, out=tmp_path / "o.zarr",
            names=(f"key {key}", "non-finite"))  # fmt: skip


def _robomimic_with(path: Path, make: Callable[[h5py.Group], None]) -> Path:
    """A one-demo robomimic-layout file whose ``data/demo_0`` gets ``make``'s datasets."""
    with h5py.File(path, "w") as f:
        demo = f.create_group("data/demo_0")
        demo.attrs["num_samples"] = 60
        make(demo)
    return path


def test_an_hdf5_array_type_is_refused_not_read_as_garbage(tmp_path: Path) -> None:
    """An ``H5T_ARRAY`` dataset (a (3,) float element per frame): numpy folds the element
    shape into a float array, which was labeled from memory never filled in (exit 0)."""
    element = np.dtype(("f8", (3,)))

    def make(demo: h5py.Group) -> None:
        demo.create_dataset("actions", shape=(60,), dtype=element)

    src = _robomimic_with(tmp_path / "array_type.hdf5", make)
    refused(src, out=tmp_path / "o.zarr", names=("demo_0", "actions", "must hold numbers"))


def test_an_act_array_type_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "act"
    folder.mkdir()
    element = np.dtype(("f8", (3,)))
    with h5py.File(folder / "episode_0.hdf5", "w") as f:
        f.create_dataset("action", shape=(60,), dtype=element)
        f.create_dataset("observations/qpos", data=np.zeros((60, 3)))
    refused(folder, out=tmp_path / "o.zarr", names=("episode_0", "action", "must hold numbers"))


def test_an_array_too_large_to_read_is_one_line(tmp_path: Path) -> None:
    """Declared (10**7, 10**6) float64 (nothing written, chunked): a MemoryError traceback."""

    def make(demo: h5py.Group) -> None:
        demo.create_dataset("actions", shape=(10**7, 10**6), dtype="f8", chunks=(1, 1024))

    src = _robomimic_with(tmp_path / "huge.hdf5", make)
    refused(src, out=tmp_path / "o.zarr", names=("demo_0", "actions", "too large to read"))


def test_an_unreadable_huge_array_is_reported_without_reading(tmp_path: Path) -> None:
    """Rank 3 of a declared 10**12 bytes a frame: its rank is said, nothing is allocated."""

    def make(demo: h5py.Group) -> None:
        demo.create_dataset("actions", shape=(60, 10**6, 10**6), dtype="u1", chunks=(1, 1, 1024))

    src = _robomimic_with(tmp_path / "huge3.hdf5", make)
    refused(src, out=tmp_path / "o.zarr", names=("demo_0", "actions", "rank 3"))


@pytest.mark.parametrize("key", ["data/action", "data/eef"])
def test_a_zero_dimensional_zarr_array_is_refused(key: str, tmp_path: Path) -> None:
    """A 0-d array was read as T values of memory never filled in (exit 0)."""
    import zarr

    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    if key == "data/action":
        root.create_array("data/action", shape=(), dtype="f8")
    else:
        root.create_array("data/action", data=np.random.default_rng(0).normal(size=(150, 2)))
        root.create_array(key, shape=(), dtype="f8")
    root.create_array("meta/episode_ends", data=np.array([50, 100, 150]))
    extra = ("--eef", key) if key != "data/action" else ()
    refused(tmp_path / "s.zarr", *extra, out=tmp_path / "o.zarr", names=(key, "rank 0"))


def test_a_huge_zarr_image_array_is_reported_without_reading(tmp_path: Path) -> None:
    import zarr

    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    root.create_array("data/action", data=np.random.default_rng(0).normal(size=(150, 2)))
    root.create_array("data/img", shape=(150, 10**6, 10**6), dtype="u1", chunks=(1, 1, 1024))
    root.create_array("meta/episode_ends", data=np.array([50, 100, 150]))
    refused(tmp_path / "s.zarr", "--actions", "data/img", out=tmp_path / "o.zarr",
            names=("data/img", "rank 3"))  # fmt: skip


def test_an_episode_name_that_is_not_utf8(tmp_path: Path) -> None:
    """h5py gives such a name as bytes: an AttributeError traceback before, then the whole
    file was refused. Now such an episode is refused where selected, as in an ACT folder."""
    bad = tmp_path / "bad.hdf5"
    walk = np.cumsum(np.random.default_rng(0).normal(size=(60, 7)), axis=0)
    with h5py.File(bad, "w") as f:
        data = f.create_group("data")
        h5py.Group(h5py.h5g.create(data.id, b"demo_\xff"))["actions"] = walk
        data["demo_0/actions"] = walk
        f["mask/good"] = np.array([b"demo_0"])
        f["mask/odd"] = np.array([b"demo_\xff", b"demo_0"])
    refused(bad, out=tmp_path / "o.zarr", names=("bad.hdf5", "'demo_\\udcff'", "not valid UTF-8"))
    refused(bad, "--filter-key", "odd", out=tmp_path / "o.zarr", names=("not valid UTF-8",))
    for picked in (["--episodes", "demo_0"], ["--filter-key", "good"]):
        out = tmp_path / f"{picked[0][2:]}.zarr"
        result = CliRunner().invoke(app, [str(bad), "--out", str(out), "--quiet", *picked])
        assert result.exit_code == 0, result.stderr
        assert labels.open(out).names == ["demo_0"]
    with open_source(bad) as src:  # the API reads it under the name the OS would give
        assert src.episodes() == ["demo_0", os.fsdecode(b"demo_\xff")]
        np.testing.assert_array_equal(src.read(1).actions, walk)
        assert "actions" in src.keys(1)


def test_listing_an_episode_with_an_object_that_cannot_be_opened_is_damage() -> None:
    """h5py's visititems raises KeyError for an object whose header is damaged ("invalid
    dataset size, likely file corruption"); the hint that lists an episode's arrays let it
    through as a traceback."""
    from skip_cli.sources.hdf5 import H5_ERRORS, list_arrays

    class Damaged:
        def visititems(self, visit: object) -> None:
            raise KeyError("Unable to synchronously open object (invalid dataset size)")

    with pytest.raises(H5_ERRORS, match="invalid dataset size"):
        list_arrays(Damaged())


def test_a_fifo_where_a_zarr_chunk_is_read_is_refused_not_waited_on(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """A FIFO in place of a zarr chunk hung the command. Only what a reader reads is looked
    at: a socket elsewhere in the folder (git's fsmonitor leaves one) is no concern."""
    import socket

    store = Path(shutil.copytree(fx["umi_v3"], tmp_path / "fifo.zarr"))
    (store / ".git").mkdir()
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(store / ".git" / "fsmonitor.ipc"))
        ok = CliRunner().invoke(app, [str(store), "--out", str(tmp_path / "a.zarr"), "--quiet"])
        assert ok.exit_code == 0, ok.stderr
        chunk = sorted((store / "data" / "action" / "c").rglob("*"))[-1]
        assert chunk.is_file()
        chunk.unlink()
        os.mkfifo(chunk)
        refused(store, out=tmp_path / "o.zarr", names=(str(chunk), "FIFO"))
        # Given as a file:// URL, the store is a local folder too (it hung).
        url = CliRunner().invoke(app, [f"file://{store}", "--out", str(tmp_path / "u.zarr")])
        assert url.exit_code == 2, url.output
        assert str(chunk) in url.stderr and "FIFO" in url.stderr and url.stderr.count("\n") == 1


def test_a_fifo_as_the_source_file_is_refused(tmp_path: Path) -> None:
    fifo = tmp_path / "demos.hdf5"
    os.mkfifo(fifo)
    refused(fifo, out=tmp_path / "o.zarr", names=("demos.hdf5", "FIFO"))


def test_an_episode_file_name_that_is_not_utf8(fx: dict[str, Path], tmp_path: Path) -> None:
    """labels.zarr stores names as UTF-8: a traceback at the end of the run before (and the
    folder's SHA-256 raised first: the listing now hashes such a name as its bytes)."""
    folder = Path(shutil.copytree(fx["act"], tmp_path / "act"))
    odd = os.fsdecode(b"episode_\xff.hdf5")
    shutil.copy(folder / "episode_0.hdf5", folder / odd)
    refused(folder, out=tmp_path / "o.zarr", names=("act", "not valid UTF-8"))
    # Left out of the selection, it is only a name in the listing.
    result = CliRunner().invoke(
        app, [str(folder), "--out", str(tmp_path / "p.zarr"), "--episodes", "0:2", "--quiet"]
    )
    assert result.exit_code == 0, result.stderr


def test_a_zarr_store_with_both_v2_and_v3_metadata(fx: dict[str, Path], tmp_path: Path) -> None:
    """``zarr migrate v3`` keeps the v2 metadata beside the v3 by default: such a store is
    read (zarr's own two-line warning held back), unless the two place other episodes."""
    import zarr
    from zarr.metadata.migrate_v3 import migrate_v2_to_v3

    from skip_cli import labels

    store = Path(shutil.copytree(fx["pusht_v2"], tmp_path / "migrated.zarr"))
    migrate_v2_to_v3(input_store=zarr.storage.LocalStore(store))
    assert (store / "zarr.json").is_file() and (store / ".zgroup").is_file()
    result = CliRunner().invoke(app, [str(store), "--out", str(tmp_path / "m.zarr"), "--quiet"])
    assert result.exit_code == 0 and result.stderr == "", result.stderr
    plain = CliRunner().invoke(app, [str(fx["pusht_v2"]), "--out", str(tmp_path / "p.zarr")])
    assert plain.exit_code == 0
    np.testing.assert_array_equal(
        labels.open(tmp_path / "m.zarr").array("key"), labels.open(tmp_path / "p.zarr").array("key")
    )
    # The v2 metadata of the episode ends edited (the chunks are shared): two readings.
    zarray = store / "meta" / "episode_ends" / ".zarray"
    meta = json.loads(zarray.read_text())
    meta["shape"] = [meta["shape"][0] - 1]
    zarray.write_text(json.dumps(meta))
    refused(store, out=tmp_path / "o.zarr", names=("migrated.zarr", "both zarr v3", "disagree"))
