"""``skip-annotate SOURCE``: label a dataset's key segments into labels.zarr (SPEC sections 2-7)."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import os
import re
import shutil
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from skip_cli._interrupt import sigterm_as_sigint, stopped
from skip_cli.commands import PacifyFlushWrapper, fail, new_app, on_terminal, summary_table
from skip_cli.options import (
    ActionsOption,
    DimsOption,
    EefOption,
    EpisodesOption,
    ExternalOption,
    FilterKeyOption,
    GripperOption,
    JsonOption,
    OverwriteOption,
    QuietOption,
    WorkersOption,
)

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Sequence

    from skip_cli.annotate_job import EpisodeResult, Job, Results, Task
    from skip_cli.labels import LabelsWriter
    from skip_cli.sources.base import Source

COMMAND = "skip-annotate"

app = new_app(COMMAND)

ResumeOption = Annotated[
    bool,
    typer.Option(
        "--resume",
        help="Continue the interrupted run left in <out>.partial (same source and parameters).",
    ),
]
SchedulerOption = Annotated[
    str | None,
    typer.Option(
        "--scheduler",
        help="Run on a Dask distributed cluster: a scheduler address, or local:N to start "
        "a local cluster of N workers (needs the cluster extra).",
        show_default=False,
    ),
]


@dataclass(frozen=True)
class Options:
    """The command line, parsed."""

    source: str
    out: Path
    params: dict[str, Any]
    actions: str | None
    eef: str | None
    gripper: str | None
    dims: str | None
    external: str | None
    filter_key: str | None
    episodes: str | None
    workers: int | None
    overwrite: bool
    json: bool
    quiet: bool
    resume: bool = False
    scheduler: str | None = None


@app.command(help="Find the key segments of a dataset's episodes and write labels.zarr.")
def annotate(
    source: Annotated[
        str,
        typer.Argument(
            help="Dataset: robomimic/robosuite/Isaac Lab HDF5, an ACT folder, a zarr store "
            "(folder or .zarr.zip), a LeRobot folder, or ROS 2 MCAP (a file or a folder); "
            "a zarr store or a LeRobot folder may be an fsspec URL.",
            show_default=False,
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output labels store.")] = Path(
        "labels.zarr"
    ),
    window: Annotated[int, typer.Option(help="DCT window size W (2 or more).")] = 16,
    q: Annotated[float, typer.Option("--q", help="Quantile of the spectral threshold.")] = 0.75,
    min_len: Annotated[int, typer.Option(help="Shortest spectral run kept, in frames.")] = 3,
    bend_cutoff: Annotated[float, typer.Option(help="Floor of the bend threshold.")] = 0.30,
    bend_q: Annotated[float, typer.Option(help="Quantile of the bend threshold.")] = 0.90,
    bend_expand: Annotated[int, typer.Option(help="Frames each bend positive is dilated by.")] = 2,
    keyframe_radius: Annotated[int, typer.Option(help="Frames each keyframe is dilated by.")] = 5,
    exclude_head: Annotated[
        float, typer.Option(help="Leading fraction of each episode never key.")
    ] = 0.20,
    stop_frac: Annotated[
        float, typer.Option(help="Speed fraction of the median that counts as a stop.")
    ] = 0.1,
    no_bend: Annotated[bool, typer.Option("--no-bend", help="Drop the bend term.")] = False,
    no_keyframes: Annotated[
        bool, typer.Option("--no-keyframes", help="Drop the keyframe term.")
    ] = False,
    labeler: Annotated[
        str,
        typer.Option(help="msk, keyframes, velocity, low-velocity, random-stride or external."),
    ] = "msk",
    external: ExternalOption = None,
    actions: ActionsOption = None,
    eef: EefOption = None,
    gripper: GripperOption = None,
    dims: DimsOption = None,
    filter_key: FilterKeyOption = None,
    episodes: EpisodesOption = None,
    workers: WorkersOption = None,
    overwrite: OverwriteOption = False,
    resume: ResumeOption = False,
    scheduler: SchedulerOption = None,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    opts = Options(
        source=source,
        out=out,
        params={
            "window": window,
            "q": q,
            "min_len": min_len,
            "bend_cutoff": bend_cutoff,
            "bend_q": bend_q,
            "bend_expand": bend_expand,
            "keyframe_radius": keyframe_radius,
            "exclude_head": exclude_head,
            "stop_frac": stop_frac,
            "use_bend": not no_bend,
            "use_keyframes": not no_keyframes,
            "labeler": labeler,
        },
        actions=actions,
        eef=eef,
        gripper=gripper,
        dims=dims,
        external=None if external is None else str(external),
        filter_key=filter_key,
        episodes=episodes,
        workers=workers,
        overwrite=overwrite,
        json=json_,
        quiet=quiet,
        resume=resume,
        scheduler=scheduler,
    )
    from skip_cli.annotate_job import WorkerError
    from skip_cli.exceptions import SkipError

    try:
        summary = run_annotate(opts)
    except WorkerError as e:
        fail(COMMAND, f"{e}{_kept_for_resume(opts)}", code=1)
    except SkipError as e:
        fail(COMMAND, str(e))
    except OSError as e:
        # A write that fails (a full disk) names no file: the output is what was written.
        where = e.filename or opts.out
        fail(COMMAND, f"{where}: {e.strerror or e}{_kept_for_resume(opts)}")
    except KeyboardInterrupt as e:
        from skip_cli._interrupt import InterruptedAfterWriting
        from skip_cli.labels import (
            OutputError,
            check_not_in_use,
            kept_episodes,
            partial_path,
            read_manifest,
        )

        try:
            check_not_in_use(opts.out)
            theirs = False
        except OutputError:
            theirs = True
        if isinstance(e, InterruptedAfterWriting):
            left = f"{opts.out} was written in full"
            if e.leftover is not None:
                left += f"; the store it replaced may be left in {e.leftover}"
        elif theirs:
            # Another run is writing the store: it is that run's, not this one's.
            left = f"nothing was written (another run is writing {partial_path(opts.out)})"
        elif kept_episodes(manifest := read_manifest(opts.out)) == 0:
            # Interrupted before an episode was made durable: nothing to resume.
            shutil.rmtree(partial_path(opts.out), ignore_errors=True)
            left = "nothing was written"
        elif not _identified(manifest):
            # --resume would refuse it: nothing shows the source unchanged.
            shutil.rmtree(partial_path(opts.out), ignore_errors=True)
            left = (
                "nothing resumable was written (it stopped before the source's SHA-256 was "
                "known); run again to start afresh"
            )
        else:
            left = (
                f"the unfinished output is left in {partial_path(opts.out)} "
                "(run again with --resume to finish it)"
            )
        stopped(COMMAND, left)
    if opts.json:
        print(json.dumps(summary))
    elif not opts.quiet:
        print_summary(summary)


def run_annotate(opts: Options) -> dict[str, Any]:
    """The whole command: check, read, label, write; returns the summary."""
    from concurrent.futures import ThreadPoolExecutor

    from skip_cli.annotate_job import (
        External,
        Job,
        auto_workers,
        check_params,
        default_workers,
        run,
        signals_used,
    )
    from skip_cli.exceptions import ParameterError
    from skip_cli.labels import (
        LabelsWriter,
        check_not_in_use,
        check_output,
        is_labels_store,
        partial_path,
        utc_now,
    )
    from skip_cli.sources import (
        KeySelection,
        SourceError,
        open_source,
        source_mtime,
        source_sha256,
        source_size,
        source_stamp,
    )

    started = time.perf_counter()
    cut_from = None  # the worker count asked for, where it was cut to the cores
    # The writer needs zarr (about 0.15 s of imports): import it on a thread, beside the
    # reading and labeling of the first episodes.
    threading.Thread(target=_import_zarr, name="import-zarr").start()
    check_params(opts.params)
    labeler = opts.params["labeler"]
    if labeler == "external" and opts.external is None:
        raise ParameterError("--labeler external needs --external FILE")
    if opts.external is not None and labeler != "external":
        raise ParameterError("--external is only read by --labeler external")
    if opts.workers is not None and opts.workers < 1:
        raise ParameterError(f"--workers must be at least 1, got {opts.workers}")
    if opts.workers is not None and opts.scheduler is not None:
        raise ParameterError("--workers and --scheduler exclude each other")
    if opts.scheduler is not None:
        from skip_cli.cluster import parse_local

        local = parse_local(opts.scheduler)
        if local is not None and local > (cores := default_workers()):
            cut_from = f"--scheduler {opts.scheduler}"
            opts = dataclasses.replace(opts, scheduler=f"local:{cores}")
    if opts.workers is not None and opts.workers > (cores := default_workers()):
        cut_from = f"--workers {opts.workers}"
        opts = dataclasses.replace(opts, workers=cores)
    selection = KeySelection.parse(opts.actions, opts.eef, opts.gripper, opts.dims)
    # A signal the labels do not read is not read (a NaN in it is no error, SPEC section
    # 6), unless it is selected by name: a selector given is always checked.
    uses_eef, uses_gripper = signals_used(opts.params)
    selection = dataclasses.replace(
        selection,
        read_eef=uses_eef or opts.eef is not None,
        read_gripper=uses_gripper or opts.gripper is not None,
    )
    dims = None if selection.dims is None else str(selection.dims)
    inputs = [opts.source] if opts.external is None else [opts.source, opts.external]
    check_output(
        opts.out,
        overwrite=opts.overwrite,
        inputs=inputs,
        replaces=("a labels store", is_labels_store),
        scratch=[partial_path(opts.out)],  # removed on a fresh start: never an input
    )
    check_not_in_use(opts.out)
    ext = None if opts.external is None else External.from_path(opts.external)

    src = open_source(opts.source)
    # Hash the source on a thread while the episodes are labeled (hashlib drops the GIL).
    hasher = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sha256")
    stop_hashing = threading.Event()
    writer: LabelsWriter | None = None
    try:
        positions = _positions(src, opts)
        job = Job(
            source=opts.source,
            format=src.format,
            selection=selection,
            params=opts.params,
            external=ext,
        )
        tasks = _tasks(src, job, positions)
        digest = hasher.submit(source_sha256, opts.source, stop_hashing)
        # A folder's files' modification times (a walk as long as the listing's), after it.
        stamp = hasher.submit(source_stamp, opts.source)
        all_params = {
            **opts.params,
            "external": opts.external,
            "filter_key": opts.filter_key,
            "episodes": opts.episodes,
        }
        names = src.episodes()
        run_id: dict[str, Any] = {
            "params": all_params,
            "source": {
                "path": opts.source,
                "format": src.format,
                "size": source_size(opts.source),
                "sha256": None,
                # What shows an unchanged file when the run stops before its SHA-256 is known.
                "mtime_ns": source_mtime(opts.source),
                # What shows a folder's files unchanged (its SHA-256 is of the listing).
                "stamp": None,
            },
            "selectors": {
                "actions": opts.actions,
                "eef": opts.eef,
                "gripper": opts.gripper,
                "dims": opts.dims,
            },
            "episodes": [names[p] for p in positions],
            "external": None if opts.external is None else external_identity(opts.external),
            "created": utc_now(),
        }
        todo = tasks
        discarding = 0 if opts.resume else _kept_by_an_interrupted_run(opts)
        if opts.resume:
            run_id["source"]["stamp"] = stamp.result()
            manifest = _resumable(opts.out, run_id, digest)
            run_id["created"] = manifest["created"]
            run_id["source"]["sha256"] = digest.result()
            writer = LabelsWriter(opts.out, overwrite=opts.overwrite, run=run_id, resume=manifest)
            todo = tasks[writer.episodes :]
        if opts.scheduler is not None:
            workers = 0  # the cluster's count, once connected
        elif opts.workers is None:
            # The first episode's length times the count: enough to choose processes or not.
            estimate = src.frames(tasks[0].position, selection) * len(tasks)
            workers = auto_workers(estimate, len(tasks))
        else:
            workers = min(opts.workers, len(tasks))

        def open_writer() -> LabelsWriter:
            nonlocal writer
            if writer is None:
                writer = LabelsWriter(opts.out, overwrite=opts.overwrite, run=run_id)
                if discarding:
                    # The new writer has just removed the interrupted run's store.
                    print(
                        f"{COMMAND}: warning: started afresh: the interrupted run in "
                        f"{partial_path(opts.out)} ({discarding} episodes kept) was discarded "
                        "(--resume continues one)",
                        file=sys.stderr,
                    )
            return writer

        def checkpoint(w: LabelsWriter) -> None:
            if w.run is not None and w.run["source"]["sha256"] is None and digest.done():
                w.run["source"]["sha256"] = digest.result()
            if w.run is not None and w.run["source"]["stamp"] is None and stamp.done():
                w.run["source"]["stamp"] = stamp.result()
            w.checkpoint()

        # The writer is opened when the first results arrive (zarr imports meanwhile).
        if todo:
            stream: Results
            if opts.scheduler is not None:
                from skip_cli import cluster

                stream = cluster.run(job, todo, scheduler=opts.scheduler)
                workers = stream.workers
            else:
                stream = run(job, todo, workers=min(workers, len(todo)), source=src)
            with stream as results:
                _consume(
                    results.batches(),
                    open_writer,
                    total=len(todo),
                    progress=_show_progress(opts),
                    after_batch=checkpoint,
                )
        assert writer is not None
        source_attr = {
            "path": opts.source,
            "format": src.format,
            "size": source_size(opts.source),
            "sha256": digest.result(),
        }
        # Rewritten while it was read: the labels would be of a mixture, and the SHA-256
        # recorded of neither (exit 0 before).
        now = (source_attr["size"], source_mtime(opts.source))
        if now != (run_id["source"]["size"], run_id["source"]["mtime_ns"]) or (
            stamp.result() != source_stamp(opts.source)
        ):
            raise SourceError(
                "the source changed while it was labeled (its size or modification time); "
                "nothing was written: run again once it is complete",
                file=opts.source,
            )
        if writer.run is not None:
            writer.run["source"]["sha256"] = source_attr["sha256"]
        writer.finish(
            labeler=labeler,
            params=all_params,
            source=source_attr,
            dims=dims,
            created=run_id["created"],
        )
    except KeyboardInterrupt:
        raise
    except BaseException as e:
        if writer is not None:
            from skip_cli.annotate_job import WorkerError

            # A full disk or a lost worker is no fault of the input: what was made durable
            # is kept for --resume (a failed resume removed the earlier runs' work too).
            # Bad input leaves nothing (SPEC section 6).
            keep = isinstance(e, OSError | WorkerError) and not isinstance(e, SourceError)
            if keep and _kept_by_an_interrupted_run(opts) > 0:
                writer.leave()
            else:
                writer.abort()
        raise
    finally:
        stop_hashing.set()  # a finished hash is unaffected; an abandoned one stops at once
        hasher.shutdown(wait=True, cancel_futures=True)
        src.close()
        if writer is not None:
            writer.release()  # an interrupted run's store, left to --resume, is free again
    seconds = time.perf_counter() - started
    stats = writer.stats()
    if cut_from is not None:  # said once the run succeeded: a refused run says one line
        _fewer_workers(cut_from, default_workers(), workers)
    return {
        "out": str(opts.out),
        "source": source_attr,
        "labeler": labeler,
        **stats,
        "horizon": writer.horizon,
        "seconds": seconds,
        "frames_per_second": stats["frames"] / seconds if seconds > 0 else 0.0,
        "workers": workers,
        "keys": writer.keys(dims),
    }


_IDENTITY = {
    "params": "parameters",
    "selectors": "signal selectors",
    "episodes": "episodes",
    "external": "external masks (the --external file's bytes differ)",
}


def external_identity(path: str) -> dict[str, Any]:
    """Size and SHA-256 of the ``--external`` masks, over the bytes of every file (a zarr
    array is a folder: its files' relative paths and bytes, in sorted order), so that
    ``--resume`` refuses masks that changed since the interrupted run."""
    import hashlib

    root = Path(path)
    files = sorted(p for p in root.rglob("*") if p.is_file()) if root.is_dir() else [root]
    digest = hashlib.sha256()
    size = 0
    for f in files:
        data = f.read_bytes()
        size += len(data)
        if root.is_dir():
            digest.update(f"{f.relative_to(root).as_posix()}\t{len(data)}\n".encode())
        digest.update(data)
    return {"size": size, "sha256": digest.hexdigest()}


def _kept_by_an_interrupted_run(opts: Options) -> int:
    """Episodes an interrupted run kept in ``<out>.partial``: a run without --resume starts
    afresh and discards them, and a warning says so once it has (that run's line said to
    --resume)."""
    from skip_cli.labels import kept_episodes, read_manifest

    try:
        return kept_episodes(read_manifest(opts.out))
    except (OSError, ValueError, TypeError, AttributeError):  # a manifest edited by hand
        return 0


def _identified(manifest: dict[str, Any] | None) -> bool:
    """True where an interrupted run's manifest records what ``--resume`` checks the source
    against: its SHA-256, or a local file's modification time."""
    recorded = (manifest or {}).get("source") or {}
    return recorded.get("sha256") is not None or recorded.get("mtime_ns") is not None


def _resumable(out: Path, run_id: dict[str, Any], digest: Any) -> dict[str, Any]:
    """The manifest of the interrupted run in ``<out>.partial``, checked against this
    command line and source (SPEC section 6); else an :class:`OutputError`."""
    from skip_cli.labels import (
        OutputError,
        kept_episodes,
        missing_chunk,
        partial_path,
        read_manifest,
        unresumable,
    )

    partial = partial_path(out)
    manifest = read_manifest(out)
    if manifest is None:
        raise OutputError(f"{partial}: no interrupted run to resume; run without --resume")
    for key, what in _IDENTITY.items():
        if manifest.get(key) != run_id[key]:
            raise OutputError(
                f"{partial}: the interrupted run had other {what}"
                f"{_differences(manifest.get(key), run_id[key]) if key != 'external' else ''}; "
                "resume with the same command line, or run without --resume to start again"
            )
    recorded = manifest.get("source") or {}
    mine = run_id["source"]
    same = all(recorded.get(k) == mine[k] for k in ("path", "format", "size"))
    kept = kept_episodes(manifest)
    if same and recorded.get("sha256") is None and kept:
        # Stopped while the source was still being hashed: its size and modification time
        # (a local file's, as rsync checks it) are what show it unchanged; this run's hash
        # goes into the finished store.
        if recorded.get("mtime_ns") is None or recorded.get("mtime_ns") != mine["mtime_ns"]:
            raise OutputError(
                f"{partial}: the interrupted run stopped before the source's SHA-256 was "
                "recorded, so an unchanged source cannot be confirmed; run without --resume "
                "to start again"
            )
    elif same and kept:
        same = recorded["sha256"] == digest.result()
    if not same:
        raise OutputError(
            f"{partial}: the interrupted run read another source (path, size or SHA-256 "
            "differ); run without --resume to start again"
        )
    if kept and recorded.get("stamp") is not None and recorded["stamp"] != mine["stamp"]:
        raise OutputError(
            f"{partial}: a file of the source folder changed since the interrupted run (its "
            "modification time); run without --resume to start again"
        )
    damaged = missing_chunk(out, manifest) or unresumable(out, manifest)
    if damaged is not None:
        raise OutputError(f"{damaged}; run without --resume to start again")
    return manifest


_MISSING = object()


def _differences(then: Any, now: Any) -> str:
    """`` (--window 2048 then, 16 now)``: the entries of two mappings (a run's parameters or
    selectors) that differ, by the option that sets each, for the refusal of a resume;
    nothing where they are no mappings."""
    if not (isinstance(then, dict) and isinstance(now, dict)):
        return ""
    names = [k for k in sorted({*then, *now}) if then.get(k, _MISSING) != now.get(k, _MISSING)]

    def option(key: str) -> str:
        return {"use_bend": "--no-bend", "use_keyframes": "--no-keyframes"}.get(
            key, "--" + key.replace("_", "-")
        )

    def value(mapping: dict[str, Any], key: str) -> str:
        text = repr(mapping.get(key))
        return text if len(text) <= 40 else text[:37] + "..."

    shown = "; ".join(f"{option(k)} {value(then, k)} then, {value(now, k)} now" for k in names[:3])
    return f" ({shown}{'; ...' if len(names) > 3 else ''})" if names else ""


def _kept_for_resume(opts: Options) -> str:
    """``; ... --resume`` where a run that failed (not on its input) left durable episodes in
    ``<out>.partial``, else nothing."""
    from skip_cli.labels import OutputError, check_not_in_use, partial_path

    partial = partial_path(opts.out)
    try:
        check_not_in_use(opts.out)  # another run's store is not this one's to offer
    except OutputError:
        return ""
    kept = _kept_by_an_interrupted_run(opts) if partial.is_dir() else 0
    return (
        f"; the {kept} episode{'s' if kept != 1 else ''} made durable are kept in {partial}: "
        "the same command with --resume finishes the run"
        if kept
        else ""
    )


def _positions(src: Source, opts: Options) -> list[int]:
    from skip_cli.selectors import select_episodes
    from skip_cli.sources import SourceError

    names = src.episodes()
    chosen = list(range(len(names)))
    if opts.filter_key is not None:
        chosen = src.filter(opts.filter_key)
    if opts.episodes is not None:
        try:
            picked = set(select_episodes(names, opts.episodes))
        except SourceError:
            raise
        except ValueError as e:
            raise SourceError(f"--episodes: {e}", file=opts.source) from None
        chosen = [p for p in chosen if p in picked]
    if not chosen:
        raise SourceError("the selection holds no episodes", file=opts.source)
    for p in chosen:
        try:
            names[p].encode("utf-8")
        except UnicodeEncodeError:  # a file name of other bytes, as the OS gives it
            raise SourceError(
                f"the episode name {names[p]!r} is not valid UTF-8, as labels.zarr stores "
                "names: rename it",
                file=opts.source,
            ) from None
    return chosen


def _tasks(src: Source, job: Job, positions: list[int]) -> list[Task]:
    """One task per episode; a concatenated external mask needs each episode's frame offset."""
    from skip_cli.annotate_job import Task
    from skip_cli.sources import SourceError

    if job.external is None or not job.external.concatenated:
        return [Task(p) for p in positions]
    opened = job.external.open()
    offsets = []
    total = 0
    for p in positions:
        offsets.append(total)
        total += src.frames(p, job.selection)
    length = job.external.length(opened)
    if length != total:
        raise SourceError(
            f"the mask has {length} entries, the episodes have {total} frames",
            file=job.external.path,
            key="--external",
        )
    return [Task(p, off) for p, off in zip(positions, offsets, strict=True)]


def _show_progress(opts: Options) -> bool:
    return not opts.quiet and on_terminal()


def _import_zarr() -> None:
    # An ImportError is reported where the writer imports zarr.
    with contextlib.suppress(ImportError):
        import zarr  # noqa: F401


def _consume(
    batches: Iterable[Sequence[EpisodeResult]],
    open_writer: Callable[[], LabelsWriter],
    *,
    total: int,
    progress: bool,
    after_batch: Callable[[LabelsWriter], None] | None = None,
) -> None:
    """Write every batch of results in order (opening the writer on the first), with a
    progress bar over episodes on a terminal; ``after_batch`` runs after each batch."""
    writer: LabelsWriter | None = None
    if not progress:
        for batch in batches:
            if writer is None:
                writer = open_writer()
            writer.append_results(batch)
            if after_batch is not None:
                after_batch(writer)
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    with Progress(
        TextColumn("labeling"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("episodes"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        tid = bar.add_task("labeling", total=total)
        bar.refresh()
        for batch in batches:
            if writer is None:
                writer = open_writer()
            writer.append_results(batch)
            if after_batch is not None:
                after_batch(writer)
            bar.advance(tid, len(batch))


def print_summary(summary: dict[str, Any]) -> None:
    """The summary table on stdout."""
    rows = [
        ("episodes", f"{summary['episodes']:,}"),
        ("frames", f"{summary['frames']:,}"),
        ("key ratio", f"{summary['key_ratio']:.3f}"),
        ("segments / episode", f"{summary['segments_per_episode']:.2f}"),
        ("mean segment length", f"{summary['mean_segment_length']:.1f}"),
        ("horizon", f"{summary['horizon']}"),
        ("mean skip distance", f"{summary['mean_skip_distance']:.1f}"),
        ("seconds", f"{summary['seconds']:.2f}"),
        ("frames / second", f"{summary['frames_per_second']:,.0f}"),
    ]
    for what, selector in summary["keys"].items():
        rows.append((f"{what} selector", "-" if selector is None else str(selector)))
    summary_table(f"{COMMAND}: {summary['out']}", rows)


_INT = re.compile(r"0|[1-9][0-9]{0,8}")
_FLOAT = re.compile(r"(0|[1-9][0-9]{0,8})(\.[0-9]{1,12})?")
_KINDS: dict[Any, str] = {str: "str", int: "int", float: "float", Path: "path", bool: "flag"}
_PLAIN_OPTION = {
    "callback": None,
    "envvar": None,
    "parser": None,
    "click_type": None,
    "is_eager": False,
    "prompt": False,
    "count": False,
    "min": None,
    "max": None,
    "default_factory": None,
    "exists": False,
    "resolve_path": False,
    "allow_dash": False,
    "shell_complete": None,
    "autocompletion": None,
    "expose_value": True,
}


def _option_table() -> dict[str, tuple[str, str]] | None:
    """``{"--window": ("window", "int"), ...}`` from the command's own declarations, or None
    where any parameter is more than a plain option (a callback, an environment variable,
    a custom parser, ...), which only Typer handles."""
    import types
    import typing

    from typer.models import ArgumentInfo, OptionInfo

    table: dict[str, tuple[str, str]] = {}
    for name, hint in typing.get_type_hints(annotate, include_extras=True).items():
        if name == "return":
            continue
        base, *meta = typing.get_args(hint) or (hint,)
        if isinstance(base, types.UnionType):
            args = [a for a in typing.get_args(base) if a is not type(None)]
            base = args[0] if len(args) == 1 else None
        kind = _KINDS.get(base)
        info = meta[0] if len(meta) == 1 else None
        if kind is None or not isinstance(info, (ArgumentInfo, OptionInfo)):
            return None
        if isinstance(info, ArgumentInfo):
            if name != "source" or kind != "str":
                return None
            continue
        if any(getattr(info, attr, want) != want for attr, want in _PLAIN_OPTION.items()):
            return None
        decls = [info.default] if isinstance(info.default, str) else []
        decls += list(info.param_decls or ())
        if not decls:
            if kind == "flag":
                return None  # Typer adds a --no-... form: leave it to Typer
            decls = ["--" + name.lower().replace("_", "-")]
        if any("/" in d or not d.startswith("-") for d in decls):
            return None
        for decl in decls:
            table[decl] = (name, kind)
    return table


def _convert(kind: str, value: str) -> Any:
    if kind == "int":
        return int(value) if _INT.fullmatch(value) else None
    if kind == "float":
        return float(value) if _FLOAT.fullmatch(value) else None
    return Path(value) if kind == "path" else value


def fast_arguments(argv: list[str]) -> dict[str, Any] | None:
    """The keywords Typer would call :func:`annotate` with, for a plain command line (one
    source, known options each given once with a plain value), or None for anything else
    (help, an unknown or repeated option, a value starting with ``-``, a number in any but
    the plainest spelling, ...), which Typer parses and reports as always.

    Typer 0.29 builds a pydantic validator per parameter (about 0.15 s of imports and
    setup): a plain command line needs none of it."""
    if any(key.endswith("_COMPLETE") for key in os.environ):
        return None  # shell completion
    table = _option_table()
    if table is None:
        return None
    kwargs: dict[str, Any] = {}
    source = None
    i = 0
    while i < len(argv):
        token = argv[i]
        i += 1
        if not token.startswith("-"):
            if source is not None or not token:
                return None
            source = token
            continue
        name, eq, value = token.partition("=") if token.startswith("--") else (token, "", "")
        spec = table.get(name)
        if spec is None or spec[0] in kwargs:
            return None
        param, kind = spec
        if kind == "flag":
            if eq:
                return None
            kwargs[param] = True
            continue
        if not eq:
            if i >= len(argv):
                return None
            value = argv[i]
            i += 1
        if not value or value.startswith("-"):
            return None
        converted = _convert(kind, value)
        if converted is None:
            return None
        kwargs[param] = converted
    if source is None:
        return None
    return {"source": source, **kwargs}


def _fewer_workers(asked: str, cores: int, used: int) -> None:
    """Say that a worker count past the cores was cut to the cores (``used`` labeled the
    episodes: no more than there were batches): each worker is a process that labels on
    every core, so more only share them, at about 100 MB of memory each (``--workers 1000``
    started a thousand processes)."""
    print(
        f"{COMMAND}: warning: {asked}: this process may run on {cores} "
        f"core{'s' if cores != 1 else ''}, so {used} "
        f"{'workers' if used != 1 else 'worker'} labeled the episodes "
        "(more would only share the cores)",
        file=sys.stderr,
    )


def main() -> None:
    """The ``skip-annotate`` console script."""
    sigterm_as_sigint()
    kwargs = fast_arguments(sys.argv[1:])
    if kwargs is None:
        app()
        return
    # What Typer's standalone mode does around the command.
    try:
        try:
            annotate(**kwargs)
        except EOFError as e:
            print(file=sys.stderr)
            raise typer.Abort() from e
        except KeyboardInterrupt:  # past the command's own handler: after the run
            stopped(COMMAND)
        except OSError as e:
            if e.errno != errno.EPIPE:
                raise
            sys.stdout = PacifyFlushWrapper(sys.stdout)
            sys.stderr = PacifyFlushWrapper(sys.stderr)
            sys.exit(1)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except typer.Abort:
        from typer.core import HAS_RICH

        if HAS_RICH:
            from typer import rich_utils

            rich_utils.rich_abort_error()
        else:
            print("Aborted!", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
