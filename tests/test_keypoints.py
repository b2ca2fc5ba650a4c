"""Keypoint sets (docs/conventions.md table), projection, orientation classes, left/right canonicalisation."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from kgn_viz import keypoints as kp
from kgn_viz.conventions import DEFAULT_K, make_pose, quat_wxyz_to_matrix, rotation_from_axis_angle, twin

L = 0.1
S2, S3 = np.sqrt(2) / 2, np.sqrt(3) / 2


def test_keypoint_coordinates_match_design_table():
    assert kp.KPT_SCALE == L and kp.KEYPOINT_TYPES == ("box", "tetra", "tail") and kp.NUM_CLASSES == 9
    want = {
        "box": [(0, 0, L / 2), (0, 0, -L / 2), (-L, 0, L / 2), (-L, 0, -L / 2)],
        "tetra": [(0, 0, L / 2), (0, 0, -L / 2), (-L * S2, -L / 2, 0), (-L * S2, L / 2, 0)],
        "tail": [(0, 0, L / 2), (0, 0, -L / 2), (-L * S3, 0, 0), (-(S2 + 1) * L, 0, 0)],
    }
    for name, pts in want.items():
        got = kp.keypoints_3d(name)
        assert got.shape == (4, 3) and got.dtype == np.float64
        assert np.allclose(got, pts, atol=1e-15), name
    # p1 is the left finger (+z), p2 the right (-z), both at the grasp center's depth x = 0.
    for name in kp.KEYPOINT_TYPES:
        p = kp.keypoints_3d(name)
        assert p[0, 2] > 0 > p[1, 2] and p[0, 0] == p[1, 0] == 0
    with pytest.raises(ValueError, match="cube"):
        kp.keypoints_3d("cube")


def test_shapes_of_the_sets():
    # tetra: regular tetrahedron with edge l; box: l x l square; box and tail coplanar (y = 0).
    t = kp.keypoints_3d("tetra")
    edges = [np.linalg.norm(a - b) for a, b in itertools.combinations(t, 2)]
    assert np.allclose(edges, L)
    b = kp.keypoints_3d("box")
    assert np.allclose(sorted(np.linalg.norm(b[0] - b[1:], axis=1)), [L, L, L * np.sqrt(2)])
    for name in kp.KEYPOINT_TYPES:
        p = kp.keypoints_3d(name)
        centred = p - p.mean(0)
        planar = np.linalg.svd(centred, compute_uv=False)[-1] < 1e-12
        assert planar == kp.is_planar(name)
    assert np.allclose(kp.keypoints_3d("tail")[:, 1], 0) and np.allclose(b[:, 1], 0)
    assert np.allclose(kp.keypoints_3d("box", scale=0.2), 2 * b)


def test_project_keypoints_batch():
    rng = np.random.default_rng(0)
    R = quat_wxyz_to_matrix(rng.normal(size=(7, 4)))
    poses = make_pose(R, rng.uniform(-0.1, 0.1, (7, 3)) + [0, 0, 0.8])
    for name in kp.KEYPOINT_TYPES:
        k2 = kp.project_keypoints(poses, DEFAULT_K, name)
        assert k2.shape == (7, 4, 2)
        p = kp.keypoints_3d(name)
        for i in range(7):
            cam = R[i] @ p.T + poses[i, :3, 3:4]
            uv = (DEFAULT_K @ cam)[:2] / cam[2]
            assert np.allclose(k2[i], uv.T)
    c = kp.project_centers(poses, DEFAULT_K)
    assert c.shape == (7, 2)
    # Box p1/p2 are symmetric about the center: their midpoint projects near the center.
    k2 = kp.project_keypoints(poses, DEFAULT_K, "box")
    assert np.allclose((k2[:, 0] + k2[:, 1]) / 2, c, atol=3.0)


def _pose_with_image_angle(deg, depth=0.7):
    # Gripper x along camera +z (approach away from the camera), closing axis z_g in the
    # image plane at ``deg`` degrees (image x right, y down): p2 - p1 points along -z_g.
    a = np.radians(deg)
    zg = -np.array([np.cos(a), np.sin(a), 0.0])
    xg = np.array([0.0, 0.0, 1.0])
    yg = np.cross(zg, xg)
    return make_pose(np.stack([xg, yg, zg], axis=1), [0, 0, depth])


def test_orientation_angle_and_class_bins():
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])  # fx = fy: image angles exact
    for deg, cls in [(-90, 0), (-85, 0), (-70.5, 0), (-69.5, 1), (-10, 4), (0, 4), (9.9, 4), (10.1, 5), (89.5, 8)]:
        k2 = kp.project_keypoints(_pose_with_image_angle(deg)[None], K, "box")
        ang = kp.orientation_angle_deg(k2)[0]
        assert ang == pytest.approx(((deg + 90) % 180) - 90, abs=1e-6)
        assert kp.orientation_class(k2)[0] == cls, deg
    # The p1->p2 angle folds: 100 degrees reads as -80.
    k2 = kp.project_keypoints(_pose_with_image_angle(100)[None], K, "box")
    assert kp.orientation_angle_deg(k2)[0] == pytest.approx(-80.0)


def test_flip_left_right_puts_p1_on_the_image_left_and_keeps_the_grasp():
    rng = np.random.default_rng(1)
    R = quat_wxyz_to_matrix(rng.normal(size=(100, 4)))
    poses = make_pose(R, rng.uniform(-0.1, 0.1, (100, 3)) + [0, 0, 0.8])
    out = kp.flip_left_right(poses, DEFAULT_K)
    k2 = kp.project_keypoints(out, DEFAULT_K, "box")
    assert np.all(k2[:, 0, 0] <= k2[:, 1, 0])
    same = np.all(np.isclose(out, poses), axis=(1, 2))
    flipped = np.all(np.isclose(out, twin(poses)), axis=(1, 2))
    assert np.all(same | flipped) and same.any() and flipped.any()
    assert kp.flip_left_right(np.zeros((0, 4, 4)), DEFAULT_K).shape == (0, 4, 4)
