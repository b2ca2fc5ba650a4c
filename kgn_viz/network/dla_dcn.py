"""The original KGN network: DLA-34 backbone, DCN up-sampling (DLAUp + IDAUp), per-head convs.

Written from the description of ivalab/KGN's ``pose_dla_dcn.py`` (``dla_34``, down ratio 4,
``head_conv`` 256, final kernel 1, last level 5) so that ``state_dict()`` has exactly the
original key names, shapes and order: checkpoints saved by the original code load as they
are (see ``original_checkpoint.load_original_checkpoint``).  The deformable convolutions are
:class:`kgn_viz.network.deform_conv.DCN` (plain torch, no compiled op).

Structure (strides relative to the network input):

* ``base`` (DLA-34): ``base_layer`` 7x7 conv in -> 16, ``level0`` 3x3 16 -> 16, ``level1`` 3x3
  stride 2 16 -> 32, ``level2..5`` residual trees (BasicBlocks, max-pool downsampling, 1x1
  ``project`` when the channel count changes, 1x1 ``root`` joining children) with 64, 128,
  256, 512 channels at strides 4, 8, 16, 32.
* ``dla_up`` (``ida_0``, ``ida_1``, ``ida_2``) and ``ida_up``: iterative aggregation; each step
  ``proj_i`` (DCN + BN + ReLU at the level's resolution), ``up_i`` (depthwise transposed conv,
  kernel 2f, stride f) and ``node_i`` (DCN + BN + ReLU) on the sum with the finer level.
* one head per output: 3x3 conv 64 -> ``head_conv`` (bias) -> ReLU -> 1x1 conv -> n.

``forward(x)`` returns ``{head name: raw output (B, n, H/4, W/4)}`` in the order of ``heads``
(a plain dict, not the original's one-element list).  The outputs are raw: ``hm`` and
``hm_kpts`` are logits (the original decoder applies the sigmoid), the others are used as
they are.  The input's height and width must be multiples of 32 (the original's
``--keep_res`` padding guarantees it).
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import torch
import torch.nn as nn

from kgn_viz.network.deform_conv import DCN

__all__ = ["KGNOriginalNet", "HEADS_V1", "HEADS_V1_TRAIN", "HEADS_V2", "ORI_NUM", "DOWN_RATIO",
           "INPUT_MULTIPLE", "HEAD_ORDER"]

ORI_NUM = 9          # orientation classes of every released option set
DOWN_RATIO = 4       # output stride
INPUT_MULTIPLE = 32  # the input's height and width must be multiples of this
BN_MOMENTUM = 0.1
DLA34_LEVELS = (1, 1, 1, 2, 2, 1)
DLA34_CHANNELS = (16, 32, 64, 128, 256, 512)
HEAD_CONV = 256

# Heads of the option sets (experiments/*.sh), in the original's order
HEAD_ORDER = ("hm", "w", "kpts_center_offset", "reg", "hm_kpts", "kpts_offset", "scales")
HEADS_V1 = {"hm": ORI_NUM, "w": ORI_NUM, "kpts_center_offset": 2 * 4 * ORI_NUM, "reg": 2,
            "hm_kpts": 4, "kpts_offset": 2}                    # demo_kgnv1.sh (RGD input)
HEADS_V1_TRAIN = {"hm": ORI_NUM, "w": ORI_NUM, "kpts_center_offset": 2 * 4 * ORI_NUM, "reg": 2}
HEADS_V2 = {"hm": ORI_NUM, "w": ORI_NUM, "kpts_center_offset": 2 * 4 * ORI_NUM, "reg": 2,
            "scales": ORI_NUM}


def _bn(c: int) -> nn.BatchNorm2d:
    return nn.BatchNorm2d(c, momentum=BN_MOMENTUM)


class BasicBlock(nn.Module):
    """Two 3x3 conv + BN, a residual added before the last ReLU."""

    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)
        self.bn1 = _bn(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, stride=1, padding=1, bias=False)
        self.bn2 = _bn(cout)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor, residual: torch.Tensor | None = None) -> torch.Tensor:
        if residual is None:
            residual = x
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + residual)


class Root(nn.Module):
    """1x1 conv + BN + ReLU over the channel concatenation of a tree's children."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 1, stride=1, padding=0, bias=False)
        self.bn = _bn(cout)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, *children: torch.Tensor) -> torch.Tensor:
        return self.relu(self.bn(self.conv(torch.cat(children, 1))))


