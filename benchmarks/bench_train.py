"""Speed of skip-train's data pipeline (a program, not a test).

    python benchmarks/bench_train.py [--episodes 200] [--frames 300] [--device cpu]

Builds a :class:`skip_cli.train.SkipChunkDataset` over synthetic demonstrations (40-d
observations, 7-d actions, H = 32, ``t_star`` from MSK labels) and prints:

- the samples per second :meth:`SkipChunkDataset.batches` delivers at batch 256 (the
  target is at least 50,000 on a 2-core CPU), the same through a torch ``DataLoader``
  over a ``BatchSampler``, and, as the baseline of the same run, the plain PyTorch way: a
  map-style ``Dataset`` of the same samples (each episode's chunks made once by
  ``skip_cli.relabel_chunks``) whose ``__getitem__`` returns one sample, batched by a
  ``DataLoader`` (batch 256, shuffled, default collation);
- for training steps of the default MLP (256 x 3, AdamW), the share of each step spent
  waiting for data.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import BatchSampler, DataLoader, Dataset, RandomSampler

import skip_cli
from skip_cli.train import Demonstrations, MLPPolicy, SkipChunkDataset, masked_loss

OBS_DIM = 40
ACTION_DIM = 7
HORIZON = 32
BATCH = 256
TARGET = 50_000


def demonstrations(episodes: int, frames: int, seed: int = 0) -> Demonstrations:
    rng = np.random.default_rng(seed)
    obs, actions, t_star = [], [], []
    for _ in range(episodes):
        t = np.linspace(0, 1, frames)[:, None]
        a = np.sin(2 * np.pi * t * rng.uniform(0.5, 2, ACTION_DIM)) * 0.1
        a[int(0.6 * frames) : int(0.7 * frames)] += rng.normal(0, 0.02, (int(0.1 * frames), 7))
        actions.append(a)
        obs.append(rng.normal(size=(frames, OBS_DIM)).astype(np.float32))
        t_star.append(skip_cli.annotate(a).t_star)
    return Demonstrations(
        labels=Path("synthetic.zarr"),
        labels_horizon=HORIZON,
        labeler="msk",
        source={"path": "synthetic", "format": "none", "size": 0, "sha256": ""},
        obs_keys=("obs",),
        obs_widths=(OBS_DIM,),
        action_key="actions",
        names=tuple(f"episode_{i}" for i in range(episodes)),
        obs=tuple(obs),
        actions=tuple(actions),
        t_star=tuple(t_star),
    )


class PerSample(Dataset[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]):
    """The baseline: one (observation, chunk, mask) per ``__getitem__``, over the same
    samples as the dataset (every frame but each episode's last)."""

    def __init__(self, demos: Demonstrations, horizon: int) -> None:
        self.items: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for obs, actions, t_star in zip(demos.obs, demos.actions, demos.t_star, strict=True):
            target, mask = skip_cli.relabel_chunks(actions, t_star, horizon)
            self.items.append((obs, target.astype(np.float32), mask))
        self.index = [
            (e, t) for e, (obs, _, _) in enumerate(self.items) for t in range(len(obs) - 1)
        ]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        e, t = self.index[i]
        obs, target, mask = self.items[e]
        return torch.from_numpy(obs[t]), torch.from_numpy(target[t]), torch.from_numpy(mask[t])


def rate(samples: int, seconds: float) -> str:
    return f"{samples / seconds:>12,.0f} samples/s"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    device = torch.device(args.device)

    started = time.perf_counter()
    demos = demonstrations(args.episodes, args.frames)
    ds = SkipChunkDataset(demos, horizon=HORIZON).to(device)
    print(
        f"{len(ds):,} samples (obs {ds.obs_dim}, H {ds.horizon}, d {ds.action_dim}) "
        f"built in {time.perf_counter() - started:.2f} s on {device}"
    )
    gen = torch.Generator().manual_seed(0)

    def sync() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize()

    t0 = time.perf_counter()
    seen = 0
    for _ in range(args.epochs):
        for obs, _target, _mask in ds.batches(BATCH, generator=gen):
            seen += obs.shape[0]
    sync()
    elapsed = time.perf_counter() - t0
    pipeline = seen / elapsed
    print(f"SkipChunkDataset.batches   {rate(seen, elapsed)}")

    loader = DataLoader(
        ds, sampler=BatchSampler(RandomSampler(ds, generator=gen), BATCH, False), batch_size=None
    )
    t0 = time.perf_counter()
    seen = 0
    for obs, _target, _mask in loader:
        seen += obs.shape[0]
    sync()
    print(f"DataLoader(BatchSampler)   {rate(seen, time.perf_counter() - t0)}")

    plain = PerSample(demos, HORIZON)
    assert len(plain) == len(ds), (len(plain), len(ds))
    t0 = time.perf_counter()
    seen = 0
    for obs, target, mask in DataLoader(plain, batch_size=BATCH, shuffle=True, generator=gen):
        obs, target, mask = obs.to(device), target.to(device), mask.to(device)  # as the dataset's
        seen += obs.shape[0]
    sync()
    elapsed = time.perf_counter() - t0
    baseline = seen / elapsed
    print(f"per-sample Dataset (plain) {rate(seen, elapsed)}")
    print(f"SkipChunkDataset.batches vs the plain per-sample Dataset: {pipeline / baseline:.1f}x")

    model = MLPPolicy(ds.obs_dim, ds.action_dim, ds.horizon).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    waiting = stepping = 0.0
    seen = 0
    batches = ds.batches(BATCH, generator=gen)
    for _ in range(len(ds) // BATCH):
        t0 = time.perf_counter()
        obs, target, mask = next(batches)
        sync()
        t1 = time.perf_counter()
        loss = masked_loss(model(obs), target, mask)
        opt.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
        sync()
        t2 = time.perf_counter()
        waiting += t1 - t0
        stepping += t2 - t1
        seen += obs.shape[0]
    share = waiting / (waiting + stepping)
    print(f"training steps             {rate(seen, waiting + stepping)}")
    print(f"share of a step waiting for data: {share:.1%}")
    verdict = "meets" if pipeline >= TARGET else "misses"
    print(f"pipeline {pipeline:,.0f} samples/s {verdict} the {TARGET:,} samples/s target")


if __name__ == "__main__":
    main()
