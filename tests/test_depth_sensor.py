"""Sensor-realistic depth (kgn_viz.synth.depth_sensor) and the depth working range rule."""

from dataclasses import replace

import numpy as np
import pytest

from kgn_viz.synth import depth_sensor as D
from kgn_viz.network.depth_range import WORKING_RANGE, apply_working_range
from kgn_viz.network.model import get_config, prepare_frame

FX = 600.0
K = np.array([[FX, 0.0, 319.5], [0.0, FX, 239.5], [0.0, 0.0, 1.0]])
H, W = 120, 400
B = 0.05
ONLY_SHADOW = replace(D.CLEAN, baseline=B, border_band=False)


def _step_scene(z_bg=1.0, z_fg=0.6, cols=(200, 300)):
    z = np.full((H, W), z_bg, np.float32)
    z[:, cols[0] : cols[1]] = z_fg
    return z


def test_shadow_falls_on_the_side_opposite_the_second_imager():
    z = _step_scene()
    width = FX * B * (1 / 0.6 - 1 / 1.0)  # 20 px: disparity difference of the two depths
    out = D.apply(z, None, K, ONLY_SHADOW, seed=0)  # second imager to the right (+x)
    row = out[H // 2]
    assert np.all(row[200 - int(width) + 1 : 200] == 0), "shadow left of the near block"
    assert row[200 - int(width) - 2] > 0 and np.all(row[200:300] > 0) and np.all(row[300:] > 0)
    mirrored = D.apply(z, None, K, replace(ONLY_SHADOW, baseline_side=-1), seed=0)[H // 2]
    assert np.all(mirrored[300 : 300 + int(width) - 1] == 0), "imager to the left: shadow right of the block"
    assert np.all(mirrored[:300] > 0) and mirrored[300 + int(width) + 2] > 0
    for r, sl in ((row, slice(0, 200)), (mirrored, slice(300, W))):
        assert abs(int(np.sum(r[sl] == 0)) - width) <= 1.5
    # The shadow's width follows the baseline (twice the baseline, twice the shadow).
    wide = D.apply(z, None, K, replace(ONLY_SHADOW, baseline=2 * B), seed=0)[H // 2]
    assert abs(int(np.sum(wide[:200] == 0)) - 2 * width) <= 1.5


def test_border_band_on_the_baseline_side_of_the_image():
    z = np.full((H, W), 1.0, np.float32)
    out = D.apply(z, None, K, replace(ONLY_SHADOW, border_band=True), seed=0)
    band = FX * B / 1.0  # 30 px at 1 m
    assert np.all(out[:, : int(band) - 1] == 0) and np.all(out[:, int(band) + 1 :] > 0)
    out = D.apply(z, None, K, replace(ONLY_SHADOW, border_band=True, baseline_side=-1), seed=0)
    assert np.all(out[:, W - int(band) + 1 :] == 0) and np.all(out[:, : W - int(band) - 1] > 0)


def test_noise_grows_with_the_square_of_the_range():
    p = replace(D.CLEAN, noise_z2=0.004, noise_smooth=0.0)
    z = np.full((200, 300), 0.5, np.float32)
    z[:, 150:] = 1.5
    out = D.apply(z, None, K, p, seed=3)
    near, far = out[:, :150] - 0.5, out[:, 150:] - 1.5
    assert abs(near.mean()) < 2e-4 and abs(far.mean()) < 2e-3
    assert near.std() == pytest.approx(0.004 * 0.25, rel=0.1)
    assert far.std() == pytest.approx(0.004 * 2.25, rel=0.1)


def test_one_millimetre_quantisation():
    rng = np.random.default_rng(0)
    z = rng.uniform(0.3, 2.0, (50, 60)).astype(np.float32)
    out = D.apply(z, None, K, replace(D.CLEAN, quantum=0.001, noise_z2=0.003), seed=1)
    mm = out.astype(np.float64) * 1000
    assert np.all(np.abs(mm - np.round(mm)) < 1e-3)
    assert np.abs(out - z).max() < 0.05 and len(np.unique(np.round(mm))) > 100


def test_range_limits_dropout_and_dark_holes():
    z = np.full((H, W), 1.0, np.float32)
    z[:, :50] = 5.0
    z[:, 50:60] = 0.1
    out = D.apply(z, None, K, replace(D.CLEAN, max_range=4.0, min_range=0.2), seed=0)
    assert np.all(out[:, :60] == 0) and np.all(out[:, 60:] == 1.0)
    drop = D.apply(z[:, 60:], None, K, replace(D.CLEAN, dropout=0.1), seed=0)
    assert 0.08 < np.mean(drop == 0) < 0.12
    rgb = np.full((H, W, 3), 200, np.uint8)
    rgb[:, 200:] = 10  # a dark surface
    holes = D.apply(z[:, 60:] * 0 + 1.0, rgb[:, 60:], K, replace(D.CLEAN, dark_hole_prob=0.6), seed=0)
    dark = holes[:, 140:] == 0
    assert 0.35 < dark.mean() < 0.85 and np.all(holes[:, :140] > 0)


def test_flying_pixels_lie_between_the_two_sides_of_an_edge():
    z = _step_scene()
    out = D.apply(z, None, K, replace(D.CLEAN, flying_prob=1.0), seed=0)
    between = (out > 0.6 + 1e-4) & (out < 1.0 - 1e-4)
    cols = np.nonzero(between.any(0))[0]
    assert between.sum() > H  # a column of edge pixels at each step
    assert set(cols) <= {199, 200, 299, 300}


def test_same_seed_same_depth_and_sampled_params_are_valid():
    rng = np.random.default_rng(4)
    z = _step_scene()
    rgb = (rng.random((H, W, 3)) * 255).astype(np.uint8)
    for _ in range(5):
        p = D.sample_params(rng)
        a, b = D.apply(z, rgb, K, p, seed=7), D.apply(z, rgb, K, p, seed=7)
        assert np.array_equal(a, b) and a.dtype == np.float32
        assert D.DepthSensorParams.from_json(p.to_json()) == p
    assert not np.array_equal(D.apply(z, rgb, K, p, seed=7), D.apply(z, rgb, K, p, seed=8))


def test_working_range_rule_is_the_one_of_prepare_frame():
    z = np.array([[0.0, 0.1, 0.5, 1.4, 1.6, 4.0]], np.float32)
    assert np.array_equal(apply_working_range(z), np.array([[0, 0, 0.5, 1.4, 0, 0]], np.float32))
    assert np.array_equal(apply_working_range(z, None), z)
    cfg = get_config("compact")
    assert cfg.depth_range == WORKING_RANGE
    depth = np.full((480, 640), 1.0, np.float32)
    depth[:, :320] = 3.0  # far wall: missing for the network
    rgb = np.zeros((480, 640, 3), np.uint8)
    _, d_in, _, s = prepare_frame(rgb, depth, K, cfg)
    assert s == 2.0 and np.all(d_in[:, :160] == 0) and np.all(d_in[:, 160:] == 1.0)
    old = replace(cfg, depth_range=None)  # checkpoints saved before the rule see every depth
    assert np.all(prepare_frame(rgb, depth, K, old)[1][:, :160] == 3.0)
