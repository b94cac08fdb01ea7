"""Meta-World v3 tasks driven by absolute end-effector targets.

Each action is ``[x, y, z, gripper]``: an absolute target for the hand (Meta-World's ``hand``
body, the ``robot0_eef_pos`` observation) and a gripper command in ``[-1, 1]`` (1 closes).
:meth:`AbsoluteTargetEnv.step` executes one action the way RLBench executes a waypoint: it moves
the mocap toward the target by at most ``max_travel`` per inner simulator step, and stops when
the hand is within ``tolerance`` of the target or after ``max_inner_steps`` inner steps. One
action is one executed step; the inner steps it took are counted and returned. Success is the
task's own ``evaluate_state``.

Inner steps call ``do_simulation`` directly, never Meta-World's ``step()``: that one raises after
``max_path_length`` (500) calls and would count inner steps as path length (TRAPS.md).

Initial states are Meta-World's "random vectors" (object and goal positions), drawn with the
task's own sampler from an episode seed. Any integer seed gives its own initial state, so the
50 fixed goals of ``metaworld.MT1`` do not limit how many demonstrations or evaluation
episodes there are; :func:`evaluation_seeds` picks seeds disjoint from a demonstration file's.
``reset(rand_vec=...)`` restores a recorded initial state exactly, for open-loop replay.

Pinned to ``metaworld==3.1.1`` (the ``bench`` extra): the wrapper sets the same private
attributes that ``metaworld.env_dict`` sets for its goal-observable environments.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

TOLERANCE = 0.01
"""Default reach tolerance (m). The hand hangs 3.5-4 mm below its mocap under gravity at rest,
so a tolerance must exceed that; 1 cm is also one native Meta-World step's largest move."""

MAX_TRAVEL = 0.01
"""Default mocap travel per inner step (m): Meta-World's own largest per-step move
(``action_scale`` 1/100 at a full action), so a far target never yanks the weld."""

MAX_INNER_STEPS = 100
"""Default inner-step cap per action: crosses 0.7 m of workspace (70 steps at 1 cm) and
leaves about 30 steps for the hand to settle, which it does from 3 cm to 1 cm in about 25."""

GRIPPER_CLOSED = 1.0
GRIPPER_OPEN = -1.0

EVAL_SEED_START = 1_000_000
"""Where :func:`evaluation_seeds` starts counting by default (demonstrations start at 0)."""


@dataclass(frozen=True)
class TaskSpec:
    """A supported task: its Meta-World name and what its object slots hold."""

    name: str
    objects: tuple[str, ...]
    """Names of the objects in the observation, in Meta-World's order (``<name>_pos``/``_quat``)."""


TASKS: dict[str, TaskSpec] = {
    spec.name: spec
    for spec in (
        TaskSpec("pick-place-v3", ("puck",)),
        TaskSpec("drawer-open-v3", ("drawer_handle",)),
        TaskSpec("button-press-v3", ("button",)),
        TaskSpec("bin-picking-v3", ("cube",)),
        TaskSpec("button-press-topdown-v3", ("button",)),
        TaskSpec("dial-turn-v3", ("dial",)),
        TaskSpec("door-close-v3", ("door_handle",)),
        TaskSpec("drawer-close-v3", ("drawer_handle",)),
        TaskSpec("faucet-open-v3", ("faucet_handle",)),
        TaskSpec("pick-out-of-hole-v3", ("puck",)),
        TaskSpec("push-back-v3", ("puck",)),
        TaskSpec("reach-v3", ("puck",)),
        TaskSpec("window-close-v3", ("window_handle",)),
        TaskSpec("window-open-v3", ("window_handle",)),
    )
}
"""The tasks whose scripted expert, slowed to speed 0.5 and 0.25, succeeded on 20 of 20 seeds
through this wrapper (and replays open loop). Left out: tasks whose expert fails through it at
speed 1 (assembly, basketball, hammer, peg-insert-side, shelf-place, stick-*, sweep*, ...),
fails when slowed (push, push-wall, handle-pull at 0.25), or presses against a stop for most
of its steps (lever-pull, plate-slide: about 80 inner steps per action); and the very short
ones (handle-press, door-unlock: about 20 steps)."""


def task_spec(task: str) -> TaskSpec:
    """The :class:`TaskSpec` of ``task``; ``ValueError`` listing the supported ones otherwise."""
    try:
        return TASKS[task]
    except KeyError:
        raise ValueError(f"unknown task {task!r}; supported: {', '.join(sorted(TASKS))}") from None


