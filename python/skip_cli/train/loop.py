"""The training loop behind ``skip-train``, for programmatic use as :func:`train`.

``train("labels.zarr", out="runs/skip", options=TrainOptions(steps=2000))`` reads the labels
and their source, splits the episodes into training and validation sets, fits an
:class:`~skip_cli.train.policy.MLPPolicy` with AdamW (cosine-decayed learning rate) on the
masked loss, and writes ``out/`` by rename from a folder of the run's own beside it
(``.out.<random>.partial/``; SPEC section 6):

- ``policy.pt``: see :mod:`skip_cli.train.policy`;
- ``metrics.json``: ``epochs`` (a list of ``{epoch, steps, samples, train_loss, val_loss,
  seconds}``, ``val_loss`` null without a validation set, ``seconds`` since the start),
  ``train_samples``, ``val_samples``, ``train_episodes``, ``val_episodes`` (counts), ``steps``,
  ``seconds``, ``samples_per_second``, ``final_train_loss``, ``final_val_loss``;
- ``config.json``: every option, resolved (horizon, mode, device, epochs and steps), the
  labels, the source, the observation and action keys, the episode split, and versions.

On CPU two runs with the same ``seed`` give bitwise-equal losses and weights.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import shutil
import time
import uuid
import warnings
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from skip_cli._paths import missing_folders, remove_empty
from skip_cli.exceptions import ParameterError, first_line, replay_warnings
from skip_cli.labels import (
    Labels,
    OutputError,
    check_output,
    put_in_place,
    strict_json,
    utc_now,
)
from skip_cli.labels import open as open_labels
from skip_cli.train.dataset import (
    Demonstrations,
    SkipChunkDataset,
    read_demonstrations,
    resolve_horizon,
    resolve_mode,
)
from skip_cli.train.policy import (
    LOSSES,
    POLICY_FILE,
    MLPPolicy,
    masked_loss,
    resolve_device,
    save_policy,
)

DEFAULT_EPOCHS = 100
"""Epochs when neither ``epochs`` nor ``steps`` is given."""
METRICS_FILE = "metrics.json"
CONFIG_FILE = "config.json"
EVAL_BATCH = 4096


LR_MAX = float(np.finfo(np.float32).max) * (1 - 0.9)
"""Above this learning rate AdamW's first step (lr over its bias correction, 1 - beta1 with
beta1 = 0.9) overflows float32: torch raised a RuntimeError there."""


@dataclass(frozen=True)
class TrainOptions:
    """The ``skip-train`` options other than the labels, source and output."""

    obs: tuple[str, ...] | None = None
    """Observation selectors; None takes SPEC section 7's defaults for the source's format."""
    horizon: int | str = "auto"
    """Chunk length H, or ``auto``: the labels' ``horizon`` attribute."""
    dense: bool = False
    """The dense baseline, ``t_star = t + 1``."""
    stride: int = 1
    """With ``dense``, K > 1 is the action-subsampling baseline (every K-th frame)."""
    epochs: int | None = None
    """Passes over the training samples (:data:`DEFAULT_EPOCHS` when ``steps`` is None too)."""
    steps: int | None = None
    """Optimiser steps instead of epochs (the last epoch may be partial)."""
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    hidden: int = 256
    layers: int = 3
    loss: str = "l2"
    val_fraction: float = 0.1
    """Share of the episodes held out for validation (at least one when > 0 and possible)."""
    device: str = "auto"
    seed: int = 0

    def check(self) -> None:
        """Raise :class:`ParameterError` for options out of range."""
        if self.epochs is not None and self.steps is not None:
            raise ParameterError("--epochs and --steps exclude each other: give one")
        for name, value, optional in (
            ("epochs", self.epochs, True),
            ("steps", self.steps, True),
            ("batch-size", self.batch_size, False),
            ("hidden", self.hidden, False),
            ("layers", self.layers, False),
            ("seed", self.seed, False),
        ):
            # Python's and NumPy's integers; not bool, nor a float of an integer value.
            if value is None and optional:
                continue
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise ParameterError(f"--{name} must be an integer, got {value!r}")
        for name, value in (
            ("epochs", self.epochs),
            ("steps", self.steps),
            ("batch-size", self.batch_size),
            ("hidden", self.hidden),
        ):
            if value is not None and value < 1:
                raise ParameterError(f"--{name} must be at least 1, got {value}")
        for name, real in (
            ("lr", self.lr),
            ("weight-decay", self.weight_decay),
            ("val-fraction", self.val_fraction),
        ):
            if isinstance(real, bool) or not isinstance(real, numbers.Real):
                # A string "1e-3" or None raised a TypeError.
                raise ParameterError(f"--{name} must be a number, got {real!r}")
        if isinstance(self.obs, str):
            raise ParameterError(
                f"obs is a sequence of selectors, not one string: give [{self.obs!r}]"
            )
        if not 0 <= self.seed < 2**63:
            # numpy's generators take no negative seed, torch's none past 2**63 - 1.
            raise ParameterError(f"--seed must lie in [0, 2**63), got {self.seed}")
        if self.layers < 0:
            raise ParameterError(f"--layers must be at least 0, got {self.layers}")
        if not (math.isfinite(self.lr) and 0 < self.lr < LR_MAX):
            raise ParameterError(
                f"--lr must be a positive number below {LR_MAX:.3g}, got {self.lr}"
            )
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ParameterError(f"weight decay must be >= 0, got {self.weight_decay}")
        if self.loss not in LOSSES:
            raise ParameterError(f"--loss must be one of {', '.join(LOSSES)}, got {self.loss!r}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ParameterError(f"--val-fraction must lie in [0, 1), got {self.val_fraction}")
        if self.obs is not None and not self.obs:
            raise ParameterError("--obs names no observations")
        resolve_mode(dense=self.dense, stride=self.stride)
        if not (isinstance(self.horizon, str) and self.horizon.strip().lower() == "auto"):
            # A number is checked now; auto needs the labels (see resolve_horizon).
            resolve_horizon(self.horizon, labels=Path("."), labels_horizon=1)


def split_episodes(count: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Training and validation episode positions: ``round(val_fraction * count)`` episodes
    (at least one when ``val_fraction`` > 0, never all), drawn with ``seed``."""
    if val_fraction <= 0 or count < 2:
        return list(range(count)), []
    n_val = min(count - 1, max(1, round(val_fraction * count)))
    order = np.random.default_rng(seed).permutation(count)
    val = sorted(int(i) for i in order[:n_val])
    held_out = set(val)
    return [i for i in range(count) if i not in held_out], val


@contextmanager
def _memory_is_a_parameter(opts: TrainOptions, horizon: int) -> Iterator[None]:
    """torch's allocation failure (a model or batch too large) as one ParameterError."""
    try:
        yield
    except (MemoryError, RuntimeError) as e:
        text = str(e)
        if not (isinstance(e, MemoryError) or "alloc" in text.lower() or "out of memory" in text):
            raise
        raise ParameterError(
            f"the model does not fit in memory (--hidden {opts.hidden}, --layers {opts.layers}, "
            f"horizon {horizon}, --batch-size {opts.batch_size}): {first_line(e)}"
        ) from None


def _check_fits(
    opts: TrainOptions, horizon: int, dims: int, device: torch.device, samples: int
) -> None:
    """A :class:`ParameterError` before the model is made where its output layer (weights,
    gradients and AdamW's two moments) and a batch's targets cannot fit in the memory
    available: the kernel would grant it (overcommit) and the OOM killer end the run later,
    after minutes of filling it."""
    from skip_cli._core import available_memory

    if device.type != "cpu":
        return  # torch refuses a CUDA allocation at once (_memory_is_a_parameter)
    free = available_memory()
    outputs = horizon * dims
    batch = min(opts.batch_size, max(samples, 1))  # no batch holds more than the samples
    need = 4 * (4 * (opts.hidden + 1) * outputs + 3 * batch * outputs)
    if free is not None and need > free:
        raise ParameterError(
            f"the model does not fit in memory (--hidden {opts.hidden}, --layers "
            f"{opts.layers}, horizon {horizon}, --batch-size {opts.batch_size}): its output "
            f"layer and a batch's targets need {need / 2**30:.1f} GiB, "
            f"{free / 2**30:.1f} GiB available"
        )


@contextmanager
def _seeded(seed: int, device: torch.device) -> Iterator[None]:
    """Seed torch's global generators for the run and restore the caller's state after."""
    devices = [device.index or 0] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=devices):
        torch.manual_seed(seed)
        yield


@torch.no_grad()
def evaluate(model: MLPPolicy, dataset: SkipChunkDataset, loss: str) -> float:
    """The masked loss averaged over every sample of ``dataset``."""
    was_training = model.training
    model.eval()
    total = torch.zeros((), dtype=torch.float64, device=dataset.device)
    for obs, target, mask in dataset.batches(EVAL_BATCH, shuffle=False):
        total += masked_loss(model(obs), target, mask, loss, reduction="sum").double()
    model.train(was_training)
    return float(total.item()) / len(dataset)


class _Bar:
    """A rich progress bar on stderr (only when asked: the command asks on a terminal)."""

    def __init__(self, enabled: bool, total: int, epochs: int) -> None:
        self._progress: Any = None
        if not enabled:
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeRemainingColumn,
        )

        self._progress = Progress(
            TextColumn("epoch {task.fields[epoch]}/{task.fields[epochs]}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("steps  loss {task.fields[loss]}  val {task.fields[val]}"),
            TimeRemainingColumn(),
            console=Console(stderr=True),
            transient=True,
        )
        self._progress.start()
        self._task = self._progress.add_task(
            "train", total=total, epoch=1, epochs=epochs, loss="-", val="-"
        )

    def update(self, **fields: Any) -> None:
        if self._progress is not None:
            self._progress.update(self._task, **fields)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()


def _is_policy_folder(path: Path) -> bool:
    """A folder skip-train wrote (it holds ``policy.pt``), or an empty one."""
    if not path.is_dir() or path.is_symlink():
        return False
    return (path / POLICY_FILE).is_file() or not any(path.iterdir())


_REPLACES = ("a policy folder (one holding policy.pt)", _is_policy_folder)


def _publish(
    partial: Path, out: Path, *, overwrite: bool, inputs: Sequence[str | os.PathLike[str]]
) -> None:
    """Rename the finished ``partial`` folder to ``out`` (an old one replaced)."""
    # Of the kind too: a user's folder put at the output while training went on was
    # replaced by --overwrite, though it holds no policy.
    check_output(out, overwrite=overwrite, inputs=inputs, replaces=_REPLACES)
    put_in_place(partial, out)


def train(
    labels: str | os.PathLike[str] | Labels | Demonstrations,
    *,
    out: str | os.PathLike[str] = "policy",
    source: str | os.PathLike[str] | None = None,
    options: TrainOptions | None = None,
    strict: bool = False,
    overwrite: bool = False,
    progress: bool = False,
) -> Path:
    """Train a policy on relabeled chunks and write ``out/`` (``policy.pt``,
    ``metrics.json``, ``config.json``); returns ``out``.

    ``labels`` is a labels store (path or opened), or :class:`Demonstrations` already read
    (then ``source`` and ``strict`` were applied when reading them). Bad input raises
    :class:`~skip_cli.SkipError` subclasses before anything is written; an existing ``out``
    is refused unless ``overwrite``.
    """
    opts = options or TrainOptions()
    opts.check()
    out_path = Path(out)
    given: list[str | os.PathLike[str]] = [] if source is None else [source]
    if isinstance(labels, Demonstrations | Labels):
        given.append(labels.labels if isinstance(labels, Demonstrations) else labels.path)
    else:
        given.append(labels)
    if source is None and not isinstance(labels, Demonstrations):
        # The source the labels record is an input too: an --out naming it is said to be an
        # input, not to exist (which invited an --overwrite that is then refused).
        if not isinstance(labels, Labels):
            labels = open_labels(labels)  # opened once: read_demonstrations reads it on
        recorded = labels.source
        if isinstance(recorded.get("path"), str) and recorded["path"]:
            given.append(recorded["path"])
    check_output(out_path, overwrite=overwrite, inputs=given)
    device = resolve_device(opts.device)
    # The source's warnings (a size that changed) wait until the inputs are accepted: a
    # refused run says one line.
    with warnings.catch_warnings(record=True) as held:
        warnings.simplefilter("always")
        if isinstance(labels, Demonstrations):
            demos = labels
        else:
            demos = read_demonstrations(labels, source, obs=opts.obs, strict=strict)
        read_path = str(demos.source.get("path") or "")
        inputs: list[str | os.PathLike[str]] = [demos.labels, *([read_path] if read_path else [])]
        # Once every input is known, so that an input given as the output is said as such.
        check_output(out_path, overwrite=overwrite, inputs=inputs, replaces=_REPLACES)
        _check_writable(out_path)
        train_eps, val_eps = split_episodes(len(demos), opts.val_fraction, opts.seed)
        train_ds = SkipChunkDataset(
            demos, horizon=opts.horizon, dense=opts.dense, stride=opts.stride, episodes=train_eps
        )
    replay_warnings(held)
    val_ds = (
        SkipChunkDataset(
            demos,
            horizon=train_ds.horizon,
            dense=opts.dense,
            stride=opts.stride,
            episodes=val_eps,
            normalizer=train_ds.normalizer,
            allow_empty=True,
        )
        if val_eps
        else None
    )
    if val_ds is not None and len(val_ds) == 0:
        # Validation episodes too short for a target: train without a validation loss.
        warnings.warn(
            f"the validation episodes ({', '.join(val_ds.episode_names)}) hold no sample; "
            "training without a validation loss",
            stacklevel=2,
        )
        val_ds = None
    train_ds.to(device)
    if val_ds is not None:
        val_ds.to(device)

    per_epoch = math.ceil(len(train_ds) / opts.batch_size)
    if opts.steps is not None:
        total_steps = opts.steps
        epochs = math.ceil(total_steps / per_epoch)
    else:
        epochs = opts.epochs if opts.epochs is not None else DEFAULT_EPOCHS
        total_steps = epochs * per_epoch

    history: list[dict[str, Any]] = []
    _check_fits(opts, train_ds.horizon, train_ds.action_dim, device, len(train_ds))
    with _seeded(opts.seed, device), _memory_is_a_parameter(opts, train_ds.horizon):
        model = MLPPolicy(
            train_ds.obs_dim,
            train_ds.action_dim,
            train_ds.horizon,
            hidden=opts.hidden,
            layers=opts.layers,
        ).to(device)
        optimizer = torch.optim.AdamW(
            model.parameters(), lr=opts.lr, weight_decay=opts.weight_decay
        )
        schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=total_steps)
        generator = torch.Generator().manual_seed(opts.seed)
        # The clock starts after the optimiser's first use of torch._dynamo (imported lazily).
        started = time.perf_counter()
        bar = _Bar(progress, total_steps, epochs)
        step = 0
        try:
            model.train()
            for epoch in range(1, epochs + 1):
                running = torch.zeros((), dtype=torch.float64, device=device)
                seen = 0
                for obs, target, mask in train_ds.batches(opts.batch_size, generator=generator):
                    if step == total_steps:
                        break
                    loss = masked_loss(model(obs), target, mask, opts.loss)
                    optimizer.zero_grad(set_to_none=True)
                    loss.backward()  # type: ignore[no-untyped-call]
                    optimizer.step()
                    schedule.step()
                    running += loss.detach().double() * obs.shape[0]
                    seen += int(obs.shape[0])
                    step += 1
                    if progress and step % 25 == 0:
                        bar.update(completed=step, loss=f"{running.item() / seen:.4f}")
                train_loss = float(running.item()) / max(seen, 1)
                val_loss = evaluate(model, val_ds, opts.loss) if val_ds is not None else None
                if not all(math.isfinite(x) for x in (train_loss, val_loss or 0.0)):
                    # No policy of NaN weights is written as if it had trained.
                    raise ParameterError(
                        f"training diverged: the loss is not finite after step {step} "
                        f"(epoch {epoch}); try a smaller --lr than {opts.lr:g}"
                    )
                history.append(
                    {
                        "epoch": epoch,
                        "steps": step,
                        "samples": seen,
                        "train_loss": train_loss,
                        "val_loss": val_loss,
                        "seconds": time.perf_counter() - started,
                    }
                )
                bar.update(
                    completed=step,
                    epoch=epoch,
                    loss=f"{train_loss:.4f}",
                    val="-" if val_loss is None else f"{val_loss:.4f}",
                )
        finally:
            bar.close()
    seconds = time.perf_counter() - started

    samples_seen = sum(int(e["samples"]) for e in history)
    metrics = {
        "epochs": history,
        "train_samples": len(train_ds),
        "val_samples": 0 if val_ds is None else len(val_ds),
        "train_episodes": len(train_eps),
        "val_episodes": len(val_eps),
        "steps": step,
        "seconds": seconds,
        "samples_per_second": samples_seen / seconds if seconds > 0 else 0.0,
        "final_train_loss": history[-1]["train_loss"] if history else None,
        "final_val_loss": history[-1]["val_loss"] if history else None,
    }
    from skip_cli import __version__

    tool = {"name": "skip-cli", "version": __version__}
    config = {
        **asdict(opts),
        "obs": list(demos.obs_keys),
        "obs_widths": list(demos.obs_widths),
        "action_key": demos.action_key,
        "horizon": train_ds.horizon,
        "horizon_option": str(opts.horizon),
        "mode": train_ds.mode,
        "epochs": epochs,
        "steps": total_steps,
        "optimizer": "AdamW",
        "schedule": "cosine",
        "device": str(device),
        "strict": strict,
        "labels": str(demos.labels),
        "labeler": demos.labeler,
        "source": demos.source,
        "train_episodes": train_ds.episode_names,
        "val_episodes": [demos.names[e] for e in val_eps],
        "tool": tool,
        "torch": torch.__version__,
        "created": utc_now(),
    }

    # A name of this run's own beside the output: a fixed ``<out>.partial`` was removed
    # first, whatever it was (another run's, a user's folder, this run's own input).
    partial = out_path.with_name(f".{out_path.name}.{uuid.uuid4().hex[:8]}.partial")
    made = missing_folders(out_path.parent)
    try:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        partial.mkdir()
        save_policy(
            partial / POLICY_FILE,
            model,
            train_ds.normalizer,
            mode=train_ds.mode,
            stride=train_ds.stride,
            obs_keys=list(demos.obs_keys),
            obs_widths=list(demos.obs_widths),
            action_key=demos.action_key,
            loss=opts.loss,
            labels=str(demos.labels),
            labeler=demos.labeler,
            source=strict_json(demos.source),
            tool=tool,
        )
        for name, value in ((METRICS_FILE, metrics), (CONFIG_FILE, config)):
            (partial / name).write_text(json.dumps(strict_json(value), indent=2) + "\n")
        _publish(partial, out_path, overwrite=overwrite, inputs=inputs)
    except OSError as e:
        shutil.rmtree(partial, ignore_errors=True)
        remove_empty(made)
        raise OutputError(f"{out_path}: cannot write the output: {e}") from None
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        remove_empty(made)
        raise
    return out_path


def _check_writable(out: Path) -> None:
    """An :class:`OutputError` before training where the policy folder could not be made
    (it was found only after the last step): a folder is made and removed in the nearest
    existing folder above ``out``, which is left as it was."""
    import tempfile

    above = out.absolute().parent
    while not above.exists() and above != above.parent:
        if above.is_symlink():  # a link to nothing: no folder can be made through it
            raise OutputError(f"{out}: cannot write the output: {above} is a broken link")
        above = above.parent
    if not above.is_dir():
        raise OutputError(f"{out}: cannot write the output: {above} is not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".skip-train-probe-", dir=above))
    except OSError as e:
        raise OutputError(f"{out}: cannot write the output: {e.strerror or e}") from None


__all__ = [
    "CONFIG_FILE",
    "DEFAULT_EPOCHS",
    "METRICS_FILE",
    "TrainOptions",
    "evaluate",
    "split_episodes",
    "train",
]
