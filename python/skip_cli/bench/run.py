"""``skip-bench run``: SkiP against dense behaviour cloning on Meta-World, closed loop.

For each task and seed the run makes scripted demonstrations (:mod:`skip_cli.bench.demos`),
labels them with ``skip-annotate`` twice (the ``msk`` labeler and ``keyframes``), and trains
four policies with the same architecture, training budget (optimiser steps, batch size, learning
rate) and horizon H, the ``msk`` labels' own (their longest key segment, SPEC section 4):

- ``skip``: the ``msk`` labels' relabeled targets (SkiP);
- ``dense``: the dense baseline, ``t_star = t + 1`` (``skip-train --dense``);
- ``keyframes``: SkiP's relabeling on the ``keyframes`` labeler's segments (the paper's KF-only);
- ``subsample``: dense targets on every K-th frame, K frames apart (``--dense --stride K``).
  K defaults to :func:`compression` of the ``msk`` labels at their horizon, rounded (at
  least 2): the demonstration frames per executed action when SkiP's chunks are executed
  whole through the demonstrations, as the rollouts execute them, so the baseline skips as
  much as SkiP does, uniformly instead of where the labels say.

**Rollouts** follow the paper's protocol: each policy call yields an (H, d) chunk of absolute
targets executed whole (stopping only at success or the step limit) before the next call; no
temporal ensembling; Steps counts executed actions (``env.step`` calls) until termination.
The step limit of a (task, seed) is :data:`LIMIT_FACTOR` times its longest demonstration
(pick-place at speed 0.5: about 2 x 130 = 260). Evaluation episodes start from
:func:`~skip_cli.bench.env.evaluation_seeds`, disjoint from every demonstration seed (kept or
failed); demonstrations of run seed s start at episode seed ``1000 s``, evaluation at
``1_000_000 + 10_000 s``. Every method of a (task, seed) is evaluated on the same episodes.

**Metrics** per (task, seed, method), written as a row of ``DIR/results.json``:
``success_rate``; ``steps`` (mean executed steps over all episodes, failures counted at the
limit); ``steps_success`` (over successful episodes; null when none); ``calls`` (policy calls
per episode); ``sim_steps`` (inner simulator steps per episode). ``results.json`` is rewritten
after each row (write, fsync, rename), so an interrupted run resumes where it stopped and
computes only the missing rows; ``DIR/run.json`` holds the configuration, and a resumed run
with another configuration is refused. ``DIR/work/<task>/seed<s>/`` keeps the demonstrations,
labels and policies (a resumed run reuses finished ones).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from skip_cli.bench.demos import DEFAULT_EXPERT_SPEED, MIN_EXPERT_SPEED
from skip_cli.bench.env import EVAL_SEED_START, TASKS, WrapperSettings, evaluation_seeds
from skip_cli.exceptions import SkipError

if TYPE_CHECKING:
    from skip_cli.bench.env import AbsoluteTargetEnv
    from skip_cli.train import Demonstrations, Policy, TrainOptions

METHODS = ("skip", "dense", "keyframes", "subsample")
"""The compared methods, in report order."""

LIMIT_FACTOR = 2.0
"""The step limit of a (task, seed) is this times its longest demonstration, rounded up."""

DEMO_SEED_STRIDE = 1000
"""Demonstrations of run seed s start at episode seed ``DEMO_SEED_STRIDE * s``."""

EVAL_SEED_STRIDE = 10_000
"""Evaluation episodes of run seed s start at ``EVAL_SEED_START + EVAL_SEED_STRIDE * s``."""

MAX_DEMOS = (DEMO_SEED_STRIDE - 10) // 2
"""The most demonstrations per run seed: generating them tries up to ``2 * demos + 10``
episode seeds, which must stay below the next run seed's first."""

MAX_LIMIT_FACTOR = 1000.0

DEFAULT_STEPS = 1000
"""Optimiser steps per policy. With batch 256 that is about 5 passes over pick-place's 50
demonstrations (about 4,700 samples). Measured: the default run (pick-place-v3, 50 demos at
speed 0.5, 3 seeds, 100 episodes, MLP 3 x 256) took 8 min 55 s wall (476 s CPU, 1.1 GB RSS) on
the shared 2-core CPU: per seed about 10 s of demonstrations and labels, 5-15 s of training
and 15-75 s of rollouts per method (failing episodes, run to the step limit, cost the most)."""

