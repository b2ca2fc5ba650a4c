"""Decode: targets written as outputs decode back to the ground truth; parameters behave."""

import numpy as np
import pytest

from kgn_viz.conventions import DEFAULT_K, geodesic_angle, twin
from kgn_viz.decode.pipeline import decode, detect, encoded_labels, peak_mask, raw_from_targets
from kgn_viz.keypoints import KEYPOINT_TYPES, flip_left_right, project_keypoints
from kgn_viz.decode.pnp import SolverError
from kgn_viz.network.targets import encode_targets
from kgn_viz.decode.refine import refine_translations
from kgn_viz.conventions import surface_depth, window_radius
from kgn_viz.types import DecodeParams, GroundTruth, RGBDFrame

from test_targets import random_grasps

# Decode geometry only: these outputs have no dz head and these frames no table plane.
BARE = DecodeParams(depth_refine="off", workspace=False, collision=False, rank="score")  # the network's order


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
    params = BARE.with_(threshold=0.3, topk=500, keypoint_type=kpt_type, solver=solver)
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


def test_encoded_labels_decode_their_labelled_cells_whatever_the_peak_suppression():
    """Ground truth as outputs: the candidates are the labelled cells, with or without suppression
    (without it, the neighbours of each gaussian peak hold no offsets and would decode to junk)."""
    _, _, t, raw = _roundtrip(seed=3)
    n = int(t["count"])
    assert raw.from_labels and raw.label_mask.sum() == n
    out = [decode(raw, _frame(), BARE.with_(threshold=0.3, topk=500, nms_kernel=k, class_ratio=r, max_reproj=0.0))
           for k, r in ((3, 0.0), (1, 0.0), (5, 0.5))]
    assert all(g.counts["above_threshold"] == n for g in out)
    for g in out[1:]:
        np.testing.assert_allclose(g.poses, out[0].poses)
    # the same heatmap as a network's output (no label mask): no suppression takes every cell above 0.3
    net = raw_from_targets(t, scale=8.0)
    net.label_mask = None
    assert detect(net, BARE.with_(threshold=0.3, topk=500, nms_kernel=1)).counts["above_threshold"] > n


def test_topk_threshold_and_ranking():
    poses, widths, t, raw = _roundtrip(1)
    rng = np.random.default_rng(0)
    raw.hm = raw.hm * rng.uniform(0.35, 1.0, raw.hm.shape).astype(np.float32)
    g = decode(raw, _frame(), BARE.with_(topk=10))
    assert g.counts["above_threshold"] <= 10 and len(g) <= 10
    assert np.all(np.diff(g.scores) <= 0)
    gr = decode(raw, _frame(), BARE.with_(topk=10, rank="reproj"))
    assert np.all(np.diff(gr.reproj_errors) >= 0)
    hi = detect(raw, BARE.with_(threshold=0.99, topk=500))
    lo = detect(raw, BARE.with_(threshold=0.3, topk=500))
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
    raw.label_mask = None  # edited outputs, as a network's: candidates are the heatmap's 3x3 peaks
    on = detect(raw, BARE.with_(topk=1000, orientation_check=True, nms_kernel=3))
    off = detect(raw, BARE.with_(topk=1000, orientation_check=False, nms_kernel=3))
    assert off.counts["after_orientation"] > on.counts["after_orientation"]
    assert on.counts["after_orientation"] <= n


def test_surface_refinement_sets_planar_depth_along_the_ray_and_drops_missing_depth():
    poses, widths, t, raw = _roundtrip(3)
    f = _frame(depth=0.7)
    f.depth[:, :320] = 0.0  # left half missing
    g = decode(raw, f, DecodeParams(topk=500, depth_refine="surface", workspace=False))
    r = window_radius(raw.scale)
    assert len(g) > 0 and np.all(g.centers[:, 0] >= 319.5 - r - 1)
    assert np.allclose(g.poses[:, 2, 3], 0.7)  # planar depth: z = D, not |t| = D
    g0 = decode(raw, f, DecodeParams(topk=500, depth_refine="off", workspace=False))
    assert len(g0) > len(g)
    # the translation only moves along its camera ray
    same = np.isin(g0.centers[:, 0], g.centers[:, 0])
    ray0 = g0.poses[same, :3, 3] / np.linalg.norm(g0.poses[same, :3, 3], axis=1, keepdims=True)
    ray = g.poses[:, :3, 3] / np.linalg.norm(g.poses[:, :3, 3], axis=1, keepdims=True)
    assert np.allclose(np.sort(ray0, 0), np.sort(ray, 0), atol=1e-9)


