"""Scripted demonstrations as absolute targets, written as a robomimic-layout HDF5.

A demonstration is made in two passes from one seeded initial state:

1. **Expert path.** Meta-World's scripted policy runs closed loop through
   :class:`~skip_cli.bench.env.AbsoluteTargetEnv`. Its delta action is turned into an absolute
   target the way Meta-World itself applies it: ``target = mocap + clip(delta) / 100`` (the
   mocap position the native environment would command), gripper effort kept.
2. **Slowed replay.** That target path is stretched in time by ``1 / expert_speed`` (linear
   interpolation of the positions along the step index, each gripper command held over its
   stretched span) and executed open loop from the same initial state. The executed targets,
   up to the first success, are the demonstration's ``actions``; the observation before each
   one is its ``obs``.

**Default expert speed 0.5, fixed before any policy was trained.** The scripted experts move at
the controller's top speed in free space (saturated P-control, 1 cm per axis per step), which
human teleoperation, the data SkiP is meant for, does not: human demonstrations dwell and
creep through transit. Half speed doubles the transit steps while keeping the expert's own
path through contacts, and gives demonstrations of 70-290 steps (task means 92-190;
pick-place 88-121, drawer-open 166-178, button-press 94-105 over seeds 0-19): long enough for
MSK's 16-step windows once the first 20% of each episode is excluded, short enough for
closed-loop evaluation on a CPU. Slowing the *closed-loop* expert instead
was tried and rejected: the pick-place expert's grasp relies on the mocap leading the hand,
and slowed it grasps the puck too high and drags or drops it (19/20 successes over 20 seeds
at speed 0.5, 11/20 at 0.25, against 20/20 at 1).

Only successful demonstrations are kept: a seed whose expert path or slowed replay fails is
recorded in ``env_args["failed_seeds"]`` and the next seed is tried. Each kept demonstration
replays open loop from its recorded ``rand_vec`` with the same success (tests check this).

File layout (robomimic): ``data/demo_N/actions`` (T, 4) absolute ``[x, y, z, gripper]``;
``data/demo_N/obs/<key>`` (T, d) for the keys of :attr:`AbsoluteTargetEnv.obs_keys`
(``robot0_eef_pos`` first); ``rewards``, ``dones`` (T,), ``inner_steps`` (T,) per action;
``demo_N`` attributes ``num_samples``, ``seed``, ``rand_vec``, ``success``, ``sim_steps``,
``expert_steps``; ``data`` attributes ``total`` and ``env_args`` (JSON).
"""

from __future__ import annotations

import json
import math
import os
import uuid
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from skip_cli.bench.env import (
    AbsoluteTargetEnv,
    FloatArray,
    WrapperSettings,
    task_spec,
)

DEFAULT_EXPERT_SPEED = 0.5
MIN_EXPERT_SPEED = 0.01
"""The slowest expert speed the commands take: a demonstration holds about its expert's
steps (up to 500) over the speed, 50,000 simulated steps at 0.01 (at 1e-9 the stretched
path alone asked for 425 GiB)."""
MAX_SEED = 2**63 - 1
"""Seeds are stored as int64 attributes (a seed of 2**64 failed at the write, after every
demonstration was made)."""
"""Fixed in advance; see the module docstring for why."""

EXPERT_MAX_STEPS = 500
"""Executed steps the closed-loop expert may take (Meta-World's ``max_path_length``)."""

SETTLE_STEPS = 10
"""Expert steps recorded past its first success (see :func:`expert_path`); the slowed replay
stops at its own first success, so these only matter where it comes later."""

FORMAT_VERSION = 1


@dataclass
class Demo:
    """One demonstration, as written to ``data/demo_N``."""

    seed: int
    rand_vec: FloatArray
    actions: FloatArray
    """(T, 4) absolute targets ``[x, y, z, gripper]`` as executed."""
    obs: dict[str, FloatArray]
    """(T, d) per key: the observation before each action."""
    rewards: FloatArray
    inner_steps: npt.NDArray[np.int64]
    success: bool
    expert_steps: int
    """Steps the closed-loop expert took to its first success (at speed 1)."""

    @property
    def steps(self) -> int:
        return int(self.actions.shape[0])

    @property
    def sim_steps(self) -> int:
        return int(self.inner_steps.sum())


@dataclass
class Rollout:
    """What executing a fixed list of actions did (see :func:`run_actions`)."""

    actions: FloatArray
    obs: dict[str, FloatArray]
    rewards: FloatArray
    inner_steps: npt.NDArray[np.int64]
    success: bool
    final_state: FloatArray
    """:meth:`AbsoluteTargetEnv.sim_state` after the last action."""


def make_expert(task: str) -> Any:
    """Meta-World's scripted policy for ``task`` (``get_action(raw_obs)`` gives deltas)."""
    from metaworld.policies import ENV_POLICY_MAP

    task_spec(task)
    policy_cls: Any = ENV_POLICY_MAP[task]
    return policy_cls()


