"""Load a KGN checkpoint and run the network on an RGBDFrame -> RawOutputs (numpy).

The network is the slow step; callers cache the RawOutputs and re-decode them
(``kgn_viz.decode``) whenever a decode/PnP setting changes.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from .keypoints import KEYPOINT_TYPES
from .model import KGN, OUTPUT_STRIDE, ModelConfig, numpy_outputs, pad_to_multiple, prepare_frame
from .types import RawOutputs, RGBDFrame

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CHECKPOINT = REPO_ROOT / "assets" / "kgn.pt"


class CheckpointError(FileNotFoundError):
    """A missing or unreadable checkpoint; the message says what to do."""


class Predictor:
    # One intra-op thread: on this 2-core machine a 2-thread forward is faster only when the
    # CPU is idle (26 vs 37 ms) and several times slower when other processes compete for it
    # (OpenMP workers spin or sleep at every op); one thread stays at >= 15 FPS either way.
    def __init__(self, model: KGN, meta: dict | None = None, threads: int | None = 1):
        self.model = model.eval()
        self.config: ModelConfig = model.config
        self.meta = meta or {}
        if threads:
            torch.set_num_threads(threads)

    @classmethod
    def load(cls, ckpt_path: str | Path = DEFAULT_CHECKPOINT, threads: int | None = 1) -> "Predictor":
        path = Path(ckpt_path)
        if not path.is_file():
            hint = (
                "the shipped checkpoint is assets/kgn.pt in the repository; "
                "train one with `kgn-viz train --data DIR --out runs/X` and pass its ckpt_latest.pt"
            )
            raise CheckpointError(f"no KGN checkpoint at {path} ({hint})")
        try:
            ck = torch.load(path, map_location="cpu", weights_only=False)
            model = KGN(ModelConfig(**ck["config"]))
            model.load_state_dict(ck["model"])
        except Exception as e:
            raise CheckpointError(f"{path}: not a readable kgn-viz checkpoint ({e})") from e
        meta = {k: v for k, v in ck.items() if k not in ("model", "optimizer")}
        return cls(model, meta, threads)

    def check_params(self, params) -> None:
        """ValueError when this network cannot serve the decode parameters (``refine.require_dz``)."""
        from .refine import require_dz

        require_dz(params.depth_refine, self.config.dz_head)

    def forward(self, frame: RGBDFrame) -> RawOutputs:
        """Network forward on one frame; outputs in output pixels with u_frame = u_out * scale."""
        t0 = time.perf_counter()
        rgb, depth, _, _ = prepare_frame(frame.rgb, frame.depth, frame.K, self.config)
        h, w = depth.shape
        with torch.inference_mode():
            x = self.model.normalise(
                torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1)))[None],
                torch.from_numpy(depth)[None, None],
            )
            x = pad_to_multiple(x, self.config.pad_multiple)
            oh, ow = -(-h // OUTPUT_STRIDE), -(-w // OUTPUT_STRIDE)
            out = numpy_outputs(self.model(x), oh, ow)
        raw = frame_outputs(out, frame.size[0] / w, frame.size[1] / h)
        raw.forward_ms = (time.perf_counter() - t0) * 1000.0
        return raw


def frame_outputs(out: dict[str, np.ndarray], sx: float, sy: float) -> RawOutputs:
    """Network outputs (output pixels of the resized input) -> RawOutputs with u_frame = u * scale exactly.

    cv2.resize maps input pixel u_in to frame pixel (u_in + 0.5) sx - 0.5 (and v likewise with
    sy), and u_in = OUTPUT_STRIDE * u_out. With scale = OUTPUT_STRIDE * sx for both axes, an
    offset o at integer output row y becomes a o + (a - 1) y + (0.5 sy - 0.5) / scale vertically
    (a = sy / sx; 1 unless the input height was rounded) and o + (0.5 sx - 0.5) / scale
    horizontally: every center and keypoint lands on its exact frame pixel.
    """
    scale = OUTPUT_STRIDE * sx
    a = sy / sx
    rows = np.arange(out["reg"].shape[1], dtype=np.float64)[:, None]
    dx = np.float32((0.5 * sx - 0.5) / scale)
    dy = ((a - 1.0) * rows + (0.5 * sy - 0.5) / scale).astype(np.float32)  # (h, 1), per output row

    def fold(off: np.ndarray) -> np.ndarray:  # (C, h, w), channels alternate x, y
        res = off.astype(np.float32, copy=True)
        res[0::2] += dx
        res[1::2] = np.float32(a) * res[1::2] + dy
        return res

    kpt = {t: fold(out[f"kpt_{t}"]) for t in KEYPOINT_TYPES}
    return RawOutputs(hm=out["hm"], reg=fold(out["reg"]), w=out["w"], kpt=kpt, scale=float(scale), dz=out.get("dz"))
