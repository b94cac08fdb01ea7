"""skip-train and skip_cli.train on labels annotated from generated fixtures: the dataset
against skip_cli.relabel_chunks, the masked loss, a short CPU run whose loss falls, the saved
policy, determinism for a seed, and every bad input as one line with exit 2."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner, Result

torch = pytest.importorskip("torch")

import skip_cli  # noqa: E402
from fixtures.make_fixtures import make_fixtures  # noqa: E402
from skip_cli import labels  # noqa: E402
from skip_cli.commands.annotate import app as annotate_app  # noqa: E402
from skip_cli.commands.train import app  # noqa: E402
from skip_cli.exceptions import ParameterError  # noqa: E402
from skip_cli.sources import KeySelection, open_source  # noqa: E402
from skip_cli.train import (  # noqa: E402
    SkipChunkDataset,
    TrainOptions,
    load_policy,
    masked_loss,
    read_demonstrations,
    train,
)
from tests.conftest import REPO, interrupt_when_the_replaced_output_goes  # noqa: E402

Array = np.ndarray[Any, Any]
TINY = ("--hidden", "32", "--layers", "1", "--device", "cpu", "--quiet")
"""A tiny model on CPU, so that a run takes a fraction of a second."""


def annotate(source: Path | str, out: Path, *args: object) -> Path:
    result = CliRunner().invoke(
        annotate_app, [str(source), "--out", str(out), "--workers", "1", "--quiet", *map(str, args)]
    )
    assert result.exit_code == 0, result.output + result.stderr
    return out


def cli(*args: object) -> Result:
    return CliRunner().invoke(app, [str(a) for a in args])


def ok(*args: object) -> Result:
    result = cli(*args)
    assert result.exit_code == 0, result.output + result.stderr
    return result


def _partials(out: Path) -> list[Path]:
    """The folders skip-train writes ``out`` in before the rename."""
    return list(out.parent.glob(f".{out.name}.*.partial"))


def test_a_folder_named_out_partial_is_left_alone(fx: dict[str, Path], tmp_path: Path) -> None:
    """skip-train writes in a folder of its own: a ``<out>.partial`` that is someone's
    folder, or this run's own labels, was removed without a word."""
    mine = tmp_path / "policy.partial"
    mine.mkdir()
    (mine / "thesis.txt").write_text("precious")
    ok("--labels", fx["rm_labels"], "--out", tmp_path / "policy", "--steps", 1, *TINY)
    assert (mine / "thesis.txt").read_text() == "precious"
    labels = shutil.copytree(fx["rm_labels"], tmp_path / "q.partial")
    ok("--labels", labels, "--out", tmp_path / "q", "--steps", 1, *TINY)
    assert (labels / "zarr.json").is_file() and (tmp_path / "q" / "policy.pt").is_file()
    assert not _partials(tmp_path / "q")


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("train")
    paths = make_fixtures(root / "fixtures")
    return {
        **paths,
        "rm_labels": annotate(paths["robomimic"], root / "rm.zarr"),
        "pusht_labels": annotate(paths["pusht_v2"], root / "pusht.zarr"),
    }


def source_episodes(labels_path: Path) -> list[tuple[Array, Array]]:
    """(full actions, t_star) of each labeled episode, read here through the source reader."""
    lab = labels.open(labels_path)
    out = []
    with lab.open_source() as src:
        names = src.episodes()
        for ep in lab:
            actions = src.read(names.index(ep.name), KeySelection()).actions
            out.append((np.asarray(actions, dtype=np.float64), ep.t_star))
    return out


def all_samples(ds: SkipChunkDataset) -> tuple[Array, Array, Array]:
    """Every sample at once: obs and targets in their own units, and the mask."""
    obs, target, mask = ds[np.arange(len(ds))]
    raw_obs = obs.numpy() * ds.normalizer.obs_std + ds.normalizer.obs_mean
    return raw_obs, ds.denormalize(target), mask.numpy()


# -- the dataset ------------------------------------------------------------------------


def test_skip_and_dense_against_relabel_chunks(fx: dict[str, Path]) -> None:
    horizon = 8
    skip = SkipChunkDataset(fx["rm_labels"], horizon=horizon)
    dense = SkipChunkDataset(fx["rm_labels"], horizon=horizon, dense=True)
    assert (skip.mode, dense.mode) == ("skip", "dense")
    episodes = source_episodes(fx["rm_labels"])
    # Every frame but the last of each episode has a target; both modes list them in order.
    want_frames = np.concatenate([np.arange(len(a) - 1) for a, _ in episodes])
    assert np.array_equal(skip.sample_frame, want_frames)
    assert np.array_equal(dense.sample_frame, want_frames)
    _, skip_target, skip_mask = all_samples(skip)
    _, dense_target, dense_mask = all_samples(dense)
    assert skip_mask.any(axis=1).all() and dense_mask.any(axis=1).all(), "an empty mask"

    row = 0
    skip_frames = 0
    for a, t_star in episodes:
        frames = len(a) - 1
        rows = slice(row, row + frames)
        row += frames
        for ds_target, ds_mask, ts in (
            (skip_target, skip_mask, t_star),
            (dense_target, dense_mask, np.arange(1, len(a) + 1)),
        ):
            want, want_mask = skip_cli.relabel_chunks(a, ts, horizon)
            assert np.array_equal(ds_mask[rows], want_mask[:frames])
            m = want_mask[:frames]
            np.testing.assert_allclose(ds_target[rows][m], want[:frames][m], rtol=1e-5, atol=1e-6)
        skipping = t_star[:frames] != np.arange(1, frames + 1)
        skip_frames += int(skipping.sum())
        differs = (skip_mask[rows] != dense_mask[rows]).any(axis=1) | (
            np.abs(skip_target[rows] - dense_target[rows]).max(axis=(1, 2)) > 1e-6
        )
        assert np.array_equal(differs, skipping), "targets differ exactly on the skip frames"
        same = ~skipping
        assert np.array_equal(skip_target[rows][same], dense_target[rows][same])
    assert skip_frames > 0, "the fixture has frames that skip"


