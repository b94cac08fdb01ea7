"""skip-annotate on fsspec URLs (issue 9): a ``file://`` URL of a zarr store and of a LeRobot
folder is detected, listed, read, sized and hashed through fsspec, on the cluster path too
(each worker opens the URL itself); the labels equal the local-path run's array by array,
and attribute by attribute except ``created`` and ``source.path`` (the URL as given)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fixtures.make_fixtures import make_umi_v3
from fixtures.make_fixtures_lerobot_mcap import make_arrays, make_lerobot_v21, make_lerobot_v30
from skip_cli.sources import open_source, source_sha256, source_size
from tests.conftest import run_annotate, store_contents

skip_annotate = run_annotate
contents = store_contents


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("fsspec")
    episodes = make_arrays()
    return {
        "zarr": make_umi_v3(out / "umi_v3.zarr", np.random.default_rng(7)),
        "lerobot_v21": make_lerobot_v21(out / "lerobot_v21", episodes),
        "lerobot_v30": make_lerobot_v30(out / "lerobot_v30", episodes),
    }


@pytest.fixture(scope="module")
def local_runs(
    sources: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("local")
    runs = {}
    for name, path in sources.items():
        runs[name] = out / f"{name}.zarr"
        done = skip_annotate(path, "--out", runs[name], "--workers", "1")
        assert done.returncode == 0, done.stderr
    return runs


def assert_same_labels(got: Path, want: Path, url: str) -> None:
    got_attrs, got_array_attrs, got_arrays = contents(got)
    want_attrs, want_array_attrs, want_arrays = contents(want)
    assert got_attrs["source"]["path"] == url
    for attrs in (got_attrs, want_attrs):
        attrs["created"] = None
        attrs["source"] = {**attrs["source"], "path": None}
    assert got_attrs == want_attrs
    assert got_array_attrs == want_array_attrs
    assert sorted(got_arrays) == sorted(want_arrays)
    for name, array in want_arrays.items():
        assert got_arrays[name].dtype == array.dtype, name
        np.testing.assert_array_equal(got_arrays[name], array, err_msg=name)


@pytest.mark.parametrize("name", ["zarr", "lerobot_v21", "lerobot_v30"])
def test_url_reads_as_the_local_path(sources: dict[str, Path], name: str) -> None:
    path = sources[name]
    url = path.resolve().as_uri()
    assert source_size(url) == source_size(path)
    assert source_sha256(url) == source_sha256(path)
    with open_source(path) as local, open_source(url) as remote:
        assert remote.format == local.format
        assert remote.path == url
        assert remote.episodes() == local.episodes()
        for i in range(len(local.episodes())):
            a, b = local.read(i), remote.read(i)
            np.testing.assert_array_equal(b.actions, a.actions)
            assert b.keys == a.keys


@pytest.mark.parametrize("name", ["zarr", "lerobot_v30"])
def test_url_annotates_as_the_local_path(
    sources: dict[str, Path], local_runs: dict[str, Path], tmp_path: Path, name: str
) -> None:
    url = sources[name].resolve().as_uri()
    out = tmp_path / "url.zarr"
    done = skip_annotate(url, "--out", out, "--workers", "1")
    assert done.returncode == 0, done.stderr
    assert_same_labels(out, local_runs[name], url)


@pytest.mark.parametrize("name", ["zarr", "lerobot_v21"])
def test_url_on_a_local_cluster_annotates_as_the_local_path(
    sources: dict[str, Path], local_runs: dict[str, Path], tmp_path: Path, name: str
) -> None:
    pytest.importorskip("distributed")
    url = sources[name].resolve().as_uri()
    out = tmp_path / "cluster.zarr"
    done = skip_annotate(url, "--out", out, "--scheduler", "local:2", "--json")
    assert done.returncode == 0, done.stderr
    assert '"workers": 2' in done.stdout
    assert_same_labels(out, local_runs[name], url)


def test_missing_url_is_one_line_exit_2(tmp_path: Path) -> None:
    url = (tmp_path / "absent.zarr").as_uri()
    out = tmp_path / "labels.zarr"
    done = skip_annotate(url, "--out", out)
    assert done.returncode == 2, done.stderr
    assert done.stderr == f"skip-annotate: error: {url}: no such file or folder\n"
    assert not out.exists()


@pytest.mark.parametrize("host", ["demo", "localhost"])
def test_a_file_url_with_a_host_is_one_line_exit_2(
    host: str, sources: dict[str, Path], tmp_path: Path
) -> None:
    """fsspec reads file://demo/x as the relative path demo/x (and file://localhost/x as
    localhost/x): the store labeled depended on the folder the workers ran in."""
    url = f"file://{host}{sources['zarr'].resolve()}"
    out = tmp_path / "labels.zarr"
    done = skip_annotate(url, "--out", out)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and f"not the host {host!r}" in done.stderr
    assert "file:///abs/path" in done.stderr and not out.exists()


def test_output_inside_a_file_url_source_is_refused(sources: dict[str, Path]) -> None:
    url = sources["zarr"].resolve().as_uri()
    done = skip_annotate(url, "--out", sources["zarr"] / "labels.zarr")
    assert done.returncode == 2, done.stderr
    assert "must not be an input" in done.stderr


@pytest.mark.parametrize("name", ["zarr", "lerobot_v30"])
def test_a_folder_on_another_filesystem_has_the_local_size_and_hash(
    sources: dict[str, Path], name: str
) -> None:
    """Listed through fsspec (here its in-memory filesystem), not through the local path a
    ``file://`` URL stands for."""
    import fsspec

    fs = fsspec.filesystem("memory")
    root = f"/skip-cli-test/{name}"
    fs.put(str(sources[name]), root, recursive=True)
    try:
        assert source_size(f"memory://{root}") == source_size(sources[name])
        assert source_sha256(f"memory://{root}") == source_sha256(sources[name])
    finally:
        fs.rm(root, recursive=True)


def test_a_linked_data_folder_counts_in_size_and_hash(
    sources: dict[str, Path], tmp_path: Path
) -> None:
    """A dataset whose ``data/`` is a link to a folder elsewhere (a shared cache) has the
    size and SHA-256 of the same dataset copied whole, by path and by URL alike."""
    import shutil

    real = sources["lerobot_v30"]
    linked = tmp_path / "linked"
    linked.mkdir()
    for entry in real.iterdir():
        if entry.name == "data":
            shutil.copytree(entry, tmp_path / "elsewhere")
            (linked / "data").symlink_to(tmp_path / "elsewhere", target_is_directory=True)
        elif entry.is_dir():
            shutil.copytree(entry, linked / entry.name)
        else:
            shutil.copy(entry, linked / entry.name)
    (linked / "meta" / "loop").symlink_to(linked, target_is_directory=True)  # listed once
    # The loop adds no file: the lines hashed are those of the real folder.
    want = (source_size(real), source_sha256(real))
    assert (source_size(linked), source_sha256(linked)) == want
    url = linked.resolve().as_uri()
    assert (source_size(url), source_sha256(url)) == want
