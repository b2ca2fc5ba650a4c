"""pybullet grasp trials (kgn_viz.trials.world): outcomes of known grasps, determinism, scene isolation."""

import numpy as np
import pytest

from kgn_viz.conventions import invert_pose, make_pose
from kgn_viz.synth.grasp_families import grasp_families
from kgn_viz.synth.cameras import CameraSpec, look_at_pose
from kgn_viz.synth.scene import ObjectDesc, SceneDesc
from kgn_viz.synth.shapes import ShapeParams, make_mesh, signed_distance, wall_boxes
from kgn_viz.trials.world import OUTCOMES, TrialParams, TrialWorld, outcome_counts, trial_view

CUBOID = ShapeParams("cuboid", {"x": 0.05, "y": 0.06, "z": 0.07})
TUBE = ShapeParams("cylinder", {"r_in": 0.035, "r_out": 0.035 * 1.15, "h": 0.07})


def _scene(*shapes_xy) -> SceneDesc:
    objects = []
    for shape, xy in shapes_xy:
        zmin = make_mesh(shape).vertices[:, 2].min()
        objects.append(ObjectDesc(shape, make_pose(np.eye(3), np.array([xy[0], xy[1], -zmin]))))
    cam = CameraSpec(look_at_pose(0.8, np.radians(60), 0.3), np.diag([600.0, 600.0, 1.0]) + np.array([[0, 0, 320], [0, 0, 240], [0, 0, 0]]), 640, 480)
    return SceneDesc("test", "single", objects, [cam])


def _family(shape, pose, name):
    g = grasp_families(shape, 3, 4).transformed(pose)
    m = g.family == g.family_names.index(name)
    return g.poses[m], g.widths[m]


@pytest.fixture(scope="module")
def cuboid_world():
    desc = _scene((CUBOID, (0.0, 0.0)))
    with TrialWorld(desc) as w:
        yield desc, w


def test_ground_truth_cuboid_face_grasp_succeeds(cuboid_world):
    desc, w = cuboid_world
    poses, widths = _family(CUBOID, desc.objects[0].pose, "face+z_closex")  # from the top, close along x
    r = w.run(poses[1], widths[1])
    assert r.outcome == "success", r.outcome
    assert r.object_index == 0
    assert abs(r.gap - 0.05) < 0.004  # fingers rest on the 5 cm faces
    # the object went up with the hand (lift 10 cm)
    assert r.object_poses[-1, 0, 2, 3] - desc.objects[0].pose[2, 3] > 0.08
    assert {"pregrasp", "approach", "close", "lift", "hold"} <= set(r.phases)
    assert len(r.times) == len(r.hand_poses) == len(r.finger_gaps) == len(r.object_poses)
    assert np.all(np.diff(r.times) >= 0)


def test_side_face_grasp_lifts_straight_up(cuboid_world):
    desc, w = cuboid_world
    poses, widths = _family(CUBOID, desc.objects[0].pose, "face+x_closey")  # horizontal approach
    r = w.run(poses[1], widths[1])
    assert r.outcome == "success", r.outcome
    d = r.hand_poses[-1, :3, 3] - poses[1][:3, 3]
    assert np.allclose(d, [0, 0, 0.1], atol=0.01)  # world up, not back along the approach


def test_grasp_moved_off_the_object_is_empty(cuboid_world):
    desc, w = cuboid_world
    poses, widths = _family(CUBOID, desc.objects[0].pose, "face+z_closex")
    T = poses[1].copy()
    T[:3, 3] += np.array([0.0, 0.08, 0.0])  # 5 cm beyond the object's 3 cm half side
    r = w.run(T, widths[1])
    assert r.outcome == "empty", r.outcome
    assert r.object_index == -1
    assert r.gap < 0.1 * r.opening


def test_grasp_through_the_table_collides(cuboid_world):
    desc, w = cuboid_world
    poses, widths = _family(CUBOID, desc.objects[0].pose, "face+z_closex")
    T = poses[1].copy()
    T[:3, 3] += np.array([0.15, 0.0, -0.08])  # beside the box, fingertips 4 cm into the table
    r = w.run(T, widths[1])
    assert r.outcome in ("collision_pregrasp", "collision_approach"), r.outcome
    assert r.contact_body == "table"
    # a grasp whose hand starts inside the box
    r = w.run(poses[1] @ make_pose(np.eye(3), np.array([0.07, 0.0, 0.0])), widths[1])  # pregrasp palm in the box
    assert r.outcome == "collision_pregrasp" and r.contact_body == "object 0"


