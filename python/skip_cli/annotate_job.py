"""The annotation job: one pure function per episode, and the runs that map it in order.

:func:`annotate_episode` is the whole per-episode work, a pure function of (source,
episode, :class:`Job`) returning an :class:`EpisodeResult` of arrays (it is
:func:`prepare`, which reads, then :func:`label`, which runs the core). :func:`run` maps it
over the episodes and yields the results in source order: in this process (a reading thread,
the core's Rayon threads on every core, batches of :data:`HERE_BATCH` episodes) or on
``workers`` processes (``spawn`` start method, each worker opening the source itself and
running one Rayon thread), with a bounded number of batches in flight so memory stays flat
however long the dataset is. The single writer (:class:`skip_cli.labels.LabelsWriter`)
consumes them in that order. A cluster backend reuses :class:`Job`, :class:`Task` and
:func:`annotate_tasks` unchanged.

Batches are read and labeled as one block where they can be (:func:`prepare_batch`,
:func:`label_block`): the source hands over consecutive episodes end to end
(:class:`~skip_cli.sources.base.SignalsBlock`), the core labels them in one call and returns
one concatenated array per field (:class:`ResultBatch`), which the writer copies as it is;
the labels equal :func:`annotate_episode` on each episode. Anything unusual (the external
labeler, episodes of different layouts, an error to report) goes episode by episode.
"""

from __future__ import annotations

import os
import signal
import sys
import uuid
import zipfile
from collections import deque
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar, overload

import numpy as np

from skip_cli._core import KEYWORDS
from skip_cli._interrupt import sigint_deferred, sigint_sets
from skip_cli._msk import Stop
from skip_cli.exceptions import DataError, ParameterError, SkipError, first_line
from skip_cli.sources.base import (
    EpisodeSignals,
    KeySelection,
    SignalsBlock,
    Source,
    SourceError,
)

CORE_KEYWORDS = KEYWORDS
"""The keywords of :func:`skip_cli.annotate` that a job passes through."""


class WorkerError(SkipError):
    """A worker process died (not an input error: the command exits with 1)."""


def default_params() -> dict[str, Any]:
    """The SPEC defaults of every labeling parameter."""
    return {
        "window": 16,
        "q": 0.75,
        "min_len": 3,
        "bend_cutoff": 0.30,
        "bend_q": 0.90,
        "bend_expand": 2,
        "keyframe_radius": 5,
        "exclude_head": 0.20,
        "stop_frac": 0.1,
        "use_bend": True,
        "use_keyframes": True,
        "labeler": "msk",
    }


def check_params(params: dict[str, Any]) -> None:
    """Raise :class:`ParameterError` for parameters the core refuses (before any work):
    the checks and messages of every labeling call, without labeling (a probe episode took
    seconds at a window of 10^8)."""
    from skip_cli import _core, _msk

    unknown = set(params) - set(CORE_KEYWORDS)
    if unknown:
        raise ParameterError(f"unknown parameters: {', '.join(sorted(unknown))}")
    _msk.check_params(_core.params_of({**default_params(), **params}))


def signals_used(params: dict[str, Any]) -> tuple[bool, bool]:
    """Whether the labels read the end-effector positions and the gripper signal: the
    core's own rule (the bend term and the stop keyframes read positions, the keyframe term
    the gripper, the keyframes labeler both)."""
    from skip_cli import _core, _msk

    return _msk.signals_used(_core.params_of(params))


def _is_npy(path: str) -> bool:
    """Whether ``path`` begins with the ``.npy`` format's magic bytes."""
    try:
        with open(path, "rb") as f:
            return f.read(6) == b"\x93NUMPY"
    except OSError:
        return True  # left to np.load, which names what went wrong