DEFAULT_BATCH = 256
DEFAULT_HIDDEN = 256
DEFAULT_LAYERS = 3
DEFAULT_LR = 1e-3

RESULTS_FILE = "results.json"
WORK_DIR = "work"
"""Demonstrations, labels and policies of each (task, seed), below ``DIR``."""
CONFIG_FILE = "run.json"
ROW_KEYS = (
    "task",
    "method",
    "seed",
    "success_rate",
    "steps",
    "steps_success",
    "calls",
    "sim_steps",
)
CONFIG_FORMAT = "skip-bench-run/1"
STRIDE_RULE = "frames per executed action"
"""How the subsample stride K is derived where ``--stride`` is not given (:func:`compression`
at the msk labels' horizon)."""


class ConfigMismatchError(ValueError):
    """``DIR`` holds results of another configuration."""


@dataclass(frozen=True)
class BenchConfig:
    """Everything a ``skip-bench run`` depends on (``DIR/run.json`` without the task list)."""

    tasks: tuple[str, ...] = ("pick-place-v3",)
    demos: int = 50
    expert_speed: float = DEFAULT_EXPERT_SPEED
    seeds: int = 3
    episodes: int = 100
    steps: int = DEFAULT_STEPS
    batch_size: int = DEFAULT_BATCH
    hidden: int = DEFAULT_HIDDEN
    layers: int = DEFAULT_LAYERS
    lr: float = DEFAULT_LR
    stride: int | None = None
    """K of the subsample baseline; None: the msk labels' :func:`compression` at their
    horizon, rounded."""
    limit_factor: float = LIMIT_FACTOR
    device: str = "auto"
    """Training device (rollouts predict on CPU)."""
    threads: int = 1
    """torch CPU threads while training. One: the MLP is small, and on a shared 2-core machine
    two threads were 4-9 times slower than one (200 steps: 46 s against 5-12 s)."""
    settings: WrapperSettings = field(default_factory=WrapperSettings)

    def check(self) -> None:
        """``ValueError`` naming the first option out of range."""
        unknown = [t for t in self.tasks if t not in TASKS]
        if unknown:
            raise ValueError(f"unknown task {unknown[0]!r}; supported: {', '.join(sorted(TASKS))}")
        if not self.tasks:
            raise ValueError("--tasks names no task")
        if len(set(self.tasks)) != len(self.tasks):
            raise ValueError("--tasks names a task twice")
        for name, value in (
            ("demos", self.demos),
            ("seeds", self.seeds),
            ("episodes", self.episodes),
            ("steps", self.steps),
            ("batch-size", self.batch_size),
            ("hidden", self.hidden),
            ("threads", self.threads),
        ):
            if value < 1:
                raise ValueError(f"--{name} must be at least 1, got {value}")
        if self.demos < 2:
            raise ValueError("--demos must be at least 2 (one is held out for validation)")
        if self.layers < 0:
            raise ValueError(f"--layers must be at least 0, got {self.layers}")
        if not MIN_EXPERT_SPEED <= self.expert_speed <= 1.0:
            raise ValueError(
                f"--expert-speed must be in [{MIN_EXPERT_SPEED:g}, 1], got {self.expert_speed}"
            )
        cores = os.cpu_count() or 1
        if self.threads > cores:
            raise ValueError(
                f"--threads must be at most the {cores} cores here, got {self.threads}"
            )
        if self.stride is not None and self.stride < 2:
            raise ValueError(f"--stride must be at least 2, got {self.stride}")
        if not (math.isfinite(self.limit_factor) and 0 < self.limit_factor <= MAX_LIMIT_FACTOR):
            raise ValueError(
                f"--limit-factor must be in (0, {MAX_LIMIT_FACTOR:g}], got {self.limit_factor:g}"
            )
        # Each run seed draws demonstrations and evaluation episodes from its own range of
        # episode seeds; these bounds keep the ranges of different run seeds apart.
        for name, value, most in (
            ("demos", self.demos, MAX_DEMOS),
            ("episodes", self.episodes, EVAL_SEED_STRIDE),
            ("seeds", self.seeds, EVAL_SEED_START // DEMO_SEED_STRIDE),
        ):
            if value > most:
                raise ValueError(
                    f"--{name} must be at most {most} (the episode seeds of one run seed "
                    f"would reach another's), got {value}"
                )
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"--lr must be positive, got {self.lr}")
        text = self.device.strip().lower()
        if text not in ("auto", "cpu", "cuda") and not re.fullmatch(r"cuda:\d+", text):
            raise ValueError(f"--device must be auto, cpu or cuda, got {self.device!r}")

    def identity(self) -> dict[str, Any]:
        """What must agree for rows of two runs to belong to one table (all but tasks, seeds)."""
        d = asdict(self)
        del d["tasks"], d["seeds"]
        d["settings"] = self.settings.to_dict()
        if self.stride is None:
            # How K is found: a run begun under the earlier rule (frames per decision of a
            # one-step policy) must not be resumed into this one's table.
            d["stride_rule"] = STRIDE_RULE
        return d


