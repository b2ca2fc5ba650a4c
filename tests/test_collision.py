"""Collision check: labelled grasps pass, a grasp pushed into its object or the table is dropped."""

import numpy as np
import pytest

from kgn_viz.decode.collision import PREGRASP_KEY, RULE_KEYS, check_collisions, observed_points, pregrasp_clear
from kgn_viz.gripper import boxes_below_plane
from kgn_viz.conventions import make_pose
from kgn_viz.decode.pipeline import decode, encoded_labels
from kgn_viz.gripper import collision_box_arrays, collision_boxes
from kgn_viz.synth.scene import generate_scene
from kgn_viz.types import DecodeParams
from kgn_viz.types import TablePlane
from kgn_viz.decode.workspace import fit_table_plane

# Face-on gripper: approach +x along the camera's +z, closing axis z along the camera's x.
R_FACE_ON = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


@pytest.fixture(scope="module")
def scene_frame():
    _, frames = generate_scene(seed=11, index=0, mode="single", density=(5, 11), n_views=1)
    return frames[0]


def test_box_arrays_are_the_collision_boxes():
    for w in (0.0, 0.03, 0.08, 0.2):
        centers, halves = collision_box_arrays([w])
        for i, (half, T) in enumerate(collision_boxes(w)):
            assert np.allclose(halves[0, i], half) and np.allclose(centers[0, i], T[:3, 3])
            assert np.allclose(T[:3, :3], np.eye(3))


def test_a_point_between_the_fingers_is_free_one_in_a_finger_or_the_palm_is_not():
    pose = make_pose(R_FACE_ON, np.array([0.0, 0.0, 0.5]))
    w = 0.04
    centers, halves = collision_box_arrays([w + 2 * 0.01])

    def free(point_gripper):
        p = (pose[:3, :3] @ point_gripper + pose[:3, 3]).astype(np.float32)[None]
        return bool(check_collisions(pose[None], [w], p, None, margin=0.004).free[0])

    assert free(np.zeros(3))  # the closing region: where the object belongs
    assert free(np.array([0.0, 0.0, 0.03]))  # inside the finger at the grasp width, outside it opened
    assert not free(centers[0, 0])  # the left finger's center (fingers opened by the clearance)
    assert not free(centers[0, 1])
    assert not free(centers[0, 2])  # the palm
    inner = centers[0, 0] - [0.0, 0.0, halves[0, 0, 2]]  # the left pad's inner face
    assert free(inner + [0, 0, 0.003]) and not free(inner + [0, 0, 0.005])  # 4 mm margin
    assert free(np.array([0.3, 0.0, 0.0]))  # beyond the fingertips


def test_boxes_below_a_plane_match_a_brute_force_corner_test():
    rng = np.random.default_rng(0)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    Q = np.linalg.qr(rng.normal(size=(50, 3, 3)))[0]
    Q[np.linalg.det(Q) < 0] *= -1
    poses = np.array([make_pose(q, rng.uniform(-0.1, 0.1, 3)) for q in Q])
    widths = rng.uniform(0, 0.1, 50)
    got = boxes_below_plane(poses, widths, n, 0.02)
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
    want = []
    for T, w in zip(poses, widths):
        corners = np.concatenate([(T @ B)[:3, :3] @ (signs * h).T + (T @ B)[:3, 3:] for h, B in collision_boxes(w)], 1)
        want.append(bool((n @ corners + 0.02 < 0).any()))
    assert got.tolist() == want and 0 < sum(want) < 50


def test_labelled_grasps_pass_and_pushed_ones_are_dropped(scene_frame):
    f = scene_frame
    plane = fit_table_plane(f.depth, f.K)
    assert plane is not None
    pts = observed_points(f.depth, f.K, 1.5, plane)
    gt = f.gt
    cl = check_collisions(gt.poses, gt.widths, pts, plane, max_backoff=0.02)
    assert cl.free.all() and cl.counts == dict.fromkeys(RULE_KEYS, 0) and np.array_equal(cl.poses, gt.poses)
    pushed = gt.poses.copy()
    pushed[:, :3, 3] += 0.04 * pushed[:, :3, 0]  # 4 cm further along the approach: the palm enters the object
    cl = check_collisions(pushed, gt.widths, pts, plane)
    assert cl.free.mean() < 0.1 and cl.counts["cl_surface"] > 0
    sunk = gt.poses.copy()
    sunk[:, :3, 3] -= 0.05 * plane.normal  # 5 cm below where the labels put them: into the table
    cl = check_collisions(sunk, gt.widths, pts, plane)
    assert cl.counts["cl_table"] > 0.5 * len(sunk) and cl.counts["cl_backed_off"] == 0


