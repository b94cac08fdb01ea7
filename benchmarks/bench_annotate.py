"""Speed and memory of skip-annotate against a bare read of the same arrays (issue 3).

    python benchmarks/bench_annotate.py [--frames 1000000] [--big-frames 4000000]
                                        [--workers N] [--repeat 3] [--dir DIR]
                                        [--formats hdf5,zarr,lerobot,mcap]

Generates a robomimic-layout HDF5 (``--frames`` / 500 demos of 500 frames, 7-d actions,
``obs/robot0_eef_pos``) and a zarr v3 ReplayBuffer of the same data, then times, each as a
fresh process and the best of ``--repeat`` runs:

- a bare h5py loop reading every demo's ``actions`` and ``obs/robot0_eef_pos`` (the zarr
  baseline reads the same two arrays chunk by chunk);
- ``skip-annotate SOURCE --out labels.zarr`` (default workers: all cores).

At ``--frames`` it also writes the same actions as a LeRobot v3.0 dataset (``action`` and
``observation.state``, 500 episodes per data file) and as a folder of MCAP files (one per
episode, ROS 2 CDR ``std_msgs/Float64MultiArray`` on ``/action``), and times skip-annotate on
them against a bare pyarrow read of every data file's ``action`` column and a bare mcap read
that decodes every ``/action`` message with mcap-ros2-support (``--formats`` picks the rows).

It prints two time ratios. The first, of whole processes (the target: at most 2x), is what
a user waits: each side's Python start and imports (h5py or zarr alone for the bare loop;
skip-annotate's command line, its readers and the core) included. The second is of the work
alone: the time skip-annotate's summary reports for its run (open, hash, read, label,
write) against the time the bare loop reports for its loop. Then the peak resident memory
of the whole process tree (sampled from /proc every 10 ms; the target: under 400 MB), and
the growth of that peak from ``--frames`` to ``--big-frames`` (the target: within 50 MB,
i.e. streaming).
A benchmark is a program, not a test: it prints, it does not assert.
"""

from __future__ import annotations

import argparse
import json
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
        block = arr[start : start + step]
        if key == "data/action":
            frames += len(block)
print(f"loop {time.perf_counter() - t:.4f} frames {frames} episodes {len(ends)}")
"""

BARE_LEROBOT = """
import sys, time
from pathlib import Path
import pyarrow.compute as pc
import pyarrow.parquet as pq
t = time.perf_counter()
frames = 0
for path in sorted(Path(sys.argv[1], "data").rglob("*.parquet")):
    column = pq.read_table(path, columns=["action"]).column("action")
    a = pc.list_flatten(column).to_numpy().reshape(len(column), -1)
    frames += len(a)
print(f"loop {time.perf_counter() - t:.4f} frames {frames}")
"""

BARE_MCAP = """
import sys, time
from pathlib import Path
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
t = time.perf_counter()
frames = 0
for path in sorted(Path(sys.argv[1]).glob("*.mcap")):
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/action"]):
            frames += len(msg.data) > 0
print(f"loop {time.perf_counter() - t:.4f} frames {frames}")
"""

LEROBOT_EPISODES_PER_FILE = 500
FLOAT64_MULTI_ARRAY_DEF = """MultiArrayLayout layout
float64[] data
================================================================================
MSG: std_msgs/MultiArrayLayout
MultiArrayDimension[] dim
uint32 data_offset
================================================================================
MSG: std_msgs/MultiArrayDimension
string label
uint32 size
uint32 stride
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


