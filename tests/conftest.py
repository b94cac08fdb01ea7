"""Shared test helpers: where the shared data lives and how to compare with the golden."""

from __future__ import annotations

from pathlib import Path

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