@dataclass(frozen=True)
class EpisodeStats:
    """One evaluation episode."""

    seed: int
    success: bool
    steps: int
    calls: int
    sim_steps: int


@dataclass
class SeedContext:
    """What the methods of one (task, seed) share: data, horizon, K, limit, eval seeds."""

    task: str
    seed: int
    work: Path
    skip_data: Demonstrations
    keyframe_data: Demonstrations
    horizon: int
    stride: int
    limit: int
    eval_seeds: list[int]
    demo_steps_max: int
    demo_steps_mean: float


Progress = Callable[[str, str, int, str], None]
"""``progress(stage, task, seed, method)``; stage is demos, annotate, train or rollout."""


# -- results.json ------------------------------------------------------------------------


def write_json_atomic(path: Path, value: Any) -> None:
    """Write ``value`` as JSON to ``path`` by write, fsync and rename of a file beside it
    (NaN is refused, not written)."""
    from skip_cli.labels import write_text_durably

    write_text_durably(path, json.dumps(value, indent=2, allow_nan=False) + "\n")


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a ``results.json`` (empty when it does not exist)."""
    if not path.exists():
        return []
    try:
        rows = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read the results: {e}") from None
    if not isinstance(rows, list) or not all(
        isinstance(r, dict) and all(k in r for k in ROW_KEYS) for r in rows
    ):
        raise ValueError(f"{path}: not a skip-bench results list (rows need {', '.join(ROW_KEYS)})")
    return rows


def row_key(row: dict[str, Any]) -> tuple[str, int, str]:
    return (str(row["task"]), int(row["seed"]), str(row["method"]))


def check_config(out: Path, config: BenchConfig) -> None:
    """Write ``DIR/run.json``, or check that the one there has the same configuration."""
    path = out / CONFIG_FILE
    identity = json.loads(json.dumps(config.identity()))
    if path.exists():
        try:
            stored = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: cannot read: {e}") from None
        if not isinstance(stored, dict) or stored.get("format") != CONFIG_FORMAT:
            raise ValueError(f"{path}: not a skip-bench configuration ({CONFIG_FORMAT})")
        if stored.get("config") != identity:
            old = stored.get("config") or {}
            diff = sorted(k for k in set(old) | set(identity) if old.get(k) != identity.get(k))
            raise ConfigMismatchError(
                f"{out} holds results of another configuration (differs in: "
                f"{', '.join(diff)}); choose another --out or pass --overwrite"
            )
        tasks = list(dict.fromkeys([*stored.get("tasks", []), *config.tasks]))
        seeds = max(int(stored.get("seeds", 0)), config.seeds)
    else:
        if any(out.iterdir()):
            raise ValueError(
                f"{out} is not empty and holds no {CONFIG_FILE}: not a skip-bench run folder"
            )
        tasks, seeds = list(config.tasks), config.seeds
    write_json_atomic(
        path, {"format": CONFIG_FORMAT, "config": identity, "tasks": tasks, "seeds": seeds}
    )


# -- the pieces --------------------------------------------------------------------------


def compression(t_star: Iterable[np.ndarray[Any, Any]], horizon: int = 1) -> float:
    """Mean over episodes of the demonstration frames advanced per executed action when
    each decision, at frame t, executes the chunk ``a[t_star[t]], ..., a[t_star[t] + H - 1]``
    whole, as the rollouts do: (T - 1) over the actions executed from frame 0 to the last
    frame. 1 for dense labels at any H; K for the subsample baseline of stride K (H actions
    K frames apart advance H K frames)."""
    if horizon < 1:
        raise ValueError(f"horizon must be at least 1, got {horizon}")
    ratios = []
    for ts in t_star:
        ts = np.asarray(ts, dtype=np.int64)
        frames = len(ts)
        if frames < 2:
            continue
        t, executed = 0, 0
        while t < frames - 1:
            start = max(int(ts[t]), t + 1)
            if start >= frames:
                break
            n = min(horizon, frames - start)  # the chunk's targets inside the episode
            executed += n
            t = start + n - 1
        ratios.append((frames - 1) / max(executed, 1))
    return float(np.mean(ratios)) if ratios else 1.0


def step_limit(demo_lengths: Sequence[int], factor: float = LIMIT_FACTOR) -> int:
    """``factor`` times the longest demonstration, rounded up."""
    return math.ceil(factor * max(demo_lengths))


def policy_obs(policy: Policy, obs: dict[str, np.ndarray[Any, Any]]) -> np.ndarray[Any, Any]:
    """The environment's named observation as the flat vector the policy reads
    (its selectors are ``obs/<key>`` paths into the demonstration file)."""
    return policy.observation({f"obs/{k}": v for k, v in obs.items()})


def rollout_episode(policy: Policy, env: AbsoluteTargetEnv, seed: int, limit: int) -> EpisodeStats:
    """One closed-loop episode: predict a chunk, execute it whole (up to success or the step
    limit), repeat until success or ``limit`` executed steps."""
    obs = env.reset(seed=seed)
    calls = 0
    while not env.succeeded and env.executed_steps < limit:
        chunk = policy.predict(policy_obs(policy, obs))
        calls += 1
        # execute's max_steps counts from the reset: the limit itself leaves what remains.
        result = env.execute(chunk, stop_on_success=True, max_steps=limit)
        if result.steps == 0:  # pragma: no cover - a chunk always has H >= 1 actions
            break
        obs = env.observation()
    return EpisodeStats(
        seed=seed,
        success=env.succeeded,
        steps=env.executed_steps,
        calls=calls,
        sim_steps=env.sim_steps,
    )


def evaluate(
    policy: Policy,
    task: str,
    seeds: Sequence[int],
    limit: int,
    settings: WrapperSettings,
    *,
    on_episode: Callable[[int], None] | None = None,
) -> list[EpisodeStats]:
    """Every episode of ``seeds`` with ``policy``."""
    from skip_cli.bench.env import AbsoluteTargetEnv

    out = []
    with AbsoluteTargetEnv(
        task,
        tolerance=settings.tolerance,
        max_travel=settings.max_travel,
        max_inner_steps=settings.max_inner_steps,
    ) as env:
        for i, s in enumerate(seeds):
            out.append(rollout_episode(policy, env, s, limit))
            if on_episode is not None:
                on_episode(i + 1)
    return out


def summarize(
    task: str, method: str, seed: int, episodes: Sequence[EpisodeStats]
) -> dict[str, Any]:
    """A ``results.json`` row from a method's evaluation episodes."""
    succ = [e for e in episodes if e.success]
    return {
        "task": task,
        "method": method,
        "seed": seed,
        "success_rate": len(succ) / len(episodes),
        "steps": float(np.mean([e.steps for e in episodes])),
        "steps_success": float(np.mean([e.steps for e in succ])) if succ else None,
        "calls": float(np.mean([e.calls for e in episodes])),
        "sim_steps": float(np.mean([e.sim_steps for e in episodes])),
        "episodes": len(episodes),
    }


