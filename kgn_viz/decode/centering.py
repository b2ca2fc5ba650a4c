"""Centring: move a narrow grasp along its closing axis to the middle of what lies between its fingers.

A lying stick rolls away from the finger that reaches it first: a grasp a few millimetres off the stick's axis
closes empty or slips, one on it holds (docs/holds.md, seventh pass). Big objects do not roll, and their grasps are
left alone: only grasps at most ``max_width`` wide (as the hand opens them) move. The observed points between the
fingers (within the finger's span along the approach and its depth across the gripper plane) give the object's
extent along the closing axis; the grasp moves to its middle. Fewer than ``MIN_POINTS`` there: the grasp stays.
"""

from __future__ import annotations

import numpy as np

from kgn_viz.decode.collision import local_axes
from kgn_viz.gripper import FINGER_BASE_X, FINGER_HALF_DEPTH, FINGER_TIP_X

CENTER_POINTS = 48000  # the grid the extent is read on (~2.5 px apart at 640 x 480): a stick is a few pixels wide
MIN_POINTS = 3
REACH = 0.15  # m: a point farther than this from every narrow grasp's origin cannot lie between its fingers


def center_narrow(poses: np.ndarray, widths: np.ndarray, points: np.ndarray, max_width: float) -> tuple[np.ndarray, np.ndarray]:
    """(poses (G, 4, 4), (G,) bool: moved). ``points``: observed points off the table (camera frame), a fine grid."""
    poses = np.array(poses, np.float64, copy=True).reshape(-1, 4, 4)
    moved = np.zeros(len(poses), bool)
    idx = np.flatnonzero(np.asarray(widths) <= max_width + 1e-9)
    if len(idx) == 0 or len(points) == 0:
        return poses, moved
    t = poses[idx, :3, 3]
    pts = points[np.all((points >= t.min(0) - REACH) & (points <= t.max(0) + REACH), axis=1)]
    if len(pts) == 0:
        return poses, moved
    R = poses[idx, :3, :3]
    x, ay, _ = local_axes(pts, R, t)
    z = np.asarray(R[:, :, 2], np.float32) @ np.ascontiguousarray(pts.T, np.float32) \
        - np.einsum("gj,gj->g", t, R[:, :, 2]).astype(np.float32)[:, None]  # signed: the side matters here
    half = (np.asarray(widths, np.float32)[idx] / 2)[:, None]
    between = (x >= FINGER_BASE_X) & (x <= FINGER_TIP_X) & (ay <= FINGER_HALF_DEPTH) & (np.abs(z) < half)
    n = between.sum(1)
    ok = n >= MIN_POINTS
    lo = np.where(between, z, np.inf).min(1)
    hi = np.where(between, z, -np.inf).max(1)
    shift = 0.5 * (np.where(ok, lo, 0.0) + np.where(ok, hi, 0.0))  # rows without points stay put
    poses[idx, :3, 3] += shift[:, None] * poses[idx, :3, 2]
    moved[idx[ok & (np.abs(shift) > 1e-6)]] = True
    return poses, moved
