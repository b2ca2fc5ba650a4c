"""RGBDFrame / GroundTruth validation and the small seam-dataclass helpers (kgn_viz/types.py)."""

from __future__ import annotations

import numpy as np
import pytest

from kgn_viz.types import DecodeParams, FrameError, Grasps, GroundTruth, RGBDFrame

H, W = 6, 8
K0 = np.array([[50.0, 0, 4], [0, 50.0, 3], [0, 0, 1]])


def parts(**over):
    d = dict(rgb=np.zeros((H, W, 3), np.uint8), depth=np.full((H, W), 0.5, np.float32), K=K0.copy())
    d.update(over)
    return d


def test_valid_frame_normalises_dtypes():
    f = RGBDFrame(**parts(depth=np.full((H, W), 0.5, np.float64), K=K0.astype(int)))
    assert f.depth.dtype == np.float32 and f.K.dtype == np.float64
    assert f.size == (W, H)
    assert f.gt is None and f.seg is None and f.reference is None and f.meta == {}
    d = np.zeros((H, W), np.float32)
    d[0, 0] = 1.0  # a single valid pixel is enough
    RGBDFrame(**parts(depth=d))


@pytest.mark.parametrize("over,msg", [
    (dict(rgb=np.zeros((H, W), np.uint8)), r"rgb must be H x W x 3, got shape \(6, 8\)"),
    (dict(rgb=np.zeros((H, W, 4), np.uint8)), r"rgb must be H x W x 3, got shape \(6, 8, 4\)"),
    (dict(rgb=[[0]]), "rgb must be H x W x 3, got shape None"),
    (dict(rgb=np.zeros((H, W, 3), np.float32)), "rgb must be uint8, got float32"),
    (dict(depth=np.ones((H, W, 1), np.float32)), r"depth must be H x W, got shape \(6, 8, 1\)"),
    (dict(depth=np.ones((W, H), np.float32)), "rgb is 8x6 but depth is 6x8"),
    (dict(depth=np.ones((H, W), np.uint16)), "depth must be float metres, got uint16"),
    (dict(depth=np.where(np.eye(H, W) > 0, np.nan, 0.5).astype(np.float32)), "depth has NaN or infinite values"),
    (dict(depth=np.where(np.eye(H, W) > 0, np.inf, 0.5).astype(np.float32)), "depth has NaN or infinite values"),
    (dict(depth=np.where(np.eye(H, W) > 0, -0.1, 0.5).astype(np.float32)), "depth has negative values"),
    (dict(depth=np.zeros((H, W), np.float32)), r"depth is empty: every pixel is missing \(0\)"),
    (dict(K=np.eye(4)), r"K must be 3 x 3, got shape \(4, 4\)"),
    (dict(K=np.ones(9)), r"K must be 3 x 3, got shape \(9,\)"),
    (dict(K=np.where(np.eye(3) > 0, np.nan, 0.0)), "K has NaN or infinite entries"),
    (dict(K=np.diag([0.0, 50.0, 1.0])), "K must have positive focal lengths"),
    (dict(K=np.diag([50.0, -50.0, 1.0])), "K must have positive focal lengths"),
    (dict(seg=np.zeros((H, W + 1), np.int32)), r"segmentation shape \(6, 9\) differs from image \(6, 8\)"),
])
def test_frame_rejects(over, msg):
    with pytest.raises(FrameError, match=msg):
        RGBDFrame(**parts(**over))


def test_frame_error_is_a_value_error():
    assert issubclass(FrameError, ValueError)


def test_validate_rechecks_after_mutation():
    f = RGBDFrame(**parts())
    f.depth = np.zeros((H, W), np.float32)
    with pytest.raises(FrameError, match="depth is empty"):
        f.validate()


