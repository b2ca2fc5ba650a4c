"""Forward functions the app can run: the trained network, or the encoded labels.

``labels_forward`` writes the frame's ground-truth grasps as network outputs (the training
targets' encoder, ``decode.pipeline.encoded_labels``), so decode / PnP / metrics can be debugged
on labels alone, and the app has something to show before a checkpoint exists. (The ablation's
"oracle" is another thing: noisy ground-truth keypoints fed straight to PnP.)
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from kgn_viz.conventions import DEFAULT_K, DEFAULT_SIZE
from kgn_viz.decode.pipeline import encoded_labels
from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor
from kgn_viz.settings import DEFAULT_RUNTIME
from kgn_viz.types import RawOutputs, RGBDFrame

LABELS_STRIDE = 4  # the network's output stride, so the labels decode on the network's grid


def labels_forward(frame: RGBDFrame, keypoint_types=None) -> RawOutputs:
    """RawOutputs encoding the frame's ground truth (deterministic; ``decode.encoded_labels``);
    ``Predictor.forward``'s signature, every keypoint type whatever ``keypoint_types`` asks."""
    t0 = time.perf_counter()
    raw = encoded_labels(frame, LABELS_STRIDE)
    raw.forward_ms = (time.perf_counter() - t0) * 1e3
    return raw


def load_network(checkpoint: str | Path | None = None, warmup: bool = True, runtime: str = DEFAULT_RUNTIME):
    """Predictor.forward for the checkpoint (kgn_viz.network.predictor); raises with a clear message.

    ``warmup`` runs one forward on a blank 640 x 480 frame: torch's first call costs
    seconds (kernel selection), which would otherwise land on the first real frame. The
    app does this while the start scene is being generated. ``runtime``: auto | onnx | torch
    (kgn_viz.settings, the CLI's default).
    """
    path = Path(checkpoint) if checkpoint else Path(DEFAULT_CHECKPOINT)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    pred = Predictor.load(path, runtime=runtime)
    if warmup:
        W, H = DEFAULT_SIZE
        blank = RGBDFrame(np.zeros((H, W, 3), np.uint8), np.full((H, W), 0.7, np.float32), DEFAULT_K.copy(),
                          name="warmup")
        pred.forward(blank)
    return pred.forward
