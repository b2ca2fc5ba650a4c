"""pybullet scenes: projection from K, planar depth, segmentation, collision-filtered ground truth."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from kgn_viz.synth import cameras as synth_cameras
from kgn_viz.synth import scene as S
from kgn_viz.conventions import FINGER_CLEARANCE, invert_pose, make_pose, pixels_to_points, transform_points
from kgn_viz.gripper import collision_boxes
from kgn_viz.synth.grasp_families import TEST_DENSITY, TRAIN_DENSITY, grasp_families
from kgn_viz.synth.shapes import SHAPES, ShapeParams, make_mesh, signed_distance, surface_distance
from kgn_viz.trials.world import TrialWorld

# Small images keep the tests fast; an off-center principal point on purpose.
W, H = 200, 150
K_OFF = np.array([[190.0, 0.0, 118.3], [0.0, 195.0, 61.7], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def single_scenes():
    """One settled scene per shape (small images), with test-density ground truth."""
    out = []
    for i, kind in enumerate(SHAPES):
        rng = S.scene_rng(123, i)
        desc, world = S.build_scene(rng, "single", name=f"s{i}", n_views=3, K=K_OFF, size=(W, H), shapes=[kind])
        frames = S.render_views(desc, world, TEST_DENSITY)
        out.append((desc, frames))
    return out


@pytest.fixture(scope="module")
def multi_scene():
    desc, frames = S.generate_scene(7, 3, "multi", TRAIN_DENSITY, n_views=2, K=K_OFF, size=(W, H))
    return desc, frames


def _obj_points(frame, desc, cam, obj):
    v, u = np.nonzero(frame.seg == obj)
    z = frame.depth[v, u]
    pts = pixels_to_points(np.stack([u, v], -1), z, frame.K)
    T_obj_cam = invert_pose(desc.objects[obj].pose) @ cam.T_world_cam
    return transform_points(T_obj_cam, pts[None])[0]


def test_known_point_projects_to_its_rendered_pixel_with_off_center_principal_point():
    """A thin square parallel to the image plane: its rendered centroid is its projected center."""
    square = ShapeParams("cuboid", {"x": 0.03, "y": 0.03, "z": 0.0005})
    desc = S.SceneDesc("p", "single", [S.ObjectDesc(square, np.eye(4))], [])
    cam = synth_cameras.CameraSpec(synth_cameras.look_at_pose(0.45, np.radians(90), 0.4), K_OFF, W, H)
    rng = np.random.default_rng(0)
    errs = []
    for _ in range(6):
        X = np.r_[rng.uniform(-0.06, 0.06, 2), rng.uniform(0.0, 0.08)]
        desc.objects[0].pose = make_pose(np.eye(3), X)
        world = S.load_world(desc)
        _, depth, seg = world.render(cam)
        v, u = np.nonzero(seg == 0)
        assert len(u) > 50 and u.min() > 0 and v.min() > 0 and u.max() < W - 1 and v.max() < H - 1
        top = transform_points(invert_pose(cam.T_world_cam), np.array([X + [0, 0, 0.00025]]))[0]
        uv = K_OFF[:2, :2] @ (top[:2] / top[2]) + K_OFF[:2, 2]
        errs.append(np.abs([u.mean() - uv[0], v.mean() - uv[1]]))
        # And the rendered depth there is the point's z.
        assert abs(depth[int(round(uv[1])), int(round(uv[0]))] - top[2]) < 1e-3
    assert np.max(errs) < 1.0, np.round(errs, 2)


def test_depth_back_projects_onto_the_object_surface(single_scenes):
    for desc, frames in single_scenes:
        shape = desc.objects[0].shape
        for f, cam in zip(frames, desc.cameras):
            assert (f.seg == 0).sum() > 20, f"{shape.kind} not visible"
            pts = _obj_points(f, desc, cam, 0)
            err = surface_distance(shape, pts)
            assert err.max() < 0.003, f"{shape.kind}: {err.max() * 1000:.2f} mm"


def test_table_pixels_back_project_to_the_table_plane(single_scenes):
    desc, frames = single_scenes[0]
    f, cam = frames[0], desc.cameras[0]
    v, u = np.nonzero((f.seg == -1) & (f.depth > 0))
    z = f.depth[v, u]
    pts = pixels_to_points(np.stack([u, v], -1), z, f.K)
    world = transform_points(cam.T_world_cam, pts[None])[0]
    assert np.abs(world[:, 2]).max() < 0.002


def test_objects_settle_on_the_table_near_the_center(single_scenes):
    for desc, _ in single_scenes:
        o = desc.objects[0]
        m = make_mesh(o.shape)
        v = transform_points(o.pose, m.vertices[None])[0]
        assert abs(v[:, 2].min()) < 1e-6  # resting exactly on z = 0
        assert np.linalg.norm(o.pose[:2, 3]) < 0.1
        assert np.allclose(o.pose[:3, :3] @ o.pose[:3, :3].T, np.eye(3), atol=1e-6)
    # The cuboid lies flat on a face, the bowl opens upwards.
    kinds = {d.objects[0].shape.kind: d.objects[0].pose for d, _ in single_scenes}
    assert np.abs(kinds["cuboid"][2, :3]).max() > np.cos(np.radians(1))
    assert kinds["semi_sphere"][2, 2] > np.cos(np.radians(10))


def _check_gt_geometry(desc, frame, cam):
    gt = frame.gt
    assert len(gt) > 0
    T_world = cam.T_world_cam @ gt.poses
    for obj, o in enumerate(desc.objects):
        sel = gt.object_ids == obj
        if not sel.any():
            continue
        hull = ConvexHull(make_mesh(o.shape).vertices)
        c_obj = transform_points(invert_pose(o.pose), T_world[sel, :3, 3][None])[0]
        out = (hull.equations[:, :3] @ c_obj.T + hull.equations[:, 3:]).max(axis=0)
        assert out.max() <= 0.01, f"{o.shape.kind}: center {out.max():.4f} m outside its hull"
    # No collision box reaches below the table top (checked from the corners, independently).
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
    for Tw, w in zip(T_world, gt.widths):
        for half, Tb in collision_boxes(w):
            corners = transform_points(Tw @ Tb, (signs * half)[None])[0]
            assert corners[:, 2].min() >= -1e-9
    # Every kept center projects inside the image, in front of the camera.
    c = gt.poses[:, :3, 3]
    assert np.all(c[:, 2] > 0)
    uv = (c[:, :2] / c[:, 2:]) * np.diag(frame.K)[:2] + frame.K[:2, 2]
    assert np.all((uv > -0.5) & (uv < np.array([W, H]) - 0.5))


def test_ground_truth_centers_in_hull_and_clear_of_the_table(single_scenes):
    for desc, frames in single_scenes:
        for f, cam in zip(frames, desc.cameras):
            _check_gt_geometry(desc, f, cam)


def test_multi_object_scene_gt_avoids_other_objects(multi_scene):
    desc, frames = multi_scene
    assert sorted(desc.object_types) == sorted(SHAPES)
    # Placement without overlap: bounding footprints of settled objects do not interpenetrate.
    for i, a in enumerate(desc.objects):
        va = transform_points(a.pose, make_mesh(a.shape).vertices[None])[0]
        for j, b in enumerate(desc.objects):
            if i != j:
                inside = signed_distance(b.shape, transform_points(invert_pose(b.pose), va[None])[0])
                assert inside.min() > -0.003, f"{a.shape.kind} penetrates {b.shape.kind}"
    f, cam = frames[0], desc.cameras[0]
    _check_gt_geometry(desc, f, cam)
    assert len(np.unique(f.gt.object_ids)) >= 4
    # Points sampled inside each kept grasp's collision boxes are outside every other object.
    g = np.linspace(-1, 1, 4)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    T_world = cam.T_world_cam @ f.gt.poses
    for Tw, w, obj in zip(T_world, f.gt.widths, f.gt.object_ids):
        for half, Tb in collision_boxes(w):
            pw = transform_points(Tw @ Tb, (grid * half)[None])[0]
            for j, o in enumerate(desc.objects):
                if j != obj:
                    sd = signed_distance(o.shape, transform_points(invert_pose(o.pose), pw[None])[0])
                    assert sd.min() > -1e-3, f"grasp on {desc.objects[obj].shape.kind} hits {o.shape.kind}"
    # Segmentation: every object id in the image is a scene object; background is -1.
    ids = np.unique(f.seg)
    assert set(ids.tolist()) <= set(range(-1, len(desc.objects)))


def test_collision_filter_removes_grasps_into_a_neighbour():
    """A cube right next to a tall box: grasps whose fingers would enter the box are removed."""
    cube = ShapeParams("cuboid", {"x": 0.05, "y": 0.05, "z": 0.05})
    wall = ShapeParams("cuboid", {"x": 0.02, "y": 0.2, "z": 0.1})
    desc = S.SceneDesc(
        "c", "multi",
        [S.ObjectDesc(cube, make_pose(np.eye(3), [0, 0, 0.025])), S.ObjectDesc(wall, make_pose(np.eye(3), [0.04, 0, 0.05]))],
        [],
    )
    alone = S.world_grasps(S.SceneDesc("a", "single", desc.objects[:1], []), (3, 1))[0]
    both = S.world_grasps(desc, (3, 1))[0]
    assert 0 < len(both) < len(alone)
    # The removed ones are exactly those with a finger box overlapping the wall's volume.
    x_finger_max = []
    for T, w in zip(both.poses, both.widths):
        for half, Tb in collision_boxes(w)[:2]:
            c = (T @ Tb)[:3, 3]
            ext = np.abs((T @ Tb)[:3, :3]) @ half
            x_finger_max.append(c[0] + ext[0])
    assert max(x_finger_max) <= 0.03 + 1e-6


def test_hollow_objects_use_concave_collision():
    """A gripper finger inside a tube's hole is not a collision; one in its wall is."""
    tube = ShapeParams("cylinder", {"r_in": 0.06, "r_out": 0.069, "h": 0.03})
    small = ShapeParams("sphere", {"r": 0.02})

    def top_grasps(x):
        desc = S.SceneDesc(
            "h", "multi",
            [S.ObjectDesc(small, make_pose(np.eye(3), [x, 0, 0.02])), S.ObjectDesc(tube, make_pose(np.eye(3), [0, 0, 0.015]))],
            [],
        )
        g = S.world_grasps(desc, (1, 6))[0]
        return g.subset(g.family == g.family_names.index("top"))

    # Sphere centred in the hole: fingers, opened as executed (3-4.4 cm off its center), stay in the 6 cm hole.
    assert len(top_grasps(0.0)) == 6
    # Off-center: fingers closing along x reach into the wall and are removed, others stay.
    g = top_grasps(0.025)
    assert 0 < len(g) < 6
    assert np.all(np.abs(g.poses[:, 0, 2]) < 0.9)  # no survivor closes along x


