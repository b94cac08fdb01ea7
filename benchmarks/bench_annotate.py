"""Speed and memory of skip-annotate against a bare read of the same arrays (issue 3).

    python benchmarks/bench_annotate.py [--frames 1000000] [--big-frames 4000000]
                                        [--workers N] [--repeat 3] [--dir DIR]

Generates a robomimic-layout HDF5 (``--frames`` / 500 demos of 500 frames, 7-d actions,
``obs/robot0_eef_pos``) and a zarr v3 ReplayBuffer of the same data, then times, each as a
fresh process and the best of ``--repeat`` runs:

- a bare h5py loop reading every demo's ``actions`` and ``obs/robot0_eef_pos`` (the zarr
  baseline reads the same two arrays chunk by chunk);
- ``skip-annotate SOURCE --out labels.zarr`` (default workers: all cores).

It prints the time ratio (the target: at most 2x), the peak resident memory of the whole
process tree (sampled from /proc every 10 ms; the target: under 400 MB), and the growth of
that peak from ``--frames`` to ``--big-frames`` (the target: within 50 MB, i.e. streaming).
A benchmark is a program, not a test: it prints, it does not assert.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

EPISODE_FRAMES = 500
ACTION_DIMS = 7
ZARR_CHUNK = 1 << 16

BARE_HDF5 = """
import sys, time
import h5py
t = time.perf_counter()
frames = 0
with h5py.File(sys.argv[1], "r") as f:
    data = f["data"]
    for name in data:
        demo = data[name]
        a = demo["actions"][()]
        p = demo["obs/robot0_eef_pos"][()]
        frames += len(a)
print(f"loop {time.perf_counter() - t:.4f} frames {frames}")
"""

BARE_ZARR = """
import sys, time
import zarr
t = time.perf_counter()
root = zarr.open_group(sys.argv[1], mode="r")
ends = root["meta/episode_ends"][:]
frames = 0
for key in ("data/action", "data/robot0_eef_pos"):
    arr = root[key]
    step = arr.chunks[0]
    for start in range(0, arr.shape[0], step):
        frames += len(arr[start : start + step]) if key == "data/action" else 0
print(f"loop {time.perf_counter() - t:.4f} frames {frames} episodes {len(ends)}")
"""


def make_data(frames: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Teleoperation-like 7-d delta actions (binary gripper last) and eef positions."""
    rng = np.random.default_rng(seed)
    episodes = frames // EPISODE_FRAMES
    arm = np.cumsum(rng.normal(0, 0.002, (episodes, EPISODE_FRAMES, ACTION_DIMS - 1)), axis=1)
    arm += rng.normal(0, 0.01, arm.shape)
    t = np.arange(EPISODE_FRAMES)
    close = rng.integers(150, 250, episodes)[:, None]
    grip = np.where((t[None, :] >= close) & (t[None, :] < close + 200), 1.0, -1.0)
    actions = np.concatenate([arm, grip[..., None]], axis=2)
    eef = 0.5 + np.cumsum(actions[..., :3], axis=1)
    return actions, eef


def write_hdf5(path: Path, actions: np.ndarray, eef: np.ndarray) -> None:
    import h5py

    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        for i in range(len(actions)):
            demo = data.create_group(f"demo_{i}")
            demo.create_dataset("actions", data=actions[i])
            demo.create_dataset("obs/robot0_eef_pos", data=eef[i])


def write_zarr(path: Path, actions: np.ndarray, eef: np.ndarray) -> None:
    import zarr

    root = zarr.open_group(str(path), mode="w", zarr_format=3)
    flat_a = actions.reshape(-1, actions.shape[-1])
    flat_p = eef.reshape(-1, eef.shape[-1])
    root.create_array("data/action", data=flat_a, chunks=(ZARR_CHUNK, flat_a.shape[1]))
    root.create_array("data/robot0_eef_pos", data=flat_p, chunks=(ZARR_CHUNK, flat_p.shape[1]))
    ends = np.arange(1, len(actions) + 1, dtype=np.int64) * actions.shape[1]
    root.create_array("meta/episode_ends", data=ends)


@dataclass
class Run:
    seconds: float
    peak_tree_mb: float
    peak_process_mb: float
    output: str