def make_demos(config: BenchConfig, task: str, seed: int, path: Path) -> None:
    """The (task, seed) demonstrations at ``path`` (kept when a finished file is there)."""
    if path.exists():
        return
    from skip_cli.bench.demos import generate_demos, write_hdf5

    demo_set = generate_demos(
        task,
        config.demos,
        speed=config.expert_speed,
        seed=DEMO_SEED_STRIDE * seed,
        settings=config.settings,
    )
    write_hdf5(demo_set, path)


def annotate(source: Path, out: Path, labeler: str) -> None:
    """``skip-annotate SOURCE --out OUT --labeler LABELER`` (kept when finished)."""
    if out.exists():
        return
    from skip_cli.annotate_job import default_params
    from skip_cli.commands.annotate import Options, run_annotate

    params = {**default_params(), "labeler": labeler}
    run_annotate(
        Options(
            source=str(source),
            out=out,
            params=params,
            actions=None,
            eef=None,
            gripper=None,
            dims=None,
            external=None,
            filter_key=None,
            episodes=None,
            workers=1,
            overwrite=False,
            json=False,
            quiet=True,
        )
    )


def method_options(
    config: BenchConfig, method: str, ctx: SeedContext
) -> tuple[Demonstrations, TrainOptions]:
    """(data, TrainOptions) of ``method``: same architecture, budget and horizon for all."""
    from skip_cli.train import TrainOptions

    base = TrainOptions(
        horizon=ctx.horizon,
        steps=config.steps,
        batch_size=config.batch_size,
        lr=config.lr,
        hidden=config.hidden,
        layers=config.layers,
        device=config.device,
        seed=ctx.seed,
    )
    if method == "skip":
        return ctx.skip_data, base
    if method == "dense":
        return ctx.skip_data, replace(base, dense=True)
    if method == "keyframes":
        return ctx.keyframe_data, base
    if method == "subsample":
        return ctx.skip_data, replace(base, dense=True, stride=ctx.stride)
    raise ValueError(f"unknown method {method!r}")


