"""PnP solver registry over OpenCV and a batch call for N detections.

Every call uses zero distortion and the 4 keypoints of one set (keypoints.py, gripper frame,
canonical l = 0.1 m). Which solver takes which set (``solver_support``):

- ITERATIVE: box, tail. On tetra OpenCV raises: with 4 non-coplanar points its DLT start
  needs at least 6 points.
- EPNP, P3P, AP3P, SQPNP: all three sets.
- IPPE: the planar sets box and tail only.
- IPPE_SQUARE: box only. Box is an l x l square; OpenCV wants its corners in its own order
  in a square-local frame, so we solve in that frame and compose back to the gripper frame.

Known weaknesses (noise-free keypoints, random poses 0.5-1 m away, measured here with
OpenCV 5.1; tests hold them to these bounds, see ``KNOWN_WEAKNESSES``): EPNP with only four
points is biased on all three sets (median translation error 1-4 cm, heavy tail up to
metres on near-degenerate views); SQPNP is exact in the median but lands in a wrong minimum
for 0-2 % of poses (worst 0.4 cm to 0.8 m). They stay selectable: the ablation
should show this, not hide it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from kgn_viz.conventions import make_pose, rotation_from_axis_angle, transform_points, project_points
from kgn_viz.keypoints import KEYPOINT_TYPES, KPT_SCALE, is_planar, keypoints_3d
from kgn_viz.types import SOLVERS

_FLAGS = {name: getattr(cv2, f"SOLVEPNP_{name}") for name in SOLVERS}
_ZERO_DIST = np.zeros(5)

# Measured on noise-free keypoints, 200 poses per set drawn as in tests/test_pnp.py (uniform
# rotation, center anywhere in a 640 x 480 view at 0.5-1 m), seeds 0-9, OpenCV 5.1:
# - EPNP: median translation error up to 1.9 cm (box), 1.1 cm (tail), 3.6 cm (tetra);
#   90th percentile up to 10 / 10 / 19 cm; worst up to absurd distances on near-degenerate
#   views (planar sets seen almost edge-on); only 32 / 46 / 5.5 % (at least) of poses
#   within 0.1 mm.
# - SQPNP: at least 98-99 % of poses exact (~1e-13 m); the rest are wrong minima of
#   0.4 cm to 0.8 m, often with a reprojection error below 0.5 px (indistinguishable from
#   a good solution on noisy keypoints).
# The bounds below are what the tests hold them to (translation error, metres; "frac_exact"
# is the minimum fraction of poses within 1e-4 m and 0.05 degrees).
KNOWN_WEAKNESSES: dict[str, dict[str, float]] = {
    "EPNP": {"median": 0.05, "p90": 0.25, "frac_exact": 0.0},
    "SQPNP": {"median": 1e-4, "p90": 1e-4, "frac_exact": 0.95},
}


class SolverError(ValueError):
    """An invalid (keypoint type, solver) pair or an unknown name."""


def _check_type(kpt_type: str) -> None:
    if kpt_type not in KEYPOINT_TYPES:
        raise SolverError(f"unknown keypoint type {kpt_type!r}; choose one of {KEYPOINT_TYPES}")


def _reason(kpt_type: str, solver: str) -> str | None:
    planar = is_planar(kpt_type)
    if solver == "ITERATIVE" and not planar:
        return (
            f"ITERATIVE cannot take {kpt_type} keypoints: its start needs coplanar points or at "
            f"least 6 non-coplanar ones, and {kpt_type} has 4 non-coplanar points"
        )
    if solver == "IPPE" and not planar:
        return f"IPPE needs coplanar object points; {kpt_type} keypoints are not coplanar"
    if solver == "IPPE_SQUARE" and kpt_type != "box":
        what = "not coplanar" if not planar else "coplanar but not the corners of a square"
        return f"IPPE_SQUARE needs the 4 corners of a square; {kpt_type} keypoints are {what} (use box)"
    return None


def solver_support(kpt_type: str) -> dict[str, str | None]:
    """Solver name -> None if it accepts ``kpt_type``, else the reason it cannot."""
    _check_type(kpt_type)
    return {s: _reason(kpt_type, s) for s in SOLVERS}


def check_solver(kpt_type: str, solver: str) -> None:
    """Raise SolverError naming both when ``solver`` cannot take ``kpt_type`` keypoints."""
    if solver not in SOLVERS:
        raise SolverError(f"unknown PnP solver {solver!r} (keypoint type {kpt_type!r}); choose one of {SOLVERS}")
    _check_type(kpt_type)
    reason = _reason(kpt_type, solver)
    if reason is not None:
        raise SolverError(f"solver {solver} with keypoint type {kpt_type}: {reason}")


@dataclass
class PnPResult:
    """One row per detection; invalid rows have NaN poses and reprojection errors."""

    poses: np.ndarray  # (N, 4, 4) camera-frame (OpenCV) gripper poses
    reproj_errors: np.ndarray  # (N,) mean reprojection error over the 4 keypoints, px
    valid: np.ndarray  # (N,) bool

    def __len__(self) -> int:
        return len(self.valid)


@lru_cache(maxsize=None)
def _plan(kpt_type: str, solver: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(object points for OpenCV, image-point order, T_solver_gripper or None)."""
    pts = keypoints_3d(kpt_type)
    if solver != "IPPE_SQUARE":
        return np.ascontiguousarray(pts), np.arange(4), None
    # IPPE_SQUARE: corners (-s/2, s/2), (s/2, s/2), (s/2, -s/2), (-s/2, -s/2) in the square's
    # own z = 0 plane. Going round our box p1 -> p2 -> p4 -> p3 the square-local u axis is
    # -z_gripper and v is +x_gripper, so its normal u x v = -y_gripper (right-handed).
    s = KPT_SCALE
    square = np.array([[-s / 2, s / 2, 0.0], [s / 2, s / 2, 0.0], [s / 2, -s / 2, 0.0], [-s / 2, -s / 2, 0.0]])
    order = np.array([0, 1, 3, 2])
    R_gs = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])  # columns u, v, n
    c = pts.mean(axis=0)
    T_gs = make_pose(R_gs, c)
    assert np.allclose(square @ R_gs.T + c, pts[order]) and np.isclose(np.linalg.det(R_gs), 1.0)
    T_sg = np.linalg.inv(T_gs)  # gripper in the square frame
    return np.ascontiguousarray(square), order, T_sg


