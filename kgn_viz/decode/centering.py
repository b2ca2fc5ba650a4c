"""Centring: move a narrow grasp along its closing axis to the middle of what lies between its fingers.

A lying stick rolls away from the finger that reaches it first: a grasp a few millimetres off the stick's axis
closes empty or slips, one on it holds (docs/holds.md, seventh pass). Big objects do not roll, and their grasps are
left alone: only grasps at most ``max_width`` wide move. The observed points between the pads (within the finger's
span along the approach and its depth across the gripper plane), read on a fine pixel grid, give the object's
extent along the closing axis; the grasp moves to its middle. Fewer than ``MIN_POINTS`` there: the grasp stays.
With ``square`` > 0 (deg) a narrow grasp is first turned about its approach so that its closing axis is perpendicular
to the principal direction of the points between and beside its pads (up to ``SQUARE_REACH`` along the fingers'
depth axis), when they are elongated and the turn is at most ``square``: a stick's labels close square across it.
"""

from __future__ import annotations

import numpy as np

from kgn_viz.decode.collision import local_axes, nearby_groups, observed_points, points_near
from kgn_viz.gripper import FINGER_BASE_X, FINGER_HALF_DEPTH, FINGER_TIP_X
from kgn_viz.types import TablePlane

CENTER_POINTS = 48000  # the grid the extent is read on (~2.5 px apart at 640 x 480): a stick is a few pixels wide
MIN_POINTS = 3
CHUNK = 24  # grasps per group whose points are cropped together
SQUARE_REACH = 0.08  # m along the fingers' depth axis that squaring reads the object's direction
SQUARE_BAND = 0.01  # m beyond the jaws' half opening, across, that it reads (a skewed stick leaves the jaws)
SQUARE_MIN_POINTS = 10
ELONGATION = 3.0  # the principal spread (std) at least this many times the other: an elongated object