@dataclass(frozen=True)
class External:
    """The external labeler's masks (SPEC section 5): a ``.npz`` of one 0/1 array per
    episode name, or a ``.npy`` / zarr array of the concatenated frames."""

    path: str
    kind: str
    """``npz``, ``npy`` or ``zarr``."""

    @staticmethod
    def from_path(path: str) -> External:
        p = Path(path)
        if not p.exists():
            raise SourceError("no such external mask file", file=path, key="--external")
        if p.is_dir():
            return External(path, "zarr")
        suffix = p.suffix.lower()
        if suffix in (".npz", ".npy"):
            return External(path, suffix[1:])
        raise SourceError(
            "the external mask must be a .npz, a .npy or a zarr array", file=path, key="--external"
        )

    @property
    def concatenated(self) -> bool:
        """True when masks are sliced out of one array by frame offset."""
        return self.kind != "npz"

    def open(self) -> Any:
        """The opened mask container (an ``NpzFile``, a memory-mapped array or a zarr array)."""
        if not Path(self.path).exists():
            # Gone since the run checked it, or not at this path on a cluster's worker.
            raise SourceError("no such external mask file", file=self.path, key="--external")
        if self.kind == "npy" and not _is_npy(self.path):
            # numpy says "pickled data" of any file without its magic, and suggests
            # allow_pickle, which would run code from the file.
            raise SourceError(
                "cannot read the external masks: not a .npy file (no NumPy array header)",
                file=self.path,
                key="--external",
            )
        if self.kind == "npz" and not zipfile.is_zipfile(self.path):
            # numpy would say the file holds pickled data and suggest allow_pickle.
            raise SourceError(
                "cannot read the external masks: not a .npz (zip) file",
                file=self.path,
                key="--external",
            )
        try:
            if self.kind == "npz":
                return np.load(self.path, allow_pickle=False)
            if self.kind == "npy":
                return np.load(self.path, mmap_mode="r", allow_pickle=False)
            import zarr

            return zarr.open_array(self.path, mode="r")
        except Exception as e:  # numpy's, zipfile's and zarr's own errors of a bad file
            raise self._unreadable(e) from None

    def _unreadable(self, e: Exception, episode: str | None = None) -> SourceError:
        return SourceError(
            f"cannot read the external masks: {first_line(e)}",
            file=self.path,
            episode=episode,
            key="--external",
        )

    def length(self, opened: Any) -> int:
        """Entries of a concatenated mask array."""
        shape = tuple(opened.shape)
        if not (len(shape) == 1 or (len(shape) == 2 and shape[1] == 1)):
            # (N, 1) as an npz member may be (T, 1).
            raise SourceError(
                f"the concatenated mask must have shape (N,) or (N, 1), got {shape}",
                file=self.path,
                key="--external",
            )
        return int(shape[0])

    def mask(self, opened: Any, name: str, offset: int | None, frames: int) -> np.ndarray[Any, Any]:
        """The mask of one episode."""
        if self.kind == "npz":
            if name not in opened.files:
                held = ", ".join(opened.files[:5]) or "none"
                raise SourceError(
                    f"no mask for this episode (the file holds: {held}"
                    f"{', ...' if len(opened.files) > 5 else ''})",
                    file=self.path,
                    episode=name,
                    key="--external",
                )
            try:
                return np.asarray(opened[name])
            except Exception as e:  # a damaged member: zipfile's CRC error, pickled objects
                raise self._unreadable(e, name) from None
        assert offset is not None
        try:
            return np.asarray(opened[offset : offset + frames])
        except Exception as e:  # a chunk of a zarr mask that does not decode
            if self.kind == "zarr":
                from skip_cli.sources.zarr import settle_zarr

                settle_zarr()  # the chunks still in flight: no asyncio lines after the error
            raise self._unreadable(e, name) from None


@dataclass(frozen=True)
class Job:
    """Everything a worker needs to label an episode; picklable, so it crosses processes."""

    source: str
    """The source path as given."""
    format: str
    selection: KeySelection = field(default_factory=KeySelection)
    params: dict[str, Any] = field(default_factory=default_params)
    """Keywords of :func:`skip_cli.annotate` (see :data:`CORE_KEYWORDS`)."""
    external: External | None = None
    run: str = field(default_factory=lambda: uuid.uuid4().hex, compare=False)
    """Which run the job belongs to: a worker that outlives a run (a persistent cluster's)
    opens the source again for the next run, which may find another file at the path."""


@dataclass(frozen=True)
class Task:
    """One episode to label: its position in the source and, for concatenated external
    masks, the frame offset of the episode in the output."""

    position: int
    offset: int | None = None


@dataclass(frozen=True)
class EpisodeResult:
    """The labels of one episode in the dtypes of labels.zarr, and the selectors used."""

    position: int
    name: str
    ratio: np.ndarray[Any, np.dtype[np.float32]]
    bend: np.ndarray[Any, np.dtype[np.float32]]
    keyframe: np.ndarray[Any, np.dtype[np.bool_]]
    key: np.ndarray[Any, np.dtype[np.bool_]]
    next_key_start: np.ndarray[Any, np.dtype[np.int64]]
    t_star: np.ndarray[Any, np.dtype[np.int64]]
    segments: np.ndarray[Any, np.dtype[np.int64]]
    threshold: float
    keys: dict[str, str | None]

    @property
    def frames(self) -> int:
        return len(self.key)