def _rvec_to_matrix(rvecs: np.ndarray) -> np.ndarray:
    ang = np.linalg.norm(rvecs, axis=-1)
    small = ang < 1e-12
    axis = np.where(small[:, None], np.array([1.0, 0.0, 0.0]), rvecs / np.where(small, 1.0, ang)[:, None])
    return rotation_from_axis_angle(axis, np.where(small, 0.0, ang))


def reprojection_errors(poses: np.ndarray, keypoints_2d: np.ndarray, K: np.ndarray, kpt_type: str) -> np.ndarray:
    """Mean pixel distance (N,) between projected keypoints of ``poses`` and ``keypoints_2d``."""
    proj = project_points(transform_points(poses, keypoints_3d(kpt_type)), K)
    return np.linalg.norm(proj - keypoints_2d, axis=-1).mean(axis=-1)


def solve_batch(keypoints_2d: np.ndarray, K: np.ndarray, kpt_type: str, solver: str) -> PnPResult:
    """Solve PnP for N detections' keypoints (N, 4, 2) px with intrinsics K (3, 3).

    Raises SolverError for an invalid (kpt_type, solver) pair and ValueError for bad
    shapes. A row with non-finite keypoints, an OpenCV failure or exception, a non-finite
    result or a translation with z <= 0 is invalid (pose and error NaN); one bad detection
    never sinks the batch.
    """
    check_solver(kpt_type, solver)
    kp = np.asarray(keypoints_2d, dtype=np.float64)
    if kp.ndim != 3 or kp.shape[1:] != (4, 2):
        raise ValueError(f"keypoints_2d must be (N, 4, 2), got shape {kp.shape}")
    K = np.ascontiguousarray(np.asarray(K, dtype=np.float64))
    if K.shape != (3, 3):
        raise ValueError(f"K must be 3 x 3, got shape {K.shape}")
    n = len(kp)
    obj, order, T_post = _plan(kpt_type, solver)
    img = np.ascontiguousarray(kp[:, order])
    flag = _FLAGS[solver]
    rvecs = np.full((n, 3), np.nan)
    tvecs = np.full((n, 3), np.nan)
    finite = np.all(np.isfinite(img), axis=(1, 2))
    solve = cv2.solvePnP
    for i in np.flatnonzero(finite):
        try:
            ok, r, t = solve(obj, img[i], K, _ZERO_DIST, flags=flag)
        except cv2.error:
            continue
        if ok:
            rvecs[i] = r.ravel()
            tvecs[i] = t.ravel()
    poses = make_pose(_rvec_to_matrix(np.nan_to_num(rvecs)), tvecs)
    if T_post is not None:
        poses = poses @ T_post
    valid = np.all(np.isfinite(rvecs), axis=1) & np.all(np.isfinite(poses), axis=(1, 2))
    valid &= poses[:, 2, 3] > 0
    poses[~valid] = np.nan
    err = np.full(n, np.nan)
    if valid.any():
        err[valid] = reprojection_errors(poses[valid], kp[valid], K, kpt_type)
    return PnPResult(poses=poses, reproj_errors=err, valid=valid)
