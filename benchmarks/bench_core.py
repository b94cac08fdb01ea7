"""Speed of the Rust core against a vectorised NumPy implementation of the same mathematics.

Run from the repository root::

    python benchmarks/bench_core.py [--episodes 600] [--frames 300] [--repeat 7]

One run generates the data once with a fixed seed (600 episodes of 300 frames x 7 action
dims shaped like a teleoperated demonstration: minimum-jerk reaches between waypoints with
pauses, hand jitter on top, and a binary gripper command in the last dim; eef positions
(300, 3) that follow the commanded position; a gripper width), then times on that same data:

(a) ``skip_cli.high_ratio`` called once per episode against ``numpy_msk.high_ratio``,
(b) ``skip_cli.annotate_many`` over all episodes (Rayon, all cores) against the NumPy full
    pipeline (``numpy_msk.annotate``) called per episode,
(c) ``skip_cli.annotate`` called per episode (one thread) against the same NumPy pipeline,
(a') and (b'): (a) and (b) against the NumPy written straight from the spec
    (``numpy_msk.high_ratio_direct``: every window's full DCT-II by one matrix product, no
    folding, no Parseval; ``numpy.quantile`` for the thresholds), for scale.

Each figure is the best of ``--repeat`` runs (the median is printed beside it). The project's
targets are (a) >= 20x and (b) >= 100x. Before timing, the NumPy and Rust labels of every
episode are compared, so that the two sides are known to compute the same thing.

Notes on this machine: ``OPENBLAS_CORETYPE`` may be set in the environment (it picks
OpenBLAS's kernels); this program reads and prints it but unsets nothing. NumPy has no DCT of
its own, so the NumPy side does its DCT-II as a matrix product of the windows with the
(high half of the) orthonormal basis, which NumPy hands to its matmul loops or to BLAS.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, ""):  # run as a plain program: make `benchmarks` importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import skip_cli
from benchmarks import numpy_msk

Episode = tuple[np.ndarray, np.ndarray, np.ndarray]

TARGET_HIGH_RATIO = 20.0
TARGET_ANNOTATE_MANY = 100.0


# --- data -----------------------------------------------------------------------------------


def _min_jerk(s: np.ndarray) -> np.ndarray:
    return s**3 * (10 - 15 * s + 6 * s**2)


def teleop_episode(rng: np.random.Generator, t_len: int, dims: int) -> Episode:
    """One synthetic teleoperated demonstration: (actions (T, dims), positions (T, 3),
    gripper (T,))."""
    n_way = int(rng.integers(3, 6))
    waypoints = rng.uniform(-0.3, 0.3, size=(n_way + 1, dims - 1))
    # Segment lengths, each a reach followed by a pause of a few frames.
    cuts = np.sort(rng.choice(np.arange(20, t_len - 20), size=n_way - 1, replace=False))
    bounds = np.concatenate(([0], cuts, [t_len]))
    seg = np.searchsorted(bounds, np.arange(t_len), side="right") - 1
    start, length = bounds[seg], np.diff(bounds)[seg]
    pause = rng.integers(5, 15, size=n_way)[seg]
    phase = np.clip((np.arange(t_len) - start) / np.maximum(length - pause, 1), 0.0, 1.0)
    smooth = waypoints[seg] + _min_jerk(phase)[:, None] * (waypoints[seg + 1] - waypoints[seg])
    jitter = rng.normal(scale=2e-3, size=smooth.shape)
    # Gripper: closes after the second reach, opens after the second to last.
    closed = (seg >= 1) & (seg < n_way - 1)
    actions = np.empty((t_len, dims))
    actions[:, :-1] = smooth + jitter
    actions[:, -1] = np.where(closed, 1.0, -1.0)
    lag = np.concatenate((smooth[:1, :3], smooth[:-1, :3]))  # the arm follows one frame late
    positions = lag + rng.normal(scale=5e-4, size=(t_len, 3))
    gripper = np.where(closed, 0.01, 0.08) + rng.normal(scale=1e-4, size=t_len)
    return actions, positions, gripper


def make_data(episodes: int, t_len: int, dims: int, seed: int) -> list[Episode]:
    rng = np.random.default_rng(seed)
    return [teleop_episode(rng, t_len, dims) for _ in range(episodes)]


# --- timing ---------------------------------------------------------------------------------


def best_and_median(fn: Callable[[], Any], repeat: int) -> tuple[float, float]:
    """Best and median wall time of ``repeat`` calls of ``fn`` after one warm-up call."""
    fn()
    times = []
    for _ in range(repeat):
        gc.collect()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times)


def cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def blas_name() -> str:
    try:
        cfg = np.show_config(mode="dicts")
        blas = cfg["Build Dependencies"]["blas"]
        return f"{blas.get('name', '?')} {blas.get('version', '')}".strip()
    except Exception:
        return "unknown"


def check_agreement(data: list[Episode], window: int, *, direct: bool = False) -> tuple[int, int]:
    """Episodes whose NumPy and Rust labels agree: every field, the integers and booleans
    exactly, the floats within 1e-9 (relative)."""
    rust = skip_cli.annotate_many(data, window=window)
    same = 0
    for ep, want in zip(data, rust, strict=True):
        got = numpy_msk.annotate(*ep, window=window, direct=direct)
        exact = ("key", "keyframe", "next_key_start", "t_star", "segments")
        close = ("ratio", "bend")
        same += bool(
            all(np.array_equal(getattr(got, f), getattr(want, f)) for f in exact)
            and all(
                np.allclose(getattr(got, f), getattr(want, f), rtol=1e-9, atol=1e-12) for f in close
            )
            and (
                got.threshold == want.threshold
                or abs(got.threshold - want.threshold) <= 1e-9 * abs(want.threshold)
            )
        )
    return same, len(data)


def call_overhead(repeat: int) -> float:
    """Seconds of one ``skip_cli.high_ratio`` call on a 2-frame episode (whose arithmetic is
    nil): what a call costs before any work, Python and the extension's entry included."""
    tiny = np.zeros((2, 7))
    calls = 10_000

    def run() -> None:
        for _ in range(calls):
            skip_cli.high_ratio(tiny, window=16)

    return best_and_median(run, repeat)[0] / calls


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=600)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--dims", type=int, default=7)
    ap.add_argument("--window", type=int, default=16)
    ap.add_argument("--repeat", type=int, default=7, help="timed runs per measurement")
    ap.add_argument("--seed", type=int, default=20240601)
    args = ap.parse_args(argv)

    data = make_data(args.episodes, args.frames, args.dims, args.seed)
    frames = args.episodes * args.frames
    w = args.window
    actions = [ep[0] for ep in data]

    flags = cpu_flags()
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    print("skip-cli core benchmark")
    print(f"  data      {args.episodes} episodes x {args.frames} frames x {args.dims} dims "
          f"(+ positions (T, 3), gripper (T,)), W = {w}, seed {args.seed}")  # fmt: skip
    simd = ", ".join(f"{f.upper()} {'yes' if f in flags else 'no'}" for f in ("avx2", "fma"))
    print(f"  cpu       {cpu_model()}; {os.cpu_count()} logical CPUs ({affinity} usable); {simd}")
    print(f"  python    {platform.python_version()}, numpy {np.__version__} ({blas_name()}), "
          f"skip_cli {skip_cli.__version__}")  # fmt: skip
    env = {k: os.environ.get(k) for k in ("OPENBLAS_CORETYPE", "OPENBLAS_NUM_THREADS",
                                          "OMP_NUM_THREADS", "RAYON_NUM_THREADS")}  # fmt: skip
    print("  env       " + ", ".join(f"{k}={v if v is not None else '(unset)'}"
                                     for k, v in env.items()))  # fmt: skip
    same, total = check_agreement(data, w)
    print(f"  agreement NumPy vs Rust labels identical on {same}/{total} episodes")
    same_direct, _ = check_agreement(data, w, direct=True)
    print(f"            direct NumPy vs Rust identical on {same_direct}/{total} episodes")
    if min(same, same_direct) < total:
        print("the implementations disagree: no timing of different results", file=sys.stderr)
        return 1
    print()

    def np_high() -> None:
        for a in actions:
            numpy_msk.high_ratio(a, window=w)

    def rs_high() -> None:
        for a in actions:
            skip_cli.high_ratio(a, window=w)

    def np_full() -> None:
        for a, p, g in data:
            numpy_msk.annotate(a, p, g, window=w)

    def np_high_direct() -> None:
        for a in actions:
            numpy_msk.high_ratio_direct(a, window=w)

    def np_full_direct() -> None:
        for a, p, g in data:
            numpy_msk.annotate(a, p, g, window=w, direct=True)

    def rs_many() -> None:
        skip_cli.annotate_many(data, window=w)

    def rs_each() -> None:
        for a, p, g in data:
            skip_cli.annotate(a, p, g, window=w)

    rows = {}
    for name, fn in [
        ("numpy high_ratio / episode", np_high),
        ("skip_cli.high_ratio / episode", rs_high),
        ("numpy full pipeline / episode", np_full),
        ("direct numpy high_ratio / episode", np_high_direct),
        ("direct numpy pipeline / episode", np_full_direct),
        ("skip_cli.annotate_many (all cores)", rs_many),
        ("skip_cli.annotate / episode (1 thread)", rs_each),
    ]:
        rows[name] = best_and_median(fn, args.repeat)

    print(f"{'measurement':<40} {'best s':>9} {'median s':>9} {'frames/s':>12}")
    for name, (best, med) in rows.items():
        print(f"{name:<40} {best:9.4f} {med:9.4f} {frames / best:12.4g}")
    per_call = rows["skip_cli.high_ratio / episode"][0] / args.episodes
    overhead = call_overhead(args.repeat)
    print(f"skip_cli.high_ratio: {per_call * 1e6:.2f} us per {args.frames}-frame call, of which "
          f"{overhead * 1e6:.2f} us the call itself (a 2-frame episode)")  # fmt: skip
    print()

    def ratio(fast: str, slow: str) -> float:
        return rows[slow][0] / rows[fast][0]

    checks = [
        ("(a) high_ratio vs numpy high_ratio", ratio("skip_cli.high_ratio / episode",
         "numpy high_ratio / episode"), TARGET_HIGH_RATIO),
        ("(b) annotate_many vs numpy pipeline", ratio("skip_cli.annotate_many (all cores)",
         "numpy full pipeline / episode"), TARGET_ANNOTATE_MANY),
        ("(c) annotate 1 thread vs numpy pipeline", ratio(
         "skip_cli.annotate / episode (1 thread)", "numpy full pipeline / episode"), None),
        ("(a') high_ratio vs direct numpy", ratio("skip_cli.high_ratio / episode",
         "direct numpy high_ratio / episode"), None),
        ("(b') annotate_many vs direct numpy", ratio("skip_cli.annotate_many (all cores)",
         "direct numpy pipeline / episode"), None),
    ]  # fmt: skip
    print(f"{'speed-up (best vs best)':<40} {'ratio':>9} {'target':>9}  result")
    for name, value, target in checks:
        if target is None:
            print(f"{name:<40} {value:8.1f}x {'-':>9}  -")
        else:
            verdict = "met" if value >= target else "NOT met"
            print(f"{name:<40} {value:8.1f}x {target:8.0f}x  {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