def test_learned_refinement_recovers_centers_behind_the_surface():
    """dz targets from the depth image + D(center) put each grasp back at its true depth,
    while the paper's surface refinement leaves it on the surface, dz in front."""
    rng = np.random.default_rng(6)
    poses, widths = random_grasps(40, rng)
    f = _frame()
    f.depth[:] = np.clip(poses[:, 2, 3].min() - 0.03, 0.2, None)  # a wall in front of every center
    f.gt = GroundTruth(poses, widths, np.zeros(len(poses), int), ["cuboid"])
    raw = encoded_labels(f, 8)
    assert raw.dz is not None
    for mode in ("learned", "surface"):
        g = decode(raw, f, DecodeParams(topk=500, depth_refine=mode, workspace=False))
        dt, _ = _match(g.poses, poses)
        if mode == "learned":
            assert len(g) > 0 and dt.max() < 2e-3
        else:
            assert np.allclose(g.poses[:, 2, 3], f.depth[0, 0]) and np.median(dt) > 0.02


def test_learned_refinement_needs_a_dz_head():
    _, _, _, raw = _roundtrip(7)
    raw.dz = None
    with pytest.raises(ValueError, match="dz head"):
        decode(raw, _frame(), DecodeParams(topk=500, depth_refine="learned"))
    with pytest.raises(ValueError, match="depth refinement must be one of"):
        DecodeParams(depth_refine="sideways")
    assert DecodeParams(depth_refine=True).depth_refine == "surface"  # the old boolean


def test_refine_translations_and_surface_depth():
    t = np.array([[0.1, -0.05, 0.8], [0.0, 0.0, 0.5]])
    out, keep = refine_translations(t * 1.05, np.array([0.78, 0.0]), np.array([0.02, 0.0]), "learned")
    assert keep.tolist() == [True, False] and np.allclose(out[0], t[0])
    depth = np.zeros((20, 20), np.float32)
    depth[5:15, 5:15] = np.arange(100, dtype=np.float32).reshape(10, 10) / 100 + 0.5
    D = surface_depth(depth, np.array([[9.6, 9.4], [0.0, 0.0], [4.0, 4.0]]), 1)
    assert np.isclose(D[0], np.median(depth[8:11, 9:12])) and D[1] == 0.0
    assert np.isclose(D[2], 0.5)  # only the valid pixel of its window counts


def test_invalid_solver_is_a_clear_error():
    _, _, _, raw = _roundtrip(4)
    with pytest.raises(SolverError, match="IPPE"):
        decode(raw, _frame(), BARE.with_(keypoint_type="tetra", solver="IPPE"))


def test_empty_heatmap_gives_no_grasps():
    _, _, _, raw = _roundtrip(5)
    raw.hm[:] = 0.01
    g = decode(raw, _frame(), BARE)
    assert len(g) == 0 and g.counts["above_threshold"] == 0 and g.counts["shown"] == 0


def test_peak_mask_keeps_local_maxima_only():
    hm = np.zeros((1, 5, 5), np.float32)
    hm[0, 2, 2] = 1.0
    hm[0, 2, 3] = 0.5
    hm[0, 0, 0] = 0.4
    m = peak_mask(hm)
    assert m[0, 2, 2] and not m[0, 2, 3] and m[0, 0, 0]


def test_nms_kernel_and_class_ratio_add_candidates():
    from kgn_viz.decode.pipeline import candidate_scores

    hm = np.zeros((2, 7, 7), np.float32)
    hm[0, 3, 3], hm[0, 3, 4] = 0.9, 0.6  # a peak and its weaker neighbour in class 0
    hm[1, 3, 3], hm[1, 3, 2] = 0.5, 0.7  # class 1 is 0.5 at class 0's peak, but peaks one cell left
    assert np.count_nonzero(candidate_scores(hm)) == 2  # per-channel 3x3 peaks: (0,3,3), (1,3,2)
    assert np.count_nonzero(candidate_scores(hm, nms_kernel=1)) == 4  # no suppression
    s = candidate_scores(hm, class_ratio=0.5)  # class 1 at class 0's peak: 0.5 >= 0.5 * 0.9
    assert s[1, 3, 3] == pytest.approx(0.5) and s[0, 3, 4] == 0 and np.count_nonzero(s) == 3
    assert np.count_nonzero(candidate_scores(hm, class_ratio=0.6)) == 2  # 0.5 < 0.6 * 0.9
    assert peak_mask(hm, 5)[0, 3, 3] and peak_mask(hm, 5)[1, 3, 2]  # 5x5: one peak per channel here
    with pytest.raises(ValueError, match="odd"):
        DecodeParams(nms_kernel=2)
    with pytest.raises(ValueError, match="class_ratio"):
        DecodeParams(class_ratio=1.5)


