"""Small deterministic frames for the app tests (no pybullet, no checkpoint)."""

from __future__ import annotations

import numpy as np

from kgn_viz.conventions import DEFAULT_K, make_pose
from kgn_viz.types import GroundTruth, RGBDFrame


def synthetic_frame(n_grasps: int = 40, seed: int = 0, size=(320, 240), with_gt: bool = True) -> RGBDFrame:
    """A table plane at 0.7 m with two 'objects'; GT grasps approach along the camera z."""
    rng = np.random.default_rng(seed)
    W, H = size
    K = DEFAULT_K.copy()
    K[:2] *= W / 640.0
    depth = np.full((H, W), 0.7, np.float32)
    depth[H // 3 : H // 2, W // 4 : W // 2] = 0.62
    depth[H // 2 : 2 * H // 3, W // 2 : 3 * W // 4] = 0.65
    depth[:4, :4] = 0.0  # some missing depth
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 0] = np.linspace(60, 200, W, dtype=np.uint8)[None]
    rgb[..., 1] = 120
    rgb[H // 3 : H // 2, W // 4 : W // 2] = (200, 60, 60)
    rgb[H // 2 : 2 * H // 3, W // 2 : 3 * W // 4] = (60, 60, 200)
    gt = None
    if with_gt:
        a = rng.uniform(-np.pi / 2 + 0.05, np.pi / 2 - 0.05, n_grasps)
        x = np.tile([0.0, 0.0, 1.0], (n_grasps, 1))
        z = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], -1)
        y = np.cross(z, x)
        R = np.stack([x, y, z], -1)
        obj = (np.arange(n_grasps) % 2).astype(int)
        cx = np.where(obj == 0, -0.06, 0.05) + rng.uniform(-0.02, 0.02, n_grasps)
        cy = np.where(obj == 0, -0.03, 0.04) + rng.uniform(-0.02, 0.02, n_grasps)
        t = np.stack([cx, cy, np.full(n_grasps, 0.6)], -1)
        gt = GroundTruth(make_pose(R, t), rng.uniform(0.03, 0.09, n_grasps), obj, ["cuboid", "cylinder"])
    return RGBDFrame(rgb=rgb, depth=depth, K=K, gt=gt, name=f"synthetic{seed}")


def synthetic_sources():
    """SceneSources whose generator returns synthetic frames (5 views = 5 seeds)."""
    from kgn_viz.app.sources import SceneSources

    def gen(mode: str, seed: int):
        n = 40 if mode == "single" else 80
        return [synthetic_frame(n, seed=seed * 10 + v) for v in range(5)]

    return SceneSources(generate_fn=gen)
