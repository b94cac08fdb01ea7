"""How the core's time grows with the window W, against NumPy on the same data.

Run from the repository root::

    python benchmarks/bench_windows.py [--frames 3000] [--windows 16,33,64,128,256,1024]

One episode of ``--frames`` frames x 7 action dims (a seeded random walk) is labeled at each
window by ``skip_cli.high_ratio`` and by ``numpy_msk.high_ratio`` (the high half of every
window's DCT-II by one matrix product, which NumPy hands to BLAS, and the total energy by
Parseval). Both are checked to agree before timing. Each figure is the best of ``--repeat``
timings. The core folds the basis on its symmetry (half the multiply-adds of the NumPy
product); from W = 20 on it runs the folded products through ``matrixmultiply``, below
that a loop along time.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import skip_cli
from benchmarks import numpy_msk


def best_of(repeat: int, fn: Callable[[], Any]) -> float:
    """The least wall time of ``repeat`` calls of ``fn`` (after one warm-up call)."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=3000)
    parser.add_argument("--windows", default="16,33,64,128,256,1024")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    actions = np.cumsum(rng.normal(size=(args.frames, 7)), axis=0)
    print(f"high_ratio on one episode of {args.frames} frames x 7 dims; best of {args.repeat}")
    print(f"{'W':>6} {'NumPy':>10} {'skip_cli':>10} {'ratio':>8} {'M frames/s':>11}")
    for w in (int(x) for x in args.windows.split(",")):
        want = numpy_msk.high_ratio(actions, window=w)
        got = skip_cli.high_ratio(actions, window=w)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
        repeat = args.repeat if w <= 512 else max(1, args.repeat // 2)
        numpy_s = best_of(repeat, lambda w=w: numpy_msk.high_ratio(actions, window=w))
        core_s = best_of(repeat, lambda w=w: skip_cli.high_ratio(actions, window=w))
        print(
            f"{w:>6} {numpy_s * 1e3:>8.2f}ms {core_s * 1e3:>8.2f}ms {numpy_s / core_s:>7.1f}x "
            f"{args.frames / core_s / 1e6:>11.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