class Tree(nn.Module):
    """DLA's hierarchical aggregation tree of BasicBlocks (``levels`` deep)."""

    def __init__(self, levels: int, cin: int, cout: int, stride: int = 1, level_root: bool = False,
                 root_dim: int = 0):
        super().__init__()
        if root_dim == 0:
            root_dim = 2 * cout
        if level_root:
            root_dim += cin
        if levels == 1:
            self.tree1 = BasicBlock(cin, cout, stride)
            self.tree2 = BasicBlock(cout, cout, 1)
            self.root = Root(root_dim, cout)
        else:
            self.tree1 = Tree(levels - 1, cin, cout, stride, root_dim=0)
            self.tree2 = Tree(levels - 1, cout, cout, 1, root_dim=root_dim + cout)
        self.levels, self.level_root = levels, level_root
        self.downsample = nn.MaxPool2d(stride, stride=stride) if stride > 1 else None
        self.project = (nn.Sequential(nn.Conv2d(cin, cout, 1, stride=1, bias=False), _bn(cout))
                        if cin != cout else None)

    def forward(self, x: torch.Tensor, residual: torch.Tensor | None = None,
                children: list[torch.Tensor] | None = None) -> torch.Tensor:
        children = [] if children is None else children
        bottom = self.downsample(x) if self.downsample is not None else x
        if self.level_root:
            children.append(bottom)
        if self.levels == 1:
            res = self.project(bottom) if self.project is not None else bottom
            x1 = self.tree1(x, res)
            x2 = self.tree2(x1)
            return self.root(x2, x1, *children)
        x1 = self.tree1(x)              # a sub-tree computes its own residual
        children.append(x1)
        return self.tree2(x1, children=children)