def test_camera_poses_look_at_the_table_center_without_roll():
    rng = np.random.default_rng(5)
    for cam in synth_cameras.sample_cameras(rng, 20):
        T = cam.T_world_cam
        c, f, r = T[:3, 3], T[:3, 2], T[:3, 0]
        assert 0.6 - 1e-9 <= np.linalg.norm(c) <= 1.0 + 1e-9
        el = np.degrees(np.arcsin(c[2] / np.linalg.norm(c)))
        assert 30 - 1e-6 <= el <= 90 + 1e-6
        assert np.allclose(f, -c / np.linalg.norm(c))
        assert abs(r[2]) < 1e-12  # image x axis horizontal: no roll
        assert T[2, 1] <= 1e-12  # image y (down) points downwards in the world
    # Straight above is well defined too.
    T = synth_cameras.look_at_pose(0.8, np.pi / 2, 1.0)
    assert np.allclose(T[:3, 2], [0, 0, -1]) and np.isclose(np.linalg.det(T[:3, :3]), 1.0)


def test_linearize_depth():
    n, f = synth_cameras.NEAR, synth_cameras.FAR
    for z in (0.3, 0.7, 1.5):
        d = (1 / n - 1 / z) / (1 / n - 1 / f)  # OpenGL depth buffer value of planar depth z
        assert np.isclose(synth_cameras.linearize_depth(np.array([d]))[0], z, rtol=1e-5)
    assert synth_cameras.linearize_depth(np.array([1.0]))[0] == 0.0