def test_max_reproj_drops_poorly_fitting_keypoints():
    poses, widths, t, raw = _roundtrip(7)
    rng = np.random.default_rng(3)
    n = int(t["count"])
    bad = rng.choice(n, n // 3, replace=False)
    ind, cls = t["ind"][:n], t["cls"][:n]
    y, x = np.divmod(ind, raw.hm.shape[2])
    k = raw.kpt["box"].reshape(raw.hm.shape[0], 8, *raw.hm.shape[1:])
    k[cls[bad], 0, y[bad], x[bad]] += 2.0  # p1 moved 16 frame px: no square fits these four points
    params = BARE.with_(threshold=0.3, topk=500, orientation_check=False, max_reproj=0.0)
    g_all = decode(raw, _frame(), params)
    g = decode(raw, _frame(), params.with_(max_reproj=1.0))
    assert len(g_all) == n and g.counts["within_reproj"] == len(g) == n - len(bad)
    assert g.reproj_errors.max() <= 1.0 < g_all.reproj_errors.max()
    assert "within_reproj" not in g_all.counts
    with pytest.raises(ValueError, match="max_reproj"):
        DecodeParams(max_reproj=-1)


def test_surface_depth_is_the_median_of_valid_pixels():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 1.0, (60, 80)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.4] = 0
    depth[20:40, 20:40] = 0
    uv = np.concatenate([rng.uniform(0, [80, 60], (200, 2)), [[30.0, 30.0]]])
    for r in (0, 1, 3):
        got = surface_depth(depth, uv, r)
        u0, v0 = np.round(uv).astype(int).T
        for i in range(len(uv)):
            w = depth[max(v0[i] - r, 0): v0[i] + r + 1, max(u0[i] - r, 0): u0[i] + r + 1]
            w = w[w > 0]
            if (u0[i] - r < 0 or v0[i] - r < 0 or u0[i] + r >= 80 or v0[i] + r >= 60):
                continue  # clamped windows repeat edge pixels; the interior is the plain median
            assert got[i] == (np.median(w.astype(np.float64)) if len(w) else 0.0)
    assert surface_depth(depth, uv[-1:], 1)[0] == 0.0  # a hole: no valid depth


def test_learned_refinement_floors_dz_at_dz_min():
    """A dz that would put the center in front of the observed surface is floored at dz_min."""
    from kgn_viz.decode.refine import refine_translations

    t = np.array([[0.0, 0.0, 0.70], [0.1, 0.0, 0.70]])
    D = np.array([0.80, 0.80])
    dz = np.array([-0.05, 0.03])
    out, keep = refine_translations(t, D, dz, "learned", dz_min=-0.01)
    assert keep.all()
    np.testing.assert_allclose(out[:, 2], [0.79, 0.83])
    np.testing.assert_allclose(out[1, 0] / out[1, 2], 0.1 / 0.7)  # still on its camera ray
    raw, _ = refine_translations(t, D, dz, "learned")  # no floor: the old behaviour
    np.testing.assert_allclose(raw[:, 2], [0.75, 0.83])


def test_negative_regressed_widths_decode_as_zero():
    """The w head is a plain regression: a slightly negative output must not reach the gripper models."""
    from kgn_viz.synth.scene import generate_scene

    _, frames = generate_scene(seed=3, index=0, mode="single", density=(5, 11), n_views=1)
    raw = encoded_labels(frames[0], 8)
    raw.w[raw.w > 0] = -1e-6
    det = detect(raw, DecodeParams())
    assert len(det) and (det.widths >= 0).all()


def test_decode_steps_are_described_once_in_code_order():
    """docs/conventions.md shows the same numbered decode steps as the decode module's docstring."""
    import re
    from pathlib import Path

    import kgn_viz.decode.pipeline as pipeline

    def steps(text):
        return re.search(r"<!-- decode steps -->\n(.*?)<!-- /decode steps -->", text, re.S).group(1)

    doc = (Path(pipeline.__file__).parents[2] / "docs" / "conventions.md").read_text()
    assert steps(pipeline.__doc__) == steps(doc)
    src = Path(pipeline.__file__).read_text()
    body = src[src.index("def decode("):]
    # the code calls the steps in the listed order
    calls = ["solve_batch(", "params.max_reproj > 0", "refine_translations(", "check_collisions(", "workspace_mask(", "argsort("]
    assert [body.index(c) for c in calls] == sorted(body.index(c) for c in calls)
