"""Generator cameras: where they look from, and pybullet's projection and depth buffer in OpenCV terms."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kgn_viz.conventions import DEFAULT_K, DEFAULT_SIZE, OPENGL_FROM_OPENCV, invert_pose, make_pose
from kgn_viz.synth import realism as RZ

NEAR, FAR = 0.05, 8.0  # clip planes (m); randomised scenes have walls up to ~5 m from a camera
NUM_VIEWS = 5
CAM_DISTANCE = (0.6, 1.0)  # clean scenes; randomised ones use realism's ranges
CAM_ELEVATION_DEG = (30.0, 90.0)


@dataclass
class CameraSpec:
    T_world_cam: np.ndarray  # (4, 4) OpenCV camera pose in the world
    K: np.ndarray  # (3, 3)
    width: int
    height: int

    def to_json(self) -> dict:
        return {"T_world_cam": self.T_world_cam.tolist(), "K": self.K.tolist(), "width": self.width, "height": self.height}

    @staticmethod
    def from_json(d: dict) -> "CameraSpec":
        return CameraSpec(np.array(d["T_world_cam"], float), np.array(d["K"], float), int(d["width"]), int(d["height"]))
# --------------------------------------------------------------------------- cameras
def look_at_pose(distance: float, elevation: float, azimuth: float, target=(0.0, 0.0, 0.0), roll: float = 0.0) -> np.ndarray:
    """OpenCV camera pose on a sphere around ``target``, looking at it, rolled by ``roll`` rad.

    Without roll image right is the horizontal (-sin az, cos az, 0), which is also the limit
    at elevation 90 degrees, so top-down views are well defined.
    """
    target = np.asarray(target, float)
    ce, se = np.cos(elevation), np.sin(elevation)
    c = target + distance * np.array([ce * np.cos(azimuth), ce * np.sin(azimuth), se])
    f = (target - c) / np.linalg.norm(target - c)
    r = np.array([-np.sin(azimuth), np.cos(azimuth), 0.0])
    d = np.cross(f, r)
    if roll:
        cr, sr = np.cos(roll), np.sin(roll)
        r, d = cr * r + sr * d, -sr * r + cr * d
    return make_pose(np.stack([r, d, f], axis=1), c)



def sample_cameras(rng: np.random.Generator, n: int = NUM_VIEWS, K: np.ndarray = DEFAULT_K, size=DEFAULT_SIZE) -> list[CameraSpec]:
    out = []
    for _ in range(n):
        dist = rng.uniform(*CAM_DISTANCE)
        el = np.radians(rng.uniform(*CAM_ELEVATION_DEG))
        az = rng.uniform(0, 2 * np.pi)
        out.append(CameraSpec(look_at_pose(dist, el, az), np.asarray(K, float).copy(), int(size[0]), int(size[1])))
    return out


def sample_cameras_realistic(
    rng: np.random.Generator, n: int = NUM_VIEWS, K: np.ndarray | None = None, size=None,
) -> tuple[list[CameraSpec], list[str]]:
    """Cameras of randomised scenes (kgn_viz.synth.realism): wider distances and elevations, jittered
    target, small roll, and a common sensor's resolution and intrinsics (unless K and size are
    given). Returns the cameras and the sensor names."""
    cams, names = [], []
    for _ in range(n):
        if K is None or size is None:
            name, Kc, W, H = RZ.sample_sensor(rng)
        else:
            name, Kc, W, H = "fixed", np.asarray(K, float).copy(), int(size[0]), int(size[1])
        dist = rng.uniform(*RZ.CAM_DISTANCE)
        el = np.radians(rng.uniform(*RZ.CAM_ELEVATION_DEG))
        az = rng.uniform(0, 2 * np.pi)
        target = (*rng.uniform(-RZ.TARGET_JITTER, RZ.TARGET_JITTER, 2), rng.uniform(0.0, 0.03))
        roll = np.radians(rng.uniform(-RZ.ROLL_DEG, RZ.ROLL_DEG))
        cams.append(CameraSpec(look_at_pose(dist, el, az, target, roll), Kc, W, H))
        names.append(name)
    return cams, names


def projection_matrix(K: np.ndarray, width: int, height: int, near: float = NEAR, far: float = FAR) -> np.ndarray:
    """OpenGL projection (4x4, row-major) reproducing the pinhole K at pixel centres.

    pybullet's TinyRenderer samples column u at window x = u and row v at window
    y = H - 1 - v (rows run top to bottom); OpenCV's pixel (u, v) is the point (u, v).
    Measured here: this form puts rendered points within ~0.1 px of their projection,
    the textbook (2c + 1) half-pixel form was off by half a pixel in u and v.
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    return np.array(
        [
            [2 * fx / width, 0.0, 1.0 - 2 * cx / width, 0.0],
            [0.0, 2 * fy / height, 2 * (cy + 1) / height - 1.0, 0.0],
            [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )


def view_matrix(T_world_cam: np.ndarray) -> np.ndarray:
    """OpenGL view matrix (world -> GL camera), row-major."""
    return OPENGL_FROM_OPENCV @ invert_pose(T_world_cam)


def linearize_depth(d: np.ndarray, near: float = NEAR, far: float = FAR) -> np.ndarray:
    """pybullet depth buffer (0..1) to planar z-depth in metres; background (d=1) -> 0."""
    d = np.asarray(d, np.float64)
    z = far * near / (far - (far - near) * d)
    z[d >= 1.0 - 1e-7] = 0.0
    return z.astype(np.float32)