def center_narrow(poses: np.ndarray, widths: np.ndarray, grid: np.ndarray, max_width: float, square: float = 0.0,
                  square_points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(poses (G, 4, 4), (G,) bool: moved): camera-frame grasps; ``grid``: the frame's ``fine_grid``;
    ``square_points``: the observed points squaring reads (None: ``grid``; DecodeParams.square_grid)."""
    poses, widths, moved, idx = _narrow(poses, widths, max_width)
    if len(idx) == 0:
        return poses, moved
    # No point between (squaring: and beside) the pads of a grasp at most max_width wide lies farther than this from
    # its origin.
    reach_s = _reach(SQUARE_REACH, max_width / 2 + SQUARE_BAND)
    own = square_points is None  # squaring on centring's own grid: one crop serves both
    reach = reach_s if square > 0 and own else _reach(FINGER_HALF_DEPTH, max_width / 2)  # the fine grid's crop
    # Nearby grasps together, each group against the points within reach of its own box: the same points
    # between the pads, far fewer pairs where the grasps spread over the frame.
    t = poses[idx, :3, 3]
    grid = points_near(grid, t, reach)  # once, for every group
    if square > 0 and not own:
        square_points = points_near(square_points, t, reach_s)
    for group in (idx[g] for g in nearby_groups(t, CHUNK)):
        near = points_near(grid, poses[group, :3, 3], reach)
        if square > 0:
            read = near if own else points_near(square_points, poses[group, :3, 3], reach_s)
            poses[group], turned = square_on_points(poses[group], widths[group], read, max_width, square)
        poses[group], moved[group] = center_on_points(poses[group], widths[group], near, max_width)
        if square > 0:
            moved[group] |= turned
    return poses, moved


def _reach(depth: float, across: float) -> float:
    """The farthest a point read at most ``depth`` along the fingers' depth axis and ``across`` the closing axis
    from the grasp origin, within the fingers' span along the approach, lies from it (+ 1 mm)."""
    return float(np.linalg.norm([max(-FINGER_BASE_X, FINGER_TIP_X), depth, across])) + 1e-3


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
    z, between = _columns_read(between, z)
    ok = between.sum(1) >= MIN_POINTS
    lo = np.where(between, z, np.inf).min(1)
    hi = np.where(between, z, -np.inf).max(1)
    shift = 0.5 * (np.where(ok, lo, 0.0) + np.where(ok, hi, 0.0))  # rows without points stay put
    poses[idx, :3, 3] += shift[:, None] * poses[idx, :3, 2]
    moved[idx[ok & (np.abs(shift) > 1e-6)]] = True
    return poses, moved


def square_on_points(poses: np.ndarray, widths: np.ndarray, points: np.ndarray, max_width: float,
                     max_angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(poses, (G,) bool: turned): narrow grasps turned about their approach (x) so that their closing axis (z) is
    perpendicular to the principal direction, in the gripper's y-z plane, of the observed points (P, 3) between and
    beside their pads (module doc); the grasp origin stays put."""
    poses, widths, turned, idx = _narrow(poses, widths, max_width)
    if len(idx) == 0 or len(points) == 0:
        return poses, turned
    R = poses[idx, :3, :3]
    x, y, z = local_axes(points, R, poses[idx, :3, 3], signed=True)
    across = (widths[idx] / 2 + SQUARE_BAND).astype(np.float32)[:, None]
    m = (x >= FINGER_BASE_X) & (x <= FINGER_TIP_X) & (np.abs(y) <= SQUARE_REACH) & (np.abs(z) < across)
    y, z, m = _columns_read(m, y, z)
    n = np.maximum(m.sum(1), 1)
    dy, dz = _deviations(y, m, n), _deviations(z, m, n)
    syy, szz, syz = (dy * dy).sum(1) / n, (dz * dz).sum(1) / n, (dy * dz).sum(1) / n
    theta = 0.5 * np.arctan2(2 * syz, syy - szz)  # the major axis, from y towards z, in (-90, 90] deg
    mid, rad = (syy + szz) / 2, np.sqrt(((syy - szz) / 2) ** 2 + syz ** 2)
    ok = (m.sum(1) >= SQUARE_MIN_POINTS) & (mid + rad >= ELONGATION ** 2 * np.maximum(mid - rad, 1e-12))
    ok &= np.abs(theta) <= np.deg2rad(max_angle_deg)
    c, s = np.cos(np.where(ok, theta, 0.0)), np.sin(np.where(ok, theta, 0.0))
    y_new = c[:, None] * R[:, :, 1] + s[:, None] * R[:, :, 2]  # the gripper's y onto the object's direction
    z_new = -s[:, None] * R[:, :, 1] + c[:, None] * R[:, :, 2]
    poses[idx, :3, 1], poses[idx, :3, 2] = y_new, z_new
    turned[idx[ok & (np.abs(theta) > 1e-6)]] = True
    return poses, turned


def _columns_read(m: np.ndarray, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """(arrays..., m), each (G, P) cut to the points some row of m reads: the rest change no sum, min or max."""
    cols = m.any(axis=0)
    if cols.all() or not cols.any():  # none read: the full arrays, so that every row still has a min and a max
        return (*arrays, m)
    return (*(a[:, cols] for a in arrays), m[:, cols])


def _deviations(v: np.ndarray, m: np.ndarray, n: np.ndarray) -> np.ndarray:
    """(G, P) float64: v minus its mean over the points m (n of them) of each row there, 0 elsewhere."""
    mean = np.where(m, v, 0).sum(1, keepdims=True) / n[:, None]
    out = np.zeros(v.shape)
    return np.subtract(v, mean, out=out, where=m)  # only where m: no full-size float64 difference to mask after


def _narrow(poses, widths, max_width: float):
    """(poses, a float64 copy (G, 4, 4); widths (G,); moved, all False; indices of the grasps at most max_width wide)."""
    poses = np.array(poses, np.float64, copy=True).reshape(-1, 4, 4)
    widths = np.asarray(widths, np.float64).reshape(-1)
    return poses, widths, np.zeros(len(poses), bool), np.flatnonzero(widths <= max_width + 1e-9)
