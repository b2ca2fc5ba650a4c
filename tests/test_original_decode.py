"""The original KGN pipeline's preprocessing, decode and pose recovery (kgn_viz.network.original_decode)
against the ORIGINAL code's own outputs (golden data from scripts/make_original_golden_decode.py,
made with ../shared/kgn_original/harness.py on its seeded random checkpoints).

Cases: KGNv1 (demo option set, refinement inert), KGNv1 with ``--kpts_hm_thresh 0.1``
(refinement on) and 0.5 (partly on), and KGNv2, on demo frame 0 (640x480) and on a 601x451 crop of it (uneven border).
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import pytest

from kgn_viz.conventions import geodesic_angle, project_points, transform_points
from kgn_viz.keypoints import keypoints_3d, project_keypoints
from kgn_viz.network import original_decode as od

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "kgn_original" / "decode"
DEMO = ROOT / "assets" / "kgn_demo"
FILES = ("v1_frame0", "v2_frame0", "v1_crop", "v2_crop")
REFINE = {"refine": 0.1, "refine05": 0.5}  # variant -> --kpts_hm_thresh (v1 demo: 100, inert)
CASES = [(f, var) for f in FILES for var in (("off", *REFINE) if f.startswith("v1") else ("off",))]
ids = [f"{f}-{v}" for f, v in CASES]


@lru_cache(maxsize=None)
def golden(name: str) -> dict:
    with np.load(GOLDEN / f"{name}.npz") as z:
        return {k: z[k] for k in z.files}


@lru_cache(maxsize=None)
def heads(name: str) -> dict:
    return heads_of(golden(name))


def heads_of(z: dict) -> dict:
    """Full raw heads: hm / hm_kpts as stored; the other heads at the stored pixels, NaN elsewhere
    (so a decode reading any other pixel shows)."""
    H, W = (int(v) for v in z["head_shape"])
    heads = {"hm": z["head_hm"]}
    if "head_hm_kpts" in z:
        heads["hm_kpts"] = z["head_hm_kpts"]
    pix = z["sparse_pix"]
    for k, v in z.items():
        if k.startswith("sparse_") and k != "sparse_pix":
            a = np.full((v.shape[0], H * W), np.nan, np.float32)
            a[:, pix] = v
            heads[k[len("sparse_"):]] = a.reshape(-1, H, W)
    return heads


@lru_cache(maxsize=None)
def frame(name: str):
    """(rgb uint8 RGB, depth float64 m, K) of a golden case, rebuilt from assets/kgn_demo."""
    z = golden(name)
    desc = json.loads(str(z["frame_json"]))
    rgb = cv2.imread(str(DEMO / "color_img_0.png"), cv2.IMREAD_COLOR)[:, :, ::-1]
    depth = np.load(DEMO / "depth_raw_0.npy")
    if "crop" in desc:
        c = desc["crop"]
        rgb = rgb[c["y0"]:c["y0"] + c["h"], c["x0"]:c["x0"] + c["w"]]
        depth = depth[c["y0"]:c["y0"] + c["h"], c["x0"]:c["x0"] + c["w"]]
    assert (rgb.shape[1], rgb.shape[0]) == tuple(desc["size"])
    return np.ascontiguousarray(rgb), np.ascontiguousarray(depth), z["intrinsic"]


def mode(name: str) -> str:
    return "RGD" if name.startswith("v1") else "RGBD"


def params(name: str, variant: str, **kw) -> od.OriginalDecodeParams:
    p = od.OriginalDecodeParams.for_heads(heads(name), **kw)
    return p.with_(kpts_hm_thresh=REFINE[variant]) if variant in REFINE else p


def run(name: str, variant: str, p: od.OriginalDecodeParams | None = None, meta: od.PreprocessMeta | None = None,
        scores=None):
    rgb, depth, K = frame(name)
    meta = meta or od.PreprocessMeta.for_size(rgb.shape[1], rgb.shape[0], mode(name))
    p = p or params(name, variant)
    dets = od.decode_heads(heads(name), meta, p, scores=scores)
    return dets, od.recover_poses(dets, K, depth, p)


def input_matches(x: np.ndarray, z: dict, tol: float = 1e-5) -> bool:
    x = x[0]
    if tuple(x.shape) != tuple(z["input_shape"]):
        return False
    ys, xs = z["input_sample_yx"].T
    return bool(np.allclose(x.astype(np.float64).sum((1, 2)), z["input_sum"], rtol=1e-7, atol=1e-2)
                and np.abs(x[:, :40, :40] - z["input_tl"]).max() <= tol
                and np.abs(x[:, -40:, -40:] - z["input_br"]).max() <= tol
                and np.abs(x[:, ys, xs].T - z["input_sample"]).max() <= tol)


def poses_match(res: od.OriginalPoses, z: dict, variant: str) -> bool:
    g = z[f"{variant}__poses"]
    if res.poses.shape != g.shape:
        return False
    return bool(np.abs(res.poses[:, :3, 3] - g[:, :3, 3]).max(initial=0) <= 1e-5
                and geodesic_angle(res.poses[:, :3, :3], g[:, :3, :3]).max(initial=0) <= 1e-4)


# ---- preprocessing -------------------------------------------------------------------------------

@pytest.mark.parametrize("name", FILES)
def test_preprocess_equals_original_input(name):
    z = golden(name)
    rgb, depth, _ = frame(name)
    x, meta = od.preprocess(rgb, depth, mode(name))
    assert x.dtype == np.float32 and input_matches(x, z)
    assert np.array_equal(meta.c, z["meta_c"]) and np.array_equal(meta.s, z["meta_s"])
    assert (meta.out_height, meta.out_width) == (int(z["meta_out_height"]), int(z["meta_out_width"]))
    h, w = depth.shape
    if (w, h) == (640, 480):
        assert x.shape[2:] == (512, 672) and (meta.offset_x, meta.offset_y) == (16, 16)
    else:  # 601x451: the border is uneven, as the original's affine puts it
        assert x.shape[2:] == (480, 608) and (meta.offset_x, meta.offset_y) == (4, 15)
    # the border is zero before normalising: -mean/std, not 0
    border = x[0, :, 0, 0]
    ch = list(od.INPUT_MODES[mode(name)])
    expect = -np.array(od.CHANNEL_MEAN, np.float32)[ch].astype(np.float64) / np.array(od.CHANNEL_STD, np.float32)[ch]
    assert np.allclose(border, expect, atol=1e-5)


@pytest.mark.parametrize("name", ["v1_crop", "v2_frame0"])
def test_preprocess_padding_is_checked(name):
    """Another placement of the frame, or a border of 0 after normalising, fails the check."""
    z = golden(name)
    rgb, depth, _ = frame(name)
    x, meta = od.preprocess(rgb, depth, mode(name))
    h, w = depth.shape
    ox, oy = meta.offset_x, meta.offset_y
    frame_part = x[:, :, oy:oy + h, ox:ox + w]
    top_left = np.zeros_like(x)  # frame at (0, 0), the rest the same normalised border
    top_left[:] = x[:, :, :1, :1]
    top_left[:, :, :h, :w] = frame_part
    mirrored = np.zeros_like(x)  # the other rounding of the centre (only differs for odd sizes)
    mirrored[:] = x[:, :, :1, :1]
    mx, my = meta.padded_width - w - ox, meta.padded_height - h - oy
    mirrored[:, :, my:my + h, mx:mx + w] = frame_part
    zero_border = np.zeros_like(x)
    zero_border[:, :, oy:oy + h, ox:ox + w] = frame_part
    assert input_matches(x, z)
    assert not input_matches(top_left, z)
    assert not input_matches(zero_border, z)
    if (mx, my) != (ox, oy):
        assert not input_matches(mirrored, z)


# ---- decode and pose recovery --------------------------------------------------------------------

@pytest.mark.parametrize("name,variant", CASES, ids=ids)
def test_decode_equals_original(name, variant):
    z = golden(name)
    dets, _ = run(name, variant)
    g_out, g_img = z[f"{variant}__dets_out"], z[f"{variant}__dets_img"]
    # same candidates, same order, same classes (before the filter, output pixels)
    assert dets.rows_out.shape == g_out.shape
    assert np.array_equal(dets.rows_out[:, 12], g_out[:, 12])
    assert np.abs(dets.rows_out[:, :11] - g_out[:, :11]).max() <= 1e-5
    assert np.abs(dets.rows_out[:, 11] - g_out[:, 11]).max() <= 1e-6  # scores
    if g_out.shape[1] > 13:
        assert np.abs(dets.rows_out[:, 13] - g_out[:, 13]).max() <= 1e-6
    # after the orientation filter, frame pixels
    assert dets.rows.shape == g_img.shape
    assert np.array_equal(dets.classes, g_img[:, 12].astype(int))
    assert np.abs(dets.rows[:, :10] - g_img[:, :10]).max() <= 1e-4
    assert np.abs(dets.rows[:, 10:] - g_img[:, 10:]).max() <= 1e-6
    if variant == "refine":  # every channel has candidates above 0.1: every keypoint snaps
        assert dets.refined.all()
    elif variant == "refine05":  # channels without a candidate above 0.5 keep the regressed keypoints
        assert dets.refined.any() and not dets.refined.all()
    else:
        assert not dets.refined.any()


@pytest.mark.parametrize("name,variant", CASES, ids=ids)
def test_poses_equal_original(name, variant):
    z = golden(name)
    _, res = run(name, variant)
    g = z[f"{variant}__poses"]
    assert len(res) == len(g) > 0
    assert np.abs(res.scores - z[f"{variant}__scores"]).max() <= 1e-6  # same rows, same order
    assert np.abs(res.locations - g[:, :3, 3]).max() <= 1e-5
    assert geodesic_angle(res.poses[:, :3, :3], g[:, :3, :3]).max() <= 1e-4
    assert np.abs(res.quaternions_xyzw - z[f"{variant}__quaternions_xyzw"].reshape(-1, 4)).max() <= 1e-6
    assert np.abs(res.widths - z[f"{variant}__widths"]).max() <= 1e-6
    assert np.abs(res.keypoints - z[f"{variant}__kpts_img"]).max() <= 1e-4
    assert np.abs(res.centers - z[f"{variant}__centers_img"].reshape(-1, 2)).max() <= 1e-4
    assert np.abs(res.reproj_errors - z[f"{variant}__reproj_errors"]).max() <= 1e-5
    assert np.array_equal(res.demo_keep, z[f"{variant}__demo_keep"])
    # the demo's extras, as named options
    demo = od.to_grasps(res, res.params.with_(demo_width=True, demo_cut=True))
    assert np.abs(demo.poses - z[f"{variant}__demo_poses"]).max(initial=0) <= 1e-5
    assert np.abs(demo.widths - z[f"{variant}__demo_widths"]).max(initial=0) <= 1e-6
    plain = od.to_grasps(res)
    assert len(plain) == len(res) and np.array_equal(plain.widths, res.widths)


@pytest.mark.parametrize("name,variant", [("v1_frame0", "off"), ("v2_crop", "off"), ("v1_crop", "refine")])
def test_torch_sigmoid_scores_give_the_same_result(name, variant):
    """The network path may hand in torch's own sigmoid maps: same detections."""
    torch = pytest.importorskip("torch")
    z = golden(name)
    sc = torch.sigmoid(torch.from_numpy(z["head_hm"])).numpy()
    dets, res = run(name, variant, scores=sc)
    assert np.array_equal(dets.rows_out[:, 12], z[f"{variant}__dets_out"][:, 12])
    assert np.abs(dets.rows_out[:, 11] - z[f"{variant}__dets_out"][:, 11]).max() <= 1e-6
    assert poses_match(res, z, variant)