def test_same_seed_same_scene_after_other_scenes():
    a_desc, a = S.generate_scene(11, 2, "single", n_views=2, K=K_OFF, size=(W, H))
    S.generate_scene(11, 5, "multi", n_views=1, K=K_OFF, size=(W, H))  # disturb the client
    b_desc, b = S.generate_scene(11, 2, "single", n_views=2, K=K_OFF, size=(W, H))
    assert a_desc.to_json() == b_desc.to_json()
    for fa, fb in zip(a, b):
        assert np.array_equal(fa.rgb, fb.rgb) and np.array_equal(fa.depth, fb.depth) and np.array_equal(fa.seg, fb.seg)
        assert np.array_equal(fa.gt.poses, fb.gt.poses) and np.array_equal(fa.gt.widths, fb.gt.widths)
    c_desc, _ = S.generate_scene(12, 2, "single", n_views=1, K=K_OFF, size=(W, H))
    assert c_desc.to_json() != a_desc.to_json()


def test_scene_json_rebuilds_ground_truth_at_any_density(single_scenes, tmp_path):
    desc, frames = single_scenes[1]  # tube: rim and side families
    desc.save(tmp_path / "scene.json")
    back = S.SceneDesc.load(tmp_path / "scene.json")
    gt = S.scene_ground_truth(back, 0, TEST_DENSITY)
    assert np.allclose(gt.poses, frames[0].gt.poses) and np.allclose(gt.widths, frames[0].gt.widths)
    sparse = S.scene_ground_truth(back, 0, TRAIN_DENSITY)
    assert 0 < len(sparse) < len(gt)
    assert gt.object_types == [desc.objects[0].shape.kind]