def _status_kb(pid: int, field: str) -> int:
    """A ``/proc/<pid>/status`` size field (``VmRSS``, ``VmHWM``) in KB, 0 when gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def _descendants(pid: int) -> list[int]:
    out = [pid]
    i = 0
    while i < len(out):
        p = out[i]
        i += 1
        try:
            for tid in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{tid}/children") as f:
                    out.extend(int(c) for c in f.read().split())
        except OSError:
            continue
    return out


def measure(cmd: list[str]) -> Run:
    """Wall time of ``cmd``, the peak of the summed RSS of its process tree, and the peak
    RSS (``VmHWM``) of its largest process, sampled from /proc every 10 ms."""
    with tempfile.TemporaryFile(mode="w+") as log:
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True)
        peak_tree = 0
        peak_process = 0
        done = threading.Event()

        def sample() -> None:
            nonlocal peak_tree, peak_process
            while not done.is_set():
                pids = _descendants(proc.pid)
                peak_tree = max(peak_tree, sum(_status_kb(p, "VmRSS") for p in pids))
                peak_process = max(peak_process, *(_status_kb(p, "VmHWM") for p in pids))
                done.wait(0.01)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        proc.wait()
        seconds = time.perf_counter() - start
        done.set()
        sampler.join()
        log.seek(0)
        output = log.read().strip()
    if proc.returncode != 0:
        raise SystemExit(f"failed ({proc.returncode}): {' '.join(cmd)}\n{output}")
    return Run(seconds, peak_tree / 1024, peak_process / 1024, output)


def best(cmd: list[str], repeat: int) -> Run:
    runs = [measure(cmd) for _ in range(repeat)]
    fastest = min(runs, key=lambda r: r.seconds)
    return Run(
        fastest.seconds,
        max(r.peak_tree_mb for r in runs),
        max(r.peak_process_mb for r in runs),
        fastest.output,
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--big-frames", type=int, default=4_000_000)
    parser.add_argument(
        "--workers", type=int, default=None, help="skip-annotate --workers (default: all cores)"
    )
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument(
        "--dir", type=Path, default=None, help="where to write the data (default: a temp dir)"
    )
    parser.add_argument("--generate", nargs=2, metavar=("FRAMES", "DIR"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.generate:
        frames, folder = int(args.generate[0]), Path(args.generate[1])
        actions, eef = make_data(frames)
        write_hdf5(folder / f"bench_{frames}.hdf5", actions, eef)
        write_zarr(folder / f"bench_{frames}.zarr", actions, eef)
        return

    root = args.dir or Path(tempfile.mkdtemp(prefix="skip-bench-"))
    root.mkdir(parents=True, exist_ok=True)
    env_python = sys.executable
    extra = [] if args.workers is None else ["--workers", str(args.workers)]
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores, data in {root}")

    rows = []
    try:
        for frames in (args.frames, args.big_frames):
            t = time.perf_counter()
            h5 = root / f"bench_{frames}.hdf5"
            zs = root / f"bench_{frames}.zarr"
            # In a child, so this process stays small while it measures the others.
            subprocess.run([env_python, __file__, "--generate", str(frames), str(root)], check=True)
            print(f"generated {frames:,} frames in {time.perf_counter() - t:.1f} s")
            for fmt, src, bare_code in (("hdf5", h5, BARE_HDF5), ("zarr", zs, BARE_ZARR)):
                out = root / f"labels_{fmt}_{frames}.zarr"
                bare = best([env_python, "-c", bare_code, str(src)], args.repeat)
                cmd = [env_python, "-m", "skip_cli.commands.annotate", str(src), "--out", str(out),
                       "--overwrite", "--quiet", *extra]  # fmt: skip
                ours = best(cmd, args.repeat)
                rows.append((fmt, frames, bare, ours))
                print(
                    f"  {fmt}: bare {bare.seconds:.2f} s ({bare.output}), "
                    f"skip-annotate {ours.seconds:.2f} s, ratio {ours.seconds / bare.seconds:.2f}, "
                    f"peak RSS {ours.peak_tree_mb:.0f} MB "
                    f"(largest process {ours.peak_process_mb:.0f} MB)"
                )
            h5.unlink()
            shutil.rmtree(zs)
    finally:
        if args.dir is None:
            shutil.rmtree(root, ignore_errors=True)

    print()
    header = ("source", "frames", "bare s", "skip s", "ratio", "Mframes/s", "peak MB", "largest MB")
    print("{:<6} {:>10} {:>8} {:>8} {:>6} {:>10} {:>8} {:>11}".format(*header))
    for fmt, frames, bare, ours in rows:
        print(
            f"{fmt:<6} {frames:>10,} {bare.seconds:>8.2f} {ours.seconds:>8.2f} "
            f"{ours.seconds / bare.seconds:>6.2f} {frames / ours.seconds / 1e6:>10.2f} "
            f"{ours.peak_tree_mb:>8.0f} {ours.peak_process_mb:>11.0f}"
        )
    for fmt in ("hdf5", "zarr"):
        small, big = (r for r in rows if r[0] == fmt)
        growth = big[3].peak_tree_mb - small[3].peak_tree_mb
        ratio = small[3].seconds / small[2].seconds
        print(
            f"{fmt}: time ratio {ratio:.2f} (target <= 2), "
            f"peak RSS {small[3].peak_tree_mb:.0f} MB (target < 400), "
            f"growth {args.frames:,} -> {args.big_frames:,} frames: {growth:+.0f} MB (target: 50)"
        )


if __name__ == "__main__":
    main()
