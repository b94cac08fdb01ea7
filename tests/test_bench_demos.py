"""Scripted demonstrations (skip_cli.bench.demos) and the ``skip-bench demos`` command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from skip_cli.bench.demos import DEFAULT_EXPERT_SPEED, stretch
from skip_cli.bench.env import TASKS, AbsoluteTargetEnv
from skip_cli.commands.bench import main
from tests.conftest import REPO

ENV = {**os.environ, "PYTHONPATH": str(REPO / "python")}

# -- the time stretch (no simulator) -------------------------------------------------------


def test_stretch_at_speed_one_is_the_path() -> None:
    path = np.array([[0.0, 0.0, 0.1, -1.0], [0.0, 0.0, 0.2, 1.0]])
    np.testing.assert_array_equal(stretch([0.0, 0.0, 0.0], path, 1.0), path)


def test_stretch_interpolates_positions_and_holds_the_gripper() -> None:
    start = [0.0, 0.0, 0.0]
    path = np.array([[0.0, 0.0, 0.1, -1.0], [0.0, 0.2, 0.1, 1.0], [0.0, 0.2, 0.1, 1.0]])
    slow = stretch(start, path, 0.5)
    assert slow.shape == (6, 4)
    np.testing.assert_allclose(slow[:, 2], [0.05, 0.1, 0.1, 0.1, 0.1, 0.1])
    np.testing.assert_allclose(slow[:, 1], [0.0, 0.0, 0.1, 0.2, 0.2, 0.2])
    # Each gripper command holds over its stretched span: target k covers (k-1, k].
    np.testing.assert_array_equal(slow[:, 3], [-1, -1, 1, 1, 1, 1])
    # The original targets are still visited, and the path ends where it ended.
    np.testing.assert_array_equal(slow[1::2], path)


def test_stretch_rounds_the_length_up() -> None:
    path = np.zeros((10, 4))
    assert stretch([0.0, 0.0, 0.0], path, 0.3).shape == (34, 4)


@pytest.mark.parametrize("speed", [0.0, -0.5, 1.5])
def test_stretch_rejects_speeds_outside_zero_one(speed: float) -> None:
    with pytest.raises(ValueError, match="expert speed"):
        stretch([0.0, 0.0, 0.0], np.zeros((3, 4)), speed)


# -- the command's input errors (checked before Meta-World is imported) ---------------------


def _run_cli(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--task", "pick-place-v2"], "unknown task 'pick-place-v2'; supported:"),
        (["--demos", "0"], "--demos must be positive"),
        (["--demos", "-3"], "--demos must be positive"),
        (["--expert-speed", "0"], "--expert-speed must be in [0.01, 1]"),
        # 1e-9 asked for 425 GiB; a seed of 2**64 failed at the write, after the demos.
        (["--expert-speed", "1e-9"], "--expert-speed must be in [0.01, 1]"),
        (["--seed", "-1"], "--seed must be in [0, "),
        (["--seed", str(2**64), "--demos", "2"], f"--seed must be in [0, {2**63 - 3}]"),
        (["--tolerance", "inf"], "positive and finite"),
        (["--max-travel", "inf"], "positive and finite"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, args: list[str], message: str) -> None:
    code, output = _run_cli("demos", *args, "--out", str(tmp_path / "d.hdf5"))
    assert code == 2
    lines = output.strip().splitlines()
    assert len(lines) == 1, output
    assert lines[0].startswith("skip-bench demos: error: ")
    assert message in lines[0]
    assert not (tmp_path / "d.hdf5").exists()


def test_existing_output_needs_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "d.hdf5"
    out.write_bytes(b"keep me")
    code, output = _run_cli("demos", "--out", str(out))
    assert code == 2
    want = f"skip-bench demos: error: {out} exists; pass --overwrite to replace it"
    assert output.strip() == want
    assert out.read_bytes() == b"keep me"


def test_overwrite_replaces_only_a_demonstrations_file(tmp_path: Path, demo_file: Path) -> None:
    """Any file was replaced, a dataset included; a robomimic file that skip-bench did not
    write is left too."""
    import h5py

    robomimic = tmp_path / "robomimic.hdf5"
    with h5py.File(robomimic, "w") as f:
        f.create_group("data").attrs["env_args"] = json.dumps({"env_name": "Lift", "type": 1})
    notes = tmp_path / "notes.txt"
    notes.write_bytes(b"keep me")
    for out in (notes, robomimic):
        before = out.read_bytes()
        code, output = _run_cli("demos", "--out", str(out), "--overwrite")
        assert code == 2, output
        assert "is not a skip-bench demonstrations file" in output
        assert out.read_bytes() == before
    from skip_cli.commands.bench import is_demo_file

    assert is_demo_file(demo_file)


def test_an_output_nothing_can_be_written_to_is_refused_first(tmp_path: Path) -> None:
    """Checked before the demonstrations are generated, so no work is lost."""
    (tmp_path / "afile").write_text("keep")
    code, output = _run_cli("demos", "--out", str(tmp_path / "afile" / "d.hdf5"))
    assert code == 2
    assert output.strip() == (
        f"skip-bench demos: error: cannot write {tmp_path / 'afile' / 'd.hdf5'}: "
        f"{tmp_path / 'afile'} is not a folder"
    )
    assert (tmp_path / "afile").read_text() == "keep"


def test_a_folder_or_a_dangling_link_as_the_output_is_said_so(tmp_path: Path) -> None:
    """A folder was told "pass --overwrite", then refused with it; a link to nothing gave
    "File exists" after the demonstrations were generated."""
    folder = tmp_path / "folder"
    folder.mkdir()
    for extra in ([], ["--overwrite"]):
        code, output = _run_cli("demos", "--out", str(folder), *extra)
        assert code == 2
        assert output.strip() == (
            f"skip-bench demos: error: {folder} is a directory, not a demonstrations file"
        )
    link = tmp_path / "d.hdf5"
    link.symlink_to(tmp_path / "gone" / "d.hdf5")
    code, output = _run_cli("demos", "--out", str(link))
    assert code == 2
    assert output.strip() == (
        f"skip-bench demos: error: {link} is a link to nothing ({tmp_path / 'gone' / 'd.hdf5'}):"
        " remove it or choose another"
    )


def test_an_interrupted_run_leaves_no_folder_it_made(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """It said "nothing written" and left the folders made for the output."""
    import skip_cli.commands.bench as bench

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(bench, "_generate", interrupted)
    out = tmp_path / "new" / "sub" / "d.hdf5"
    code, output = _run_cli("demos", "--out", str(out))
    assert code == 130 and "nothing written" in output, output
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_ctrl_c_while_the_simulator_imports_is_said(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Exit 130 and no word before; the folders made for the output go too."""
    import builtins

    real = builtins.__import__

    def interrupted(name: str, *args: object, **kwargs: object) -> object:
        if name == "metaworld":
            raise KeyboardInterrupt
        return real(name, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", interrupted)
    code, output = _run_cli("demos", "--out", str(tmp_path / "new" / "d.hdf5"))
    monkeypatch.setattr(builtins, "__import__", real)
    assert code == 130
    assert output.strip() == "skip-bench demos: interrupted; nothing written"
    assert not (tmp_path / "new").exists()


def test_help_shows_the_default_expert_speed() -> None:
    code, output = _run_cli("demos", "--help")
    assert code == 0
    assert "--expert-speed" in output
    assert f"[default: {DEFAULT_EXPERT_SPEED}]" in output


def test_bench_without_a_subcommand_lists_demos() -> None:
    code, output = _run_cli()
    assert code == 2, output  # no_args_is_help: the help, as a usage error
    assert "Usage: " in output and " demos " in output and " run " in output


# -- demonstrations on the simulator ---------------------------------------------------------


@pytest.mark.parametrize("task", sorted(TASKS))
def test_replaying_a_demo_open_loop_reproduces_its_success(task: str) -> None:
    pytest.importorskip("metaworld")
    from skip_cli.bench.demos import make_expert, record_demo, replay

    with AbsoluteTargetEnv(task) as env:
        demo = record_demo(env, make_expert(task), 21, speed=DEFAULT_EXPERT_SPEED)
        assert demo is not None, f"{task}: the scripted expert failed seed 21"
        assert demo.success
        # Slowed by 1/speed: about twice the expert's steps at the default 0.5.
        assert demo.steps >= 1.5 * demo.expert_steps
        first = replay(env, demo, stop_on_success=False)
    assert first.success
    # The demo ends at its first success, so the replay succeeds at its last action only.
    assert first.actions.shape == demo.actions.shape
    np.testing.assert_array_equal(first.actions, demo.actions)
    np.testing.assert_array_equal(first.obs["robot0_eef_pos"], demo.obs["robot0_eef_pos"])
    np.testing.assert_array_equal(first.inner_steps, demo.inner_steps)


def test_a_demo_is_absolute_targets_along_the_hand_path() -> None:
    pytest.importorskip("metaworld")
    from skip_cli.bench.demos import make_expert, record_demo

    with AbsoluteTargetEnv("pick-place-v3") as env:
        demo = record_demo(env, make_expert("pick-place-v3"), 2)
    assert demo is not None
    eef = demo.obs["robot0_eef_pos"]
    targets = demo.actions[:, :3]
    # Absolute: each target lies near the hand it was issued from, not near the origin.
    assert np.linalg.norm(targets - eef, axis=1).max() < 0.05
    assert np.abs(targets).max() > 0.1
    # The expert moves at most 1 cm per axis per step at speed 1; slowed, by speed times that.
    step = np.abs(np.diff(targets, axis=0))
    assert step.max() <= 0.01 * DEFAULT_EXPERT_SPEED + 1e-9
    assert step.max() > 0.5 * 0.01 * DEFAULT_EXPERT_SPEED
    # Pick-place closes the gripper: the last action column is binary.
    assert set(np.unique(demo.actions[:, 3])) == {0.0, 1.0}


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three pick-place demonstrations written by the real command (``python -m``)."""
    pytest.importorskip("metaworld")
    pytest.importorskip("h5py")
    out = tmp_path_factory.mktemp("bench") / "demos.hdf5"
    done = subprocess.run(
        [sys.executable, "-m", "skip_cli.commands.bench", "demos", "--task", "pick-place-v3",
         "--demos", "3", "--seed", "40", "--out", str(out), "--json"],
        capture_output=True, text=True, env=ENV, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["demos"] == 3
    assert summary["seeds"][0] == 40
    # Counts are integers in the JSON (they printed as 3.0).
    for count in ("demos", "failed", "steps_min", "steps_max"):
        assert type(summary[count]) is int, (count, summary[count])
    return out


def test_demo_file_has_the_robomimic_layout(demo_file: Path) -> None:
    import h5py

    assert [p.name for p in demo_file.parent.iterdir()] == ["demos.hdf5"]
    with h5py.File(demo_file, "r") as f:
        data = f["data"]
        assert sorted(data) == ["demo_0", "demo_1", "demo_2"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["task"] == env_args["env_name"] == "pick-place-v3"
        assert env_args["expert_speed"] == DEFAULT_EXPERT_SPEED
        assert env_args["seed"] == 40
        assert env_args["wrapper"]["max_inner_steps"] == 100
        total = 0
        for i, name in enumerate(["demo_0", "demo_1", "demo_2"]):
            g = data[name]
            actions = g["actions"][...]
            t = actions.shape[0]
            assert actions.shape == (t, 4) and actions.dtype == np.float64
            assert g["obs/robot0_eef_pos"].shape == (t, 3)
            for key in ("robot0_gripper_opening", "puck_pos", "puck_quat", "goal_pos"):
                assert g["obs"][key].shape[0] == t
                assert g["obs"][key].ndim == 2
            assert g.attrs["num_samples"] == t
            assert g.attrs["seed"] == env_args["seeds"][i]
            assert bool(g.attrs["success"])
            assert g.attrs["rand_vec"].shape == (6,)
            assert g["dones"][-1] == 1 and g["dones"][:-1].sum() == 0
            assert g.attrs["sim_steps"] == g["inner_steps"][...].sum() >= t
            total += t
        assert data.attrs["total"] == total


def test_write_refuses_an_existing_file_and_leaves_no_temporaries(tmp_path: Path) -> None:
    pytest.importorskip("metaworld")
    h5py = pytest.importorskip("h5py")
    from skip_cli.bench.demos import Demo, DemoSet, write_hdf5
    from skip_cli.bench.env import WrapperSettings

    demo = Demo(
        seed=9,
        rand_vec=np.zeros(6),
        actions=np.ones((2, 4)),
        obs={"robot0_eef_pos": np.zeros((2, 3))},
        rewards=np.zeros(2),
        inner_steps=np.array([3, 4]),
        success=True,
        expert_steps=1,
    )
    demo_set = DemoSet(
        task="pick-place-v3",
        expert_speed=0.5,
        base_seed=9,
        settings=WrapperSettings(),
        demos=[demo],
        failed_seeds=[7, 8],
        obs_keys=("robot0_eef_pos",),
    )
    out = tmp_path / "d.hdf5"
    out.write_bytes(b"keep me")
    with pytest.raises(FileExistsError):
        write_hdf5(demo_set, out)
    assert out.read_bytes() == b"keep me"
    write_hdf5(demo_set, out, overwrite=True)
    assert [p.name for p in tmp_path.iterdir()] == ["d.hdf5"]
    with h5py.File(out, "r") as f:
        assert f["data/demo_0"].attrs["sim_steps"] == 7
        assert json.loads(f["data"].attrs["env_args"])["failed_seeds"] == [7, 8]
    # Checked again at the rename: a user's file that appeared at the output meanwhile is
    # not replaced by --overwrite (it was, silently), nor another run's without it.
    from skip_cli.commands.bench import is_demo_file

    notes = tmp_path / "notes.hdf5"
    notes.write_bytes(b"mine")
    with pytest.raises(FileExistsError, match="is not a file --overwrite replaces"):
        write_hdf5(demo_set, notes, overwrite=True, replaces=is_demo_file)
    assert notes.read_bytes() == b"mine"
    write_hdf5(demo_set, out, overwrite=True, replaces=is_demo_file)  # its own kind: replaced
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.hdf5", "notes.hdf5"]


def test_demo_file_replays_from_its_recorded_initial_states(demo_file: Path) -> None:
    from skip_cli.bench.demos import read_demos, replay

    env_args, demos = read_demos(demo_file)
    assert [d.name for d in demos] == ["demo_0", "demo_1", "demo_2"]
    with AbsoluteTargetEnv(env_args["task"], **env_args["env_kwargs"]) as env:
        for demo in demos:
            assert replay(env, demo).success, demo.name


def test_demo_file_is_annotated_by_skip_annotate(demo_file: Path, tmp_path: Path) -> None:
    if not (REPO / "python" / "skip_cli" / "commands" / "annotate.py").exists():
        pytest.fail("skip-annotate (python/skip_cli/commands/annotate.py) does not exist yet")
    labels_out = tmp_path / "labels.zarr"
    done = subprocess.run(
        [sys.executable, "-m", "skip_cli.commands.annotate", str(demo_file), "--out",
         str(labels_out)],
        capture_output=True, text=True, env=ENV, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert labels_out.is_dir()

    from skip_cli import labels

    with labels.open(labels_out) as store:
        assert store.names == ["demo_0", "demo_1", "demo_2"]
        import h5py

        with h5py.File(demo_file, "r") as f:
            lengths = [f[f"data/{n}/actions"].shape[0] for n in store.names]
        np.testing.assert_array_equal(store.ends, np.cumsum(lengths))
