"""Depth scale refinement: fix a grasp's range along its camera ray from the depth image.

PnP on four image points gets the grasp's direction well but its range (scale) poorly: a
2 % error in the keypoints' spread is a 2 % error in range, 1.6 cm at 0.8 m. The depth
image measures range directly, but at the *visible surface* under the grasp center, while
the center of most grasps lies inside the object (a cuboid's face grasp sits a finger
depth behind the face, a sphere's grasp at the sphere's center).

Modes (``DecodeParams.depth_refine``):

- ``"off"``: keep the PnP translation.
- ``"surface"``: the paper's refinement, the center is put on the observed surface,
  z = D(center). The paper writes it for range depth (t / |t| * D); our depth images are
  planar (z) depth, so t is scaled to t * D / t_z, which keeps the ray and sets z = D.
- ``"learned"``: z = D(center) + dz, where dz (the ``dz`` head, metres) is the network's
  estimate of how far the grasp center lies behind that surface. Trained from ground truth
  with the same depth lookup (``surface_depth``) so training and decoding agree. dz is
  floored at ``dz_min`` (default -1 cm): a center in front of the visible surface is
  impossible for a grasp between two fingers, and the dz head, trained on renders, undershoots
  on real depth (on the 11 real development frames the floor raised the share of grasp
  centers on an object from 81.6 to 89.9 % at unchanged simulated GSR / GCR / OSR).

D is a median over a small window of valid pixels (robust to noise and holes); a grasp
with no valid depth in its window is dropped by the refining modes.
"""

from __future__ import annotations

import numpy as np

from .conventions import OUTPUT_STRIDE

REFINE_MODES = ("off", "surface", "learned")
WINDOW_INPUT_PX = 2  # window radius in network-input pixels (5 x 5 there)


def check_mode(mode) -> str:
    """Normalise a refinement mode (bools from older code: True -> "surface")."""
    if mode is True:
        return "surface"
    if mode is False or mode is None:
        return "off"
    if mode not in REFINE_MODES:
        raise ValueError(f"depth refinement must be one of {', '.join(REFINE_MODES)}, got {mode!r}")
    return mode


def require_dz(mode: str, has_dz: bool) -> None:
    """ValueError when ``learned`` refinement is asked of a network (or outputs) without a dz
    head, e.g. a checkpoint trained before it. The one check the CLI, the app and decode share."""
    if check_mode(mode) == "learned" and not has_dz:
        raise ValueError("learned depth refinement needs a network with a dz head; this one has none "
                         "(choose surface or off, or a checkpoint trained with the dz head)")


def window_radius(scale: float) -> int:
    """Depth window radius in frame pixels for outputs at ``scale`` frame px per output px:
    WINDOW_INPUT_PX network-input pixels, the window the dz targets are read with."""
    return int(round(WINDOW_INPUT_PX * scale / OUTPUT_STRIDE))


def window_pixels(shape: tuple[int, int], uv: np.ndarray, radius: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices (N, S*S) of the (2r+1)^2 window around each pixel uv (N, 2), clipped to the image."""
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    H, W = shape
    d = np.arange(-radius, radius + 1)
    u = np.clip(np.round(uv[:, 0]).astype(np.int64)[:, None] + d[None], 0, W - 1)  # (N, S)
    v = np.clip(np.round(uv[:, 1]).astype(np.int64)[:, None] + d[None], 0, H - 1)
    S = len(d)
    return np.repeat(v, S, axis=1), np.tile(u, (1, S))


def surface_depth(depth: np.ndarray, uv: np.ndarray, radius: int) -> np.ndarray:
    """Median valid (> 0) depth in a (2r+1)^2 window around each pixel uv (N, 2); 0 if none."""
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    if len(uv) == 0:
        return np.zeros(0)
    v, u = window_pixels(depth.shape, uv, radius)
    win = depth[v, u].astype(np.float64)  # (N, S*S)
    # nanmedian of the valid pixels, vectorised (np.nanmedian goes through masked arrays, ~6x
    # slower here): missing pixels sort last as inf, the median sits at the middle of the n valid.
    n = (win > 0).sum(axis=1)
    win = np.sort(np.where(win > 0, win, np.inf), axis=1)
    rows = np.arange(len(uv))
    lo, hi = np.maximum(n - 1, 0) // 2, n // 2
    return np.where(n > 0, 0.5 * (win[rows, lo] + win[rows, np.minimum(hi, win.shape[1] - 1)]), 0.0)


def refine_translations(t: np.ndarray, D: np.ndarray, dz: np.ndarray | None, mode: str,
                        dz_min: float = -np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Translations (N, 3) rescaled along their rays to z = D (+ max(dz, dz_min)); returns (t', keep)."""
    mode = check_mode(mode)
    t = np.asarray(t, np.float64)
    if mode == "off":
        return t.copy(), np.ones(len(t), bool)
    require_dz(mode, dz is not None)
    z = np.asarray(D, np.float64) + (np.maximum(np.asarray(dz, np.float64), dz_min) if mode == "learned" else 0.0)
    keep = (np.asarray(D) > 0) & (z > 0) & (t[:, 2] > 0)
    scale = np.where(keep, z / np.where(t[:, 2] > 0, t[:, 2], 1.0), 1.0)
    return t * scale[:, None], keep
