"""skip-cli: find the key segments of robot demonstrations (Motion Spectrum Keying) and
relabel them for skip-and-refine behaviour cloning."""

from skip_cli._core import (
    LABELERS,
    EpisodeLabels,
    annotate,
    annotate_many,
    bend_score,
    high_ratio,
    relabel_chunks,
)
from skip_cli._msk import __version__
from skip_cli.exceptions import DataError, ParameterError, SkipError

__all__ = [
    "LABELERS",
    "DataError",
    "EpisodeLabels",
    "ParameterError",
    "SkipError",
    "__version__",
    "annotate",
    "annotate_many",
    "bend_score",
    "high_ratio",
    "relabel_chunks",
]
