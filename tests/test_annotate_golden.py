"""The golden per-episode expectations of ../shared/golden, reproduced through skip-annotate.

The files of ../shared/data are read with the default selectors (SPEC section 7), labeled by
the CLI into labels.zarr and read back with ``skip_cli.labels.open``. ``ratio`` and ``bend``
are stored as f32 (SPEC section 5), so they are compared with the golden f64 rounded to f32;
the threshold is stored as f64 and compared at the golden tolerance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from skip_cli import labels
from skip_cli.commands.annotate import app
from skip_cli.sources import open_source
from tests.conftest import (
    DATA,
    GOLDEN,
    assert_store_matches_golden,
    need,
)

CASES = {
    "robosuite-lift-panda": "robosuite-lift-panda/demo.hdf5",
    "isaaclab-indy7": "isaaclab-indy7/dataset.hdf5",
    "pusht-1ep": "pusht-1ep.zarr",
}


@pytest.fixture(scope="module")
def annotated(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Each dataset labeled once by the CLI (the golden and the data must be present)."""
    out = tmp_path_factory.mktemp("golden")
    stores = {}
    for name, rel in CASES.items():
        if not (DATA / rel).exists() or not (GOLDEN / f"{name}.npz").exists():
            continue
        store = out / f"{name}.zarr"
        result = CliRunner().invoke(
            app, [str(DATA / rel), "--out", str(store), "--quiet", "--workers", "1"]
        )
        assert result.exit_code == 0, result.output
        stores[name] = store
    return stores


@pytest.mark.parametrize("name", list(CASES))
def test_golden_through_the_cli(name: str, annotated: dict[str, Path]) -> None:
    need(DATA / CASES[name])
    golden = np.load(need(GOLDEN / f"{name}.npz"))
    assert_store_matches_golden(labels.open(annotated[name]), golden, name)


@pytest.mark.parametrize("name", list(CASES))
def test_default_selectors_find_what_the_golden_used(name: str) -> None:
    """``uses`` = [eef found, gripper found] per episode, from the default selectors."""
    path = need(DATA / CASES[name])
    golden = np.load(need(GOLDEN / f"{name}.npz"))
    with open_source(path) as src:
        assert src.episodes() == [str(n) for n in golden["episodes"]]
        for i, ep in enumerate(src.episodes()):
            signals = src.read(i)
            uses = golden[f"{ep}/uses"]
            assert (signals.positions is not None) == bool(uses[0]), f"{ep} eef"
            assert (signals.gripper is not None) == bool(uses[1]), f"{ep} gripper"


def test_golden_keys_attribute(annotated: dict[str, Path]) -> None:
    """The selectors written to ``keys`` are the defaults that resolved."""
    need(DATA / CASES["robosuite-lift-panda"])
    need(DATA / CASES["isaaclab-indy7"])
    need(DATA / CASES["pusht-1ep"])
    assert labels.open(annotated["robosuite-lift-panda"]).keys == {
        "actions": "actions",
        "eef": None,
        "gripper": "actions[-1]",
        "dims": None,
    }
    assert labels.open(annotated["isaaclab-indy7"]).keys == {
        "actions": "actions",
        "eef": "obs/eef_pos",
        "gripper": None,
        "dims": None,
    }
    assert labels.open(annotated["pusht-1ep"]).keys == {
        "actions": "data/action",
        "eef": None,
        "gripper": None,
        "dims": None,
    }