def test_ground_truth():
    gt = GroundTruth(np.tile(np.eye(4), (2, 1, 1)), [0.02, 0.04], [0, 1], ["cuboid", "ring"])
    assert len(gt) == 2 and gt.poses.dtype == np.float64 and gt.object_ids.dtype == np.int64
    with pytest.raises(FrameError, match="ground truth: 2 poses but 1 widths and 2 object ids"):
        GroundTruth(np.tile(np.eye(4), (2, 1, 1)), [0.02], [0, 1], ["cuboid"])
    with pytest.raises(FrameError, match="ground truth: 2 poses but 2 widths and 3 object ids"):
        GroundTruth(np.tile(np.eye(4), (2, 1, 1)), [0.02, 0.03], [0, 1, 1], ["cuboid"])
    empty = GroundTruth(np.zeros((0, 4, 4)), [], [], [])
    assert len(empty) == 0
    f = RGBDFrame(**parts(gt=gt, seg=np.full((H, W), -1, np.int32)))
    assert f.gt is gt


def test_decode_params_defaults_and_with():
    p = DecodeParams()
    assert (p.threshold, p.topk, p.keypoint_type, p.solver) == (0.1, 150, "box", "IPPE")
    assert (p.nms_kernel, p.max_reproj, p.depth_refine, p.workspace) == (1, 3.0, "learned", True)  # docs/coverage.md
    assert (p.collision, p.collision_margin, p.finger_clearance) == (True, 0.004, 0.01)
    q = p.with_(solver="EPNP", topk=10)
    assert q.solver == "EPNP" and q.topk == 10 and p.solver == "IPPE"
    assert hash(q) != hash(p) and q == DecodeParams(solver="EPNP", topk=10)  # frozen: usable as a cache key
    with pytest.raises(AttributeError):
        p.threshold = 0.5


def test_grasps_empty_and_subset():
    e = Grasps.empty()
    assert len(e) == 0 and e.poses.shape == (0, 4, 4) and e.keypoints.shape == (0, 4, 2) and e.centers.shape == (0, 2)
    n = 5
    g = Grasps(np.tile(np.eye(4), (n, 1, 1)), np.arange(n) * 0.01, np.linspace(1, 0.5, n), np.arange(n),
               np.zeros(n), np.zeros((n, 4, 2)), np.arange(2 * n, dtype=float).reshape(n, 2), {"shown": n})
    s = g.subset(np.array([3, 1]))
    assert len(s) == 2
    np.testing.assert_array_equal(s.classes, [3, 1])
    np.testing.assert_array_equal(s.centers, [[6, 7], [2, 3]])
    s.counts["shown"] = 2
    assert g.counts["shown"] == n  # counts copied, not shared


def test_presets_replace_each_other_and_are_recognised():
    from kgn_viz.types import DECODE_PRESETS, ParamError, preset_name

    base = DecodeParams()
    assert preset_name(base) == "coverage" and base.with_preset("coverage") == base
    hold = base.with_preset("hold")
    assert preset_name(hold) == "hold" and hold.min_success == 0.5 and hold.repair_turn == 20.0
    assert hold.success_model == "far-tip"  # the twenty-third pass
    assert hold.surface_backoff and hold.max_backoff == 0.006
    paper = hold.with_preset("paper")  # every field a preset sets is reset: nothing of hold stays
    assert preset_name(paper) == "paper" and paper.min_success == 0.0 and paper.nms_kernel == 3
    assert paper.success_model == "base"
    assert paper.with_preset("coverage") == base
    assert preset_name(hold.with_(min_success=0.7)) is None
    assert base.with_(solver="EPNP").with_preset("hold").solver == "EPNP"  # fields no preset sets stay
    fine = paper.with_preset("hold-fine")  # hold with its surface test on a finer grid and the base score at 0.3
    assert preset_name(fine) == "hold-fine" and fine.surface_points == 48000
    assert fine.with_(surface_points=12000, success_model="far-tip", min_success=0.5) == hold
    assert set(DECODE_PRESETS) == {"coverage", "hold", "hold-fine", "paper"}
    try:
        base.with_preset("fast")
    except ParamError as e:
        assert "coverage, hold, hold-fine, paper" in str(e)
    else:
        raise AssertionError("an unknown preset must be refused")