_SIGNAL_KEYS = {"actions": "actions", "positions": "eef", "gripper": "gripper"}


@dataclass(frozen=True)
class Prepared:
    """One episode read and ready for the core: the first half of :func:`annotate_episode`."""

    task: Task
    signals: EpisodeSignals
    spectrum: np.ndarray[Any, Any]
    """The action columns of the spectrum (``--dims``)."""
    mask: np.ndarray[Any, Any] | None


def prepare(source: Source, task: Task, job: Job, external: Any = None) -> Prepared:
    """Read one episode's signals (and its external mask) from an open ``source``."""
    signals = source.read(task.position, job.selection)
    mask = None
    if job.external is not None and job.params.get("labeler") == "external":
        opened = external if external is not None else job.external.open()
        mask = job.external.mask(opened, signals.name, task.offset, signals.frames)
    try:
        spectrum = signals.spectrum_actions(job.selection.dims)
    except ValueError as e:
        raise source.error(
            f"--dims: {e}", episode=task.position, key=signals.keys["actions"]
        ) from None
    return Prepared(task, signals, spectrum, mask)


def prepare_many(
    source: Source, tasks: Sequence[Task], job: Job, external: Any = None
) -> list[Prepared]:
    """:func:`prepare` of consecutive tasks, reading their episodes in one
    :meth:`~skip_cli.sources.base.Source.read_many` (a batched read where the format has
    one); the same results and the same first error."""
    if not tasks:
        return []
    if job.external is not None and job.params.get("labeler") == "external":
        # Each episode's mask is read right after its signals, as prepare() does.
        return [prepare(source, t, job, external) for t in tasks]
    try:
        signals = source.read_many([t.position for t in tasks], job.selection)
    except Exception:
        # Episode by episode, the first error is exactly the one prepare() raises.
        return [prepare(source, t, job, external) for t in tasks]
    dims = job.selection.dims
    out = []
    for task, sig in zip(tasks, signals, strict=True):
        try:
            spectrum = sig.spectrum_actions(dims)
        except ValueError as e:
            raise source.error(
                f"--dims: {e}", episode=task.position, key=sig.keys["actions"]
            ) from None
        out.append(Prepared(task, sig, spectrum, None))
    return out


def _result(prep: Prepared, labels: Any) -> EpisodeResult:
    return EpisodeResult(
        position=prep.task.position,
        name=prep.signals.name,
        ratio=labels.ratio.astype(np.float32),
        bend=labels.bend.astype(np.float32),
        keyframe=labels.keyframe,
        key=labels.key,
        next_key_start=labels.next_key_start,
        t_star=labels.t_star,
        segments=labels.segments,
        threshold=float(labels.threshold),
        keys=dict(prep.signals.keys),
    )


def label(source: Source, prep: Prepared, job: Job) -> EpisodeResult:
    """Run the core on one prepared episode; its errors name the file, episode and key."""
    import skip_cli

    sig = prep.signals
    try:
        labels = skip_cli.annotate(
            prep.spectrum, sig.positions, sig.gripper, external=prep.mask, **job.params
        )
    except ParameterError:
        raise
    except DataError as e:
        message = str(e)
        if message.startswith("external") and job.external is not None:
            raise SourceError(
                message, file=job.external.path, episode=sig.name, key="--external"
            ) from None
        signal = message.split(" ", 1)[0]
        key = sig.keys.get(_SIGNAL_KEYS.get(signal, "actions"))
        raise source.error(message, episode=prep.task.position, key=key) from None
    return _result(prep, labels)


def _refused(prep: Prepared, job: Job) -> bool:
    """Whether the core refuses this episode's signals: its checks alone, without the
    labeling (which takes hours for every episode at a huge window), so that the episode a
    batch failed on is found at once."""
    from skip_cli import _core, _msk

    sig = prep.signals
    try:
        _msk.check_episode(
            _core.signal("actions", prep.spectrum),
            _core.optional("positions", sig.positions),
            _core.optional("gripper", sig.gripper),
            _core.params_of({**default_params(), **job.params}),
            None if prep.mask is None else _core.mask(prep.mask),
        )
    except DataError:
        return True
    return False


