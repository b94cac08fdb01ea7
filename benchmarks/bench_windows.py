"""How the core's time grows with the window W, against NumPy on the same data.

Run from the repository root::

    python benchmarks/bench_windows.py [--frames 3000] [--windows 16,33,64,128,256,1024]

One episode of ``--frames`` frames x 7 action dims (a seeded random walk) is labeled at each
window by ``skip_cli.high_ratio`` and by two NumPy implementations, all checked to agree
before timing: ``numpy_msk.high_ratio`` (the high half of every window's DCT-II by one
matrix product, the total energy by Parseval) and ``numpy_msk.high_ratio_folded`` (the
basis folded on its symmetry, as the core folds it, and the windows taken 256 frames at a
time). The ratio is against the faster of the two at each W (past W = 1024 only the folded
one runs: the other takes minutes there). BLAS runs on one thread, as the core's call does
(``OPENBLAS_NUM_THREADS`` and its kin are set to 1 unless already set). Each figure is the
best of ``--repeat`` timings; from W = 20 on the core runs its folded products through
``matrixmultiply``, below that a loop along time.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")  # before NumPy loads BLAS: one thread, as the core's call

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import skip_cli  # noqa: E402
from benchmarks import numpy_msk  # noqa: E402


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
    print(
        f"high_ratio on one episode of {args.frames} frames x 7 dims; best of {args.repeat}; "
        f"BLAS threads {os.environ['OPENBLAS_NUM_THREADS']}"
    )
    print(
        f"{'W':>6} {'numpy_msk':>11} {'folded':>11} {'skip_cli':>11} {'ratio':>7} "
        f"{'M frames/s':>11}"
    )
    for w in (int(x) for x in args.windows.split(",")):
        got = skip_cli.high_ratio(actions, window=w)
        folded = numpy_msk.high_ratio_folded(actions, window=w)
        np.testing.assert_allclose(got, folded, rtol=1e-9, atol=1e-12)
        plain_runs = w <= 1024
        if plain_runs:
            want = numpy_msk.high_ratio(actions, window=w)
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
        repeat = args.repeat if w <= 512 else max(1, args.repeat // 2)
        plain_s = (
            best_of(repeat, lambda w=w: numpy_msk.high_ratio(actions, window=w))
            if plain_runs
            else float("inf")
        )
        folded_s = best_of(repeat, lambda w=w: numpy_msk.high_ratio_folded(actions, window=w))
        core_s = best_of(repeat, lambda w=w: skip_cli.high_ratio(actions, window=w))
        plain = f"{plain_s * 1e3:>9.2f}ms" if plain_runs else f"{'-':>11}"
        print(
            f"{w:>6} {plain} {folded_s * 1e3:>9.2f}ms {core_s * 1e3:>9.2f}ms "
            f"{min(plain_s, folded_s) / core_s:>6.1f}x {args.frames / core_s / 1e6:>11.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
