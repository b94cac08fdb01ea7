"""Type stubs of the Rust extension (crates/msk-py)."""

from typing import Any, TypedDict, final

import numpy as np
import numpy.typing as npt

__all__ = [
    "DataError",
    "NotNative",
    "ParameterError",
    "SkipError",
    "Stop",
    "Stopped",
    "__version__",
    "annotate",
    "annotate_block",
    "annotate_many",
    "bend_score",
    "binary_like_many",
    "check_episode",
    "check_params",
    "high_ratio",
    "relabel_chunks",
    "signals_used",
]

__version__: str

class SkipError(ValueError): ...
class ParameterError(SkipError): ...
class DataError(SkipError): ...
class NotNative(TypeError): ...
class Stopped(RuntimeError): ...

@final
class Stop:
    def __init__(self) -> None: ...
    def set(self) -> None: ...
    def is_set(self) -> bool: ...

class _Params(TypedDict):
    window: int
    q: float
    min_len: int
    bend_cutoff: float
    bend_q: float
    bend_expand: int
    keyframe_radius: int
    exclude_head: float
    stop_frac: float
    use_bend: bool
    use_keyframes: bool
    labeler: str

_F64 = npt.NDArray[np.float64]
_Labels = tuple[
    _F64,
    _F64,
    npt.NDArray[np.bool_],
    npt.NDArray[np.bool_],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    float,
]

def annotate(
    actions: npt.NDArray[Any],
    positions: npt.NDArray[Any] | None,
    gripper: npt.NDArray[Any] | None,
    params: _Params,
    external: _F64 | None = None,
) -> _Labels: ...
def annotate_many(
    episodes: list[Any],
    params: _Params,
    external: list[_F64] | None = None,
    stop: Stop | None = None,
) -> list[_Labels]: ...

_Block = tuple[
    npt.NDArray[np.float32],
    npt.NDArray[np.float32],
    npt.NDArray[np.bool_],
    npt.NDArray[np.bool_],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    npt.NDArray[np.int64],
    _F64,
]

def annotate_block(
    actions: npt.NDArray[Any],
    positions: npt.NDArray[Any] | None,
    gripper: npt.NDArray[Any] | None,
    ends: npt.NDArray[np.int64],
    params: _Params,
    gripper_episodes: npt.NDArray[np.bool_] | None = None,
    stop: Stop | None = None,
) -> _Block: ...
def binary_like_many(
    column: npt.NDArray[np.float64], starts: npt.NDArray[np.int64]
) -> npt.NDArray[np.bool_]: ...
def check_episode(
    actions: npt.NDArray[Any],
    positions: npt.NDArray[Any] | None,
    gripper: npt.NDArray[Any] | None,
    params: _Params,
    external: _F64 | None = None,
) -> None: ...
def check_params(params: _Params) -> None: ...
def high_ratio(actions: npt.NDArray[Any], window: int) -> _F64: ...
def signals_used(params: _Params) -> tuple[bool, bool]: ...
def bend_score(positions: npt.NDArray[Any], window: int) -> _F64: ...
def relabel_chunks(
    actions: npt.NDArray[Any], t_star: npt.NDArray[np.int64], horizon: int
) -> tuple[_F64, npt.NDArray[np.bool_]]: ...
