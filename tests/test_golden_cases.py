"""Every synthetic case of ../shared/golden/cases.json, reproduced by the core."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

import skip_cli
from tests.conftest import GOLDEN, assert_close, assert_exact, need


def _cases() -> list[dict[str, Any]]:
    path = GOLDEN / "cases.json"
    if not path.exists():
        return []
    return list(json.loads(path.read_text())["cases"])


CASES = _cases()


@pytest.fixture(scope="module")
def golden_present() -> None:
    need(GOLDEN / "cases.json")


def test_cases_are_present(golden_present: None) -> None:
    assert len(CASES) >= 20


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
def test_case(case: dict[str, Any]) -> None:
    inputs, want = case["inputs"], case["expected"]
    actions = np.asarray(inputs["actions"])
    if case["name"].startswith("float32"):
        actions = actions.astype(np.float32)
    positions = None if inputs["positions"] is None else np.asarray(inputs["positions"])
    gripper = None if inputs["gripper"] is None else np.asarray(inputs["gripper"])
    got = skip_cli.annotate(actions, positions, gripper, **case["params"])

    assert_close(got.ratio, want["ratio"], "ratio")
    assert_close(got.bend, want["bend"], "bend")
    assert_exact(got.keyframe, np.asarray(want["keyframe"], dtype=bool), "keyframe")
    assert_exact(got.key, np.asarray(want["key"], dtype=bool), "key")
    assert_exact(
        got.segments, np.asarray(want["segments"], dtype=np.int64).reshape(-1, 2), "segments"
    )
    assert_exact(got.next_key_start, want["next_key_start"], "next_key_start")
    assert_exact(got.t_star, want["t_star"], "t_star")
    if want["threshold"] is None:
        assert math.isnan(got.threshold)
    else:
        assert_close(np.float64(got.threshold), want["threshold"], "threshold")

    targets, mask = skip_cli.relabel_chunks(actions, got.t_star, want["horizon"])
    assert_exact(mask, np.asarray(want["chunk_mask"], dtype=bool), "chunk_mask")
    want_targets = np.asarray(want["chunk_targets"], dtype=np.float64)
    assert_close(targets.reshape(want_targets.shape), want_targets, "chunk_targets")
