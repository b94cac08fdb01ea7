"""Ctrl-C around the few steps that must not stop half-way: starting worker processes, and
putting a finished store in place."""

from __future__ import annotations

import contextlib
import signal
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