class DLA34(nn.Module):
    """DLA-34 without the classifier; ``forward`` returns the six level outputs (strides 1..32)."""

    def __init__(self, in_channels: int):
        super().__init__()
        c = DLA34_CHANNELS
        self.channels = list(c)
        self.base_layer = nn.Sequential(nn.Conv2d(in_channels, c[0], 7, stride=1, padding=3, bias=False),
                                        _bn(c[0]), nn.ReLU(inplace=True))
        self.level0 = self._conv_level(c[0], c[0], 1)
        self.level1 = self._conv_level(c[0], c[1], 2)
        self.level2 = Tree(DLA34_LEVELS[2], c[1], c[2], 2, level_root=False)
        self.level3 = Tree(DLA34_LEVELS[3], c[2], c[3], 2, level_root=True)
        self.level4 = Tree(DLA34_LEVELS[4], c[3], c[4], 2, level_root=True)
        self.level5 = Tree(DLA34_LEVELS[5], c[4], c[5], 2, level_root=True)

    @staticmethod
    def _conv_level(cin: int, cout: int, stride: int) -> nn.Sequential:
        # levels[0] == levels[1] == 1: a single conv per level
        return nn.Sequential(nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
                             _bn(cout), nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.base_layer(x)
        out = []
        for level in (self.level0, self.level1, self.level2, self.level3, self.level4, self.level5):
            x = level(x)
            out.append(x)
        return out


class DeformConv(nn.Module):
    """DCN 3x3 (stride 1, pad 1, own bias) -> BN -> ReLU; keys ``conv.*`` and ``actf.0.*``."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.actf = nn.Sequential(_bn(cout), nn.ReLU(inplace=True))
        self.conv = DCN(cin, cout, kernel_size=3, stride=1, padding=1, dilation=1, deformable_groups=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.actf(self.conv(x))


def _bilinear_up_kernel(weight: torch.Tensor) -> None:
    """Fill a depthwise transposed-conv kernel (o, 1, k, k) with bilinear up-sampling weights."""
    k = weight.shape[-1]
    f = math.ceil(k / 2)
    c = (2 * f - 1 - f % 2) / (2.0 * f)
    r = torch.tensor([1 - abs(i / f - c) for i in range(k)], dtype=weight.dtype)
    with torch.no_grad():
        weight.copy_((r.view(k, 1) * r.view(1, k)).expand_as(weight))


class IDAUp(nn.Module):
    """Iterative deep aggregation: brings ``layers[startp+1:endp]`` to ``o`` channels and the
    resolution of ``layers[startp]``, merging each with its finer neighbour (in place)."""

    def __init__(self, o: int, channels: list[int], up_f: list[int]):
        super().__init__()
        for i in range(1, len(channels)):
            f = int(up_f[i])
            setattr(self, f"proj_{i}", DeformConv(int(channels[i]), o))
            up = nn.ConvTranspose2d(o, o, f * 2, stride=f, padding=f // 2, output_padding=0,
                                    groups=o, bias=False)
            _bilinear_up_kernel(up.weight)
            setattr(self, f"up_{i}", up)
            setattr(self, f"node_{i}", DeformConv(o, o))

    def forward(self, layers: list[torch.Tensor], startp: int, endp: int) -> None:
        for i in range(startp + 1, endp):
            j = i - startp
            up = getattr(self, f"up_{j}")(getattr(self, f"proj_{j}")(layers[i]))
            layers[i] = getattr(self, f"node_{j}")(up + layers[i - 1])


class DLAUp(nn.Module):
    """The DLA up path over ``channels`` (strides ``scales``): ``ida_0`` joins the two coarsest
    levels, ``ida_1`` the three coarsest, ...; returns the finest-first list of merged outputs."""

    def __init__(self, startp: int, channels: list[int], scales: list[int]):
        super().__init__()
        self.startp = startp
        in_channels = list(channels)
        scales = list(scales)
        for i in range(len(channels) - 1):
            j = len(channels) - i - 2
            setattr(self, f"ida_{i}", IDAUp(channels[j], in_channels[j:],
                                            [s // scales[j] for s in scales[j:]]))
            scales[j + 1:] = [scales[j]] * (len(scales) - j - 1)
            in_channels[j + 1:] = [channels[j]] * (len(in_channels) - j - 1)

    def forward(self, layers: list[torch.Tensor]) -> list[torch.Tensor]:
        layers = list(layers)
        out = [layers[-1]]
        n = len(layers)
        for i in range(n - self.startp - 1):
            getattr(self, f"ida_{i}")(layers, n - i - 2, n)
            out.insert(0, layers[-1])
        return out


def _make_head(cout: int, head_conv: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(64, head_conv, 3, padding=1, bias=True), nn.ReLU(inplace=True),
                         nn.Conv2d(head_conv, cout, 1, stride=1, padding=0, bias=True))


class KGNOriginalNet(nn.Module):
    """The original KGN network (``DLASeg`` with dla_34, down ratio 4).

    heads: mapping head name -> output channels, e.g. :data:`HEADS_V1`, :data:`HEADS_V2`
    (any subset/order is accepted; the state_dict follows the mapping's order).
    in_channels: 3 (RGD or RGB) or 4 (RGBD); 1 (D) is accepted too.
    """

    first_level = 2     # log2(DOWN_RATIO)
    last_level = 5

    def __init__(self, heads: Mapping[str, int], in_channels: int = 4, head_conv: int = HEAD_CONV):
        super().__init__()
        if not heads:
            raise ValueError("at least one head is needed")
        if in_channels not in (1, 3, 4):
            raise ValueError(f"the original KGN takes 1, 3 or 4 input channels, not {in_channels}")
        self.heads = {str(k): int(v) for k, v in heads.items()}
        self.in_channels = int(in_channels)
        self.head_conv = int(head_conv)
        self.base = DLA34(in_channels)
        ch = self.base.channels[self.first_level:]                  # [64, 128, 256, 512]
        self.dla_up = DLAUp(self.first_level, ch, [2 ** i for i in range(len(ch))])
        n_ida = self.last_level - self.first_level
        self.ida_up = IDAUp(ch[0], ch[:n_ida], [2 ** i for i in range(n_ida)])
        for name, n in self.heads.items():
            if not name.isidentifier() or hasattr(self, name):
                raise ValueError(f"bad head name {name!r}")
            head = _make_head(n, self.head_conv)
            with torch.no_grad():          # the original's init: hm* last bias -2.19, others 0
                if "hm" in name:
                    head[2].bias.fill_(-2.19)
                else:
                    head[0].bias.zero_()
                    head[2].bias.zero_()
            setattr(self, name, head)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """The 64-channel stride-4 feature map every head reads."""
        if x.shape[1] != self.in_channels:
            raise ValueError(f"input has {x.shape[1]} channels, this network takes {self.in_channels}")
        h, w = x.shape[-2:]
        if h % INPUT_MULTIPLE or w % INPUT_MULTIPLE:
            raise ValueError(f"input {w}x{h}: height and width must be multiples of {INPUT_MULTIPLE}")
        y = self.dla_up(self.base(x))
        y = list(y[: self.last_level - self.first_level])
        self.ida_up(y, 0, len(y))
        return y[-1]

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """x (B, in_channels, H, W), H and W multiples of 32 -> {head: (B, n, H/4, W/4)} (raw)."""
        f = self.features(x)
        return {name: getattr(self, name)(f) for name in self.heads}
