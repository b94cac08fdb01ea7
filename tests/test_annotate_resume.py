"""skip-annotate --resume (SPEC section 6): runs killed with SIGKILL at several points leave
only ``<out>.partial/``; the same command with ``--resume`` finishes them, and the finished
store equals an uninterrupted run's array by array and attribute by attribute, keeping the
first run's ``created``. Other parameters, another source or no partial run: exit 2."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import zarr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import skip_cli
from fixtures.make_fixtures import make_robomimic_many
from skip_cli import labels
from skip_cli.labels import MANIFEST
from tests.conftest import run_annotate, store_contents

EPISODES = 640
"""Five batches of 128 episodes labeled in this process; over one frame chunk in all."""


def skip_annotate(
    *args: object, kill: str | None = None, workers: int = 1
) -> subprocess.CompletedProcess[str]:
    return run_annotate(*args, "--workers", workers, kill=kill)


def contents(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray[Any, Any]]]:
    attrs, _, arrays = store_contents(path)
    return attrs, arrays


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_robomimic_many(tmp_path_factory.mktemp("resume") / "many.hdf5", EPISODES)


@pytest.fixture(scope="module")
def reference(source: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reference") / "labels.zarr"
    done = skip_annotate(source, "--out", out)
    assert done.returncode == 0, done.stderr
    assert not (out / MANIFEST).exists()
    return out


def assert_same_store(got: Path, want: Path, created: str) -> None:
    got_attrs, got_arrays = contents(got)
    want_attrs, want_arrays = contents(want)
    assert got_attrs["created"] == created
    assert {**got_attrs, "created": None} == {**want_attrs, "created": None}
    assert sorted(got_arrays) == sorted(want_arrays)
    for name, want_array in want_arrays.items():
        assert got_arrays[name].dtype == want_array.dtype, name
        np.testing.assert_array_equal(got_arrays[name], want_array, err_msg=name)
    assert not (got / MANIFEST).exists()


@pytest.mark.parametrize(
    ("kill", "episodes"),
    [
        ("0", 0),  # the empty store, before the first episode is written
        ("2", 256),  # mid-way, inside the first frame chunk
        ("unrecorded-3", 256),  # batch 3 written past the manifest's counts
        ("4", 512),  # mid-way, past the first frame chunk
        ("before-rename", EPISODES),  # everything written, not yet renamed
    ],
)
def test_killed_runs_resume_to_the_uninterrupted_store(
    source: Path, reference: Path, tmp_path: Path, kill: str, episodes: int
) -> None:
    out = tmp_path / "labels.zarr"
    partial = labels.partial_path(out)
    killed = skip_annotate(source, "--out", out, kill=kill)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert not out.exists() and partial.is_dir()
    manifest = json.loads((partial / MANIFEST).read_text())
    assert manifest["done"]["episodes"] == episodes
    assert len(manifest["episodes"]) == EPISODES
    if kill == "4":
        assert manifest["done"]["frames"] > labels.FRAME_CHUNK
    if kill.startswith("unrecorded"):
        written = zarr.open_array(str(partial / "key"), mode="r").shape[0]
        assert written > manifest["done"]["frames"]
    resumed = skip_annotate(source, "--out", out, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert out.is_dir() and not partial.exists()
    assert_same_store(out, reference, created=manifest["created"])


def test_resume_twice_after_two_kills(source: Path, reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    assert skip_annotate(source, "--out", out, kill="1").returncode == -signal.SIGKILL
    created = json.loads((labels.partial_path(out) / MANIFEST).read_text())["created"]
    # The resumed run is killed in turn: its checkpoints continue the first run's count.
    again = skip_annotate(source, "--out", out, "--resume", kill="3")
    assert again.returncode == -signal.SIGKILL, again.stderr
    manifest = json.loads((labels.partial_path(out) / MANIFEST).read_text())
    assert manifest["created"] == created
    assert manifest["done"]["episodes"] == 384
    assert skip_annotate(source, "--out", out, "--resume").returncode == 0
    assert_same_store(out, reference, created=created)


def test_a_run_without_resume_says_it_discards_the_interrupted_one(
    source: Path, reference: Path, tmp_path: Path
) -> None:
    """The killed run's line said to --resume; a run without it starts afresh, and says
    that the kept episodes are discarded (they were, silently)."""
    out = tmp_path / "labels.zarr"
    assert skip_annotate(source, "--out", out, kill="1").returncode == -signal.SIGKILL
    kept = json.loads((labels.partial_path(out) / MANIFEST).read_text())["done"]["episodes"]
    fresh = skip_annotate(source, "--out", out)
    assert fresh.returncode == 0, fresh.stderr
    (line,) = fresh.stderr.strip().splitlines()
    assert line.startswith("skip-annotate: warning: started afresh:"), line
    assert f"({kept} episodes kept) was discarded" in line and "--resume" in line
    assert out.is_dir() and not labels.partial_path(out).exists()
    assert_same_store(out, reference, created=labels.open(out).attrs["created"])
    # Nothing interrupted: nothing said.
    assert skip_annotate(source, "--out", out, "--overwrite").stderr == ""


def test_a_run_that_fails_before_writing_keeps_the_interrupted_one(
    source: Path, tmp_path: Path
) -> None:
    """Bad input before any episode is labeled: the interrupted run stays resumable, and
    no line says it was discarded."""
    out = tmp_path / "labels.zarr"
    assert skip_annotate(source, "--out", out, kill="1").returncode == -signal.SIGKILL
    manifest = (labels.partial_path(out) / MANIFEST).read_text()
    failed = skip_annotate(source, "--out", out, "--window", "1")
    assert failed.returncode == 2 and "discarded" not in failed.stderr, failed.stderr
    assert (labels.partial_path(out) / MANIFEST).read_text() == manifest


def test_resume_on_worker_processes(source: Path, reference: Path, tmp_path: Path) -> None:
    """--workers is no labeling parameter: a run killed in this process resumes on two."""
    out = tmp_path / "labels.zarr"
    assert skip_annotate(source, "--out", out, kill="2").returncode == -signal.SIGKILL
    created = json.loads((labels.partial_path(out) / MANIFEST).read_text())["created"]
    resumed = skip_annotate(source, "--out", out, "--resume", workers=2)
    assert resumed.returncode == 0, resumed.stderr
    assert_same_store(out, reference, created=created)


def test_resume_refuses_other_parameters(source: Path, tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    assert skip_annotate(source, "--out", out, kill="2").returncode == -signal.SIGKILL
    before = json.loads((labels.partial_path(out) / MANIFEST).read_text())
    others = [
        ("parameters", ["--window", "12"]),
        ("parameters", ["--no-bend"]),
        ("parameters", ["--episodes", "0:100"]),  # the selection is one of the run's
        ("signal selectors", ["--actions", "actions"]),
    ]
    said = {
        "--window": "--window 16 then, 12 now",
        "--no-bend": "--no-bend True then, False now",
        "--episodes": "--episodes None then, '0:100' now",
        "--actions": "--actions None then, 'actions' now",
    }
    for what, args in others:
        refused = skip_annotate(source, "--out", out, "--resume", *args)
        assert refused.returncode == 2, (args, refused.stderr)
        lines = refused.stderr.strip().splitlines()
        assert len(lines) == 1, (args, lines)
        assert f"the interrupted run had other {what} ({said[args[0]]})" in lines[0], lines
    # The partial run is untouched and still resumable.
    assert json.loads((labels.partial_path(out) / MANIFEST).read_text()) == before
    assert not out.exists()


def test_a_run_killed_before_the_source_was_hashed_resumes_where_the_file_is_unchanged(
    source: Path, reference: Path, tmp_path: Path
) -> None:
    """The SHA-256 is computed beside the labeling, and a large file's may not be done when
    the run stops: the manifest's size and modification time then show the file unchanged
    (they were checked, and the run refused, whatever its line said)."""
    out = tmp_path / "labels.zarr"
    assert skip_annotate(source, "--out", out, kill="2").returncode == -signal.SIGKILL
    path = labels.partial_path(out) / MANIFEST
    manifest = json.loads(path.read_text())
    assert manifest["source"]["mtime_ns"] == source.stat().st_mtime_ns
    manifest["source"]["sha256"] = None  # as a kill during a long hash leaves it
    path.write_text(json.dumps(manifest))
    done = skip_annotate(source, "--out", out, "--resume")
    assert done.returncode == 0, done.stderr
    assert_same_store(out, reference, created=manifest["created"])


def test_resume_refuses_a_run_killed_before_the_source_was_hashed_if_the_file_changed(
    source: Path, tmp_path: Path
) -> None:
    """Without the SHA-256, a file modified since (or a manifest of an earlier version, which
    recorded no modification time) cannot be shown unchanged: not resumed."""
    src = tmp_path / "many.hdf5"
    src.write_bytes(source.read_bytes())
    for case in ("touched", "no mtime"):
        out = tmp_path / f"{case}.zarr"
        assert skip_annotate(src, "--out", out, kill="2").returncode == -signal.SIGKILL
        path = labels.partial_path(out) / MANIFEST
        manifest = json.loads(path.read_text())
        manifest["source"]["sha256"] = None
        if case == "touched":
            st = src.stat()
            os.utime(src, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))
        else:
            del manifest["source"]["mtime_ns"]
        path.write_text(json.dumps(manifest))
        refused = skip_annotate(src, "--out", out, "--resume")
        assert refused.returncode == 2, case
        lines = refused.stderr.strip().splitlines()
        assert len(lines) == 1 and "SHA-256 was recorded" in lines[0], (case, lines)
        assert not out.exists() and json.loads(path.read_text()) == manifest


def test_resume_refuses_another_source(source: Path, tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    other = make_robomimic_many(tmp_path / "many.hdf5", EPISODES, seed=7)
    assert skip_annotate(other, "--out", out, kill="2").returncode == -signal.SIGKILL
    refused = skip_annotate(source, "--out", out, "--resume")
    assert refused.returncode == 2
    assert len(refused.stderr.strip().splitlines()) == 1
    assert "the interrupted run read another source" in refused.stderr
    # Same path, same size, other bytes: the recorded SHA-256 tells them apart.
    same_size = tmp_path / "same.hdf5"
    same_size.write_bytes(other.read_bytes())
    out2 = tmp_path / "labels2.zarr"
    assert skip_annotate(same_size, "--out", out2, kill="4").returncode == -signal.SIGKILL
    manifest = json.loads((labels.partial_path(out2) / MANIFEST).read_text())
    assert manifest["source"]["sha256"] is not None
    size = same_size.stat().st_size
    with h5py.File(same_size, "r+") as f:
        f["data/demo_0/actions"][0, 0] += 1.0
    assert same_size.stat().st_size == size
    refused = skip_annotate(same_size, "--out", out2, "--resume")
    assert refused.returncode == 2, refused.stderr
    assert "another source" in refused.stderr


def test_resume_refuses_external_masks_that_changed(source: Path, tmp_path: Path) -> None:
    # The masks are part of the run: same path, same size, other bytes is another run.
    with h5py.File(source, "r") as f:
        lengths = [len(f[f"data/demo_{i}/actions"]) for i in range(EPISODES)]
    masks = np.concatenate([np.arange(n) % 7 == 0 for n in lengths])
    external = tmp_path / "masks.npy"
    np.save(external, masks)
    out = tmp_path / "labels.zarr"
    args = ("--out", out, "--labeler", "external", "--external", external)
    assert skip_annotate(source, *args, kill="2").returncode == -signal.SIGKILL
    manifest = json.loads((labels.partial_path(out) / MANIFEST).read_text())
    assert manifest["external"]["size"] == external.stat().st_size
    np.save(external, ~masks)
    refused = skip_annotate(source, *args, "--resume")
    assert refused.returncode == 2, refused.stderr
    assert "external masks" in refused.stderr and len(refused.stderr.strip().splitlines()) == 1
    np.save(external, masks)
    resumed = skip_annotate(source, *args, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    full = skip_annotate(source, "--out", tmp_path / "full.zarr", *args[2:])
    assert full.returncode == 0, full.stderr
    _, got = contents(out)
    _, want = contents(tmp_path / "full.zarr")
    for name, array in want.items():
        np.testing.assert_array_equal(got[name], array, err_msg=name)


def _refused_once(refused: subprocess.CompletedProcess[str], what: str) -> str:
    assert refused.returncode == 2, refused.stderr
    lines = refused.stderr.strip().splitlines()
    assert len(lines) == 1 and what in lines[0] and "without --resume" in lines[0], lines
    return lines[0]


def test_resume_refuses_a_partial_store_whose_chunks_were_removed_or_changed(
    source: Path, tmp_path: Path
) -> None:
    """zarr stores no chunk of fill values, so a missing chunk file reads as zeros; the
    manifest lists the chunk files each checkpoint made durable, and a resume checks them."""
    out = tmp_path / "labels.zarr"
    partial = labels.partial_path(out)
    assert skip_annotate(source, "--out", out, kill="4").returncode == -signal.SIGKILL
    manifest = json.loads((partial / MANIFEST).read_text())
    chunks = manifest["chunks"]
    # The first frame chunk is whole (its size recorded), the second the growing last one.
    assert chunks["t_star/c/0"] > 0 and chunks["t_star/c/1"] == -1, chunks
    assert {"episodes/ends/c/0", "segments/bounds/c/0/0"} <= set(chunks)
    whole = partial / "t_star" / "c" / "0"
    data = whole.read_bytes()
    whole.unlink()
    line = _refused_once(skip_annotate(source, "--out", out, "--resume"), "is missing")
    assert str(whole) in line
    whole.write_bytes(data[:-10])
    _refused_once(skip_annotate(source, "--out", out, "--resume"), "has changed")
    last = partial / "t_star" / "c" / "1"
    last.unlink()
    whole.write_bytes(data)
    _refused_once(skip_annotate(source, "--out", out, "--resume"), "is missing")
    # The growing last chunk is read back on resume: bytes that do not decode are refused.
    last.write_bytes(b"not a zstd frame")
    _refused_once(skip_annotate(source, "--out", out, "--resume"), "does not decode")
    assert not out.exists() and (partial / MANIFEST).is_file()


def test_resume_without_a_partial_run(source: Path, tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    refused = skip_annotate(source, "--out", out, "--resume")
    assert refused.returncode == 2
    lines = refused.stderr.strip().splitlines()
    assert len(lines) == 1 and "no interrupted run" in lines[0]
    # A partial folder without a manifest (killed before its first checkpoint) is no run.
    labels.partial_path(out).mkdir()
    refused = skip_annotate(source, "--out", out, "--resume")
    assert refused.returncode == 2
    lines = refused.stderr.strip().splitlines()
    assert len(lines) == 1 and "no interrupted run to resume" in lines[0], lines
    assert not out.exists()


def test_a_run_without_resume_starts_again(source: Path, reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    assert skip_annotate(source, "--out", out, kill="2").returncode == -signal.SIGKILL
    created = json.loads((labels.partial_path(out) / MANIFEST).read_text())["created"]
    done = skip_annotate(source, "--out", out)
    assert done.returncode == 0, done.stderr
    assert not labels.partial_path(out).exists()
    attrs, _ = contents(out)
    assert_same_store(out, reference, created=attrs["created"])
    assert attrs["created"] >= created


def test_the_fast_parser_knows_resume() -> None:
    from skip_cli.commands.annotate import fast_arguments

    assert fast_arguments(["src.hdf5", "--resume"]) == {"source": "src.hdf5", "resume": True}


def _random_episode(rng: np.random.Generator, frames: int) -> skip_cli.EpisodeLabels:
    return skip_cli.annotate(
        np.cumsum(rng.normal(size=(frames, 3)), axis=0), rng.normal(size=(frames, 3))
    )


@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    frames=st.lists(st.integers(1, 40), min_size=1, max_size=12),
    cut=st.integers(0, 12),
    unrecorded=st.integers(0, 12),
    seed=st.integers(0, 2**32 - 1),
)
def test_writer_resumes_across_chunks(
    frames: list[int],
    cut: int,
    unrecorded: int,
    seed: int,
    tmp_path_factory: pytest.TempPathFactory,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Tiny chunks: a writer dropped after a checkpoint, with more chunks written past it,
    resumes into the same store as a writer that never stopped."""
    for name, size in (("FRAME_CHUNK", 16), ("EPISODE_CHUNK", 3), ("SEGMENT_CHUNK", 4)):
        monkeypatch.setattr(labels, name, size)
    rng = np.random.default_rng(seed)
    eps = [
        (f"ep_{i}", _random_episode(rng, n), {"actions": f"a{i % 2}"}) for i, n in enumerate(frames)
    ]
    cut = min(cut, len(eps))
    unrecorded = min(unrecorded, len(eps) - cut)
    run = {
        "params": {},
        "source": {"path": "x", "format": "f", "size": 1, "sha256": None},
        "selectors": {},
        "episodes": [name for name, _, _ in eps],
        "created": "2025-01-31T12:00:00Z",
    }
    finish = {"labeler": "msk", "params": {}, "source": {"path": "x"}, "dims": None}
    root = tmp_path_factory.mktemp("resume")
    want = root / "want.zarr"
    straight = labels.LabelsWriter(want)
    straight.append_many(eps)
    straight.finish(**finish, created=run["created"])

    got = root / "got.zarr"
    first = labels.LabelsWriter(got, run=run)
    for ep in eps[:cut]:
        first.append(*ep)
    first.checkpoint(force=True)
    for ep in eps[cut : cut + unrecorded]:
        first.append(*ep)
    for column in first._columns():
        column.flush()
    first._executor.shutdown(wait=True)
    del first  # as if killed: the partial store and its manifest stay
    manifest = labels.read_manifest(got)
    assert manifest is not None and manifest["done"]["episodes"] == cut
    second = labels.LabelsWriter(got, run=run, resume=manifest)
    second.append_many(eps[cut:])
    second.finish(**finish, created=manifest["created"])
    assert_same_store(got, want, created=run["created"])


