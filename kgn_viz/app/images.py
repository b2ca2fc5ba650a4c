"""2D overlays for the images panel: keypoint shapes on the RGB and the center heatmap."""

from __future__ import annotations

import cv2
import numpy as np

from kgn_viz.keypoints import NUM_CLASSES, class_range_deg
from kgn_viz.style import KEYPOINT_COLORS, KEYPOINT_EDGES, SELECTED, heatmap_rgba

# Colours are RGB tuples throughout: we draw on RGB arrays, never BGR.
_SELECTED = tuple(int(v) for v in SELECTED)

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
    edges = KEYPOINT_EDGES[kpt_type]
    SH = 4  # fixed-point bits for sub-pixel drawing
    pts = np.round(k * (1 << SH)).astype(np.int32)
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
                cv2.circle(img, (int(p[0]), int(p[1])), r, KEYPOINT_COLORS[j], -1, cv2.LINE_AA, SH)
    return img


def draw_selected(img: np.ndarray, kpts: np.ndarray, center: np.ndarray, kpt_type: str) -> np.ndarray:
    """Highlight one keypoint set: thick outline, numbered keypoints, the center."""
    k = np.asarray(kpts, dtype=np.float64).reshape(1, 4, 2)
    draw_keypoints(img, k, kpt_type, (0, 0, 0), thickness=5, dots=False)
    draw_keypoints(img, k, kpt_type, _SELECTED, thickness=2, dots=True)
    if np.all(np.isfinite(center)):
        c = tuple(int(round(v)) for v in center)
        cv2.drawMarker(img, c, _SELECTED, cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
    for j in range(4):
        if np.all(np.isfinite(k[0, j])):
            p = (int(k[0, j, 0]) + 5, int(k[0, j, 1]) - 5)
            cv2.putText(img, f"p{j + 1}", p, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(img, f"p{j + 1}", p, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def heatmap_overlay(rgb: np.ndarray, hm: np.ndarray, channel: int | None = None) -> np.ndarray:
    """Center heatmap (max over classes, or one class) coloured by ``style.heatmap_rgba`` and
    blended over the dimmed ``rgb``, labelled with its channel and peak.

    ``hm`` is (M, h, w) in [0, 1] at output resolution; it is resized to the image.
    """
    H, W = rgb.shape[:2]
    if channel is None:
        m = hm.max(axis=0)
    else:
        if not 0 <= channel < hm.shape[0]:
            raise ValueError(f"heatmap class {channel} out of range 0..{hm.shape[0] - 1}")
        m = hm[channel]
    rgba = heatmap_rgba(m, (W, H))
    a = rgba[..., 3:].astype(np.float32) / 255.0
    dim = rgb.astype(np.float32) * 0.55
    out = (dim * (1 - a) + rgba[..., :3].astype(np.float32) * a).astype(np.uint8)
    peak = float(np.clip(cv2.resize(np.clip(m, 0, 1).astype(np.float32), (W, H)), 0, 1).max())
    label = f"{'max over classes' if channel is None else f'class {channel}'}: peak {peak:.2f}"
    cv2.putText(out, label, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(out, label, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (255, 255, 255), 2, cv2.LINE_AA)
    return out


HEATMAP_CHOICES = ("max over classes",) + tuple(f"class {c} ({class_range_deg(c)[0]:+d} deg)" for c in range(NUM_CLASSES))


def heatmap_channel(choice: str) -> int | None:
    """Dropdown label -> channel (None = max over classes)."""
    if choice == HEATMAP_CHOICES[0]:
        return None
    return int(choice.split()[1])