def expert_target(env: AbsoluteTargetEnv, delta_action: npt.ArrayLike) -> FloatArray:
    """An absolute action from a scripted delta action: the mocap position Meta-World would
    command (``mocap + clip(delta, -1, 1) / 100``, clipped to the workspace) and the gripper."""
    a = np.asarray(delta_action, dtype=np.float64).reshape(-1)
    low, high = env.workspace
    target = np.clip(
        env.mocap_pos + np.clip(a[:3], -1.0, 1.0) * env.unwrapped.action_scale, low, high
    )
    return np.concatenate([target, [float(np.clip(a[3], -1.0, 1.0))]])


def expert_path(
    env: AbsoluteTargetEnv,
    expert: Any,
    seed: int,
    *,
    max_steps: int = EXPERT_MAX_STEPS,
    extra_steps: int = SETTLE_STEPS,
) -> tuple[FloatArray, FloatArray, int | None]:
    """Run the scripted expert closed loop from ``seed`` until ``extra_steps`` after its first
    success, or ``max_steps``.

    The extra steps carry the path past the edge of the success region: a slowed replay that
    stops where the expert first succeeded can fall just short (a carried puck hangs lower at
    rest than in motion). Returns ``(start, path, first_success)``: the mocap position at
    reset, the (T, 4) absolute actions the expert issued, and the number of steps to its first
    success (None when it never succeeded).
    """
    env.reset(seed=seed)
    start = env.mocap_pos
    path: list[FloatArray] = []
    first_success: int | None = None
    with warnings.catch_warnings():
        # metaworld.policies.move warns whenever its gain saturates, i.e. on most steps.
        warnings.filterwarnings("ignore", message="Constant", category=UserWarning)
        while env.executed_steps < max_steps:
            if first_success is not None and env.executed_steps >= first_success + extra_steps:
                break
            action = expert_target(env, expert.get_action(env.raw_obs))
            path.append(action)
            if env.step(action).success and first_success is None:
                first_success = env.executed_steps
    return start, np.asarray(path, dtype=np.float64).reshape(-1, 4), first_success


def stretch(start: npt.ArrayLike, path: npt.ArrayLike, speed: float) -> FloatArray:
    """The absolute ``path`` (T, 4) slowed to ``speed`` in (0, 1]: ``ceil(T / speed)`` actions.

    Action ``j`` sits at step index ``u = (j + 1) * speed`` of the original path, whose
    positions are interpolated linearly from ``start`` (index 0) through the path's targets
    (indices 1..T); its gripper command is that of target ``ceil(u)``. Speed 1 gives the path.
    """
    if not 0.0 < speed <= 1.0:
        raise ValueError(f"expert speed must be in (0, 1], got {speed}")
    p = np.asarray(path, dtype=np.float64).reshape(-1, 4)
    t = p.shape[0]
    if t == 0:
        return p.copy()
    n = math.ceil(t / speed - 1e-9)
    u = np.minimum(np.arange(1, n + 1, dtype=np.float64) * speed, float(t))
    knots = np.vstack([np.asarray(start, dtype=np.float64).reshape(1, 3), p[:, :3]])
    index = np.arange(t + 1, dtype=np.float64)
    xyz = np.column_stack([np.interp(u, index, knots[:, k]) for k in range(3)])
    segment = np.clip(np.ceil(u - 1e-9).astype(np.int64), 1, t) - 1
    return np.column_stack([xyz, p[segment, 3]])


def run_actions(
    env: AbsoluteTargetEnv,
    actions: npt.ArrayLike,
    *,
    seed: int | None = None,
    rand_vec: npt.ArrayLike | None = None,
    stop_on_success: bool = True,
) -> Rollout:
    """Reset (from ``seed`` or ``rand_vec``) and execute ``actions`` open loop, recording the
    observation before each action. Stops after the first success when ``stop_on_success``."""
    acts = np.asarray(actions, dtype=np.float64).reshape(-1, 4)
    obs = env.reset(seed=seed, rand_vec=None if rand_vec is None else np.asarray(rand_vec))
    keys = env.obs_keys
    seen: dict[str, list[FloatArray]] = {k: [] for k in keys}
    rewards: list[float] = []
    inner: list[int] = []
    done = 0
    for action in acts:
        for k in keys:
            seen[k].append(obs[k])
        result = env.step(action)
        obs = result.obs
        rewards.append(result.reward)
        inner.append(result.inner_steps)
        done += 1
        if result.success and stop_on_success:
            break
    return Rollout(
        actions=acts[:done].copy(),
        obs={
            k: np.asarray(v, dtype=np.float64).reshape(done, -1) if v else np.zeros((0, 0))
            for k, v in seen.items()
        },
        rewards=np.asarray(rewards, dtype=np.float64),
        inner_steps=np.asarray(inner, dtype=np.int64),
        success=env.succeeded,
        final_state=env.sim_state(),
    )


