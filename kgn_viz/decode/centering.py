"""Centring: move a narrow grasp along its closing axis to the middle of what lies between its fingers.

A lying stick rolls away from the finger that reaches it first: a grasp a few millimetres off the stick's axis
closes empty or slips, one on it holds (docs/holds.md, seventh pass). Big objects do not roll, and their grasps are
left alone: only grasps at most ``max_width`` wide move. The observed points between the pads (within the finger's
span along the approach and its depth across the gripper plane), read on a fine pixel grid, give the object's
extent along the closing axis; the grasp moves to its middle. Fewer than ``MIN_POINTS`` there: the grasp stays.
"""

from __future__ import annotations

import numpy as np

from kgn_viz.decode.collision import local_axes, observed_points, points_near
from kgn_viz.gripper import FINGER_BASE_X, FINGER_HALF_DEPTH, FINGER_TIP_X
from kgn_viz.types import TablePlane

CENTER_POINTS = 48000  # the grid the extent is read on (~2.5 px apart at 640 x 480): a stick is a few pixels wide
MIN_POINTS = 3
CHUNK = 24  # grasps per group whose points are cropped together


def center_narrow(poses: np.ndarray, widths: np.ndarray, grid: np.ndarray,
                  max_width: float) -> tuple[np.ndarray, np.ndarray]:
    """(poses (G, 4, 4), (G,) bool: moved): camera-frame grasps; ``grid``: the frame's ``fine_grid``."""
    poses, widths, moved, idx = _narrow(poses, widths, max_width)
    if len(idx) == 0:
        return poses, moved
    # No point between the pads of a grasp at most max_width wide lies farther than this from its origin.
    reach = float(np.linalg.norm([max(-FINGER_BASE_X, FINGER_TIP_X), FINGER_HALF_DEPTH, max_width / 2])) + 1e-3
    # Nearby grasps together, each group against the points within reach of its own box: the same points
    # between the pads, far fewer pairs where the grasps spread over the frame.
    t = poses[idx, :3, 3]
    grid = points_near(grid, t, reach)  # once, for every group
    order = idx[np.argsort(t[:, 0], kind="stable")]
    for group in np.array_split(order, max(1, len(order) // CHUNK)):
        near = points_near(grid, poses[group, :3, 3], reach)
        poses[group], moved[group] = center_on_points(poses[group], widths[group], near, max_width)
    return poses, moved


def fine_grid(depth: np.ndarray, K: np.ndarray, max_range: float, plane: TablePlane | None) -> np.ndarray:
    """Centring's grid of observed points off the table, made once per frame (``FrameGeometry.fine``)."""
    return observed_points(depth, K, max_range, plane, CENTER_POINTS)


def center_on_points(poses: np.ndarray, widths: np.ndarray, points: np.ndarray,
                     max_width: float) -> tuple[np.ndarray, np.ndarray]:
    """``center_narrow`` on given observed points (P, 3), camera frame."""
    poses, widths, moved, idx = _narrow(poses, widths, max_width)
    if len(idx) == 0 or len(points) == 0:
        return poses, moved
    t, R = poses[idx, :3, 3], poses[idx, :3, :3]
    x, y, z = local_axes(points, R, t, signed=True)  # signed z: the side the object lies on matters here
    half = (widths[idx] / 2).astype(np.float32)[:, None]
    between = (x >= FINGER_BASE_X) & (x <= FINGER_TIP_X) & (np.abs(y) <= FINGER_HALF_DEPTH) & (np.abs(z) < half)
    ok = between.sum(1) >= MIN_POINTS
    lo = np.where(between, z, np.inf).min(1)
    hi = np.where(between, z, -np.inf).max(1)
    shift = 0.5 * (np.where(ok, lo, 0.0) + np.where(ok, hi, 0.0))  # rows without points stay put
    poses[idx, :3, 3] += shift[:, None] * poses[idx, :3, 2]
    moved[idx[ok & (np.abs(shift) > 1e-6)]] = True
    return poses, moved


def _narrow(poses, widths, max_width: float):
    """(poses, a float64 copy (G, 4, 4); widths (G,); moved, all False; indices of the grasps at most max_width wide)."""
    poses = np.array(poses, np.float64, copy=True).reshape(-1, 4, 4)
    widths = np.asarray(widths, np.float64).reshape(-1)
    return poses, widths, np.zeros(len(poses), bool), np.flatnonzero(widths <= max_width + 1e-9)
