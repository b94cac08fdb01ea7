"""``skip-bench run``: the closed-loop comparison end to end, resuming, and the report."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("metaworld")
pytest.importorskip("torch")

from typer.testing import CliRunner

from skip_cli.bench import run as bench_run
from skip_cli.bench.env import WrapperSettings
from skip_cli.bench.run import (
    METHODS,
    ROW_KEYS,
    BenchConfig,
    compression,
    read_rows,
    run_bench,
    step_limit,
)
from skip_cli.commands.bench import main

# A tiny configuration: 3 demos, 1 seed, 3 episodes, a few optimiser steps of a small MLP, a
# short step limit and inner-step cap so that failing rollouts stay cheap.
TINY = BenchConfig(
    tasks=("pick-place-v3",),
    demos=3,
    seeds=1,
    episodes=3,
    steps=8,
    batch_size=64,
    hidden=16,
    layers=1,
    limit_factor=0.25,
    device="cpu",
    settings=WrapperSettings(max_inner_steps=15),
)


class Counter:
    """Counts the calls of a module function it replaces (and passes them through)."""

    def __init__(
        self, monkeypatch: pytest.MonkeyPatch, name: str, fail_at: int | None = None
    ) -> None:
        self.calls: list[tuple[Any, ...]] = []
        self.fail_at = fail_at
        self.inner = getattr(bench_run, name)
        monkeypatch.setattr(bench_run, name, self)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if self.fail_at is not None and len(self.calls) == self.fail_at:
            raise KeyboardInterrupt
        self.calls.append(args)
        return self.inner(*args, **kwargs)


def copy_files(src: Path, out: Path, *names: str) -> None:
    """A run folder ``out`` holding these files of the run folder ``src``."""
    out.mkdir(exist_ok=True)
    for name in names:
        (out / name).write_text((src / name).read_text())


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict[str, Any]]]:
    out = tmp_path_factory.mktemp("bench") / "out"
    rows = run_bench(TINY, out)
    return out, rows


def test_tiny_run_writes_all_outputs_with_every_method(
    tiny_run: tuple[Path, list[dict[str, Any]]],
) -> None:
    out, rows = tiny_run
    stored = json.loads((out / "results.json").read_text())
    assert stored == rows
    assert sorted(r["method"] for r in stored) == sorted(METHODS)
    for r in stored:
        assert set(ROW_KEYS) <= set(r)
        assert r["task"] == "pick-place-v3" and r["seed"] == 0 and r["episodes"] == 3
        assert 0.0 <= r["success_rate"] <= 1.0
        assert r["calls"] >= 1.0
        # Every action takes at least one inner step, at most the cap.
        assert r["steps"] <= r["sim_steps"] <= 15 * r["steps"]
        if r["success_rate"] == 0.0:
            assert r["steps_success"] is None
    md = (out / "results.md").read_text()
    for label in ("SkiP (msk)", "dense BC", "KF-only", "subsample"):
        assert f"| pick-place-v3 | {label} |" in md
    png = (out / "sr_steps.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000


def test_tiny_run_limits_steps_and_shares_horizon(
    tiny_run: tuple[Path, list[dict[str, Any]]],
) -> None:
    out, rows = tiny_run
    meta = json.loads((out / "seeds.json").read_text())["pick-place-v3/0"]
    # The step limit: the factor times the longest demonstration; failures count at it.
    assert meta["step_limit"] == step_limit([meta["demo_steps_max"]], TINY.limit_factor)
    for r in rows:
        assert r["steps"] <= meta["step_limit"]
        if r["success_rate"] == 0.0:
            assert r["steps"] == meta["step_limit"]
    # Evaluation seeds are disjoint from the demonstrations' (which start at 0).
    assert meta["eval_seeds"][0] >= 1_000_000
    from skip_cli.train import load_policy

    horizons = {}
    for method in METHODS:
        policy = load_policy(out / "work" / "pick-place-v3" / "seed0" / "policies" / method)
        horizons[method] = policy.horizon
        assert policy.model.hidden == TINY.hidden and policy.model.layers == TINY.layers
    assert set(horizons.values()) == {meta["horizon"]}
    sub = load_policy(out / "work" / "pick-place-v3" / "seed0" / "policies" / "subsample")
    assert sub.stride == meta["stride"] >= 2
    assert load_policy(out / "work" / "pick-place-v3" / "seed0" / "policies" / "dense").mode == (
        "dense"
    )


def test_resume_computes_only_the_missing_rows(
    tiny_run: tuple[Path, list[dict[str, Any]]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    src, rows = tiny_run
    out = tmp_path / "out"
    copy_files(src, out, "run.json", "seeds.json")
    # Two rows already there, marked so that a recomputed row would show.
    kept = [{**r, "marker": "kept"} for r in rows if r["method"] in ("skip", "keyframes")]
    (out / "results.json").write_text(json.dumps(kept))
    trainings = Counter(monkeypatch, "train_policy")
    rollouts = Counter(monkeypatch, "rollout_row")
    after = run_bench(TINY, out)
    assert sorted(c[1] for c in trainings.calls) == ["dense", "subsample"]
    assert sorted(c[1] for c in rollouts.calls) == ["dense", "subsample"]
    assert [r for r in after if r.get("marker") == "kept"] == kept
    assert sorted(r["method"] for r in read_rows(out / "results.json")) == sorted(METHODS)
    # A complete run computes nothing, and keeps the report.
    trainings.calls.clear()
    rollouts.calls.clear()
    again = run_bench(TINY, out)
    assert trainings.calls == [] and rollouts.calls == []
    assert again == after
    assert (out / "results.md").exists() and (out / "sr_steps.png").exists()


def test_an_interrupted_run_resumes(
    tiny_run: tuple[Path, list[dict[str, Any]]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    src, rows = tiny_run
    out = tmp_path / "out"
    # Reuse the tiny run's demonstrations, labels and policies; only rollouts remain.
    work = out / "work"
    import shutil

    shutil.copytree(src / "work", work)
    copy_files(src, out, "run.json")
    rollouts = Counter(monkeypatch, "rollout_row", fail_at=2)
    with pytest.raises(KeyboardInterrupt):
        run_bench(TINY, out)
    first = read_rows(out / "results.json")
    assert [r["method"] for r in first] == list(METHODS[:2])
    assert not list(out.glob(".results.json*"))  # no temporary left behind
    monkeypatch.setattr(bench_run, "rollout_row", rollouts.inner)
    resumed = Counter(monkeypatch, "rollout_row")
    final = run_bench(TINY, out)
    assert [c[1] for c in resumed.calls] == list(METHODS[2:])
    assert final[:2] == first
    # Rollouts are deterministic: the resumed rows equal the uninterrupted run's.
    strip = [{k: v for k, v in r.items() if k != "seconds"} for r in final]
    assert strip == [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


def test_a_run_with_another_configuration_is_refused(
    tiny_run: tuple[Path, list[dict[str, Any]]], tmp_path: Path
) -> None:
    src, _ = tiny_run
    out = tmp_path / "out"
    copy_files(src, out, "run.json", "results.json")
    before = (out / "results.json").read_text()
    result = CliRunner().invoke(
        main,
        ["run", "--demos", "4", "--seeds", "1", "--episodes", "3", "--out", str(out)],
    )
    assert result.exit_code == 2
    assert "another configuration" in result.output and "demos" in result.output
    assert (out / "results.json").read_text() == before


def test_a_run_begun_under_the_earlier_stride_rule_is_another_configuration(
    tiny_run: tuple[Path, list[dict[str, Any]]], tmp_path: Path
) -> None:
    """K was once the frames per decision of a one-step policy: rows of such a run are not
    resumed into a table of this rule's K."""
    src, _ = tiny_run
    out = tmp_path / "out"
    copy_files(src, out, "run.json", "results.json")
    stored = json.loads((out / "run.json").read_text())
    assert stored["config"]["stride_rule"] == bench_run.STRIDE_RULE
    del stored["config"]["stride_rule"]
    (out / "run.json").write_text(json.dumps(stored))
    with pytest.raises(bench_run.ConfigMismatchError, match="differs in: stride_rule"):
        run_bench(TINY, out)