def record_demo(
    env: AbsoluteTargetEnv, expert: Any, seed: int, *, speed: float = DEFAULT_EXPERT_SPEED
) -> Demo | None:
    """One demonstration from ``seed`` at expert ``speed``; None when the expert path or its
    slowed replay fails."""
    start, path, first_success = expert_path(env, expert, seed)
    if first_success is None:
        return None
    slowed = stretch(start, path, speed)
    rollout = run_actions(env, slowed, seed=seed)
    if not rollout.success:
        return None
    return Demo(
        seed=int(seed),
        rand_vec=env.rand_vec,
        actions=rollout.actions,
        obs=rollout.obs,
        rewards=rollout.rewards,
        inner_steps=rollout.inner_steps,
        success=True,
        expert_steps=first_success,
    )


@dataclass
class DemoSet:
    """Demonstrations of one task and the settings that made them."""

    task: str
    expert_speed: float
    base_seed: int
    settings: WrapperSettings
    demos: list[Demo]
    failed_seeds: list[int]
    obs_keys: tuple[str, ...]

    def env_args(self) -> dict[str, Any]:
        """The ``data.attrs["env_args"]`` record (robomimic's keys first)."""
        from importlib.metadata import version

        import mujoco

        return {
            "env_name": self.task,
            "type": "metaworld-absolute",
            "env_kwargs": self.settings.to_dict(),
            "task": self.task,
            "expert_speed": self.expert_speed,
            "seed": self.base_seed,
            "seeds": [d.seed for d in self.demos],
            "failed_seeds": list(self.failed_seeds),
            "wrapper": {
                **self.settings.to_dict(),
                "action": "absolute hand target [x, y, z] (m) + gripper command in [-1, 1]",
                "inner_step": "one do_simulation of frame_skip=5 MuJoCo steps (12.5 ms)",
            },
            "obs_keys": list(self.obs_keys),
            "only_successful": True,
            "settle_steps": SETTLE_STEPS,
            "expert_max_steps": EXPERT_MAX_STEPS,
            "versions": {"metaworld": version("metaworld"), "mujoco": mujoco.__version__},
            "format_version": FORMAT_VERSION,
        }


