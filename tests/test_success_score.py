"""The learned success score (kgn_viz.decode.score): it ranks grasps that hold in the pybullet trial above ones
that collide, and decode can threshold and rank by it."""

import json

import numpy as np
import pytest

from kgn_viz.decode.collision import observed_points
from kgn_viz.decode.pipeline import SUCCESS_KEY, decode, encoded_labels, frame_geometry
from kgn_viz.decode.score import (
    FEATURES, SCORE_FILE, SCORE_FILES, grasp_features, load_model, shipped_model, success_scores,
)
from kgn_viz.decode.workspace import fit_table_plane
from kgn_viz.synth.scene import generate_scene
from kgn_viz.trials.world import TrialWorld
from kgn_viz.types import DecodeParams, ParamError


@pytest.fixture(scope="module")
def scene():
    desc, frames = generate_scene(seed=4, index=0, mode="single", density=(5, 11), n_views=1)  # not a training seed
    return desc, frames[0]


@pytest.mark.parametrize("name", ["base", "far-tip"])
def test_shipped_score_ranks_a_successful_grasp_above_a_colliding_one(scene, name):
    """Ground-truth grasps that hold in the trial, and the same grasps pushed 3 cm along their approach into the
    object (the trial says they collide): the score puts every holding grasp above its pushed twin."""
    desc, f = scene
    plane = fit_table_plane(f.depth, f.K, 1.5)
    points = observed_points(f.depth, f.K, 1.5, plane)
    good, bad, widths = [], [], []
    with TrialWorld(desc) as world:
        for i in np.linspace(0, len(f.gt.poses) - 1, 12).round().astype(int):
            pose, w = f.gt.poses[i], float(f.gt.widths[i])
            pushed = pose.copy()
            pushed[:3, 3] += 0.03 * pose[:3, 0]
            if world.run(f.camera_pose @ pose, w).outcome != "success":
                continue
            if not world.run(f.camera_pose @ pushed, w).outcome.startswith("collision"):
                continue
            good.append(pose)
            bad.append(pushed)
            widths.append(w)
    assert len(good) >= 3, "the scene should give a few holding grasps whose pushed twins collide"
    n = len(good)
    poses = np.concatenate([good, bad])
    widths = np.array(widths * 2)
    s = success_scores(poses, widths, np.full(2 * n, 0.5), np.full(2 * n, 0.5), f.depth, f.K, plane, points,
                       model=shipped_model(name))
    assert np.all((s >= 0) & (s <= 1))
    assert np.all(s[:n] > s[n:]), (s[:n], s[n:])


def test_decode_thresholds_and_ranks_by_the_score(scene):
    _, f = scene
    raw = encoded_labels(f)
    base = DecodeParams(depth_refine="surface", max_reproj=0, rank="score")
    plain = decode(raw, f, base)
    assert plain.success is None and SUCCESS_KEY not in plain.counts  # not computed when nothing reads it
    shown = decode(raw, f, base.with_(success_score=True))
    assert shown.success is not None and len(shown) == len(plain)
    assert np.all(np.diff(shown.scores) <= 1e-12)  # ranked by the network's score
    ranked = decode(raw, f, base.with_(rank="success"))
    assert np.all(np.diff(ranked.success) <= 1e-12) and not np.array_equal(ranked.success, shown.success)
    # the default ranks by the success score and keeps every grasp: the same set, another order
    default = decode(raw, f, DecodeParams(depth_refine="surface", max_reproj=0))
    assert DecodeParams().rank == "success" and SUCCESS_KEY not in default.counts
    np.testing.assert_allclose(default.success, ranked.success)
    assert sorted(map(tuple, default.poses[:, :3, 3].round(9))) == sorted(map(tuple, plain.poses[:, :3, 3].round(9)))
    cut = float(np.median(shown.success))
    kept = decode(raw, f, base.with_(min_success=cut))
    assert len(kept) == int((shown.success >= cut).sum())
    assert kept.counts[SUCCESS_KEY] == len(plain) - len(kept) and np.all(kept.success >= cut)
    feats = grasp_features(plain.poses, plain.widths, plain.scores, plain.reproj_errors, f.depth, f.K, plain.plane,
                           frame_geometry(f, base).points)
    assert feats.shape == (len(plain), len(FEATURES)) and np.isfinite(feats).all()