# ---- sensitivity: the golden data sees each rule -------------------------------------------------

@pytest.mark.parametrize("name,variant", CASES, ids=ids)
def test_orientation_filter_matters(name, variant):
    z = golden(name)
    dets, res = run(name, variant, p=params(name, variant).with_(orientation_filter=False))
    assert len(dets) == dets.counts["decoded"] == 100 != len(z[f"{variant}__dets_img"])
    assert not poses_match(res, z, variant)


@pytest.mark.parametrize("name,variant", CASES, ids=ids)
def test_padding_matters(name, variant):
    """Decoding with another frame placement (no border, or the other rounding of an odd size's
    centre) moves every keypoint, so the detections and poses differ."""
    z = golden(name)
    meta = od.PreprocessMeta.for_size(*frame(name)[0].shape[1::-1], mode(name))
    g_img = z[f"{variant}__dets_img"]
    others = [od.PreprocessMeta(meta.width, meta.height, meta.padded_width, meta.padded_height, 0, 0, meta.input_mode)]
    mx, my = meta.padded_width - meta.width - meta.offset_x, meta.padded_height - meta.height - meta.offset_y
    if (mx, my) != (meta.offset_x, meta.offset_y):
        others.append(od.PreprocessMeta(meta.width, meta.height, meta.padded_width, meta.padded_height, mx, my,
                                        meta.input_mode))
    for m in others:
        dets, res = run(name, variant, meta=m)
        assert dets.rows.shape != g_img.shape or np.abs(dets.rows[:, :10] - g_img[:, :10]).max() > 0.5
        assert not poses_match(res, z, variant)


