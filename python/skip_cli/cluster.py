"""``skip-annotate --scheduler``: the annotation job on a Dask distributed cluster.

The command's metadata pass fixes the episodes, their order and their offsets (the
:class:`~skip_cli.annotate_job.Task` list); this module sends consecutive batches of tasks
to the cluster, where each worker opens the source itself from its path and format (cached
per worker thread, never a pickled handle) and runs the same batch work as the process pool
(:func:`~skip_cli.annotate_job.annotate_tasks`). The arrays come back and are yielded in task
order, so the command's single writer writes a store identical to a ``--workers 1`` run.

``--scheduler local:N`` starts a ``LocalCluster`` of N single-threaded worker processes
(one Rayon thread each) and closes it at the end; any other value is the address of a
running scheduler. Dask is imported only here.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import sys
import threading
from collections import deque
from collections.abc import Generator, Iterator, Sequence
from typing import Any

from skip_cli._interrupt import sigint_deferred
from skip_cli.annotate_job import (
    EpisodeResult,
    Job,
    Results,
    Task,
    WorkerError,
    batch_size,
)
from skip_cli.annotate_job import annotate_tasks as _annotate_tasks
from skip_cli.exceptions import ParameterError, SkipError, first_line, install_hint
from skip_cli.sources.base import SourceError
from skip_cli.sources.remote import is_url

LOCAL = "local:"
"""The prefix of ``--scheduler local:N``."""


class ClusterError(SkipError):
    """The scheduler cannot be reached or the cluster cannot start (exit 2)."""


# -- on the workers ----------------------------------------------------------------------

_opened = threading.local()


def _open(job: Job) -> tuple[Any, Any]:
    """The source (and external masks) of ``job``, opened once per worker thread and run:
    a worker of a persistent cluster opens them again for each run (the path may hold
    another file by then) and closes those of the run before."""
    from skip_cli.sources import open_source

    key = (job.run, job.source, job.format, job.external)
    held: tuple[Any, tuple[Any, Any]] | None = getattr(_opened, "held", None)
    if held is not None and held[0] == key:
        return held[1]
    _opened.held = None
    if held is not None:
        old_src, old_ext = held[1]
        old_src.close()
        close = getattr(old_ext, "close", None)
        if callable(close):
            close()  # an NpzFile holds its file open
    src = open_source(job.source, format=job.format)
    ext = None if job.external is None else job.external.open()
    _opened.held = (key, (src, ext))
    return src, ext


def annotate_tasks(job: Job, tasks: Sequence[Task]) -> Sequence[EpisodeResult]:
    """Label consecutive episodes on a cluster worker (the process pool's batch work)."""
    src, ext = _open(job)
    return _annotate_tasks(src, tasks, job, ext)


# -- on the client -----------------------------------------------------------------------


def parse_local(scheduler: str) -> int | None:
    """N of ``local:N``; None for a scheduler address."""
    if not scheduler.startswith(LOCAL):
        return None
    text = scheduler[len(LOCAL) :]
    if not (text.isascii() and text.isdigit()) or int(text) < 1:
        raise ParameterError(f"--scheduler {scheduler}: local:N needs a worker count N >= 1")
    return int(text)


@contextlib.contextmanager
def _stderr_of_children_to_null() -> Iterator[None]:
    """Processes started inside write their standard error to /dev/null, for as long as
    they run. A Ctrl-C on the terminal reaches the local cluster's worker processes too, and
    Dask lets each print its KeyboardInterrupt traceback, which buried the command's one
    line; their errors reach the client through their futures, and a worker that dies is a
    one-line error of the command, not a message of its own."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no standard error to redirect
        yield
        return
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 2)
    try:
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def _quiet() -> None:
    # Dask logs connection retries and shutdown chatter; the command reports one line.
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


class ClusterResults(Results):
    """The ordered results of :func:`run`, as :class:`skip_cli.annotate_job.Results`:
    iterate once (or through :meth:`batches`), then (or on error) :meth:`close`."""

    def __init__(
        self,
        client: Any,
        cluster: Any,
        job: Job,
        tasks: Sequence[Task],
        *,
        given: Sequence[tuple[str, str]] = (),
    ) -> None:
        self._client = client
        self._given = given  # (absolute, as given) of the paths made absolute for the workers
        self._cluster = cluster
        self.workers = max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))
        size = batch_size(len(tasks), self.workers)
        self._batches = [tasks[i : i + size] for i in range(0, len(tasks), size)]
        self._job = job
        super().__init__(self._drain(), None)

    def _drain(self) -> Generator[Sequence[EpisodeResult], None, None]:
        from concurrent.futures import CancelledError  # what Dask cancels a future with

        from distributed import KilledWorker

        client, job = self._client, self._job
        # Scattered once, so that each batch carries only its tasks.
        [job_future] = client.scatter([job], broadcast=True, hash=False)
        pending: deque[Any] = deque()
        queue = iter(self._batches)
        try:
            for batch in queue:
                pending.append(client.submit(annotate_tasks, job_future, batch, pure=False))
                if len(pending) >= 2 * self.workers:
                    break
            while pending:
                try:
                    results = pending[0].result()  # left in pending (cancelled on leaving)
                    pending.popleft()
                except KilledWorker:
                    raise WorkerError(
                        "a cluster worker died unexpectedly (killed, or out of memory?)"
                    ) from None
                except (CancelledError, OSError) as e:
                    # Every worker holding the run died (its scattered job went with them:
                    # "already forgotten"), or the connection to the scheduler was lost.
                    reason = getattr(e, "reason", None) or first_line(e) or type(e).__name__
                    raise WorkerError(
                        f"the cluster lost a batch ({reason}): did its workers or its "
                        "scheduler die?"
                    ) from None
                except SourceError as e:
                    raise self._as_given(e) from None
                nxt = next(queue, None)
                if nxt is not None:
                    pending.append(client.submit(annotate_tasks, job_future, nxt, pure=False))
                yield results
        finally:
            for fut in pending:
                fut.cancel()

    def _as_given(self, e: SourceError) -> SourceError:
        """``e`` naming its file as the user gave it, not as it was made for the workers."""
        for absolute, given in self._given:
            if e.file == absolute:
                e.file = given
            elif e.file is not None and e.file.startswith(absolute.rstrip(os.sep) + os.sep):
                e.file = os.path.join(given, e.file[len(absolute.rstrip(os.sep)) + 1 :])
            else:
                continue
            break
        return e

    def close(self) -> None:
        """Cancel what is queued, disconnect, and stop a local cluster."""
        super().close()
        try:
            self._client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()


def _absolute(job: Job) -> tuple[Job, list[tuple[str, str]]]:
    """``job`` with its local source and external mask paths absolute, and the pairs
    (absolute, as given) of the paths it changed."""
    source = job.source if is_url(job.source) else os.path.abspath(job.source)
    given = [(source, job.source)] if source != job.source else []
    external = job.external
    if external is not None:
        path = os.path.abspath(external.path)
        if path != external.path:
            given.append((path, external.path))
        external = dataclasses.replace(external, path=path)
    return dataclasses.replace(job, source=source, external=external), given


def _handshake(address: str) -> None:
    """Connect to ``address`` and exchange Dask's handshake within Dask's connect timeout.

    ``Client`` bounds the connection but not the handshake that follows it, so a server that
    accepts and never answers (a Dask dashboard's port, any other service) left the command
    waiting without a word. Raises ``OSError`` naming the wait."""
    import asyncio

    import dask.config
    import distributed
    from dask.utils import parse_timedelta

    dask_: Any = distributed  # untyped, as in run()
    seconds = parse_timedelta(dask.config.get("distributed.comm.timeouts.connect"), "s")
    args = dask_.Security().get_connection_args("client")

    async def exchange() -> None:
        comm = await dask_.comm.connect(address, timeout=seconds, **args)
        await comm.close()

    if _probe(address) == "refused":  # a wrong port: Dask would retry it until its timeout
        raise OSError("nothing listens there (connection refused)")
    # A loop of its own rather than asyncio.run, whose Ctrl-C handling, while it starts,
    # lets a CancelledError out; a Ctrl-C here raises KeyboardInterrupt as anywhere else.
    with sigint_deferred() as taken:  # a loop a Ctrl-C left half made warns at exit
        loop = asyncio.new_event_loop()
    if taken:
        loop.close()
        raise KeyboardInterrupt
    made: list[Any] = []  # the coroutines, closed at the end: one a Ctrl-C kept from
    try:  # starting would leave Python's "coroutine ... was never awaited" warning
        made.append(exchange())
        made.append(asyncio.wait_for(made[0], seconds))
        loop.run_until_complete(made[1])
    except asyncio.TimeoutError:
        # The connect and the handshake share the budget: which one ran out decides.
        if _probe(address) == "open":
            raise OSError(
                f"no Dask scheduler answered within {seconds:g} s (another service on that port?)"
            ) from None
        raise OSError(f"nothing accepted a connection within {seconds:g} s") from None
    finally:
        # Whole, even where a second Ctrl-C comes: cut short, it leaves Dask's own coroutine
        # to Python's "never awaited" warning (a Ctrl-C taken meanwhile is raised after).
        with sigint_deferred() as taken:
            pending = asyncio.all_tasks(loop)
            for task in pending:
                task.cancel()
            if pending:
                loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            loop.close()
            for coroutine in made:
                coroutine.close()
        if taken:
            raise KeyboardInterrupt


def _probe(address: str) -> str:
    """What a TCP connection to ``address`` (``tcp://`` or ``tls://``) meets now: "open",
    "refused" (nothing listens on the port) or "other" (no answer, another scheme, an
    address that does not parse)."""
    import socket

    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(address)
        if scheme not in ("tcp", "tls"):
            return "other"
        host, port = parse_host_port(location)
        with socket.create_connection((host, port), timeout=2):
            return "open"
    except ConnectionRefusedError:
        return "refused"
    except (OSError, ValueError):
        return "other"


def run(job: Job, tasks: Sequence[Task], *, scheduler: str) -> ClusterResults:
    """Label ``tasks`` on the cluster of ``scheduler`` (``local:N`` or an address); the
    results come back in the order given. Raises :class:`ClusterError` at once when the
    scheduler cannot be reached or the local cluster cannot start."""
    n = parse_local(scheduler)
    _quiet()
    try:
        import distributed
    except ImportError:
        raise ClusterError(
            f"--scheduler needs dask.distributed: {install_hint('cluster')}"
        ) from None
    # Untyped: dask.distributed ships no complete annotations.
    dask: Any = distributed
    cluster = None
    interrupted: list[int] = []
    try:
        if n is not None:
            # A Ctrl-C while the local cluster starts is taken once it has started, so that
            # it is closed (stopped half-way, Dask's exit hook fails on it with a traceback).
            # A connect to a remote scheduler stays interruptible.
            with sigint_deferred() as interrupted, _stderr_of_children_to_null():
                cluster = dask.LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.CRITICAL,
                    env={"RAYON_NUM_THREADS": "1"},
                )
            if interrupted:
                raise KeyboardInterrupt
            client = dask.Client(cluster)
        else:
            _handshake(scheduler)
            client = dask.Client(scheduler)
    except Exception as e:
        if cluster is not None:
            cluster.close()
        if interrupted:  # the workers took the Ctrl-C too, and failed to start
            raise KeyboardInterrupt from None
        what = "cannot start a local cluster" if n is not None else "cannot connect"
        raise ClusterError(f"--scheduler {scheduler}: {what}: {first_line(e)}") from None
    except KeyboardInterrupt:
        if cluster is not None:
            cluster.close()
        raise
    if n is None:
        # The scheduler's workers may run in another folder (or on another machine that
        # mounts the same paths): a relative path is made absolute here, where it was given.
        job, given = _absolute(job)
    try:
        return ClusterResults(client, cluster, job, tasks, given=given if n is None else ())
    except BaseException:
        client.close()
        if cluster is not None:
            cluster.close()
        raise