def test_back_off_lifts_a_grasp_reaching_into_the_table_along_its_approach():
    plane = TablePlane(np.array([0.0, 0.0, -1.0]), 0.6, 1.0, 1)  # table at z = 0.6 m, the camera above it
    # top-down grasp: approach +x along the camera's +z (into the table), closing along the camera's x
    free_pose = make_pose(R_FACE_ON, np.array([0.0, 0.0, 0.58]))
    assert check_collisions(free_pose[None], [0.03], np.zeros((0, 3), np.float32), plane).free[0]
    deep = make_pose(R_FACE_ON, np.array([0.0, 0.0, 0.61]))  # fingertips 1.73 cm into the table
    assert not check_collisions(deep[None], [0.03], np.zeros((0, 3), np.float32), plane, max_backoff=0.0).free[0]
    cl = check_collisions(deep[None], [0.03], np.zeros((0, 3), np.float32), plane, max_backoff=0.03)
    assert cl.free[0] and cl.counts["cl_backed_off"] == 1
    assert np.allclose(cl.poses[0, :3, :3], deep[:3, :3])  # moved along its approach, not turned
    moved = deep[2, 3] - cl.poses[0, 2, 3]
    assert abs(moved - 0.0173) < 1e-4 and np.allclose(cl.poses[0, :2, 3], 0.0)
    # now just touching: boxes 10 um larger would reach into the table, the boxes themselves do not
    assert not boxes_below_plane(cl.poses, [0.03 + 0.02], plane.normal, plane.d).any()
    assert boxes_below_plane(cl.poses, [0.03 + 0.02], plane.normal, plane.d - 1e-5).any()
    side = make_pose(np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]), np.array([0.0, 0.0, 0.63]))  # approach parallel to it
    assert not check_collisions(side[None], [0.03], np.zeros((0, 3), np.float32), plane, max_backoff=0.03).free[0]


def test_table_points_are_left_to_the_plane_test():
    depth = np.full((480, 640), 0.6, np.float32)
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    plane = TablePlane(np.array([0.0, 0.0, -1.0]), 0.6, 1.0, 1)  # the table at z = 0.6, normal to the camera
    assert len(observed_points(depth, K, 1.5, plane)) == 0
    assert len(observed_points(depth, K, 1.5, None)) > 5000


def test_decode_drops_colliding_grasps_and_counts_them(scene_frame):
    f = scene_frame
    raw = encoded_labels(f)
    base = DecodeParams(depth_refine="surface", max_reproj=0)
    off = decode(raw, f, base.with_(collision=False))
    on = decode(raw, f, base.with_(collision=True))
    assert "cl_surface" not in off.counts and set(RULE_KEYS) <= set(on.counts)
    removed = on.counts["cl_table"] + on.counts["cl_surface"]
    assert len(on) == len(off) - removed
    kept = {tuple(np.round(p[:3, 3], 6)) for p in on.poses}
    assert kept <= {tuple(np.round(p[:3, 3], 6)) for p in off.poses}


def test_pregrasp_check_drops_a_hand_that_meets_the_table_where_its_approach_starts():
    """An approach pointing 30 deg up, just above the table: the hand clears it at the grasp but, backed off 5 cm to
    where the approach starts, its palm is below the table (the trial's collision_pregrasp). A top-down grasp at
    the same point clears both; a point in the pregrasp hand's palm rules that one out too."""
    table = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, 1.0, 1000)  # z up, the table at z = 0 (a world-like frame)
    up = np.radians(30.0)
    approach = np.array([np.cos(up), 0.0, np.sin(up)])  # +x and 30 deg up
    closing = np.array([0.0, 1.0, 0.0])
    tilted = make_pose(np.stack([approach, np.cross(closing, approach), closing], 1), [0.0, 0.0, 0.10])
    down = make_pose(np.stack([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], 1), [0.0, 0.0, 0.10])
    poses, widths, none = np.stack([tilted, down]), np.array([0.03, 0.03]), np.zeros((0, 3), np.float32)
    assert check_collisions(poses, widths, none, table, max_backoff=0.0).free.all()  # both clear at the grasp
    assert pregrasp_clear(poses, widths, none, table, 0.05).tolist() == [False, True]
    assert pregrasp_clear(poses, widths, none, table, 0.0).all()
    palm = (down[:3, 3] - 0.05 * down[:3, 0] + down[:3, :3] @ collision_box_arrays([0.05])[0][0, 2]).astype(np.float32)
    assert not pregrasp_clear(down[None], widths[:1], palm[None], table, 0.05)[0]
    assert check_collisions(down[None], widths[:1], palm[None], table, max_backoff=0.0).free[0]  # not at the grasp


def test_decode_counts_the_pregrasp_check_and_reads_a_finer_surface_grid(scene_frame):
    f = scene_frame
    raw = encoded_labels(f)
    base = DecodeParams(depth_refine="surface", max_reproj=0)
    plain = decode(raw, f, base)
    checked = decode(raw, f, base.with_(pregrasp_check=0.05))
    assert PREGRASP_KEY not in plain.counts and PREGRASP_KEY in checked.counts
    assert len(checked) == len(plain) - checked.counts[PREGRASP_KEY]
    fine = decode(raw, f, base.with_(surface_points=24000))  # labels are collision-free: a finer grid keeps them
    assert len(fine) >= 0.9 * len(plain) > 0
    assert len(observed_points(f.depth, f.K, 1.5, None, 24000)) > 3 * len(observed_points(f.depth, f.K, 1.5, None))


