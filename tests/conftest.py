"""Shared test helpers: where the shared data lives and how to compare with the golden."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
DATA = SHARED / "data"
GOLDEN = SHARED / "golden"

FLOAT_REL = 1e-9
FLOAT_ABS = 1e-12


def need(path: Path) -> Path:
    """Skip the test, with the reason, where a shared file is absent."""
    if not path.exists():
        pytest.skip(f"{path} is not present (the shared data lives beside the checkout)")
    return path


def assert_close(got: np.ndarray, want: np.ndarray, what: str) -> None:
    got = np.asarray(got, dtype=np.float64)
    want = np.asarray(want, dtype=np.float64)
    assert got.shape == want.shape, f"{what}: shape {got.shape} != {want.shape}"
    np.testing.assert_allclose(got, want, rtol=FLOAT_REL, atol=FLOAT_ABS, err_msg=what)


def assert_exact(got: np.ndarray, want: np.ndarray, what: str) -> None:
    got = np.asarray(got)
    want = np.asarray(want)
    assert got.shape == want.shape, f"{what}: shape {got.shape} != {want.shape}"
    np.testing.assert_array_equal(got, want, err_msg=what)


def assert_store_matches_golden(store: Any, golden: Any, what: str) -> None:
    """A labels store read back (:func:`skip_cli.labels.open`) equals a golden ``.npz``:
    names in order; per episode, ratio and bend as the store's float32 within the float
    tolerance, every integer and boolean array exactly, the threshold (NaN as NaN)."""
    import math

    assert store.names == [str(n) for n in golden["episodes"]]
    for ep in store:
        g = {k.split("/", 1)[1]: golden[k] for k in golden.files if k.startswith(f"{ep.name}/")}
        where = f"{what}/{ep.name}"
        assert_close(ep.ratio, g["ratio"].astype(np.float32), f"{where} ratio")
        assert_close(ep.bend, g["bend"].astype(np.float32), f"{where} bend")
        assert_exact(ep.key, g["key"], f"{where} key")
        assert_exact(ep.keyframe, g["keyframe"], f"{where} keyframe")
        assert_exact(ep.next_key_start, g["next_key_start"], f"{where} next_key_start")
        assert_exact(ep.t_star, g["t_star"], f"{where} t_star")
        assert_exact(ep.segments, g["segments"].reshape(-1, 2), f"{where} segments")
        if math.isnan(float(g["threshold"])):
            assert math.isnan(ep.threshold), f"{where} threshold"
        else:
            assert_close(np.float64(ep.threshold), g["threshold"], f"{where} threshold")


def run_annotate(
    *args: object, kill: str | None = None, extra_env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    """``skip-annotate ARGS --quiet`` in a subprocess (so SIGKILL and worker pools are real),
    with the writer's test kill hook set only where ``kill`` is given."""
    from skip_cli.labels import KILL_ENV

    env = {k: v for k, v in os.environ.items() if k != KILL_ENV}
    env.update(extra_env or {})
    if kill is not None:
        env[KILL_ENV] = kill
    code = "from skip_cli.commands.annotate import main; main()"
    return subprocess.run(
        [sys.executable, "-c", code, *(str(a) for a in args), "--quiet"],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def store_contents(
    path: Path,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, np.ndarray[Any, Any]]]:
    """A zarr store's group attributes, each array's attributes, and each array's values."""
    import zarr

    group = zarr.open_group(str(path), mode="r")
    arrays = {}
    array_attrs = {}
    for name, node in group.members(max_depth=None):
        if isinstance(node, zarr.Array):
            arrays[name] = np.asarray(node[...])
            array_attrs[name] = dict(node.attrs.asdict())
    return dict(group.attrs.asdict()), array_attrs, arrays


def interrupt_when_the_replaced_output_goes(monkeypatch: pytest.MonkeyPatch) -> None:
    """A Ctrl-C while an output that ``--overwrite`` replaced (moved aside to
    ``<out>.old-*``) is being removed, after the new output is in place."""
    from skip_cli import labels

    remove = labels._remove

    def interrupted(path: Path) -> None:
        if ".old-" in path.name:
            raise KeyboardInterrupt
        remove(path)

    monkeypatch.setattr(labels, "_remove", interrupted)


@pytest.fixture(autouse=True)
def _signal_handlers_left_as_found() -> Any:
    """Every test leaves this process's SIGINT and SIGTERM handlers as it found them: a
    command's signal setup run in the test process (a Typer callback once) changed them for
    every later test and for the processes they start, which inherit an ignored SIGINT."""
    import signal

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    after = {s: signal.getsignal(s) for s in before}
    for s, handler in before.items():
        signal.signal(s, handler)
    assert after == before, f"a test changed the signal handlers: {before} -> {after}"