def test_same_grasp_same_outcome_and_trajectory_and_scene_is_restored(cuboid_world):
    desc, w = cuboid_world
    poses, widths = _family(CUBOID, desc.objects[0].pose, "face+z_closex")
    a = w.run(poses[0], widths[0])
    w.run(poses[2], widths[2])  # a trial in between that carries the box away
    b = w.run(poses[0], widths[0])
    assert a.outcome == b.outcome
    # the same motion up to float noise (restoreState brings back Bullet's contact caches too)
    assert np.allclose(a.object_poses, b.object_poses, atol=1e-6) and np.allclose(a.finger_gaps, b.finger_gaps, atol=1e-6)
    with TrialWorld(desc) as fresh:  # a new client gives the same motion
        c = fresh.run(poses[0], widths[0])
    assert c.outcome == a.outcome and np.allclose(a.object_poses, c.object_poses, atol=1e-6)
    # every trial starts from the scene's settled pose
    assert np.array_equal(a.object_poses[0], b.object_poses[0])
    assert np.allclose(b.object_poses[0, 0], desc.objects[0].pose, atol=1e-6)


def test_tube_rim_pinch_puts_a_finger_into_the_hole():
    desc = _scene((TUBE, (0.0, 0.0)))
    poses, widths = _family(TUBE, desc.objects[0].pose, "rim_top")
    with TrialWorld(desc) as w:
        r = w.run(poses[0], widths[0])
    assert r.outcome == "success", r.outcome
    assert r.gap < 0.02  # holding the ~5 mm wall, not the whole 8 cm tube


def test_trial_view_takes_camera_frame_grasps_and_other_objects_block():
    desc = _scene((CUBOID, (0.0, 0.0)), (TUBE, (0.15, 0.0)))
    T_world_cam = desc.cameras[0].T_world_cam
    poses, widths = _family(CUBOID, desc.objects[0].pose, "face+z_closex")
    blocked = poses[1].copy()
    blocked[:3, 3] = desc.objects[1].pose[:3, 3] + np.array([0.0, 0.0, 0.04])  # hand through the tube's wall
    cam = invert_pose(T_world_cam) @ np.stack([poses[1], blocked])
    res = trial_view(desc, cam, [widths[1], widths[1]], T_world_cam)
    assert res[0].outcome == "success"
    assert res[1].outcome in ("collision_pregrasp", "collision_approach") and res[1].contact_body == "object 1"
    assert outcome_counts(res)["success"] == 1 and set(outcome_counts(res)) == set(OUTCOMES)


def test_bad_inputs_name_the_problem(cuboid_world, tmp_path):
    _, w = cuboid_world
    with pytest.raises(ValueError, match="finite 4 x 4"):
        w.run(np.full((4, 4), np.nan), 0.05)
    with pytest.raises(ValueError, match="width"):
        w.run(np.eye(4), -1.0)
    with pytest.raises(ValueError, match="time_step"):
        TrialParams(time_step=0.0)
    with pytest.raises(FileNotFoundError, match="scene.json"):
        trial_view(tmp_path / "view_0.npz", np.eye(4)[None], [0.05], np.eye(4))


def test_physics_by_name_default_is_vgns_and_a_bad_name_is_named(cuboid_world, tmp_path):
    from typer.testing import CliRunner

    from kgn_viz.commands.cli import app
    from kgn_viz.trials import DEFAULT_PHYSICS, PHYSICS

    assert DEFAULT_PHYSICS == "vgn" and TrialParams() == TrialParams.physics("vgn")
    assert (TrialParams().time_step, TrialParams().solver_iterations) == (1 / 240, 150)
    fast = TrialParams.physics("fast", lift_height=0.05)
    assert (fast.time_step, fast.solver_iterations, fast.lift_height) == (1 / 120, 30, 0.05)
    with pytest.raises(ValueError, match="unknown trial physics 'rk4'.*vgn, fast"):
        TrialParams.physics("rk4")
    # the same face grasp holds at both settings (the cheap one is for sweeps, not a different hand)
    desc, _ = cuboid_world
    poses, widths = _family(CUBOID, desc.objects[0].pose, "face+z_closex")
    with TrialWorld(desc, fast) as w:
        assert w.run(poses[1], widths[1]).outcome == "success"
    res = CliRunner().invoke(app, ["eval", "--data", str(tmp_path), "--sim", "--sim-physics", "rk4"])
    assert res.exit_code != 0 and "unknown trial physics 'rk4'" in res.output


