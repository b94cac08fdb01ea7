"""Ctrl-C on a terminal sends SIGINT to the whole process group: skip-annotate's worker
processes (a process pool's, or a local Dask cluster's) get it too. The command still ends
in one line, exit 130, and leaves either nothing or a partial run that ``--resume`` takes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from fixtures.make_fixtures import make_robomimic_many
from skip_cli.labels import partial_path, read_manifest
from tests.conftest import REPO, interrupt_when_the_replaced_output_goes


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_robomimic_many(tmp_path_factory.mktemp("interrupt") / "many.hdf5", 640)


def _children(pid: int) -> list[int]:
    """Every process below ``pid`` (Linux /proc)."""
    found = []
    todo = [pid]
    while todo:
        parent = todo.pop()
        for task in Path(f"/proc/{parent}/task").glob("*"):
            try:
                kids = [int(k) for k in (task / "children").read_text().split()]
            except OSError:
                continue
            found += kids
            todo += kids
    return found


def _batch_running(pid: int) -> bool:
    """Whether ``pid`` or a process below it runs a batch in the core (its thread is named
    ``msk-batch``)."""
    for p in [pid, *_children(pid)]:
        for comm in Path(f"/proc/{p}/task").glob("*/comm"):
            try:
                if comm.read_text().strip() == "msk-batch":
                    return True
            except OSError:
                continue
    return False


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    """Whether ``pid`` is a process that has not exited (a zombie has)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def _still_alive(pids: list[int], *, within: float) -> list[int]:
    """The processes of ``pids`` still alive once they had ``within`` seconds to exit."""
    deadline = time.monotonic() + within
    while (alive := [p for p in pids if _alive(p)]) and time.monotonic() < deadline:
        time.sleep(0.05)
    return alive


def interrupted_once_workers_start(out: Path, *args: object, workers: int) -> str:
    """Start skip-annotate in its own process group, send the group SIGINT as soon as
    ``workers`` processes have started below it, and return its standard error."""
    return interrupted_once(out, *args, ready=lambda pid: len(_children(pid)) >= workers)


def interrupted_once(
    out: Path,
    *args: object,
    ready: Callable[[int], bool],
    signum: int = signal.SIGINT,
    group: bool = True,
) -> str:
    """Start skip-annotate in its own process group, send the group (or, ``group`` false,
    the command alone) ``signum`` as soon as ``ready(pid)``, and return its standard error
    once it exits, with 130 for a SIGINT and 143 for a SIGTERM (failing, where it has not
    within two minutes, or left a process below it running, with a dump of its threads)."""
    code = (
        # SIGUSR1 dumps every thread's stack: what a run that does not exit waits on.
        "import faulthandler, signal; faulthandler.register(signal.SIGUSR1, all_threads=True)\n"
        "from skip_cli.commands.annotate import main; main()"
    )

    def default_sigint() -> None:  # CI shells may start the tests with SIGINT ignored
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    proc = subprocess.Popen(
        [sys.executable, "-c", code, *map(str, args), "--out", str(out), "--quiet"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=default_sigint,
    )
    try:
        deadline = time.monotonic() + 60
        while not ready(proc.pid) and proc.poll() is None:
            assert time.monotonic() < deadline, "never ready to be interrupted"
            time.sleep(0.02)
        below = _children(proc.pid)
        (os.killpg if group else os.kill)(proc.pid, signum)
        try:
            _, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGUSR1)
            time.sleep(2)
            os.killpg(proc.pid, signal.SIGKILL)
            _, err = proc.communicate()
            pytest.fail(f"still running 2 minutes after the Ctrl-C; its threads:\n{err}")
        # Dying takes a moment (the resource tracker of the process pool, say).
        assert not _still_alive(below, within=10), "processes left running"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == (143 if signum == signal.SIGTERM else 130), err
    return err


def assert_one_line_and_nothing_half_done(err: str, out: Path, word: str = "interrupted") -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"skip-annotate: {word}; "), err
    assert not out.exists()
    partial = partial_path(out)
    if "nothing was written" in lines[0]:
        assert not partial.exists()
    else:
        assert read_manifest(out) is not None and str(partial) in lines[0]


@pytest.mark.parametrize("window", ["16", str(2**40)])
def test_ctrl_c_while_pool_workers_start(source: Path, tmp_path: Path, window: str) -> None:
    """At a huge window the batches the starting workers took run for hours: they are
    ended, not waited for."""
    out = tmp_path / "labels.zarr"
    args = [source, "--workers", "2", "--window", window]
    err = interrupted_once_workers_start(out, *args, workers=2)
    assert_one_line_and_nothing_half_done(err, out)


