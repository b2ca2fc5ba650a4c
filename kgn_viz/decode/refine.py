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

from kgn_viz.types import check_mode, require_dz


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