@pytest.mark.parametrize("shape", [TUBE, ShapeParams("ring", {"r_in": 0.02, "r_out": 0.023, "h": 0.01}),
                                   ShapeParams("semi_sphere", {"r": 0.06, "r_in": 0.06 / 1.15})], ids=lambda s: s.kind)
@pytest.mark.parametrize("sections", [16, 32])
def test_wall_boxes_fill_the_wall_and_leave_the_hole_free(shape, sections):
    m = make_mesh(shape)
    P = np.random.default_rng(0).uniform(m.bounds[0] - 0.005, m.bounds[1] + 0.005, (50000, 3))
    inside = np.zeros(len(P), bool)
    for half, T in wall_boxes(shape, sections):
        inside |= np.all(np.abs((P - T[:3, 3]) @ T[:3, :3]) <= half, axis=1)
    sd = signed_distance(shape, P)
    wall = shape.dims.get("r_out", shape.dims.get("r")) - shape.dims["r_in"]
    assert inside[sd < -0.25 * wall].all()  # the wall's core is solid
    # outside the wall (the hole included) only the facet sag of the flat boxes reaches out
    # (about r (1 / cos(pi / sections) - 1), plus the bowl's latitude bands: < 1.5 mm here)
    assert not inside[sd > 0.0015].any()
    assert wall_boxes(CUBOID) is None


def test_eval_sim_pools_trials_of_predictions_and_ground_truth(tmp_path):
    """`eval --sim --sim-gt` path: trials per view inside evaluate, pooled per shape, tables printed."""
    from types import SimpleNamespace

    from kgn_viz.app.models import labels_forward
    from kgn_viz.commands.generate import generate_dataset
    from kgn_viz.synth.dataset import list_views
    from kgn_viz.evaluate.views import evaluate, format_table
    from kgn_viz.trials.evaluate import SimJob

    generate_dataset(tmp_path, 1, "single", seed=3, test_fraction=1.0, views=1, progress=False)
    views = list_views(tmp_path, "test")
    res = evaluate(views, SimpleNamespace(forward=labels_forward), progress=False,
                   sim=SimJob(predictions=True, ground_truth=True, max_grasps=3))
    for sim in (res.sim, res.sim_gt):
        o = sim["overall"]
        assert 0 < o["n"] <= 3 and sum(o[k] for k in OUTCOMES) == o["n"]
        assert set(sim["per_type"]) <= set(res.per_type) | {"unassigned"}
    ag = res.sim["agreement"]
    assert sum(ag.values()) == res.sim["overall"]["n"]
    txt = format_table(res)
    assert "Simulated success of the predictions" in txt and "label check" in txt


def test_trial_goes_to_the_rerun_trial_timeline(cuboid_world, tmp_path):
    from rerun.chunk import RrdReader

    from kgn_viz.recording.recorder import Recorder

    desc, w = cuboid_world
    poses, widths = _family(CUBOID, desc.objects[0].pose, "face+z_closex")
    r = w.run(poses[1], widths[1])
    path = tmp_path / "trial.rrd"
    with Recorder(path, source="test") as rec:
        rec.log_trial(r, desc, "grasp #1")
    entities, n_trial_rows = set(), 0
    for ch in RrdReader(path).stream():
        entities.add(ch.entity_path.lstrip("/"))
        if ch.entity_path.lstrip("/") == "world/trial/hand" and "trial" in ch.timeline_names:
            n_trial_rows += ch.to_record_batch().num_rows
    assert {"world/trial/hand", "world/trial/hand/left", "world/trial/object_0", "trial/outcome"} <= entities
    assert n_trial_rows >= len(r.times)  # one hand pose per recorded sample (plus its boxes)