def test_decode_uses_a_candidate_score_model_when_given_one(scene, tmp_path):
    """A candidate score (holds_sweep --score-model) reaches the decode without touching the shipped one: the
    shipped model with its output bias pushed far down scores every grasp near 0, so a threshold drops them all."""
    _, f = scene
    raw = encoded_labels(f)
    params = DecodeParams(depth_refine="surface", max_reproj=0, success_score=True)
    spec = json.loads(SCORE_FILE.read_text())
    spec["layers"][-1]["b"] = [b - 50.0 for b in spec["layers"][-1]["b"]]
    (tmp_path / "low.json").write_text(json.dumps(spec))
    low = load_model(tmp_path / "low.json")
    shipped = decode(raw, f, params)
    lowered = decode(raw, f, params, score_model=low)
    assert len(lowered) == len(shipped) and np.all(lowered.success < 1e-6) and np.median(shipped.success) > 0.01
    assert len(decode(raw, f, params.with_(min_success=0.5), score_model=low)) == 0
    assert np.allclose(decode(raw, f, params).success, shipped.success)  # the shipped model is untouched


def test_bad_model_file_and_bad_threshold_name_the_problem(tmp_path):
    bad = tmp_path / "score.json"
    bad.write_text(json.dumps({"features": ["x"], "mean": [0], "std": [1], "layers": []}))
    with pytest.raises(ValueError, match="features"):
        load_model(bad)
    with pytest.raises(ValueError, match="cannot load"):
        load_model(tmp_path / "missing.json")
    with pytest.raises(ParamError, match="min_success"):
        DecodeParams(min_success=1.5)
    assert SCORE_FILE.stat().st_size < 50_000  # a small shipped file


def _top_down_grasp(y: float) -> np.ndarray:
    """A camera-frame grasp approaching along +z (the camera's view), closing along x, centred at (0, y, 0.5)."""
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([[0, 0, 1], [0, -1, 0], [1, 0, 0]])  # approach, the fingers' depth, closing
    pose[:3, 3] = [0.0, y, 0.5]
    return pose


def test_side_and_pad_features_see_a_stick_held_near_its_end_and_a_grasp_backed_off_its_top():
    """A stick 12 cm long along camera y (its observed top at z = 0.49, 1 cm above the grasp point): a grasp at
    its middle sees it run 6 cm on both sides of the fingers; one 1 cm from its end sees 1 cm on the nearer side and
    8 cm (as far as the features read) on the other; backing a grasp off 1.5 cm along its approach shortens how far
    the stick reaches up the pads by as much."""
    from kgn_viz.decode.score import _point_features
    from kgn_viz.gripper import collision_box_arrays

    ys = np.arange(-0.06, 0.0601, 0.002)
    xs = np.arange(-0.01, 0.0101, 0.002)
    stick = np.array([[x, y, 0.49] for x in xs for y in ys], np.float32)
    poses = np.stack([_top_down_grasp(0.0), _top_down_grasp(0.05), _top_down_grasp(0.0)])
    poses[2, :3, 3] -= 0.015 * poses[2, :3, 0]  # backed off along its approach
    f = _point_features(poses[:, :3, :3], poses[:, :3, 3], np.full(3, 0.04), stick, 0.01, collision_box_arrays)
    assert f["side_min"][0] == pytest.approx(0.06, abs=0.003) and f["side_min"][1] == pytest.approx(0.01, abs=0.003)
    assert f["side_span"][0] == pytest.approx(0.12, abs=0.005) and f["side_span"][1] == pytest.approx(0.09, abs=0.005)  # read to 8 cm each side
    assert f["pad_overlap"][2] == pytest.approx(f["pad_overlap"][0] - 0.015, abs=1e-4) and f["pad_overlap"][2] > 0