def generate_demos(
    task: str,
    count: int,
    *,
    speed: float = DEFAULT_EXPERT_SPEED,
    seed: int = 0,
    settings: WrapperSettings | None = None,
    max_attempts: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> DemoSet:
    """``count`` successful demonstrations of ``task`` from seeds ``seed, seed + 1, ...``.

    Failed seeds are skipped and recorded; ``RuntimeError`` after ``max_attempts`` seeds
    (default ``2 * count + 10``). ``progress(kept, tried)`` is called after each seed.
    """
    task_spec(task)
    if count < 1:
        raise ValueError(f"the number of demonstrations must be positive, got {count}")
    if not 0.0 < speed <= 1.0:
        raise ValueError(f"expert speed must be in (0, 1], got {speed}")
    cfg = settings or WrapperSettings()
    attempts = max_attempts if max_attempts is not None else 2 * count + 10
    demos: list[Demo] = []
    failed: list[int] = []
    with AbsoluteTargetEnv(
        task,
        tolerance=cfg.tolerance,
        max_travel=cfg.max_travel,
        max_inner_steps=cfg.max_inner_steps,
    ) as env:
        expert = make_expert(task)
        s = seed
        while len(demos) < count:
            if len(demos) + len(failed) >= attempts:
                raise RuntimeError(
                    f"{task}: only {len(demos)} of {count} demonstrations succeeded in "
                    f"{attempts} seeds (failed: {failed[:10]}{'...' if len(failed) > 10 else ''})"
                )
            demo = record_demo(env, expert, s, speed=speed)
            if demo is None:
                failed.append(s)
            else:
                demos.append(demo)
            s += 1
            if progress is not None:
                progress(len(demos), len(demos) + len(failed))
        keys = env.obs_keys
    return DemoSet(
        task=task,
        expert_speed=float(speed),
        base_seed=int(seed),
        settings=cfg,
        demos=demos,
        failed_seeds=failed,
        obs_keys=keys,
    )


def write_hdf5(
    demo_set: DemoSet,
    path: str | os.PathLike[str],
    *,
    overwrite: bool = False,
    replaces: Callable[[Path], bool] | None = None,
) -> Path:
    """Write ``demo_set`` as a robomimic-layout HDF5 at ``path``.

    The file appears only by rename from a temporary file beside it, so an interrupted
    write never leaves a partial ``path``. ``FileExistsError`` when ``path`` exists and
    ``overwrite`` is False, or (checked again at the rename) when ``replaces`` says the file
    there is none ``overwrite`` may replace. Without ``overwrite`` the file is put in place
    only if none appeared meanwhile (another run's is kept, not replaced).
    """
    import h5py

    out = Path(path)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists (pass overwrite to replace it)")
    out.parent.mkdir(parents=True, exist_ok=True)
    # Not mkstemp: its 0600 mode would survive the rename; h5py creates with the umask's mode.
    tmp_name = str(out.with_name(f".{out.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"))
    try:
        with h5py.File(tmp_name, "w") as f:
            data = f.create_group("data")
            total = 0
            for i, demo in enumerate(demo_set.demos):
                g = data.create_group(f"demo_{i}")
                g.create_dataset("actions", data=demo.actions.astype(np.float64))
                obs = g.create_group("obs")
                for key in demo_set.obs_keys:
                    obs.create_dataset(key, data=demo.obs[key].astype(np.float64))
                g.create_dataset("rewards", data=demo.rewards.astype(np.float64))
                dones = np.zeros(demo.steps, dtype=np.int64)
                dones[-1] = 1
                g.create_dataset("dones", data=dones)
                g.create_dataset("inner_steps", data=demo.inner_steps.astype(np.int64))
                g.attrs["num_samples"] = demo.steps
                g.attrs["seed"] = demo.seed
                g.attrs["rand_vec"] = demo.rand_vec.astype(np.float64)
                g.attrs["success"] = bool(demo.success)
                g.attrs["sim_steps"] = demo.sim_steps
                g.attrs["expert_steps"] = demo.expert_steps
                total += demo.steps
            data.attrs["total"] = total
            data.attrs["env_args"] = json.dumps(demo_set.env_args())
        if not overwrite:
            try:
                os.link(tmp_name, out)  # fails where a file appeared meanwhile
            except FileExistsError:
                raise FileExistsError(
                    f"{out} appeared while the demonstrations were generated (another run's?); "
                    "pass --overwrite to replace it"
                ) from None
            except OSError:  # a filesystem without hard links
                if out.exists() or out.is_symlink():
                    raise FileExistsError(f"{out} exists; pass --overwrite to replace it") from None
                os.replace(tmp_name, out)
            else:
                os.unlink(tmp_name)
        else:
            if (out.exists() or out.is_symlink()) and replaces is not None and not replaces(out):
                raise FileExistsError(
                    f"{out} appeared while the demonstrations were generated and is not a "
                    "file --overwrite replaces"
                )
            os.replace(tmp_name, out)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return out


@dataclass
class StoredDemo:
    """A demonstration read back from a file (enough to replay it)."""

    name: str
    seed: int
    rand_vec: FloatArray
    actions: FloatArray
    success: bool


def read_demos(path: str | os.PathLike[str]) -> tuple[dict[str, Any], list[StoredDemo]]:
    """``(env_args, demos)`` of a file written by :func:`write_hdf5`, demos in natural order."""
    import h5py

    from skip_cli.sources.base import natural_sorted

    with h5py.File(path, "r") as f:
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"])
        demos = [
            StoredDemo(
                name=name,
                seed=int(data[name].attrs["seed"]),
                rand_vec=np.asarray(data[name].attrs["rand_vec"], dtype=np.float64),
                actions=np.asarray(data[name]["actions"], dtype=np.float64),
                success=bool(data[name].attrs["success"]),
            )
            for name in natural_sorted(list(data.keys()))
        ]
    return env_args, demos


def replay(
    env: AbsoluteTargetEnv, demo: StoredDemo | Demo, *, stop_on_success: bool = False
) -> Rollout:
    """Execute a demonstration's actions open loop from its recorded initial state."""
    return run_actions(env, demo.actions, rand_vec=demo.rand_vec, stop_on_success=stop_on_success)


def summarize(demo_set: DemoSet) -> dict[str, float]:
    """Steps and inner steps per demonstration (mean, min, max) and the failure count: the
    counts and the extremes as integers, the means as floats."""
    steps = np.array([d.steps for d in demo_set.demos], dtype=np.int64)
    sims = np.array([d.sim_steps for d in demo_set.demos], dtype=np.int64)
    return {
        "demos": len(demo_set.demos),
        "failed": len(demo_set.failed_seeds),
        "steps_mean": float(steps.mean()),
        "steps_min": int(steps.min()),
        "steps_max": int(steps.max()),
        "sim_steps_mean": float(sims.mean()),
    }


__all__: Sequence[str] = (
    "DEFAULT_EXPERT_SPEED",
    "Demo",
    "DemoSet",
    "Rollout",
    "StoredDemo",
    "expert_path",
    "expert_target",
    "generate_demos",
    "make_expert",
    "read_demos",
    "record_demo",
    "replay",
    "run_actions",
    "stretch",
    "summarize",
    "write_hdf5",
)
