"""The default policy, the paper's masked loss, and ``policy.pt``.

:class:`MLPPolicy` maps normalised observations (B, o) to a normalised chunk (B, H, d).
:func:`masked_loss` is the paper's loss (SPEC section 4): per sample, the masked sum of
per-step losses over the mask's count, averaged over the batch; a per-step loss is the mean
over the action dims of ``|err|`` (``l1``) or ``err**2`` (``l2``).

``policy.pt`` is a ``torch.save`` of plain types and tensors (loadable with
``weights_only=True``): ``format`` (:data:`POLICY_FORMAT`), ``architecture``,
``state_dict``, ``normalizer``, ``horizon``, ``mode``, ``stride``, ``obs_keys``,
``obs_widths``, ``action_key``, ``loss``, ``labels``, ``labeler``, ``source`` (the labels'
source attribute: path, format, size, sha256) and ``tool``. :func:`load_policy` turns it
into a :class:`Policy` whose :meth:`Policy.predict` gives chunks in action units.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from skip_cli.exceptions import DataError, ParameterError, first_line
from skip_cli.selectors import Selector
from skip_cli.train.dataset import Normalizer

POLICY_FORMAT = "skip-policy/1"
POLICY_FILE = "policy.pt"
LOSSES = ("l1", "l2")
LossKind = Literal["l1", "l2"]
Array = np.ndarray[Any, Any]


class MLPPolicy(nn.Module):
    """``layers`` hidden layers of width ``hidden`` with ReLU, then a linear head to H x d."""

    def __init__(
        self, obs_dim: int, action_dim: int, horizon: int, *, hidden: int = 256, layers: int = 3
    ) -> None:
        super().__init__()
        for name, value, least in (
            ("obs_dim", obs_dim, 1),
            ("action_dim", action_dim, 1),
            ("horizon", horizon, 1),
            ("hidden", hidden, 1),
            ("layers", layers, 0),
        ):
            if value < least:
                raise ParameterError(f"--{name.replace('_', '-')} must be at least {least}")
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.horizon = horizon
        self.hidden = hidden
        self.layers = layers
        modules: list[nn.Module] = []
        width = obs_dim
        for _ in range(layers):
            modules += [nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        modules.append(nn.Linear(width, horizon * action_dim))
        self.net = nn.Sequential(*modules)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, o) normalised observations -> (B, H, d) normalised actions."""
        out: torch.Tensor = self.net(obs)
        return out.view(obs.shape[0], self.horizon, self.action_dim)

    def architecture(self) -> dict[str, Any]:
        return {
            "kind": "mlp",
            "obs_dim": self.obs_dim,
            "action_dim": self.action_dim,
            "horizon": self.horizon,
            "hidden": self.hidden,
            "layers": self.layers,
            "activation": "relu",
        }


def masked_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    mask: torch.Tensor,
    kind: str = "l2",
    *,
    reduction: Literal["mean", "sum", "none"] = "mean",
) -> torch.Tensor:
    """The paper's masked loss over (B, H, d) chunks and a (B, H) mask: per sample
    ``sum_h m_h * l(pred_h, target_h) / sum_h m_h``; then the batch mean (or sum, or none)."""
    err = pred - target
    if kind == "l1":
        per_step = err.abs().mean(dim=-1)
    elif kind == "l2":
        per_step = err.square().mean(dim=-1)
    else:
        raise ParameterError(f"--loss must be one of {', '.join(LOSSES)}, got {kind!r}")
    m = mask.to(per_step.dtype)
    # Samples with an empty mask are never built; the clamp only keeps the division finite.
    per_sample = (per_step * m).sum(dim=-1) / m.sum(dim=-1).clamp_min(1.0)
    if reduction == "none":
        return per_sample
    return per_sample.sum() if reduction == "sum" else per_sample.mean()


def resolve_device(device: str | torch.device | None) -> torch.device:
    """``auto``/None -> CUDA where available, else CPU; ``cuda`` without CUDA is an error."""
    if isinstance(device, torch.device):
        return device
    text = "auto" if device is None else str(device).strip().lower()
    if text == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if text.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ParameterError(f"--device {device}: CUDA is not available on this machine")
        return torch.device(text)
    if text == "cpu":
        return torch.device("cpu")
    raise ParameterError(f"--device must be auto, cpu or cuda, got {device!r}")


