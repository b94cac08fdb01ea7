"""Shared ``Annotated`` option aliases of the skip-cli commands (one place, one wording)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

# Typer reads these annotations at run time (PEP 604 unions need Python 3.10, as required).
ActionsOption = Annotated[
    str | None,
    typer.Option(
        "--actions",
        help="Selector of the actions, e.g. 'actions' or 'action[0:7]'.",
        show_default=False,
    ),
]
EefOption = Annotated[
    str | None,
    typer.Option(
        "--eef",
        help="Selector of the end-effector positions, e.g. 'obs/robot0_eef_pos' or 'actions[0:3]'.",
        show_default=False,
    ),
]
GripperOption = Annotated[
    str | None,
    typer.Option(
        "--gripper",
        help="Selector of the gripper signal, e.g. 'actions[-1]' or 'action[6,13]'.",
        show_default=False,
    ),
]
DimsOption = Annotated[
    str | None,
    typer.Option(
        "--dims",
        help="Action columns used for the spectrum only, e.g. '0:3' or '0,1,2'.",
        show_default=False,
    ),
]
EpisodesOption = Annotated[
    str | None,
    typer.Option(
        "--episodes",
        help="Episodes to use: names, positions (3, episode_3) or ranges (0:50), comma separated.",
        show_default=False,
    ),
]
FilterKeyOption = Annotated[
    str | None,
    typer.Option(
        "--filter-key", help="Use the episodes listed in robomimic's mask/K.", show_default=False
    ),
]
WorkersOption = Annotated[
    int | None,
    typer.Option(
        "--workers",
        help="Worker processes; 1 labels in this process (still on every core).",
        show_default="all cores, as processes for large datasets on 4 or more cores",
    ),
]
OverwriteOption = Annotated[bool, typer.Option("--overwrite", help="Replace an existing output.")]
JsonOption = Annotated[bool, typer.Option("--json", help="Print the summary as JSON on stdout.")]
QuietOption = Annotated[bool, typer.Option("--quiet", help="No progress bar and no summary table.")]
ExternalOption = Annotated[
    Path | None,
    typer.Option(
        "--external",
        help="Masks for --labeler external: a .npz (one 0/1 array per episode name), "
        "or a .npy / zarr array of all frames concatenated.",
        show_default=False,
    ),
]
