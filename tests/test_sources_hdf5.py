"""robomimic / robosuite / Isaac Lab HDF5 and ACT folders (SPEC section 7)."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from fixtures.make_fixtures import make_fixtures
from skip_cli.sources import KeySelection, SourceError, detect, open_source
from skip_cli.sources.act import ActSource
from skip_cli.sources.hdf5 import Hdf5Source
from tests.conftest import DATA, need


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return make_fixtures(tmp_path_factory.mktemp("fixtures"))


def test_detects_formats(fx: dict[str, Path]) -> None:
    assert detect(fx["robomimic"]) is Hdf5Source
    assert detect(fx["robosuite_v0"]) is Hdf5Source
    assert detect(fx["act"]) is ActSource
    assert detect(fx["act"] / "episode_1.hdf5") is ActSource


def test_robomimic_episodes_and_defaults(fx: dict[str, Path]) -> None:
    with open_source(fx["robomimic"]) as src:
        assert src.format == "hdf5"
        assert src.episodes() == ["demo_0", "demo_1", "demo_2", "demo_10"]
        sig = src.read(3)
        with h5py.File(fx["robomimic"], "r") as f:
            g = f["data/demo_10"]
            assert np.array_equal(sig.actions, g["actions"][()])
            assert sig.positions is not None
            assert np.array_equal(sig.positions, g["obs/robot0_eef_pos"][()])
            assert sig.gripper is not None
            assert np.array_equal(sig.gripper[:, 0], g["actions"][:, -1])
        assert sig.keys == {
            "actions": "actions",
            "eef": "obs/robot0_eef_pos",
            "gripper": "actions[-1]",
        }
        assert sig.name == "demo_10"
        assert "obs/agentview_image" in src.keys(0)


def test_filter_keys(fx: dict[str, Path]) -> None:
    with open_source(fx["robomimic"]) as src:
        assert src.filter("train") == [0, 2, 3]
        assert src.filter("valid") == [1]
        with pytest.raises(SourceError, match=r"mask/test.*train, valid"):
            src.filter("test")


def test_filter_key_naming_missing_demo(tmp_path: Path, fx: dict[str, Path]) -> None:
    path = tmp_path / "f.hdf5"
    path.write_bytes(fx["robomimic"].read_bytes())
    with h5py.File(path, "a") as f:
        f["mask"].create_dataset("odd", data=np.array([b"demo_0", b"demo_7"]))
    with open_source(path) as src, pytest.raises(SourceError, match="demo_7"):
        src.filter("odd")


def test_filter_key_that_is_no_list_of_names(tmp_path: Path, fx: dict[str, Path]) -> None:
    """A group (a TypeError traceback) or numbers under mask/: one line naming it."""
    path = tmp_path / "f.hdf5"
    path.write_bytes(fx["robomimic"].read_bytes())
    with h5py.File(path, "a") as f:
        f["mask"].create_group("grouped")
        f["mask"].create_dataset("numbers", data=np.array([0, 1]))
    with open_source(path) as src:
        with pytest.raises(SourceError, match=r"mask/grouped.*is a group, not a list of demo"):
            src.filter("grouped")
        with pytest.raises(SourceError, match=r"mask/numbers.*of dtype int64"):
            src.filter("numbers")


def test_a_filter_key_of_one_name_stored_as_a_scalar(tmp_path: Path, fx: dict[str, Path]) -> None:
    """A scalar string under mask/ is a list of one name (the check for h5py.Empty, an
    empty dataspace, refused it once as "one string")."""
    path = tmp_path / "f.hdf5"
    path.write_bytes(fx["robomimic"].read_bytes())
    with h5py.File(path, "a") as f:
        f["mask"].create_dataset("one", data=np.bytes_(b"demo_2"))
    with open_source(path) as src:
        assert src.filter("one") == [src.episodes().index("demo_2")]


def test_act_reads_an_external_link_from_its_file_and_refuses_an_empty_dataset(
    tmp_path: Path,
) -> None:
    """The ACT reader shares the HDF5 reader's reading: an action behind an external link
    was read at its offset but from the episode file's bytes; h5py.Empty was a traceback."""
    actions = np.cumsum(np.random.default_rng(0).normal(size=(2, 60, 4)), axis=1)
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["action"] = actions[1]
    folder = tmp_path / "act"
    folder.mkdir()
    for i in range(2):
        with h5py.File(folder / f"episode_{i}.hdf5", "w") as f:
            f["padding"] = np.ones(1000)  # so that the other file's offset lands on data here
            if i == 0:
                f["action"] = actions[0]
            else:
                f["action"] = h5py.ExternalLink(str(tmp_path / "other.h5"), "/action")
            f.create_dataset("observations/qpos", data=h5py.Empty("f8"))
    with open_source(folder) as src:
        assert isinstance(src, ActSource)
        np.testing.assert_array_equal(src.read_array(1, "action"), actions[1])
        with pytest.raises(SourceError, match=r"observations/qpos: is an empty HDF5 dataset"):
            src.read_array(0, "observations/qpos")