def test_batch_indexes_as_numpy_takes_them(fx: dict[str, Path]) -> None:
    """A boolean mask was read as the indices 0 and 1, floats were cut to integers, and a
    slice of negative step failed in torch."""
    import torch

    ds = SkipChunkDataset(fx["rm_labels"], horizon=4)
    mask = np.zeros(len(ds), dtype=bool)
    mask[[10, 20]] = True
    for index in (
        mask,
        torch.from_numpy(mask),
        [10, 20],
        np.array([10, 20]),
        torch.tensor([10, 20]),
    ):
        obs, target, _ = ds[index]
        want = ds[[10, 20]]
        assert obs.shape[0] == 2 and torch.equal(obs, want[0]) and torch.equal(target, want[1])
    obs, _, _ = ds[::-1]
    assert obs.shape[0] == len(ds) and torch.equal(obs[0], ds[len(ds) - 1][0])
    for bad, says in (
        (np.array([0.9, 1.9]), "integers"),
        (mask[:-1], "entries"),
        (np.array([2**64 - 1], dtype=np.uint64), "out of range"),  # wrapped to -1
        (torch.tensor([1.0], requires_grad=True), "integers"),
    ):
        with pytest.raises(IndexError, match=says):
            ds[bad]
    for size in (2.5, "3", True):
        with pytest.raises(ParameterError, match="--batch-size must be a whole number"):
            next(ds.batches(size))  # type: ignore[arg-type]


def test_options_of_the_wrong_type_are_parameter_errors(fx: dict[str, Path]) -> None:
    """A TypeError before; a string of obs or episodes was read character by character,
    True and 1.5 as episode 1."""
    for options, says in (
        (TrainOptions(lr="1e-3"), "--lr must be a number"),  # type: ignore[arg-type]
        (TrainOptions(weight_decay="0"), "--weight-decay must be a number"),  # type: ignore[arg-type]
        (TrainOptions(val_fraction=None), "--val-fraction must be a number"),  # type: ignore[arg-type]
        (TrainOptions(obs="obs/robot0_eef_pos"), "not one string"),  # type: ignore[arg-type]
    ):
        with pytest.raises(ParameterError, match=says):
            options.check()
    with pytest.raises(ParameterError, match="not one string"):
        read_demonstrations(fx["rm_labels"], obs="obs/robot0_eef_pos")
    for episodes, says in (("demo_0", "not one string"), ([True], "not True"), ([1.5], "not 1.5")):
        with pytest.raises(ParameterError, match=says):
            SkipChunkDataset(fx["rm_labels"], horizon=4, episodes=episodes)  # type: ignore[arg-type]
    assert SkipChunkDataset(fx["rm_labels"], horizon=4, episodes=[np.int64(1)]).episodes == [1]


def test_observations_are_the_default_low_dim_arrays(fx: dict[str, Path]) -> None:
    ds = SkipChunkDataset(fx["rm_labels"], horizon=4)
    assert ds.obs_keys == ("obs/robot0_eef_pos", "obs/robot0_eef_quat", "obs/robot0_gripper_qpos")
    raw_obs, _, _ = all_samples(ds)
    lab = labels.open(fx["rm_labels"])
    with h5py.File(fx["robomimic"], "r") as f:
        want = np.concatenate(
            [
                np.concatenate([f["data"][name][k][()] for k in ds.obs_keys], axis=1)[:-1]
                for name in lab.names
            ]
        )
    np.testing.assert_allclose(raw_obs, want, rtol=1e-5, atol=1e-6)


def test_default_observations_per_format(fx: dict[str, Path], tmp_path: Path) -> None:
    want = {
        "pusht_v2": ("data/state",),
        "umi_v3": ("data/robot0_eef_pos", "data/robot0_gripper_width"),
        "act": ("observations/qpos",),
    }
    for name, keys in want.items():
        demos = read_demonstrations(annotate(fx[name], tmp_path / f"{name}.zarr"))
        assert demos.obs_keys == keys, name
    chosen = read_demonstrations(fx["rm_labels"], obs=["obs/robot0_eef_pos[0:2]", "actions[-1]"])
    assert chosen.obs_keys == ("obs/robot0_eef_pos[0:2]", "actions[-1]")
    assert chosen.obs_dim == 3 and chosen.obs_widths == (2, 1)


def test_subsample_trains_on_every_kth_frame(fx: dict[str, Path]) -> None:
    k, horizon = 3, 4
    ds = SkipChunkDataset(fx["rm_labels"], horizon=horizon, dense=True, stride=k)
    assert ds.mode == "subsample" and ds.stride == k
    episodes = source_episodes(fx["rm_labels"])
    want_frames = np.concatenate([np.arange(0, len(a), k)[:-1] for a, _ in episodes])
    assert np.array_equal(ds.sample_frame, want_frames)
    _, target, mask = all_samples(ds)
    offsets = np.cumsum([0] + [len(np.arange(0, len(a), k)) - 1 for a, _ in episodes])
    for i in range(len(ds)):
        a = episodes[int(np.searchsorted(offsets, i, side="right")) - 1][0]
        t = int(ds.sample_frame[i])
        frames = t + k * (1 + np.arange(horizon))
        valid = frames <= len(a) - 1
        assert np.array_equal(mask[i], valid)
        assert np.array_equal(ds.target_frames(i), frames[valid])
        np.testing.assert_allclose(target[i][valid], a[frames[valid]], rtol=1e-5, atol=1e-6)
    assert SkipChunkDataset(fx["rm_labels"], horizon=horizon, dense=True, stride=1).mode == "dense"


def test_normalisation_uses_the_training_episodes(fx: dict[str, Path]) -> None:
    episodes = source_episodes(fx["rm_labels"])
    train_ds = SkipChunkDataset(fx["rm_labels"], horizon=4, episodes=[0, 2])
    actions = np.concatenate([episodes[0][0], episodes[2][0]])
    np.testing.assert_allclose(train_ds.normalizer.action_mean, actions.mean(axis=0), rtol=1e-5)
    np.testing.assert_allclose(train_ds.normalizer.action_std, actions.std(axis=0), rtol=1e-5)
    everything = np.concatenate([a for a, _ in episodes])
    assert not np.allclose(train_ds.normalizer.action_mean, everything.mean(axis=0), rtol=1e-3)
    assert train_ds.episode_names == ["demo_0", "demo_2"]
    assert set(train_ds.sample_episode.tolist()) == {0, 2}
    val_ds = SkipChunkDataset(
        fx["rm_labels"], horizon=4, episodes=["demo_1"], normalizer=train_ds.normalizer
    )
    assert val_ds.normalizer is train_ds.normalizer
    _, target, mask = all_samples(val_ds)
    a = episodes[1][0]
    want, want_mask = skip_cli.relabel_chunks(a, episodes[1][1], 4)
    np.testing.assert_allclose(target[mask], want[:-1][want_mask[:-1]], rtol=1e-5, atol=1e-6)


