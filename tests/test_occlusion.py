"""Occlusion-aware clearance (kgn_viz.decode.occlusion): the space behind an observed surface is not free."""

import numpy as np

from kgn_viz.decode.collision import observed_points
from kgn_viz.decode.occlusion import REPAIRED_KEY, SHADOW_KEY, clear_grasps, plane_noise, raised, shadow_hits
from kgn_viz.decode.workspace import fit_table_plane

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
TABLE_Z, TOP_Z = 0.8, 0.6  # camera looks straight down at a table 0.8 m away and a box whose top is at 0.6 m


def box_depth() -> np.ndarray:
    """Depth image: the box top (camera x, y within +-0.12 m at 0.6 m) on the table."""
    H, W = 480, 640
    v, u = np.mgrid[0:H, 0:W]
    x, y = (u - K[0, 2]) * TOP_Z / K[0, 0], (v - K[1, 2]) * TOP_Z / K[1, 1]
    d = np.full((H, W), TABLE_Z, np.float32)
    d[(np.abs(x) < 0.12) & (np.abs(y) < 0.12)] = TOP_Z
    return d


def side_grasp(depth_of_origin: float) -> np.ndarray:
    """A grasp approaching along camera +x, closing along camera y, its gripper plane facing the camera."""
    T = np.eye(4)
    T[:3, 0] = [1, 0, 0]  # approach
    T[:3, 1] = [0, 0, -1]  # gripper-plane normal
    T[:3, 2] = [0, 1, 0]  # closing axis
    T[:3, 3] = [0.05, 0.0, depth_of_origin]
    return T


def test_hand_behind_a_box_top_collides_in_front_does_not():
    depth = box_depth()
    w = np.array([0.04])
    inside = side_grasp(0.63)  # 3 cm under the box's top face: inside the box, where the camera cannot see
    front = side_grasp(0.55)  # 5 cm above the top face: seen to be free
    deep = side_grasp(0.75)  # 15 cm under it: beyond the shadow's depth
    assert shadow_hits(inside[None], w, depth, K, shadow_depth=0.05)[0]
    assert not shadow_hits(front[None], w, depth, K, shadow_depth=0.05)[0]
    assert not shadow_hits(deep[None], w, depth, K, shadow_depth=0.05)[0]
    assert not shadow_hits(inside[None], w, depth, K, shadow_depth=0.0)[0]  # off


def test_clear_grasps_drops_the_occluded_hand_only():
    depth = box_depth()
    pts = observed_points(depth, K, 1.5, None)
    poses = np.stack([side_grasp(0.63), side_grasp(0.55)])
    w = np.full(2, 0.04)
    off = clear_grasps(poses, w, pts, depth, K, None, shadow_depth=0.0)
    assert off.free.all()  # no observed point inside either hand: the plain check passes both
    on = clear_grasps(poses, w, pts, depth, K, None, shadow_depth=0.05)
    assert on.free.tolist() == [False, True]
    assert on.counts[SHADOW_KEY] == 1 and on.counts["cl_surface"] == 0


def test_noise_margin_raises_the_table_and_backs_off():
    rng = np.random.default_rng(0)
    depth = np.full((480, 640), TABLE_Z, np.float32)
    noisy = depth + rng.normal(0, 0.003, depth.shape).astype(np.float32)
    plane = fit_table_plane(noisy, K)
    sigma = plane_noise(noisy, K, plane, 1.5)
    assert 0.002 < sigma < 0.004  # the table's 3 mm noise, measured
    assert plane_noise(depth, K, fit_table_plane(depth, K), 1.5) < 1e-4
    assert raised(plane, 0.01).height(np.zeros(3)) == plane.height(np.zeros(3)) - 0.01
    # A top-down grasp whose fingertips just touch the table: the noise margin backs it off by 3 sigma.
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = [0, 0, 1], [1, 0, 0], [0, 1, 0]
    T[:3, 3] = [0, 0, TABLE_Z - 0.0073]
    pts = observed_points(noisy, K, 1.5, plane)
    kept = clear_grasps(T[None], np.array([0.03]), pts, noisy, K, plane, table_clearance=3 * sigma)
    assert kept.free[0] and kept.counts["cl_backed_off"] == 1
    assert plane.height(kept.poses[0, :3, 3] + 0.0073 * kept.poses[0, :3, 0]) >= 3 * sigma - 1e-6