def test_a_score_file_uses_the_features_it_names(tmp_path):
    """A model naming only some of FEATURES (an older score) reads just those columns: the same logistic weights on
    one feature give the same probabilities whatever the other columns hold."""
    spec = {"features": ["score"], "mean": [0.5], "std": [0.1], "layers": [{"W": [[2.0]], "b": [0.0]}]}
    (tmp_path / "one.json").write_text(json.dumps(spec))
    m = load_model(tmp_path / "one.json")
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(5, len(FEATURES)))
    other = rng.normal(size=(5, len(FEATURES)))
    other[:, FEATURES.index("score")] = feats[:, FEATURES.index("score")]
    assert np.allclose(m.predict(feats), m.predict(other))
    z = np.clip((feats[:, FEATURES.index("score")] - 0.5) / 0.1, -6, 6)  # standardised, clipped as the model does
    assert np.allclose(m.predict(feats), 1 / (1 + np.exp(-2.0 * z)))


def test_tip_and_ray_features_read_where_the_fingertips_go():
    """tip_behind: how far the fingertips lie behind the observed depth (a wall 5 cm in front of them reads 5 cm);
    ray_closing: 1 when the closing axis runs along the camera ray, 0 across it (the far finger's side unseen)."""
    from kgn_viz.conventions import DEFAULT_K
    from kgn_viz.gripper import FINGER_TIP_X

    depth = np.full((480, 640), 0.5, np.float32)  # a wall 0.5 m from the camera
    tip_z = 0.55
    along = np.eye(4)  # approach +z (away from the camera), closing axis along camera x: across the ray
    along[:3, :3] = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float).T  # columns: approach, y, closing
    along[:3, 3] = [0.0, 0.0, tip_z - FINGER_TIP_X]
    side = np.eye(4)  # approach along camera x, closing axis along the ray (camera z)
    side[:3, 3] = [0.0, 0.0, 0.6]
    f = grasp_features(np.stack([along, side]), np.array([0.04, 0.04]), np.full(2, 0.5), np.full(2, 0.5), depth,
                       DEFAULT_K, None, None)
    tip, ray = f[:, FEATURES.index("tip_behind")], f[:, FEATURES.index("ray_closing")]
    assert tip[0] == pytest.approx(tip_z - 0.5, abs=1e-3)
    assert ray[0] == pytest.approx(0.0, abs=1e-9) and ray[1] == pytest.approx(1.0, abs=1e-9)
    assert f[0, FEATURES.index("shadow_10cm")] > f[0, FEATURES.index("shadow_2cm")]  # the whole hand 2-10 cm behind


def test_a_decode_scores_with_the_shipped_model_its_settings_name(scene):
    """success_model picks the shipped score file: hold's far-tip score, the base one elsewhere; every name in
    SUCCESS_MODELS has a file, and the two scores differ."""
    from kgn_viz.decode.pipeline import score_grasps
    from kgn_viz.types import SUCCESS_MODELS

    assert set(SCORE_FILES) == set(SUCCESS_MODELS) and all(p.is_file() for p in SCORE_FILES.values())
    _, f = scene
    raw = encoded_labels(f)
    base = DecodeParams(depth_refine="surface", max_reproj=0, success_score=True)
    g = decode(raw, f, base)
    tip = decode(raw, f, base.with_(success_model="far-tip"))
    assert len(g) == len(tip) > 3 and not np.allclose(g.success, tip.success)
    plane = g.plane
    points = observed_points(f.depth, f.K, base.max_range, plane)
    want = success_scores(tip.poses, tip.widths, tip.scores, tip.reproj_errors, f.depth, f.K, plane, points,
                          model=shipped_model("far-tip"))
    assert np.allclose(tip.success, want)
    assert np.allclose(score_grasps(tip, f, base.with_(success_model="far-tip")), tip.success)
    with pytest.raises(ParamError):
        DecodeParams(success_model="other")