def label_many(
    source: Source, preps: Sequence[Prepared], job: Job, stop: Stop | None = None
) -> list[EpisodeResult]:
    """:func:`label` over consecutive episodes in one call of the core (Rayon threads, no
    GIL); an error is re-raised by labeling episode by episode, so that it names its key.
    Once ``stop`` is set, the call gives up with :class:`Stopped`."""
    import skip_cli

    external = None
    if job.external is not None and job.params.get("labeler") == "external":
        external = [p.mask for p in preps]
    try:
        many = skip_cli.annotate_many(
            [(p.spectrum, p.signals.positions, p.signals.gripper) for p in preps],
            external=external,
            stop=stop,
            **job.params,
        )
    except DataError:
        for p in preps:
            if _refused(p, job):
                label(source, p, job)  # raises, naming the episode's file and key
        raise
    return [_result(p, labels) for p, labels in zip(preps, many, strict=True)]


@dataclass(frozen=True, eq=False)
class ResultBatch(Sequence[EpisodeResult]):
    """The labels of consecutive episodes concatenated, in the dtypes and layout of
    labels.zarr (one array per field for the whole batch), as :func:`label_block` returns
    them; a sequence of :class:`EpisodeResult` views for whoever wants them one by one."""

    positions: list[int]
    names: list[str]
    ends: np.ndarray[Any, np.dtype[np.int64]]
    """Cumulative frame ends within the batch."""
    ratio: np.ndarray[Any, np.dtype[np.float32]]
    bend: np.ndarray[Any, np.dtype[np.float32]]
    keyframe: np.ndarray[Any, np.dtype[np.bool_]]
    key: np.ndarray[Any, np.dtype[np.bool_]]
    next_key_start: np.ndarray[Any, np.dtype[np.int64]]
    t_star: np.ndarray[Any, np.dtype[np.int64]]
    segments: np.ndarray[Any, np.dtype[np.int64]]
    """(M, 2), episode-local, every episode's in order."""
    segment_counts: np.ndarray[Any, np.dtype[np.int64]]
    threshold: np.ndarray[Any, np.dtype[np.float64]]
    keys: list[dict[str, str | None]]

    @property
    def frames(self) -> int:
        return len(self.key)

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[EpisodeResult]:
        s0 = 0
        for i in range(len(self)):
            yield self._one(i, s0)
            s0 += int(self.segment_counts[i])

    def _one(self, i: int, s0: int | None = None) -> EpisodeResult:
        a = int(self.ends[i - 1]) if i > 0 else 0
        b = int(self.ends[i])
        if s0 is None:
            s0 = int(self.segment_counts[:i].sum())
        s1 = s0 + int(self.segment_counts[i])
        return EpisodeResult(
            position=self.positions[i],
            name=self.names[i],
            ratio=self.ratio[a:b],
            bend=self.bend[a:b],
            keyframe=self.keyframe[a:b],
            key=self.key[a:b],
            next_key_start=self.next_key_start[a:b],
            t_star=self.t_star[a:b],
            segments=self.segments[s0:s1],
            threshold=float(self.threshold[i]),
            keys=dict(self.keys[i]),
        )

    @overload
    def __getitem__(self, i: int) -> EpisodeResult: ...
    @overload
    def __getitem__(self, i: slice) -> list[EpisodeResult]: ...
    def __getitem__(self, i: int | slice) -> EpisodeResult | list[EpisodeResult]:
        if isinstance(i, slice):
            return [self._one(j) for j in range(*i.indices(len(self)))]
        i = int(i)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(i)
        return self._one(i)


@dataclass(frozen=True)
class PreparedBlock:
    """Consecutive episodes read as one block and ready for the core."""

    tasks: Sequence[Task]
    signals: SignalsBlock
    spectrum: np.ndarray[Any, Any]


def prepare_batch(
    source: Source, tasks: Sequence[Task], job: Job, external: Any = None
) -> list[Prepared] | PreparedBlock:
    """Read consecutive tasks: as one block where the source and the labeler allow it,
    else as :func:`prepare_many` does (the same signals and the same first error)."""
    if not tasks or (job.external is not None and job.params.get("labeler") == "external"):
        return prepare_many(source, tasks, job, external)
    try:
        block = source.read_block([t.position for t in tasks], job.selection)
    except Exception:
        # Episode by episode, the first error is exactly the one prepare() raises.
        return [prepare(source, t, job, external) for t in tasks]
    if block is None:
        return prepare_many(source, tasks, job, external)
    try:
        spectrum = block.spectrum_actions(job.selection.dims)
    except ValueError:
        return prepare_many(source, tasks, job, external)
    return PreparedBlock(tasks, block, spectrum)


