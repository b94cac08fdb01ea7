"""skip-annotate on one machine and on a Dask cluster: frames per second with 1 and 2
workers, and the cost of the cluster path against the process pool (a program, not a test).

    python benchmarks/bench_cluster.py [--frames 1000000] [--repeat 2]

It writes the same generated robomimic-layout HDF5 as ``bench_annotate.py`` (500-frame demos,
7-d actions, ``obs/robot0_eef_pos``) into a temporary folder, then times whole
``skip-annotate`` runs with ``--workers 1``, ``--workers 2``, ``--scheduler local:1`` and
``--scheduler local:2``; each cluster run includes starting and closing its local cluster.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_annotate import best, make_data, write_hdf5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "demos.hdf5"
        actions, eef = make_data(args.frames)
        write_hdf5(src, actions, eef)
        out = Path(tmp) / "labels.zarr"
        base = [sys.executable, "-m", "skip_cli.commands.annotate", str(src), "--out", str(out)]
        runs = {
            "process pool, --workers 1": ["--workers", "1"],
            "process pool, --workers 2": ["--workers", "2"],
            "Dask, --scheduler local:1": ["--scheduler", "local:1"],
            "Dask, --scheduler local:2": ["--scheduler", "local:2"],
        }
        seconds = {}
        print(f"{args.frames:,} frames, {os.cpu_count()} CPUs, best of {args.repeat}")
        print(f"{'run':<28} {'seconds':>8} {'Mframes/s':>10} {'peak MB':>8}")
        for name, extra in runs.items():
            run = best([*base, *extra, "--overwrite", "--quiet"], args.repeat)
            seconds[name] = run.seconds
            fps = args.frames / run.seconds / 1e6
            print(f"{name:<28} {run.seconds:>8.2f} {fps:>10.2f} {run.peak_tree_mb:>8.0f}")
        for n in (1, 2):
            pool = seconds[f"process pool, --workers {n}"]
            dask = seconds[f"Dask, --scheduler local:{n}"]
            print(f"cluster path / process pool, {n} worker(s): {dask / pool:.2f}x")


if __name__ == "__main__":
    main()
