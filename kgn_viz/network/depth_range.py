"""The depth working range: one rule for the network input in training and at inference.

Depth nearer than ``lo`` or farther than ``hi`` metres is treated as missing (0) before the
network sees it. Real sensors return walls, floors and clutter several metres away that a
tabletop grasp network should ignore; with the rule the network never sees them, whether a
sensor reported them or not. ``kgn_viz.network.model.prepare_frame`` applies it (with the range
stored in the checkpoint's ``ModelConfig.depth_range``), and both the Predictor and the
training cache go through ``prepare_frame``.

The generator's cameras sit 0.4-1.2 m from the table center, so every object lies within
about 1.45 m; 1.5 m keeps the objects and the table around them.
"""

from __future__ import annotations

import numpy as np

WORKING_RANGE = (0.15, 1.5)  # metres (lo, hi)


def apply_working_range(depth: np.ndarray, working_range: tuple[float, float] | None = WORKING_RANGE) -> np.ndarray:
    """float32 copy of ``depth`` with values outside [lo, hi] set to 0 (missing); None: no rule."""
    d = np.asarray(depth, np.float32)
    if working_range is None:
        return d.copy()
    lo, hi = working_range
    return np.where((d >= lo) & (d <= hi), d, np.float32(0.0)).astype(np.float32)