def label_block(
    source: Source, prep: PreparedBlock, job: Job, stop: Stop | None = None
) -> ResultBatch:
    """Run the core once over a block (Rayon threads, no GIL) and keep its concatenated
    outputs; an error is re-raised by labeling episode by episode, so that it names its
    episode and key. Once ``stop`` is set, the call gives up with :class:`Stopped`."""
    from skip_cli import _core, _msk

    block = prep.signals
    params = _core.params_of(job.params)
    mask = block.gripper_episodes
    try:
        out = _msk.annotate_block(
            _core.signal("actions", prep.spectrum),
            _core.optional("positions", block.positions),
            _core.optional("gripper", block.gripper),
            _core.c_aligned(block.ends, np.int64),
            params,
            None if mask is None else _core.c_aligned(mask, bool),
            stop,
        )
    except DataError:
        for i, task in enumerate(prep.tasks):
            sig = block.episode(i)
            one = Prepared(task, sig, sig.spectrum_actions(job.selection.dims), None)
            if _refused(one, job):
                label(source, one, job)  # raises, naming the episode's file and key
        raise
    ratio, bend, keyframe, key, next_key_start, t_star, segments, counts, threshold = out
    return ResultBatch(
        positions=[t.position for t in prep.tasks],
        names=list(block.names),
        ends=np.asarray(block.ends, dtype=np.int64),
        ratio=ratio,
        bend=bend,
        keyframe=keyframe,
        key=key,
        next_key_start=next_key_start,
        t_star=t_star,
        segments=segments,
        segment_counts=counts,
        threshold=threshold,
        keys=block.keys,
    )


def label_batch(
    source: Source, prep: list[Prepared] | PreparedBlock, job: Job, stop: Stop | None = None
) -> Sequence[EpisodeResult]:
    """:func:`label_block` or :func:`label_many`, whichever ``prep`` needs."""
    if isinstance(prep, PreparedBlock):
        return label_block(source, prep, job, stop)
    return label_many(source, prep, job, stop)


def annotate_tasks(
    source: Source, tasks: Sequence[Task], job: Job, external: Any = None
) -> Sequence[EpisodeResult]:
    """Read and label consecutive tasks: the batch work of every backend."""
    return label_batch(source, prepare_batch(source, tasks, job, external), job)


def annotate_episode(
    source: Source,
    task: Task | int,
    job: Job,
    external: Any = None,
) -> EpisodeResult:
    """Label one episode of an open ``source`` with ``job``'s selectors and parameters:
    the pure per-episode function that every backend (this process, the process pool, a
    cluster) runs.

    ``external`` is the opened mask container of ``job.external`` (see
    :meth:`External.open`), needed only by the external labeler. Raises
    :class:`SourceError` naming the file, the episode and the key.
    """
    t = task if isinstance(task, Task) else Task(int(task))
    return label(source, prepare(source, t, job, external), job)


# -- worker processes ------------------------------------------------------------------

_worker_job: Job | None = None
_worker_source: Source | None = None
_worker_external: Any = None