def write_lerobot(path: Path, actions: np.ndarray, eef: np.ndarray) -> None:
    """A LeRobot v3.0 dataset: ``action`` (7) and ``observation.state`` (eef xyz)."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    episodes, length, dims = actions.shape
    (path / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    data_path = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    info = {"codebase_version": "v3.0", "total_episodes": episodes,
            "total_frames": episodes * length, "fps": 30, "data_path": data_path,
            "features": {"action": {"dtype": "float32", "shape": [dims]},
                         "observation.state": {"dtype": "float32", "shape": [3]}}}  # fmt: skip
    (path / "meta" / "info.json").write_text(json.dumps(info))
    per = LEROBOT_EPISODES_PER_FILE
    for file_index, lo in enumerate(range(0, episodes, per)):
        a = actions[lo : lo + per].astype(np.float32).reshape(-1)
        p = eef[lo : lo + per].astype(np.float32).reshape(-1)
        rows = len(a) // dims
        table = pa.table({
            "action": pa.FixedSizeListArray.from_arrays(pa.array(a), dims),
            "observation.state": pa.FixedSizeListArray.from_arrays(pa.array(p), 3),
            "episode_index": pa.array(np.repeat(np.arange(lo, lo + rows // length), length)),
            "index": pa.array(np.arange(lo * length, lo * length + rows)),
        })  # fmt: skip
        out = path / data_path.format(chunk_index=0, file_index=file_index)
        out.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, out)
    index = np.arange(episodes)
    meta = pa.table({
        "episode_index": pa.array(index),
        "length": pa.array(np.full(episodes, length)),
        "data/chunk_index": pa.array(np.zeros(episodes, dtype=np.int64)),
        "data/file_index": pa.array(index // per),
        "dataset_from_index": pa.array(index * length),
        "dataset_to_index": pa.array((index + 1) * length),
    })  # fmt: skip
    pq.write_table(meta, path / "meta" / "episodes" / "chunk-000" / "file-000.parquet")


def float64_multi_array_cdr(rows: np.ndarray) -> list[bytes]:
    """CDR (little endian) of ``std_msgs/Float64MultiArray`` messages with an empty layout:
    encapsulation header, dim count 0, data_offset 0, data length, 4 bytes of padding to the
    8-byte alignment, then the float64 values."""
    import struct

    head = b"\x00\x01\x00\x00" + struct.pack("<III", 0, 0, rows.shape[1]) + b"\x00" * 4
    data = np.ascontiguousarray(rows, dtype="<f8")
    return [head + row.tobytes() for row in data]


def write_mcap(folder: Path, actions: np.ndarray) -> None:
    """One MCAP file per episode, ``/action`` as ROS 2 CDR Float64MultiArray at 30 Hz."""
    from mcap.writer import Writer

    folder.mkdir(parents=True)
    width = len(str(len(actions)))
    for i, episode in enumerate(actions):
        with (folder / f"episode_{i:0{width}d}.mcap").open("wb") as f:
            writer = Writer(f)
            writer.start(profile="ros2", library="skip-cli benchmark")
            schema = writer.register_schema(
                "std_msgs/msg/Float64MultiArray", "ros2msg", FLOAT64_MULTI_ARRAY_DEF.encode()
            )
            channel = writer.register_channel("/action", "cdr", schema)
            for k, data in enumerate(float64_multi_array_cdr(episode)):
                t = 1_700_000_000_000_000_000 + k * 33_333_333
                writer.add_message(channel, t, data, t)
            writer.finish()  # type: ignore[no-untyped-call]
    # The hand-made CDR must decode to the same numbers.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with next(iter(sorted(folder.glob("*.mcap")))).open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        first = next(iter(reader.iter_decoded_messages()))
        assert np.array_equal(first.decoded_message.data, actions[0, 0]), "CDR mismatch"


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


def loop_seconds(bare: Run) -> float:
    """The time a bare reader reports for its loop (``loop 0.4566 frames ...``)."""
    return float(bare.output.split("loop ", 1)[1].split()[0])


def work_seconds(ours: Run) -> float:
    """The time skip-annotate's ``--json`` summary reports for its run."""
    line = next(x for x in reversed(ours.output.splitlines()) if x.startswith("{"))
    return float(json.loads(line)["seconds"])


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
    parser.add_argument(
        "--formats",
        default="hdf5,zarr,lerobot,mcap",
        help="comma list of the rows to run (lerobot and mcap run at --frames only)",
    )
    parser.add_argument(
        "--generate", nargs=3, metavar=("FRAMES", "DIR", "F"), help=argparse.SUPPRESS
    )
    args = parser.parse_args()
    if args.generate:
        frames, folder = int(args.generate[0]), Path(args.generate[1])
        wanted = args.generate[2].split(",")
        actions, eef = make_data(frames)
        if "hdf5" in wanted:
            write_hdf5(folder / f"bench_{frames}.hdf5", actions, eef)
        if "zarr" in wanted:
            write_zarr(folder / f"bench_{frames}.zarr", actions, eef)
        if "lerobot" in wanted:
            write_lerobot(folder / f"bench_{frames}_lerobot", actions, eef)
        if "mcap" in wanted:
            write_mcap(folder / f"bench_{frames}_mcap", actions)
        return
    formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    known = ("hdf5", "zarr", "lerobot", "mcap")
    if not formats or any(f not in known for f in formats):
        parser.error(f"--formats takes a comma list of {', '.join(known)}")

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
            lr = root / f"bench_{frames}_lerobot"
            mc = root / f"bench_{frames}_mcap"
            cases = [
                (fmt, src, code)
                for fmt, src, code in (
                    ("hdf5", h5, BARE_HDF5),
                    ("zarr", zs, BARE_ZARR),
                    ("lerobot", lr, BARE_LEROBOT),
                    ("mcap", mc, BARE_MCAP),
                )
                if fmt in formats and (frames == args.frames or fmt in ("hdf5", "zarr"))
            ]
            if not cases:
                continue
            # In a child, so this process stays small while it measures the others.
            which = ",".join(fmt for fmt, _, _ in cases)
            subprocess.run(
                [env_python, __file__, "--generate", str(frames), str(root), which], check=True
            )
            print(f"generated {frames:,} frames ({which}) in {time.perf_counter() - t:.1f} s")
            for fmt, src, bare_code in cases:
                out = root / f"labels_{fmt}_{frames}.zarr"
                bare = best([env_python, "-c", bare_code, str(src)], args.repeat)
                cmd = [env_python, "-m", "skip_cli.commands.annotate", str(src), "--out", str(out),
                       "--overwrite", "--json", *extra]  # fmt: skip
                ours = best(cmd, args.repeat)
                rows.append((fmt, frames, bare, ours))
                print(
                    f"  {fmt}: bare {bare.seconds:.2f} s ({bare.output}), "
                    f"skip-annotate {ours.seconds:.2f} s ({work_seconds(ours):.2f} s of work), "
                    f"ratio {ours.seconds / bare.seconds:.2f}, "
                    f"of the work {work_seconds(ours) / loop_seconds(bare):.2f}, "
                    f"peak RSS {ours.peak_tree_mb:.0f} MB "
                    f"(largest process {ours.peak_process_mb:.0f} MB)"
                )
            for path in (h5, zs, lr, mc):
                if path.is_file():
                    path.unlink()
                elif path.is_dir():
                    shutil.rmtree(path)
    finally:
        if args.dir is None:
            shutil.rmtree(root, ignore_errors=True)

    print()
    header = ("source", "frames", "bare s", "skip s", "ratio", "loop s", "work s", "ratio",
              "Mframes/s", "peak MB", "largest MB")  # fmt: skip
    print("{:<7} {:>10} {:>8} {:>8} {:>6} {:>8} {:>8} {:>6} {:>10} {:>8} {:>11}".format(*header))
    for fmt, frames, bare, ours in rows:
        loop, work = loop_seconds(bare), work_seconds(ours)
        print(
            f"{fmt:<7} {frames:>10,} {bare.seconds:>8.2f} {ours.seconds:>8.2f} "
            f"{ours.seconds / bare.seconds:>6.2f} {loop:>8.2f} {work:>8.2f} {work / loop:>6.2f} "
            f"{frames / ours.seconds / 1e6:>10.2f} "
            f"{ours.peak_tree_mb:>8.0f} {ours.peak_process_mb:>11.0f}"
        )
    for fmt in ("lerobot", "mcap"):
        for _, frames, bare, ours in (r for r in rows if r[0] == fmt):
            print(
                f"{fmt}: time ratio {ours.seconds / bare.seconds:.2f} against a bare "
                f"{'pyarrow' if fmt == 'lerobot' else 'mcap'} read of {frames:,} frames, "
                f"peak RSS {ours.peak_tree_mb:.0f} MB"
            )
    for fmt in (f for f in ("hdf5", "zarr") if f in formats):
        small, big = (r for r in rows if r[0] == fmt)
        growth = big[3].peak_tree_mb - small[3].peak_tree_mb
        ratio = small[3].seconds / small[2].seconds
        work = work_seconds(small[3]) / loop_seconds(small[2])
        print(
            f"{fmt}: time ratio {ratio:.2f} of whole processes (target <= 2), {work:.2f} of "
            "the work alone, "
            f"peak RSS {small[3].peak_tree_mb:.0f} MB (target < 400), "
            f"growth {args.frames:,} -> {args.big_frames:,} frames: {growth:+.0f} MB (target: 50)"
        )


if __name__ == "__main__":
    main()
