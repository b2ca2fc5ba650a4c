"""Colours for predicted grippers (by score, by match, by orientation class) and their legend."""

from __future__ import annotations

import numpy as np

from ..keypoints import NUM_CLASSES

COLOR_MODES = ("score", "match", "class")

MATCHED = np.array([40, 200, 80], dtype=np.uint8)
UNMATCHED = np.array([230, 50, 50], dtype=np.uint8)
NO_GT = np.array([160, 160, 160], dtype=np.uint8)
GT_COLOR = np.array([70, 130, 255], dtype=np.uint8)
GT_MATCHED = np.array([120, 200, 255], dtype=np.uint8)
REF_COLOR = np.array([255, 110, 0], dtype=np.uint8)
SELECTED = np.array([255, 230, 0], dtype=np.uint8)
OVER_STROKE = np.array([35, 35, 35], dtype=np.uint8)  # fingers of grasps wider than the Panda's 8 cm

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


def grasp_colors(mode: str, scores, classes, matched=None, lo: float = 0.0) -> np.ndarray:
    """Per-grasp colours (N, 3) uint8. ``matched`` is None when the frame has no ground truth."""
    n = len(scores)
    if mode == "score":
        return score_colors(scores, lo=lo)
    if mode == "class":
        return CLASS_COLORS[np.clip(np.asarray(classes, dtype=int), 0, NUM_CLASSES - 1)].reshape(n, 3)
    if mode == "match":
        if matched is None:
            return np.tile(NO_GT, (n, 1))
        return np.where(np.asarray(matched, dtype=bool)[:, None], MATCHED, UNMATCHED).astype(np.uint8)
    raise ValueError(f"unknown colour mode {mode!r}; choose one of {COLOR_MODES}")


def _hex(c) -> str:
    return "#%02x%02x%02x" % tuple(int(v) for v in c[:3])


def _swatch(c, text: str) -> str:
    return f'<span style="color:{_hex(c)};font-size:1.1em">&#9632;</span>&nbsp;{text}'


def legend_markdown(mode: str, has_gt: bool, threshold: float, tolerance: tuple[float, float]) -> str:
    """Legend for the colour mode plus the fixed GT / reference colours."""
    if mode == "score":
        stops = [threshold, (threshold + 1) / 2, 1.0]
        body = " &nbsp; ".join(_swatch(score_colors(np.array([s]), lo=threshold)[0], f"{s:.2f}") for s in stops)
        body = "score: " + body
    elif mode == "class":
        body = "orientation class (p1&rarr;p2 angle):<br>" + " ".join(
            _swatch(CLASS_COLORS[c], f"{c}:{-90 + 20 * c:+d}&deg;") for c in range(NUM_CLASSES)
        )
    else:
        d, th = tolerance
        if has_gt:
            body = f"match at {d * 100:.0f} cm / {th:.0f}&deg;: " + _swatch(MATCHED, "matched") + " &nbsp; " + _swatch(
                UNMATCHED, "unmatched"
            )
        else:
            body = _swatch(NO_GT, "no ground truth in this frame")
    extra = _swatch(GT_COLOR, "ground truth") + " &nbsp; " + _swatch(REF_COLOR, "reference") + " &nbsp; " + _swatch(
        SELECTED, "selected"
    ) + "<br>" + _swatch(OVER_STROKE, "fingers: width beyond the Panda's 8 cm stroke")
    return body + "<br>" + extra
