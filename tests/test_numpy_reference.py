"""The NumPy baseline of the benchmark (benchmarks/numpy_msk.py) agrees with the Rust core."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

import skip_cli
from benchmarks.numpy_msk import (
    annotate,
    bend_score,
    dct2_matrix,
    high_ratio,
    high_ratio_direct,
    high_ratio_folded,
    high_ratio_naive,
    median,
    quantile,
)
from tests.conftest import GOLDEN, assert_close, assert_exact

FIELDS_CLOSE = ("ratio", "bend")
FIELDS_EXACT = ("keyframe", "key", "next_key_start", "t_star", "segments")


def _assert_same(got: Any, want: Any) -> None:
    for name in FIELDS_CLOSE:
        assert_close(getattr(got, name), getattr(want, name), name)
    for name in FIELDS_EXACT:
        assert_exact(getattr(got, name), getattr(want, name), name)
    if math.isnan(want.threshold):
        assert math.isnan(got.threshold)
    else:
        assert_close(np.float64(got.threshold), np.float64(want.threshold), "threshold")


def _msk_cases() -> list[dict[str, Any]]:
    path = GOLDEN / "cases.json"
    if not path.exists():
        return []
    cases = json.loads(path.read_text())["cases"]
    return [c for c in cases if c["params"].get("labeler", "msk") == "msk"]


MSK_CASES = _msk_cases()


@pytest.mark.skipif(not MSK_CASES, reason=f"{GOLDEN / 'cases.json'} is not present")
@pytest.mark.parametrize("case", MSK_CASES, ids=[c["name"] for c in MSK_CASES])
def test_golden_case(case: dict[str, Any]) -> None:
    inputs = case["inputs"]
    actions = np.asarray(inputs["actions"])
    if case["name"].startswith("float32"):
        actions = actions.astype(np.float32)
    positions = None if inputs["positions"] is None else np.asarray(inputs["positions"])
    gripper = None if inputs["gripper"] is None else np.asarray(inputs["gripper"])
    params = {k: v for k, v in case["params"].items() if k != "labeler"}
    got = annotate(actions, positions, gripper, **params)
    _assert_same(got, skip_cli.annotate(actions, positions, gripper, **params))
    assert_close(got.ratio, np.asarray(case["expected"]["ratio"]), "golden ratio")
    assert_exact(got.key, np.asarray(case["expected"]["key"], dtype=bool), "golden key")


def _random_episode(
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """A random walk of 1..400 frames with stops and a binary gripper, some signals absent."""
    t_len = int(rng.integers(1, 401))
    d = int(rng.integers(1, 9))
    steps = rng.normal(scale=rng.uniform(0.01, 1.0), size=(t_len, d))
    steps += 0.05 * np.sin(np.linspace(0, rng.uniform(1, 20), t_len))[:, None]
    for _ in range(int(rng.integers(0, 4))):
        # Stops: stretches of sensor noise only. Not exact zeros: there, windows holding one
        # isolated step have mathematically equal ratios whose last bits, and so the strict
        # `r > tau` of step 5, depend on each implementation's rounding.
        s, n = int(rng.integers(0, t_len)), int(rng.integers(1, 30))
        steps[s : s + n] *= 1e-2
    actions = np.cumsum(steps, axis=0)
    toggles = np.sort(rng.integers(0, t_len, size=int(rng.integers(0, 5))))
    grip = (np.searchsorted(toggles, np.arange(t_len), side="right") % 2).astype(np.float64)
    if d > 1 and rng.random() < 0.5:
        actions[:, -1] = grip
    positions = None
    if rng.random() < 0.75:
        positions = np.cumsum(steps[:, :3] if d >= 3 else rng.normal(size=(t_len, 3)), axis=0)
    gripper: np.ndarray | None = None
    u = rng.random()
    if u < 0.5:
        gripper = grip * 0.08
    elif u < 0.7:
        gripper = np.stack([grip, rng.permutation(grip)], axis=1)
    if rng.random() < 0.2:
        actions = actions.astype(np.float32)
    return actions, positions, gripper


def _random_params(rng: np.random.Generator) -> dict[str, Any]:
    params: dict[str, Any] = {"window": int(rng.integers(2, 34))}
    if rng.random() < 0.5:
        params.update(
            q=float(rng.uniform(0, 1)),
            min_len=int(rng.integers(0, 7)),
            bend_cutoff=float(rng.uniform(0, 1)),
            bend_q=float(rng.uniform(0, 1)),
            bend_expand=int(rng.integers(0, 5)),
            keyframe_radius=int(rng.integers(0, 8)),
            exclude_head=float(rng.uniform(0, 0.5)),
            stop_frac=float(rng.uniform(0, 0.5)),
            use_bend=bool(rng.random() < 0.8),
            use_keyframes=bool(rng.random() < 0.8),
        )
    return params


@pytest.mark.parametrize("seed", range(120))
def test_random_episode(seed: int) -> None:
    rng = np.random.default_rng(seed)
    actions, positions, gripper = _random_episode(rng)
    params = _random_params(rng)
    got = annotate(actions, positions, gripper, **params)
    _assert_same(got, skip_cli.annotate(actions, positions, gripper, **params))
    assert len(got.key) == len(actions)


@pytest.mark.parametrize("t_len", [1, 2, 3, 5, 17])
@pytest.mark.parametrize("window", [2, 3, 16, 33])
def test_short_episodes(t_len: int, window: int) -> None:
    rng = np.random.default_rng(t_len * 100 + window)
    actions = np.cumsum(rng.normal(size=(t_len, 4)), axis=0)
    positions = np.cumsum(rng.normal(size=(t_len, 3)), axis=0)
    gripper = (np.arange(t_len) >= t_len // 2).astype(np.float64)
    for p, g in [(positions, gripper), (None, None)]:
        got = annotate(actions, p, g, window=window)
        _assert_same(got, skip_cli.annotate(actions, p, g, window=window))


@pytest.mark.parametrize("seed", range(20))
def test_signals_alone(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    actions, positions, _ = _random_episode(rng)
    window = int(rng.integers(2, 34))
    ratio = high_ratio(actions, window=window)
    assert_close(ratio, skip_cli.high_ratio(actions, window=window), "high_ratio")
    assert_close(ratio, high_ratio_naive(actions, window=window), "high_ratio vs naive")
    assert_close(ratio, high_ratio_direct(actions, window=window), "high_ratio vs direct")
    assert_close(ratio, high_ratio_folded(actions, window=window, block=7), "high_ratio vs folded")
    if positions is not None:
        assert_close(
            bend_score(positions, window=window),
            skip_cli.bend_score(positions, window=window),
            "bend_score",
        )


@pytest.mark.parametrize("seed", range(10))
def test_direct_pipeline_agrees_with_the_core(seed: int) -> None:
    # The spec-transcribed NumPy (the benchmark's second baseline) labels as the core does.
    rng = np.random.default_rng(2000 + seed)
    actions, positions, gripper = _random_episode(rng)
    got = annotate(actions, positions, gripper, direct=True)
    _assert_same(got, skip_cli.annotate(actions, positions, gripper))


@pytest.mark.parametrize("w", [2, 3, 8, 15, 16, 33])
def test_dct_basis_is_scipy_orthonormal_dct2(w: int) -> None:
    fft = pytest.importorskip("scipy.fft")
    x = np.random.default_rng(w).normal(size=(w, 4))
    np.testing.assert_allclose(dct2_matrix(w) @ x, fft.dct(x, type=2, norm="ortho", axis=0))
    np.testing.assert_allclose(dct2_matrix(w) @ dct2_matrix(w).T, np.eye(w), atol=1e-12)


def test_empty_episode() -> None:
    got = annotate(np.zeros((0, 3)))
    assert len(got.key) == 0
    assert got.segments.shape == (0, 2)
    assert math.isnan(got.threshold)


@pytest.mark.parametrize("seed", range(10))
def test_quantile_and_median_are_numpys(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for n in (1, 2, 3, 4, 7, 10, 300, 301):
        x = rng.normal(size=n)
        x[rng.random(n) < 0.3] = 0.0  # ties
        for q in (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0, float(rng.uniform())):
            assert quantile(x, q) == np.quantile(x, q)
        assert median(x) == np.median(x)
