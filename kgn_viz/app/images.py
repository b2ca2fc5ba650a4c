"""2D overlays for the images panel: keypoint shapes on the RGB and the center heatmap."""

from __future__ import annotations

import cv2
import numpy as np

from ..keypoints import NUM_CLASSES

# Edges drawn for each keypoint set (indices into p1..p4), so the shape reads at a glance.
SHAPE_EDGES = {
    "box": ((0, 1), (0, 2), (1, 3), (2, 3)),
    "tetra": ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)),
    "tail": ((0, 1), (4, 2), (2, 3)),  # 4 = midpoint of p1 p2
}
# BGR-free: we draw on RGB arrays, so colours are RGB tuples.
KPT_ID_COLORS = ((255, 60, 60), (60, 220, 60), (60, 120, 255), (255, 210, 0))


def _with_mid(k: np.ndarray) -> np.ndarray:
    """(N, 4, 2) -> (N, 5, 2) with the p1-p2 midpoint appended (tail shape)."""
    return np.concatenate([k, (k[:, :1] + k[:, 1:2]) / 2.0], axis=1)


def draw_keypoints(
    img: np.ndarray,
    kpts: np.ndarray,
    kpt_type: str,
    colors: np.ndarray | tuple,
    thickness: int = 1,
    dots: bool = True,
) -> np.ndarray:
    """Draw (N, 4, 2) keypoint sets on ``img`` (RGB uint8, in place) in their shape.

    ``colors`` is one RGB tuple or (N, 3). Non-finite rows are skipped. Keypoints are
    drawn with sub-pixel precision (cv2 shift) so small offsets stay visible.
    """
    k = np.asarray(kpts, dtype=np.float64).reshape(-1, 4, 2)
    ok = np.all(np.isfinite(k), axis=(1, 2)) & np.all(np.abs(k) < 1e5, axis=(1, 2))
    k = k[ok]
    if len(k) == 0:
        return img
    cols = np.asarray(colors)
    per_row = cols.ndim == 2
    if per_row:
        cols = cols[ok]
    k5 = _with_mid(k)
    edges = SHAPE_EDGES[kpt_type]
    SH = 4  # fixed-point bits for sub-pixel drawing
    pts = np.round(k5 * (1 << SH)).astype(np.int32)
    if not per_row:
        polys = [pts[:, [a, b]] for a, b in edges]
        lines = np.ascontiguousarray(np.concatenate(polys, axis=0))  # cv2 needs C-order points
        cv2.polylines(img, list(lines), False, tuple(int(c) for c in cols[:3]), thickness, cv2.LINE_AA, SH)
    else:
        for i in range(len(pts)):
            c = tuple(int(v) for v in cols[i][:3])
            cv2.polylines(img, [np.ascontiguousarray(pts[i, [a, b]]) for a, b in edges], False, c, thickness, cv2.LINE_AA, SH)
    if dots:
        r = max(2, thickness + 1) << SH
        for j in range(4):
            for p in pts[:, j]:
                cv2.circle(img, (int(p[0]), int(p[1])), r, KPT_ID_COLORS[j], -1, cv2.LINE_AA, SH)
    return img


def draw_selected(img: np.ndarray, kpts: np.ndarray, center: np.ndarray, kpt_type: str) -> np.ndarray:
    """Highlight one keypoint set: thick outline, numbered keypoints, the center."""
    k = np.asarray(kpts, dtype=np.float64).reshape(1, 4, 2)
    draw_keypoints(img, k, kpt_type, (0, 0, 0), thickness=5, dots=False)
    draw_keypoints(img, k, kpt_type, (255, 230, 0), thickness=2, dots=True)
    if np.all(np.isfinite(center)):
        c = tuple(int(round(v)) for v in center)
        cv2.drawMarker(img, c, (255, 230, 0), cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
    for j in range(4):
        if np.all(np.isfinite(k[0, j])):
            p = (int(k[0, j, 0]) + 5, int(k[0, j, 1]) - 5)
            cv2.putText(img, f"p{j + 1}", p, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(img, f"p{j + 1}", p, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def heatmap_overlay(rgb: np.ndarray, hm: np.ndarray, channel: int | None = None, alpha: float = 0.65) -> np.ndarray:
    """Center heatmap (max over classes, or one class) colour-mapped and blended over ``rgb``.

    ``hm`` is (M, h, w) in [0, 1] at output resolution; it is resized to the image.
    The blend weight follows the score so low-score areas keep the image visible.
    """
    H, W = rgb.shape[:2]
    if channel is None:
        m = hm.max(axis=0)
    else:
        if not 0 <= channel < hm.shape[0]:
            raise ValueError(f"heatmap class {channel} out of range 0..{hm.shape[0] - 1}")
        m = hm[channel]
    m = cv2.resize(np.clip(m, 0, 1).astype(np.float32), (W, H), interpolation=cv2.INTER_LINEAR)
    col = cv2.applyColorMap((m * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)[..., ::-1]
    a = (alpha * np.power(m, 0.35))[..., None]  # low scores stay visible, the scale stays absolute
    dim = rgb.astype(np.float32) * 0.55
    out = (dim * (1 - a) + col.astype(np.float32) * a).astype(np.uint8)
    label = f"{'max over classes' if channel is None else f'class {channel}'}: peak {float(m.max()):.2f}"
    cv2.putText(out, label, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(out, label, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (255, 255, 255), 2, cv2.LINE_AA)
    return out


HEATMAP_CHOICES = ("max over classes",) + tuple(f"class {c} ({-90 + 20 * c:+d} deg)" for c in range(NUM_CLASSES))


def heatmap_channel(choice: str) -> int | None:
    """Dropdown label -> channel (None = max over classes)."""
    if choice == HEATMAP_CHOICES[0]:
        return None
    return int(choice.split()[1])
