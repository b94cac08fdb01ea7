"""skip-annotate --scheduler (issue 9): a local Dask cluster of 2 workers writes the labels a
``--workers 1`` run writes, array by array and attribute by attribute except ``created``;
errors on the workers and unreachable schedulers are one line and exit 2."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fixtures.make_fixtures import make_bad, make_robomimic_many
from tests.conftest import run_annotate, store_contents

pytest.importorskip("distributed")

EPISODES = 96
"""16 batches of 6 episodes on 2 workers: more batches than are kept in flight."""


def skip_annotate(*args: object, kill: str | None = None) -> subprocess.CompletedProcess[str]:
    return run_annotate(
        *args, kill=kill, extra_env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}
    )


contents = store_contents


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_robomimic_many(tmp_path_factory.mktemp("cluster") / "many.hdf5", EPISODES)


@pytest.fixture(scope="module")
def one(source: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("one") / "one.zarr"
    done = skip_annotate(source, "--out", out, "--workers", "1")
    assert done.returncode == 0, done.stderr
    return out


def assert_same_store(two: Path, one: Path) -> None:
    got_attrs, got_array_attrs, got_arrays = contents(two)
    want_attrs, want_array_attrs, want_arrays = contents(one)
    assert {**got_attrs, "created": None} == {**want_attrs, "created": None}
    assert got_array_attrs == want_array_attrs
    assert sorted(got_arrays) == sorted(want_arrays)
    for name, want in want_arrays.items():
        assert got_arrays[name].dtype == want.dtype, name
        np.testing.assert_array_equal(got_arrays[name], want, err_msg=name)
    assert not Path(f"{two}.partial").exists()


def in_process_cluster() -> Any:
    """A running scheduler with one worker thread in this process (its folder is the
    test's, not the command's), reached over TCP as a remote one is."""
    import logging

    import distributed

    return distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp://",
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=logging.CRITICAL,
    )


def test_local_cluster_of_two_equals_one_worker(source: Path, one: Path, tmp_path: Path) -> None:
    two = tmp_path / "two.zarr"
    done = skip_annotate(source, "--out", two, "--scheduler", "local:2", "--json")
    assert done.returncode == 0, done.stderr
    assert '"workers": 2' in done.stdout
    assert_same_store(two, one)


def test_killed_cluster_run_resumes_on_the_cluster(source: Path, one: Path, tmp_path: Path) -> None:
    two = tmp_path / "two.zarr"
    killed = skip_annotate(source, "--out", two, "--scheduler", "local:2", kill="2")
    assert killed.returncode == -9, killed.stderr
    assert not two.exists() and Path(f"{two}.partial").exists()
    done = skip_annotate(source, "--out", two, "--scheduler", "local:2", "--resume")
    assert done.returncode == 0, done.stderr
    assert_same_store(two, one)


def test_bad_input_on_the_cluster_is_one_line_exit_2(tmp_path: Path) -> None:
    bad = make_bad(tmp_path / "nan.hdf5", "nan")
    out = tmp_path / "labels.zarr"
    local = skip_annotate(bad, "--out", tmp_path / "local.zarr", "--workers", "1")
    done = skip_annotate(bad, "--out", out, "--scheduler", "local:2")
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1, done.stderr
    assert done.stderr == local.stderr
    assert "episode demo_1" in done.stderr and "key actions" in done.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    ("scheduler", "message"),
    [
        # At once: Dask retries a refused connection until its timeout (30 s by default).
        ("tcp://127.0.0.1:1", "cannot connect: nothing listens there (connection refused)"),
        ("nonsense", "cannot connect"),
        ("local:0", "worker count"),
        ("local:two", "worker count"),
        ("local:\u00b2", "worker count"),  # a digit to str.isdigit, not to int()
    ],
)
def test_bad_scheduler_is_one_line_exit_2(
    source: Path, tmp_path: Path, scheduler: str, message: str
) -> None:
    out = tmp_path / "labels.zarr"
    done = skip_annotate(source, "--out", out, "--scheduler", scheduler)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith(f"skip-annotate: error: --scheduler {scheduler}: ")
    assert message in done.stderr
    assert not out.exists()
    assert not Path(f"{out}.partial").exists()


def test_a_server_that_never_answers_the_handshake_is_one_line(
    source: Path, tmp_path: Path
) -> None:
    """A port that accepts and says nothing (a Dask dashboard's, another service's): Dask's
    connect timeout does not cover the handshake, and the command waited without a word."""
    import socket

    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
        out = tmp_path / "labels.zarr"
        done = skip_annotate(source, "--out", out, "--scheduler", address)
    assert done.returncode == 2, done.stderr
    assert done.stderr == (
        f"skip-annotate: error: --scheduler {address}: cannot connect: no Dask scheduler "
        "answered within 2 s (another service on that port?)\n"
    )
    assert not out.exists() and not Path(f"{out}.partial").exists()


def test_scheduler_and_workers_exclude_each_other(source: Path, tmp_path: Path) -> None:
    done = skip_annotate(
        source, "--out", tmp_path / "l.zarr", "--scheduler", "local:2", "--workers", "2"
    )
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1, done.stderr
    assert "exclude each other" in done.stderr


def test_a_persistent_cluster_reads_the_file_now_at_the_path(tmp_path: Path) -> None:
    """Workers outlive a run on a cluster of one's own: the next run on the same path, which
    now holds another file, is labeled from that file, not from the one opened before."""
    import os

    path = tmp_path / "source.hdf5"
    make_robomimic_many(path, 4, seed=1)
    with in_process_cluster() as cluster:
        address = cluster.scheduler_address
        first = skip_annotate(path, "--out", tmp_path / "first.zarr", "--scheduler", address)
        assert first.returncode == 0, first.stderr
        os.replace(make_robomimic_many(tmp_path / "other.hdf5", 6, seed=2), path)
        again = skip_annotate(path, "--out", tmp_path / "again.zarr", "--scheduler", address)
        assert again.returncode == 0, again.stderr
    here = skip_annotate(path, "--out", tmp_path / "here.zarr", "--workers", "1")
    assert here.returncode == 0, here.stderr
    assert_same_store(tmp_path / "again.zarr", tmp_path / "here.zarr")


def test_relative_paths_reach_a_scheduler_whose_workers_run_elsewhere(tmp_path: Path) -> None:
    """The source and ``--external`` given relative to where skip-annotate runs: a running
    scheduler's workers (here in the test's own folder, not the command's) get them absolute
    (they failed with 'no such file' for a file that exists)."""
    import sys

    import h5py

    work = tmp_path / "work"
    work.mkdir()
    make_robomimic_many(work / "source.hdf5", 4, seed=1)
    with h5py.File(work / "source.hdf5", "r") as f:
        masks = {name: np.arange(len(g["actions"])) % 3 == 0 for name, g in f["data"].items()}
    np.savez(work / "masks.npz", **masks)
    code = "from skip_cli.commands.annotate import main; main()"
    external = ["--labeler", "external", "--external", "masks.npz"]

    make_bad(work / "nan.hdf5", "nan")

    def annotate_here(out: str, *args: str, source: str = "source.hdf5") -> str:
        done = subprocess.run(
            [sys.executable, "-c", code, source, "--out", out, *args, "--quiet"],
            cwd=work,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == (0 if source == "source.hdf5" else 2), done.stderr
        return done.stderr

    with in_process_cluster() as cluster:
        assert not (Path.cwd() / "source.hdf5").exists()  # the workers' folder
        annotate_here("there.zarr", *external, "--scheduler", cluster.scheduler_address)
        # An error a worker finds names the file as it was given, not made absolute.
        bad_there = annotate_here("bad.zarr", "--scheduler", cluster.scheduler_address,
                                  source="nan.hdf5")  # fmt: skip
    annotate_here("here.zarr", *external, "--workers", "1")
    assert_same_store(work / "there.zarr", work / "here.zarr")
    bad_here = annotate_here("bad.zarr", "--workers", "1", source="nan.hdf5")
    assert bad_there == bad_here and bad_here.startswith("skip-annotate: error: nan.hdf5: ")


def test_external_masks_gone_before_a_worker_reads_them_say_so(tmp_path: Path) -> None:
    """Masks that are not at their path where a worker opens them: 'no such file', not that
    the file is no .npz."""
    from skip_cli.annotate_job import External
    from skip_cli.sources import SourceError

    path = tmp_path / "masks.npz"
    np.savez(path, demo_0=np.zeros(3))
    masks = External.from_path(str(path))
    path.unlink()
    with pytest.raises(SourceError, match="no such external mask file"):
        masks.open()


def test_a_batch_the_cluster_lost_is_one_error() -> None:
    """Every worker holding the run died (its scattered job went with them: "already
    forgotten"), or the scheduler's connection was lost: Dask cancels the futures, which was
    a FutureCancelledError traceback, exit 1; now a WorkerError, one line."""
    from distributed.client import FutureCancelledError

    from skip_cli.annotate_job import Task, WorkerError
    from skip_cli.cluster import ClusterResults

    class Lost:
        def result(self) -> None:
            raise FutureCancelledError("k", "scheduler-connection-lost", "Client lost it")

        def cancel(self) -> None:
            pass

    class Client:
        def scheduler_info(self, n_workers: int = -1) -> dict[str, Any]:
            return {"workers": {"w": {}}}

        def scatter(self, items: list[Any], **kwargs: Any) -> list[Any]:
            return [object()]

        def submit(self, *args: Any, **kwargs: Any) -> Lost:
            return Lost()

        def close(self) -> None:
            pass

    results = ClusterResults(Client(), None, None, [Task(0), Task(1)])  # type: ignore[arg-type]
    with pytest.raises(WorkerError, match=r"lost a batch \(scheduler-connection-lost\)") as e:
        list(results)
    assert "\n" not in str(e.value)