@pytest.mark.parametrize("name", ["robotiq_2f85", "robotiq_2f140"])
def test_trial_timeline_draws_the_chosen_grippers_boxes(name, tmp_path):
    """A trial run with a gripper model is recorded with that model's boxes (read back from the .rrd),
    not the Panda's; the outcome text names the hand."""
    from rerun.chunk import RrdReader

    from kgn_viz.gripper import collision_boxes
    from kgn_viz.io.gripper_models import builtin_gripper
    from kgn_viz.recording.recorder import Recorder

    model = builtin_gripper(name)
    desc = _scene((CUBOID, (0.0, 0.0)))
    poses, widths = _family(CUBOID, desc.objects[0].pose, "face+z_closex")
    with TrialWorld(desc, gripper=model) as w:
        r = w.run(poses[1], widths[1])
    assert r.gripper is model
    path = tmp_path / "trial.rrd"
    with Recorder(path, source="test") as rec:
        rec.log_trial(r, desc, "grasp #1")
    got, text = {}, None
    for ch in RrdReader(path).stream():
        e, rb = ch.entity_path.lstrip("/"), ch.to_record_batch()
        if "Boxes3D:half_sizes" in rb.schema.names:
            got[e] = (np.asarray(rb.column("Boxes3D:centers")[0].values.to_pylist()),
                      np.asarray(rb.column("Boxes3D:half_sizes")[0].values.to_pylist()))
        if e == "trial/outcome":
            text = rb.column("TextDocument:text")[0].values[0].as_py()
    (fh, T_left), _, (ph, T_palm) = model.collision_boxes(r.opening)
    (pfh, _), _, (pph, _) = collision_boxes(r.opening)  # the Panda's
    assert np.allclose(got["world/trial/hand"][0], [T_palm[:3, 3]]) and np.allclose(got["world/trial/hand"][1], [ph])
    for side in ("left", "right"):
        c, h = got[f"world/trial/hand/{side}"]
        assert np.allclose(h, [fh]) and np.allclose(c, [[T_left[0, 3], 0, 0]])
    assert not np.allclose(got["world/trial/hand"][1], [pph]) and not np.allclose(got["world/trial/hand/left"][1], [pfh])
    assert model.label in text


def test_first_grasps_are_tried_and_pooled_apart_from_the_even_spread(tmp_path):
    """SimJob.first: each view's first grasps in their order are tried besides the even spread; the pooled SSR
    reads only the spread, and "first" reports the first grasp per view and the first N."""
    from types import SimpleNamespace

    from kgn_viz.app.models import labels_forward
    from kgn_viz.commands.generate import generate_dataset
    from kgn_viz.evaluate.views import evaluate, format_table
    from kgn_viz.synth.dataset import list_views
    from kgn_viz.trials.evaluate import SimJob, SimViewResult, pool_sim

    # pooling, on outcomes made up so that the spread and the first ones disagree
    a = SimViewResult("s/a", shapes=["cuboid"] * 3, outcomes=["collision_approach", "empty", "success"],
                      ranks=[0, 1, 7], spread=[True, False, True], first=2)
    b = SimViewResult("s/b", shapes=["sphere"] * 2, outcomes=["success", "success"], ranks=[0, 4], spread=[True, True],
                      first=2)
    pooled = pool_sim([a, b])
    assert pooled["overall"]["n"] == 4 and pooled["overall"]["success"] == 3  # the empty rank-1 trial is not spread
    assert pooled["per_type"]["cuboid"]["n"] == 2
    first = pooled["first"]
    assert first["n"] == 2 and first["top1"]["n"] == 2 and first["top1"]["success"] == 1
    assert first["top_n"]["n"] == 3 and first["top_n"]["success"] == 1
    assert "first" not in pool_sim([SimViewResult("s/c", shapes=["x"], outcomes=["success"], ranks=[0], spread=[True])])

    # a real evaluation: the first 5 of a view's label grasps join a spread of 3
    generate_dataset(tmp_path, 1, "single", seed=3, test_fraction=1.0, views=1, progress=False)
    res = evaluate(list_views(tmp_path, "test"), SimpleNamespace(forward=labels_forward), progress=False,
                   sim=SimJob(predictions=True, ground_truth=True, max_grasps=3, first=5))
    assert res.sim["overall"]["n"] == 3
    assert res.sim["first"]["top1"]["n"] == 1 and res.sim["first"]["top_n"]["n"] == 5
    assert "first" not in res.sim_gt and res.sim_gt["overall"]["n"] == 3  # labels have no order
    assert "First grasps in each view's order" in format_table(res)
