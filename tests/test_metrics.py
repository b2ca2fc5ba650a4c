"""GSR / GCR / OSR on hand-built cases with known answers, the twin, and the empty cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kgn_viz.evaluate import metrics
from kgn_viz.conventions import geodesic_angle, make_pose, quat_wxyz_to_matrix, rotation_from_axis_angle, twin
from kgn_viz.types import GroundTruth


def pose(t, axis=(0, 0, 1), deg=0.0, base=None):
    R = rotation_from_axis_angle(np.asarray(axis, float), np.radians(deg))
    if base is not None:
        R = base[:3, :3] @ R
    return make_pose(R, np.asarray(t, float))


def gt_of(poses, oids, types):
    poses = np.asarray(poses).reshape(-1, 4, 4)
    return GroundTruth(poses, np.full(len(poses), 0.05), np.asarray(oids), types)


BASE = pose([0.1, -0.05, 0.7], axis=(1, 2, 3), deg=70.0)


def test_tolerances_are_the_papers():
    assert metrics.TOLERANCES == ((0.01, 20.0), (0.02, 30.0), (0.03, 45.0))


@pytest.mark.parametrize(
    "offset,deg,expect",
    [
        (0.0, 0.0, True),
        (0.0099, 0.0, True),
        (0.0101, 0.0, False),
        (0.0, 19.9, True),
        (0.0, 20.1, False),
        (0.0099, 19.9, True),
        (0.0101, 19.9, False),
    ],
)
def test_translation_and_rotation_thresholds(offset, deg, expect):
    g = BASE.copy()
    p = pose(BASE[:3, 3] + np.array([0.6, 0.0, 0.8]) * offset, axis=(0.3, -1, 0.2), deg=deg, base=BASE)
    m = metrics.match_matrix(p[None], g[None], 0.01, 20.0)
    assert m.shape == (1, 1) and bool(m[0, 0]) is expect
    r = metrics.compute_metrics(p[None], gt_of(g, [0], ["cuboid"]), 0.01, 20.0)
    assert bool(r.pred_matched[0]) is expect
    assert r.nearest_t_err[0] == pytest.approx(offset, abs=1e-9)
    assert r.nearest_r_err_deg[0] == pytest.approx(deg, abs=1e-6)


def test_twin_is_the_same_grasp_but_other_flips_are_not():
    g = BASE[None]
    assert metrics.match_matrix(twin(g), g, 0.01, 20.0)[0, 0]
    # twin plus 15 degrees about the approach axis: 15 degrees from the twin, 165 from g.
    p = twin(g) @ pose([0, 0, 0], axis=(1, 0, 0), deg=15.0)[None]
    assert metrics.match_matrix(p, g, 0.01, 20.0)[0, 0]
    r = metrics.compute_metrics(p, gt_of(g, [0], ["cuboid"]), 0.01, 20.0)
    assert r.nearest_r_err_deg[0] == pytest.approx(15.0, abs=1e-6)
    # 180 degrees about y or z is a different grasp (approach reversed).
    for axis in ((0, 1, 0), (0, 0, 1)):
        q = g @ pose([0, 0, 0], axis=axis, deg=180.0)[None]
        assert not metrics.match_matrix(q, g, 0.03, 45.0)[0, 0]
        r = metrics.compute_metrics(q, gt_of(g, [0], ["cuboid"]), 0.03, 45.0)
        assert r.nearest_r_err_deg[0] == pytest.approx(180.0, abs=1e-4)  # arccos near -1


def test_hand_built_scene_with_known_answers():
    # Object 0 (cuboid): GT 0, 1, 2. Object 1 (ring): GT 3, 4. Object 2 (stick) has no GT.
    gt_poses = np.stack(
        [
            pose([0.00, 0.0, 0.7]),
            pose([0.005, 0.0, 0.7]),  # 5 mm from GT 0
            pose([0.05, 0.0, 0.7]),
            pose([0.20, 0.0, 0.7]),
            pose([0.20, 0.0, 0.7], axis=(0, 0, 1), deg=90.0),
        ]
    )
    gt = gt_of(gt_poses, [0, 0, 0, 1, 1], ["cuboid", "ring", "stick"])
    preds = np.stack(
        [
            pose([-0.004, 0.0, 0.7]),  # matches GT 0 only
            pose([0.0025, 0.0, 0.7]),  # matches GT 0 and GT 1
            pose([0.5, 0.5, 0.7]),  # matches nothing; nearest by distance is GT 4 or 3
            pose([0.215, 0.0, 0.7], axis=(0, 0, 1), deg=80.0),  # 1.5 cm / 10 deg from GT 4
            twin(pose([0.20, 0.0, 0.701]))[None][0],  # twin of GT 3, 1 mm away
        ]
    )
    r = metrics.compute_metrics(preds, gt, 0.01, 20.0)
    assert (r.n_pred, r.n_gt, r.n_objects) == (5, 5, 2)
    assert r.pred_matched.tolist() == [True, True, False, False, True]
    assert r.gt_matched.tolist() == [True, True, False, True, False]
    assert r.gsr == pytest.approx(3 / 5)
    assert r.gcr == pytest.approx(3 / 5)
    assert r.osr == pytest.approx(1.0)
    assert (r.n_pred_matched, r.n_gt_matched, r.n_objects_success) == (3, 3, 2)
    assert r.nearest_gt[0] == 0 and r.nearest_gt[1] in (0, 1) and r.nearest_gt[4] == 3
    assert r.nearest_gt[3] == 4
    assert r.nearest_t_err[3] == pytest.approx(0.015, abs=1e-9)
    assert r.nearest_r_err_deg[3] == pytest.approx(10.0, abs=1e-6)
    assert r.pred_object.tolist()[:2] == [0, 0] and r.pred_object[3] == 1 and r.pred_object[4] == 1

    assert set(r.per_object) == {0, 1}  # the stick has no GT: not in OSR's denominator
    o0, o1 = r.per_object[0], r.per_object[1]
    assert o0["type"] == "cuboid" and o1["type"] == "ring"
    assert (o0["n_gt"], o0["n_gt_matched"], o0["success"]) == (3, 2, True)
    assert (o1["n_gt"], o1["n_gt_matched"], o1["success"]) == (2, 1, True)
    assert o0["gcr"] == pytest.approx(2 / 3) and o1["gcr"] == pytest.approx(1 / 2)
    assert sum(o["n_pred"] for o in r.per_object.values()) == 5
    assert r.per_type["ring"]["osr"] == 1.0 and r.per_type["cuboid"]["n_gt"] == 3

    # At (2 cm, 30 deg) prediction 3 matches GT 4 too: every GT of object 1 is covered.
    r2 = metrics.compute_metrics(preds, gt, 0.02, 30.0)
    assert r2.pred_matched.tolist() == [True, True, False, True, True]
    assert r2.per_object[1]["gcr"] == 1.0
    # Remove the predictions near object 1: OSR halves.
    r3 = metrics.compute_metrics(preds[:3], gt, 0.01, 20.0)
    assert r3.osr == pytest.approx(0.5)
    assert r3.per_object[1]["success"] is False and r3.per_type["ring"]["osr"] == 0.0


def test_empty_cases_are_defined_and_documented():
    gt = gt_of(np.stack([pose([0, 0, 0.7]), pose([0.1, 0, 0.7])]), [0, 1], ["cuboid", "ring"])
    # No predictions: GSR undefined (nan), nothing covered (0).
    r = metrics.compute_metrics(np.zeros((0, 4, 4)), gt, 0.01, 20.0)
    assert math.isnan(r.gsr) and r.gcr == 0.0 and r.osr == 0.0
    assert r.pred_matched.shape == (0,) and r.gt_matched.tolist() == [False, False]
    assert r.nearest_gt.shape == (0,)
    # No ground truth: predictions all fail (GSR 0), coverage undefined (nan).
    preds = np.stack([pose([0, 0, 0.7])])
    empty = gt_of(np.zeros((0, 4, 4)), np.zeros(0, int), [])
    for g in (empty, None):
        r = metrics.compute_metrics(preds, g, 0.01, 20.0)
        assert r.gsr == 0.0 and math.isnan(r.gcr) and math.isnan(r.osr)
        assert r.nearest_gt.tolist() == [-1] and math.isnan(r.nearest_t_err[0])
        assert r.n_objects == 0 and r.per_object == {} and r.per_type == {}
    # Both empty: all nan.
    r = metrics.compute_metrics(np.zeros((0, 4, 4)), empty, 0.01, 20.0)
    assert all(math.isnan(v) for v in r.summary().values())
    assert metrics.match_matrix(np.zeros((0, 4, 4)), np.zeros((3, 4, 4)), 0.01, 20).shape == (0, 3)
    assert metrics.match_matrix(preds, np.zeros((0, 4, 4)), 0.01, 20).shape == (1, 0)


def test_non_finite_predictions_count_but_never_match():
    gt = gt_of(pose([0, 0, 0.7])[None], [0], ["sphere"])
    preds = np.stack([pose([0, 0, 0.7]), np.full((4, 4), np.nan)])
    r = metrics.compute_metrics(preds, gt, 0.01, 20.0)
    assert r.pred_matched.tolist() == [True, False] and r.gsr == 0.5
    assert r.nearest_gt.tolist() == [0, -1] and math.isnan(r.nearest_r_err_deg[1])


def random_poses(rng, n, spread=0.05):
    R = quat_wxyz_to_matrix(rng.normal(size=(n, 4)))
    return make_pose(R, rng.uniform(-spread, spread, (n, 3)) + [0, 0, 0.7])


def test_vectorised_equals_brute_force():
    rng = np.random.default_rng(0)
    P, G = 40, 300
    pred, gtp = random_poses(rng, P), random_poses(rng, G)
    # Plant near-twins and near-copies so there are matches of both kinds.
    pred[:10] = gtp[:10] @ pose([0.003, 0, 0], axis=(1, 1, 0), deg=8.0)[None]
    pred[10:20] = twin(gtp[10:20]) @ pose([0, 0.002, 0], axis=(0, 1, 1), deg=12.0)[None]
    gt = gt_of(gtp, rng.integers(0, 3, G), ["cuboid", "ring", "stick"])
    t = np.linalg.norm(pred[:, None, :3, 3] - gtp[None, :, :3, 3], axis=-1)
    Rp, Rg = pred[:, None, :3, :3], gtp[None, :, :3, :3]
    r = np.degrees(np.minimum(geodesic_angle(Rp, Rg), geodesic_angle(Rp, twin(gtp)[None, :, :3, :3])))
    for d, th in metrics.TOLERANCES:
        want = (t <= d) & (r <= th)
        assert np.array_equal(metrics.match_matrix(pred, gtp, d, th), want)
        m = metrics.compute_metrics(pred, gt, d, th)
        assert np.array_equal(m.pred_matched, want.any(1)) and np.array_equal(m.gt_matched, want.any(0))
        assert m.gsr == pytest.approx(want.any(1).mean()) and m.gcr == pytest.approx(want.any(0).mean())
        score = np.maximum(t / d, r / th)
        assert np.array_equal(m.nearest_gt, score.argmin(1))
        assert np.allclose(m.nearest_t_err, t[np.arange(P), m.nearest_gt], atol=1e-9)
        assert np.allclose(m.nearest_r_err_deg, r[np.arange(P), m.nearest_gt], atol=1e-5)
        hit_objects = set(gt.object_ids[want.any(0)].tolist())
        assert m.osr == pytest.approx(len(hit_objects) / len(set(gt.object_ids.tolist())))
    assert metrics.match_matrix(pred, gtp, 0.01, 20.0)[:20].any(1).all()


def test_multi_equals_single_and_looser_tolerances_never_score_lower():
    rng = np.random.default_rng(1)
    gtp = random_poses(rng, 500, spread=0.1)
    pred = gtp[rng.integers(0, 500, 60)] @ make_pose(
        quat_wxyz_to_matrix(np.c_[np.full(60, 8.0), rng.normal(size=(60, 3))]), rng.normal(scale=0.01, size=(60, 3))
    )
    gt = gt_of(gtp, rng.integers(0, 6, 500), ["cuboid", "cylinder", "ring", "stick", "sphere", "semi_sphere"])
    multi = metrics.compute_metrics_multi(pred, gt)
    prev = None
    for (d, th), m in zip(metrics.TOLERANCES, multi):
        single = metrics.compute_metrics(pred, gt, d, th)
        assert single.summary() == m.summary() and (m.d, m.theta_deg) == (d, th)
        assert np.array_equal(single.nearest_gt, m.nearest_gt)
        assert 0.0 < m.gsr < 1.0
        if prev is not None:
            assert m.gsr >= prev.gsr and m.gcr >= prev.gcr and m.osr >= prev.osr
        prev = m
    # Per-type sums agree with the totals.
    m = multi[1]
    assert sum(s["n_gt"] for s in m.per_type.values()) == m.n_gt
    assert sum(s["n_gt_matched"] for s in m.per_type.values()) == m.n_gt_matched
    assert sum(s["n_objects"] for s in m.per_type.values()) == m.n_objects


def test_bad_tolerance_raises():
    gt = gt_of(pose([0, 0, 0.7])[None], [0], ["sphere"])
    with pytest.raises(ValueError, match="tolerance"):
        metrics.compute_metrics(pose([0, 0, 0.7])[None], gt, 0.0, 20.0)
