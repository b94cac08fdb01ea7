"""skip-annotate on generated fixtures: the stored labels equal ``skip_cli.annotate`` on the
same arrays (read here independently with h5py / zarr), and every option does what it says."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
import zarr
from typer.testing import CliRunner, Result

import skip_cli
from fixtures.make_fixtures import make_fixtures
from skip_cli import labels
from skip_cli._core import KEYWORDS
from skip_cli.commands.annotate import app
from tests.conftest import REPO, assert_exact

Arrays = dict[str, Any]


def cli(*args: object) -> Result:
    return CliRunner().invoke(app, [str(a) for a in args])


def ok(*args: object) -> Result:
    result = cli(*args)
    assert result.exit_code == 0, result.output + result.stderr
    return result


def label(source: object, out: object, *args: object) -> Result:
    """:func:`ok` of ``skip-annotate SOURCE --out OUT --workers 1 --quiet ARGS...``."""
    return ok(source, "--out", out, "--workers", 1, "--quiet", *args)


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return make_fixtures(tmp_path_factory.mktemp("fixtures"))


def binary_last(a: np.ndarray[Any, Any]) -> np.ndarray[Any, Any] | None:
    """The binary-like rule of SPEC section 1, written out again for the test."""
    col = a[:, -1].astype(np.float64)
    span = col.max() - col.min()
    if span <= 1e-6:
        return None
    near = (col - col.min() <= 0.05 * span) | (col.max() - col <= 0.05 * span)
    return a[:, -1:] if near.mean() >= 0.95 else None


def hdf5_episodes(path: Path, actions: str, eef: str | None) -> list[tuple[str, Arrays]]:
    def natural(name: str) -> int:
        return int(name.rsplit("_", 1)[1])

    with h5py.File(path, "r") as f:
        out = []
        for name in sorted(f["data"], key=natural):
            g = f["data"][name]
            a = g[actions][()]
            a = a.reshape(-1, 1) if a.ndim == 1 else a
            out.append(
                (name, {"a": a, "p": None if eef is None else g[eef][()], "g": binary_last(a)})
            )
        return out


def act_episodes(folder: Path) -> list[tuple[str, Arrays]]:
    out = []
    for path in sorted(folder.glob("episode_*.hdf5"), key=lambda p: int(p.stem.split("_")[1])):
        with h5py.File(path, "r") as f:
            a = f["action"][()]
        out.append((path.stem, {"a": a, "p": None, "g": binary_last(a)}))
    return out


def zarr_episodes(store: Any, eef: bool) -> list[tuple[str, Arrays]]:
    root = zarr.open_group(store, mode="r")
    ends = root["meta/episode_ends"][:]
    starts = np.concatenate([[0], ends[:-1]])
    out = []
    for i, (s, e) in enumerate(zip(starts, ends, strict=True)):
        a = root["data/action"][s:e]
        p = root["data/robot0_eef_pos"][s:e] if eef else None
        g = root["data/robot0_gripper_width"][s:e] if eef else binary_last(a)
        out.append((f"episode_{i}", {"a": a, "p": p, "g": g}))
    return out


def assert_store_equals(store: Path, episodes: list[tuple[str, Arrays]], **params: Any) -> None:
    """Every stored array equals ``skip_cli.annotate`` on the same arrays."""
    lab = labels.open(store)
    assert lab.names == [name for name, _ in episodes]
    ends = np.cumsum([len(arrays["a"]) for _, arrays in episodes])
    assert_exact(lab.ends, ends, "episodes/ends")
    seg_counts = []
    for (name, arrays), ep in zip(episodes, lab, strict=True):
        want = skip_cli.annotate(arrays["a"], arrays["p"], arrays["g"], **params)
        assert ep.frames == len(want)
        assert_exact(ep.ratio, want.ratio.astype(np.float32), f"{name} ratio")
        assert_exact(ep.bend, want.bend.astype(np.float32), f"{name} bend")
        for field in ("key", "keyframe", "next_key_start", "t_star", "segments"):
            assert_exact(getattr(ep, field), getattr(want, field), f"{name} {field}")
        assert np.array_equal(np.float64(ep.threshold), want.threshold, equal_nan=True)
        seg_counts.append(len(want.segments))
    assert_exact(lab.array("segments/ends"), np.cumsum(seg_counts), "segments/ends")
    assert lab.array("key").dtype == np.bool_
    assert lab.array("ratio").dtype == np.float32
    assert lab.array("t_star").dtype == np.int64


def test_robomimic(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    label(fx["robomimic"], out)
    episodes = hdf5_episodes(fx["robomimic"], "actions", "obs/robot0_eef_pos")
    assert [n for n, _ in episodes] == ["demo_0", "demo_1", "demo_2", "demo_10"]
    assert all(arrays["g"] is not None for _, arrays in episodes)
    assert_store_equals(out, episodes)
    assert labels.open(out).keys == {
        "actions": "actions",
        "eef": "obs/robot0_eef_pos",
        "gripper": "actions[-1]",
        "dims": None,
    }


def test_robosuite_v0_through_selectors(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    label(
        fx["robosuite_v0"],
        out,
        "--actions",
        "joint_velocities",
        "--gripper",
        "gripper_actuations",
    )
    with h5py.File(fx["robosuite_v0"], "r") as f:
        episodes = [
            (
                n,
                {
                    "a": f["data"][n]["joint_velocities"][()],
                    "p": None,
                    "g": f["data"][n]["gripper_actuations"][()],
                },
            )
            for n in ("demo_1", "demo_2")
        ]
    assert_store_equals(out, episodes)
    assert labels.open(out).keys["gripper"] == "gripper_actuations"


def test_act_folder(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    label(fx["act"], out)
    episodes = act_episodes(fx["act"])
    assert [n for n, _ in episodes] == ["episode_0", "episode_1", "episode_2", "episode_10"]
    assert_store_equals(out, episodes)
    lab = labels.open(out)
    assert lab.source["format"] == "act"
    assert lab.keys["gripper"] == "action[-1]"


def test_act_bimanual_grippers_stay_separate(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    label(fx["act"], out, "--gripper", "action[6,13]")
    episodes = [(n, {**arr, "g": arr["a"][:, [6, 13]]}) for n, arr in act_episodes(fx["act"])]
    assert_store_equals(out, episodes)
    # The two grippers change at different frames: one column would miss keyframes.
    single = [(n, {**arr, "g": arr["a"][:, [13]]}) for n, arr in episodes]
    with pytest.raises(AssertionError):
        assert_store_equals(out, single)


@pytest.mark.parametrize("name", ["pusht_v2", "umi_v3", "umi_zip"])
def test_zarr_stores(name: str, fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    label(fx[name], out)
    path = fx[name]
    store: Any = zarr.storage.ZipStore(str(path), mode="r") if path.is_file() else str(path)
    episodes = zarr_episodes(store, eef=name != "pusht_v2")
    assert_store_equals(out, episodes)
    keys = labels.open(out).keys
    if name == "pusht_v2":
        assert keys == {"actions": "data/action", "eef": None, "gripper": None, "dims": None}
    else:
        assert keys["eef"] == "data/robot0_eef_pos"
        assert keys["gripper"] == "data/robot0_gripper_width"


def test_finger_joint_gripper_is_reduced(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    label(
        fx["robomimic"],
        out,
        "--gripper",
        "obs/robot0_gripper_qpos",
    )
    with h5py.File(fx["robomimic"], "r") as f:
        episodes = []
        for n in ("demo_0", "demo_1", "demo_2", "demo_10"):
            g = f["data"][n]
            qpos = g["obs/robot0_gripper_qpos"][()]
            reduced = np.abs(qpos).mean(axis=1)
            episodes.append(
                (n, {"a": g["actions"][()], "p": g["obs/robot0_eef_pos"][()], "g": reduced})
            )
    assert_store_equals(out, episodes)


def test_dims_select_spectrum_columns_only(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    label(fx["robomimic"], out, "--dims", "0:3")
    episodes = hdf5_episodes(fx["robomimic"], "actions", "obs/robot0_eef_pos")
    # The gripper fallback still reads the last column of the full actions.
    assert_store_equals(out, [(n, {**arr, "a": arr["a"][:, :3]}) for n, arr in episodes])
    assert labels.open(out).keys["dims"] == "0:3"


def test_parameters_reach_the_core(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    label(
        fx["robomimic"],
        out,
        "--window",
        8,
        "--q",
        0.6,
        "--min-len",
        2,
        "--bend-cutoff",
        0.5,
        "--bend-q",
        0.8,
        "--bend-expand",
        1,
        "--keyframe-radius",
        3,
        "--exclude-head",
        0.1,
        "--stop-frac",
        0.2,
        "--no-bend",
    )
    params = {
        "window": 8,
        "q": 0.6,
        "min_len": 2,
        "bend_cutoff": 0.5,
        "bend_q": 0.8,
        "bend_expand": 1,
        "keyframe_radius": 3,
        "exclude_head": 0.1,
        "stop_frac": 0.2,
        "use_bend": False,
    }
    assert_store_equals(
        out, hdf5_episodes(fx["robomimic"], "actions", "obs/robot0_eef_pos"), **params
    )
    lab = labels.open(out)
    assert {k: lab.params[k] for k in params} == params
    assert not lab.array("bend").any()


@pytest.mark.parametrize("labeler", ["keyframes", "velocity", "low-velocity", "random-stride"])
def test_other_labelers(labeler: str, fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    label(fx["robomimic"], out, "--labeler", labeler)
    assert_store_equals(
        out, hdf5_episodes(fx["robomimic"], "actions", "obs/robot0_eef_pos"), labeler=labeler
    )
    lab = labels.open(out)
    assert lab.labeler == labeler
    assert np.isnan(lab.array("episodes/threshold")).all()
    assert not lab.array("ratio").any()


def test_external_masks_npz_and_npy(fx: dict[str, Path], tmp_path: Path) -> None:
    episodes = hdf5_episodes(fx["robomimic"], "actions", "obs/robot0_eef_pos")
    rng = np.random.default_rng(0)
    masks = {n: (rng.random(len(arr["a"])) < 0.3).astype(np.uint8) for n, arr in episodes}
    np.savez(tmp_path / "masks.npz", **masks)
    np.save(tmp_path / "masks.npy", np.concatenate(list(masks.values())))
    zarr.create_array(str(tmp_path / "masks.zarr"), data=np.concatenate(list(masks.values())))
    for kind in ("npz", "npy", "zarr"):
        out = tmp_path / f"{kind}.zarr"
        label(
            fx["robomimic"],
            out,
            "--labeler",
            "external",
            "--external",
            tmp_path / f"masks.{kind}",
        )
        lab = labels.open(out)
        assert lab.params["external"] == str(tmp_path / f"masks.{kind}")
        for (name, arrays), ep in zip(episodes, lab, strict=True):
            want = skip_cli.annotate(
                arrays["a"], arrays["p"], arrays["g"], labeler="external", external=masks[name]
            )
            assert_exact(ep.key, want.key, f"{kind} {name} key")
            head = int(0.2 * ep.frames)
            assert_exact(ep.key[head:], masks[name][head:].astype(bool), f"{kind} {name} mask")


def test_episodes_and_filter_key(fx: dict[str, Path], tmp_path: Path) -> None:
    cases = {
        ("--episodes", "demo_10,0"): ["demo_0", "demo_10"],
        ("--episodes", "1:3"): ["demo_1", "demo_2"],
        ("--episodes", "episode_3"): ["demo_10"],
        ("--filter-key", "train"): ["demo_0", "demo_2", "demo_10"],
        ("--filter-key", "valid"): ["demo_1"],
    }
    for i, (option, want) in enumerate(cases.items()):
        out = tmp_path / f"{i}.zarr"
        label(fx["robomimic"], out, *option)
        lab = labels.open(out)
        assert lab.names == want, option
        key = "episodes" if option[0] == "--episodes" else "filter_key"
        assert lab.params[key] == option[1]
    out = tmp_path / "both.zarr"
    label(
        fx["robomimic"],
        out,
        "--filter-key",
        "train",
        "--episodes",
        "0:2",
    )
    assert labels.open(out).names == ["demo_0"]
    episodes = dict(hdf5_episodes(fx["robomimic"], "actions", "obs/robot0_eef_pos"))
    out = tmp_path / "sub.zarr"
    label(fx["robomimic"], out, "--episodes", "demo_2,demo_10")
    assert_store_equals(out, [(n, episodes[n]) for n in ("demo_2", "demo_10")])


def test_json_summary(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    result = ok(fx["umi_v3"], "--out", out, "--workers", 1, "--json")
    summary = json.loads(result.stdout)
    lab = labels.open(out)
    for key, value in lab.stats.items():
        assert summary[key] == pytest.approx(value), key
    assert summary["horizon"] == lab.horizon > 0
    assert summary["keys"] == lab.keys
    assert summary["seconds"] > 0 and summary["frames_per_second"] > 0
    assert summary["source"] == lab.source


def test_summary_table_and_quiet(fx: dict[str, Path], tmp_path: Path) -> None:
    result = ok(fx["robomimic"], "--out", tmp_path / "a.zarr", "--workers", 1)
    for row in (
        "episodes",
        "frames",
        "key ratio",
        "segments / episode",
        "mean segment length",
        "horizon",
        "mean skip distance",
        "seconds",
        "frames / second",
        "actions selector",
        "obs/robot0_eef_pos",
        "actions[-1]",
    ):
        assert row in result.stdout, row
    assert result.stderr == ""  # not a terminal: no progress bar
    quiet = ok(fx["robomimic"], "--out", tmp_path / "b.zarr", "--workers", 1, "--quiet")
    assert quiet.stdout == "" and quiet.stderr == ""


def test_overwrite_replaces_and_leaves_nothing_aside(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    label(fx["robomimic"], out)
    label(fx["act"], out, "--overwrite")
    assert labels.open(out).source["format"] == "act"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labels.zarr"]


def test_stale_partial_is_replaced(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "labels.zarr"
    stale = tmp_path / "labels.zarr.partial"
    stale.mkdir()
    # What a run killed before its first manifest leaves: the store's own group and arrays
    # (a file of anything else there is refused: test_bad_input).
    (stale / "zarr.json").write_text("{}")
    (stale / "t_star" / "c").mkdir(parents=True)
    (stale / "t_star" / "c" / "0").write_bytes(b"left by a killed run")
    label(fx["robomimic"], out)
    assert not stale.exists()
    assert len(labels.open(out)) == 4


def _store_contents(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    lab = labels.open(path)
    attrs = {k: v for k, v in lab.attrs.items() if k != "created"}
    group = zarr.open_group(str(path), mode="r")
    arrays = {
        name: np.asarray(node[...])
        for name, node in group.members(max_depth=None)
        if isinstance(node, zarr.Array)
    }
    return attrs, arrays


def test_two_worker_processes_give_identical_labels(fx: dict[str, Path], tmp_path: Path) -> None:
    """The spawned process pool (a subprocess, as users run it) equals one in-process worker."""
    one = tmp_path / "one.zarr"
    two = tmp_path / "two.zarr"
    label(fx["umi_v3"], one)
    env = {**os.environ, "PYTHONPATH": str(REPO / "python")}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "skip_cli.commands.annotate",
            str(fx["umi_v3"]),
            "--out",
            str(two),
            "--workers",
            "2",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    attrs1, arrays1 = _store_contents(one)
    attrs2, arrays2 = _store_contents(two)
    assert attrs1 == attrs2
    assert arrays1.keys() == arrays2.keys()
    for name in arrays1:
        assert_exact(arrays2[name], arrays1[name], name)


def test_help_lists_every_option_and_imports_no_reader() -> None:
    result = ok("--help")
    for option in (
        "--out",
        "--window",
        "--q",
        "--min-len",
        "--bend-cutoff",
        "--bend-q",
        "--bend-expand",
        "--keyframe-radius",
        "--exclude-head",
        "--stop-frac",
        "--no-bend",
        "--no-keyframes",
        "--labeler",
        "--external",
        "--actions",
        "--eef",
        "--gripper",
        "--dims",
        "--filter-key",
        "--episodes",
        "--workers",
        "--overwrite",
        "--json",
        "--quiet",
    ):
        assert option in result.stdout, option
    code = (
        "import sys, skip_cli.commands.annotate; print(sorted({'h5py', 'zarr'} & set(sys.modules)))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"


def test_the_per_episode_function_is_what_the_store_holds(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """annotate_episode (what the pool and a cluster run) gives exactly the stored arrays."""
    from skip_cli.annotate_job import Job, annotate_episode
    from skip_cli.sources import KeySelection, open_source

    out = tmp_path / "labels.zarr"
    label(fx["act"], out, "--gripper", "action[6,13]", "--q", 0.6)
    lab = labels.open(out)
    job = Job(
        source=str(fx["act"]),
        format="act",
        selection=KeySelection.parse(gripper="action[6,13]"),
        params={k: lab.params[k] for k in KEYWORDS},
    )
    assert job.params["q"] == 0.6
    with open_source(fx["act"]) as src:
        for i, ep in enumerate(lab):
            r = annotate_episode(src, i, job)
            assert r.name == ep.name
            for field in (
                "ratio",
                "bend",
                "key",
                "keyframe",
                "next_key_start",
                "t_star",
                "segments",
            ):
                assert_exact(getattr(r, field), getattr(ep, field), f"{ep.name} {field}")
            assert r.keys == {"actions": "action", "eef": None, "gripper": "action[6,13]"}


def test_default_workers_choose_processes_only_for_large_datasets() -> None:
    from skip_cli.annotate_job import FRAMES_PER_PROCESS, auto_workers

    assert auto_workers(350, 4, cores=16) == 1
    assert auto_workers(FRAMES_PER_PROCESS - 1, 4000, cores=16) == 1
    assert auto_workers(4 * FRAMES_PER_PROCESS, 8000, cores=16) == 4
    assert auto_workers(100 * FRAMES_PER_PROCESS, 8000, cores=16) == 16
    assert auto_workers(100 * FRAMES_PER_PROCESS, 3, cores=16) == 3
    assert auto_workers(100 * FRAMES_PER_PROCESS, 8000, cores=2) == 1


@pytest.mark.parametrize("ci", [None, "false", "true", "1"])
def test_progress_bar_on_a_terminal_only(
    fx: dict[str, Path], tmp_path: Path, ci: str | None
) -> None:
    """With stderr on a pseudo-terminal the bar is drawn there; stdout keeps the table. A CI
    job's terminal (``CI`` set) gets no bar: each redraw would be a line of its log."""
    import pty

    master, slave = pty.openpty()
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env.update({"PYTHONPATH": str(REPO / "python"), "COLUMNS": "100"})
    if ci is not None:
        env["CI"] = ci
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "skip_cli.commands.annotate",
            str(fx["robomimic"]),
            "--out",
            str(tmp_path / "l.zarr"),
            "--workers",
            "1",
        ],
        stdout=subprocess.PIPE,
        stderr=slave,
        env=env,
        text=True,
        check=False,
    )
    os.close(slave)
    drawn = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:
            break
        if not chunk:
            break
        drawn += chunk
    os.close(master)
    assert proc.returncode == 0
    drawn_bar = b"labeling" in drawn and b"episodes" in drawn
    assert drawn_bar == (ci in (None, "false")), drawn
    assert "key ratio" in proc.stdout and "labeling" not in proc.stdout