def _die_with(parent: int) -> None:
    """End this worker process when ``parent`` (skip-annotate) dies: a SIGKILL leaves no
    one to stop the pool, and its workers waited on their pipes for ever (Linux's
    PR_SET_PDEATHSIG; elsewhere nothing is done)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # it died before the call
        os._exit(1)


def _init_worker(job: Job, parent: int | None = None) -> None:
    """Process-pool initializer: one Rayon thread, the source opened in this process, and
    the process ended with its ``parent``."""
    if parent is not None:
        _die_with(parent)
    os.environ["RAYON_NUM_THREADS"] = "1"
    global _worker_job, _worker_source, _worker_external
    from skip_cli.sources import open_source

    _worker_job = job
    _worker_source = open_source(job.source, format=job.format)
    _worker_external = None if job.external is None else job.external.open()


def annotate_batch(tasks: Sequence[Task]) -> Sequence[EpisodeResult]:
    """Label consecutive episodes in a worker set up by the pool initializer."""
    assert _worker_job is not None and _worker_source is not None
    return annotate_tasks(_worker_source, tasks, _worker_job, _worker_external)


def default_workers() -> int:
    """All the cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def batch_size(episodes: int, workers: int) -> int:
    """Episodes per task: enough tasks to balance the workers, few enough to amortise IPC."""
    return max(1, min(256, episodes // (workers * 8) or 1))


FRAMES_PER_PROCESS = 2_000_000
"""Below this many frames per process, a process costs more to start (about 0.3 s of
imports) than it saves."""
MIN_CORES_FOR_PROCESSES = 4
"""On fewer cores, this process (one reading thread, the core's threads on every core and
a writer thread) already keeps the cores busy: on 2 cores a 2-process pool was 1.5x slower
at 4,000,000 frames, the results' round trip through pipes costing more than it saves."""


def auto_workers(frames: int, episodes: int, cores: int | None = None) -> int:
    """The default ``--workers``: every core, through the core's threads in this process, or
    as one process per core once there are :data:`MIN_CORES_FOR_PROCESSES` cores and
    :data:`FRAMES_PER_PROCESS` frames for each process."""
    cores = default_workers() if cores is None else cores
    if cores < MIN_CORES_FOR_PROCESSES:
        return 1
    return max(1, min(cores, episodes, frames // FRAMES_PER_PROCESS))


_R = TypeVar("_R", bound="Results")


class Results:
    """The ordered results of :func:`run`; iterate once (episode by episode, or batch by
    batch through :meth:`batches`), then (or on error) :meth:`close`."""

    def __init__(
        self,
        it: Iterator[Sequence[EpisodeResult]],
        pool: ProcessPoolExecutor | None,
        pending: deque[Future[Sequence[EpisodeResult]]] | None = None,
    ) -> None:
        self._it = it
        self._pool = pool
        self._pending: deque[Future[Sequence[EpisodeResult]]] = pending or deque()

    def __iter__(self) -> Iterator[EpisodeResult]:
        for batch in self._it:
            yield from batch

    def batches(self) -> Iterator[Sequence[EpisodeResult]]:
        """The results in consecutive batches, in order (the batches the core labeled)."""
        return self._it

    def close(self) -> None:
        """Stop the workers: queued batches are dropped, and running ones are stopped (in
        this process) or their worker processes ended, whether or not iteration began."""
        close = getattr(self._it, "close", None)
        if close is not None:
            close()
        if self._pool is not None:
            _stop_pool(self._pool, self._pending)

    def __enter__(self: _R) -> _R:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run(
    job: Job,
    tasks: Sequence[Task],
    *,
    workers: int,
    source: Source | None = None,
) -> Results:
    """Label ``tasks``; the returned :class:`Results` yields them in the order given.

    With one worker (or one task) the work runs in this process on ``source`` (opened here
    when not given). Otherwise ``workers`` spawned processes each open the source; they
    start at once (so they boot while the caller prepares its writer), and at most two
    batches per worker are in flight, so results never pile up ahead of the writer.
    """
    if workers < 1:
        raise ParameterError(f"workers must be at least 1, got {workers}")
    if workers == 1 or len(tasks) <= 1:
        return Results(_run_here(job, tasks, source), None)
    import multiprocessing

    size = batch_size(len(tasks), workers)
    batches = [tasks[i : i + size] for i in range(0, len(tasks), size)]
    workers = min(workers, len(batches))
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_init_worker,
        initargs=(job, os.getpid()),
    )
    pending: deque[Future[Sequence[EpisodeResult]]] = deque()
    queue = iter(batches)
    try:
        with sigint_deferred() as interrupted:  # the first submissions start the workers
            for batch in queue:
                pending.append(pool.submit(annotate_batch, batch))
                if len(pending) >= 2 * workers:
                    break
        if interrupted:
            raise KeyboardInterrupt
    except BaseException:
        _stop_pool(pool, pending)
        raise
    return Results(_drain(pool, pending, queue), pool, pending)


def _drain(
    pool: ProcessPoolExecutor,
    pending: deque[Future[Sequence[EpisodeResult]]],
    queue: Iterator[Sequence[Task]],
) -> Iterator[Sequence[EpisodeResult]]:
    interrupted = Stop()  # set by a Ctrl-C, even one whose KeyboardInterrupt is lost
    with sigint_sets(interrupted):
        try:
            while pending:
                try:
                    # Left in ``pending`` until it has its result, so that leaving meanwhile
                    # (Ctrl-C) finds it running and ends its worker.
                    results = _awaited(pending[0], interrupted)
                    pending.popleft()
                except BrokenProcessPool:
                    raise WorkerError(
                        "a worker process died unexpectedly (killed, or out of memory?)"
                    ) from None
                nxt = next(queue, None)
                if nxt is not None:
                    pending.append(pool.submit(annotate_batch, nxt))
                yield results
        finally:
            _stop_pool(pool, pending)


def _awaited(fut: Future[Sequence[EpisodeResult]], interrupted: Stop) -> Sequence[EpisodeResult]:
    """``fut``'s result, waited for in short spells so that a Ctrl-C whose
    ``KeyboardInterrupt`` Python lost (see :func:`sigint_sets`) is raised all the same."""
    from concurrent.futures import TimeoutError as Pending

    while True:
        try:
            return fut.result(timeout=0.2)
        except Pending:
            if interrupted.is_set():
                raise KeyboardInterrupt from None


def _stop_pool(pool: ProcessPoolExecutor, pending: deque[Future[Sequence[EpisodeResult]]]) -> None:
    """Shut the pool down, dropping the batches not started. Workers still running one
    (a run left early: an error, Ctrl-C) are ended rather than waited for, since a large
    window can make a batch take hours; a worker only reads and labels (this process
    writes), so nothing is left half-done, and the pool shuts down as after any worker's
    death. (``ProcessPoolExecutor`` gains its own ``terminate_workers`` in Python 3.14.)"""
    processes: dict[int, Any] = getattr(pool, "_processes", None) or {}
    if processes and any(not fut.done() for fut in pending):
        for process in list(processes.values()):
            process.terminate()
        # The pool's manager thread sees the workers die and fails every pending batch
        # itself (BrokenProcessPool). Nothing is cancelled before that: Python 3.11's
        # manager then raises InvalidStateError on a cancelled future and prints its
        # traceback over the command's one line (a Ctrl-C test caught it once).
        wait(pending, timeout=10)
    for fut in pending:
        fut.cancel()
    pool.shutdown(wait=True, cancel_futures=True)


def _batch_result(fut: Future[Sequence[EpisodeResult]], stop: Stop) -> Sequence[EpisodeResult]:
    """A batch's results, waited for in short spells; a Ctrl-C whose ``KeyboardInterrupt``
    Python lost (see :func:`sigint_sets`) has set ``stop``, and raises it here."""
    from skip_cli.exceptions import Stopped

    try:
        return _awaited(fut, stop)
    except Stopped:
        raise KeyboardInterrupt from None


HERE_BATCH = 128
"""Episodes per call of the core when labeling in this process (read as one batch)."""


def _run_here(
    job: Job, tasks: Sequence[Task], source: Source | None
) -> Iterator[Sequence[EpisodeResult]]:
    """Read on this thread while a second thread runs the core (which drops the GIL and uses
    every core through Rayon) on the previous batch. Leaving early (an error, Ctrl-C, the
    caller closing the iterator) stops the batch in the core at once: a window that makes
    a batch take minutes does not hold the exit up."""
    from concurrent.futures import ThreadPoolExecutor

    from skip_cli.sources import open_source

    own = source is None
    src = open_source(job.source, format=job.format) if source is None else source
    opened = None if job.external is None else job.external.open()
    pending: deque[Future[Sequence[EpisodeResult]]] = deque()
    core = ThreadPoolExecutor(max_workers=1, thread_name_prefix="msk-core")
    stop = Stop()
    with sigint_sets(stop):
        try:
            for i in range(0, len(tasks), HERE_BATCH):
                try:
                    preps = prepare_batch(src, tasks[i : i + HERE_BATCH], job, opened)
                except KeyboardInterrupt:
                    raise  # no waiting for the batch in the core: it is stopped below
                except BaseException:
                    # An earlier batch's error comes first (episodes are reported in order).
                    while pending:
                        _batch_result(pending.popleft(), stop)
                    raise
                pending.append(core.submit(label_batch, src, preps, job, stop))
                while len(pending) > 1:
                    yield _batch_result(pending.popleft(), stop)
            while pending:
                yield _batch_result(pending.popleft(), stop)
        finally:
            stop.set()  # every batch is done already unless this generator is left early
            core.shutdown(wait=True, cancel_futures=True)
        if own:
            src.close()