def test_filter_key_on_a_format_without_masks(fx: dict[str, Path]) -> None:
    with open_source(fx["act"]) as src, pytest.raises(SourceError, match="robomimic"):
        src.filter("train")


def test_robosuite_v0_layout(fx: dict[str, Path]) -> None:
    with open_source(fx["robosuite_v0"]) as src:
        with pytest.raises(
            SourceError, match=r"demo_1.*gripper_actuations, joint_velocities, states"
        ):
            src.read(0)
        sig = src.read(
            1, KeySelection.parse(actions="joint_velocities", gripper="gripper_actuations")
        )
        assert sig.actions.shape == (85, 7)
        assert sig.gripper is not None and sig.gripper.shape == (85, 1)
        assert sig.positions is None


def test_selectors_pick_columns_and_eef_from_actions(fx: dict[str, Path]) -> None:
    with open_source(fx["robomimic"]) as src:
        sel = KeySelection.parse(actions="actions[0:6]", eef="actions[0:3]", gripper="actions[6]")
        sig = src.read(0, sel)
        full = src.read(0)
        assert np.array_equal(sig.actions, full.actions[:, :6])
        assert sig.positions is not None and np.array_equal(sig.positions, full.actions[:, :3])
        assert sig.keys == {
            "actions": "actions[0:6]",
            "eef": "actions[0:3]",
            "gripper": "actions[6]",
        }
        # The binary-like fallback names the stored column of the selected actions.
        sig = src.read(0, KeySelection.parse(actions="actions[4:7]"))
        assert sig.keys["gripper"] == "actions[6]"


def test_finger_joint_key_is_reduced(fx: dict[str, Path]) -> None:
    with open_source(fx["robomimic"]) as src:
        sig = src.read(0, KeySelection.parse(gripper="obs/robot0_gripper_qpos"))
        with h5py.File(fx["robomimic"], "r") as f:
            qpos = f["data/demo_0/obs/robot0_gripper_qpos"][()]
        assert sig.gripper is not None
        assert np.allclose(sig.gripper[:, 0], np.abs(qpos).mean(axis=1))
        # One column of it is not a pair of finger joints: taken as it is.
        sig = src.read(0, KeySelection.parse(gripper="obs/robot0_gripper_qpos[1]"))
        assert sig.gripper is not None and np.array_equal(sig.gripper[:, 0], qpos[:, 1])


def test_group_is_not_an_array(fx: dict[str, Path]) -> None:
    with (
        open_source(fx["robomimic"]) as src,
        pytest.raises(SourceError, match=r"demo_0.*key obs.*group"),
    ):
        src.read(0, KeySelection.parse(actions="obs"))


def test_images_are_refused_without_reading(fx: dict[str, Path]) -> None:
    with open_source(fx["robomimic"]) as src, pytest.raises(SourceError, match="rank 4"):
        src.read(0, KeySelection.parse(eef="obs/agentview_image"))


def test_no_data_group(tmp_path: Path) -> None:
    path = tmp_path / "x.hdf5"
    with h5py.File(path, "w") as f:
        f["foo"] = np.zeros(3)
    with pytest.raises(SourceError, match=r"no 'data' group.*foo"):
        open_source(path)


