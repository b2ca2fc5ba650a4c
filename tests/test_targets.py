"""Targets: ground truth -> heatmap/offset targets -> decode recovers keypoints and poses."""

import numpy as np
import pytest

from kgn_viz.conventions import DEFAULT_K, geodesic_angle, make_pose, pixels_to_points, rotation_from_axis_angle, twin
from kgn_viz.keypoints import KEYPOINT_TYPES, NUM_CLASSES, flip_left_right, orientation_class, project_keypoints
from kgn_viz.network.targets import encode_targets, gaussian_radius
from kgn_viz.network.train import augment, mirror_K, mirror_poses, AugConfig


def random_grasps(n, rng, K=DEFAULT_K, size=(640, 480)):
    """Random camera-frame grasps whose centers project inside the image, 0.6-1.0 m away."""
    z = rng.uniform(0.6, 1.0, n)
    u = rng.uniform(40, size[0] - 40, n)
    v = rng.uniform(40, size[1] - 40, n)
    t = pixels_to_points(np.stack([u, v], -1), z, K)
    axis = rng.normal(size=(n, 3))
    R = rotation_from_axis_angle(axis, rng.uniform(0, np.pi, n))
    return make_pose(R, t), rng.uniform(0.02, 0.12, n)


def test_encode_shapes_and_peaks():
    rng = np.random.default_rng(0)
    poses, widths = random_grasps(40, rng)
    t = encode_targets(poses, widths, DEFAULT_K, (80, 60), stride=8)
    n = int(t["count"])
    assert 0 < n <= 40
    assert t["hm"].shape == (NUM_CLASSES, 60, 80)
    assert t["mask"].sum() == n
    # every kept grasp has a peak of exactly 1 at its (class, pixel)
    y, x = np.divmod(t["ind"][:n], 80)
    assert np.all(t["hm"][t["cls"][:n], y, x] == 1.0)
    assert t["hm"].max() <= 1.0 and t["hm"].min() >= 0.0
    # number of exact peaks == number of kept grasps (one per pixel and class)
    assert int((t["hm"] == 1.0).sum()) == n
    assert np.all((t["reg"][:n] >= 0) & (t["reg"][:n] < 1))
    assert np.all(np.isin(t["wid"][:n], widths.astype(np.float32)))


def test_keypoint_offsets_match_projection_and_left_right():
    rng = np.random.default_rng(1)
    poses, widths = random_grasps(30, rng)
    t = encode_targets(poses, widths, DEFAULT_K, (80, 60), stride=8)
    n = int(t["count"])
    W = 80
    y, x = np.divmod(t["ind"][:n], W)
    ci = np.stack([x, y], -1)
    flipped = flip_left_right(poses, DEFAULT_K)
    for i, typ in enumerate(KEYPOINT_TYPES):
        kp = (t["kpt"][:n, i].reshape(n, 4, 2) + ci[:, None]) * 8
        gt = project_keypoints(flipped, DEFAULT_K, typ)
        # each target row equals the projection of one ground-truth grasp
        d = np.abs(kp[:, None] - gt[None]).max(axis=(2, 3))
        assert np.all(d.min(1) < 1e-3)
        # p1 (left finger) is image-left after the relabel
        assert np.all(kp[:, 0, 0] <= kp[:, 1, 0] + 1e-9)
    box = (t["kpt"][:n, 0].reshape(n, 4, 2) + ci[:, None])
    assert np.array_equal(orientation_class(box), t["cls"][:n])


def test_one_grasp_per_pixel_and_class():
    rng = np.random.default_rng(2)
    p, w = random_grasps(1, rng)
    p = np.repeat(p, 5, 0)  # 5 identical grasps -> one row
    t = encode_targets(p, np.full(5, 0.05), DEFAULT_K, (80, 60), stride=8)
    assert int(t["count"]) == 1


def test_gaussian_radius_grows_with_size():
    r = gaussian_radius(np.array([4.0, 10.0, 20.0]), np.array([4.0, 10.0, 20.0]))
    assert np.all(np.diff(r) > 0)


def test_grasps_outside_grid_or_behind_camera_are_dropped():
    rng = np.random.default_rng(3)
    p, w = random_grasps(4, rng)
    p[0, 0, 3] = 5.0  # far off to the right: center outside the image
    p[1, 2, 3] = -0.5  # behind the camera
    t = encode_targets(p, w, DEFAULT_K, (80, 60), stride=8)
    assert int(t["count"]) == 2


