"""Behaviour cloning on SkiP's relabeled chunks (``skip-train``), usable from Python.

- :class:`SkipChunkDataset`: a ``torch.utils.data.Dataset`` of ``(obs, target (H, d),
  mask (H,))`` over a labels store and its source, in ``skip``, ``dense`` or ``subsample``
  mode, normalised with the statistics of its episodes;
- :func:`train` (with :class:`TrainOptions`): the ``skip-train`` loop, writing
  ``policy.pt``, ``metrics.json`` and ``config.json``;
- :func:`load_policy`: a trained :class:`Policy` whose ``predict(obs)`` gives an (H, d)
  chunk in action units;
- :class:`MLPPolicy` and :func:`masked_loss` (the paper's loss) for a loop of one's own.

Importing this package imports torch (the ``train`` extra).
"""

from skip_cli.train.dataset import (
    Demonstrations,
    Normalizer,
    SkipChunkDataset,
    SourceChangedWarning,
    default_obs,
    read_demonstrations,
)
from skip_cli.train.loop import TrainOptions, split_episodes, train
from skip_cli.train.policy import MLPPolicy, Policy, load_policy, masked_loss

__all__ = [
    "Demonstrations",
    "MLPPolicy",
    "Normalizer",
    "Policy",
    "SkipChunkDataset",
    "SourceChangedWarning",
    "TrainOptions",
    "default_obs",
    "load_policy",
    "masked_loss",
    "read_demonstrations",
    "split_episodes",
    "train",
]
