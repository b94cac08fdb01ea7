"""``skip-train --labels labels.zarr``: behaviour cloning on SkiP's relabeled chunks.

torch is imported inside the command only, so ``skip-train --help`` is instant.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path
from typing import Annotated, Any

import typer

from skip_cli._interrupt import sigterm_as_sigint, stopped
from skip_cli.commands import fail, new_app, on_terminal, summary_table
from skip_cli.options import JsonOption, OverwriteOption, QuietOption

COMMAND = "skip-train"

app = new_app(COMMAND)


@app.command(
    help="Train a behaviour-cloning policy on the relabeled chunks of a labels store "
    "(SkiP targets; --dense for the dense baseline, --dense --stride K for subsampling)."
)
def train(
    labels: Annotated[
        Path, typer.Option("--labels", help="The labels store skip-annotate wrote.")
    ] = Path("labels.zarr"),
    source: Annotated[
        str | None,
        typer.Option(
            "--source",
            help="The dataset, where it is not at the path the labels recorded.",
            show_default=False,
        ),
    ] = None,
    obs: Annotated[
        list[str] | None,
        typer.Option(
            "--obs",
            help="Observation selector, repeatable (e.g. --obs obs/robot0_eef_pos). "
            "[default: the format's low-dim observations]",
            show_default=False,
        ),
    ] = None,
    horizon: Annotated[
        str, typer.Option("--horizon", help="Chunk length H, or auto: the labels' horizon.")
    ] = "auto",
    dense: Annotated[
        bool, typer.Option("--dense", help="The dense baseline: t_star = t + 1.")
    ] = False,
    epochs: Annotated[
        int | None,
        typer.Option(
            "--epochs",
            help="Passes over the training samples (100 where neither --epochs nor --steps "
            "is given).",
            show_default=False,
        ),
    ] = None,
    steps: Annotated[
        int | None,
        typer.Option("--steps", help="Optimiser steps, instead of --epochs.", show_default=False),
    ] = None,
    batch_size: Annotated[int, typer.Option("--batch-size", help="Samples per step.")] = 256,
    lr: Annotated[float, typer.Option("--lr", help="AdamW learning rate (cosine decay).")] = 1e-3,
    hidden: Annotated[int, typer.Option("--hidden", help="Width of the MLP's layers.")] = 256,
    layers: Annotated[int, typer.Option("--layers", help="Hidden layers of the MLP.")] = 3,
    loss: Annotated[str, typer.Option("--loss", help="Per-step loss: l1 or l2.")] = "l2",
    stride: Annotated[
        int,
        typer.Option(
            "--stride",
            help="With --dense: train on every K-th frame, targets K frames apart "
            "(the action-subsampling baseline).",
        ),
    ] = 1,
    val_fraction: Annotated[
        float, typer.Option("--val-fraction", help="Share of episodes held out for validation.")
    ] = 0.1,
    device: Annotated[str, typer.Option("--device", help="auto, cpu or cuda.")] = "auto",
    seed: Annotated[int, typer.Option("--seed", help="Seed of the split, init and order.")] = 0,
    strict: Annotated[
        bool,
        typer.Option("--strict", help="Recompute the source's SHA-256; a mismatch is an error."),
    ] = False,
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Output folder (policy.pt, metrics.json, ...).")
    ] = Path("policy"),
    overwrite: OverwriteOption = False,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    from skip_cli.exceptions import SkipError, first_line, install_hint

    try:
        import torch  # noqa: F401
    except ImportError as e:
        if isinstance(e, ModuleNotFoundError) and e.name == "torch":
            fail(COMMAND, f"torch is not installed; install the extra: {install_hint('train')}")
        fail(COMMAND, f"torch does not import: {first_line(e)}")
    except KeyboardInterrupt:  # a second of importing torch: said as any other Ctrl-C
        stopped(COMMAND, f"nothing was written to {out}")
    try:
        summary = run_train(
            labels=labels,
            source=source,
            out=out,
            strict=strict,
            overwrite=overwrite,
            progress=not quiet and on_terminal(),
            options={
                "obs": None if not obs else tuple(obs),
                "horizon": horizon,
                "dense": dense,
                "stride": stride,
                "epochs": epochs,
                "steps": steps,
                "batch_size": batch_size,
                "lr": lr,
                "hidden": hidden,
                "layers": layers,
                "loss": loss,
                "val_fraction": val_fraction,
                "device": device,
                "seed": seed,
            },
        )
    except SkipError as e:
        fail(COMMAND, str(e))
    except OSError as e:
        fail(COMMAND, f"{e.filename or ''}: {e.strerror or e}".lstrip(": "))
    except KeyboardInterrupt as e:
        from skip_cli._interrupt import InterruptedAfterWriting

        if isinstance(e, InterruptedAfterWriting):
            left = f"{out} was written in full"
            if e.leftover is not None:
                left += f"; the folder it replaced may be left in {e.leftover}"
        else:
            left = f"nothing was written to {out}"
        stopped(COMMAND, left)
    if json_:
        print(json.dumps(summary))
    elif not quiet:
        print_summary(summary)


def run_train(
    *,
    labels: Path,
    source: str | None,
    out: Path,
    strict: bool,
    overwrite: bool,
    progress: bool,
    options: dict[str, Any],
) -> dict[str, Any]:
    """The whole command: train, then summarise what was written."""
    from skip_cli.train import SourceChangedWarning, TrainOptions
    from skip_cli.train import train as train_policy
    from skip_cli.train.loop import CONFIG_FILE, METRICS_FILE

    def show(message: Any, category: Any, *args: Any, **kwargs: Any) -> None:
        print(f"{COMMAND}: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.simplefilter("always", SourceChangedWarning)
        warnings.showwarning = show
        written = train_policy(
            labels,
            out=out,
            source=source,
            options=TrainOptions(**options),
            strict=strict,
            overwrite=overwrite,
            progress=progress,
        )
    metrics = json.loads((written / METRICS_FILE).read_text())
    config = json.loads((written / CONFIG_FILE).read_text())
    return {
        "out": str(written),
        "mode": config["mode"],
        "horizon": config["horizon"],
        "stride": config["stride"],
        "obs": config["obs"],
        "device": config["device"],
        "train_episodes": metrics["train_episodes"],
        "val_episodes": metrics["val_episodes"],
        "train_samples": metrics["train_samples"],
        "val_samples": metrics["val_samples"],
        "epochs": len(metrics["epochs"]),
        "steps": metrics["steps"],
        "final_train_loss": metrics["final_train_loss"],
        "final_val_loss": metrics["final_val_loss"],
        "seconds": metrics["seconds"],
    }


def print_summary(summary: dict[str, Any]) -> None:
    """The summary table on stdout."""

    def loss(value: float | None) -> str:
        return "-" if value is None else f"{value:.5f}"

    mode = summary["mode"]
    if summary["stride"] > 1:
        mode += f" (stride {summary['stride']})"
    rows = [
        ("mode", mode),
        ("horizon", str(summary["horizon"])),
        ("observations", ", ".join(summary["obs"])),
        ("episodes train / val", f"{summary['train_episodes']} / {summary['val_episodes']}"),
        ("samples train / val", f"{summary['train_samples']:,} / {summary['val_samples']:,}"),
        ("epochs", str(summary["epochs"])),
        ("steps", f"{summary['steps']:,}"),
        ("train loss", loss(summary["final_train_loss"])),
        ("val loss", loss(summary["final_val_loss"])),
        ("device", summary["device"]),
        ("seconds", f"{summary['seconds']:.2f}"),
    ]
    summary_table(f"{COMMAND}: {summary['out']}", rows)


def main() -> None:
    """The ``skip-train`` console script."""
    sigterm_as_sigint()
    app()


if __name__ == "__main__":
    main()