def test_worker_processes_slice_concatenated_external_masks(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """Each worker opens the .npy itself and slices it at the episode's frame offset."""
    episodes = hdf5_episodes(fx["robomimic"], "actions", "obs/robot0_eef_pos")
    rng = np.random.default_rng(5)
    masks = np.concatenate([(rng.random(len(arr["a"])) < 0.4) for _, arr in episodes])
    np.save(tmp_path / "m.npy", masks.astype(np.uint8))
    one, two = tmp_path / "one.zarr", tmp_path / "two.zarr"
    common = ["--labeler", "external", "--external", str(tmp_path / "m.npy"), "--quiet"]
    ok(fx["robomimic"], "--out", one, "--workers", 1, *common)
    env = {**os.environ, "PYTHONPATH": str(REPO / "python")}
    proc = subprocess.run(
        [sys.executable, "-m", "skip_cli.commands.annotate", str(fx["robomimic"]),
         "--out", str(two), "--workers", "2", *common],
        capture_output=True, text=True, env=env, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert_exact(labels.open(two).array("key"), labels.open(one).array("key"), "key")
    start = 0
    for ep in labels.open(two):
        head = int(0.2 * ep.frames)
        assert_exact(ep.key[head:], masks[start + head : start + ep.frames], ep.name)
        start += ep.frames


@pytest.mark.parametrize(
    ("command", "args"),
    [("annotate", []), ("view", []), ("train", []), ("bench", ["demos"]), ("bench", ["run"])],
)
def test_help_shows_flags_without_a_value(command: str, args: list[str]) -> None:
    """A flag takes no value, and --help must not suggest one (typer 0.29 printed "<bool>"
    after each: `--no-bend true` is then a usage error)."""
    import importlib

    module = importlib.import_module(f"skip_cli.commands.{command}")
    app = getattr(module, "app", None) or module.main
    result = CliRunner().invoke(app, [*args, "--help"], env={"COLUMNS": "120"})
    assert result.exit_code == 0, result.output
    assert "--help" in result.output and "--overwrite" in result.output, result.output
    assert "<bool>" not in result.output and "BOOLEAN" not in result.output, result.output


@pytest.mark.parametrize("asked", [["--workers", "5"], ["--scheduler", "local:5"]])
def test_more_workers_than_cores_are_cut_to_the_cores(
    asked: list[str], fx: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each worker is a process that labels on every core: more than the cores only share
    them, at about 100 MB each. The count is cut to the cores, with a warning."""
    if asked[0] == "--scheduler":
        pytest.importorskip("distributed")
    from skip_cli import annotate_job

    monkeypatch.setattr(annotate_job, "default_workers", lambda: 1)
    one, many = tmp_path / "one.zarr", tmp_path / "many.zarr"
    label(fx["robomimic"], one)
    result = ok(fx["robomimic"], "--out", many, "--json", *asked)
    assert result.stderr.strip() == (
        f"skip-annotate: warning: {' '.join(asked)}: this process may run on 1 core, "
        "so 1 worker labeled the episodes (more would only share the cores)"
    )
    assert json.loads(result.stdout)["workers"] == 1
    for name in ("key", "t_star", "ratio"):
        assert_exact(labels.open(many).array(name), labels.open(one).array(name), name)
    # A run refused says its one line, and no warning before it.
    refused = cli(tmp_path / "none.hdf5", "--out", tmp_path / "n.zarr", *asked)
    assert refused.exit_code == 2
    assert refused.stderr.count("\n") == 1 and "error: " in refused.stderr, refused.stderr


def test_an_input_named_like_the_outputs_working_copy_is_refused_and_kept(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """skip-annotate writes into ``<out>.partial`` and removes what is there on a fresh start:
    a source (file or folder) or a mask of that name was deleted, exit 0."""
    import shutil

    folder = Path(shutil.copytree(fx["act"], tmp_path / "run.partial"))
    file = Path(shutil.copy(fx["robomimic"], tmp_path / "y.partial"))
    mask = tmp_path / "m.partial"
    np.save(tmp_path / "m.npy", np.ones(350, dtype=np.uint8))
    (tmp_path / "m.npy").rename(mask)
    for source, out, extra in (
        (folder, tmp_path / "run", []),
        (file, tmp_path / "y", []),
        (fx["robomimic"], tmp_path / "m", ["--labeler", "external", "--external", mask]),
    ):
        before = sorted(p.name for p in tmp_path.iterdir())
        result = cli(source, "--out", out, *extra)
        assert result.exit_code == 2, result.output
        assert "working copy" in result.stderr and result.stderr.count("\n") == 1
        assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert (folder / "episode_0.hdf5").is_file() and file.is_file() and mask.is_file()