def test_hold_fine_sees_a_rod_thinner_than_the_hold_grids_spacing():
    """hold reads every 5th pixel, hold-fine every 2nd (the nineteenth pass): a 3-pixel rod between hold's grid columns
    (its fingertips clipped box edges so) is in a finger to hold-fine only."""
    from kgn_viz.conventions import FINGER_CLEARANCE
    from kgn_viz.types import DECODE_PRESETS

    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    depth = np.zeros((480, 640), np.float32)
    depth[:, 303:306] = 0.6  # hold's grid reads columns 2, 7, ..., 302, 307; hold-fine's 1, 3, ..., 303, 305
    rod_x = (304 - K[0, 2]) * 0.6 / K[0, 0]
    width = 0.04
    (_, T_finger), _, _ = collision_boxes(width + 2 * FINGER_CLEARANCE)
    # approach along the camera's z, closing axis along its x, the +z finger's middle on the rod
    R = np.array([[0.0, 0, 1], [0, -1, 0], [1, 0, 0]])  # gripper x = camera z, gripper z = camera x
    pose = make_pose(R, np.array([rod_x - T_finger[2, 3], 0.0, 0.6 - T_finger[0, 3]]))
    seen = {}
    for name in ("hold", "hold-fine"):
        pts = observed_points(depth, K, 1.5, None, DECODE_PRESETS[name]["surface_points"])
        seen[name] = check_collisions(pose[None], [width], pts, None, margin=-0.003).free[0]
    assert seen == {"hold": True, "hold-fine": False}


@pytest.mark.parametrize("G, P", [(1, 500), (2, 1), (2, 500), (63, 40), (64, 40), (300, 200)])
def test_grouped_surface_test_hits_what_the_single_product_hits(G, P):
    """The surface test crops points per group of nearby grasps (speed); every grasp's hit must be the one the
    product over all grasps and points gives, with one grasp, one point and group edges included."""
    from kgn_viz.decode.collision import surface_hits, in_hand_boxes, local_axes, points_near

    rng = np.random.default_rng(G * 7 + P)
    q = rng.normal(size=(G, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T  # random rotations from unit quaternions
    R = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                  2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                  2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], 1).reshape(G, 3, 3)
    t = rng.uniform([-0.2, -0.15, 0.4], [0.2, 0.15, 0.6], (G, 3))
    # points around random hands (many near a box face, where a crop too tight would lose a hit), and far ones
    own = rng.integers(0, G, P)
    local = rng.uniform([-0.09, -0.03, -0.08], [0.02, 0.03, 0.08], (P, 3))
    pts = np.einsum("pij,pj->pi", R[own], local) + t[own]
    pts[::5] = rng.uniform([-0.3, -0.25, 0.3], [0.3, 0.25, 0.7], (len(pts[::5]), 3))
    pts = pts.astype(np.float32)
    centers, halves = collision_box_arrays(rng.uniform(0.0, 0.1, G))
    near = points_near(pts, t)
    want = in_hand_boxes(*local_axes(near, R, t), centers, halves).any(axis=1)
    got = surface_hits(R, t, centers, halves, pts)
    assert np.array_equal(got, want)
    assert 0 < want.sum() < G or G <= 2 or P <= 2  # the case tests something: some hands hit, some do not


def test_stays_inside_holds_a_point_only_if_every_back_off_up_to_the_sweep_keeps_it_in_a_box():
    """The back-off search skips the steps a surface point rules out (collision.stays_inside): backing off by s moves
    a point from gripper x to x + s, so a point is inside for every s in [0, sweep] only if x + sweep is too."""
    from kgn_viz.decode.collision import STAYS_SLACK, in_hand_boxes, stays_inside

    centers, halves = collision_box_arrays([0.04])
    c, h = centers[0, 0], halves[0, 0]  # the +z finger box
    tip = c[0] + h[0]  # its far face along the approach
    xs = np.array([tip - 0.010, tip - 0.004, c[0] - h[0] + 1e-4], np.float32)  # 1 cm and 4 mm short of the tip; rear
    x = xs[None]
    ay = np.zeros_like(x)
    az = np.full_like(x, c[2])
    assert in_hand_boxes(x, ay, az, centers, halves).all()  # all three inside at the grasp itself
    got = stays_inside(x, ay, az, centers, halves, np.array([0.006]))[0]
    assert got.tolist() == [True, False, True]  # 4 mm from the tip leaves the box within 6 mm; the others stay
    assert not stays_inside(x, ay, az, centers, halves, np.array([0.0101]))[0, 0]
    assert stays_inside(x, ay, az, centers, halves, np.array([0.010 - 2 * STAYS_SLACK]))[0, 0]
