"""The one visual style of kgn-viz: colours, keypoint shapes, the heatmap colouring.

Used by the browser app (kgn_viz.app) and by the rerun recordings (kgn_viz.recording.recorder), so
a grasp, a keypoint or a heatmap looks the same in both. Colours are RGB uint8.
"""

from __future__ import annotations

import cv2
import numpy as np

from kgn_viz.keypoints import NUM_CLASSES

# ------------------------------------------------------------------------------ grasps
SUCCESS_MODE = "success score"  # decode.score's learned trial success (the app scores every grasp only in this mode)
COLOR_MODES = ("score", "match", "class", "simulation", SUCCESS_MODE)

MATCHED = np.array([40, 200, 80], dtype=np.uint8)  # prediction within tolerance of a GT grasp
UNMATCHED = np.array([230, 50, 50], dtype=np.uint8)
NO_GT = np.array([160, 160, 160], dtype=np.uint8)  # "match" colouring on a frame without GT
GT_COLOR = np.array([70, 130, 255], dtype=np.uint8)  # ground truth (not covered by a prediction)
GT_MATCHED = np.array([120, 200, 255], dtype=np.uint8)  # ground truth covered by a prediction
REF_COLOR = np.array([255, 110, 0], dtype=np.uint8)  # the KGN demo's stored predictions
COMPARE_COLOR = np.array([0, 135, 135], dtype=np.uint8)  # the second model's grasps (app: Compare with)
SELECTED = np.array([255, 230, 0], dtype=np.uint8)
PLANE_COLOR = np.array([150, 90, 220], dtype=np.uint8)  # the workspace filter's fitted table plane
# Grasp layers added from other detectors' files (app/grasp_layers.py), one colour each in turn: apart
# from the score ramp, GT blue, the reference orange and the selection yellow.
LAYER_COLORS = np.array([[220, 40, 200], [0, 170, 160], [140, 200, 30], [120, 70, 220], [150, 90, 40], [240, 80, 120]],
                        dtype=np.uint8)
OVER_STROKE = np.array([35, 35, 35], dtype=np.uint8)  # fingers of grasps wider than the Panda's 8 cm
# pybullet trial outcomes (kgn_viz.trials.world.OUTCOMES) and grasps not tried yet
OUTCOME_COLORS = {
    "success": np.array([40, 200, 80], dtype=np.uint8),
    "empty": np.array([120, 160, 220], dtype=np.uint8),
    "slip": np.array([250, 170, 30], dtype=np.uint8),
    "collision_pregrasp": np.array([150, 30, 160], dtype=np.uint8),
    "collision_approach": np.array([230, 50, 50], dtype=np.uint8),
}
NOT_TRIED = np.array([160, 160, 160], dtype=np.uint8)
# the hand played back in the app's simulation (kgn_viz.app.simulation): palm and finger pads
TRIAL_HAND_COLOR = (200, 200, 210)
TRIAL_FINGER_COLOR = (70, 70, 80)

