"""Frames, rotations and projections: the one place the project's conventions live.

- Camera frame: OpenCV (x right, y down, z forward). Every grasp pose the library
  returns is a camera-frame 4x4 matrix.
- World frame (generator): z up, table top at z = 0. The pybullet/OpenGL camera is the
  OpenCV camera with y and z negated (``OPENGL_FROM_OPENCV``).
- Gripper frame (KGN): origin at the grasp point between the fingers (the tips reach gripper.FINGER_TIP_X = 7.3 mm beyond it), +x approach, z closing axis
  (left finger +z, right finger -z), y the gripper-plane normal.
- A grasp and its twin rotated 180 degrees about gripper x are the same grasp.
- Quaternions: viser uses wxyz, rerun uses xyzw; convert with the helpers below only.
"""

from __future__ import annotations

import numpy as np

# Diagonal change of basis between the OpenCV and OpenGL camera frames (its own inverse).
OPENGL_FROM_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])

# Each finger opens this far (m) beyond the grasp's half width before the approach: the hand the trial
# executes, the decode's collision check tests and the label generator keeps free of the table and
# other objects (DecodeParams.finger_clearance, TrialParams.finger_clearance, synth.scene.world_grasps).
FINGER_CLEARANCE = 0.01

# Rotation by 180 degrees about gripper x: pose @ TWIN_FLIP is the same grasp.
TWIN_FLIP = np.diag([1.0, -1.0, -1.0, 1.0])


def twin(poses: np.ndarray) -> np.ndarray:
    """The 180-degree twin of a pose or a batch of poses (..., 4, 4)."""
    return poses @ TWIN_FLIP


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Batch of 4x4 poses from rotations (..., 3, 3) and translations (..., 3)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    return make_pose(Rt, -np.einsum("...ij,...j->...i", Rt, t))


def geodesic_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Geodesic rotation distance in radians, arccos((tr(Ra^T Rb) - 1) / 2), broadcast."""
    tr = np.einsum("...ij,...ij->...", Ra, Rb)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def rotation_from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues, vectorised: axis (..., 3) unit vectors, angle (...) radians."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    R = np.stack(
        [
            np.stack([c + x * x * C, x * y * C - z * s, x * z * C + y * s], -1),
            np.stack([y * x * C + z * s, c + y * y * C, y * z * C - x * s], -1),
            np.stack([z * x * C - y * s, z * y * C + x * s, c + z * z * C], -1),
        ],
        -2,
    )
    return R


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) to unit quaternions (..., 4) in wxyz order (viser), w >= 0.

    Shepperd's method, vectorised: per matrix, the largest of |w|, |x|, |y|, |z| comes from
    the diagonal and the other three from off-diagonal sums/differences. (Taking every
    magnitude from the diagonal and its sign from the skew part fails for exact
    180-degree rotations, whose skew part is zero: e.g. 180 degrees about (1, -1, 0).)
    """
    R = np.asarray(R, dtype=np.float64)
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    # 4 q_i^2 for i = w, x, y, z
    c = np.stack(
        [1.0 + m00 + m11 + m22, 1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22], -1
    )
    k = np.argmax(c, axis=-1)
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(c, k[..., None], -1)[..., 0], 1e-300))  # 4 q_k
    # Candidate quaternions scaled by 4 q_k, one per choice of k (rows: k; columns: w x y z).
    cand = np.stack(
        [
            np.stack([c[..., 0], m21 - m12, m02 - m20, m10 - m01], -1),
            np.stack([m21 - m12, c[..., 1], m01 + m10, m02 + m20], -1),
            np.stack([m02 - m20, m01 + m10, c[..., 2], m12 + m21], -1),
            np.stack([m10 - m01, m02 + m20, m12 + m21, c[..., 3]], -1),
        ],
        -2,
    )
    q = np.take_along_axis(cand, k[..., None, None], -2)[..., 0, :] / s[..., None]
    q = np.where(q[..., :1] < 0, -q, q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) wxyz to rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """viser order (wxyz) to rerun order (xyzw)."""
    q = np.asarray(q)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """rerun order (xyzw) to viser order (wxyz)."""
    q = np.asarray(q)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def project_points(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection of camera-frame points (..., 3) to pixels (..., 2), no distortion."""
    p = np.asarray(points_cam, dtype=np.float64)
    z = p[..., 2:3]
    uv = p[..., :2] / z
    return uv * np.array([K[0, 0], K[1, 1]]) + np.array([K[0, 2], K[1, 2]])


def pixels_to_points(uv: np.ndarray, z, K: np.ndarray) -> np.ndarray:
    """Inverse of ``project_points``: pixels (..., 2) at planar depth z (...) -> points (..., 3)."""
    uv = np.asarray(uv, dtype=np.float64)
    z = np.broadcast_to(np.asarray(z, dtype=np.float64), uv.shape[:-1])
    xy = (uv - np.array([K[0, 2], K[1, 2]])) / np.array([K[0, 0], K[1, 1]])
    return np.concatenate([xy * z[..., None], z[..., None]], axis=-1)


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply poses T (..., 4, 4) to points (..., P, 3) -> (..., P, 3)."""
    return np.einsum("...ij,...pj->...pi", T[..., :3, :3], points) + T[..., None, :3, 3]


def depth_to_points(
    depth: np.ndarray, K: np.ndarray, rgb: np.ndarray | None = None, stride: int = 1
) -> tuple[np.ndarray, np.ndarray | None]:
    """Back-project planar depth (H, W) metres into camera-frame points, skipping missing depth.

    Returns (points (N, 3) float32, colours (N, 3) uint8 or None). ``stride`` subsamples
    pixels for cheap previews.
    """
    d = depth[::stride, ::stride]
    H, W = depth.shape
    v, u = np.mgrid[0:H:stride, 0:W:stride]
    valid = np.isfinite(d) & (d > 0)
    pts = pixels_to_points(np.stack([u[valid], v[valid]], -1), d[valid], K).astype(np.float32)
    cols = None if rgb is None else rgb[::stride, ::stride][valid].astype(np.uint8)
    return pts, cols


# Default intrinsics: RealSense D435 at 640 x 480 (docs/conventions.md).
DEFAULT_K = np.array(
    [[616.365, 0.0, 310.259], [0.0, 616.203, 236.600], [0.0, 0.0, 1.0]], dtype=np.float64
)
DEFAULT_SIZE = (640, 480)  # (width, height)
OUTPUT_STRIDE = 4  # network output pixel = 4 network-input pixels (docs/conventions.md)

WINDOW_INPUT_PX = 2  # window radius in network-input pixels (5 x 5 there)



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