def test_batches_and_dataloader_agree_with_indexing(fx: dict[str, Path]) -> None:
    from torch.utils.data import BatchSampler, DataLoader, SequentialSampler

    ds = SkipChunkDataset(fx["rm_labels"], horizon=5)
    obs, target, mask = ds[7]
    assert obs.shape == (ds.obs_dim,) and target.shape == (5, ds.action_dim)
    assert mask.shape == (5,) and mask.dtype == torch.bool
    sampler = BatchSampler(SequentialSampler(range(len(ds))), batch_size=64, drop_last=False)
    loaded = list(DataLoader(ds, sampler=sampler, batch_size=None))
    assert sum(len(b[0]) for b in loaded) == len(ds)
    for part, whole in zip(loaded[1], ds[range(64, 128)], strict=True):
        assert torch.equal(part, whole)
    assert torch.equal(ds[[7]][1][0], target)
    assert sum(
        len(b[0]) for b in ds.batches(50, generator=torch.Generator().manual_seed(1))
    ) == len(ds)


def test_torch_gather_used_on_a_gpu_equals_the_numpy_one(fx: dict[str, Path]) -> None:
    ds = SkipChunkDataset(fx["rm_labels"], horizon=6)
    idx = torch.randperm(len(ds), generator=torch.Generator().manual_seed(0))[:100]
    on_cpu = ds.gather(idx)
    ds._tensors = ds._make_tensors(torch.device("cpu"))  # the path .to("cuda") takes
    for a, b in zip(ds.gather(idx), on_cpu, strict=True):
        assert a.dtype == b.dtype and torch.equal(a, b)


def test_masked_loss_is_the_per_sample_masked_mean() -> None:
    pred = torch.zeros(2, 3, 2)
    target = torch.tensor(
        [[[1.0, 1.0], [2.0, 2.0], [100.0, 100.0]], [[3.0, 3.0], [5.0, 5.0], [5.0, 5.0]]]
    )
    mask = torch.tensor([[True, True, False], [True, False, False]])
    # l2: (1 + 4) / 2 and 9 / 1; l1: (1 + 2) / 2 and 3 / 1; the masked steps never count.
    per_sample = masked_loss(pred, target, mask, "l2", reduction="none")
    assert torch.allclose(per_sample, torch.tensor([2.5, 9.0]))
    assert masked_loss(pred, target, mask, "l2").item() == pytest.approx(5.75)
    assert masked_loss(pred, target, mask, "l1").item() == pytest.approx(2.25)
    with pytest.raises(ValueError, match="l1, l2"):
        masked_loss(pred, target, mask, "huber")


# -- training ---------------------------------------------------------------------------


