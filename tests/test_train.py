"""Training: a few steps on a handful of small synthetic views lower the loss; resume works."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from kgn_viz.conventions import make_pose, pixels_to_points, rotation_from_axis_angle
from kgn_viz.io.npz import save_npz
from kgn_viz.types import GroundTruth, RGBDFrame


def sphere_frame(rng, size=(160, 120), name="frame"):
    """A small synthetic RGB-D view: a coloured sphere over a flat background, with grasps
    through its center (approach from many directions, closing axis perpendicular)."""
    W, H = size
    K = np.array([[W * 0.96, 0, W / 2 - 0.5], [0, W * 0.96, H / 2 - 0.5], [0, 0, 1.0]])
    z0 = rng.uniform(0.6, 0.8)
    c = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04), z0])
    r = rng.uniform(0.03, 0.05)
    v, u = np.mgrid[0:H, 0:W]
    d = pixels_to_points(np.stack([u, v], -1), 1.0, K)
    # ray-sphere: |s d - c|^2 = r^2 with s the z-depth (d has z = 1)
    a = (d * d).sum(-1)
    b = -2 * (d @ c)
    cc = c @ c - r * r
    disc = b * b - 4 * a * cc
    hit = disc > 0
    s = np.where(hit, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), 0)
    depth = np.where(hit, s, z0 + 0.15).astype(np.float32)
    rgb = np.full((H, W, 3), 90, np.uint8)
    col = rng.integers(120, 255, 3)
    rgb[hit] = col
    n = 24
    approach = rng.normal(size=(n, 3))
    approach[:, 2] = np.abs(approach[:, 2]) + 0.5  # roughly facing away from the camera
    x = approach / np.linalg.norm(approach, axis=1, keepdims=True)
    tmp = np.cross(x, rng.normal(size=(n, 3)))
    zax = tmp / np.linalg.norm(tmp, axis=1, keepdims=True)
    yax = np.cross(zax, x)
    R = np.stack([x, yax, zax], -1)
    poses = make_pose(R, np.repeat(c[None], n, 0))
    gt = GroundTruth(poses, np.full(n, 2 * r), np.zeros(n, np.int64), ["sphere"])
    return RGBDFrame(rgb, depth, K, gt=gt, name=name)


def make_dataset(root: Path, n_train=6, n_test=2, size=(160, 120), seed=0) -> Path:
    rng = np.random.default_rng(seed)
    names = {"train": [], "test": []}
    for split, n in (("train", n_train), ("test", n_test)):
        for i in range(n):
            name = f"{split}_{i:03d}"
            for j in range(2):
                save_npz(sphere_frame(rng, size, name=f"{name}_{j}"), root / name / f"view_{j}.npz")
            (root / name / "scene.json").write_text("{}")
            names[split].append(name)
    (root / "split.json").write_text(json.dumps({**names, "meta": {"fixture": True}}))
    return root


def _cfg(root, out, **kw):
    from kgn_viz.network.train import AugConfig, TrainConfig

    base = dict(data=str(root), out=str(out), input_width=128, epochs=100, batch_size=4, lr=2e-3,
                warmup_steps=5, ckpt_every=10, log_every=5, progress=False,
                aug=AugConfig(crop=(96, 64), scale=(0.95, 1.05), shift=0.05))
    base.update(kw)
    return TrainConfig(**base)


def _fixed_loss(ckpt: Path, root: Path) -> float:
    """Loss of a checkpoint on the un-augmented training views (eval-mode BatchNorm)."""
    from dataclasses import replace

    from kgn_viz.network.model import KGN, ModelConfig
    from kgn_viz.network.train import CachedViews, load_cache
    from kgn_viz.network.targets import collate, kgn_loss

    ck = torch.load(ckpt, map_location="cpu", weights_only=False)
    model = KGN(ModelConfig(**ck["config"]))
    model.load_state_dict(ck["model"])
    model.eval()
    cache = next(root.glob(".cache_v*_train_*.npz"))
    ds = CachedViews(load_cache(cache), aug=None)
    batch = collate([ds[i] for i in range(len(ds))])
    with torch.no_grad():
        out = model(model.normalise(batch.pop("rgb"), batch.pop("depth")))
        loss, _ = kgn_loss(out, batch)
    return float(loss)


def test_a_few_steps_lower_the_loss_and_resume(tmp_path):
    from kgn_viz.network.train import train

    torch.manual_seed(0)
    root = make_dataset(tmp_path / "data")
    out = tmp_path / "run"
    s0 = train(_cfg(root, out, max_steps=1, lr=1e-6, warmup_steps=1))  # ~untrained reference
    assert Path(s0["checkpoint"]).is_file()
    ref = _fixed_loss(out / "ckpt_latest.pt", root)
    out2 = tmp_path / "run2"
    s1 = train(_cfg(root, out2, max_steps=40))
    assert s1["steps"] == 40
    after = _fixed_loss(out2 / "ckpt_latest.pt", root)
    assert after < 0.7 * ref, (ref, after)
    log = (out2 / "train.log").read_text()
    assert "step 40/" in log and "loss" in log
    # resume continues from the saved step with the optimizer state
    ck = torch.load(out2 / "ckpt_latest.pt", map_location="cpu", weights_only=False)
    assert ck["step"] == 40 and "optimizer" in ck
    s2 = train(_cfg(root, out2, max_steps=45, resume=str(out2 / "ckpt_latest.pt")))
    assert s2["steps"] == 45
    assert "resumed" in (out2 / "train.log").read_text()


def test_export_weights_drops_optimizer(tmp_path):
    from kgn_viz.network.model import build_model
    from kgn_viz.network.train import export_weights, save_checkpoint

    m = build_model("compact")
    opt = torch.optim.Adam(m.parameters())
    src = save_checkpoint(tmp_path / "a.pt", m, opt, step=3)
    dst = export_weights(src, tmp_path / "b.pt")
    ck = torch.load(dst, map_location="cpu", weights_only=False)
    assert "optimizer" not in ck and ck["step"] == 3 and ck["config"]["name"] == "compact"
    assert dst.stat().st_size < src.stat().st_size


def test_dla34_config_builds_and_runs():
    from kgn_viz.network.model import build_model, count_parameters, head_channels

    m = build_model("dla34").eval()
    assert count_parameters(m) > 10e6
    with torch.no_grad():
        out = m(torch.zeros(1, 4, 64, 96))
    for k, c in head_channels().items():
        assert out[k].shape == (1, c, 16, 24)


def test_init_adds_a_dz_head_to_an_older_checkpoint(tmp_path):
    """A checkpoint saved before the dz head loads for prediction and seeds a new run."""
    from dataclasses import replace

    from kgn_viz.network.model import KGN, get_config
    from kgn_viz.network.predictor import Predictor
    from kgn_viz.network.train import save_checkpoint, train
    from kgn_viz.types import DecodeParams

    old = KGN(replace(get_config("compact"), dz_head=False))
    assert "dz" not in old.heads
    src = save_checkpoint(tmp_path / "old.pt", old)
    p = Predictor.load(src)
    assert not p.config.dz_head and p.forward(sphere_frame(np.random.default_rng(0))).dz is None
    with pytest.raises(ValueError, match="dz head"):
        p.check_params(DecodeParams(depth_refine="learned"))
    p.check_params(DecodeParams(depth_refine="surface"))
    root = make_dataset(tmp_path / "data")
    s = train(_cfg(root, tmp_path / "run", max_steps=2, init=str(src)))
    assert "fresh: ['dz']" in (tmp_path / "run" / "train.log").read_text()
    ck = torch.load(s["checkpoint"], map_location="cpu", weights_only=False)
    assert ck["config"]["dz_head"] and "heads.dz.2.weight" in ck["model"]


def test_views_of_any_size_share_the_cache_canvas_with_exact_intrinsics():
    """1280 x 720, 516 x 386 and 640 x 576 views land on the 320 x 240 canvas; a 3D point's
    marker stays where K' projects it, and depth beyond the working range is missing."""
    from kgn_viz.conventions import project_points
    from kgn_viz.network.model import get_config, prepare_frame
    from kgn_viz.network.train import canvas_size, fit_canvas

    cfg = get_config("compact")
    assert canvas_size(cfg) == (320, 240)
    X = np.array([[0.05, -0.03, 0.8]])
    for W, H, f in ((1280, 720, 920.0), (516, 386, 552.5), (640, 576, 504.0), (640, 480, 615.0)):
        K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]])
        u, v = project_points(X, K)[0]
        rgb = np.zeros((H, W, 3), np.uint8)
        depth = np.full((H, W), 2.5, np.float32)  # beyond the working range
        r = int(round(W / 80))
        rgb[int(v) - r : int(v) + r + 1, int(u) - r : int(u) + r + 1] = 255
        depth[int(v) - r : int(v) + r + 1, int(u) - r : int(u) + r + 1] = 0.8
        a, d, K_in, _ = prepare_frame(rgb, depth, K, cfg)
        a, d, K2 = fit_canvas(a, d, K_in, canvas_size(cfg))
        assert a.shape == (240, 320, 3) and d.shape == (240, 320)
        u2, v2 = project_points(X, K2)[0]
        ys, xs = np.nonzero(a[..., 0] > 128)
        assert abs(xs.mean() - u2) < 1.0 and abs(ys.mean() - v2) < 1.0, (W, H)
        assert set(np.unique(d)) <= {0.0, np.float32(0.8)}