def test_decode_clearance_on_a_generated_scene():
    """Off by default's old path is unchanged; on, the shadow removes (and counts) grasps, the width margin opens
    every kept grasp wider, and every kept hand clears what the check demands."""
    from kgn_viz.decode.pipeline import decode, encoded_labels
    from kgn_viz.synth.scene import generate_scene
    from kgn_viz.types import DecodeParams

    _, frames = generate_scene(seed=4, index=0, mode="single", density=(5, 11), n_views=1)  # a sphere
    f = frames[0]
    raw = encoded_labels(f)
    plain = DecodeParams(depth_refine="surface", max_reproj=0, collision_margin=0.004, shadow_depth=0.0, noise_k=0.0,
                         width_margin=0.0)
    old = decode(raw, f, plain)
    assert SHADOW_KEY not in old.counts  # the previous check, untouched
    deep = decode(raw, f, plain.with_(shadow_depth=0.05))
    assert deep.counts[SHADOW_KEY] > 0 and len(deep) == len(old) - deep.counts[SHADOW_KEY]
    wide = decode(raw, f, plain.with_(width_margin=0.01))
    kept = {tuple(np.round(p[:3, 3], 6)): w for p, w in zip(old.poses, old.widths)}
    for p, w in zip(wide.poses, wide.widths):
        k = tuple(np.round(p[:3, 3], 6))
        if k in kept:
            assert abs(w - kept[k] - 0.01) < 1e-9


def small_box_depth(half: float = 0.02) -> np.ndarray:
    """Depth image: a 4 cm box top at TOP_Z on the table (camera straight down)."""
    H, W = 480, 640
    v, u = np.mgrid[0:H, 0:W]
    x, y = (u - K[0, 2]) * TOP_Z / K[0, 0], (v - K[1, 2]) * TOP_Z / K[1, 1]
    d = np.full((H, W), TABLE_Z, np.float32)
    d[(np.abs(x) < half) & (np.abs(y) < half)] = TOP_Z
    return d


