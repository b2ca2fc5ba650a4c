"""Run an original KGN checkpoint (``kgnv1.pth`` / ``kgnv2.pth`` or one trained with ivalab/KGN) on a frame.

``OriginalPredictor`` has the shipped ``Predictor``'s interface (``load``, ``forward``,
``check_params``, ``runtime``), so the app, ``predict``, ``eval`` and the recordings run either.
Its ``forward`` does the original's preprocessing (``original_decode.preprocess``), runs the
DLA-34 / DCN network, and returns ``RawOutputs`` whose maps are cropped to the frame (for heatmap
and keypoint views) and whose ``original`` field carries the full raw heads: the decode runs the
original pipeline on those (``decode.original``), exactly as the original code does.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from kgn_viz.network.original_checkpoint import OriginalSpec, is_original_checkpoint, load_original_checkpoint
from kgn_viz.network.onnx import RuntimeUnavailable
from kgn_viz.network.original_decode import OriginalDecodeParams, PreprocessMeta, check_original_params, preprocess
from kgn_viz.network.original_onnx import OriginalOnnx
from kgn_viz.settings import DEFAULT_RUNTIME, check_runtime
from kgn_viz.types import DecodeParams, RawOutputs, RGBDFrame

# The original's own decode as DecodeParams: its threshold and top-K, no peak suppression, its
# orientation filter, IPPE on the box keypoints, no reprojection cap, and none of our filters.
ORIGINAL_DECODE = DecodeParams(threshold=0.3, topk=100, keypoint_type="box", solver="IPPE", orientation_check=True,
                               depth_refine="off", nms_kernel=1, class_ratio=0.0, max_reproj=0.0, collision=False,
                               workspace=False, rank="score")  # the original ranks by its heatmap score


@dataclass
class OriginalOutputs:
    """The original network's raw heads for one frame (``RawOutputs.original``)."""

    heads: dict[str, np.ndarray]  # name -> (C, Hout, Wout) float32 raw outputs (hm, hm_kpts as logits)
    scores: dict[str, np.ndarray]  # "hm" (and "hm_kpts") after torch's sigmoid (bit-equal top-K order)
    meta: PreprocessMeta
    spec: OriginalSpec
    options: OriginalDecodeParams  # the version's preset (demo extras off unless asked)


class OriginalPredictor:
    """An original-format checkpoint, ready to run (PyTorch, plain-torch DCN)."""

    kind = "original"

    def __init__(self, model: torch.nn.Module, spec: OriginalSpec, threads: int | None = 1, demo_extras: bool = False,
                 runtime: str = DEFAULT_RUNTIME, device: str | None = None):
        self.model = model.eval()
        self.spec = spec
        self.options = OriginalDecodeParams.for_heads(spec.head_channels, demo=demo_extras)
        self.meta = {"format": "ivalab/KGN", "epoch": spec.epoch, "source": spec.source, "sha256": spec.sha256}
        if threads:
            torch.set_num_threads(threads)
            threadpool_limits(threads, user_api="blas")
        self.threads = threads
        self.runtime_note = ""
        self.decode_defaults = ORIGINAL_DECODE
        # CUDA when asked ("cuda") or, with runtime auto, when a GPU is present: PyTorch there.
        self.device = torch.device(device or ("cuda" if runtime == "auto" and torch.cuda.is_available() else "cpu"))
        self.onnx: OriginalOnnx | None = None
        if self.device.type == "cpu" and check_runtime(runtime) != "torch":
            try:
                self.onnx = OriginalOnnx(self.model, threads)
            except Exception as e:  # an exporter or runtime that cannot take DeformConv
                if runtime in ("onnx", "int8"):
                    raise RuntimeUnavailable(f"cannot run this network in ONNX Runtime: {e}") from e
                self.runtime_note = f"PyTorch fallback: {e}"
            if runtime == "int8":  # the quantizer has no int8 DeformConv: say so rather than fail
                self.runtime_note = "int8 is for kgn-viz's own networks; the original KGN runs in float32"
        self.model.to(self.device)

    @property
    def runtime(self) -> str:
        """"onnx" (ONNX Runtime with its DeformConv), "torch" (plain-torch DCN) or "torch-cuda"."""
        return "onnx" if self.onnx is not None else ("torch-cuda" if self.device.type == "cuda" else "torch")

    @classmethod
    def load(cls, path: str | Path, threads: int | None = 1, demo_extras: bool = False,
             runtime: str = DEFAULT_RUNTIME, device: str | None = None) -> "OriginalPredictor":
        model, spec = load_original_checkpoint(path)
        return cls(model, spec, threads, demo_extras, runtime, device)

    @property
    def description(self) -> str:
        return f"{self.spec.source} ({self.spec.description})"

    def check_params(self, params: DecodeParams) -> None:
        check_original_params(params)

    def forward(self, frame: RGBDFrame, keypoint_types=None) -> RawOutputs:
        """The original network on one frame; ``keypoint_types`` is accepted for the common interface."""
        t0 = time.perf_counter()
        x, meta = preprocess(frame.rgb, frame.depth, self.spec.input_mod)
        t1 = time.perf_counter()
        with torch.inference_mode():
            if self.onnx is not None:
                out = {k: torch.from_numpy(v) for k, v in self.onnx(x).items()}
            else:
                out = {k: v.cpu() for k, v in self.model(torch.from_numpy(x).to(self.device)).items()}
            # torch's sigmoid on the raw logits, as the original: the top-K order is bit-equal
            scores = {k: torch.sigmoid(out[k])[0].numpy() for k in ("hm", "hm_kpts") if k in out}
            heads = {k: v[0].numpy() for k, v in out.items()}
        raw = frame_view(heads, scores["hm"], meta)
        raw.original = OriginalOutputs(heads, scores, meta, self.spec, self.options)
        t2 = time.perf_counter()
        raw.forward_ms = (t2 - t0) * 1000.0
        raw.stage_ms = {"preprocess": (t1 - t0) * 1e3, "forward": (t2 - t1) * 1e3}
        return raw


def frame_view(heads: dict[str, np.ndarray], hm: np.ndarray, meta: PreprocessMeta) -> RawOutputs:
    """The maps over the frame (the padding cropped at whole output pixels), u_frame ~ 4 u_out.

    For views only (heatmaps, per-pixel keypoints): the decode reads ``RawOutputs.original``.
    """
    r = meta.down_ratio
    x0, y0 = -(-meta.offset_x // r), -(-meta.offset_y // r)
    x1, y1 = x0 + -(-meta.width // r), y0 + -(-meta.height // r)
    crop = (slice(None), slice(y0, y1), slice(x0, x1))
    sx = (x0 * r - meta.offset_x) / r  # sub-pixel shift of the crop's origin, output px
    sy = (y0 * r - meta.offset_y) / r
    reg = heads["reg"][crop].copy()
    reg[0] += sx
    reg[1] += sy
    kpt = heads["kpts_center_offset"][crop].copy()
    kpt[0::2] += sx
    kpt[1::2] += sy
    return RawOutputs(hm=hm[crop], reg=reg, w=heads["w"][crop], kpt={"box": kpt}, scale=float(r))


def load_any(path: str | Path, threads: int | None = 1, runtime: str | None = None, demo_extras: bool = False):
    """The predictor for a checkpoint file of either kind: original-format or kgn-viz's own."""
    from kgn_viz.network.predictor import Predictor

    if is_original_checkpoint(path):
        return OriginalPredictor.load(path, threads, demo_extras, runtime or DEFAULT_RUNTIME)
    return Predictor.load(path, threads, runtime) if runtime else Predictor.load(path, threads)