def test_flip_augmentation_keeps_left_right_consistent():
    """Mirroring the image == mirroring the poses in 3D; labels stay left-to-right and proper."""
    rng = np.random.default_rng(4)
    poses, widths = random_grasps(25, rng, K=DEFAULT_K)
    W = 640
    mp = mirror_poses(poses)
    # proper rotations
    assert np.allclose(np.linalg.det(mp[:, :3, :3]), 1.0)
    Km = mirror_K(DEFAULT_K, W)
    for typ in KEYPOINT_TYPES:
        orig = project_keypoints(poses, DEFAULT_K, typ)
        mirr = project_keypoints(mp, Km, typ)
        # as point sets, the mirrored keypoints are the image-mirrored originals
        flipped_px = orig.copy()
        flipped_px[..., 0] = W - 1 - orig[..., 0]
        d = np.linalg.norm(np.sort(mirr[..., 0], 1) - np.sort(flipped_px[..., 0], 1), axis=-1)
        assert d.max() < 1e-6
        if typ == "box":  # box points lie in the gripper's y = 0 plane: order kept
            assert np.allclose(mirr, flipped_px)
    # after re-encoding, p1 is image-left again and the targets are the mirrored pixels
    t0 = encode_targets(poses, widths, DEFAULT_K, (80, 60), stride=8)
    t1 = encode_targets(mp, widths, Km, (80, 60), stride=8)
    for t in (t0, t1):
        n = int(t["count"])
        y, x = np.divmod(t["ind"][:n], 80)
        kp = t["kpt"][:n, 0].reshape(n, 4, 2) + np.stack([x, y], -1)[:, None]
        assert np.all(kp[:, 0, 0] <= kp[:, 1, 0] + 1e-9)
    # tetra: the two back points swap under the mirror, so the mirrored pose's tetra p3/p4 are
    # NOT simply the mirrored pixels of the original p3/p4 (a naive negative-fx flip would be)
    orig = project_keypoints(poses, DEFAULT_K, "tetra")
    mirr = project_keypoints(mp, Km, "tetra")
    naive = orig.copy()
    naive[..., 0] = W - 1 - orig[..., 0]
    assert np.allclose(mirr[:, 2], naive[:, 3]) and np.allclose(mirr[:, 3], naive[:, 2])


def test_augment_geometry_matches_pixels():
    """A marked pixel at a grasp center lands where the augmented K projects the augmented pose."""
    rng = np.random.default_rng(5)
    K = DEFAULT_K / 2.0
    K[2, 2] = 1.0
    poses, _ = random_grasps(1, rng, K=K, size=(320, 240))
    c = (K @ poses[0, :3, 3])[:2] / poses[0, 2, 3]
    rgb = np.zeros((240, 320, 3), np.uint8)
    u, v = int(round(c[0])), int(round(c[1]))
    rgb[v - 1 : v + 2, u - 1 : u + 2] = 255
    depth = np.full((240, 320), 0.8, np.float32)
    for seed in range(6):
        aug = AugConfig(crop=(224, 176), color=0.0, depth_noise=0.0, depth_dropout=0.0, flip=0.5)
        r2, d2, K2, p2 = augment(rgb, depth, K, poses, aug, np.random.default_rng(seed))
        c2 = (K2 @ p2[0, :3, 3])[:2] / p2[0, 2, 3]
        ys, xs = np.nonzero(r2[..., 0] > 100)
        if len(xs) == 0:
            continue  # cropped away
        assert abs(xs.mean() - c2[0]) < 1.5 and abs(ys.mean() - c2[1]) < 1.5
        assert r2.shape == (176, 224, 3) and d2.shape == (176, 224)


def test_dz_targets_are_center_depth_behind_the_observed_surface():
    rng = np.random.default_rng(3)
    poses, widths = random_grasps(30, rng)
    depth = np.full((480, 640), 0.5, np.float32)
    depth[:, 320:] = 0.0  # right half missing: no dz target there
    t = encode_targets(poses, widths, DEFAULT_K, (80, 60), stride=8, depth=depth, depth_radius=1)
    n = int(t["count"])
    x = t["ind"][:n] % 80 + t["reg"][:n, 0]  # output px
    has = t["dz_mask"][:n] > 0
    assert has.any() and (~has).any()
    assert np.all(x[has] * 8 < 321) and np.all(x[~has] * 8 > 318)
    z = np.sort(poses[:, 2, 3].astype(np.float32))
    got = np.sort(t["dz"][:n][has] + 0.5)
    assert np.all(np.isin(np.round(got, 5), np.round(z, 5)))
    t0 = encode_targets(poses, widths, DEFAULT_K, (80, 60), stride=8)  # no depth: no dz loss
    assert not t0["dz_mask"].any()