def test_ctrl_c_while_the_last_batch_runs_in_a_worker(tmp_path: Path) -> None:
    """The batch waited on when the Ctrl-C comes (here the last, the only one left) has its
    worker ended too."""
    import h5py
    import numpy as np

    path = tmp_path / "two.hdf5"
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        for i, frames in enumerate([10, 100_000]):  # the second takes hours at W = 5000
            f[f"data/demo_{i}/actions"] = np.cumsum(rng.normal(size=(frames, 3)), 0)
    out = tmp_path / "labels.zarr"
    since: list[float] = []

    def first_written(pid: int) -> bool:
        """Three seconds after the batches start: the first (10 frames) is long done."""
        if not since and _batch_running(pid):
            since.append(time.monotonic())
        return bool(since) and time.monotonic() > since[0] + 3

    args = [path, "--workers", "2", "--window", "5000"]
    err = interrupted_once(out, *args, ready=first_written)
    assert_one_line_and_nothing_half_done(err, out)


def test_closing_results_never_iterated_ends_the_workers(source: Path) -> None:
    import threading

    from skip_cli.annotate_job import Job, Task, default_params, run

    job = Job(source=str(source), format="hdf5", params={**default_params(), "window": 2**40})
    results = run(job, [Task(i) for i in range(8)], workers=2)
    deadline = time.monotonic() + 60
    while not _batch_running(os.getpid()):
        assert time.monotonic() < deadline, "no batch started"
        time.sleep(0.02)
    # The pool's workers (this process's resource tracker lives on, as it should).
    below = [p for p in _children(os.getpid()) if "resource_tracker" not in _cmdline(p)]
    assert below
    closing = threading.Thread(target=results.close, daemon=True)
    closing.start()
    closing.join(60)
    assert not closing.is_alive(), "close() waited for the running batches"
    assert not [p for p in below if _alive(p)]


@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_stops_a_batch_that_a_huge_window_makes_take_hours(
    source: Path, tmp_path: Path, workers: str
) -> None:
    """SPEC allows any window: at 2^40 one episode takes hours. A Ctrl-C stops the batch in
    the core (one process) or ends the worker processes running one, instead of waiting."""
    out = tmp_path / "labels.zarr"
    args = [source, "--window", str(2**40), "--workers", workers]
    err = interrupted_once(out, *args, ready=_batch_running)
    assert_one_line_and_nothing_half_done(err, out)
    assert err.strip() == "skip-annotate: interrupted; nothing was written"


