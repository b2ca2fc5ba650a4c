"""(Re)write the shipped example recording, recordings/example.rrd.

    .venv/bin/python scripts/write_example.py [PATH [CHECKPOINT]]

Generator views, each decoded with the slider moves of EXAMPLE_STEPS. Raw outputs come from
the network when a checkpoint loads, else from the encoded ground truth (an oracle network);
the recording's note says which.
"""

from __future__ import annotations

import sys
from pathlib import Path

from kgn_viz.decode.pipeline import decode, encoded_labels
from kgn_viz.evaluate.metrics import compute_metrics
from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor
from kgn_viz.recording.recorder import EXAMPLE_DIR, Recorder
from kgn_viz.synth.scene import generate_scene
from kgn_viz.types import DecodeParams

EXAMPLE_STEPS = (
    ("paper defaults", {}),
    ("threshold 0.5", {"threshold": 0.5}),
    ("threshold 0.1", {"threshold": 0.1}),
    ("top-k 20", {"topk": 20}),
    ("EPNP (biased with 4 points)", {"solver": "EPNP"}),
    ("tetra keypoints, P3P", {"keypoint_type": "tetra", "solver": "P3P"}),
    ("tail keypoints, IPPE", {"keypoint_type": "tail", "solver": "IPPE"}),
    ("box, depth refinement (paper, surface)", {"depth_refine": "surface"}),
    ("box, learned depth refinement", {"depth_refine": "learned"}),
)


def write_example(path: str | Path = EXAMPLE_DIR / "example.rrd", checkpoint=None, views: int = 2,
                  seed: int = 7) -> Path:
    """Record the example: ``views`` generator views, each decoded with EXAMPLE_STEPS."""
    _, frames = generate_scene(seed=seed, index=0, mode="single", density=(10, 30), n_views=views)
    forward, kind = None, "oracle (ground truth encoded as network outputs; no checkpoint loaded)"
    try:
        pred = Predictor.load(checkpoint or DEFAULT_CHECKPOINT)
        forward, kind = pred.forward, f"network ({Path(checkpoint or DEFAULT_CHECKPOINT).name})"
    except Exception:
        pass
    path = Path(path)
    if path.exists():
        path.unlink()
    d, theta = 0.02, 30.0
    with Recorder(path, source="example") as rec:
        rec.log_note(
            "## kgn-viz example recording\n\n"
            f"Generator scene (seed {seed}, single object), {views} views; raw outputs: {kind}.\n\n"
            "Scrub the **decode** timeline to replay slider moves: "
            + "; ".join(f"{i}: {label}" for i, (label, _) in enumerate(EXAMPLE_STEPS))
            + f". Metrics at ({d * 100:g} cm, {theta:g} deg). Predictions: green = matched, red = not; "
            "ground truth: light blue = covered by a prediction, blue = not.\n"
        )
        for i, f in enumerate(frames):
            raw = forward(f) if forward is not None else encoded_labels(f, 4)
            rec.log_frame(f, raw, i)
            for _, change in EXAMPLE_STEPS:
                params = DecodeParams(**change)
                g = decode(raw, f, params)
                rec.log_decode(f, g, params, compute_metrics(g.poses, f.gt, d, theta))
    return path


if __name__ == "__main__":
    out = write_example(*(sys.argv[1:2] or [EXAMPLE_DIR / "example.rrd"]),
                        checkpoint=sys.argv[2] if len(sys.argv) > 2 else None)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")