def test_labels_clear_the_table_with_the_hand_opened_as_executed():
    """A tube lying on its side (docs/eval/holds_fifth_rule.txt): tilted side grasps through its axis clear the
    table at their own width, but the hand opens each finger FINGER_CLEARANCE wider before it approaches, and
    then the lower finger is in the table. Such grasps are not labels; the pybullet trial of one collides,
    while a kept side grasp holds."""
    tube = ShapeParams("cylinder", {"r_in": 0.033, "r_out": 0.033 * 1.15, "h": 0.075})
    lying = make_pose(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), [0, 0, 0.033 * 1.15])
    desc = S.SceneDesc("lying", "single", [S.ObjectDesc(tube, lying)], [])
    every = grasp_families(tube, *TEST_DENSITY).transformed(lying)
    at_width = ~S.table_collision(every.poses, every.widths)
    opened = ~S.table_collision(every.poses, every.widths + 2 * FINGER_CLEARANCE)
    removed = every.subset(at_width & ~opened)
    assert len(removed) > 0 and np.all(removed.family == removed.family_names.index("side"))
    labels = S.world_grasps(desc, TEST_DENSITY)[0]
    assert len(labels) == int(opened.sum())
    assert not S.table_collision(labels.poses, labels.widths + 2 * FINGER_CLEARANCE).any()
    side = labels.subset(labels.family == labels.family_names.index("side"))
    with TrialWorld(desc) as world:
        assert world.run(removed.poses[len(removed) // 2], float(removed.widths[len(removed) // 2])).outcome \
            == "collision_approach"
        assert world.run(side.poses[len(side) // 2], float(side.widths[len(side) // 2])).outcome == "success"
