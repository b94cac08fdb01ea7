"""``results.md`` and ``sr_steps.png`` from the rows of a ``skip-bench run``.

Each cell is the mean and standard deviation (population, ``ddof=0``) over seeds of the per-seed
values in ``results.json``; Steps$_{succ}$ averages only the seeds with a success. The plot puts
success rate against Steps, one marker per (method, task): the marker's shape is the method,
its colour the task, error bars one std over seeds. matplotlib is imported only by
:func:`plot_sr_steps`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from skip_cli.bench.run import BenchConfig

METRICS = ("success_rate", "steps", "steps_success", "calls", "sim_steps")
LABELS = {
    "skip": "SkiP (msk)",
    "dense": "dense BC",
    "keyframes": "KF-only",
    "subsample": "subsample",
}
MARKERS = {"skip": "o", "dense": "s", "keyframes": "^", "subsample": "D"}
MARKDOWN_FILE = "results.md"
PLOT_FILE = "sr_steps.png"


def _methods(rows: Sequence[dict[str, Any]]) -> list[str]:
    from skip_cli.bench.run import METHODS

    present = {str(r["method"]) for r in rows}
    return [m for m in METHODS if m in present] + sorted(present - set(METHODS))


def _tasks(rows: Sequence[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(str(r["task"]) for r in rows))


def aggregate(rows: Sequence[dict[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    """Per (task, method): ``seeds`` and, per metric, ``(mean, std, n)`` over the seeds that
    have a value (``(nan, nan, 0)`` where none has)."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for task in _tasks(rows):
        for method in _methods(rows):
            sel = [r for r in rows if r["task"] == task and r["method"] == method]
            if not sel:
                continue
            cell: dict[str, Any] = {"seeds": len(sel)}
            for metric in METRICS:
                values = [float(r[metric]) for r in sel if r[metric] is not None]
                if values:
                    cell[metric] = (float(np.mean(values)), float(np.std(values)), len(values))
                else:
                    cell[metric] = (math.nan, math.nan, 0)
            out[(task, method)] = cell
    return out


def _fmt(value: tuple[float, float, int], digits: int) -> str:
    mean, std, n = value
    if n == 0:
        return "-"
    if n == 1:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def markdown(
    rows: Sequence[dict[str, Any]],
    *,
    config: BenchConfig | None = None,
    seeds: dict[str, dict[str, Any]] | None = None,
) -> str:
    """The results table: a block per task, a row per method, and the average over tasks."""
    cells = aggregate(rows)
    tasks = _tasks(rows)
    methods = _methods(rows)
    lines = ["# skip-bench results", ""]
    if config is not None:
        lines += [
            f"Tasks {', '.join(config.tasks)}; {config.demos} demonstrations at expert speed "
            f"{config.expert_speed:g}; {config.seeds} seeds x {config.episodes} evaluation "
            f"episodes; MLP {config.layers} x {config.hidden}, {config.steps} optimiser steps "
            f"of batch {config.batch_size} (lr {config.lr:g}) for every method.",
            "",
        ]
    lines += [
        "Mean ± std over seeds. SR: success rate. Steps: executed steps per episode, failures "
        "counted at the step limit. Steps_succ: over successful episodes. Calls: policy calls "
        "per episode (each chunk is executed whole, no temporal ensembling). Sim: inner "
        "simulator steps per episode.",
        "",
        "| task | method | SR ↑ | Steps ↓ | Steps_succ ↓ | calls ↓ | sim steps ↓ |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in tasks:
        for method in methods:
            c = cells.get((task, method))
            if c is None:
                continue
            lines.append(
                f"| {task} | {LABELS.get(method, method)} | {_fmt(c['success_rate'], 3)} | "
                f"{_fmt(c['steps'], 1)} | {_fmt(c['steps_success'], 1)} | "
                f"{_fmt(c['calls'], 2)} | {_fmt(c['sim_steps'], 0)} |"
            )
    if len(tasks) > 1:
        for method in methods:
            per_task = [cells[(t, method)] for t in tasks if (t, method) in cells]
            avg = []
            for metric in METRICS:
                values = [c[metric][0] for c in per_task if c[metric][2] > 0]
                avg.append(f"{np.mean(values):.{_DIGITS[metric]}f}" if values else "-")
            lines.append(
                f"| **average** | {LABELS.get(method, method)} | " + " | ".join(avg) + " |"
            )
    if seeds:
        lines += [
            "",
            "Per (task, seed): H is the msk labels' horizon (every method's chunk length), K "
            "the subsample stride; the step limit is the limit factor (2 by default) times the "
            "longest demonstration.",
            "",
            "| task | seed | H | K | step limit | demo steps (mean / max) |",
            "|---|---|---|---|---|---|",
        ]
        for key in sorted(seeds, key=lambda k: (seeds[k]["task"], int(seeds[k]["seed"]))):
            m = seeds[key]
            if m["task"] not in tasks:
                continue
            lines.append(
                f"| {m['task']} | {m['seed']} | {m['horizon']} | {m['stride']} | "
                f"{m['step_limit']} | {m['demo_steps_mean']:.1f} / {m['demo_steps_max']} |"
            )
    return "\n".join(lines) + "\n"


_DIGITS = {"success_rate": 3, "steps": 1, "steps_success": 1, "calls": 2, "sim_steps": 0}


def plot_sr_steps(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Success rate against Steps, one marker per (method, task), to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = aggregate(rows)
    tasks = _tasks(rows)
    methods = _methods(rows)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=120)
    try:
        for ti, task in enumerate(tasks):
            colour = colours[ti % len(colours)]
            for method in methods:
                c = cells.get((task, method))
                if c is None:
                    continue
                (sx, sxs, _), (sy, sys_, _) = c["steps"], c["success_rate"]
                ax.errorbar(
                    sx,
                    sy,
                    xerr=sxs,
                    yerr=sys_,
                    marker=MARKERS.get(method, "x"),
                    color=colour,
                    markersize=8,
                    linestyle="none",
                    capsize=3,
                )
        for method in methods:
            ax.plot([], [], MARKERS.get(method, "x"), color="0.3", label=LABELS.get(method, method))
        for ti, task in enumerate(tasks):
            ax.plot([], [], "-", color=colours[ti % len(colours)], label=task)
        ax.set_xlabel("Steps (executed steps per episode, failures at the limit) ↓")
        ax.set_ylabel("success rate ↑")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        ax.set_title("skip-bench: success vs Steps (upper left is better)")
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)
    return path


def write_report(
    rows: Sequence[dict[str, Any]],
    out: Path,
    *,
    config: BenchConfig | None = None,
    seeds: dict[str, dict[str, Any]] | None = None,
) -> tuple[Path, Path]:
    """Write ``out/results.md`` and ``out/sr_steps.png`` (each by rename from a temporary)."""
    import os

    md = out / MARKDOWN_FILE
    tmp = out / f".{MARKDOWN_FILE}.{os.getpid()}.tmp"
    tmp.write_text(markdown(rows, config=config, seeds=seeds), encoding="utf-8")
    os.replace(tmp, md)
    png = out / PLOT_FILE
    tmp_png = out / f".{PLOT_FILE}.{os.getpid()}.tmp.png"
    try:
        plot_sr_steps(rows, tmp_png)
        os.replace(tmp_png, png)
    finally:
        tmp_png.unlink(missing_ok=True)
    return md, png


__all__ = ["aggregate", "markdown", "plot_sr_steps", "write_report"]
