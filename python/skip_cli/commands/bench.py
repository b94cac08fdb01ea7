"""``skip-bench``: Meta-World tasks with absolute targets, for checking SkiP on a CPU.

``skip-bench demos --task pick-place-v3 --demos 50 --out demos.hdf5`` writes scripted
demonstrations as a robomimic-layout HDF5 that ``skip-annotate`` reads with no flags
(``skip_cli.bench.demos`` says how they are made). ``skip-bench run --tasks pick-place-v3
--seeds 3 --episodes 100 --out DIR`` compares SkiP with dense behaviour cloning, keyframe-only
labels and action subsampling closed loop and writes ``DIR/results.json``, ``DIR/results.md``
and ``DIR/sr_steps.png`` (``skip_cli.bench.run`` says how).
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from skip_cli._interrupt import sigterm_as_sigint, stopped
from skip_cli._paths import missing_folders, remove_empty
from skip_cli.bench.demos import DEFAULT_EXPERT_SPEED, MAX_SEED, MIN_EXPERT_SPEED
from skip_cli.bench.env import MAX_INNER_STEPS, MAX_TRAVEL, TASKS, TOLERANCE, WrapperSettings
from skip_cli.bench.run import (
    CONFIG_FILE,
    CONFIG_FORMAT,
    DEFAULT_BATCH,
    DEFAULT_HIDDEN,
    DEFAULT_LAYERS,
    DEFAULT_LR,
    DEFAULT_STEPS,
    LIMIT_FACTOR,
)
from skip_cli.commands import fail, new_app, on_terminal
from skip_cli.exceptions import install_hint
from skip_cli.options import JsonOption, OverwriteOption, QuietOption

if TYPE_CHECKING:
    from skip_cli.bench.demos import DemoSet

COMMAND = "skip-bench"

main = new_app(
    COMMAND,
    no_args_is_help=True,
    help="Meta-World tasks driven by absolute targets: scripted demonstrations, and closed-loop "
    "comparisons of SkiP with dense behaviour cloning.",
)
"""The ``skip-bench`` app, one subcommand per stage (the console script is :func:`entry`)."""


@main.callback()
def _group() -> None:
    """One subcommand per stage: ``demos`` and ``run``."""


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
            help="Speed of the demonstrations relative to the scripted expert, in "
            f"[{MIN_EXPERT_SPEED:g}, 1].",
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
    if not MIN_EXPERT_SPEED <= expert_speed <= 1.0:
        fail(name, f"--expert-speed must be in [{MIN_EXPERT_SPEED:g}, 1], got {expert_speed}")
    if not 0 <= seed <= MAX_SEED - count:
        fail(name, f"--seed must be in [0, {MAX_SEED - count}] for {count} demos, got {seed}")
    finite = math.isfinite(tolerance) and math.isfinite(max_travel)
    if not (finite and tolerance > 0 and max_travel > 0 and max_inner_steps >= 1):
        fail(
            name,
            "--tolerance and --max-travel must be positive and finite, --max-inner-steps >= 1",
        )
    if out.is_dir():
        fail(name, f"{out} is a directory, not a demonstrations file")
    if out.is_symlink() and not out.exists():
        fail(name, f"{out} is a link to nothing ({os.readlink(out)}): remove it or choose another")
    if out.exists() and not overwrite:
        fail(name, f"{out} exists; pass --overwrite to replace it")
    if out.exists() and not is_demo_file(out):
        fail(
            name,
            f"{out}: exists and is not a skip-bench demonstrations file; --overwrite replaces "
            "only that (remove it yourself if it should go)",
        )
    # Before the demonstrations are generated: a place nothing can be written is one line.
    made = missing_folders(out.parent)
    problem = _unwritable(out.parent)
    if problem is not None:
        remove_empty(made)
        fail(name, f"cannot write {out}: {problem}")

    try:
        import h5py  # noqa: F401
        import metaworld  # noqa: F401
        import mujoco  # noqa: F401
    except ImportError as e:
        fail(
            name,
            f"{e.name or e} is not installed; install the extra: {install_hint('bench')}",
        )
    except KeyboardInterrupt:  # while the simulator imports: said as any other Ctrl-C
        remove_empty(made)
        stopped(name, "nothing written")

    from skip_cli.bench.demos import summarize, write_hdf5

    started = time.perf_counter()
    settings = WrapperSettings(
        tolerance=tolerance, max_travel=max_travel, max_inner_steps=max_inner_steps
    )
    try:
        demo_set = _generate(task, count, expert_speed, seed, settings, quiet=quiet or as_json)
        write_hdf5(demo_set, out, overwrite=overwrite, replaces=is_demo_file)
    except OSError as e:
        remove_empty(made)
        fail(name, f"cannot write {out}: {e.strerror or e}")
    except RuntimeError as e:
        remove_empty(made)
        fail(name, str(e), code=1)
    except KeyboardInterrupt:
        remove_empty(made)  # "nothing written": the folders made for the file go too
        stopped(name, "nothing written")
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


@main.command(
    help="Compare SkiP with dense BC, keyframe-only labels and action subsampling, closed loop: "
    "per task and seed, demonstrations, skip-annotate, skip-train for each method, rollouts. "
    "Writes DIR/results.json (resumable), DIR/results.md and DIR/sr_steps.png. The default run "
    "(one task, 3 seeds, 100 episodes) took 9 minutes on a shared 2-core CPU."
)
def run(
    tasks: Annotated[
        str,
        typer.Option("--tasks", help=f"Comma-separated tasks: {', '.join(sorted(TASKS))}."),
    ] = "pick-place-v3",
    count: Annotated[int, typer.Option("--demos", help="Demonstrations per task and seed.")] = 50,
    expert_speed: Annotated[
        float,
        typer.Option(
            "--expert-speed", help=f"Speed of the demonstrations, in [{MIN_EXPERT_SPEED:g}, 1]."
        ),
    ] = DEFAULT_EXPERT_SPEED,
    seeds: Annotated[
        int, typer.Option("--seeds", help="Seeds (demonstrations, training, evaluation).")
    ] = 3,
    episodes: Annotated[
        int, typer.Option("--episodes", help="Evaluation episodes per task, seed and method.")
    ] = 100,
    out: Annotated[Path, typer.Option("--out", "-o", help="Output folder.")] = Path(
        "skip-bench-results"
    ),
    steps: Annotated[
        int, typer.Option("--steps", help="Optimiser steps per policy (every method).")
    ] = DEFAULT_STEPS,
    batch_size: Annotated[int, typer.Option(help="Training batch size.")] = DEFAULT_BATCH,
    hidden: Annotated[int, typer.Option(help="MLP hidden width.")] = DEFAULT_HIDDEN,
    layers: Annotated[int, typer.Option(help="MLP hidden layers.")] = DEFAULT_LAYERS,
    lr: Annotated[float, typer.Option(help="AdamW learning rate.")] = DEFAULT_LR,
    stride: Annotated[
        int | None,
        typer.Option(
            "--stride",
            help="K of the subsample baseline; default: the demonstration frames per "
            "executed action of SkiP's chunks (msk labels, executed whole), rounded (at least "
            "2).",
            show_default=False,
        ),
    ] = None,
    limit_factor: Annotated[
        float, typer.Option(help="Step limit: this times the longest demonstration.")
    ] = LIMIT_FACTOR,
    device: Annotated[str, typer.Option(help="Training device: auto, cpu or cuda.")] = "auto",
    threads: Annotated[int, typer.Option(help="torch CPU threads while training.")] = 1,
    overwrite: Annotated[
        bool,
        typer.Option("--overwrite", help="Discard the results already in DIR and start over."),
    ] = False,
    as_json: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    name = f"{COMMAND} run"
    from skip_cli.bench.run import BenchConfig

    config = BenchConfig(
        tasks=tuple(t.strip() for t in tasks.split(",") if t.strip()),
        demos=count,
        expert_speed=expert_speed,
        seeds=seeds,
        episodes=episodes,
        steps=steps,
        batch_size=batch_size,
        hidden=hidden,
        layers=layers,
        lr=lr,
        stride=stride,
        limit_factor=limit_factor,
        device=device,
        threads=threads,
    )
    try:
        config.check()
    except ValueError as e:
        fail(name, str(e))
    if out.exists() and not out.is_dir():
        fail(name, f"{out} exists and is not a folder")
    try:
        import h5py  # noqa: F401
        import metaworld  # noqa: F401
        import mujoco  # noqa: F401
        import torch  # noqa: F401
    except ImportError as e:
        fail(
            name,
            f"{e.name or e} is not installed; install the extras: {install_hint('bench,train')}",
        )
    from skip_cli.train.policy import resolve_device

    try:
        resolve_device(device)  # cuda without CUDA: before the folder is made
    except ValueError as e:
        fail(name, str(e))
    existed = out.exists()
    problem = _unwritable(out)
    if problem is not None:
        fail(name, f"cannot write {out}: {problem}")
    from skip_cli.bench.run import ConfigMismatchError, run_bench
    from skip_cli.exceptions import SkipError

    _hold(out, name)  # before --overwrite removes anything: another run's folder stays
    if overwrite and out.is_dir() and any(out.iterdir()):
        if not is_run_folder(out):
            # Only a folder skip-bench wrote: any other run.json is someone else's.
            fail(
                name,
                f"{out} holds no {CONFIG_FILE} of format {CONFIG_FORMAT}: not a skip-bench "
                "run folder to overwrite",
            )
        import shutil

        shutil.rmtree(out)
    _hold(out, name)  # the folder made anew
    started = time.perf_counter()
    show = not quiet and not as_json and on_terminal()
    try:
        rows = _run_with_display(config, out) if show else run_bench(config, out)
    except ConfigMismatchError as e:
        fail(name, str(e))
    except (SkipError, ValueError) as e:
        if not existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # made by the check above; the run left nothing in it
        fail(name, str(e))
    except RuntimeError as e:
        fail(name, str(e), code=1)
    except KeyboardInterrupt:
        kept = (
            f"finished rows are in {out / 'results.json'}"
            if (out / "results.json").is_file()
            else "no row was finished yet"
        )
        stopped(name, f"{kept}, run again to resume")
    seconds = time.perf_counter() - started
    summary = {
        "out": str(out),
        "rows": len(rows),
        "results": str(out / "results.json"),
        "table": str(out / "results.md"),
        "plot": str(out / "sr_steps.png"),
        "seconds": round(seconds, 1),
    }
    if as_json:
        print(json.dumps(summary))
    elif not quiet:
        print((out / "results.md").read_text(encoding="utf-8"))
        print(f"{len(rows)} rows in {out}/results.json; {seconds:.0f} s")


def _hold(out: Path, name: str) -> None:
    """Lock the run folder ``out`` (made where missing) until the process ends: two runs
    into one folder wrote one results.json, and the second died on the first's
    demonstrations with a traceback."""
    from skip_cli.labels import OutputError, lock_folder, unlock_folder

    # A process runs one command at a time: the lock of an earlier run in it (a test's, a
    # notebook's) or of the folder --overwrite just removed is let go first.
    while _HELD:
        unlock_folder(_HELD.pop())
    out.mkdir(parents=True, exist_ok=True)
    try:
        _HELD.append(lock_folder(out))
    except OutputError:
        fail(name, f"{out}: another skip-bench run is writing it; wait for it to end")


_HELD: list[int | None] = []
"""The run folder's lock, held until the process ends or runs another command."""


