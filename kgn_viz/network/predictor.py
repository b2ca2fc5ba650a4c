"""Load a KGN checkpoint and run the network on an RGBDFrame -> RawOutputs (numpy).

The network is the slow step; callers cache the RawOutputs and re-decode them
(``kgn_viz.decode.pipeline``) whenever a decode/PnP setting changes. It runs through ONNX Runtime
when available (``runtime="auto"``, kgn_viz.network.onnx), else PyTorch; both take the same
numpy input and agree within 1e-4. The ONNX session is a snapshot of the weights at load
time: a Predictor is for inference, training uses the model directly.

``forward(frame, keypoint_types=...)`` computes only the keypoint heads asked for (a command
that decodes one type skips the other two heads); without it every head runs, so a caller can
switch the keypoint type on cached outputs (the app does).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from kgn_viz.keypoints import KEYPOINT_TYPES
from kgn_viz.network.model import KGN, OUTPUT_STRIDE, ModelConfig, network_input, numpy_outputs, prepare_frame
from kgn_viz.network.int8 import Int8Graphs
from kgn_viz.network.onnx import OnnxNetwork, RuntimeUnavailable
from kgn_viz.types import require_dz
from kgn_viz.settings import DEFAULT_CHECKPOINT, DEFAULT_RUNTIME, check_runtime
from kgn_viz.types import RawOutputs, RGBDFrame



class CheckpointError(FileNotFoundError):
    """A missing or unreadable checkpoint; the message says what to do."""


class Predictor:
    # One intra-op thread: on a 2-core machine a 2-thread forward is faster only when the
    # CPU is idle (26 vs 37 ms) and several times slower when other processes compete for it
    # (OpenMP workers spin or sleep at every op); one thread stays at >= 15 FPS either way.
    # The same holds for ONNX Runtime's intra-op pool (onnx_runtime.OnnxNetwork).
    def __init__(self, model: KGN, meta: dict | None = None, threads: int | None = 1,
                 runtime: str = DEFAULT_RUNTIME):
        self.model = model.eval()
        self.config: ModelConfig = model.config
        self.meta = meta or {}
        if threads:
            torch.set_num_threads(threads)
            # numpy's BLAS too: its threads spin after each small call of the decode (plane fit,
            # PnP) and doubled a frame's CPU time, taking the core the network needs next.
            threadpool_limits(threads, user_api="blas")
        self.threads = threads
        self.onnx: OnnxNetwork | None = None  # every head
        self._onnx_subsets: dict[tuple[str, ...], OnnxNetwork] = {}  # fewer heads, made on first use
        self.int8: Int8Graphs | None = None  # set when the sessions run the int8 graph
        self.runtime_note = ""  # why "auto" fell back (to float32 or PyTorch), if it did
        if check_runtime(runtime) == "torch":
            return
        if runtime in ("auto", "int8"):
            try:  # auto: int8 only where it ships ready (the shipped weights); int8: quantize if need be
                found = Int8Graphs.shipped(self.model, threads) if runtime == "auto" else Int8Graphs.any(self.model,
                                                                                                         threads)
            except Exception as e:  # an int8 graph this ONNX Runtime cannot run, a quantizer failure
                if runtime == "int8":
                    raise RuntimeUnavailable(f"cannot run this network in ONNX Runtime (int8): {e}") from e
                found, self.runtime_note = None, f"float32: the int8 graph failed ({e})"
            if found is not None:
                self.int8, self.onnx = found
                return
        try:
            self.onnx = OnnxNetwork.from_model(self.model, threads)
        except Exception as e:  # no onnxruntime/onnx, or an export the runtime rejects
            if runtime != "auto":
                raise RuntimeUnavailable(f"cannot run this network in ONNX Runtime ({runtime}): {e}") from e
            self.runtime_note = f"PyTorch fallback: {e}"

    @property
    def runtime(self) -> str:
        """The runtime in use: "onnx-int8", "onnx" (float) or "torch"."""
        return "torch" if self.onnx is None else ("onnx-int8" if self.int8 is not None else "onnx")

    @classmethod
    def load(cls, ckpt_path: str | Path = DEFAULT_CHECKPOINT, threads: int | None = 1,
             runtime: str = DEFAULT_RUNTIME) -> "Predictor":
        path = Path(ckpt_path)
        if not path.is_file():
            hint = (
                "the shipped checkpoint is assets/kgn.pt in the repository; "
                "train one with `kgn-viz train --data DIR --out runs/X` and pass its ckpt_latest.pt"
            )
            raise CheckpointError(f"no KGN checkpoint at {path} ({hint})")
        try:
            ck = torch.load(path, map_location="cpu", weights_only=True)  # a checkpoint must not be able to run code
            model = KGN(ModelConfig(**ck["config"]))
            model.load_state_dict(ck["model"])
        except Exception as e:
            raise CheckpointError(f"{path}: not a readable kgn-viz checkpoint ({e})") from e
        meta = {k: v for k, v in ck.items() if k not in ("model", "optimizer")}
        return cls(model, meta, threads, runtime)

    def check_params(self, params) -> None:
        """ValueError when this network cannot serve the decode parameters (``refine.require_dz``)."""
        require_dz(params.depth_refine, self.config.dz_head)

    def _onnx_for(self, heads: tuple[str, ...]) -> OnnxNetwork:
        if heads == tuple(self.model.heads.keys()):
            return self.onnx
        if heads not in self._onnx_subsets:
            self._onnx_subsets[heads] = (self.int8.subset(heads) if self.int8 is not None
                                         else OnnxNetwork.from_model(self.model, self.threads, heads))
        return self._onnx_subsets[heads]

    def forward(self, frame: RGBDFrame, keypoint_types=None) -> RawOutputs:
        """Network forward on one frame; outputs in output pixels with u_frame = u_out * scale.

        ``keypoint_types``: a type or types whose keypoint heads to compute (None: all three)."""
        t0 = time.perf_counter()
        heads = self.model.heads_for(keypoint_types)
        rgb, depth, _, _ = prepare_frame(frame.rgb, frame.depth, frame.K, self.config)
        h, w = depth.shape
        x = network_input(rgb, depth, self.config.pad_multiple)
        oh, ow = -(-h // OUTPUT_STRIDE), -(-w // OUTPUT_STRIDE)
        t1 = time.perf_counter()
        if self.onnx is not None:
            out = {k: v[0, :, :oh, :ow] for k, v in self._onnx_for(heads)(x).items()}
        else:
            with torch.inference_mode():
                out = numpy_outputs(self.model(torch.from_numpy(x), heads), oh, ow)
        raw = frame_outputs(out, frame.size[0] / w, frame.size[1] / h)
        t2 = time.perf_counter()
        raw.forward_ms = (t2 - t0) * 1000.0
        raw.stage_ms = {"preprocess": (t1 - t0) * 1e3, "forward": (t2 - t1) * 1e3}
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

    kpt = {t: fold(out[f"kpt_{t}"]) for t in KEYPOINT_TYPES if f"kpt_{t}" in out}
    return RawOutputs(hm=out["hm"], reg=fold(out["reg"]), w=out["w"], kpt=kpt, scale=float(scale), dz=out.get("dz"))
