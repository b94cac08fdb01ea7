"""Ctrl-C around the few steps that must not stop half-way: starting worker processes, and
putting a finished store in place."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from typing import Any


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