@pytest.mark.parametrize("name,variant", [("v1_frame0", "off"), ("v2_frame0", "off"), ("v1_crop", "refine")])
def test_no_peak_suppression_matters(name, variant):
    """CenterNet's 3x3 max-pool peak suppression (which the original skips: --no_nms) changes the result."""
    z = golden(name)
    hm = od.sigmoid32(z["head_hm"])
    pad = np.pad(hm, ((0, 0), (1, 1), (1, 1)), constant_values=-np.inf)
    mx = np.max([pad[:, dy:dy + hm.shape[1], dx:dx + hm.shape[2]] for dy in range(3) for dx in range(3)], axis=0)
    dets, res = run(name, variant, scores=np.where(hm >= mx, hm, 0).astype(np.float32))
    g = z[f"{variant}__dets_out"]
    assert not np.array_equal(dets.flat_index, run(name, variant)[0].flat_index)
    assert not (dets.rows_out.shape == g.shape and np.abs(dets.rows_out - g).max() < 1e-3)


def test_v1_depth_norm_rule_matters():
    """v1 sets ||t|| (not t_z) to the depth at rint(centre); setting t_z instead differs."""
    z = golden("v1_frame0")
    _, res = run("v1_frame0", "off")
    rgb, depth, K = frame("v1_frame0")
    g = z["off__poses"][:, :3, 3]
    u, v = np.rint(res.centers).astype(int).T
    d = depth[np.minimum(v, depth.shape[0] - 1), np.minimum(u, depth.shape[1] - 1)]
    assert np.allclose(np.linalg.norm(g, axis=1), d, atol=1e-6)
    assert np.abs(g[:, 2] - d).max() > 1e-3


