"""Levelling: turn a nearly top-down grasp into a top-down one, a grasp whose closing axis is nearly parallel
to the table into one whose axis is.

Every object here rests on the table, so a grasp can only close across it sideways: a closing axis
tilted a few degrees from the table plane puts one fingertip lower than the other. Near the table the
lower finger then sets the table back-off and the higher one closes above a thin object (a lying
stick: an empty close or a slip, docs/holds.md); an approach tilted a few degrees off the normal does the
same through the finger's other side (lying sticks in pybullet: 79 % of such grasps hold as predicted,
90 % made top-down). ``level_poses`` turns each grasp about its origin (the fingertip midpoint, which
stays put): one whose approach is within ``max_angle`` of straight down gets the table normal as its
approach and the closing axis's projection into the table as its closing axis; any other whose closing
axis is within ``max_angle`` of the table plane is rolled about its approach (x) by the least angle
that puts the closing axis (z) into the plane.
``level_low_grasps`` levels only the grasps worth it: those whose hand reaches below the table, so that
the table back-off would lift them, and which levelling lifts less (a grasp high on an object keeps its
tilt: the network may have meant it).
"""

from __future__ import annotations

import numpy as np

from kgn_viz.gripper import lowest_box_points
from kgn_viz.types import TablePlane


def level_poses(poses: np.ndarray, plane: TablePlane | None, max_angle_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(levelled poses (G, 4, 4), (G,) bool: rotated). Without a plane or with ``max_angle_deg`` 0 nothing moves."""
    poses = np.array(poses, np.float64, copy=True).reshape(-1, 4, 4)
    moved = np.zeros(len(poses), bool)
    if plane is None or max_angle_deg <= 0 or len(poses) == 0:
        return poses, moved
    n = np.asarray(plane.normal, np.float64)
    x, z = poses[:, :3, 0].copy(), poses[:, :3, 2].copy()
    limit = np.deg2rad(max_angle_deg)
    # Near top-down: the approach straight down the table normal, the closing axis its projection into the table.
    tilt = np.arccos(np.clip(-(x @ n), -1.0, 1.0))
    down = (tilt <= limit) & (tilt > 1e-9)
    zc = z[down] - (z[down] @ n)[:, None] * n
    zc /= np.maximum(np.linalg.norm(zc, axis=1, keepdims=True), 1e-12)
    xd = np.broadcast_to(-n, zc.shape)
    poses[down, :3, 0], poses[down, :3, 2], poses[down, :3, 1] = xd, zc, np.cross(zc, xd)
    # Otherwise a roll about the approach by b: y -> cos b y + sin b z, z -> -sin b y + cos b z; z . n = 0 at
    # tan b = (z.n)/(y.n). The approach the network chose stays.
    y = poses[:, :3, 1].copy()
    b = np.arctan2(z @ n, y @ n)
    b = (b + np.pi / 2) % np.pi - np.pi / 2  # the smaller of the two solutions, in [-90, 90) deg
    side = ~down & (tilt > limit) & (np.abs(b) <= limit) & (np.abs(b) > 1e-9)
    poses[side] = rolled(poses[side], b[side])
    return poses, down | side


def rolled(poses: np.ndarray, angles) -> np.ndarray:
    """Poses (..., 4, 4) turned about their own approach axis (x, through the origin) by ``angles`` (rad,
    broadcast over the leading axes): y -> cos b y + sin b z, z -> -sin b y + cos b z (still right-handed)."""
    out = np.array(poses, np.float64, copy=True)
    c, s = np.cos(angles)[..., None], np.sin(angles)[..., None]
    y, z = out[..., :3, 1].copy(), out[..., :3, 2].copy()
    out[..., :3, 1], out[..., :3, 2] = c * y + s * z, -s * y + c * z
    return out


def level_low_grasps(poses: np.ndarray, widths: np.ndarray, plane: TablePlane | None, max_angle_deg: float,
                     box_arrays) -> tuple[np.ndarray, np.ndarray]:
    """(poses (G, 4, 4), (G,) bool: levelled): ``level_poses`` kept only for grasps whose hand
    (``box_arrays(widths)``) reaches below the table and reaches less far below it once levelled."""
    levelled, moved = level_poses(poses, plane, max_angle_deg)
    moved &= _lifted_less(poses, levelled, widths, plane, box_arrays)
    return np.where(moved[:, None, None], levelled, np.asarray(poses, np.float64).reshape(-1, 4, 4)), moved


def _lifted_less(poses, levelled, widths, plane, box_arrays) -> np.ndarray:
    poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
    if plane is None or len(poses) == 0:
        return np.zeros(len(poses), bool)
    centers, halves = box_arrays(widths)
    n = np.asarray(plane.normal, np.float64)
    before, after = (lowest_box_points(p[:, :3, :3], p[:, :3, 3], centers, halves, n, plane.d) for p in (poses, levelled))
    return (before < 0) & (after > before + 1e-6)
