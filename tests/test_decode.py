"""Decode: targets written as outputs decode back to the ground truth; parameters behave."""

import numpy as np
import pytest

from kgn_viz.conventions import DEFAULT_K, geodesic_angle, twin
from kgn_viz.decode import decode, detect, peak_mask, raw_from_targets
from kgn_viz.keypoints import KEYPOINT_TYPES, flip_left_right, project_keypoints
from kgn_viz.pnp import SolverError
from kgn_viz.targets import encode_targets
from kgn_viz.types import DecodeParams, RGBDFrame

from test_targets import random_grasps


def _frame(depth=0.8):
    return RGBDFrame(np.zeros((480, 640, 3), np.uint8), np.full((480, 640), depth, np.float32), DEFAULT_K)


def _roundtrip(seed=0, n=60):
    rng = np.random.default_rng(seed)
    poses, widths = random_grasps(n, rng)
    t = encode_targets(poses, widths, DEFAULT_K, (80, 60), stride=8)
    return poses, widths, t, raw_from_targets(t, scale=8.0)


def _match(pred, gt):
    """For each predicted pose, translation and rotation error to the nearest GT (twin counted)."""
    dt = np.linalg.norm(pred[:, None, :3, 3] - gt[None, :, :3, 3], axis=-1)
    ang = np.minimum(
        geodesic_angle(pred[:, None, :3, :3], gt[None, :, :3, :3]),
        geodesic_angle(pred[:, None, :3, :3], twin(gt)[None, :, :3, :3]),
    )
    j = np.argmin(dt, 1)
    return dt[np.arange(len(pred)), j], np.degrees(ang[np.arange(len(pred)), j])


@pytest.mark.parametrize("kpt_type,solver", [("box", "IPPE"), ("tail", "IPPE"), ("tetra", "P3P"), ("box", "SQPNP")])
def test_targets_decode_back_to_ground_truth(kpt_type, solver):
    poses, widths, t, raw = _roundtrip()
    n = int(t["count"])
    params = DecodeParams(threshold=0.3, topk=500, keypoint_type=kpt_type, solver=solver)
    g = decode(raw, _frame(), params)
    assert g.counts["above_threshold"] == n
    assert g.counts["after_orientation"] == n
    assert g.counts["valid_pnp"] == n == g.counts["shown"] == len(g)
    gt_kp = project_keypoints(flip_left_right(poses, DEFAULT_K), DEFAULT_K, kpt_type)
    d = np.abs(g.keypoints[:, None] - gt_kp[None]).max(axis=(2, 3)).min(1)
    assert d.max() < 0.5  # px
    dt, dr = _match(g.poses, poses)
    assert dt.max() < 0.01 and dr.max() < 20.0  # the paper's strictest tolerance
    assert np.median(dt) < 1e-4
    assert np.all(np.isin(g.widths.astype(np.float32), widths.astype(np.float32)))


def test_topk_threshold_and_ranking():
    poses, widths, t, raw = _roundtrip(1)
    rng = np.random.default_rng(0)
    raw.hm = raw.hm * rng.uniform(0.35, 1.0, raw.hm.shape).astype(np.float32)
    g = decode(raw, _frame(), DecodeParams(topk=10))
    assert g.counts["above_threshold"] <= 10 and len(g) <= 10
    assert np.all(np.diff(g.scores) <= 0)
    gr = decode(raw, _frame(), DecodeParams(topk=10, rank="reproj"))
    assert np.all(np.diff(gr.reproj_errors) >= 0)
    hi = detect(raw, DecodeParams(threshold=0.99, topk=500))
    lo = detect(raw, DecodeParams(threshold=0.3, topk=500))
    assert len(hi) < len(lo)


def test_orientation_check_drops_inconsistent_channels():
    poses, widths, t, raw = _roundtrip(2)
    n = int(t["count"])
    # copy class-c outputs into class (c+3)%9 at the same pixel: the keypoints disagree with it
    y, x = np.divmod(t["ind"][:n], raw.hm.shape[2])
    c = t["cls"][:n]
    c2 = (c + 3) % 9
    k = raw.kpt["box"].reshape(9, 8, *raw.hm.shape[1:])
    k[c2, :, y, x] = k[c, :, y, x]
    raw.hm[c2, y, x] = 0.9
    on = detect(raw, DecodeParams(topk=1000, orientation_check=True))
    off = detect(raw, DecodeParams(topk=1000, orientation_check=False))
    assert off.counts["after_orientation"] > on.counts["after_orientation"]
    assert on.counts["after_orientation"] <= n


def test_depth_refinement_sets_range_and_drops_missing_depth():
    poses, widths, t, raw = _roundtrip(3)
    f = _frame(depth=0.7)
    f.depth[:, :320] = 0.0  # left half missing
    g = decode(raw, f, DecodeParams(topk=500, depth_refine=True))
    assert len(g) > 0 and np.all(g.centers[:, 0] >= 319.5 - 1)
    assert np.allclose(np.linalg.norm(g.poses[:, :3, 3], axis=1), 0.7)
    g0 = decode(raw, f, DecodeParams(topk=500, depth_refine=False))
    assert len(g0) > len(g)


def test_invalid_solver_is_a_clear_error():
    _, _, _, raw = _roundtrip(4)
    with pytest.raises(SolverError, match="IPPE"):
        decode(raw, _frame(), DecodeParams(keypoint_type="tetra", solver="IPPE"))


def test_empty_heatmap_gives_no_grasps():
    _, _, _, raw = _roundtrip(5)
    raw.hm[:] = 0.01
    g = decode(raw, _frame(), DecodeParams())
    assert len(g) == 0 and g.counts["above_threshold"] == 0 and g.counts["shown"] == 0


def test_peak_mask_keeps_local_maxima_only():
    hm = np.zeros((1, 5, 5), np.float32)
    hm[0, 2, 2] = 1.0
    hm[0, 2, 3] = 0.5
    hm[0, 0, 0] = 0.4
    m = peak_mask(hm)
    assert m[0, 2, 2] and not m[0, 2, 3] and m[0, 0, 0]