def train_policy(config: BenchConfig, method: str, ctx: SeedContext) -> Path:
    """Train ``method``'s policy into the seed's work folder (kept when finished)."""
    out = ctx.work / "policies" / method
    if (out / "policy.pt").exists():
        return out
    import torch

    from skip_cli.train import train

    data, options = method_options(config, method, ctx)
    before = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        train(data, out=out, options=options, overwrite=out.exists())
    finally:
        torch.set_num_threads(before)
    return out


def prepare_seed(
    config: BenchConfig, task: str, seed: int, work: Path, progress: Progress
) -> SeedContext:
    """Demonstrations, both labelings and what the methods share, for one (task, seed)."""
    import h5py

    from skip_cli.train import read_demonstrations

    work.mkdir(parents=True, exist_ok=True)
    demos = work / "demos.hdf5"
    progress("demos", task, seed, "")
    make_demos(config, task, seed, demos)
    progress("annotate", task, seed, "")
    annotate(demos, work / "msk.zarr", "msk")
    annotate(demos, work / "keyframes.zarr", "keyframes")
    # The source as it lies now: the labels record it relative to where the run started,
    # and a run resumed from elsewhere (or a copied run folder) reads its own demos.
    skip_data = read_demonstrations(work / "msk.zarr", demos)
    keyframe_data = read_demonstrations(work / "keyframes.zarr", demos)
    horizon = skip_data.labels_horizon
    if horizon < 1:
        raise RuntimeError(f"{task} seed {seed}: the msk labels have no key segment (horizon 0)")
    stride = config.stride or max(2, round(compression(skip_data.t_star, horizon)))
    with h5py.File(demos, "r") as f:
        env_args = json.loads(f["data"].attrs["env_args"])
    lengths = [len(a) for a in skip_data.actions]
    used = {int(s) for s in env_args["seeds"]} | {int(s) for s in env_args["failed_seeds"]}
    eval_seeds = evaluation_seeds(
        config.episodes, exclude=used, start=EVAL_SEED_START + EVAL_SEED_STRIDE * seed
    )
    if used & set(eval_seeds):  # pragma: no cover - evaluation_seeds excludes them
        raise RuntimeError("evaluation seeds overlap demonstration seeds")
    return SeedContext(
        task=task,
        seed=seed,
        work=work,
        skip_data=skip_data,
        keyframe_data=keyframe_data,
        horizon=horizon,
        stride=stride,
        limit=step_limit(lengths, config.limit_factor),
        eval_seeds=eval_seeds,
        demo_steps_max=max(lengths),
        demo_steps_mean=float(np.mean(lengths)),
    )


def _no_progress(stage: str, task: str, seed: int, method: str) -> None:
    return None


