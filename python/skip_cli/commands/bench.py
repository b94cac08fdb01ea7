"""``skip-bench``: Meta-World tasks with absolute targets, for checking SkiP on a CPU.

``skip-bench demos --task pick-place-v3 --demos 50 --out demos.hdf5`` writes scripted
demonstrations as a robomimic-layout HDF5 that ``skip-annotate`` reads with no flags
(``skip_cli.bench.demos`` says how they are made). ``skip-bench run`` comes next.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from skip_cli.bench.demos import DEFAULT_EXPERT_SPEED
from skip_cli.bench.env import MAX_INNER_STEPS, MAX_TRAVEL, TASKS, TOLERANCE, WrapperSettings
from skip_cli.commands import fail
from skip_cli.options import JsonOption, OverwriteOption, QuietOption

if TYPE_CHECKING:
    from skip_cli.bench.demos import DemoSet

COMMAND = "skip-bench"

main = typer.Typer(
    add_completion=False,
    context_settings={"help_option_names": ["-h", "--help"]},
    pretty_exceptions_enable=False,
    no_args_is_help=True,
    help="Meta-World tasks driven by absolute targets: scripted demonstrations (and, next, "
    "closed-loop comparisons of SkiP with dense behaviour cloning).",
)
"""The ``skip-bench`` console script (a Typer app with one subcommand per stage)."""


@main.callback()
def _group() -> None:
    """Keep ``demos`` a named subcommand while it is the only one."""


@main.command(help="Write scripted demonstrations of a task as a robomimic-layout HDF5.")
def demos(
    task: Annotated[
        str, typer.Option("--task", help=f"Meta-World task: {', '.join(sorted(TASKS))}.")
    ] = "pick-place-v3",
    count: Annotated[int, typer.Option("--demos", help="Successful demonstrations to write.")] = 50,
    expert_speed: Annotated[
        float,
        typer.Option(
            "--expert-speed",
            help="Speed of the demonstrations relative to the scripted expert, in (0, 1].",
        ),
    ] = DEFAULT_EXPERT_SPEED,
    seed: Annotated[
        int, typer.Option("--seed", help="First episode seed; demos use seed, seed + 1, ...")
    ] = 0,
    out: Annotated[Path, typer.Option("--out", "-o", help="Output HDF5 file.")] = Path(
        "demos.hdf5"
    ),
    tolerance: Annotated[
        float, typer.Option(help="Reach tolerance of an absolute target (m).")
    ] = TOLERANCE,
    max_travel: Annotated[
        float, typer.Option(help="Mocap travel per inner simulator step (m).")
    ] = MAX_TRAVEL,
    max_inner_steps: Annotated[
        int, typer.Option(help="Inner simulator steps one action may take.")
    ] = MAX_INNER_STEPS,
    overwrite: OverwriteOption = False,
    as_json: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    name = f"{COMMAND} demos"
    if task not in TASKS:
        fail(name, f"unknown task {task!r}; supported: {', '.join(sorted(TASKS))}")
    if count < 1:
        fail(name, f"--demos must be positive, got {count}")
    if not 0.0 < expert_speed <= 1.0:
        fail(name, f"--expert-speed must be in (0, 1], got {expert_speed}")
    if seed < 0:
        fail(name, f"--seed must be >= 0, got {seed}")
    if not (tolerance > 0 and max_travel > 0 and max_inner_steps >= 1):
        fail(name, "--tolerance and --max-travel must be positive, --max-inner-steps >= 1")
    if out.exists() and not overwrite:
        fail(name, f"{out} exists; pass --overwrite to replace it")
    if out.exists() and out.is_dir():
        fail(name, f"{out} is a directory")

    try:
        import h5py  # noqa: F401
        import metaworld  # noqa: F401
        import mujoco  # noqa: F401
    except ImportError as e:
        fail(
            name,
            f"{e.name or e} is not installed; install the extra: pip install 'skip-cli[bench]'",
        )

    from skip_cli.bench.demos import summarize, write_hdf5

    started = time.perf_counter()
    settings = WrapperSettings(
        tolerance=tolerance, max_travel=max_travel, max_inner_steps=max_inner_steps
    )
    try:
        demo_set = _generate(task, count, expert_speed, seed, settings, quiet=quiet or as_json)
        write_hdf5(demo_set, out, overwrite=overwrite)
    except RuntimeError as e:
        fail(name, str(e), code=1)
    except KeyboardInterrupt:
        print(f"{name}: interrupted; nothing written", file=sys.stderr)
        raise typer.Exit(130) from None
    seconds = time.perf_counter() - started
    summary: dict[str, Any] = {
        "out": str(out),
        "task": task,
        "expert_speed": expert_speed,
        "seeds": [d.seed for d in demo_set.demos],
        "failed_seeds": demo_set.failed_seeds,
        **summarize(demo_set),
        "seconds": round(seconds, 3),
    }
    if as_json:
        print(json.dumps(summary))
    elif not quiet:
        print(
            f"wrote {len(demo_set.demos)} demonstrations of {task} at expert speed "
            f"{expert_speed:g} to {out}: {summary['steps_mean']:.0f} steps each "
            f"({summary['steps_min']:.0f}-{summary['steps_max']:.0f}), "
            f"{summary['sim_steps_mean']:.0f} inner simulator steps, "
            f"{len(demo_set.failed_seeds)} failed seeds skipped, {seconds:.1f} s"
        )


def _generate(
    task: str, count: int, speed: float, seed: int, settings: WrapperSettings, *, quiet: bool
) -> DemoSet:
    """``generate_demos`` with a progress bar on stderr (unless ``quiet``)."""
    from skip_cli.bench.demos import generate_demos

    if quiet:
        return generate_demos(task, count, speed=speed, seed=seed, settings=settings)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    with Progress(
        TextColumn(f"{task} demos"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[failed]} failed"),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        job = bar.add_task("demos", total=count, failed=0)

        def progress(kept: int, tried: int) -> None:
            bar.update(job, completed=kept, failed=tried - kept)

        return generate_demos(
            task, count, speed=speed, seed=seed, settings=settings, progress=progress
        )


if __name__ == "__main__":
    main()
