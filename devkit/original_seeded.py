"""Seeded random weights for the original KGN network, saved in the original checkpoint format.

These checkpoints stand in for the released kgnv1.pth / kgnv2.pth in tests (CI has no network):
the original code (through the shared harness, at development time only) and kgn-viz run the
same file, and their outputs are compared (``tests/test_original_network.py``, ``tests/data/kgn_original``).

The weights are random but exercise the whole pipeline on a real frame (demo frame 0 of the
original KGN, ``assets/kgn_demo``):

* every tensor is drawn from one ``torch.Generator`` seeded with ``seed``, in state-dict order;
* BatchNorm running statistics are the batch statistics of one calibration pass over the frame;
* each DCN's ``conv_offset_mask`` is rescaled in that pass so its offsets vary by about
  ``OFFSET_STD`` px around a per-channel constant shift of about ``OFFSET_BIAS_STD`` px and its
  mask logits by about 1 (the DCNs really deform, and reading (dx, dy) for (dy, dx) changes the
  output), up-convolution kernels are bilinear plus noise;
* the heads' last 1x1 convs are rescaled per channel to a chosen spread, with biases that give
  plausible grasps: ``hm`` has about ``N_CENTRES`` class-pixel scores above 0.3, spread over all classes;
  ``kpts_center_offset`` is a box layout per orientation class (left/right keypoints on a line
  at an angle inside, or just past the edge of, the class's bin, so the orientation filter drops
  some candidates); ``w`` ~0.04-0.10 m; ``reg`` ~0.5; ``scales`` (v2) ~0.55-0.9 m;
  ``hm_kpts`` (v1) about ``N_KPT_PIXELS`` pixels per channel above 0.1; ``kpts_offset`` ~0.5.

The calibration pass runs in training mode with cumulative BN statistics; forward hooks set
each layer's scale from the activations it actually receives, so one pass calibrates the whole
network.  The result is deterministic (bit-identical from run to run on one machine with the
same torch thread count; across machines equal to float32 round-off).

This is kgn-viz's own initialisation, written for this project (it does not reproduce the
harness's weights).
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from kgn_viz.network.deform_conv import DCN
from kgn_viz.network.dla_dcn import HEADS_V1, HEADS_V1_TRAIN, HEADS_V2, KGNOriginalNet
from kgn_viz.network.original_decode import CHANNEL_MEAN, CHANNEL_STD, preprocess
from kgn_viz.settings import REPO_ROOT

__all__ = ["VERSIONS", "DEFAULT_SEED", "build_seeded_model", "write_seeded_checkpoint", "state_dict_digest",
           "demo_frame", "golden_frame", "keep_res_input", "calibration_input"]

DEFAULT_SEED = 317
N_CENTRES = 300          # class-pixel centre scores above 0.3 on the calibration frame
N_KPT_PIXELS = 300       # pixels per hm_kpts channel above 0.1
OFFSET_STD = 0.3         # px, input-dependent part of the DCN offsets
OFFSET_BIAS_STD = 0.8    # px, per-channel constant part
MASK_LOGIT_STD = 1.0
NEAR_M = 0.85            # hm leans towards pixels with valid depth below this (metres)
STEER = 0.85             # weight of that lean in the hm logits (0: purely random)
# version -> (heads, input channels); "v1" is the demo option set, "v1_train" train/test's
VERSIONS = {"v1": (HEADS_V1, 3), "v2": (HEADS_V2, 4), "v1_train": (HEADS_V1_TRAIN, 4)}

DEMO_DIR = REPO_ROOT / "assets" / "kgn_demo"
# the depth channel's normalisation, float32-rounded as the original holds it
DEPTH_MEAN, DEPTH_STD = float(np.float32(CHANNEL_MEAN[3])), float(np.float32(CHANNEL_STD[3]))


def demo_frame(index: int = 0, demo_dir: str | Path | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb uint8 HxWx3 in RGB order, depth float64 metres, K 3x3) of a KGN demo frame."""
    import cv2

    d = Path(demo_dir) if demo_dir is not None else DEMO_DIR
    bgr = cv2.imread(str(d / f"color_img_{index}.png"), cv2.IMREAD_COLOR)
    if bgr is None:
        raise FileNotFoundError(f"no KGN demo frame {index} in {d}")
    depth = np.load(d / f"depth_raw_{index}.npy").astype(np.float64)
    K = np.load(d / f"poses_{index}.npz")["intrinsic"].astype(np.float64)
    return bgr[:, :, ::-1].copy(), depth, K