def test_a_second_run_to_the_same_output_is_refused(source: Path, tmp_path: Path) -> None:
    """Two runs to one --out would write into one <out>.partial (the second removed the
    first's store under it): while one holds it, the other is refused, resume or not."""
    import fcntl
    import os

    out = tmp_path / "labels.zarr"
    assert skip_annotate(source, "--out", out, kill="1").returncode == -signal.SIGKILL
    partial = labels.partial_path(out)
    before = sorted(p.name for p in partial.rglob("*"))
    fd = os.open(partial, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as the running writer holds it
        for extra in ([], ["--resume"], ["--overwrite"]):
            refused = skip_annotate(source, "--out", out, *extra)
            assert refused.returncode == 2, refused.stderr
            (line,) = refused.stderr.strip().splitlines()
            assert f"{partial}: another run is writing it" in line, line
        assert sorted(p.name for p in partial.rglob("*")) == before
    finally:
        os.close(fd)
    # Let go of (the writer ended, however it ended), the store resumes.
    assert skip_annotate(source, "--out", out, "--resume").returncode == 0
    assert out.is_dir() and not partial.exists()


def test_the_lock_covers_a_linked_store_and_an_interrupted_rival(
    source: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """<out>.partial as a link to a folder is guarded as the folder is; a run interrupted
    while another writes the store leaves that store alone (it removed it as its own)."""
    import fcntl
    import os

    from typer.testing import CliRunner

    from skip_cli.commands import annotate as command

    out = tmp_path / "labels.zarr"
    target = tmp_path / "elsewhere"
    assert skip_annotate(source, "--out", out, kill="1").returncode == -signal.SIGKILL
    labels.partial_path(out).rename(target)
    labels.partial_path(out).symlink_to(target)
    before = sorted(p.name for p in target.rglob("*"))
    fd = os.open(target, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        refused = skip_annotate(source, "--out", out)
        assert refused.returncode == 2 and "another run is writing it" in refused.stderr

        # An interrupt before this run wrote anything: the rival's store stays.
        def interrupted(opts: object) -> None:
            raise KeyboardInterrupt

        monkeypatch.setattr(command, "run_annotate", interrupted)
        result = CliRunner().invoke(command.app, [str(source), "--out", str(out)])
        assert result.exit_code == 130
        assert "another run is writing" in result.stderr, result.stderr
        assert sorted(p.name for p in target.rglob("*")) == before
    finally:
        os.close(fd)


def test_a_new_writer_of_a_store_takes_over_from_an_old_one_in_this_process(
    tmp_path: Path,
) -> None:
    """A cell run again in a notebook: the first writer, still alive, holds the lock."""
    first = labels.LabelsWriter(tmp_path / "labels.zarr")
    second = labels.LabelsWriter(tmp_path / "labels.zarr")
    second.abort()
    assert first is not second and not labels.partial_path(tmp_path / "labels.zarr").exists()


def test_ctrl_c_while_the_writer_opens_blames_no_other_run(
    source: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An interrupt inside ``LabelsWriter(...)``, after it locked the store: the half-opened
    writer lets go of the lock, so the run says nothing was written, leaves nothing, and the
    next run is not refused (it said another run was writing, and left the folder)."""
    from typer.testing import CliRunner

    from skip_cli.commands import annotate as command

    out = tmp_path / "labels.zarr"
    checkpoint = labels.LabelsWriter.checkpoint

    def interrupted(self: labels.LabelsWriter, *, force: bool = False) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(labels.LabelsWriter, "checkpoint", interrupted)
    result = CliRunner().invoke(command.app, [str(source), "--out", str(out), "--workers", "1"])
    assert result.exit_code == 130, result.output
    assert "interrupted; nothing was written" in result.stderr, result.stderr
    assert "another run" not in result.stderr
    assert not labels.partial_path(out).exists() and not out.exists()
    monkeypatch.setattr(labels.LabelsWriter, "checkpoint", checkpoint)
    assert skip_annotate(source, "--out", out).returncode == 0
    assert out.is_dir()


def test_ctrl_c_before_a_remote_source_is_hashed_promises_no_resume(
    source: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Where nothing but the SHA-256 could show the source unchanged (a remote file has no
    modification time here) and the hash was not done, ``--resume`` would refuse the run:
    its line says so instead of advising it, and leaves nothing."""
    import threading

    from typer.testing import CliRunner

    import skip_cli.sources as sources
    from skip_cli.commands import annotate as command

    out = tmp_path / "labels.zarr"

    def never_done(path: object, stop: threading.Event | None = None) -> str:
        assert stop is not None
        stop.wait()
        return "0" * 64

    checkpoint = labels.LabelsWriter.checkpoint

    def interrupted_once_kept(self: labels.LabelsWriter, *, force: bool = False) -> None:
        checkpoint(self, force=True)
        if self.episodes:
            raise KeyboardInterrupt

    monkeypatch.setattr(sources, "source_mtime", lambda path: None)
    monkeypatch.setattr(sources, "source_sha256", never_done)
    monkeypatch.setattr(labels.LabelsWriter, "checkpoint", interrupted_once_kept)
    result = CliRunner().invoke(command.app, [str(source), "--out", str(out), "--workers", "1"])
    assert result.exit_code == 130, result.output
    (line,) = result.stderr.strip().splitlines()
    assert "nothing resumable was written" in line and "--resume" not in line, line
    assert not labels.partial_path(out).exists() and not out.exists()


def test_resume_refuses_a_whole_chunk_damaged_in_place(source: Path, tmp_path: Path) -> None:
    """Bytes flipped inside a whole chunk keep its size, which the manifest records; zstd's
    checksum of each chunk is what finds them (the resumed store could not be read)."""
    out = tmp_path / "labels.zarr"
    assert skip_annotate(source, "--out", out, kill="4").returncode == -signal.SIGKILL
    whole = labels.partial_path(out) / "ratio" / "c" / "0"
    data = bytearray(whole.read_bytes())
    data[len(data) // 2] ^= 0xFF
    whole.write_bytes(bytes(data))
    _refused_once(skip_annotate(source, "--out", out, "--resume"), "does not decode")
    assert not out.exists()


@pytest.mark.parametrize(
    ("edit", "says"),
    [
        (lambda m, p: m.update(done="x"), "records no progress"),
        (lambda m, p: m["done"].update(state={}), "statistics are damaged"),
        (lambda m, p: m["done"].update(episodes="many"), "progress is damaged"),
        (lambda m, p: m["done"].update(keys=[1]), "selectors are damaged"),
        (
            lambda m, p: (p / "key" / "zarr.json").unlink(),
            "array the interrupted run wrote is missing",
        ),
        # Counts edited by hand, each on its own, or all three to what they were earlier.
        (lambda m, p: m["done"].update(episodes=100), "the stored episodes end at"),
        (lambda m, p: m["done"].update(frames=10), "the manifest records 10 frames"),
        (lambda m, p: m["done"]["state"].update(horizon=3), "statistics disagree"),
    ],
)
def test_resume_refuses_a_manifest_or_store_damaged_or_edited(
    edit: Any, says: str, source: Path, tmp_path: Path
) -> None:
    """A traceback (exit 1) for a manifest of the wrong shape or a missing array's metadata;
    exit 0 and a wrong store for counts edited by hand. Now one line each, exit 2."""
    out = tmp_path / "labels.zarr"
    partial = labels.partial_path(out)
    assert skip_annotate(source, "--out", out, kill="4").returncode == -signal.SIGKILL
    manifest = json.loads((partial / MANIFEST).read_text())
    edit(manifest, partial)
    (partial / MANIFEST).write_text(json.dumps(manifest))
    refused = skip_annotate(source, "--out", out, "--resume")
    assert "Traceback" not in refused.stderr
    _refused_once(refused, says)
    assert not out.exists()


def test_resume_refuses_a_folder_source_whose_files_changed_in_place(tmp_path: Path) -> None:
    """A folder's SHA-256 is of its listing (SPEC section 5): a file rewritten with the same
    size left it unchanged, and the resumed store mixed two datasets. The manifest records
    the files' modification times as well."""
    import shutil

    from fixtures.make_fixtures import make_fixtures

    folder = Path(shutil.copytree(make_fixtures(tmp_path / "fx")["act"], tmp_path / "act"))
    out = tmp_path / "labels.zarr"
    assert skip_annotate(folder, "--out", out, kill="1").returncode == -signal.SIGKILL
    manifest = json.loads((labels.partial_path(out) / MANIFEST).read_text())
    assert manifest["done"]["episodes"] > 0 and manifest["source"]["stamp"]
    episode = folder / "episode_0.hdf5"
    size = episode.stat().st_size
    with h5py.File(episode, "r+") as f:
        f["action"][...] = f["action"][...][::-1].copy()
    assert episode.stat().st_size == size
    _refused_once(skip_annotate(folder, "--out", out, "--resume"), "a file of the source folder")
    # Unchanged, the same folder resumes to the store an uninterrupted run gives.
    out2 = tmp_path / "labels2.zarr"
    assert skip_annotate(folder, "--out", out2, kill="1").returncode == -signal.SIGKILL
    resumed = skip_annotate(folder, "--out", out2, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    full = skip_annotate(folder, "--out", tmp_path / "full.zarr")
    assert full.returncode == 0, full.stderr
    _, got = contents(out2)
    _, want = contents(tmp_path / "full.zarr")
    for name, array in want.items():
        np.testing.assert_array_equal(got[name], array, err_msg=name)


def test_a_run_that_fails_on_no_fault_of_its_input_keeps_its_durable_part(
    source: Path, reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A full disk (or a lost worker) after episodes were made durable removed them all,
    a failed --resume the earlier runs' work too. Now they are kept and --resume finishes;
    the error line says so, and names the output where the OSError names no file."""
    from typer.testing import CliRunner

    from skip_cli.commands.annotate import app

    monkeypatch.setenv(labels.KILL_ENV, "never")  # a checkpoint after every batch, no kill
    real = labels.LabelsWriter.append_results
    calls: list[int] = []

    def fills_the_disk(self: labels.LabelsWriter, batch: Any) -> None:
        calls.append(1)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        real(self, batch)

    monkeypatch.setattr(labels.LabelsWriter, "append_results", fills_the_disk)
    out = tmp_path / "labels.zarr"
    args = [str(source), "--out", str(out), "--workers", "1", "--quiet"]
    failed = CliRunner().invoke(app, args)
    assert failed.exit_code == 2, failed.output
    partial = Path(f"{out}.partial")
    assert failed.stderr.strip() == (
        f"skip-annotate: error: {out}: No space left on device; the 256 episodes made "
        f"durable are kept in {partial}: the same command with --resume finishes the run"
    )
    assert partial.is_dir() and not out.exists()
    created = json.loads((partial / MANIFEST).read_text())["created"]
    monkeypatch.setattr(labels.LabelsWriter, "append_results", real)
    done = CliRunner().invoke(app, [*args, "--resume"])
    assert done.exit_code == 0, done.stderr
    assert_same_store(out, reference, created)