def test_ctrl_c_while_a_local_cluster_starts(source: Path, tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    out = tmp_path / "labels.zarr"
    err = interrupted_once_workers_start(out, source, "--scheduler", "local:2", workers=2)
    assert_one_line_and_nothing_half_done(err, out)


@pytest.mark.parametrize("again", [None, 0.002, 0.02], ids=["once", "twice-2ms", "twice-20ms"])
def test_ctrl_c_while_connecting_to_a_silent_scheduler(
    source: Path, tmp_path: Path, again: float | None
) -> None:
    """A connect to a remote scheduler is not deferred: a Ctrl-C ends it at once, long
    before Dask's connect timeout, even where the peer accepts and never answers. A second
    Ctrl-C right after (``again`` seconds) cut the line in two, or ended the process with
    Python's shutdown report."""
    pytest.importorskip("distributed")
    import socket

    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
        code = "from skip_cli.commands.annotate import main; main()"
        args = [str(source), "--scheduler", address, "--out", str(tmp_path / "l.zarr")]
        proc = subprocess.Popen(
            [sys.executable, "-c", code, *args, "--quiet"],
            cwd=REPO,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        try:
            listener.settimeout(60)
            peer, _ = listener.accept()  # the client is connecting now
            os.killpg(proc.pid, signal.SIGINT)
            if again is not None:
                time.sleep(again)
                if proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGINT)
            _, err = proc.communicate(timeout=20)  # not the 30 s of Dask's connect timeout
            peer.close()
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["skip-annotate: interrupted; nothing was written"]


def test_ctrl_c_after_the_rename_says_the_store_is_complete(
    source: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With --overwrite the store replaced is removed after the new one is in place; a
    Ctrl-C then leaves a complete store, and the line says so and where the old one is."""
    from typer.testing import CliRunner

    from skip_cli import labels
    from skip_cli.commands.annotate import app

    out = tmp_path / "labels.zarr"
    args = [str(source), "--out", str(out), "--workers", "1", "--episodes", "0:20"]
    assert CliRunner().invoke(app, args).exit_code == 0
    interrupt_when_the_replaced_output_goes(monkeypatch)
    result = CliRunner().invoke(app, [*args, "--overwrite", "--episodes", "0:30"])
    assert result.exit_code == 130, result.output
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"skip-annotate: interrupted; {out} was written in full; ")
    (old,) = tmp_path.glob("labels.zarr.old-*")
    assert str(old) in line
    assert len(labels.open(out)) == 30 and len(labels.open(old)) == 20


def test_sigint_deferred_records_and_restores(tmp_path: Path) -> None:
    import threading

    from skip_cli._interrupt import sigint_deferred

    before = signal.getsignal(signal.SIGINT)
    with sigint_deferred() as taken:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
    assert taken == [signal.SIGINT]
    assert signal.getsignal(signal.SIGINT) is before
    assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, set())
    # A SIGINT set to be ignored stays ignored: nothing is recorded, nothing raised.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with sigint_deferred() as taken:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
        assert taken == [] and signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)
    # Off the main thread the handler is not touched (Python allows it only there).
    seen: list[object] = []

    def other() -> None:
        with sigint_deferred() as taken:
            seen.append(signal.getsignal(signal.SIGINT))
        seen.append(taken)

    thread = threading.Thread(target=other)
    thread.start()
    thread.join()
    assert seen == [before, []]


def test_a_ctrl_c_whose_keyboard_interrupt_is_lost_still_stops_the_batch() -> None:
    """Python ignores a KeyboardInterrupt raised in a weakref callback of the garbage
    collector's: skip-annotate then waited for a batch of hours. The SIGINT sets the run's
    stop too, and a batch stopped so raises the interrupt where its result is awaited."""
    from concurrent.futures import Future

    import skip_cli
    from skip_cli._interrupt import sigint_sets
    from skip_cli.annotate_job import _batch_result
    from skip_cli.exceptions import Stopped

    lost: list[int] = []
    before = signal.signal(signal.SIGINT, lambda signum, _frame: lost.append(signum))
    try:
        stop = skip_cli.Stop()
        with sigint_sets(stop):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
        assert lost == [signal.SIGINT] and stop.is_set()
        assert signal.getsignal(signal.SIGINT) is not before  # the recorder is back
    finally:
        signal.signal(signal.SIGINT, before)
    fut: Future[list[object]] = Future()
    fut.set_exception(Stopped("stopped before the labels were finished"))
    with pytest.raises(KeyboardInterrupt):
        _batch_result(fut, skip_cli.Stop())  # type: ignore[arg-type]
    waiting: Future[list[object]] = Future()  # a batch that never ends, its stop set
    with pytest.raises(KeyboardInterrupt):
        _batch_result(waiting, stop)  # type: ignore[arg-type]


def test_python_s_report_of_a_lost_interrupt_is_left_out(monkeypatch: pytest.MonkeyPatch) -> None:
    """The interrupt lost in a weakref callback printed ten lines ("Exception ignored in
    ...") before the command's one; with the run's stop set it is raised again anyway."""
    import weakref

    import skip_cli
    from skip_cli._interrupt import sigint_sets

    reported: list[type[BaseException]] = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: reported.append(type(u.exc_value)))

    class Held:
        pass

    def lose(error: BaseException) -> None:
        def callback(_ref: object) -> None:
            raise error

        held = Held()
        ref = weakref.ref(held, callback)
        del held  # the callback runs here, and Python cannot raise its exception
        assert ref() is None

    stop = skip_cli.Stop()
    with sigint_sets(stop):
        lose(KeyboardInterrupt())  # no Ctrl-C taken yet: reported
        stop.set()
        lose(KeyboardInterrupt())  # the run's own, lost: left out
        lose(ValueError("other"))  # anything else: reported
    lose(KeyboardInterrupt())  # after the block: the hook is the earlier one again
    assert reported == [KeyboardInterrupt, ValueError, KeyboardInterrupt]


def test_a_killed_run_takes_its_worker_processes_with_it(source: Path, tmp_path: Path) -> None:
    """SIGKILL leaves no one to stop the pool: its workers waited on their pipes for ever
    (re-parented to init). Each now dies with its parent (Linux's PR_SET_PDEATHSIG)."""
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux's")
    code = "from skip_cli.commands.annotate import main; main()"
    args = [str(source), "--window", str(2**40), "--workers", "2", "--out", str(tmp_path / "l")]
    proc = subprocess.Popen(
        [sys.executable, "-c", code, *args, "--quiet"],
        cwd=REPO,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    below: list[int] = []
    try:
        deadline = time.monotonic() + 60
        while not _batch_running(proc.pid):
            assert time.monotonic() < deadline and proc.poll() is None, "no batch started"
            time.sleep(0.02)
        below = _children(proc.pid)
        assert below
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert not _still_alive(below, within=20), "worker processes outlived their parent"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        for p in below:
            if _alive(p):
                os.kill(p, signal.SIGKILL)


@pytest.mark.parametrize("workers", ["1", "2"])
@pytest.mark.parametrize("group", [False, True], ids=["command", "group"])
def test_sigterm_is_taken_as_a_ctrl_c(
    source: Path, tmp_path: Path, workers: str, group: bool
) -> None:
    """A SIGTERM (``kill``, ``timeout``, a batch scheduler ending the job), to the command
    alone or to its whole process group, workers included, stops the run as a Ctrl-C does:
    one line that says "terminated", exit 143, no worker left; it had been a silent death
    (exit -15)."""
    out = tmp_path / "labels.zarr"
    args = [source, "--window", str(2**40), "--workers", workers]
    err = interrupted_once(out, *args, ready=_batch_running, signum=signal.SIGTERM, group=group)
    assert_one_line_and_nothing_half_done(err, out, word="terminated")
    assert err.strip() == "skip-annotate: terminated; nothing was written"


def test_sigterm_keeps_the_durable_episodes_for_resume(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Episodes made durable before a SIGTERM stay in ``<out>.partial`` for ``--resume``."""
    import h5py
    import numpy as np

    from skip_cli.labels import KILL_ENV, kept_episodes

    monkeypatch.setenv(KILL_ENV, "never")  # a checkpoint after every batch, and no kill

    path = tmp_path / "slow.hdf5"
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        for i in range(300):  # two batches of 128 episodes, then one that takes hours
            frames = 100 if i == 299 else 1  # one frame is instant at any window
            f[f"data/demo_{i}/actions"] = np.cumsum(rng.normal(size=(frames, 3)), 0)
    out = tmp_path / "labels.zarr"

    def some_durable(pid: int) -> bool:
        return kept_episodes(read_manifest(out)) >= 128

    args = [path, "--window", str(2**40), "--workers", "1"]
    err = interrupted_once(out, *args, ready=some_durable, signum=signal.SIGTERM, group=False)
    assert_one_line_and_nothing_half_done(err, out, word="terminated")
    assert "run again with --resume" in err
    assert kept_episodes(read_manifest(out)) in (128, 256)


def _signal_setup_exit(setup: str, then: str = "os.kill(os.getpid(), signal.SIGTERM)") -> int:
    """The exit status of a Python process that runs ``setup``, takes SIGTERM as a Ctrl-C
    and runs ``then`` (sends itself a SIGTERM); 7 where it is still running 5 s later."""
    code = (
        "import os, signal, sys, time\n"
        "from skip_cli._interrupt import sigterm_as_sigint\n"
        f"{setup}\n"
        "sigterm_as_sigint()\n"
        f"{then}\n"
        "time.sleep(5)\n"
        "raise SystemExit(7)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
    return done.returncode


def test_sigterm_kills_where_sigint_is_ignored() -> None:
    """A background job of a shell script ignores SIGINT: a SIGTERM is not lost with it, but
    ends the process as it always did."""
    assert _signal_setup_exit("signal.signal(signal.SIGINT, signal.SIG_IGN)") == -signal.SIGTERM


def test_a_sigterm_the_caller_ignores_stays_ignored() -> None:
    assert _signal_setup_exit("signal.signal(signal.SIGTERM, signal.SIG_IGN)") == 7


def test_sigterm_raises_keyboard_interrupt_where_sigint_does() -> None:
    code = "sys.excepthook = lambda *a: sys.exit(9)"  # KeyboardInterrupt: 9
    assert _signal_setup_exit(code) == 9


def test_a_second_sigterm_ends_the_process() -> None:
    """The first is taken as a Ctrl-C (here, recorded as one by a block that must not stop
    half-way); a second kills, as a scheduler's or an impatient user's second means."""
    setup = "signal.signal(signal.SIGINT, lambda *a: None)"
    twice = "os.kill(os.getpid(), signal.SIGTERM); time.sleep(0.2); os.kill(os.getpid(), 15)"
    assert _signal_setup_exit(setup, then=twice) == -signal.SIGTERM


def test_a_sigterm_lost_in_a_weakref_callback_is_raised_again() -> None:
    """Python drops an exception raised in a garbage collector's callback: the SIGTERM's
    KeyboardInterrupt was lost there, and the command ran on (for hours at a huge window).
    No scheduler sends a second Ctrl-C: the interrupt is raised again in the main thread."""
    setup = (
        "import weakref\n"
        "sys.excepthook = lambda *a: sys.exit(9)  # KeyboardInterrupt: 9\n"
        "class A: pass\n"
        "a = A()\n"
        "def cb(_): os.kill(os.getpid(), signal.SIGTERM); time.sleep(1)\n"
        "r = weakref.ref(a, cb)"
    )
    assert _signal_setup_exit(setup, then="del a") == 9