def keep_res_input(rgb: np.ndarray, depth: np.ndarray, input_mod: str) -> np.ndarray:
    """The original's network input (1, C, Hp, Wp) float32: ``original_decode.preprocess``."""
    return preprocess(rgb, depth, input_mod)[0]


def golden_frame(spec: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb, depth, K) of one ``tests/data/kgn_original/frames.json`` entry: a demo frame, maybe cropped."""
    rgb, depth, K = demo_frame(spec["demo_frame"])
    if "crop" in spec:
        y0, y1, x0, x1 = spec["crop"]
        rgb, depth = rgb[y0:y1, x0:x1], depth[y0:y1, x0:x1]
        K = K.copy()
        K[0, 2] -= x0
        K[1, 2] -= y0
    return np.ascontiguousarray(rgb), np.ascontiguousarray(depth), K


def calibration_input(in_channels: int, frame: int = 0) -> torch.Tensor:
    rgb, depth, _ = demo_frame(frame)
    mod = {3: "RGD", 4: "RGBD", 1: "D"}[in_channels]
    return torch.from_numpy(keep_res_input(rgb, depth, mod))


class _Rng:
    def __init__(self, seed: int):
        self.g = torch.Generator().manual_seed(int(seed))

    def randn(self, *shape) -> torch.Tensor:
        return torch.randn(*shape, generator=self.g)

    def rand(self, *shape) -> torch.Tensor:
        return torch.rand(*shape, generator=self.g)


def _split_count(total: int, weights: torch.Tensor) -> list[int]:
    """``total`` split into integer parts proportional to ``weights`` (largest remainders)."""
    w = weights.double() / weights.double().sum() * total
    n = w.floor().long()
    for i in torch.argsort(w - n, descending=True)[: total - int(n.sum())]:
        n[i] += 1
    return [max(1, int(v)) for v in n]


def _box_layout(rng: _Rng, C: int) -> torch.Tensor:
    """(C, 4, 2) keypoint offsets [L, R, TL, TR] x (x, y) in output px, per orientation class."""
    bias = torch.zeros(C, 4, 2)
    pos = rng.rand(C) * 1.3 - 0.15           # position inside the bin; < 0 or > 1: past its edge
    half = 7.0 + 5.0 * rng.rand(C)           # half opening, output px
    back = 1.2 + 0.4 * rng.rand(C)           # top points set back by back * half
    for c in range(C):
        th = -math.pi / 2 + (c + float(pos[c])) * math.pi / C
        u = torch.tensor([math.cos(th), math.sin(th)])        # left -> right, (x, y)
        n = torch.tensor([math.sin(th), -math.cos(th)])       # towards the "top" points
        r, b = float(half[c]), float(back[c]) * float(half[c])
        bias[c, 0], bias[c, 1] = -r * u, r * u
        bias[c, 2], bias[c, 3] = -r * u + b * n, r * u + b * n
    return bias


@torch.no_grad()
def _draw_weights(model: KGNOriginalNet, rng: _Rng) -> None:
    """Every tensor from the generator, in state-dict order (scales fixed later by calibration)."""
    for name, mod in model.named_modules():
        if isinstance(mod, DCN):
            fan = mod.in_channels * 9
            mod.weight.copy_(rng.randn(*mod.weight.shape) * math.sqrt(2.0 / fan))
            mod.bias.copy_(0.05 * rng.randn(mod.out_channels))
            om = mod.conv_offset_mask
            om.weight.copy_(rng.randn(*om.weight.shape))             # rescaled in calibration
            n_off = 2 * om.out_channels // 3
            om.bias[:n_off].copy_(OFFSET_BIAS_STD * rng.randn(n_off))
            om.bias[n_off:].copy_(0.5 + 0.5 * rng.randn(om.out_channels - n_off))
        elif isinstance(mod, nn.ConvTranspose2d):
            mod.weight.add_(0.05 * rng.randn(*mod.weight.shape))      # bilinear + noise
        elif isinstance(mod, nn.Conv2d) and not name.endswith("conv_offset_mask"):
            fan = mod.in_channels * mod.kernel_size[0] * mod.kernel_size[1]
            mod.weight.copy_(rng.randn(*mod.weight.shape) * math.sqrt(2.0 / fan))
            if mod.bias is not None:
                mod.bias.copy_(0.05 * rng.randn(mod.out_channels))
        elif isinstance(mod, nn.BatchNorm2d):
            mod.weight.copy_(0.8 + 0.4 * rng.rand(mod.num_features))
            mod.bias.copy_(0.1 * rng.randn(mod.num_features))


def _near_target(x: torch.Tensor, out_hw: tuple[int, int]) -> torch.Tensor:
    """(Ho*Wo,) fraction of each output cell's input pixels with a valid depth below NEAR_M
    (depth is the input's last channel, normalised; the zero border reads as missing)."""
    d = x[0, -1].double() * DEPTH_STD + DEPTH_MEAN
    near = ((d > 0.05) & (d < NEAR_M)).double()[None, None]
    return F.adaptive_avg_pool2d(near, out_hw).flatten()


@torch.no_grad()
def _steer_towards_near(conv: nn.Conv2d, feats: torch.Tensor, x: torch.Tensor) -> None:
    """Mix into every hm channel's random 1x1 weights the least-squares direction of the head
    features that predicts "near valid depth" (so the strongest centres tend to fall on the
    objects within reach instead of the far background, as a trained net's would)."""
    A = feats[0].reshape(feats.shape[1], -1).double()               # (256, Ho*Wo)
    t = _near_target(x, tuple(feats.shape[-2:]))
    Ac = A - A.mean(1, keepdim=True)
    lam = 1e-3 * float((Ac * Ac).sum()) / A.shape[0]
    w_fit = torch.linalg.solve(Ac @ Ac.T + lam * torch.eye(A.shape[0], dtype=torch.float64), Ac @ (t - t.mean()))
    w_fit = w_fit / (w_fit @ Ac).std()
    wr = conv.weight.reshape(conv.out_channels, -1).double()
    wr = wr / (wr @ Ac).std(dim=1, keepdim=True)
    mix = STEER
    w = mix * w_fit.view(1, -1) + (1 - mix) * wr
    conv.weight.copy_(w.to(conv.weight.dtype).view_as(conv.weight))


def _calibrate(model: KGNOriginalNet, x: torch.Tensor, rng: _Rng) -> None:
    """One training-mode pass over ``x``: BN statistics, DCN offset/mask scales and head scales
    and biases, each set from the activations the layer receives."""
    C = model.heads["hm"]
    box = _box_layout(rng, C).flatten()
    # per-head (spread, bias) of the raw output; hm / hm_kpts biases come from counts below
    plan = {
        "w": (0.01, 0.04 + 0.06 * rng.rand(C)),
        "kpts_center_offset": (0.6, box),
        "reg": (0.15, torch.full((2,), 0.5)),
        "kpts_offset": (0.15, torch.full((2,), 0.5)),
        "scales": (0.04, 0.55 + 0.3 * rng.rand(C)),
        "hm": (1.0, _split_count(N_CENTRES, 0.3 + rng.rand(C))),    # candidates per class
        "hm_kpts": (1.0, None),
    }

    def dcn_hook(mod: DCN, inp):
        om = mod.conv_offset_mask
        z = F.conv2d(inp[0], om.weight, None, om.stride, om.padding)
        n_off = 2 * om.out_channels // 3
        s_off, s_mask = z[:, :n_off].std().item(), z[:, n_off:].std().item()
        om.weight[:n_off] *= OFFSET_STD / max(s_off, 1e-12)
        om.weight[n_off:] *= MASK_LOGIT_STD / max(s_mask, 1e-12)

    def head_hook(head_name: str):
        def hook(mod: nn.Conv2d, inp):
            spread, bias = plan[head_name]
            if head_name == "hm":
                _steer_towards_near(mod, inp[0], x)
            z = F.conv2d(inp[0], mod.weight)
            s = z.transpose(0, 1).reshape(z.shape[1], -1).std(dim=1).clamp_min(1e-12)
            mod.weight *= (spread / s).view(-1, 1, 1, 1)
            z = z * (spread / s).view(1, -1, 1, 1)
            if head_name in ("hm", "hm_kpts"):
                # per channel: a bias putting exactly counts[c] pixels above the threshold
                thr, counts = (0.3, bias) if head_name == "hm" else (0.1, [N_KPT_PIXELS] * z.shape[1])
                b = []
                for c in range(z.shape[1]):
                    v = z[0, c].flatten().sort(descending=True).values
                    n = int(counts[c])
                    b.append(math.log(thr / (1 - thr)) - 0.5 * float(v[n - 1] + v[n]))
                mod.bias.copy_(torch.tensor(b))
            else:
                mod.bias.copy_(bias)
        return hook

    bns = [m for m in model.modules() if isinstance(m, nn.BatchNorm2d)]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None                         # cumulative: after one batch, its statistics
    hooks = [m.register_forward_pre_hook(dcn_hook) for m in model.modules() if isinstance(m, DCN)]
    hooks += [getattr(model, h)[2].register_forward_pre_hook(head_hook(h)) for h in model.heads]
    model.train()
    try:
        with torch.no_grad():
            model(x)
    finally:
        for hk in hooks:
            hk.remove()
        for m in bns:
            m.momentum = 0.1
        model.eval()


def build_seeded_model(version: str, seed: int = DEFAULT_SEED, frame: int = 0,
                       x: torch.Tensor | None = None) -> KGNOriginalNet:
    """The seeded network for ``version`` ("v1": demo option set, RGD + refinement heads; "v2";
    "v1_train": RGBD without refinement heads), calibrated on KGN demo frame ``frame`` (or on
    the network input ``x``).  Eval mode."""
    if version not in VERSIONS:
        raise ValueError(f"version must be one of {', '.join(VERSIONS)}, not {version!r}")
    heads, cin = VERSIONS[version]
    rng = _Rng(seed)
    model = KGNOriginalNet(heads, cin)
    _draw_weights(model, rng)
    if x is None:
        x = calibration_input(cin, frame)
    _calibrate(model, x, rng)
    return model


def state_dict_digest(sd) -> str:
    """sha256 over a state dict's key names, dtypes, shapes and bytes, in order (``torch.save``
    files of equal weights differ: each holds a fresh serialization id)."""
    import hashlib

    h = hashlib.sha256()
    for k, v in sd.items():
        t = v.detach().cpu().contiguous()
        h.update(f"{k}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.dim() else t.reshape(1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def write_seeded_checkpoint(version: str, path: str | Path, seed: int = DEFAULT_SEED, frame: int = 0,
                            epoch: int = 0) -> Path:
    """Write ``build_seeded_model(version, seed, frame)`` as the original code saves a model:
    ``torch.save({'epoch': epoch, 'state_dict': state_dict})``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = build_seeded_model(version, seed, frame)
    sd = {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()}
    torch.save({"epoch": int(epoch), "state_dict": sd}, path)
    return path


if __name__ == "__main__":   # python -m devkit.original_seeded v1|v2 OUT.pth
    import sys

    t0 = time.perf_counter()
    p = write_seeded_checkpoint(sys.argv[1], sys.argv[2])
    print(f"wrote {p} in {time.perf_counter() - t0:.1f} s")