def top_down_grasp(depth_of_origin: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = [0, 0, 1], [0, 1, 0], [-1, 0, 0]  # approach down, closing along camera x
    T[:3, 3] = [0.0, 0.0, depth_of_origin]
    return T


def test_width_repair_reopens_a_hand_that_lands_on_the_box():
    """A hand regressed too narrow for the box puts its fingers on the box's top face: dropped without repair;
    with it, the same pose is kept opened wider, never beyond the stroke."""
    depth = small_box_depth()
    pts = observed_points(depth, K, 1.5, None)
    T = top_down_grasp(TOP_Z + 0.01)[None]
    w = np.array([0.012])  # fingers (inner faces 1.6 cm from the center) land on the 2 cm half-width top
    kw = dict(margin=-0.003, shadow_depth=0.02)
    off = clear_grasps(T, w, pts, depth, K, None, **kw)
    assert not off.free[0] and off.counts["cl_surface"] == 1
    on = clear_grasps(T, w, pts, depth, K, None, repair_width=0.03, max_width=0.08, **kw)
    assert on.free[0] and on.counts[REPAIRED_KEY] == 1
    assert np.allclose(on.poses[0], T[0])  # the pose coverage counts is unchanged
    assert 0.012 < on.widths[0] <= 0.042
    narrower = clear_grasps(T, w, pts, depth, K, None, repair_width=on.widths[0] - 0.012 - 0.004, max_width=0.08, **kw)
    assert not narrower.free[0]  # the narrowest opening that clears was chosen
    capped = clear_grasps(T, w, pts, depth, K, None, repair_width=0.03, max_width=0.014, **kw)
    assert not capped.free[0]  # not beyond the hand's stroke


def test_levelling_puts_a_low_closing_axis_into_the_table():
    from kgn_viz.decode.level import level_low_grasps, level_poses
    from kgn_viz.gripper import collision_box_arrays
    from kgn_viz.types import TablePlane

    plane = TablePlane(np.array([0.0, 0.0, -1.0]), TABLE_Z, 1.0, 100)  # camera looks down its normal
    T = top_down_grasp(TABLE_Z - 0.009)
    a = np.deg2rad(10)  # closing axis tilted 10 deg out of the table, about the gripper-plane normal
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    T[:3, :3] = T[:3, :3] @ Ry
    steep = T.copy()
    b = np.deg2rad(30)
    steep[:3, :3] = top_down_grasp(0)[:3, :3] @ np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    poses = np.stack([T, steep])
    out, moved = level_poses(poses, plane, 20.0)
    assert moved.tolist() == [True, False]
    assert abs(out[0, :3, 2] @ plane.normal) < 1e-9  # the closing axis lies in the table plane
    assert np.allclose(out[0, :3, :3].T @ out[0, :3, :3], np.eye(3)) and np.isclose(np.linalg.det(out[0, :3, :3]), 1)
    assert np.allclose(out[0, :3, 3], T[:3, 3]) and np.allclose(out[1], steep)
    assert np.degrees(np.arccos(out[0, :3, 0] @ -plane.normal)) < 1e-6  # and here its approach points straight down
    side = side_grasp(TABLE_Z - 0.02)  # approach along the table, closing axis tilted 10 deg out of it
    c_, s_ = np.cos(a), np.sin(a)
    side[:3, 1], side[:3, 2] = c_ * side[:3, 1] + s_ * side[:3, 2], -s_ * side[:3, 1] + c_ * side[:3, 2]
    out, moved = level_poses(side[None], plane, 20.0)
    assert moved[0] and abs(out[0, :3, 2] @ plane.normal) < 1e-9
    assert np.allclose(out[0, :3, 0], side[:3, 0]) and np.isclose(np.linalg.det(out[0, :3, :3]), 1)  # a roll
    high = T.copy()
    high[:3, 3] = [0, 0, TABLE_Z - 0.1]  # 10 cm above the table: the table does not lift it, it keeps its tilt
    _, low = level_low_grasps(np.stack([T, high]), np.full(2, 0.05), plane, 20.0, collision_box_arrays)
    assert low.tolist() == [True, False]


def test_decode_levels_and_repairs_on_a_generated_scene():
    """Through the decode, on the shipped network's grasps: levelling counts what it rotated, and repair only
    adds grasps (the same poses kept, some opened wider)."""
    from kgn_viz.decode.pipeline import decode
    from kgn_viz.network.predictor import Predictor
    from kgn_viz.synth.scene import generate_scene
    from kgn_viz.types import DecodeParams

    _, frames = generate_scene(seed=0, index=0, mode="single", density=(5, 11), n_views=1)
    f = frames[0]
    raw = Predictor.load().forward(f)
    clear = DecodeParams(collision_margin=-0.003, shadow_depth=0.02, noise_k=3.0, width_margin=0.01)
    base = decode(raw, f, clear)
    levelled = decode(raw, f, clear.with_(level_angle=20.0))
    assert levelled.counts["levelled"] > 0 and "levelled" not in base.counts
    repaired = decode(raw, f, clear.with_(repair_width=0.03))
    assert repaired.counts[REPAIRED_KEY] > 0
    assert len(repaired) == len(base) + repaired.counts[REPAIRED_KEY]
    before = {tuple(np.round(p[:3, 3], 6)): w for p, w in zip(base.poses, base.widths)}
    after = {tuple(np.round(p[:3, 3], 6)): w for p, w in zip(repaired.poses, repaired.widths)}
    assert before.keys() <= after.keys() and all(after[k] == w for k, w in before.items())
    assert sum(after[k] > 0 for k in after.keys() - before.keys()) == repaired.counts[REPAIRED_KEY]


def test_turn_repair_swings_a_finger_off_a_box_corner():
    """A hand beside a box with one finger on its corner: dropped; turned about its approach it clears at the
    smallest turn that does, with its center and approach where they were."""
    from kgn_viz.decode.occlusion import TURNED_KEY

    depth = small_box_depth()
    pts = observed_points(depth, K, 1.5, None)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = [0, 0, 1], [1, 0, 0], [0, 1, 0]  # down, closing along camera y
    T[:3, 3] = [0.025, 0.035, TOP_Z + 0.01]  # the -y finger over the box's +x +y corner
    w = np.array([0.02])
    kw = dict(margin=-0.003, shadow_depth=0.02)
    assert not clear_grasps(T[None], w, pts, depth, K, None, **kw).free[0]
    on = clear_grasps(T[None], w, pts, depth, K, None, repair_turn=30, **kw)
    assert on.free[0] and on.counts[TURNED_KEY] == 1
    P = on.poses[0]
    assert np.allclose(P[:3, 3], T[:3, 3]) and np.allclose(P[:3, 0], T[:3, 0])
    turn = np.degrees(np.arccos(np.clip(P[:3, 2] @ T[:3, 2], -1, 1)))
    assert abs(turn - 20) < 1e-6  # 10 degrees either way did not clear, 20 did
    assert np.isclose(np.linalg.det(P[:3, :3]), 1)
    assert not clear_grasps(T[None], w, pts, depth, K, None, repair_turn=10, **kw).free[0]


def test_pipeline_table_names_the_repairs():
    """The app's pipeline table says what levelling and the repairs did, beside the rules that remove grasps."""
    from kgn_viz.app.text import collision_rows

    c = {"cl_backed_off": 1, "cl_table": 2, "cl_surface": 3, SHADOW_KEY: 4, REPAIRED_KEY: 5, "cl_turned": 6, "levelled": 7}
    rows = collision_rows(c)
    assert "| collision: kept, opened wider to clear the surface | 5 |" in rows
    assert "| collision: kept, turned about the approach to clear the surface | 6 |" in rows
    assert "| collision: levelled into the table plane | 7 |" in rows
    assert "opened wider" not in collision_rows({k: v for k, v in c.items() if k != REPAIRED_KEY})


def test_surface_backoff_keeps_a_hand_that_dips_into_the_surface_up_to_its_cap():
    """--preset hold's surface back-off: a top-down hand a few mm into the box top backs off along its approach (by
    a BACKOFF_STEPS step) instead of being dropped, and one deeper than max_backoff allows is still dropped."""
    depth = box_depth()
    pts = observed_points(depth, K, 1.5, None)
    w = np.array([0.04])

    def top_down(z: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2] = [0, 0, 1], [1, 0, 0], [0, 1, 0]  # approach down the camera ray
        T[:3, 3] = [0.0, 0.0, z]
        return T

    def kept(z: float, **kw):
        return clear_grasps(top_down(z)[None], w, pts, depth, K, None, **kw)

    zs = np.arange(0.50, TOP_Z, 0.0005)
    z0 = max(z for z in zs if kept(z).free[0])  # the deepest hand the plain check keeps
    shallow, deep = z0 + 0.0025, z0 + 0.012
    assert not kept(shallow).free[0] and not kept(deep).free[0]  # without the back-off both are dropped
    on = kept(shallow, surface_backoff=True, max_backoff=0.006)
    assert on.free[0] and on.counts["cl_backed_off"] == 1
    backed = shallow - on.poses[0, 2, 3]  # how far it moved back up the approach
    assert 0.0025 <= backed <= 0.006 + 1e-9 and on.poses[0, 2, 3] <= z0 + 1e-9
    assert not kept(deep, surface_backoff=True, max_backoff=0.006).free[0]  # 12 mm: more than the cap
    far = kept(deep, surface_backoff=True, max_backoff=0.02)
    assert far.free[0] and 0.012 <= deep - far.poses[0, 2, 3] <= 0.02 + 1e-9


def test_surface_backoff_search_finds_the_first_step_every_step_tried_in_turn_finds():
    """clear_grasps skips the back-off steps a surface point inside the hand all the way rules out (speed); the
    back-off it finds for each hand must be the first BACKOFF_STEPS step at which the surface and shadow tests,
    run step by step, both pass."""
    from kgn_viz.decode.collision import check_collisions
    from kgn_viz.decode.occlusion import BACKOFF_STEPS

    depth = box_depth()
    pts = observed_points(depth, K, 1.5, None, 12000)
    rng = np.random.default_rng(3)
    G = 240
    poses = np.repeat(np.eye(4)[None], G, axis=0)
    for i in range(G):  # top-down hands over the box's edge, up to 3 cm into its top, tilted and turned at random
        a, b = rng.uniform(-0.4, 0.4), rng.uniform(-np.pi, np.pi)
        approach = np.array([np.sin(a), 0.0, np.cos(a)])
        side = np.array([np.cos(a), 0.0, -np.sin(a)])
        y = np.cos(b) * side + np.sin(b) * np.cross(approach, side)
        poses[i, :3, 0], poses[i, :3, 1], poses[i, :3, 2] = approach, y, np.cross(approach, y)
        poses[i, :3, 3] = [rng.uniform(0.08, 0.16), rng.uniform(-0.05, 0.05), rng.uniform(0.575, 0.63)]
    w = rng.uniform(0.01, 0.07, G)
    kw = dict(margin=-0.003, max_backoff=0.02, shadow_depth=0.02)
    got = clear_grasps(poses, w, pts, depth, K, None, surface_backoff=True, **kw)

    def first_step(pose, width):
        for j, extra in enumerate(BACKOFF_STEPS):
            s = extra + (1e-6 if j == 0 else 0.0)
            moved = pose.copy()
            moved[:3, 3] -= s * pose[:3, 0]
            if (check_collisions(moved[None], [width], pts, None, kw["margin"], max_backoff=0.0).free[0]
                    and not shadow_hits(moved[None], [width], depth, K, kw["shadow_depth"], kw["margin"])[0]):
                return s
        return np.nan

    want = np.array([first_step(p, wi) for p, wi in zip(poses, w)])
    shift = np.einsum("gi,gi->g", poses[:, :3, 3] - got.poses[:, :3, 3], poses[:, :3, 0])
    assert np.array_equal(got.free, ~np.isnan(want))
    assert np.allclose(shift[got.free], want[got.free], atol=1e-9)
    steps = np.unique(np.round(want[~np.isnan(want)], 4))
    assert len(steps) >= 4 and (~got.free).sum() >= 20  # the hands clear at several steps, and some at none