def save_policy(
    path: str | os.PathLike[str], model: MLPPolicy, normalizer: Normalizer, **meta: Any
) -> Path:
    """Write ``policy.pt`` (see the module docstring); ``meta`` adds the other entries."""
    out = Path(path)
    checkpoint = {
        "format": POLICY_FORMAT,
        "architecture": model.architecture(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "normalizer": normalizer.state(),
        "horizon": model.horizon,
        **meta,
    }
    torch.save(checkpoint, out)
    return out


class Policy:
    """A trained policy ready for rollouts: :meth:`predict` maps one observation (o,) to an
    (H, d) chunk in action units (a batch (B, o) to (B, H, d)), on :attr:`device`."""

    def __init__(self, checkpoint: Mapping[str, Any], device: torch.device) -> None:
        arch = checkpoint["architecture"]
        self.checkpoint = dict(checkpoint)
        """Everything ``policy.pt`` holds (weights included)."""
        self.device = device
        self.horizon = int(checkpoint["horizon"])
        self.mode = str(checkpoint.get("mode", "skip"))
        self.stride = int(checkpoint.get("stride", 1))
        """Demonstration frames between consecutive chunk steps (> 1 for ``subsample``)."""
        self.obs_keys: tuple[str, ...] = tuple(checkpoint.get("obs_keys", ()))
        self.obs_widths: tuple[int, ...] = tuple(int(w) for w in checkpoint.get("obs_widths", ()))
        self.model = MLPPolicy(
            int(arch["obs_dim"]),
            int(arch["action_dim"]),
            int(arch["horizon"]),
            hidden=int(arch["hidden"]),
            layers=int(arch["layers"]),
        )
        self.model.load_state_dict(checkpoint["state_dict"])
        self.model.to(device).eval()
        self.normalizer = Normalizer.from_state(checkpoint["normalizer"])
        norm = checkpoint["normalizer"]
        self._obs_mean = torch.as_tensor(norm["obs_mean"], dtype=torch.float32, device=device)
        self._obs_std = torch.as_tensor(norm["obs_std"], dtype=torch.float32, device=device)
        self._act_mean = torch.as_tensor(norm["action_mean"], dtype=torch.float32, device=device)
        self._act_std = torch.as_tensor(norm["action_std"], dtype=torch.float32, device=device)
        self._selectors = [Selector.parse(k) for k in self.obs_keys]
        # (W^T, b) of each Linear, for the NumPy forward pass of predict on CPU.
        self._layers: list[tuple[Array, Array]] | None = None
        if device.type == "cpu":
            self._layers = [
                (m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
                for m in self.model.net
                if isinstance(m, nn.Linear)
            ]

    @property
    def obs_dim(self) -> int:
        return self.model.obs_dim

    @property
    def action_dim(self) -> int:
        return self.model.action_dim

    def observation(self, obs: Mapping[str, Any]) -> Array:
        """Concatenate a mapping of arrays (keyed by the selectors' paths, one frame each or
        (B, k)) in :attr:`obs_keys` order, taking each selector's columns."""
        arrays = []
        for sel in self._selectors:
            if sel.path not in obs:
                raise DataError(f"the observation lacks {sel.path!r} (the policy reads {sel})")
            arrays.append(np.asarray(obs[sel.path], dtype=np.float32))
        # A batch where any key is (B, k). Then a (B,) array is B frames of a key that holds
        # one value per frame (a whole-array selector of width 1), and, where B is 1, a
        # (k,) array is that one frame.
        rows = {x.shape[0] for x in arrays if x.ndim >= 2}
        if len(rows) > 1:
            raise DataError(
                f"the observation's keys hold batches of {sorted(rows)} frames: one size needed"
            )
        batch = next(iter(rows), None)
        widths = self.obs_widths if len(self.obs_widths) == len(arrays) else (0,) * len(arrays)
        parts = []
        for sel, x, width in zip(self._selectors, arrays, widths, strict=True):
            scalar_key = width == 1 and sel.columns is None
            if batch is None:
                x2 = x.reshape(1, -1)
            elif x.ndim >= 2:
                x2 = x.reshape(batch, -1)
            elif x.ndim == 1 and scalar_key and x.shape[0] == batch:
                x2 = x.reshape(batch, 1)
            elif x.ndim <= 1 and batch == 1:
                x2 = x.reshape(1, -1)
            else:
                raise DataError(
                    f"{sel.path!r} has shape {tuple(x.shape)}, in a batch of {batch} frames"
                )
            try:
                parts.append(sel.take(x2))
            except ValueError as e:
                raise DataError(f"{sel.path!r}: {e}") from None
        out = np.concatenate(parts, axis=1)
        return out[0] if batch is None else out

    @torch.inference_mode()
    def predict_tensor(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, o) raw observations on :attr:`device` -> (B, H, d) actions, as a tensor."""
        x = (obs.to(self.device, torch.float32) - self._obs_mean) / self._obs_std
        out: torch.Tensor = self.model(x) * self._act_std + self._act_mean
        return out

    def predict(self, obs: Any) -> Array:
        """One observation (o,) -> an (H, d) float32 chunk in action units; a batch (B, o)
        -> (B, H, d). ``obs`` may be an array, a tensor, or a mapping of the obs keys.

        On CPU the forward pass runs in NumPy on a copy of the weights: a call costs tens of
        microseconds and never contends with torch's thread pool inside a rollout loop."""
        if isinstance(obs, Mapping):
            obs = self.observation(obs)
        tensor = isinstance(obs, torch.Tensor)
        x = obs.detach().to("cpu", torch.float32).numpy() if tensor else np.asarray(obs)
        x = x.astype(np.float32, copy=False)
        single = x.ndim == 1
        batch = x.reshape(1, -1) if single else x
        if batch.ndim != 2 or batch.shape[1] != self.obs_dim:
            raise DataError(
                f"the policy takes observations of {self.obs_dim} values "
                f"({', '.join(self.obs_keys) or 'obs'}), got shape {tuple(x.shape)}"
            )
        if not np.isfinite(batch).all():  # it would come back as a chunk of NaN
            raise DataError("the observation holds a non-finite value (NaN or Inf)")
        if self._layers is None:
            out = self.predict_tensor(torch.from_numpy(batch)).cpu().numpy()
        else:
            norm = self.normalizer
            h = (batch - norm.obs_mean) / norm.obs_std
            last = len(self._layers) - 1
            for i, (weight, bias) in enumerate(self._layers):
                h = h @ weight + bias
                if i < last:
                    np.maximum(h, 0.0, out=h)
            out = h.reshape(-1, self.horizon, self.action_dim) * norm.action_std + norm.action_mean
        out = out.astype(np.float32, copy=False)
        return out[0] if single else out

    __call__ = predict


def load_policy(
    path: str | os.PathLike[str], *, device: str | torch.device | None = "auto"
) -> Policy:
    """The policy a ``skip-train`` run wrote: ``path`` is its ``--out`` folder or its
    ``policy.pt``; ``device`` is ``auto`` (CUDA where available), ``cpu`` or ``cuda``."""
    p = Path(path)
    file = p / POLICY_FILE if p.is_dir() else p
    if not file.is_file():
        raise DataError(f"{file}: no such policy file (expected a skip-train --out folder)")
    try:
        checkpoint = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several types for a damaged or foreign file
        # torch's message is a paragraph (and suggests weights_only=False, which would run
        # code from the file): its first line says what is wrong.
        raise DataError(f"{file}: cannot read as a policy: {first_line(e)}") from None
    if not isinstance(checkpoint, dict) or checkpoint.get("format") != POLICY_FORMAT:
        found = checkpoint.get("format") if isinstance(checkpoint, dict) else type(checkpoint)
        raise DataError(f"{file}: not a {POLICY_FORMAT} file (format {found!r})")
    return Policy(checkpoint, resolve_device(device))


__all__ = [
    "LOSSES",
    "POLICY_FILE",
    "POLICY_FORMAT",
    "LossKind",
    "MLPPolicy",
    "Policy",
    "load_policy",
    "masked_loss",
    "resolve_device",
    "save_policy",
]
