"""Ctrl-C on a terminal sends SIGINT to the whole process group: skip-annotate's worker
processes (a process pool's, or a local Dask cluster's) get it too. The command still ends
in one line, exit 130, and leaves either nothing or a partial run that ``--resume`` takes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fixtures.make_fixtures import make_robomimic_many
from skip_cli.labels import partial_path, read_manifest
from tests.conftest import REPO


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_robomimic_many(tmp_path_factory.mktemp("interrupt") / "many.hdf5", 640)


def _children(pid: int) -> list[int]:
    """Every process below ``pid`` (Linux /proc)."""
    found = []
    todo = [pid]
    while todo:
        parent = todo.pop()
        for task in Path(f"/proc/{parent}/task").glob("*"):
            try:
                kids = [int(k) for k in (task / "children").read_text().split()]
            except OSError:
                continue
            found += kids
            todo += kids
    return found


def interrupted_once_workers_start(out: Path, *args: object, workers: int) -> str:
    """Start skip-annotate in its own process group, send the group SIGINT as soon as
    ``workers`` processes have started below it, and return its standard error."""
    code = "from skip_cli.commands.annotate import main; main()"

    def default_sigint() -> None:  # CI shells may start the tests with SIGINT ignored
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    proc = subprocess.Popen(
        [sys.executable, "-c", code, *map(str, args), "--out", str(out), "--quiet"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=default_sigint,
    )
    try:
        deadline = time.monotonic() + 60
        while len(_children(proc.pid)) < workers and proc.poll() is None:
            assert time.monotonic() < deadline, "the workers never started"
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    return err


def assert_one_line_and_nothing_half_done(err: str, out: Path) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("skip-annotate: interrupted; "), err
    assert not out.exists()
    partial = partial_path(out)
    if "nothing was written" in lines[0]:
        assert not partial.exists()
    else:
        assert read_manifest(out) is not None and str(partial) in lines[0]


def test_ctrl_c_while_pool_workers_start(source: Path, tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    err = interrupted_once_workers_start(out, source, "--workers", "2", workers=2)
    assert_one_line_and_nothing_half_done(err, out)


def test_ctrl_c_while_a_local_cluster_starts(source: Path, tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    out = tmp_path / "labels.zarr"
    err = interrupted_once_workers_start(out, source, "--scheduler", "local:2", workers=2)
    assert_one_line_and_nothing_half_done(err, out)
