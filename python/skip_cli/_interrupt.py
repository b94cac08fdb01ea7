"""Ctrl-C around the few steps that must not stop half-way: starting worker processes, and
putting a finished store in place; and SIGTERM, taken as a Ctrl-C."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any, NoReturn

_terminated = False
_command = False  # set by a command's console script (not where a test or a user calls in)


def sigterm_as_sigint() -> None:
    """Take a SIGTERM (``kill``, ``timeout``, a batch scheduler ending a job, ``docker stop``)
    as a Ctrl-C: it goes to the SIGINT handler in place when it comes, so the same clean-up
    runs (a resumable store kept, temporary files removed, worker processes ended), and the
    command says "terminated" and exits 143 (see :func:`stopped`).

    A second SIGTERM ends the process at once, as SIGTERM did before: no scheduler or
    ``timeout`` presses Ctrl-C again where the first was lost (Python drops an exception
    raised in a garbage collector's callback, "Exception ignored in ..."), so such a lost
    interrupt is raised again where it can propagate. The worker processes a command starts
    keep SIGTERM's default (the command ends them with one). Where SIGINT is ignored (a
    background job of a shell script) or handled outside Python, a SIGTERM kills the process
    as before; a SIGTERM the caller set to be ignored, or handled, is left as it is. Called
    in a command's main thread, first."""
    global _terminated, _command
    _terminated = False
    if threading.current_thread() is not threading.main_thread():
        return
    _command = True
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        return

    def handler(signum: int, frame: Any) -> Any:
        global _terminated
        current = signal.getsignal(signal.SIGINT)
        if _terminated or not callable(current):
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.raise_signal(signal.SIGTERM)
            return None
        _terminated = True
        return current(signal.SIGINT, frame)

    previous_hook = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        lost = isinstance(unraisable.exc_value, KeyboardInterrupt) and _terminated
        if lost and hasattr(signal, "pthread_kill"):
            # A SIGINT to the main thread once this hook has returned: raised here, it would
            # be lost again. (A block that defers SIGINT holds it, as it holds a Ctrl-C.)
            main = threading.main_thread().ident
            assert main is not None
            threading.Timer(0.05, signal.pthread_kill, (main, signal.SIGINT)).start()
            return
        previous_hook(unraisable)

    signal.signal(signal.SIGTERM, handler)
    sys.unraisablehook = hook


def stopped(command: str, left: str | None = None) -> NoReturn:
    """Say that ``command`` stopped on a signal, and what it ``left``, and exit: "interrupted"
    and 130 for a Ctrl-C, "terminated" and 143 once a SIGTERM came (128 plus the signal,
    as a shell reports it)."""
    import typer

    word, code = ("terminated", 143) if _terminated else ("interrupted", 130)
    if _command and threading.current_thread() is threading.main_thread():
        # The process is ending: a second Ctrl-C no longer cuts this line in two, or ends
        # it with a traceback from Python's own shutdown.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.stderr.write(f"{command}: {word}" + (f"; {left}" if left else "") + "\n")
    sys.stderr.flush()
    raise typer.Exit(code)


class InterruptedAfterWriting(KeyboardInterrupt):
    """A Ctrl-C taken once the output was in place: it is complete; ``leftover`` (the store
    it replaced, being removed) may be left behind."""

    def __init__(self, leftover: str | None = None) -> None:
        super().__init__(leftover)
        self.leftover = leftover


@contextlib.contextmanager
def sigint_deferred() -> Iterator[list[int]]:
    """Run the block to its end whatever Ctrl-C does, and tell whether one came.

    While the block runs, SIGINT is blocked in this thread, so the processes and threads it
    starts inherit the block and a Ctrl-C on the terminal (sent to the whole process group)
    reaches this process alone, which stops them; their own KeyboardInterrupt tracebacks
    would bury the command's one line. In the main thread, a SIGINT this process takes
    meanwhile is recorded in the list yielded rather than raised, so nothing is left
    half-done: the caller cleans up and raises KeyboardInterrupt. A SIGINT set to be ignored
    (or handled outside Python) is left as it is."""
    taken: list[int] = []
    previous: Any = None
    if threading.current_thread() is threading.main_thread():
        current = signal.getsignal(signal.SIGINT)
        if current is not None and current is not signal.SIG_IGN:
            previous = current
            signal.signal(signal.SIGINT, lambda signum, _frame: taken.append(signum))
    mask = None
    if hasattr(signal, "pthread_sigmask"):
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield taken
    finally:
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a held SIGINT is taken here
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def sigint_sets(stop: Any) -> Iterator[None]:
    """While the block runs, a SIGINT taken by the main thread sets ``stop`` (a
    :class:`skip_cli.Stop`) before the handler in place raises ``KeyboardInterrupt``.

    Python ignores an exception raised where it cannot propagate, a weakref callback of the
    garbage collector's, say ("Exception ignored in ..."): a Ctrl-C landing there was lost,
    and the command waited for a batch that a huge window makes take hours. With the flag
    set, that batch gives up all the same (its caller then raises the lost interrupt). Off
    the main thread, or where SIGINT is ignored or handled outside Python, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    current = signal.getsignal(signal.SIGINT)
    if not callable(current):
        yield
        return

    def handler(signum: int, frame: Any) -> Any:
        stop.set()
        return current(signum, frame)

    previous_hook = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        # Python's report of the interrupt it lost is ten lines before the command's one;
        # the flag is set, so the interrupt is raised again where it can propagate.
        if isinstance(unraisable.exc_value, KeyboardInterrupt) and stop.is_set():
            return
        previous_hook(unraisable)

    signal.signal(signal.SIGINT, handler)
    sys.unraisablehook = hook
    try:
        yield
    finally:
        if sys.unraisablehook is hook:
            sys.unraisablehook = previous_hook
        if signal.getsignal(signal.SIGINT) is handler:
            signal.signal(signal.SIGINT, current)