def test_loss_falls_and_the_policy_predicts_chunks_in_action_units(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    ok("--labels", fx["pusht_labels"], "--out", out, "--steps", 120, "--batch-size", 64,
       "--lr", "3e-3", "--seed", 1, *TINY)  # fmt: skip
    assert sorted(p.name for p in out.iterdir()) == ["config.json", "metrics.json", "policy.pt"]
    metrics = json.loads((out / "metrics.json").read_text())
    epochs = metrics["epochs"]
    assert metrics["steps"] == 120 and epochs[-1]["steps"] == 120
    assert epochs[-1]["train_loss"] < 0.75 * epochs[0]["train_loss"], epochs
    assert metrics["val_episodes"] == 1 and metrics["train_episodes"] == 2
    assert metrics["val_samples"] > 0 and all(e["val_loss"] is not None for e in epochs)
    assert set(metrics) == {
        "epochs", "train_samples", "val_samples", "train_episodes", "val_episodes", "steps",
        "seconds", "samples_per_second", "final_train_loss", "final_val_loss",
    }  # fmt: skip
    config = json.loads((out / "config.json").read_text())
    lab = labels.open(fx["pusht_labels"])
    assert config["horizon"] == lab.horizon and config["mode"] == "skip"
    assert config["obs"] == ["data/state"] and config["device"] == "cpu"
    assert sorted(config["train_episodes"] + config["val_episodes"]) == sorted(lab.names)

    checkpoint = torch.load(out / "policy.pt", weights_only=True)
    assert checkpoint["format"] == "skip-policy/1"
    assert checkpoint["source"]["sha256"] == lab.source["sha256"]
    assert checkpoint["horizon"] == lab.horizon and checkpoint["mode"] == "skip"
    assert set(checkpoint["normalizer"]) == {"obs_mean", "obs_std", "action_mean", "action_std"}

    policy = load_policy(out, device="cpu")
    with open_source(fx["pusht_v2"]) as src:
        state = np.asarray(src.read_array(0, "data/state"), dtype=np.float32)
        actions = np.asarray(src.read_array(0, "data/action"), dtype=np.float32)
    chunk = policy.predict(state[10])
    assert chunk.shape == (lab.horizon, 2) and chunk.dtype == np.float32
    # pusht actions lie near 250: a chunk in normalised units would lie near 0.
    assert np.abs(chunk - actions.mean(axis=0)).max() < 10 * actions.std(axis=0).max()
    norm = checkpoint["normalizer"]
    model = torch.nn.Sequential(
        torch.nn.Linear(5, 32), torch.nn.ReLU(), torch.nn.Linear(32, lab.horizon * 2)
    )
    model.load_state_dict({k.removeprefix("net."): v for k, v in checkpoint["state_dict"].items()})
    x = (torch.from_numpy(state[10]) - norm["obs_mean"]) / norm["obs_std"]
    want = model(x).detach().view(lab.horizon, 2) * norm["action_std"] + norm["action_mean"]
    np.testing.assert_allclose(chunk, want.numpy(), rtol=1e-5, atol=1e-4)
    batch = policy.predict(state[:4])
    assert batch.shape == (4, lab.horizon, 2)
    np.testing.assert_allclose(batch[2], policy.predict(state[2]), rtol=1e-6, atol=1e-5)
    np.testing.assert_array_equal(policy.predict({"data/state": state[10]}), chunk)
    # On CPU predict runs in NumPy; it agrees with the torch forward pass.
    np.testing.assert_allclose(
        policy.predict(torch.from_numpy(state[:4])),
        policy.predict_tensor(torch.from_numpy(state[:4])).numpy(),
        rtol=1e-5,
        atol=1e-4,
    )
    with pytest.raises(ValueError, match="5 values"):
        policy.predict(state[10, :3])
    bad = state[10].copy()
    bad[1] = np.nan
    with pytest.raises(skip_cli.DataError, match="observation holds a non-finite value"):
        policy.predict(bad)


def test_same_seed_gives_bitwise_equal_losses(fx: dict[str, Path], tmp_path: Path) -> None:
    runs = []
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        out = tmp_path / name
        ok("--labels", fx["rm_labels"], "--out", out, "--epochs", 4, "--batch-size", 32,
           "--seed", seed, *TINY)  # fmt: skip
        metrics = json.loads((out / "metrics.json").read_text())
        runs.append([(e["train_loss"], e["val_loss"]) for e in metrics["epochs"]])
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]
    a = torch.load(tmp_path / "a" / "policy.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "b" / "policy.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_programmatic_train_modes(fx: dict[str, Path], tmp_path: Path) -> None:
    demos = read_demonstrations(fx["rm_labels"])
    for name, options in (
        ("dense", TrainOptions(dense=True, horizon=6)),
        ("subsample", TrainOptions(dense=True, stride=2, horizon=6)),
    ):
        options = TrainOptions(**{**options.__dict__, "steps": 3, "hidden": 16, "layers": 1,
                                  "device": "cpu", "val_fraction": 0.0})  # fmt: skip
        out = train(demos, out=tmp_path / name, options=options)
        policy = load_policy(out, device="cpu")
        assert (policy.mode, policy.horizon, policy.stride) == (name, 6, options.stride)
        assert policy.predict(np.zeros(demos.obs_dim)).shape == (6, demos.action_dim)
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["val_samples"] == 0 and metrics["final_val_loss"] is None
        assert metrics["steps"] == 3


def test_a_moved_source_is_given_with_source(fx: dict[str, Path], tmp_path: Path) -> None:
    first = tmp_path / "first.hdf5"
    shutil.copy(fx["robomimic"], first)
    lab = annotate(first, tmp_path / "labels.zarr")
    moved = first.rename(tmp_path / "moved.hdf5")
    line = refused("--labels", lab, "--out", tmp_path / "p", names=("first.hdf5", "gone"))
    assert "--source" in line
    ok("--labels", lab, "--source", moved, "--out", tmp_path / "p", "--steps", 1, *TINY)
    config = json.loads((tmp_path / "p" / "config.json").read_text())
    assert config["source"]["path"] == str(moved)


# -- bad input ---------------------------------------------------------------------------


def refused(*args: object, names: tuple[str, ...] = ()) -> str:
    """Run the command on bad input; one line, exit 2, nothing written; the line."""
    argv = [str(a) for a in args]
    out = Path(argv[argv.index("--out") + 1]) if "--out" in argv else None
    existed = out is not None and out.exists()
    result = cli(*argv)
    assert result.exit_code == 2, result.output + result.stderr
    line = result.stderr.strip()
    assert "\n" not in line, line
    assert line.startswith("skip-train: error: "), line
    assert "Traceback" not in result.stderr
    for name in names:
        assert name in line, (name, line)
    if out is not None:
        assert existed or not out.exists(), "an output was written"
        assert not _partials(out), "a partial output was left"
    return line


def test_missing_labels(tmp_path: Path) -> None:
    refused(
        "--labels",
        tmp_path / "nope.zarr",
        "--out",
        tmp_path / "p",
        names=("nope.zarr: no such labels store",),
    )


def test_source_gone(fx: dict[str, Path], tmp_path: Path) -> None:
    src = tmp_path / "data.hdf5"
    shutil.copy(fx["robomimic"], src)
    lab = annotate(src, tmp_path / "labels.zarr")
    src.unlink()
    refused("--labels", lab, "--out", tmp_path / "p", names=("data.hdf5", "gone"))


def test_source_changed(fx: dict[str, Path], tmp_path: Path) -> None:
    src = tmp_path / "data.hdf5"
    shutil.copy(fx["robomimic"], src)
    lab = annotate(src, tmp_path / "labels.zarr")
    size = src.stat().st_size
    with h5py.File(src, "r+") as f:
        f["data/demo_0/actions"][0, 0] = 0.5
    assert src.stat().st_size == size
    # Same size: accepted without --strict; --strict recomputes the SHA-256 and refuses.
    ok("--labels", lab, "--out", tmp_path / "p", "--steps", 1, *TINY)
    refused("--labels", lab, "--out", tmp_path / "q", "--strict", names=("data.hdf5", "SHA-256"))
    with h5py.File(src, "r+") as f:
        f["extra"] = np.zeros(1000)
    result = ok("--labels", lab, "--out", tmp_path / "r", "--steps", 1, *TINY)
    assert "skip-train: warning: " in result.stderr and "changed size" in result.stderr
    assert result.stderr.count("changed size") == 1
    # A run refused for another reason says its one line, without the warning before it.
    with h5py.File(src, "r+") as f:
        del f["data/demo_0"]
    refused("--labels", lab, "--out", tmp_path / "s", "--steps", 1, *TINY,
            names=("lacks episodes",))  # fmt: skip


def test_observation_selector_that_names_nothing(fx: dict[str, Path], tmp_path: Path) -> None:
    base = ("--labels", fx["rm_labels"], "--out", tmp_path / "p")
    refused(*base, "--obs", "obs/nope", names=("obs/nope", "demo_0", "robomimic.hdf5"))
    refused(*base, "--obs", "obs/robot0_eef_pos[5]", names=("obs/robot0_eef_pos[5]",))
    refused(*base, "--obs", "obs/agentview_image", names=("obs/agentview_image", "images"))
    refused(*base, "--obs", "obs/x[a", names=("obs/x[a",))


def test_no_default_observations(fx: dict[str, Path], tmp_path: Path) -> None:
    lab = annotate(
        fx["robosuite_v0"],
        tmp_path / "v0.zarr",
        "--actions",
        "joint_velocities",
        "--gripper",
        "gripper_actuations",
    )
    refused("--labels", lab, "--out", tmp_path / "p", names=("robosuite_v0.hdf5", "--obs"))


@pytest.mark.parametrize("horizon", ["0", "-3", "abc"])
def test_bad_horizon(fx: dict[str, Path], tmp_path: Path, horizon: str) -> None:
    refused("--labels", fx["rm_labels"], "--out", tmp_path / "p", "--horizon", horizon,
            names=("--horizon",))  # fmt: skip


def test_auto_horizon_on_labels_without_key_segments(fx: dict[str, Path], tmp_path: Path) -> None:
    with h5py.File(fx["robomimic"], "r") as f:
        masks = {name: np.zeros(len(f["data"][name]["actions"])) for name in f["data"]}
    np.savez(tmp_path / "zeros.npz", **masks)
    lab = annotate(fx["robomimic"], tmp_path / "flat.zarr", "--labeler", "external",
                   "--external", tmp_path / "zeros.npz")  # fmt: skip
    assert labels.open(lab).horizon == 0
    refused("--labels", lab, "--out", tmp_path / "p", names=("flat.zarr", "--horizon N"))
    ok("--labels", lab, "--out", tmp_path / "p", "--horizon", 4, "--steps", 1, *TINY)


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (("--stride", "2"), ("--stride", "--dense")),
        (("--dense", "--stride", "0"), ("--stride",)),
        (("--epochs", "1", "--steps", "1"), ("--epochs", "--steps")),
        (("--loss", "l3"), ("--loss",)),
        (("--val-fraction", "1"), ("--val-fraction",)),
        (("--device", "tpu"), ("--device",)),
        (("--batch-size", "0"), ("--batch-size",)),
        (("--lr", "-1"), ("--lr",)),
        (("--lr", "1e38"), ("--lr", "below")),  # AdamW's first step overflowed float32
        (("--lr", "1e10", "--steps", "3"), ("diverged", "--lr")),  # NaN weights, exit 0
        (("--dense", "--stride", str(10**20)), ("no training samples",)),
        # numpy's generators take no negative seed, torch's none past 2**63 - 1.
        (("--seed", "-1"), ("--seed",)),
        (("--seed", str(2**64)), ("--seed",)),
    ],
)
def test_bad_options(
    fx: dict[str, Path], tmp_path: Path, args: tuple[str, ...], names: tuple[str, ...]
) -> None:
    refused("--labels", fx["rm_labels"], "--out", tmp_path / "p", *args, names=names)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("steps", 2.5),
        ("epochs", 1.5),
        ("seed", -1),
        ("seed", None),
        ("hidden", True),
        ("layers", 2.0),
    ],
)
def test_train_options_of_the_api_are_checked_as_the_command_checks_them(
    field: str, value: object
) -> None:
    """A step count of 2.5 trained a whole epoch (step == 2.5 never came), an epoch count
    of 1.5 failed in ``range``, seed -1 in numpy: each a ParameterError naming the option."""
    with pytest.raises(ParameterError, match=f"--{field}"):
        TrainOptions(**{field: value}).check()  # type: ignore[arg-type]