# Nine well-separated hues for the orientation classes (tab10 minus grey).
CLASS_COLORS = np.array(
    [
        [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
        [140, 86, 75], [227, 119, 194], [188, 189, 34], [23, 190, 207],
    ],
    dtype=np.uint8,
)
assert len(CLASS_COLORS) == NUM_CLASSES

# Viridis at 9 stops; interpolated linearly (no matplotlib import on the hot path).
_VIRIDIS = np.array(
    [
        [68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
        [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37],
    ],
    dtype=np.float64,
)


def score_colors(scores: np.ndarray, lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    """Viridis colours (N, 3) uint8 for scores mapped from [lo, hi]."""
    s = np.clip((np.asarray(scores, dtype=np.float64) - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    x = s * (len(_VIRIDIS) - 1)
    i = np.minimum(x.astype(int), len(_VIRIDIS) - 2)
    f = (x - i)[:, None]
    return ((1 - f) * _VIRIDIS[i] + f * _VIRIDIS[i + 1]).round().astype(np.uint8)


def grasp_colors(mode: str, scores, classes, matched=None, lo: float = 0.0, outcomes=None, success=None) -> np.ndarray:
    """Per-grasp colours (N, 3) uint8. ``matched`` is None when the frame has no ground truth;
    ``outcomes`` (mode "simulation"): one trial outcome or None (not tried) per grasp;
    ``success`` (mode "success score"): the learned success probability per grasp (None: not computed)."""
    n = len(scores)
    if mode == SUCCESS_MODE:
        if success is None or len(success) != n:
            return np.tile(NOT_TRIED, (n, 1))
        return score_colors(success, 0.0, 1.0)
    if mode == "simulation":
        if outcomes is None or len(outcomes) != n:
            return np.tile(NOT_TRIED, (n, 1))
        return np.array([OUTCOME_COLORS.get(o, NOT_TRIED) for o in outcomes], dtype=np.uint8).reshape(n, 3)
    if mode == "score":
        return score_colors(scores, lo=lo)
    if mode == "class":
        return CLASS_COLORS[np.clip(np.asarray(classes, dtype=int), 0, NUM_CLASSES - 1)].reshape(n, 3)
    if mode == "match":
        if matched is None:
            return np.tile(NO_GT, (n, 1))
        return np.where(np.asarray(matched, dtype=bool)[:, None], MATCHED, UNMATCHED).astype(np.uint8)
    raise ValueError(f"unknown colour mode {mode!r}; choose one of {COLOR_MODES}")


def gt_colors(gt_matched=None, n: int | None = None) -> np.ndarray:
    """(G, 3) ground-truth colours: covered by a prediction or not (all uncovered without metrics)."""
    if gt_matched is None:
        return np.tile(GT_COLOR, (int(n or 0), 1))
    return np.where(np.asarray(gt_matched, bool)[:, None], GT_MATCHED, GT_COLOR).astype(np.uint8)


# --------------------------------------------------------------------------- keypoints
# The drawn shape of each keypoint set (indices into p1..p4, docs/conventions.md): the box's
# rectangle, the tetrahedron's six edges, the tail's finger triangle (p1 p2 p3 is
# equilateral) plus the tail p3-p4. Only keypoint pairs, so rerun's AnnotationContext can draw it.
KEYPOINT_EDGES = {
    "box": ((0, 1), (0, 2), (1, 3), (2, 3)),
    "tetra": ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)),
    "tail": ((0, 1), (0, 2), (1, 2), (2, 3)),
}
KEYPOINT_COLORS = ((255, 60, 60), (60, 220, 60), (60, 120, 255), (255, 210, 0))  # p1..p4 dots
KEYPOINT_LABELS = ("p1 left", "p2 right", "p3", "p4")
PRED_SHAPE = (255, 160, 0)  # rerun: one outline colour for every predicted keypoint set

# -------------------------------------------------------------------------- heatmaps
HEAT_LUT = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_INFERNO)[:, 0, ::-1].copy()
HEAT_ALPHA = 0.65  # opacity at score 1


def heatmap_rgba(m: np.ndarray, size: tuple[int, int], normalize: bool = False, smooth: bool = True) -> np.ndarray:
    """One (h, w) score map in [0, 1] -> (H, W, 4) uint8 inferno RGBA at ``size = (W, H)``.

    Alpha grows as score**0.35, so low-score areas keep the image visible while the colour
    scale stays absolute. ``normalize`` spans the colours over [0, peak] (peak >= 0.05) so a
    weak network's structure still shows (the recordings keep the absolute scores beside it).
    ``smooth=False`` upsamples nearest-neighbour: the recordings use it, as blocky maps
    compress far better (the example .rrd: 0.77 MB against 1.10 MB bilinear).
    """
    m = np.clip(np.nan_to_num(np.asarray(m, dtype=np.float32)), 0.0, 1.0)
    if normalize:
        m = m / max(float(m.max()), 0.05)
    m = np.clip(cv2.resize(m, tuple(size), interpolation=cv2.INTER_LINEAR if smooth else cv2.INTER_NEAREST), 0.0, 1.0)
    rgba = np.empty(m.shape + (4,), np.uint8)
    rgba[..., :3] = HEAT_LUT[(m * 255).astype(np.uint8)]
    rgba[..., 3] = np.round(255.0 * HEAT_ALPHA * np.power(m, 0.35)).astype(np.uint8)
    return rgba
