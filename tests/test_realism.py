"""Randomised generator scenes (kgn_viz.synth.realism): determinism, re-rendering, exact labels."""

import numpy as np
import pytest

from kgn_viz.synth import realism as RZ
from kgn_viz.synth import cameras as synth_cameras
from kgn_viz.synth import scene as S
from kgn_viz.conventions import invert_pose
from kgn_viz.synth.grasp_families import TRAIN_DENSITY
from kgn_viz.synth.shapes import make_mesh


@pytest.fixture(scope="module")
def rand_scene():
    return S.generate_scene(21, 4, "single", TRAIN_DENSITY, n_views=3, K=None, size=None, realism=True)


def _same_frames(a, b):
    for fa, fb in zip(a, b):
        assert fa.rgb.shape == fb.rgb.shape
        assert np.array_equal(fa.rgb, fb.rgb) and np.array_equal(fa.depth, fb.depth) and np.array_equal(fa.seg, fb.seg)
        assert np.array_equal(fa.gt.poses, fb.gt.poses) and np.array_equal(fa.gt.widths, fb.gt.widths)


def test_same_seed_same_randomised_scene_after_other_scenes(rand_scene):
    desc, frames = rand_scene
    S.generate_scene(21, 9, "multi", n_views=1, K=None, size=None, realism=True)  # disturb the client
    desc2, frames2 = S.generate_scene(21, 4, "single", TRAIN_DENSITY, n_views=3, K=None, size=None, realism=True)
    assert desc.to_json() == desc2.to_json()
    _same_frames(frames, frames2)
    other, _ = S.generate_scene(22, 4, "single", n_views=1, K=None, size=None, realism=True)
    assert other.meta["realism"] != desc.meta["realism"]


def test_scene_json_re_renders_the_randomised_scene_identically(rand_scene, tmp_path):
    desc, frames = rand_scene
    desc.save(tmp_path / "scene.json")
    back = S.SceneDesc.load(tmp_path / "scene.json")
    world = S.load_world(back)
    _same_frames(frames, S.render_views(back, world, TRAIN_DENSITY))


def test_randomised_views_have_sensor_depth_surroundings_and_exact_labels(rand_scene):
    desc, frames = rand_scene
    rz = S.scene_realism(desc)
    assert len(rz.lights) == len(rz.sensors) == len(frames) == 3 and len(rz.surroundings) >= 2
    obj = desc.objects[0]
    hx, hy = rz.table.half[:2]
    # The object rests on the table (z = 0) and inside its extents.
    v = make_mesh(obj.shape).vertices @ obj.pose[:3, :3].T + obj.pose[:3, 3]
    assert abs(v[:, 2].min()) < 1e-6
    c, s = np.cos(rz.table.yaw), np.sin(rz.table.yaw)
    local = (v[:, :2] - rz.table.center[:2]) @ np.array([[c, -s], [s, c]])
    assert np.all(np.abs(local[:, 0]) < hx) and np.all(np.abs(local[:, 1]) < hy)
    for i, (f, cam) in enumerate(zip(frames, desc.cameras)):
        names = [n for n, *_ in RZ.SENSORS]
        assert rz.sensor_names[i] in names
        _, W, H, fx, _ = RZ.SENSORS[names.index(rz.sensor_names[i])]
        assert f.rgb.shape == (H, W, 3) and abs(f.K[0, 0] / fx - 1) <= 0.04 + 1e-9
        d = np.linalg.norm(cam.T_world_cam[:3, 3])
        assert 0.3 < d < 1.3
        # Sensor depth: some pixels missing, mm-quantised, beyond the max range nothing.
        valid = f.depth > 0
        assert 0.02 < 1 - valid.mean() < 0.9
        mm = f.depth[valid].astype(np.float64) * 1000
        assert np.all(np.abs(mm - np.round(mm)) < 1e-2)
        if rz.sensors[i].max_range is not None:
            assert f.depth.max() <= rz.sensors[i].max_range + 1e-6
        # Labels are the exact closed-form grasps (same as the clean pipeline's).
        gt = S.camera_ground_truth(S.world_grasps(desc, TRAIN_DENSITY), desc.object_types, cam)
        assert np.array_equal(gt.poses, f.gt.poses)
        world_poses = cam.T_world_cam @ f.gt.poses
        assert not S.table_collision(world_poses, f.gt.widths).any()
        # Object pixels back-project near the object (depth noise of a few mm allowed).
        ok = (f.seg == 0) & valid
        if ok.sum() > 50:
            from kgn_viz.conventions import pixels_to_points, transform_points
            from kgn_viz.synth.shapes import surface_distance

            vv, uu = np.nonzero(ok)
            pts = pixels_to_points(np.stack([uu, vv], -1), f.depth[vv, uu], f.K)
            p_obj = transform_points(invert_pose(obj.pose) @ cam.T_world_cam, pts[None])[0]
            assert np.median(surface_distance(obj.shape, p_obj)) < 0.01


def test_table_textures_are_deterministic_images():
    rng = np.random.default_rng(0)
    kinds = set()
    for _ in range(30):
        t = RZ.sample_table_texture(rng)
        img = t.image()
        assert img.shape == (RZ.TEX_SIZE, RZ.TEX_SIZE, 3) and img.dtype == np.uint8
        assert np.array_equal(img, t.image())
        kinds.add(t.kind)
    assert {"noise", "wood", "checked", "plain"} <= kinds


def test_cameras_cover_the_distance_elevation_and_sensor_ranges():
    rng = np.random.default_rng(1)
    cams, names = synth_cameras.sample_cameras_realistic(rng, 300)
    d = np.array([np.linalg.norm(c.T_world_cam[:3, 3]) for c in cams])
    el = np.degrees(np.array([np.arcsin(c.T_world_cam[2, 3] / np.linalg.norm(c.T_world_cam[:3, 3])) for c in cams]))
    assert d.min() < 0.5 and d.max() > 1.1 and el.min() < 35 and el.max() > 85
    assert {n for n, *_ in RZ.SENSORS} == set(names)
    for c in cams:
        assert np.isclose(np.linalg.det(c.T_world_cam[:3, :3]), 1.0)


def test_wide_shape_ranges_keep_finite_grasp_families():
    from kgn_viz.synth.grasp_families import grasp_families
    from kgn_viz.synth.shapes import SHAPES, SIZE_RANGES, sample_shape

    rng = np.random.default_rng(0)
    for kind in SHAPES:
        for _ in range(200):
            g = grasp_families(sample_shape(kind, rng, "wide"), 5, 11)
            assert len(g) > 0 and np.isfinite(g.widths).all() and np.isfinite(g.poses).all()
    assert SIZE_RANGES["wide"]["cuboid"][1] > SIZE_RANGES["default"]["cuboid"][1]