def is_run_folder(folder: Path) -> bool:
    """True for a folder whose ``run.json`` skip-bench wrote: what ``--overwrite`` may
    remove."""
    try:
        stored = json.loads((folder / CONFIG_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(stored, dict) and stored.get("format") == CONFIG_FORMAT


def is_demo_file(path: Path) -> bool:
    """True for an HDF5 file that ``skip-bench demos`` wrote (its ``data`` group's
    ``env_args`` say ``metaworld-absolute``): what ``--overwrite`` may replace; a dataset
    of anything else, robomimic's included, is never overwritten."""
    try:
        with path.open("rb") as f:
            if f.read(8) != b"\x89HDF\r\n\x1a\n":
                return False
        import h5py

        with h5py.File(path, "r") as h5:
            data = h5.get("data")
            env_args = data.attrs.get("env_args") if isinstance(data, h5py.Group) else None
            record = json.loads(env_args) if isinstance(env_args, str | bytes) else None
    except (OSError, ValueError, RuntimeError, ImportError):
        return False
    return isinstance(record, dict) and record.get("type") == "metaworld-absolute"


def _unwritable(folder: Path) -> str | None:
    """Why nothing can be written in ``folder`` (made where missing), or None: checked by
    making the folder and a file in it, as the command will."""
    if folder.exists() and not folder.is_dir():
        return f"{folder} is not a folder"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".skip-bench-probe-{os.getpid()}"
        probe.touch()
        probe.unlink()
    except OSError as e:
        return e.strerror or str(e)
    return None


def _run_with_display(config: Any, out: Path) -> list[dict[str, Any]]:
    """``run_bench`` with a live display of stage, task, seed and method on stderr."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from skip_cli.bench.run import METHODS, RESULTS_FILE, read_rows, row_key, run_bench

    keys = {(t, s, m) for t in config.tasks for s in range(config.seeds) for m in METHODS}
    already = len(keys & {row_key(r) for r in read_rows(out / RESULTS_FILE)})
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        overall = bar.add_task("rows", total=len(keys), completed=already)
        episodes = bar.add_task("  episodes", total=config.episodes, visible=False)

        def progress(stage: str, task: str, seed: int, method: str) -> None:
            where = f"{task} seed {seed}" + (f" {method}" if method else "")
            bar.update(overall, description=f"{stage:8} {where}")
            bar.update(episodes, completed=0, visible=stage == "rollout")

        def on_episode(done: int, count: int) -> None:
            bar.update(episodes, completed=done, total=count)
            if done == count:
                bar.advance(overall)

        return run_bench(config, out, progress=progress, on_episode=on_episode)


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


def entry() -> None:
    """The ``skip-bench`` console script: :data:`main` with SIGTERM taken as a Ctrl-C (not
    set by the app itself, which tests and users may call in their own process)."""
    sigterm_as_sigint()
    main()


if __name__ == "__main__":
    entry()
