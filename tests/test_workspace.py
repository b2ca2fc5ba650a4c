"""Workspace filter: the table plane is recovered from depth; each rule removes what it claims."""

import numpy as np

from kgn_viz.conventions import DEFAULT_K, make_pose, pixels_to_points
from kgn_viz.decode.pipeline import decode, encoded_labels
from kgn_viz.types import DecodeParams, GroundTruth, RGBDFrame
from kgn_viz.decode.workspace import RULE_KEYS, fit_table_plane, workspace_mask

N_TRUE = np.array([0.0, -0.8, -0.6])  # unit normal towards the camera (the camera looks down at the table)
D_TRUE = 0.6  # the table 1 m in front of the image center
BOX = (slice(170, 230), slice(280, 360))  # object pixels (rows, columns)
BOX_LIFT = 0.05  # the object's top is this much closer along the camera z
NO_CL = DecodeParams(collision=False)  # the workspace rules alone (face-on test grasps sit inside the box)


def _rays(H=480, W=640):
    v, u = np.mgrid[0:H, 0:W]
    return pixels_to_points(np.stack([u, v], -1).astype(float), 1.0, DEFAULT_K)  # z = 1


def _table_depth(noise=0.0, seed=0):
    z = -D_TRUE / (_rays() @ N_TRUE)  # ray-plane intersection, planar depth
    z[BOX] -= BOX_LIFT
    z += np.random.default_rng(seed).normal(0.0, noise, z.shape)
    return z.astype(np.float32)


def _frame(depth, gt=None):
    return RGBDFrame(np.zeros((*depth.shape, 3), np.uint8), depth, DEFAULT_K, gt=gt)


def test_ransac_recovers_the_table_plane_deterministically():
    depth = _table_depth(noise=0.002)
    rng = np.random.default_rng(1)
    junk = rng.random(depth.shape) < 0.15  # outliers: random depth on 15 % of the pixels
    depth[junk] = rng.uniform(0.3, 1.4, junk.sum())
    p1, p2 = fit_table_plane(depth, DEFAULT_K), fit_table_plane(depth, DEFAULT_K)
    assert p1 is not None and np.array_equal(p1.normal, p2.normal) and p1.d == p2.d
    assert np.degrees(np.arccos(np.clip(p1.normal @ N_TRUE, -1, 1))) < 1.0
    assert abs(p1.d - D_TRUE) < 0.005 and p1.d > 0
    assert 0.6 < p1.inlier_fraction < 0.9  # the object and the outliers are off the plane


def test_no_dominant_plane_passes_everything_but_the_range_rule():
    rng = np.random.default_rng(2)
    depth = rng.uniform(0.4, 1.4, (480, 640)).astype(np.float32)
    assert fit_table_plane(depth, DEFAULT_K) is None
    centers = np.array([[0.0, 0.0, 0.8], [0.0, 0.0, 2.0]])
    keep, counts = workspace_mask(centers, centers, None, 1.5, 0.0, 0.35, 0.005)
    assert keep.tolist() == [True, False] and counts == dict(zip(RULE_KEYS, (1, 0, 0, 0)))


def _grasp_at(uv, depth_along_ray):
    """A face-on grasp (approach along the camera z) whose center lies on pixel uv at planar depth z."""
    R = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])  # columns: approach x, y, closing z
    return make_pose(R, pixels_to_points(np.asarray(uv, float), depth_along_ray, DEFAULT_K))


def test_filter_removes_grasps_outside_the_workspace_and_keeps_the_one_on_the_object():
    depth = _table_depth()
    cases = {  # name: (pixel, planar depth of the center)
        "on_object": ((320, 200), depth[200, 320] + 0.01),  # 1 cm inside the object
        "below": ((150, 350), depth[350, 150] + 0.05),  # 5 cm behind the table surface
        "on_table": ((500, 350), depth[350, 500] - 0.02),  # in front of the table, its pixel sees the table
        "high": ((320, 100), depth[100, 320] - 1.0),  # 0.42 m above the table
        "far": ((500, 60), 1.6),  # beyond 1.5 m
    }
    poses = np.stack([_grasp_at(uv, z) for uv, z in cases.values()])
    gt = GroundTruth(poses, np.full(len(poses), 0.05), np.zeros(len(poses), int), ["cuboid"])
    frame = _frame(depth, gt)
    raw = encoded_labels(frame, 8)
    off = decode(raw, frame, NO_CL.with_(workspace=False))
    assert len(off) == len(cases)
    on = decode(raw, frame, NO_CL.with_(workspace=True))
    assert len(on) == 1 and on.plane is not None
    assert np.allclose(on.poses[0, :3, 3], poses[0, :3, 3], atol=2e-3)  # the grasp on the object
    c = on.counts
    assert c["table_plane"] == 1
    assert (c["ws_beyond_range"], c["ws_below_plane"], c["ws_above_max_height"], c["ws_on_table"]) == (1, 1, 1, 1)
    assert c["shown"] == 1 and list(c)[-1] == "shown"
    # the margins are parameters: a lower surface threshold keeps the grasp fired on the table
    loose = decode(raw, frame, NO_CL.with_(min_surface_height=-0.01))
    assert len(loose) == 2 and loose.counts["ws_on_table"] == 0


def test_without_a_plane_decode_says_so_and_keeps_the_grasps():
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.5, 1.2, (480, 640)).astype(np.float32)
    poses = np.stack([_grasp_at((200, 200), 0.8), _grasp_at((400, 300), 0.9)])
    frame = _frame(depth, GroundTruth(poses, np.full(2, 0.05), np.zeros(2, int), ["cuboid"]))
    g = decode(encoded_labels(frame, 8), frame, NO_CL)
    assert g.plane is None and g.counts["table_plane"] == 0 and len(g) == 2
    assert all(g.counts[k] == 0 for k in RULE_KEYS)


def test_sample_points_is_pixels_to_points_on_the_valid_grid_pixels():
    """sample_points reads a strided view and converts only the valid pixels (speed); its points must be the ones
    pixels_to_points gives on every grid pixel, filtered by depth and range, in the same order, bit for bit."""
    from kgn_viz.decode.workspace import MIN_DEPTH, sample_points

    rng = np.random.default_rng(5)
    for H, W, dtype, n in [(480, 640, np.float32, 48000), (480, 640, np.float64, 4000), (97, 131, np.float32, 900),
                           (50, 70, np.float32, 10**6)]:
        depth = rng.uniform(0.0, 2.0, (H, W)).astype(dtype)
        depth[rng.random((H, W)) < 0.2] = 0.0
        depth[rng.random((H, W)) < 0.05] = np.nan
        K = np.array([[rng.uniform(300, 700), 0, W / 2 + 0.3], [0, rng.uniform(300, 700), H / 2 - 0.7], [0, 0, 1]],
                     np.float32)
        step = max(1, int(np.sqrt(H * W / n)))
        v, u = np.mgrid[step // 2 : H : step, step // 2 : W : step]
        z = depth[v, u].astype(np.float64).reshape(-1)
        pts = pixels_to_points(np.stack([u, v], -1).astype(np.float64), z.reshape(v.shape), K).reshape(-1, 3)
        want = pts[(z > MIN_DEPTH) & (np.linalg.norm(pts, axis=1) <= 1.5)]
        got = sample_points(depth, K, 1.5, n)
        assert got.shape == want.shape and np.array_equal(got, want)
        assert 0 < len(got) < len(z)