def test_a_run_that_fails_before_its_first_row_leaves_no_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An input error found once the demonstrations exist (a --stride that leaves no
    samples): the folder it made goes, so that the corrected command is not refused as
    another configuration (it was, and only --overwrite got past it)."""

    def no_samples(*args: object, **kwargs: object) -> None:
        raise ValueError("no training samples: ... with --stride 500")

    monkeypatch.setattr(bench_run, "train_policy", no_samples)
    args = ["run", "--demos", "3", "--seeds", "1", "--episodes", "2", "--steps", "2",
            "--device", "cpu", "--quiet"]  # fmt: skip
    out = tmp_path / "out"
    result = CliRunner().invoke(main, [*args, "--stride", "500", "--out", str(out)])
    assert result.exit_code == 2 and "no training samples" in result.output, result.output
    assert not out.exists()
    # A folder the user made stays, empty.
    out.mkdir()
    result = CliRunner().invoke(main, [*args, "--stride", "500", "--out", str(out)])
    assert result.exit_code == 2 and out.is_dir() and not any(out.iterdir())
    # A folder that held a run is left as it was.
    (out / "run.json").write_text(json.dumps({"format": bench_run.CONFIG_FORMAT, "config": {}}))
    (out / "work").mkdir()
    result = CliRunner().invoke(main, [*args, "--out", str(out)])
    assert result.exit_code == 2 and "another configuration" in result.output
    assert sorted(p.name for p in out.iterdir()) == ["run.json", "work"]


def test_a_folder_another_run_is_writing_is_refused(tmp_path: Path) -> None:
    """Two runs into one folder wrote one results.json, and the second died on the first's
    demonstrations with a FileExistsError traceback."""
    import subprocess
    import sys

    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, os, sys, time; fd = os.open(sys.argv[1], "
         "os.O_RDONLY); fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); "
         "time.sleep(60)", str(out)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        for extra in ([], ["--overwrite"]):
            result = CliRunner().invoke(
                main, ["run", "--demos", "3", "--seeds", "1", "--out", str(out), *extra]
            )
            assert result.exit_code == 2, result.output
            assert result.output.strip() == (
                f"skip-bench run: error: {out}: another skip-bench run is writing it; wait for "
                "it to end"
            )
        assert out.is_dir() and not any(out.iterdir())
    finally:
        holder.kill()
        holder.wait()


def test_a_run_json_of_another_shape_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "run.json").write_text("[]")
    result = CliRunner().invoke(
        main, ["run", "--demos", "3", "--seeds", "1", "--quiet", "--out", str(tmp_path)]
    )
    assert result.exit_code == 2, result.output
    assert "not a skip-bench configuration" in result.output


def test_a_folder_of_something_else_is_refused(tmp_path: Path) -> None:
    (tmp_path / "keep.txt").write_text("not a run")
    for extra in ([], ["--overwrite"]):
        result = CliRunner().invoke(
            main, ["run", "--demos", "3", "--seeds", "1", "--out", str(tmp_path), *extra]
        )
        assert result.exit_code == 2, result.output
        assert "not a skip-bench run folder" in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


def test_overwrite_leaves_a_folder_whose_run_json_is_not_skip_benchs(tmp_path: Path) -> None:
    """Any file named run.json let --overwrite remove the whole folder."""
    (tmp_path / "run.json").write_text(json.dumps({"a": 1}))
    (tmp_path / "notes.txt").write_text("important")
    result = CliRunner().invoke(
        main, ["run", "--demos", "3", "--seeds", "1", "--out", str(tmp_path), "--overwrite"]
    )
    assert result.exit_code == 2, result.output
    assert "not a skip-bench run folder to overwrite" in result.output
    assert (tmp_path / "notes.txt").read_text() == "important"
    assert json.loads((tmp_path / "run.json").read_text()) == {"a": 1}


def test_a_copied_run_folder_reads_its_own_demonstrations(
    tiny_run: tuple[Path, list[dict[str, Any]]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The labels record the demos' path as the run gave it: a run resumed from another
    folder found them gone (relative), and a copy of a run folder trained on the original's
    demos (absolute), without a word."""
    import shutil

    import h5py

    src, _ = tiny_run
    copy = Path(shutil.copytree(src, tmp_path / "copy"))
    (copy / "results.json").unlink()
    for method in METHODS:
        shutil.rmtree(copy / "work" / "pick-place-v3" / "seed0" / "policies" / method)
    demos = copy / "work" / "pick-place-v3" / "seed0" / "demos.hdf5"
    with h5py.File(demos, "r+") as f:
        f["data/demo_0/actions"][3, 0] = np.nan
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match=f"{demos}: episode demo_0: .*non-finite"):
        run_bench(TINY, copy)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--tasks", "nope-v3"], "unknown task"),
        (["--episodes", "0"], "--episodes"),
        (["--expert-speed", "1.5"], "--expert-speed"),
        (["--expert-speed", "0.001"], "--expert-speed must be in [0.01, 1]"),
        # torch made threads until the address space ran out.
        (["--threads", "1000000"], "--threads must be at most the"),
        (["--stride", "1"], "--stride"),
        (["--limit-factor", "1e308"], "--limit-factor must be in (0, 1000]"),
        # Each run seed's episode seeds stay in its own range.
        (["--demos", "496"], "--demos must be at most 495"),
        (["--episodes", "10001"], "--episodes must be at most 10000"),
        (["--seeds", "1001"], "--seeds must be at most 1000"),
        (["--device", "tpu"], "--device must be auto, cpu or cuda"),
    ],
)
def test_bad_options_exit_2(args: list[str], message: str, tmp_path: Path) -> None:
    result = CliRunner().invoke(main, ["run", *args, "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert message in result.output
    assert not (tmp_path / "o").exists()


def test_an_output_under_a_file_is_one_line(tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("keep")
    result = CliRunner().invoke(main, ["run", "--out", str(tmp_path / "afile" / "out")])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "cannot write" in lines[0], lines
    assert (tmp_path / "afile").read_text() == "keep"


def test_the_report_leaves_out_seeds_past_the_configured_count(
    tiny_run: tuple[Path, list[dict[str, Any]]], tmp_path: Path
) -> None:
    """A run resumed with fewer --seeds reports only those, in both tables."""
    src, rows = tiny_run
    out = tmp_path / "out"
    copy_files(src, out, "run.json", "results.json")
    seeds = json.loads((src / "seeds.json").read_text())
    (first,) = seeds.values()
    seeds["pick-place-v3/1"] = {**first, "seed": 1, "step_limit": 987654}
    (out / "seeds.json").write_text(json.dumps(seeds))
    assert run_bench(TINY, out) == rows
    report = (out / "results.md").read_text()
    assert str(first["step_limit"]) in report and "987654" not in report


def test_compression_counts_frames_per_executed_action() -> None:
    # t_star of 10 frames: key frames 0-1 step by one, 2 jumps to 6, 6-9 step by one.
    ts = np.array([1, 2, 6, 6, 6, 6, 7, 8, 9, 10])
    # One action a decision: the path from 0 executes 1, 2, 6, 7, 8, 9: 9 frames in 6.
    assert compression([ts]) == pytest.approx(9 / 6)
    # Chunks of 3 executed whole, as the rollouts do: from 0 the chunk is frames 1-3 (the
    # jump at 2 is never a decision), then 4 jumps to 6 and executes 6-8, then 8 -> 9.
    assert compression([ts], 3) == pytest.approx(9 / 7)
    # Chunks of 2: 1-2, then 2 jumps: 6-7, then 8-9: 9 frames in 6 actions.
    assert compression([ts], 2) == pytest.approx(9 / 6)
    for horizon in (1, 4, 30):  # dense labels advance a frame an action at any H
        assert compression([np.arange(1, 11)], horizon) == 1.0
    with pytest.raises(ValueError, match="horizon"):
        compression([ts], 0)


def test_report_averages_over_seeds() -> None:
    from skip_cli.bench.report import aggregate, markdown

    rows = [
        {"task": "t", "method": "skip", "seed": s, "success_rate": sr, "steps": st,
         "steps_success": ss, "calls": 2.0, "sim_steps": 100.0}
        for s, sr, st, ss in ((0, 1.0, 40.0, 40.0), (1, 0.5, 60.0, 20.0), (2, 0.0, 80.0, None))
    ]  # fmt: skip
    cell = aggregate(rows)[("t", "skip")]
    assert cell["success_rate"][0] == pytest.approx(0.5)
    assert cell["steps"][:2] == pytest.approx((60.0, np.std([40.0, 60.0, 80.0])))
    assert cell["steps_success"] == pytest.approx((30.0, 10.0, 2))
    assert "| t | SkiP (msk) | 0.500 ± 0.408 | 60.0 ± 16.3 | 30.0 ± 10.0 |" in markdown(rows)


def test_cuda_without_cuda_is_refused_before_anything_is_made(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)  # as on a machine without
    args = ["run", "--demos", "3", "--seeds", "1", "--episodes", "2", "--steps", "2"]
    result = CliRunner().invoke(main, [*args, "--device", "cuda", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2, result.output
    assert "CUDA is not available" in result.output
    assert not (tmp_path / "o").exists()