# ---- top-K and frames ----------------------------------------------------------------------------

def test_topk_equals_two_stage_torch_topk_for_distinct_scores():
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(3)
    C, H, W, K = 9, 30, 40, 100
    for _ in range(5):
        s = (rng.permutation(C * H * W).astype(np.float32) / (C * H * W)).reshape(C, H, W)  # distinct
        t = torch.from_numpy(s).view(1, C, -1)
        v1, i1 = torch.topk(t, K)  # per class, then over the survivors (lib/models/decode.py _topk)
        _, i2 = torch.topk(v1.view(1, -1), K)
        flat = (i2 // K) * (H * W) + torch.gather(i1.view(1, -1), 1, i2)
        assert np.array_equal(od.topk_desc(s, K), flat.numpy()[0])
    tied = np.zeros(50, np.float32)  # exact ties: ascending index (torch's order is unspecified there)
    tied[[7, 3, 30]] = 1.0
    assert od.topk_desc(tied, 5).tolist() == [3, 7, 30, 0, 1]


def test_orientation_classes_bins():
    ang = np.radians([-89.0, -70.5, -69.5, 0.0, 89.9, 90.0, 100.0, -100.0])
    k = np.zeros((len(ang), 2, 2), np.float32)
    k[:, 1, 0], k[:, 1, 1] = np.cos(ang) * 10, np.sin(ang) * 10
    assert od.orientation_classes(k, 9).tolist() == [0, 0, 1, 4, 8, 8, 8, -1]


@pytest.mark.parametrize("name,variant", CASES, ids=ids)
def test_converted_poses_reproject_to_the_original_keypoints(name, variant):
    """Our keypoint projection (kgn_viz.keypoints box set, at the pose's model scale) of the
    converted grasps reproduces the original's image keypoints up to exactly the PnP residual the
    original reported."""
    z = golden(name)
    _, res = run(name, variant)
    g = od.to_grasps(res)
    K = z["intrinsic"]
    proj = np.stack([project_points(transform_points(P, keypoints_3d("box", s)), K)
                     for P, s in zip(g.poses, res.model_scales)])
    rms = np.sqrt(((proj - z[f"{variant}__kpts_img"]) ** 2).sum((1, 2)) / 8)
    assert np.abs(rms - z[f"{variant}__reproj_errors"]).max() <= 1e-5


def test_synthetic_pose_round_trip_through_our_frame():
    """A pose in our gripper frame, projected with our box keypoints, recovers to the same pose
    (v1 options, no depth refinement: W = 0.1 = our l), and converts back unchanged."""
    from kgn_viz.conventions import make_pose, rotation_from_axis_angle

    K = np.array([[616.4, 0, 310.3], [0, 616.2, 236.6], [0, 0, 1.0]])
    meta = od.PreprocessMeta.for_size(640, 480, "RGD")
    rng = np.random.default_rng(0)
    R = rotation_from_axis_angle(rng.normal(size=(6, 3)), rng.uniform(0.3, 2.5, 6))
    t = np.c_[rng.uniform(-0.1, 0.1, (6, 2)), rng.uniform(0.5, 0.8, 6)]
    poses = make_pose(R, t)
    kp = project_keypoints(poses, K, "box")
    rows = np.zeros((6, 13), np.float32)
    rows[:, 0:2] = (kp[:, 0] + kp[:, 1]) / 2
    rows[:, 2:10] = kp.reshape(6, 8)
    rows[:, 10], rows[:, 11], rows[:, 12] = 0.05, np.linspace(0.9, 0.4, 6), 0
    dets = od.OriginalDetections(rows_out=rows, rows=rows, kept=np.ones(6, bool), flat_index=np.arange(6),
                                 refined=np.zeros((6, 4), bool), columns=od.COLUMNS, meta=meta)
    res = od.recover_poses(dets, K, None, od.OriginalDecodeParams.kgnv1(refine_scale_by_depth=False))
    g = od.to_grasps(res)
    assert len(g) == 6
    assert np.abs(g.poses[:, :3, 3] - t).max() < 1e-4  # float32 keypoints
    assert geodesic_angle(g.poses[:, :3, :3], R).max() < 1e-4
    assert np.abs(project_keypoints(g.poses, K, "box") - kp).max() < 1e-3
    assert np.allclose(res.model_scales, 0.1)


@pytest.mark.parametrize("name,variant", [("v2_frame0", "off"), ("v1_frame0", "off")])
def test_center_thresh_is_strict(name, variant):
    """Every golden top-100 row scores above 0.3, so the threshold is checked here: a higher one
    keeps exactly the golden poses whose score is strictly above it, in order."""
    z = golden(name)
    g_scores, g_poses = z[f"{variant}__scores"], z[f"{variant}__poses"]
    thr = float(g_scores[len(g_scores) // 2])  # a threshold equal to a row's (float32) score
    assert np.any(g_scores == thr)
    _, res = run(name, variant, p=params(name, variant).with_(center_thresh=thr))
    keep = g_scores > thr
    assert 0 < len(res) == keep.sum() < len(g_scores)
    assert np.abs(res.poses - g_poses[keep]).max() <= 1e-5