def test_isaaclab_real_file() -> None:
    path = need(DATA / "isaaclab-indy7" / "dataset.hdf5")
    with open_source(path) as src:
        names = src.episodes()
        assert names == sorted(names, key=lambda n: int(n.split("_")[1]))
        sig = src.read(0)
        assert sig.keys == {"actions": "actions", "eef": "obs/eef_pos", "gripper": None}
        assert sig.actions.dtype == np.float32


def test_robosuite_raw_real_file() -> None:
    path = need(DATA / "robosuite-lift-panda" / "demo.hdf5")
    with open_source(path) as src:
        assert src.episodes() == ["demo_1"]
        sig = src.read(0)
        assert sig.positions is None
        assert sig.gripper is not None and set(np.unique(sig.gripper)) == {-1.0, 1.0}


def sig_last_actions(fx: dict[str, Path]) -> np.ndarray:
    with h5py.File(fx["act"] / "episode_10.hdf5", "r") as f:
        return np.asarray(f["action"][()])


def test_act_folder(fx: dict[str, Path]) -> None:
    with open_source(fx["act"]) as src:
        assert src.format == "act"
        assert src.episodes() == ["episode_0", "episode_1", "episode_2", "episode_10"]
        sig = src.read(3)
        with h5py.File(fx["act"] / "episode_10.hdf5", "r") as f:
            assert np.array_equal(sig.actions, f["action"][()])
            qpos = f["observations/qpos"][()]
        assert sig.positions is None
        assert sig.keys["gripper"] == "action[-1]"
        sig = src.read(3, KeySelection.parse(actions="observations/qpos[0:7]"))
        assert np.array_equal(sig.actions, qpos[:, :7])
    # -1 is the last episode, as for every format (it meant "no file open": an
    # AttributeError on a fresh or closed source).
    with open_source(fx["act"]) as src:
        assert np.array_equal(src.read(-1).actions, sig_last_actions(fx))
        assert src.frames(-1) == src.frames(3)


def test_act_errors_name_the_episode_file(fx: dict[str, Path]) -> None:
    with open_source(fx["act"]) as src, pytest.raises(SourceError) as info:
        src.read(2, KeySelection.parse(eef="observations/nope"))
    assert info.value.file == str(fx["act"] / "episode_2.hdf5")
    assert info.value.episode == "episode_2"
    assert info.value.key == "observations/nope"


def test_act_single_file(fx: dict[str, Path]) -> None:
    with open_source(fx["act"] / "episode_1.hdf5") as src:
        assert src.episodes() == ["episode_1"]
        assert src.read(0).frames == 64


def test_reading_leaves_files_untouched(fx: dict[str, Path]) -> None:
    before = fx["robomimic"].read_bytes()
    mtime = fx["robomimic"].stat().st_mtime_ns
    with open_source(fx["robomimic"]) as src:
        for i in range(len(src.episodes())):
            src.read(i)
    assert fx["robomimic"].read_bytes() == before
    assert fx["robomimic"].stat().st_mtime_ns == mtime


@pytest.mark.parametrize("name", ["robomimic", "act", "robosuite_v0"])
def test_frames_from_metadata_equal_a_full_read(name: str, fx: dict[str, Path]) -> None:
    sel = KeySelection.parse(actions="joint_velocities") if name == "robosuite_v0" else None
    with open_source(fx[name]) as src:
        for i in range(len(src.episodes())):
            assert src.frames(i, sel) == src.read(i, sel).frames
        if name == "robosuite_v0":
            with pytest.raises(SourceError, match="no actions"):
                src.frames(0)


def test_reopening_the_file_keeps_reads_identical(
    fx: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The file is reopened every REOPEN_EVERY episodes (bounding HDF5's caches)."""
    from skip_cli.sources import hdf5

    with open_source(fx["robomimic"]) as src:
        want = [src.read(i).actions for i in range(4)]
    monkeypatch.setattr(hdf5, "REOPEN_EVERY", 1)
    with open_source(fx["robomimic"]) as src:
        for i in (0, 1, 3, 2, 0, 3):
            assert np.array_equal(src.read(i).actions, want[i])
