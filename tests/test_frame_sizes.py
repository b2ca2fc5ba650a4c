"""Frames of any size: resized into the network input with K scaled, results mapped back exactly.

One generated scene is rendered by the same camera pose at 640 x 480, 1280 x 720 (16:9) and
516 x 386 (the PhoXi size, whose input height is rounded: 320 x 239), with intrinsics of one
sensor family scaled to each size.
"""

import numpy as np
import pytest

from kgn_viz.conventions import DEFAULT_K
from kgn_viz.decode.pipeline import decode, raw_from_targets
from kgn_viz.synth.grasp_families import TEST_DENSITY
from kgn_viz.evaluate.metrics import compute_metrics, match_matrix
from kgn_viz.network.model import OUTPUT_STRIDE, get_config, input_size, prepare_frame
from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor, frame_outputs
from kgn_viz.synth.cameras import CameraSpec
from kgn_viz.synth.scene import build_scene, camera_ground_truth, scene_rng, world_grasps
from kgn_viz.network.targets import encode_targets
from kgn_viz.types import DecodeParams, RGBDFrame

SIZES = [(640, 480), (1280, 720), (516, 386)]


def sensor_K(W: int, H: int) -> np.ndarray:
    """The default D435 intrinsics at another resolution: focal scaled with the height, same
    principal-point offset from the image center (scaled), so 16:9 sees wider, not stretched."""
    f = H / 480
    K = DEFAULT_K.copy()
    K[0, 0] *= f
    K[1, 1] *= f
    K[0, 2] = (W - 1) / 2 + (DEFAULT_K[0, 2] - 319.5) * f
    K[1, 2] = (H - 1) / 2 + (DEFAULT_K[1, 2] - 239.5) * f
    return K


def render_sizes(seed: int) -> dict[tuple[int, int], RGBDFrame]:
    desc, world = build_scene(scene_rng(77, seed), "single", n_views=1)
    grasps = world_grasps(desc, TEST_DENSITY, world.cid)
    out = {}
    for W, H in SIZES:
        cam = CameraSpec(desc.cameras[0].T_world_cam, sensor_K(W, H), W, H)
        rgb, depth, seg = world.render(cam)
        out[(W, H)] = RGBDFrame(rgb, depth, cam.K, gt=camera_ground_truth(grasps, desc.object_types, cam), seg=seg)
    return out


@pytest.fixture(scope="module")
def scenes():
    return [render_sizes(s) for s in range(3)]


def test_rounded_input_height_keeps_both_axes_exact():
    iw, ih, s = input_size((516, 386), get_config("compact"))
    assert (iw, ih) == (320, 239) and 386 / ih != s  # the vertical factor differs from the horizontal
    frame_px = np.array([[0.0, 0.0], [515.0, 385.0], [123.4, 301.7]])
    _, _, K_in, _ = prepare_frame(np.zeros((386, 516, 3), np.uint8), np.ones((386, 516), np.float32),
                                  sensor_K(516, 386), get_config("compact"))
    A = K_in @ np.linalg.inv(sensor_K(516, 386))
    uv_in = frame_px @ A[:2, :2].T + A[:2, 2]
    # cv2.resize's pixel-center alignment, per axis
    np.testing.assert_allclose(uv_in[:, 0], (frame_px[:, 0] + 0.5) * 320 / 516 - 0.5)
    np.testing.assert_allclose(uv_in[:, 1], (frame_px[:, 1] + 0.5) * 239 / 386 - 0.5)


@pytest.mark.parametrize("size", SIZES)
def test_outputs_at_input_resolution_map_back_to_the_exact_frame_grasps(scenes, size):
    """Ground truth encoded as outputs of the *resized* input (with K_in), mapped back by the
    predictor's own step, decodes to the frame's ground-truth poses with the frame's K."""
    cfg = get_config("compact")
    f = scenes[0][size]
    rgb, depth, K_in, _ = prepare_frame(f.rgb, f.depth, f.K, cfg)
    h, w = depth.shape
    t = encode_targets(f.gt.poses, f.gt.widths, K_in, (-(-w // OUTPUT_STRIDE), -(-h // OUTPUT_STRIDE)),
                       stride=OUTPUT_STRIDE, max_grasps=len(f.gt))
    enc = raw_from_targets(t, 1.0)
    out = {"hm": enc.hm, "reg": enc.reg, "w": enc.w, **{f"kpt_{k}": v for k, v in enc.kpt.items()}}
    raw = frame_outputs(out, f.size[0] / w, f.size[1] / h)
    g = decode(raw, f, DecodeParams(depth_refine="off", workspace=False, topk=1000))
    assert len(g) >= 5
    # every decoded grasp is a ground-truth grasp of the frame, to float32 offset precision
    # (one horizontal factor for both axes put 516 x 386 grasps up to 1.5 mm off)
    m = match_matrix(g.poses, f.gt.poses, 0.0002, 0.5)
    assert m.any(1).all()


@pytest.mark.skipif(not DEFAULT_CHECKPOINT.is_file(), reason="no shipped checkpoint")
def test_network_poses_agree_across_frame_sizes(scenes):
    """The shipped network on the three renders: the grasps found at 1280 x 720 and 516 x 386
    are the grasps found at 640 x 480, and all are good grasps. Decoded as the paper does (3x3
    peaks at 0.3, no reprojection cap): one grasp per peak, so the sets compare one to one
    (without suppression, grasps of neighbouring cells near the threshold come and go with the
    resize)."""
    pred = Predictor.load(DEFAULT_CHECKPOINT)
    params = DecodeParams(threshold=0.3, nms_kernel=3, max_reproj=0.0)
    matched = {s: [0, 0, 0, 0] for s in SIZES[1:]}  # 640 matched, 640 total, other matched, other total
    good = {s: [0, 0] for s in SIZES}
    for frames in scenes:
        g = {s: decode(pred.forward(f), f, params) for s, f in frames.items()}
        for s, f in frames.items():
            m = compute_metrics(g[s].poses, f.gt, 0.02, 30.0)
            good[s][0] += m.n_pred_matched
            good[s][1] += m.n_pred
        a = g[(640, 480)]
        for s in SIZES[1:]:
            # the same scene in the same camera frame: poses compare directly
            mm = match_matrix(a.poses, g[s].poses, 0.02, 30.0)
            matched[s] = [x + y for x, y in zip(matched[s], (mm.any(1).sum(), len(a), mm.any(0).sum(), len(g[s])))]
    for s in SIZES:
        assert good[s][1] >= 10 and good[s][0] / good[s][1] >= 0.6, (s, good[s])
    for s, (ma, na, mb, nb) in matched.items():
        assert ma / na >= 0.6 and mb / nb >= 0.6, (s, matched[s])