def run_bench(
    config: BenchConfig,
    out: Path,
    *,
    progress: Progress | None = None,
    on_episode: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every missing (task, seed, method) row into ``out`` and return all rows.

    ``results.json`` is rewritten after every row; rows already there are kept and not
    recomputed. Then ``results.md`` and ``sr_steps.png`` are written from every row of the
    configured tasks and seeds. ``on_episode(done, total)`` follows the rollouts.
    """
    from skip_cli.train.policy import resolve_device

    config.check()
    resolve_device(config.device)  # cuda without CUDA: before anything is written
    show = progress or _no_progress
    made = not out.exists()
    empty = made or not any(out.iterdir())
    out.mkdir(parents=True, exist_ok=True)
    try:
        return _run_rows(config, out, show, on_episode)
    except (ValueError, SkipError):
        if empty and not (out / RESULTS_FILE).exists():
            # An input error before the first row (a --stride that leaves no samples, found
            # once the demonstrations exist): what this run wrote goes, so that the
            # corrected command is not refused as another configuration.
            if made:
                shutil.rmtree(out, ignore_errors=True)
            else:
                from skip_cli.labels import _remove

                for child in out.iterdir():
                    with contextlib.suppress(OSError):
                        _remove(child)
        raise


def _run_rows(
    config: BenchConfig,
    out: Path,
    show: Progress,
    on_episode: Callable[[int, int], None] | None,
) -> list[dict[str, Any]]:
    """:func:`run_bench` once the folder is there."""
    from skip_cli.bench.report import write_report

    check_config(out, config)
    results = out / RESULTS_FILE
    rows = read_rows(results)
    done = {row_key(r) for r in rows}
    seed_meta: dict[str, dict[str, Any]] = _read_seed_meta(out)
    for task in config.tasks:
        for seed in range(config.seeds):
            missing = [m for m in METHODS if (task, seed, m) not in done]
            if not missing:
                continue
            work = out / WORK_DIR / task / f"seed{seed}"
            ctx = prepare_seed(config, task, seed, work, show)
            seed_meta[f"{task}/{seed}"] = {
                "task": task,
                "seed": seed,
                "horizon": ctx.horizon,
                "stride": ctx.stride,
                "step_limit": ctx.limit,
                "demo_steps_max": ctx.demo_steps_max,
                "demo_steps_mean": ctx.demo_steps_mean,
                "eval_seeds": [ctx.eval_seeds[0], ctx.eval_seeds[-1]],
            }
            _write_seed_meta(out, seed_meta)
            for method in missing:
                show("train", task, seed, method)
                policy_dir = train_policy(config, method, ctx)
                show("rollout", task, seed, method)
                row = rollout_row(config, method, ctx, policy_dir, on_episode)
                rows.append(row)
                write_json_atomic(results, rows)

    def wanted(task: str, seed: int) -> bool:
        return task in config.tasks and seed < config.seeds

    table = [r for r in rows if wanted(r["task"], int(r["seed"]))]
    meta = {k: m for k, m in seed_meta.items() if wanted(m["task"], int(m["seed"]))}
    write_report(table, out, config=config, seeds=meta)
    return rows


def rollout_row(
    config: BenchConfig,
    method: str,
    ctx: SeedContext,
    policy_dir: Path,
    on_episode: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Evaluate a trained policy on the seed's evaluation episodes: its results row."""
    from skip_cli.train import load_policy

    policy = load_policy(policy_dir, device="cpu")
    started = time.perf_counter()
    total = len(ctx.eval_seeds)
    hook = None if on_episode is None else (lambda i: on_episode(i, total))
    episodes = evaluate(
        policy, ctx.task, ctx.eval_seeds, ctx.limit, config.settings, on_episode=hook
    )
    row = summarize(ctx.task, method, ctx.seed, episodes)
    row["seconds"] = round(time.perf_counter() - started, 3)
    return row


SEEDS_FILE = "seeds.json"


def _read_seed_meta(out: Path) -> dict[str, dict[str, Any]]:
    path = out / SEEDS_FILE
    if not path.exists():
        return {}
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return value if isinstance(value, dict) else {}


def _write_seed_meta(out: Path, meta: dict[str, dict[str, Any]]) -> None:
    write_json_atomic(out / SEEDS_FILE, meta)


__all__ = [
    "CONFIG_FILE",
    "LIMIT_FACTOR",
    "METHODS",
    "RESULTS_FILE",
    "BenchConfig",
    "ConfigMismatchError",
    "EpisodeStats",
    "compression",
    "evaluate",
    "read_rows",
    "rollout_episode",
    "run_bench",
    "step_limit",
    "summarize",
    "write_json_atomic",
]