def test_numpy_integers_are_integer_options() -> None:
    TrainOptions(seed=np.int64(3), steps=np.int64(10), hidden=np.int32(8)).check()  # type: ignore[arg-type]


def test_an_output_that_cannot_be_written_is_refused_before_training(
    fx: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Found only after the last training step, it was: checked first now."""
    from skip_cli.train import loop

    steps: list[object] = []

    def no_training(*args: object, **kwargs: object) -> None:
        steps.append(args)
        raise AssertionError("the training set was built")

    monkeypatch.setattr(loop, "SkipChunkDataset", no_training)
    (tmp_path / "afile").write_text("keep")
    refused("--labels", fx["rm_labels"], "--out", tmp_path / "afile" / "p", "--steps", 1, *TINY,
            names=("cannot write the output", "is not a folder"))  # fmt: skip
    refused("--labels", fx["rm_labels"], "--out", "/proc/skip-train-policy", "--steps", 1, *TINY,
            names=("cannot write the output",))  # fmt: skip
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    refused("--labels", fx["rm_labels"], "--out", tmp_path / "dangling" / "p", "--steps", 1,
            *TINY, names=("is a broken link",))  # fmt: skip
    assert (tmp_path / "afile").read_text() == "keep" and not steps


def test_existing_output_is_refused(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "p"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    refused("--labels", fx["rm_labels"], "--out", out, "--steps", 1, *TINY, names=("--overwrite",))
    assert (out / "keep.txt").read_text() == "mine"
    # --overwrite replaces a policy folder, never a folder of something else.
    refused("--labels", fx["rm_labels"], "--out", out, "--steps", 1, "--overwrite", *TINY,
            names=("is not a policy folder",))  # fmt: skip
    assert (out / "keep.txt").read_text() == "mine"
    policy = tmp_path / "policy"
    ok("--labels", fx["rm_labels"], "--out", policy, "--steps", 1, *TINY)
    before = (policy / "policy.pt").stat().st_mtime_ns
    ok("--labels", fx["rm_labels"], "--out", policy, "--steps", 1, "--overwrite", *TINY)
    assert (policy / "policy.pt").stat().st_mtime_ns != before


def test_an_eef_array_training_does_not_use_cannot_stop_it(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """Training reads the full actions and --obs only: a NaN in the format's default eef
    array (the labels took their positions from another key) is not read, so not an error."""
    src = tmp_path / "nan_eef.hdf5"
    shutil.copy(fx["robomimic"], src)
    with h5py.File(src, "r+") as f:
        for name in f["data"]:
            eef = f[f"data/{name}/obs/robot0_eef_pos"]
            f[f"data/{name}/obs/eef_clean"] = eef[...]
            eef[5, 0] = np.nan
    store = annotate(src, tmp_path / "labels.zarr", "--eef", "obs/eef_clean")
    out = ok("--labels", store, "--obs", "obs/robot0_eef_quat", "--out", tmp_path / "p",
             "--steps", 1, *TINY)  # fmt: skip
    assert (tmp_path / "p" / "policy.pt").is_file(), out.output


def test_predict_takes_a_batch_of_mappings_with_one_value_keys(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """A key of one value per frame is (B,) in a batch of B frames: read as B frames of
    one value (it was read as one frame of B values: a raw ValueError)."""
    src = tmp_path / "scalar.hdf5"
    shutil.copy(fx["robomimic"], src)
    with h5py.File(src, "r+") as f:
        for name in f["data"]:
            eef = f[f"data/{name}/obs/robot0_eef_pos"][...]
            f[f"data/{name}/obs/scalar"] = eef[:, 0] * 2.0
    store = annotate(src, tmp_path / "labels.zarr")
    ok("--labels", store, "--obs", "obs/scalar", "--obs", "obs/robot0_eef_pos",
       "--out", tmp_path / "p", "--steps", 2, *TINY)  # fmt: skip
    policy = skip_cli.train.load_policy(tmp_path / "p")
    rng = np.random.default_rng(0)
    scalar, eef = rng.normal(size=5), rng.normal(size=(5, 3))
    batch = policy.predict({"obs/scalar": scalar, "obs/robot0_eef_pos": eef})
    assert batch.shape[0] == 5
    for i in range(5):
        one = policy.predict({"obs/scalar": scalar[i], "obs/robot0_eef_pos": eef[i]})
        np.testing.assert_allclose(batch[i], one, rtol=1e-6, atol=1e-6)
    with pytest.raises(skip_cli.DataError, match="'obs/scalar' has shape \\(4,\\)"):
        policy.predict({"obs/scalar": scalar[:4], "obs/robot0_eef_pos": eef})
    # A column of a wider key: a 1-D array is one frame of that key, never B frames.
    ok("--labels", store, "--obs", "obs/robot0_eef_pos", "--obs", "obs/robot0_gripper_qpos[0]",
       "--out", tmp_path / "q", "--steps", 2, *TINY)  # fmt: skip
    policy = skip_cli.train.load_policy(tmp_path / "q")
    qpos = rng.normal(size=(5, 2))
    one = policy.predict({"obs/robot0_eef_pos": eef[:1], "obs/robot0_gripper_qpos": qpos[0]})
    assert one.shape[0] == 1
    np.testing.assert_allclose(
        one[0],
        policy.predict({"obs/robot0_eef_pos": eef[0], "obs/robot0_gripper_qpos": qpos[0]}),
        rtol=1e-6,
        atol=1e-6,
    )
    with pytest.raises(skip_cli.DataError, match="in a batch of 2 frames"):
        policy.predict({"obs/robot0_eef_pos": eef[:2], "obs/robot0_gripper_qpos": qpos[0]})


@pytest.mark.parametrize("name", ["robomimic", "umi_v3"])
def test_actions_alone_read_no_eef_or_gripper_in_batches_too(
    name: str, fx: dict[str, Path]
) -> None:
    """The batched reads of HDF5 and zarr honour read_eef and read_gripper as read does."""
    sel = KeySelection(read_eef=False, read_gripper=False)
    with open_source(fx[name]) as src:
        many = src.read_many([0, 1, 2], sel)
        block = src.read_block([0, 1, 2], sel)
        assert src.read(0).positions is not None  # the fixture has an eef array
        for i, sig in enumerate(many):
            one = src.read(i, sel)
            assert sig.positions is None and sig.gripper is None, sig.keys
            assert sig.keys == one.keys == {"actions": one.keys["actions"], "eef": None,
                                            "gripper": None}  # fmt: skip
            np.testing.assert_array_equal(sig.actions, one.actions)
        assert block is not None and block.positions is None and block.gripper is None


def test_labels_of_a_url_source_train(fx: dict[str, Path], tmp_path: Path) -> None:
    """Labels of a ``file://`` source read it back through the URL they recorded, or one
    given with --source (``Path`` folded ``file:///x`` into ``file:/x``: "gone")."""
    url = fx["pusht_v2"].resolve().as_uri()
    store = annotate(url, tmp_path / "url.labels.zarr")
    ok("--labels", store, "--out", tmp_path / "a", "--steps", 1, *TINY)
    ok("--labels", store, "--source", url, "--out", tmp_path / "b", "--steps", 1, *TINY)
    config = json.loads((tmp_path / "b" / "config.json").read_text())
    assert config["source"]["path"] == url
    refused("--labels", store, "--source", f"{url}-moved", "--out", tmp_path / "c", "--steps",
            1, *TINY, names=("is gone",))  # fmt: skip
    assert not (tmp_path / "c").exists()


def test_an_interrupt_while_the_old_policy_goes_leaves_the_new_one(
    fx: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """--overwrite removes the replaced folder once the new one is in place: a Ctrl-C then
    leaves the new policy complete, and the one line says so and where the old one is."""
    policy = tmp_path / "policy"
    ok("--labels", fx["rm_labels"], "--out", policy, "--steps", 1, *TINY)
    old_config = (policy / "config.json").read_text()
    interrupt_when_the_replaced_output_goes(monkeypatch)
    result = cli("--labels", fx["rm_labels"], "--out", policy, "--steps", 2, "--overwrite", *TINY)
    assert result.exit_code == 130, result.output
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"skip-train: interrupted; {policy} was written in full; ")
    (old,) = tmp_path.glob("policy.old-*")
    assert str(old) in line
    assert (old / "config.json").read_text() == old_config
    assert json.loads((policy / "config.json").read_text())["steps"] == 2
    skip_cli.train.load_policy(policy)
    assert not _partials(policy)


# -- the command ------------------------------------------------------------------------


def test_help_lists_every_option_and_imports_no_torch() -> None:
    result = ok("--help")
    for option in ("--labels", "--source", "--obs", "--horizon", "--dense", "--epochs", "--steps",
                   "--batch-size", "--lr", "--hidden", "--layers", "--loss", "--stride",
                   "--val-fraction", "--device", "--seed", "--strict", "--out"):  # fmt: skip
        assert option in result.stdout, option
    code = "import sys, skip_cli.commands.train; print('torch' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "False"
    proc = subprocess.run(
        [sys.executable, "-m", "skip_cli.commands.train", "--help"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert proc.returncode == 0 and "--labels" in proc.stdout


def test_without_torch_is_one_line_naming_the_extra(fx: dict[str, Path], tmp_path: Path) -> None:
    code = (
        "import sys\n"
        "sys.modules['torch'] = None\n"
        "from skip_cli.commands.train import main\n"
        "main()\n"
    )
    out = tmp_path / "p"
    args = ["--labels", str(fx["rm_labels"]), "--out", str(out), "--steps", "1"]
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=REPO
    )
    assert proc.returncode == 2, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("skip-train: error: torch is not installed") and ".[train]" in line
    assert not out.exists()


def test_json_summary(fx: dict[str, Path], tmp_path: Path) -> None:
    result = ok("--labels", fx["rm_labels"], "--out", tmp_path / "p", "--steps", 2, "--json",
                "--dense", "--stride", 2, "--horizon", 3, "--hidden", 8,
                "--device", "cpu")  # fmt: skip
    summary = json.loads(result.stdout)
    assert summary["mode"] == "subsample" and summary["stride"] == 2 and summary["horizon"] == 3
    assert summary["steps"] == 2 and summary["out"] == str(tmp_path / "p")


def test_validation_split_is_by_episodes() -> None:
    from skip_cli.train import split_episodes

    train_eps, val_eps = split_episodes(50, 0.1, seed=0)
    assert len(val_eps) == 5 and sorted(train_eps + val_eps) == list(range(50))
    assert split_episodes(50, 0.1, seed=0) == (train_eps, val_eps)
    assert split_episodes(50, 0.1, seed=1) != (train_eps, val_eps)
    assert split_episodes(4, 0.1, seed=0)[1] != [] and split_episodes(1, 0.5, seed=0) == ([0], [])
    assert split_episodes(4, 0.0, seed=0) == ([0, 1, 2, 3], [])


def test_an_input_is_never_the_output(fx: dict[str, Path], tmp_path: Path) -> None:
    """Not the labels, not their source, not a folder holding one: even with --overwrite."""
    source = shutil.copy(fx["robomimic"], tmp_path / "demos.hdf5")
    store = annotate(Path(source), tmp_path / "labels.zarr")
    before = {p: p.stat().st_mtime_ns for p in (Path(source), store / "zarr.json")}
    for out in (Path(source), store, tmp_path):
        refused("--labels", store, "--epochs", 1, *TINY, "--out", out, "--overwrite",
                names=(str(out), "must not be an input"))  # fmt: skip
        # Without --overwrite too: "the output exists; pass --overwrite" invited a flag that
        # is then refused (the recorded source was not known to be an input at first).
        refused("--labels", store, "--epochs", 1, *TINY, "--out", out,
                names=(str(out), "must not be an input"))  # fmt: skip
    moved = shutil.copy(source, tmp_path / "moved.hdf5")
    refused("--labels", store, "--source", moved, "--epochs", 1, *TINY, "--out", moved,
            "--overwrite", names=("must not be an input",))  # fmt: skip
    assert {p: p.stat().st_mtime_ns for p in before} == before


def _demos(path: Path, lengths: list[int]) -> Path:
    """A robomimic-layout HDF5 with episodes of ``lengths`` frames."""
    rng = np.random.default_rng(3)
    with h5py.File(path, "w") as f:
        for i, frames in enumerate(lengths):
            a = np.cumsum(rng.normal(scale=0.05, size=(frames, 7)), axis=0)
            f.create_dataset(f"data/demo_{i}/actions", data=a)
            f.create_dataset(f"data/demo_{i}/obs/robot0_eef_pos", data=a[:, :3])
    return path


def test_no_sample_in_the_training_split_says_why(tmp_path: Path) -> None:
    single = annotate(_demos(tmp_path / "single.hdf5", [1, 1, 1]), tmp_path / "single.zarr")
    refused("--labels", single, *TINY, "--epochs", 1, "--horizon", 2, "--out", tmp_path / "a",
            names=("single.zarr", "no training samples", "single frame"))  # fmt: skip
    short = annotate(_demos(tmp_path / "short.hdf5", [40, 50]), tmp_path / "short.zarr")
    args = ("--epochs", 1, "--horizon", 2, "--dense", "--stride", 1000, "--out", tmp_path / "b")
    refused("--labels", short, *TINY, *args, names=("--stride 1000", "more than 1000 frames"))


def test_validation_episodes_without_samples_train_without_validation(tmp_path: Path) -> None:
    from skip_cli.train import split_episodes

    store = annotate(_demos(tmp_path / "mixed.hdf5", [1, 100]), tmp_path / "mixed.zarr")
    seed = next(s for s in range(100) if split_episodes(2, 0.5, s)[1] == [0])
    out = tmp_path / "policy"
    result = ok("--labels", store, *TINY, "--steps", 3, "--horizon", 4, "--val-fraction", 0.5,
                "--seed", seed, "--out", out)  # fmt: skip
    assert "validation episodes (demo_0) hold no sample" in result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["val_samples"] == 0 and metrics["train_samples"] == 99
    assert all(e["val_loss"] is None for e in metrics["epochs"])
    # The held-out episode is still named: it was left out of training.
    config = json.loads((out / "config.json").read_text())
    assert config["val_episodes"] == ["demo_0"] and metrics["val_episodes"] == 1


def test_a_ctrl_c_while_torch_imports_is_said_as_any_other(
    fx: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first second of a run (importing torch) ended with exit 130 and no word."""
    import builtins

    real = builtins.__import__

    def interrupted(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "torch":
            raise KeyboardInterrupt
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", interrupted)
    out = tmp_path / "p"
    result = cli("--labels", fx["rm_labels"], "--out", out)
    monkeypatch.setattr(builtins, "__import__", real)
    assert result.exit_code == 130, result.output
    assert result.stderr == f"skip-train: interrupted; nothing was written to {out}\n"
    assert not out.exists()


def test_a_failed_write_leaves_no_folder_it_made(
    fx: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The folders made for ``--out`` stayed behind when the policy could not be put in
    place."""
    from skip_cli.train import loop

    def full(*args: object, **kwargs: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(loop, "_publish", full)
    out = tmp_path / "new" / "sub" / "policy"
    refused("--labels", fx["rm_labels"], "--out", out, "--steps", 1, *TINY,
            names=("cannot write the output", "No space left"))  # fmt: skip
    assert not (tmp_path / "new").exists()


def test_values_past_float32_are_one_line(tmp_path: Path) -> None:
    """Training runs in float32: an action of 1e39 became inf in the targets and the
    normaliser garbage, exit 0; an observation of 1e39 was called NaN or Inf."""
    src = _demos(tmp_path / "big.hdf5", [60, 60, 60])
    with h5py.File(src, "r+") as f:
        f["data/demo_1/obs/big"] = f["data/demo_1/obs/robot0_eef_pos"][...]
        f["data/demo_1/obs/big"][7, 2] = 1e39
        for name in ("demo_0", "demo_2"):
            f[f"data/{name}/obs/big"] = f[f"data/{name}/obs/robot0_eef_pos"][...]
    store = annotate(src, tmp_path / "big.zarr")
    refused("--labels", store, *TINY, "--obs", "obs/big", "--out", tmp_path / "a",
            names=("big.hdf5", "episode demo_1", "key obs/big", "observations hold 1e+39 at "
                   "frame 7, column 2, past the range of float32"))  # fmt: skip
    with h5py.File(src, "r+") as f:
        f["data/demo_2/actions"][10, 0] = -3e38 * 2
    store = annotate(src, tmp_path / "big2.zarr")
    refused("--labels", store, *TINY, "--obs", "obs/robot0_eef_pos", "--out", tmp_path / "b",
            names=("episode demo_2", "key actions", "actions hold -6e+38 at frame 10, "
                   "column 0, past the range of float32"))  # fmt: skip


def test_a_horizon_past_memory_is_one_line(
    fx: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """np.arange of the horizon raised first: a MemoryError or ValueError traceback; one
    that overcommit granted was filled for minutes before the OOM killer came."""
    for horizon in (10**10, 10**20):
        refused("--labels", fx["rm_labels"], *TINY, "--horizon", horizon, "--out",
                tmp_path / "h", names=(f"horizon {horizon} does not fit in memory",))  # fmt: skip
    import skip_cli._core

    # A machine of 1 GiB available: refused before anything of that size is made.
    monkeypatch.setattr(skip_cli._core, "available_memory", lambda: 2**30)
    refused("--labels", fx["rm_labels"], *TINY, "--horizon", 2**28, "--out", tmp_path / "h",
            names=("horizon 268435456 does not fit in memory", "2.0 GiB for its steps",
                   "1.0 GiB available"))  # fmt: skip
    refused("--labels", fx["rm_labels"], *TINY, "--horizon", 10**6, "--device", "cpu",
            "--out", tmp_path / "h", names=("the model does not fit in memory",
                                            "horizon 1000000", "1.0 GiB available"))  # fmt: skip
    assert not (tmp_path / "h").exists()
    # No batch holds more than the samples: a --batch-size past them is no reason to refuse.
    ok("--labels", fx["rm_labels"], *TINY, "--horizon", 1000, "--batch-size", 10**6,
       "--steps", 1, "--device", "cpu", "--out", tmp_path / "fits")  # fmt: skip


def test_a_default_observation_missing_later_is_not_called_an_obs_option(
    tmp_path: Path,
) -> None:
    src = _demos(tmp_path / "later.hdf5", [60, 60])
    with h5py.File(src, "r+") as f:
        del f["data/demo_1/obs/robot0_eef_pos"]
        f["data/demo_1/obs/other"] = f["data/demo_0/obs/robot0_eef_pos"][...]
    store = annotate(src, tmp_path / "later.zarr", "--eef", "actions[0:3]")
    line = refused("--labels", store, *TINY, "--out", tmp_path / "a",
                   names=("episode demo_1", "a default observation, found in the first "
                          "episode"))  # fmt: skip
    assert "--obs" not in line.split(": error: ")[1].split("(it holds")[0], line


def test_a_model_too_large_for_memory_is_one_line(fx: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "huge"
    refused("--labels", fx["rm_labels"], "--hidden", 10_000_000, "--layers", 2, "--device",
            "cpu", "--epochs", 1, "--out", out,
            names=("does not fit in memory", "--hidden 10000000"))  # fmt: skip
    assert not out.exists()


def test_damaged_labels_are_one_line(fx: dict[str, Path], tmp_path: Path) -> None:
    import zarr

    corrupt = Path(shutil.copytree(fx["rm_labels"], tmp_path / "corrupt.zarr"))
    (corrupt / "t_star" / "c" / "0").write_bytes(b"garbage" * 9)
    refused("--labels", corrupt, *TINY, "--epochs", 1, "--out", tmp_path / "a",
            names=("corrupt.zarr", "cannot read t_star"))  # fmt: skip
    beyond = Path(shutil.copytree(fx["rm_labels"], tmp_path / "beyond.zarr"))
    t_star = zarr.open_array(str(beyond / "t_star"), mode="r+")
    t_star[3] = 10**6
    refused("--labels", beyond, *TINY, "--epochs", 1, "--out", tmp_path / "b",
            names=("beyond.zarr", "t_star[3] = 1000000 lies outside"))  # fmt: skip
    # In range, but not the next segment's start: it trained on the wrong targets.
    shifted = Path(shutil.copytree(fx["rm_labels"], tmp_path / "shifted.zarr"))
    key = zarr.open_array(str(shifted / "key"), mode="r")[...]
    t_star = zarr.open_array(str(shifted / "t_star"), mode="r+")
    skip = int(np.flatnonzero(~key[:-2])[0])
    t_star[skip] = skip + 1 if t_star[skip] != skip + 1 else skip + 2
    refused("--labels", shifted, *TINY, "--epochs", 1, "--out", tmp_path / "c",
            names=("shifted.zarr", "t_star disagrees with the key mask"))  # fmt: skip
    short = Path(shutil.copytree(fx["rm_labels"], tmp_path / "short.zarr"))
    key = zarr.open_array(str(short / "key"), mode="r+")
    key.resize((key.shape[0] - 10,))
    refused("--labels", short, *TINY, "--epochs", 1, "--out", tmp_path / "c",
            names=("short.zarr", "damaged labels store", "key has shape"))  # fmt: skip


def test_a_sigterm_while_training_is_said_and_leaves_nothing(
    fx: dict[str, Path], tmp_path: Path
) -> None:
    """A batch scheduler ends a job with SIGTERM: it killed the run without a word
    (exit -15); it is now taken as a Ctrl-C, said as "terminated", exit 143."""
    import os
    import signal
    import time

    out = tmp_path / "policy"
    code = "from skip_cli.commands.train import main; main()"
    args = ["--labels", fx["rm_labels"], "--out", out, "--steps", 10**9, *TINY]
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *map(str, args)],
        cwd=REPO,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        # Training has begun once torch is loaded and the process has used a CPU second.
        while proc.poll() is None and time.monotonic() < deadline:
            stat = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
            used = (int(stat[11]) + int(stat[12])) / os.sysconf("SC_CLK_TCK")
            if used > 3 and "libtorch" in Path(f"/proc/{proc.pid}/maps").read_text():
                break
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()[1]
        os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 143, err
    assert err == f"skip-train: terminated; nothing was written to {out}\n"
    assert list(tmp_path.iterdir()) == []


def test_robomimic_default_observations_are_the_2d_float_arrays(tmp_path: Path) -> None:
    """SPEC section 7: the 2-D float arrays under ``obs/``; a 1-D array was taken too."""
    from skip_cli.train.dataset import default_obs

    src = tmp_path / "obs.hdf5"
    rng = np.random.default_rng(0)
    with h5py.File(src, "w") as f:
        demo = f.create_group("data/demo_0")
        demo["actions"] = rng.normal(size=(30, 4))
        demo["obs/eef"] = rng.normal(size=(30, 3))
        demo["obs/sub/nested"] = rng.normal(size=(30, 2)).astype(np.float32)
        demo["obs/time"] = rng.normal(size=30)
        demo["obs/image"] = rng.normal(size=(30, 4, 4))
        demo["obs/count"] = np.arange(30 * 2).reshape(30, 2)
    with open_source(src) as source:
        assert default_obs(source, 0) == ["obs/eef", "obs/sub/nested"]
    chosen = read_demonstrations(annotate(src, tmp_path / "l.zarr"), obs=["obs/time"])
    assert chosen.obs_keys == ("obs/time",) and chosen.obs_dim == 1  # named, it is taken
