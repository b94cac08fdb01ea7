"""Stopping a batch early: ``skip_cli.Stop`` from another thread, and Ctrl-C on the main
thread, end a call of ``annotate_many`` (or of the block call skip-annotate makes) within a
moment, with no labels, even where a huge window makes it take hours."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import skip_cli
from skip_cli import _core, _msk
from skip_cli.annotate_job import default_params
from skip_cli.exceptions import Stopped

HOURS = 2**40
"""A window at which one episode takes hours: only a stop ends the call."""


def episodes(n: int = 3, t: int = 150) -> list[tuple[np.ndarray, np.ndarray, None]]:
    rng = np.random.default_rng(1)
    return [
        (np.cumsum(rng.normal(size=(t, 3)), 0), np.cumsum(rng.normal(size=(t, 3)), 0), None)
        for _ in range(n)
    ]


def stopped_while_running(stop: skip_cli.Stop, call: object) -> BaseException | None:
    """Run ``call`` on a thread, set ``stop`` once it has run for a moment, and return what
    it raised; fails where it is still running a minute later."""
    raised: list[BaseException | None] = []

    def work() -> None:
        try:
            call()  # type: ignore[operator]
            raised.append(None)
        except BaseException as e:
            raised.append(e)

    thread = threading.Thread(target=work, daemon=True)
    thread.start()
    time.sleep(0.3)
    assert thread.is_alive(), "the call ended before the stop"
    stop.set()
    thread.join(60)
    assert not thread.is_alive(), "the call did not stop within a minute"
    return raised[0]


def test_a_stop_not_set_changes_nothing() -> None:
    eps = episodes()
    stop = skip_cli.Stop()
    for window in (16, 40):
        got = skip_cli.annotate_many(eps, window=window, stop=stop)
        want = skip_cli.annotate_many(eps, window=window)
        for g, w in zip(got, want, strict=True):
            assert np.array_equal(g.ratio, w.ratio) and np.array_equal(g.t_star, w.t_star)
    assert not stop.is_set()


def test_a_stop_set_before_the_call_gives_no_labels() -> None:
    stop = skip_cli.Stop()
    stop.set()
    assert stop.is_set()
    with pytest.raises(Stopped, match="stopped before the labels were finished"):
        skip_cli.annotate_many(episodes(), stop=stop)
    a = np.concatenate([e[0] for e in episodes()])
    params = _core.params_of(default_params())
    ends = np.array([150, 300, 450])
    with pytest.raises(Stopped):
        _msk.annotate_block(a, None, None, ends, params, None, stop)
    assert len(_msk.annotate_block(a, None, None, ends, params)[0]) == 450


def test_stopped_is_no_input_error() -> None:
    assert issubclass(Stopped, RuntimeError) and not issubclass(Stopped, ValueError)


def test_a_stop_from_another_thread_ends_a_call_that_takes_hours() -> None:
    stop = skip_cli.Stop()
    raised = stopped_while_running(
        stop, lambda: skip_cli.annotate_many(episodes(1), window=HOURS, stop=stop)
    )
    assert isinstance(raised, Stopped)

    stop = skip_cli.Stop()
    a, p, _ = episodes(1)[0]
    params = _core.params_of({**default_params(), "window": HOURS})
    ends = np.array([len(a)])
    raised = stopped_while_running(
        stop, lambda: _msk.annotate_block(a, p, None, ends, params, None, stop)
    )
    assert isinstance(raised, Stopped)


def _python(code: str, *, interrupt_after: float | None = None) -> tuple[int, str, str]:
    """Run ``code`` in a fresh interpreter (SIGINT at its default, and sent once it prints
    ``started`` and ``interrupt_after`` seconds pass, where given); fails where it has not
    ended within a minute."""
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        if interrupt_after is not None:
            assert proc.stdout is not None and proc.stdout.readline() == "started\n"
            time.sleep(interrupt_after)
            proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, out, err


_EPISODE = "import numpy as np, skip_cli, threading, time\n" + (
    "a = np.cumsum(np.random.default_rng(0).normal(size=(150, 3)), 0)\n"
)


def test_ctrl_c_leaves_the_callers_stop_as_it_was() -> None:
    code = _EPISODE + (
        "stop = skip_cli.Stop()\n"
        "print('started', flush=True)\n"
        "try:\n"
        f"    skip_cli.annotate_many([(a, a, None)], window={HOURS}, stop=stop)\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', stop.is_set(), flush=True)\n"
        "print(len(skip_cli.annotate_many([(a, a, None)], stop=stop)[0].key))\n"
    )
    rc, out, err = _python(code, interrupt_after=0.5)
    assert (rc, out) == (0, "interrupted False\n150\n"), err


def test_a_stop_from_another_thread_ends_a_call_on_the_main_thread() -> None:
    code = _EPISODE + (
        "stop = skip_cli.Stop()\n"
        "threading.Timer(0.5, stop.set).start()\n"
        "try:\n"
        f"    skip_cli.annotate_many([(a, a, None)], window={HOURS}, stop=stop)\n"
        "except skip_cli.exceptions.Stopped as e:\n"
        "    print(e)\n"
    )
    rc, out, err = _python(code)
    assert (rc, out) == (0, "stopped before the labels were finished\n"), err


def test_a_batch_on_a_daemon_thread_may_outlive_the_interpreter() -> None:
    """A batch off the main thread never takes the GIL again: the interpreter exiting
    under it is no panic."""
    code = _EPISODE + (
        f"run = lambda: skip_cli.annotate_many([(a, a, None)], window={HOURS})\n"
        "threading.Thread(target=run, daemon=True).start()\n"
        "time.sleep(0.5)\n"
        "print('exiting', flush=True)\n"
    )
    rc, out, err = _python(code)
    assert (rc, out) == (0, "exiting\n") and "panic" not in err, err


@pytest.mark.parametrize(
    "call",
    [
        "skip_cli.annotate_many([(a, a, None)])",
        "skip_cli.annotate(a, a)",
        "skip_cli.high_ratio(a)",
        "skip_cli.bend_score(a)",
    ],
)
def test_ctrl_c_on_the_main_thread_ends_a_call_that_takes_hours(call: str) -> None:
    code = _EPISODE + (
        "print('started', flush=True)\n"
        "try:\n"
        f"    {call[:-1]}, window={HOURS})\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', flush=True)\n"
    )
    rc, out, err = _python(code, interrupt_after=0.5)
    assert (rc, out) == (0, "interrupted\n"), err
