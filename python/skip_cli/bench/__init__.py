"""skip-bench: Meta-World v3 tasks driven by absolute end-effector targets, and scripted
demonstrations of them in robomimic's HDF5 layout.

Needs the ``bench`` extra (``metaworld==3.1.1``, ``mujoco==3.3.0``); importing this package does
not import them, constructing an environment does.
"""

from skip_cli.bench.demos import (
    DEFAULT_EXPERT_SPEED,
    Demo,
    DemoSet,
    generate_demos,
    read_demos,
    replay,
    write_hdf5,
)
from skip_cli.bench.env import (
    TASKS,
    AbsoluteTargetEnv,
    ChunkResult,
    StepResult,
    TaskSpec,
    WrapperSettings,
    evaluation_seeds,
    split_observation,
)

__all__ = [
    "DEFAULT_EXPERT_SPEED",
    "TASKS",
    "AbsoluteTargetEnv",
    "ChunkResult",
    "Demo",
    "DemoSet",
    "StepResult",
    "TaskSpec",
    "WrapperSettings",
    "evaluation_seeds",
    "generate_demos",
    "read_demos",
    "replay",
    "split_observation",
    "write_hdf5",
]