@dataclass(frozen=True)
class WrapperSettings:
    """How an absolute target is executed (written to a demonstration file's ``env_args``)."""

    tolerance: float = TOLERANCE
    max_travel: float = MAX_TRAVEL
    max_inner_steps: int = MAX_INNER_STEPS

    def __post_init__(self) -> None:
        if not (self.tolerance > 0 and np.isfinite(self.tolerance)):
            raise ValueError(f"tolerance must be positive, got {self.tolerance}")
        if not (self.max_travel > 0 and np.isfinite(self.max_travel)):
            raise ValueError(f"max_travel must be positive, got {self.max_travel}")
        if self.max_inner_steps < 1:
            raise ValueError(f"max_inner_steps must be >= 1, got {self.max_inner_steps}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class StepResult:
    """What one executed action did."""

    obs: dict[str, FloatArray]
    """The named observation after the action (the keys of :attr:`AbsoluteTargetEnv.obs_keys`)."""
    success: bool
    """The task's ``evaluate_state`` success after the action."""
    reached: bool
    """True when the hand ended within ``tolerance`` of the (workspace-clipped) target."""
    inner_steps: int
    """Inner simulator steps the action took (1 to ``max_inner_steps``)."""
    reward: float
    info: dict[str, float] = field(default_factory=dict)
    """``evaluate_state``'s info (success, distances, reward terms)."""


@dataclass(frozen=True)
class ChunkResult:
    """What executing a chunk of actions did (see :meth:`AbsoluteTargetEnv.execute`)."""

    steps: int
    """Actions executed from the chunk (fewer than its length when stopped early)."""
    inner_steps: int
    success: bool
    """True when the task succeeded at some executed action of the chunk."""
    last: StepResult | None
    """The last executed action's result (None when nothing was executed)."""


class AbsoluteTargetEnv:
    """A Meta-World v3 task whose actions are absolute hand targets plus a gripper command.

    ``env = AbsoluteTargetEnv("pick-place-v3")``; ``obs = env.reset(seed=7)``;
    ``result = env.step([x, y, z, g])``. The counters :attr:`executed_steps`,
    :attr:`sim_steps` and :attr:`succeeded` run from the last :meth:`reset`.
    """

    action_dim = 4

    def __init__(
        self,
        task: str,
        *,
        tolerance: float = TOLERANCE,
        max_travel: float = MAX_TRAVEL,
        max_inner_steps: int = MAX_INNER_STEPS,
    ) -> None:
        self.spec = task_spec(task)
        self.settings = WrapperSettings(
            tolerance=float(tolerance),
            max_travel=float(max_travel),
            max_inner_steps=int(max_inner_steps),
        )
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS

        env: Any = ALL_V3_ENVIRONMENTS[task]()
        # What metaworld.env_dict's goal-observable classes do: goal in the observation, task set.
        env._partially_observable = False
        del env.sawyer_observation_space
        env._set_task_called = True
        self._env = env
        self._mocap_id = int(env.model.body_mocapid[env.data.body("mocap").id])
        n_objects = len(env._get_pos_objects()) // 3
        if n_objects != len(self.spec.objects):
            raise RuntimeError(
                f"{task}: Meta-World reports {n_objects} objects, the task table names "
                f"{len(self.spec.objects)} (metaworld version other than 3.1.1?)"
            )
        self._rand_vec: FloatArray | None = None
        self._seed: int | None = None
        self.executed_steps = 0
        """Actions executed since the last reset."""
        self.sim_steps = 0
        """Inner simulator steps since the last reset."""
        self.succeeded = False
        """True once the task has succeeded since the last reset."""
        self._raw_obs: FloatArray = np.zeros(39)

    # -- properties ------------------------------------------------------------------------

    @property
    def task(self) -> str:
        return self.spec.name

    @property
    def unwrapped(self) -> Any:
        """The Meta-World environment underneath (``SawyerXYZEnv``)."""
        return self._env

    @property
    def obs_keys(self) -> tuple[str, ...]:
        """Names of the observation arrays, in order (the ``obs/`` keys of a demo file)."""
        keys = ["robot0_eef_pos", "robot0_gripper_opening"]
        for name in self.spec.objects:
            keys += [f"{name}_pos", f"{name}_quat"]
        keys.append("goal_pos")
        return tuple(keys)

    @property
    def workspace(self) -> tuple[FloatArray, FloatArray]:
        """(low, high) bounds of the mocap; targets are clipped into them."""
        return (
            np.asarray(self._env.mocap_low, dtype=np.float64).copy(),
            np.asarray(self._env.mocap_high, dtype=np.float64).copy(),
        )

    @property
    def eef_pos(self) -> FloatArray:
        """The hand position now (what targets are compared with)."""
        return np.array(self._env.get_endeff_pos(), dtype=np.float64)

    @property
    def mocap_pos(self) -> FloatArray:
        """The mocap position now (where the weld pulls the hand)."""
        return np.array(self._env.data.mocap_pos[self._mocap_id], dtype=np.float64)

    @property
    def rand_vec(self) -> FloatArray:
        """The initial state of the current episode (object and goal positions)."""
        if self._rand_vec is None:
            raise RuntimeError("call reset() first")
        return self._rand_vec.copy()

    @property
    def seed(self) -> int | None:
        """The seed the current episode was reset with (None for a ``rand_vec`` reset)."""
        return self._seed

    @property
    def raw_obs(self) -> FloatArray:
        """Meta-World's flat 39-d observation after the last reset or step (scripted policies
        read this one)."""
        return self._raw_obs.copy()

    # -- episode ---------------------------------------------------------------------------

    def sample_rand_vec(self, seed: int) -> FloatArray:
        """The initial state that ``seed`` gives, drawn by the task's own sampler.

        The task's rejection loops (pick-place keeps puck and goal 15 cm apart) run inside its
        ``reset_model``, so a seeded reset draws it; :meth:`reset` then restores it exactly.
        """
        env = self._env
        env._freeze_rand_vec = False
        env.seeded_rand_vec = True
        env.seed(int(seed))
        env.reset()
        vec = np.array(env._last_rand_vec, dtype=np.float64)
        env._freeze_rand_vec = True
        return vec

    def reset(
        self, *, seed: int | None = None, rand_vec: Sequence[float] | FloatArray | None = None
    ) -> dict[str, FloatArray]:
        """Start an episode from ``seed`` or from a recorded ``rand_vec`` (exactly one).

        The two agree: ``reset(seed=s)`` and ``reset(rand_vec=<its rand_vec>)`` give the same
        simulator state bit for bit. Returns the named observation.
        """
        if (seed is None) == (rand_vec is None):
            raise ValueError("reset needs exactly one of seed= or rand_vec=")
        if seed is not None:
            vec = self.sample_rand_vec(seed)
        else:
            vec = np.array(rand_vec, dtype=np.float64).reshape(-1)
            expected = self._env._random_reset_space.low.size
            if vec.shape != (expected,):
                raise ValueError(f"{self.task}: rand_vec needs {expected} values, got {vec.size}")
        env = self._env
        env._freeze_rand_vec = True
        env._last_rand_vec = vec.copy()
        raw, _ = env.reset()
        self._raw_obs = np.asarray(raw, dtype=np.float64)
        self._rand_vec = vec
        self._seed = None if seed is None else int(seed)
        self.executed_steps = 0
        self.sim_steps = 0
        self.succeeded = False
        return self.observation()

    def observation(self) -> dict[str, FloatArray]:
        """The last observation split into named arrays (:attr:`obs_keys`)."""
        return split_observation(self._raw_obs, self.spec.objects)

    def step(self, action: Sequence[float] | FloatArray) -> StepResult:
        """Execute one absolute action ``[x, y, z, gripper]``.

        The target is clipped into :attr:`workspace` and the gripper into [-1, 1]. The mocap
        moves toward the target by at most ``max_travel`` per inner step; the action ends when
        the hand is within ``tolerance`` of the target (after at least one inner step) or after
        ``max_inner_steps``.
        """
        if self._rand_vec is None:
            raise RuntimeError("call reset() first")
        import mujoco

        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (self.action_dim,) or not np.isfinite(a).all():
            raise ValueError(f"an action is 4 finite numbers [x, y, z, gripper], got {action!r}")
        env = self._env
        low, high = self.workspace
        target = np.clip(a[:3], low, high)
        grip = float(np.clip(a[3], -1.0, 1.0))
        ctrl = np.array([grip, -grip])
        s = self.settings
        mocap_id = self._mocap_id
        hand = env.data.body("hand")
        inner = 0
        reached = False
        while inner < s.max_inner_steps:
            mocap = np.array(env.data.mocap_pos[mocap_id], dtype=np.float64)
            delta = target - mocap
            dist = float(np.linalg.norm(delta))
            if dist > s.max_travel:
                delta *= s.max_travel / dist
            env.data.mocap_pos[mocap_id] = mocap + delta
            env.data.mocap_quat[mocap_id] = np.array([1.0, 0.0, 1.0, 0.0])
            env.do_simulation(ctrl, env.frame_skip)
            inner += 1
            # mj_step leaves body positions one substep old; compare the hand where it is now.
            mujoco.mj_kinematics(env.model, env.data)
            if float(np.linalg.norm(hand.xpos - target)) <= s.tolerance:
                reached = True
                break
        return self._finish_step(grip, inner, reached)

    def _finish_step(self, grip: float, inner: int, reached: bool) -> StepResult:
        """What Meta-World's ``step()`` does after simulating, without its path-length count."""
        import mujoco

        env = self._env
        for site in env._target_site_config:
            env._set_pos_site(*site)
        mujoco.mj_forward(env.model, env.data)
        space = env.sawyer_observation_space
        raw = np.clip(env._get_obs(), space.low, space.high).astype(np.float64)
        self._raw_obs = raw
        reward, info = env.evaluate_state(raw, np.array([0.0, 0.0, 0.0, grip], dtype=np.float32))
        success = bool(float(info["success"]) > 0.5)
        self.executed_steps += 1
        self.sim_steps += inner
        self.succeeded = self.succeeded or success
        return StepResult(
            obs=self.observation(),
            success=success,
            reached=reached,
            inner_steps=inner,
            reward=float(reward),
            info={k: float(v) for k, v in info.items()},
        )

    def execute(
        self,
        chunk: Iterable[Sequence[float]] | FloatArray,
        *,
        stop_on_success: bool = True,
        max_steps: int | None = None,
    ) -> ChunkResult:
        """Execute a chunk of absolute actions, one executed step each, in order.

        Stops early at the first success (``stop_on_success``) or once :attr:`executed_steps`
        reaches ``max_steps`` (an episode's step limit). The counters keep running across chunks.
        """
        steps = 0
        inner = 0
        success = False
        last: StepResult | None = None
        for action in chunk:
            if max_steps is not None and self.executed_steps >= max_steps:
                break
            last = self.step(action)
            steps += 1
            inner += last.inner_steps
            success = success or last.success
            if success and stop_on_success:
                break
        return ChunkResult(steps=steps, inner_steps=inner, success=success, last=last)

    def sim_state(self) -> FloatArray:
        """qpos, qvel and mocap position concatenated (for checks that two runs agree)."""
        data = self._env.data
        return np.concatenate(
            [
                np.asarray(data.qpos, dtype=np.float64),
                np.asarray(data.qvel, dtype=np.float64),
                np.asarray(data.mocap_pos, dtype=np.float64).reshape(-1),
            ]
        )

    def close(self) -> None:
        self._env.close()

    def __enter__(self) -> AbsoluteTargetEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def split_observation(raw: FloatArray, objects: Sequence[str]) -> dict[str, FloatArray]:
    """Meta-World's flat observation as named arrays.

    Layout (metaworld 3.1.1): hand xyz (3), normalised finger opening (1), 14 object slots
    (position 3 + quaternion 4 per object), the previous frame's 18 (dropped here: frame
    stacking is the policy's business), goal xyz (3).
    """
    raw = np.asarray(raw, dtype=np.float64)
    out: dict[str, FloatArray] = {
        "robot0_eef_pos": raw[0:3].copy(),
        "robot0_gripper_opening": raw[3:4].copy(),
    }
    for i, name in enumerate(objects):
        base = 4 + 7 * i
        out[f"{name}_pos"] = raw[base : base + 3].copy()
        out[f"{name}_quat"] = raw[base + 3 : base + 7].copy()
    out["goal_pos"] = raw[36:39].copy()
    return out


def evaluation_seeds(
    count: int, *, exclude: Iterable[int] = (), start: int = EVAL_SEED_START
) -> list[int]:
    """``count`` episode seeds from ``start`` up, skipping ``exclude`` (a demo file's seeds).

    Every seed gives its own initial state (see the module docstring), so disjoint seeds mean
    evaluation episodes that no demonstration started from.
    """
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    banned = {int(s) for s in exclude}
    seeds: list[int] = []
    seed = int(start)
    while len(seeds) < count:
        if seed not in banned:
            seeds.append(seed)
        seed += 1
    return seeds
