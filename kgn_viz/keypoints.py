"""The three KGN keypoint sets (gripper frame), their projection, and orientation classes.

Point order is the order the network predicts (docs/conventions.md table). l is a canonical
distance independent of the open width.
"""

from __future__ import annotations

import numpy as np

from kgn_viz.conventions import TWIN_FLIP, project_points, transform_points

KPT_SCALE = 0.1  # canonical l in metres
KEYPOINT_TYPES = ("box", "tetra", "tail")
NUM_CLASSES = 9  # orientation classes of 20 degrees over [-90, 90)
CLASS_WIDTH_DEG = 180.0 / NUM_CLASSES


def keypoints_3d(kpt_type: str, scale: float = KPT_SCALE) -> np.ndarray:
    """(4, 3) gripper-frame keypoints of a set, in docs/conventions.md order."""
    l = scale
    s2, s3 = np.sqrt(2.0) / 2.0, np.sqrt(3.0) / 2.0
    sets = {
        "box": [(0, 0, l / 2), (0, 0, -l / 2), (-l, 0, l / 2), (-l, 0, -l / 2)],
        "tetra": [(0, 0, l / 2), (0, 0, -l / 2), (-l * s2, -l / 2, 0), (-l * s2, l / 2, 0)],
        "tail": [(0, 0, l / 2), (0, 0, -l / 2), (-l * s3, 0, 0), (-(s2 + 1) * l, 0, 0)],
    }
    if kpt_type not in sets:
        raise ValueError(f"unknown keypoint type {kpt_type!r}; choose one of {KEYPOINT_TYPES}")
    return np.asarray(sets[kpt_type], dtype=np.float64)


def is_planar(kpt_type: str) -> bool:
    """box and tail are coplanar sets; tetra is not."""
    return kpt_type in ("box", "tail")


def project_keypoints(poses: np.ndarray, K: np.ndarray, kpt_type: str) -> np.ndarray:
    """Project a batch of camera-frame grasp poses (N, 4, 4) to keypoints (N, 4, 2) px."""
    pts = transform_points(np.asarray(poses), keypoints_3d(kpt_type))
    return project_points(pts, K)


def project_centers(poses: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Image position (N, 2) of the grasp centers (gripper-frame origin)."""
    return project_points(np.asarray(poses)[..., :3, 3], K)


def orientation_angle_deg(kpts_2d: np.ndarray) -> np.ndarray:
    """Image-space angle of p1->p2 folded into [-90, 90) degrees, for (..., 4, 2) keypoints."""
    d = kpts_2d[..., 1, :] - kpts_2d[..., 0, :]
    ang = np.degrees(np.arctan2(d[..., 1], d[..., 0]))
    return (ang + 90.0) % 180.0 - 90.0


def orientation_class(kpts_2d: np.ndarray) -> np.ndarray:
    """Orientation class 0..8 of (..., 4, 2) keypoints (bins of 20 degrees from -90)."""
    ang = orientation_angle_deg(kpts_2d)
    return np.clip(((ang + 90.0) // CLASS_WIDTH_DEG).astype(int), 0, NUM_CLASSES - 1)


def class_range_deg(c: int) -> tuple[int, int]:
    """The p1->p2 image angles [lo, hi) degrees that orientation class ``c`` covers."""
    lo = int(round(-90.0 + CLASS_WIDTH_DEG * int(c)))
    return lo, lo + int(round(CLASS_WIDTH_DEG))


def flip_left_right(poses: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Replace each grasp by its 180-degree twin where needed so p1 (left finger) is image-left.

    This is the label canonicalisation of the paper: the twin is the same grasp, so
    choosing the one whose left finger projects left removes the ambiguity.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if len(poses) == 0:
        return poses.copy()
    k = project_keypoints(poses, K, "box")
    flip = k[:, 0, 0] > k[:, 1, 0]
    out = poses.copy()
    out[flip] = poses[flip] @ TWIN_FLIP
    return out
