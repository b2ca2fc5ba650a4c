"""The KGN network in plain PyTorch (no compiled extensions, no torchvision).

RGB-D early fusion: the input is 4 channels (RGB in [0, 1] standardised, depth in metres
standardised), the output is at stride 4 of the network input. Heads (docs/conventions.md):

- ``hm``  (M = 9): center heatmap per orientation class, sigmoid (bias init -2.19 as CenterNet)
- ``reg`` (2): subpixel center offset, output pixels
- ``w``   (M): open width per class, metres
- ``dz``  (M): depth of the grasp center behind the observed surface at its pixel, metres,
  per class (``kgn_viz.decode.refine``'s learned scale refinement; configs with ``dz_head``)
- ``kpt_<type>`` (8 * M) for box, tetra, tail: center-to-keypoint offsets per class, output
  pixels, channel ``m * 8 + 2 * j + {0: x, 1: y}`` for class m and keypoint j.

Every head is 3x3 conv -> ReLU -> 1x1 conv on one shared feature map, so switching the
keypoint type is a true ablation on one network.

Two configurations, selected by name:

- ``compact`` (default): a small encoder-decoder (strided stages to stride 16, upsampling
  with skip connections back to stride 4), BatchNorm, 1.31 M parameters. It runs on a
  frame resized to 320 x 240 (``input_width``), so the 640 x 480 output grid is 80 x 60 and
  one output pixel is 8 frame pixels.
- ``dla34``: a DLA-34-style backbone (residual levels 16-32-64-128-256-512 with iterative
  deep aggregation up to stride 4, plain convolutions instead of deformable ones) with
  256-channel heads, as in the paper; full 640 x 480 input. For users with a GPU.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from kgn_viz.conventions import OUTPUT_STRIDE  # re-exported: the stride lives with the conventions
from kgn_viz.network.depth_range import WORKING_RANGE, apply_working_range
from kgn_viz.keypoints import KEYPOINT_TYPES, NUM_CLASSES

# Input normalisation (fixed constants so a checkpoint is self-contained).
RGB_MEAN = (0.485, 0.456, 0.406)
RGB_STD = (0.229, 0.224, 0.225)
DEPTH_MEAN = 0.8  # metres; the generator's cameras are 0.6-1.0 m from the table
DEPTH_STD = 0.3
HM_BIAS = -2.19  # CenterNet: sigmoid(-2.19) = 0.1 prior


@dataclass(frozen=True)
class ModelConfig:
    name: str = "compact"
    input_width: int = 320  # frames are resized to this width (aspect kept) before the network
    head_conv: int = 32  # hidden channels of each head (paper: 256)
    pad_multiple: int = 16  # input padded to a multiple of this (the encoder's total stride)
    dz_head: bool = False  # checkpoints saved before the dz head have configs without it
    # Depth outside (lo, hi) metres is missing for the network (kgn_viz.network.depth_range); None in
    # checkpoints saved before the rule, which keep seeing every depth.
    depth_range: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.depth_range is not None:  # a checkpoint's JSON/pickle may hold a list
            object.__setattr__(self, "depth_range", tuple(float(v) for v in self.depth_range))

    def to_dict(self) -> dict:
        return asdict(self)


CONFIGS = {
    "compact": ModelConfig("compact", input_width=320, head_conv=32, pad_multiple=16, dz_head=True,
                           depth_range=WORKING_RANGE),
    "dla34": ModelConfig("dla34", input_width=640, head_conv=256, pad_multiple=32, dz_head=True,
                         depth_range=WORKING_RANGE),
}


def get_config(name: str) -> ModelConfig:
    if name not in CONFIGS:
        raise ValueError(f"unknown model {name!r}; choose one of {sorted(CONFIGS)}")
    return CONFIGS[name]


def head_channels(dz_head: bool = True) -> dict[str, int]:
    """Output channels of each head."""
    out = {"hm": NUM_CLASSES, "reg": 2, "w": NUM_CLASSES}
    if dz_head:
        out["dz"] = NUM_CLASSES
    for t in KEYPOINT_TYPES:
        out[f"kpt_{t}"] = NUM_CLASSES * 8
    return out


def conv_bn(cin: int, cout: int, stride: int = 1, k: int = 3) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class Residual(nn.Module):
    """Basic residual block (two 3x3 convs), optional stride."""

    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__()
        self.c1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.b1 = nn.BatchNorm2d(cout)
        self.c2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.b2 = nn.BatchNorm2d(cout)
        self.skip = None
        if stride != 1 or cin != cout:
            self.skip = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        y = F.relu(self.b1(self.c1(x)), inplace=True)
        y = self.b2(self.c2(y))
        return F.relu(y + (x if self.skip is None else self.skip(x)), inplace=True)


class Up(nn.Module):
    """Upsample x2 (bilinear) and fuse with a skip feature: 1x1 project, add, 3x3 conv."""

    def __init__(self, cin: int, cskip: int, cout: int):
        super().__init__()
        self.proj = conv_bn(cin, cout, k=1)
        self.skip = conv_bn(cskip, cout, k=1)
        self.fuse = conv_bn(cout, cout)

    def forward(self, x, skip):
        x = F.interpolate(self.proj(x), size=skip.shape[-2:], mode="bilinear", align_corners=False)
        return self.fuse(x + self.skip(skip))


class CompactBackbone(nn.Module):
    """Encoder to stride 16, decoder back to stride 4 with skips; 48 output channels.

    Widths are kept small on purpose: the shipped model trains on a shared 2-core CPU
    and must run the whole pipeline at >= 15 FPS there.
    """

    out_channels = 48

    def __init__(self, w=(16, 24, 40, 80, 128)):
        super().__init__()
        self.stem = nn.Sequential(conv_bn(4, w[0], 2), conv_bn(w[0], w[1]))  # /2
        self.s4 = nn.Sequential(Residual(w[1], w[2], 2), Residual(w[2], w[2]))  # /4
        self.s8 = nn.Sequential(Residual(w[2], w[3], 2), Residual(w[3], w[3]))  # /8
        self.s16 = nn.Sequential(Residual(w[3], w[4], 2), Residual(w[4], w[4]), Residual(w[4], w[4]))  # /16
        self.up8 = Up(w[4], w[3], w[3])
        self.up4 = Up(w[3], w[2], self.out_channels)

    def forward(self, x):
        x = self.stem(x)
        f4 = self.s4(x)
        f8 = self.s8(f4)
        f16 = self.s16(f8)
        return self.up4(self.up8(f16, f8), f4)


class Tree(nn.Module):
    """A DLA level: two residual blocks aggregated by a root node (1x1 conv over the concat)."""

    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.b1 = Residual(cin, cout, stride)
        self.b2 = Residual(cout, cout)
        self.root = conv_bn(2 * cout, cout, k=1)

    def forward(self, x):
        a = self.b1(x)
        b = self.b2(a)
        return self.root(torch.cat([a, b], 1))


class DLA34Backbone(nn.Module):
    """DLA-34-style backbone with IDA-up to stride 4 (plain 3x3 convs instead of DCN)."""

    out_channels = 64

    def __init__(self):
        super().__init__()
        ch = (16, 32, 64, 128, 256, 512)
        self.base = conv_bn(4, ch[0], k=7)
        self.level0 = conv_bn(ch[0], ch[0])
        self.level1 = conv_bn(ch[0], ch[1], 2)  # /2
        self.level2 = Tree(ch[1], ch[2], 2)  # /4
        self.level3 = nn.Sequential(Tree(ch[2], ch[3], 2), Tree(ch[3], ch[3], 1))  # /8
        self.level4 = nn.Sequential(Tree(ch[3], ch[4], 2), Tree(ch[4], ch[4], 1))  # /16
        self.level5 = Tree(ch[4], ch[5], 2)  # /32
        # iterative deep aggregation back to stride 4
        self.up16 = Up(ch[5], ch[4], ch[4])
        self.up8 = Up(ch[4], ch[3], ch[3])
        self.up4 = Up(ch[3], ch[2], 64)

    def forward(self, x):
        x = self.level1(self.level0(self.base(x)))
        f4 = self.level2(x)
        f8 = self.level3(f4)
        f16 = self.level4(f8)
        f32 = self.level5(f16)
        return self.up4(self.up8(self.up16(f32, f16), f8), f4)


class KGN(nn.Module):
    """Shared backbone + one 3x3 -> ReLU -> 1x1 head per output."""

    def __init__(self, config: ModelConfig | str = "compact"):
        super().__init__()
        self.config = get_config(config) if isinstance(config, str) else config
        self.backbone = CompactBackbone() if self.config.name == "compact" else DLA34Backbone()
        c, hc = self.backbone.out_channels, self.config.head_conv
        self.heads = nn.ModuleDict()
        for name, cout in head_channels(self.config.dz_head).items():
            head = nn.Sequential(nn.Conv2d(c, hc, 3, 1, 1), nn.ReLU(inplace=True), nn.Conv2d(hc, cout, 1))
            if name == "hm":
                nn.init.constant_(head[-1].bias, HM_BIAS)
            self.heads[name] = head
        mean = torch.tensor(list(RGB_MEAN) + [DEPTH_MEAN]).view(1, 4, 1, 1)
        std = torch.tensor(list(RGB_STD) + [DEPTH_STD]).view(1, 4, 1, 1)
        self.register_buffer("in_mean", mean, persistent=False)
        self.register_buffer("in_std", std, persistent=False)

    def normalise(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        """rgb (B,3,H,W) uint8 or float in [0,1]; depth (B,1,H,W) metres -> (B,4,H,W).

        Missing depth (0) stays at the normalised value of 0 m, which is distinct from any
        real depth in the working range.
        """
        if rgb.dtype == torch.uint8:
            rgb = rgb.float() / 255.0
        x = torch.cat([rgb.float(), depth.float()], 1)
        return (x - self.in_mean) / self.in_std

    def forward(self, x: torch.Tensor, heads: tuple[str, ...] | None = None) -> dict[str, torch.Tensor]:
        """x: normalised (B, 4, H, W), H and W multiples of ``pad_multiple``. Logits for hm.

        ``heads``: only these outputs (``heads_for``); None: all of them."""
        f = self.backbone(x)
        return {k: h(f) for k, h in self.heads.items() if heads is None or k in heads}

    def heads_for(self, keypoint_types=None) -> tuple[str, ...]:
        """Head names that serve ``keypoint_types`` (None: every type). A decode needs one
        keypoint head; skipping the other two saves about a tenth of the forward."""
        if keypoint_types is None:
            return tuple(self.heads.keys())
        types = (keypoint_types,) if isinstance(keypoint_types, str) else tuple(keypoint_types)
        unknown = [t for t in types if t not in KEYPOINT_TYPES]
        if unknown:
            raise ValueError(f"unknown keypoint type(s) {unknown}; expected some of {KEYPOINT_TYPES}")
        return tuple(k for k in self.heads if not k.startswith("kpt_") or k[4:] in types)


def count_parameters(model: nn.Module) -> int:
    return int(sum(p.numel() for p in model.parameters()))


def input_size(frame_size: tuple[int, int], config: ModelConfig) -> tuple[int, int, float]:
    """Network input (width, height) for a frame (W, H) and the frame-px per input-px factor.

    The frame is resized to ``input_width`` keeping the aspect ratio; the height is rounded
    to an integer (any size works: ``pad_to_multiple`` pads afterwards), so the vertical
    factor ``H / height`` can differ slightly from the horizontal one (516 x 386 -> 320 x 239:
    1.6125 vs 1.6151); ``input_affine`` keeps both exactly.
    """
    W, H = frame_size
    s = W / config.input_width
    return config.input_width, int(round(H / s)), s


def input_affine(frame_size: tuple[int, int], in_size: tuple[int, int]) -> np.ndarray:
    """3 x 3 map from frame pixels to network-input pixels of cv2.resize (pixel-center aligned):
    u_in = (u + 0.5) / sx - 0.5, v_in = (v + 0.5) / sy - 0.5, sx = W / w_in, sy = H / h_in."""
    sx, sy = frame_size[0] / in_size[0], frame_size[1] / in_size[1]
    return np.array([[1 / sx, 0, 0.5 / sx - 0.5], [0, 1 / sy, 0.5 / sy - 0.5], [0, 0, 1]])


def pad_to_multiple(x: torch.Tensor, m: int) -> torch.Tensor:
    H, W = x.shape[-2:]
    ph, pw = (-H) % m, (-W) % m
    if ph or pw:
        x = F.pad(x, (0, pw, 0, ph))
    return x


def build_model(name: str = "compact") -> KGN:
    return KGN(get_config(name))


def numpy_outputs(out: dict[str, torch.Tensor], h: int, w: int) -> dict[str, np.ndarray]:
    """First batch item of the network outputs as numpy, cropped to (h, w); hm gets sigmoid."""
    res = {}
    for k, v in out.items():
        v = v[0, :, :h, :w]
        if k == "hm":
            v = torch.sigmoid(v)
        res[k] = v.float().cpu().numpy()
    return res


_IN_MEAN = np.array(RGB_MEAN + (DEPTH_MEAN,), np.float32)
_IN_STD = np.array(RGB_STD + (DEPTH_STD,), np.float32)


def network_input(rgb: np.ndarray, depth: np.ndarray, pad_multiple: int) -> np.ndarray:
    """Resized rgb (h, w, 3) uint8 and depth (h, w) metres -> the network input (1, 4, H, W)
    float32: ``KGN.normalise`` in numpy, zero-padded (after normalising, as ``pad_to_multiple``)
    to multiples of ``pad_multiple``. One input for both the PyTorch and the ONNX runtime."""
    h, w = depth.shape
    H, W = -(-h // pad_multiple) * pad_multiple, -(-w // pad_multiple) * pad_multiple
    x = np.zeros((1, 4, H, W), np.float32)
    x[0, :3, :h, :w] = rgb.transpose(2, 0, 1)
    x[0, :3, :h, :w] /= 255.0
    x[0, 3, :h, :w] = depth
    x[0, :, :h, :w] -= _IN_MEAN[:, None, None]
    x[0, :, :h, :w] /= _IN_STD[:, None, None]
    return x


def prepare_frame(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, config: ModelConfig):
    """Resize a frame to the network input: (rgb_in uint8, depth_in float32, K_in, s).

    ``s`` is frame pixels per input pixel (horizontal). cv2.resize uses pixel-center
    alignment, per axis; ``K_in`` = ``input_affine`` @ K encodes it exactly, and the predictor
    folds the half-pixel terms (and a rounded height's vertical factor) into ``reg``/``kpt``
    so RawOutputs keep the plain u = u_out * scale. Depth uses nearest-neighbour so missing (0)
    pixels are not blended into real ones, and
    the config's working range (``kgn_viz.network.depth_range``) is applied here, the one path of
    both training and inference.
    """
    H, W = depth.shape
    depth = apply_working_range(depth, config.depth_range)
    iw, ih, s = input_size((W, H), config)
    if (iw, ih) == (W, H):
        return rgb, depth, np.asarray(K, np.float64).copy(), 1.0
    rgb_in = cv2.resize(rgb, (iw, ih), interpolation=cv2.INTER_AREA)
    depth_in = cv2.resize(depth.astype(np.float32), (iw, ih), interpolation=cv2.INTER_NEAREST)
    return rgb_in, depth_in, input_affine((W, H), (iw, ih)) @ np.asarray(K, np.float64), s
