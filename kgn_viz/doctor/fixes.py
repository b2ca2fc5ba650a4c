"""Apply a doctor fix to a frame: rescale depth, scale K, shift depth -> a corrected ``RGBDFrame``.

A fix is the ``fix`` dict of a :class:`~kgn_viz.doctor.findings.Finding` (keys in docs/doctor.md):

- ``depth_scale`` (float): depth x this factor (0.001: millimetres to metres);
- ``K`` (3x3 list): the corrected intrinsics, used as given; else ``K_scale`` (float or [sx, sy]):
  K for an image resized by that factor (pixel-centre aligned, as ``cv2.resize`` samples);
- ``shift_depth_px`` ([dx, dy], whole pixels): the depth image moved right by dx and down by dy,
  the uncovered band missing (0).

Other keys are descriptive and ignored here: ``cli`` (the same fix as a command-line option),
``approximate``, and ``negate_depth`` (raw depth that was negative: ``doctor_arrays`` has already
flipped it, and an ``RGBDFrame`` never holds negative depth). The corrected frame keeps the colour,
segmentation and ground truth, and lists the applied fixes in ``meta["doctor_fixes"]``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from kgn_viz.types import RGBDFrame

APPLIED_KEY = "doctor_fixes"  # meta key listing the fixes applied to a frame


def rescale_depth(depth: np.ndarray, scale: float) -> np.ndarray:
    """``depth`` x ``scale`` as float32 (missing stays 0)."""
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"depth scale must be a positive number, got {scale!r}")
    return (np.asarray(depth, np.float64) * float(scale)).astype(np.float32)


def scale_K(K: np.ndarray, sx: float, sy: float | None = None) -> np.ndarray:
    """Intrinsics of the image resized by (sx, sy), pixel centres aligned: u' = sx (u + 0.5) - 0.5."""
    sy = sx if sy is None else sy
    S = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    return S @ np.asarray(K, np.float64)


def shift_image(img: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """``img`` moved right by dx and down by dy pixels (negative: left / up); the uncovered band is 0."""
    dx, dy = int(round(dx)), int(round(dy))
    out = np.zeros_like(img)
    H, W = img.shape[:2]
    if abs(dx) >= W or abs(dy) >= H:
        return out
    out[max(dy, 0):H + min(dy, 0), max(dx, 0):W + min(dx, 0)] = \
        img[max(-dy, 0):H - max(dy, 0), max(-dx, 0):W - max(dx, 0)]
    return out


def apply_fix(frame: RGBDFrame, fix: dict) -> RGBDFrame:
    """The frame with one fix applied (an empty fix returns the frame unchanged)."""
    if not fix:
        return frame
    depth, K = frame.depth, frame.K
    done = {}
    if "depth_scale" in fix:
        depth = rescale_depth(depth, float(fix["depth_scale"]))
        done["depth_scale"] = float(fix["depth_scale"])
    if "K" in fix:
        K = np.asarray(fix["K"], np.float64).reshape(3, 3)
        done["K"] = K.tolist()
    elif "K_scale" in fix:
        s = fix["K_scale"]
        sx, sy = (float(s), float(s)) if np.isscalar(s) else (float(s[0]), float(s[1]))
        K = scale_K(K, sx, sy)
        done["K_scale"] = [sx, sy]
    if "shift_depth_px" in fix:
        dx, dy = (int(round(v)) for v in fix["shift_depth_px"])
        depth = shift_image(depth, dx, dy)
        done["shift_depth_px"] = [dx, dy]
    if not done:
        return frame
    meta = dict(frame.meta or {})
    meta[APPLIED_KEY] = [*meta.get(APPLIED_KEY, []), done]
    return replace(frame, depth=depth, K=K, meta=meta)


def apply_fixes(frame: RGBDFrame, report) -> RGBDFrame:
    """The frame with every fix of a :class:`~kgn_viz.doctor.findings.Report` applied, in check order."""
    for f in report.fixes:
        frame = apply_fix(frame, f.fix)
    return frame
