"""Label one generated episode with skip_cli.annotate and print what it found.

A reach, a grasp with a jittery alignment, a transport and a place: the key segments should
cover the grasp and the place, and the free-space frames should skip to them.
"""

from __future__ import annotations

import numpy as np

import skip_cli


def episode(t: int = 300, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, t)
    xyz = np.stack([np.sin(np.pi * s), s, 0.2 * np.cos(2 * np.pi * s)], axis=1)
    align = (s > 0.45) & (s < 0.55)
    xyz[align] += rng.normal(scale=0.004, size=(int(align.sum()), 3))
    gripper = ((s > 0.5) & (s < 0.9)).astype(np.float64)
    actions = np.concatenate([xyz, gripper[:, None]], axis=1)
    return actions, xyz, gripper


def main() -> None:
    actions, positions, gripper = episode()
    labels = skip_cli.annotate(actions, positions, gripper, window=16, q=0.75)
    t = len(labels)
    skip = ~labels.key
    print(f"frames {t}, key frames {int(labels.key.sum())} ({labels.key.mean():.0%})")
    print(f"threshold tau = {labels.threshold:.3g}")
    for start, end in labels.segments:
        print(f"  key segment [{start:3d}, {end:3d}]  ({end - start + 1} frames)")
    jump = labels.t_star[skip] - np.arange(t)[skip]
    print(f"skip frames jump {jump.mean():.1f} frames ahead on average (max {jump.max()})")


if __name__ == "__main__":
    main()
