"""skip-cli: find the key segments of robot demonstrations (Motion Spectrum Keying) and
relabel them for skip-and-refine behaviour cloning."""

from typing import TYPE_CHECKING

from skip_cli._core import (
    LABELERS,
    EpisodeLabels,
    annotate,
    annotate_many,
    bend_score,
    high_ratio,
    relabel_chunks,
)
from skip_cli._msk import Stop, __version__
from skip_cli.exceptions import DataError, ParameterError, SkipError

if TYPE_CHECKING:
    from skip_cli import labels as labels
    from skip_cli import sources as sources
    from skip_cli import train as train

_SUBMODULES = ("labels", "sources", "train")
"""Submodules that ``import skip_cli`` makes reachable as attributes, imported on first use
(``skip_cli.train`` needs torch, ``skip_cli.labels`` zarr): ``skip_cli.labels.open(...)``."""


def __getattr__(name: str) -> object:
    if name in _SUBMODULES:
        import importlib

        return importlib.import_module(f"skip_cli.{name}")
    raise AttributeError(f"module 'skip_cli' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_SUBMODULES})


__all__ = [
    "LABELERS",
    "DataError",
    "EpisodeLabels",
    "ParameterError",
    "SkipError",
    "Stop",
    "__version__",
    "annotate",
    "annotate_many",
    "bend_score",
    "high_ratio",
    "relabel_chunks",
]
