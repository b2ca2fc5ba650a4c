"""The learned success score (kgn_viz.decode.score): it ranks grasps that hold in the pybullet trial above ones
that collide, and decode can threshold and rank by it."""

import json

import numpy as np
import pytest

from kgn_viz.decode.collision import observed_points
from kgn_viz.decode.pipeline import SUCCESS_KEY, decode, encoded_labels, frame_geometry
from kgn_viz.decode.score import FEATURES, SCORE_FILE, grasp_features, load_model, success_scores
from kgn_viz.decode.workspace import fit_table_plane
from kgn_viz.synth.scene import generate_scene
from kgn_viz.trials.world import TrialWorld
from kgn_viz.types import DecodeParams, ParamError


@pytest.fixture(scope="module")
def scene():
    desc, frames = generate_scene(seed=4, index=0, mode="single", density=(5, 11), n_views=1)  # not a training seed
    return desc, frames[0]


def test_shipped_score_ranks_a_successful_grasp_above_a_colliding_one(scene):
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
    s = success_scores(poses, widths, np.full(2 * n, 0.5), np.full(2 * n, 0.5), f.depth, f.K, plane, points)
    assert np.all((s >= 0) & (s <= 1))
    assert np.all(s[:n] > s[n:]), (s[:n], s[n:])


def test_decode_thresholds_and_ranks_by_the_score(scene):
    _, f = scene
    raw = encoded_labels(f)
    base = DecodeParams(depth_refine="surface", max_reproj=0)
    plain = decode(raw, f, base)
    assert plain.success is None and SUCCESS_KEY not in plain.counts  # off by default
    shown = decode(raw, f, base.with_(success_score=True))
    assert shown.success is not None and len(shown) == len(plain)
    ranked = decode(raw, f, base.with_(rank="success"))
    assert np.all(np.diff(ranked.success) <= 1e-12)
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
