"""Frames, rotations, quaternions and projections (kgn_viz/conventions.py)."""

from __future__ import annotations

import numpy as np
import pytest

from kgn_viz import conventions as C


def random_rotations(rng, n):
    return C.quat_wxyz_to_matrix(rng.normal(size=(n, 4)))


def test_twin_is_180_degrees_about_gripper_x_and_an_involution():
    rng = np.random.default_rng(0)
    T = C.make_pose(random_rotations(rng, 5), rng.normal(size=(5, 3)))
    tw = C.twin(T)
    Rx180 = C.rotation_from_axis_angle(np.array([1.0, 0, 0]), np.pi)
    assert np.allclose(C.TWIN_FLIP[:3, :3], Rx180, atol=1e-12)
    assert np.allclose(tw[:, :3, 3], T[:, :3, 3])  # same grasp center
    assert np.allclose(tw[:, :3, 0], T[:, :3, 0])  # same approach direction
    assert np.allclose(tw[:, :3, 1:3], -T[:, :3, 1:3])  # fingers swapped
    assert np.allclose(C.twin(tw), T)
    assert np.allclose(np.degrees(C.geodesic_angle(T[:, :3, :3], tw[:, :3, :3])), 180.0)


def test_opengl_from_opencv_negates_y_and_z():
    p = np.array([0.1, 0.2, 0.5, 1.0])  # in front of an OpenCV camera (z forward)
    q = C.OPENGL_FROM_OPENCV @ p
    assert np.allclose(q, [0.1, -0.2, -0.5, 1.0])  # OpenGL looks down -z, y up
    assert np.allclose(C.OPENGL_FROM_OPENCV @ C.OPENGL_FROM_OPENCV, np.eye(4))


def test_make_invert_transform():
    rng = np.random.default_rng(1)
    T = C.make_pose(random_rotations(rng, 4), rng.normal(size=(4, 3)))
    assert np.allclose(C.invert_pose(T) @ T, np.eye(4), atol=1e-12)
    pts = rng.normal(size=(4, 7, 3))
    back = C.transform_points(C.invert_pose(T), C.transform_points(T, pts))
    assert np.allclose(back, pts)
    one = C.transform_points(T[0], pts[0])
    assert np.allclose(one, pts[0] @ T[0, :3, :3].T + T[0, :3, 3])


def test_rotation_from_axis_angle_and_geodesic_angle():
    R = C.rotation_from_axis_angle(np.array([0.0, 0.0, 2.0]), np.pi / 2)  # axis need not be unit
    assert np.allclose(R @ [1.0, 0, 0], [0, 1.0, 0])
    rng = np.random.default_rng(2)
    axes = rng.normal(size=(50, 3))
    ang = rng.uniform(0, np.pi, 50)
    Rs = C.rotation_from_axis_angle(axes, ang)
    assert np.allclose(np.linalg.det(Rs), 1.0)
    assert np.allclose(Rs @ np.swapaxes(Rs, -1, -2), np.eye(3), atol=1e-12)
    base = random_rotations(rng, 50)
    assert np.allclose(C.geodesic_angle(base, base @ Rs), ang, atol=1e-6)
    assert np.allclose(C.geodesic_angle(base, base), 0.0, atol=1e-6)


def test_quaternions_round_trip_including_exact_half_turns():
    rng = np.random.default_rng(3)
    R = random_rotations(rng, 500)
    q = C.matrix_to_quat_wxyz(R)
    assert np.all(q[:, 0] >= 0)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.allclose(C.quat_wxyz_to_matrix(q), R, atol=1e-12)
    # Exact 180-degree rotations (zero skew part) used to lose the relative signs.
    half_turns = [
        np.diag([1.0, -1.0, -1.0]),
        np.diag([-1.0, 1.0, -1.0]),
        np.array([[0.0, -1, 0], [-1, 0, 0], [0, 0, -1]]),  # about (1, -1, 0)
        np.array([[-1.0, 0, 0], [0, 0, -1], [0, -1, 0]]),  # about (0, 1, -1)
        np.array([[0.0, 0, -1], [0, -1, 0], [-1, 0, 0]]),  # about (1, 0, -1)
    ]
    for H in half_turns:
        assert np.allclose(C.quat_wxyz_to_matrix(C.matrix_to_quat_wxyz(H)), H, atol=1e-12)
    assert np.allclose(C.matrix_to_quat_wxyz(np.eye(3)), [1, 0, 0, 0])
    # 90 degrees about z: w = cos 45, z = sin 45.
    Rz = C.rotation_from_axis_angle(np.array([0, 0, 1.0]), np.pi / 2)
    assert np.allclose(C.matrix_to_quat_wxyz(Rz), [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])


def test_wxyz_xyzw_helpers():
    q = np.array([[0.1, 0.2, 0.3, 0.4], [1.0, 0.0, 0.0, 0.0]])
    assert np.allclose(C.wxyz_to_xyzw(q), [[0.2, 0.3, 0.4, 0.1], [0, 0, 0, 1.0]])
    assert np.allclose(C.xyzw_to_wxyz(C.wxyz_to_xyzw(q)), q)
    assert C.wxyz_to_xyzw(np.array([1.0, 0, 0, 0])).tolist() == [0, 0, 0, 1.0]


def test_project_points_pinhole():
    K = C.DEFAULT_K
    assert K[0, 0] == 616.365 and K[1, 1] == 616.203 and K[0, 2] == 310.259 and K[1, 2] == 236.600
    assert C.DEFAULT_SIZE == (640, 480)
    assert np.allclose(C.project_points(np.array([0, 0, 1.0]), K), [310.259, 236.6])
    uv = C.project_points(np.array([[0.1, -0.05, 0.5]]), K)
    assert np.allclose(uv, [[310.259 + 616.365 * 0.2, 236.6 - 616.203 * 0.1]])
    # pixels_to_points inverts it, at a given planar depth
    pts = np.random.default_rng(2).uniform([-0.3, -0.2, 0.4], [0.3, 0.2, 1.2], (5, 7, 3))
    back = C.pixels_to_points(C.project_points(pts, K), pts[..., 2], K)
    assert back.shape == (5, 7, 3) and np.allclose(back, pts)
    assert np.allclose(C.pixels_to_points(np.array([310.259, 236.6]), 2.0, K), [0, 0, 2.0])


def test_depth_to_points_back_projects_and_skips_missing():
    K = np.array([[100.0, 0, 15.5], [0, 110.0, 11.0], [0, 0, 1]])
    H, W = 24, 32
    rng = np.random.default_rng(4)
    depth = rng.uniform(0.5, 1.5, (H, W)).astype(np.float32)
    depth[3, 4] = 0.0
    depth[10, :] = 0.0
    rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    pts, cols = C.depth_to_points(depth, K, rgb)
    assert pts.dtype == np.float32 and cols.dtype == np.uint8
    assert len(pts) == H * W - 1 - W == len(cols)
    # Re-projecting lands on integer pixel centers with the right colour and depth.
    uv = C.project_points(pts.astype(np.float64), K)
    u, v = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    assert np.allclose(uv, np.c_[u, v], atol=1e-3)
    assert np.allclose(pts[:, 2], depth[v, u]) and np.array_equal(cols, rgb[v, u])
    assert not np.any(v == 10)
    sub, none = C.depth_to_points(depth, K, None, stride=2)
    # Stride 2 keeps even rows/columns: row 10 is missing, pixel (3, 4) is never sampled.
    assert none is None and len(sub) == (H // 2) * (W // 2) - (W // 2)
