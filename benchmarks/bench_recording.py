"""Bytes and time per frame and per decode step of a kgn-viz rerun recording (medians).

    .venv/bin/python benchmarks/bench_recording.py [--frames 5] [--steps 40] [--checkpoint assets/kgn.pt]
    .venv/bin/python benchmarks/bench_recording.py --source demo --random-net   # real RealSense frames

Frames are generator views (640 x 480, multi-object scene, test-density ground truth). Raw
outputs come from the network when a checkpoint loads, else from the encoded ground truth
(oracle). Each decode step moves a slider (top-k 100 -> 60 and back, threshold 0, orientation
check off so ~top-k grasps reach PnP) and is flushed on its own, as in the app where decodes are
human-paced. A keypoint-type switch (which re-sends the AnnotationContexts and the ground-truth
keypoints) is measured separately.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--mode", default="multi", help="generator scene mode: single | multi")
    ap.add_argument("--source", default="generator", help="generator | demo (the real KGN demo frames, no GT)")
    ap.add_argument("--random-net", action="store_true", help="random-weight network outputs (noisy heatmaps)")
    a = ap.parse_args()

    import numpy as np

    from kgn_viz.decode.pipeline import decode, encoded_labels
    from kgn_viz.evaluate.metrics import compute_metrics
    from kgn_viz.recording.recorder import Recorder
    from kgn_viz.synth.scene import generate_scene
    from kgn_viz.types import DecodeParams

    t0 = time.perf_counter()
    if a.source == "demo":
        from kgn_viz.io.sources import find_demo_dir
        from kgn_viz.io.frames import load_frame

        demo = find_demo_dir()
        frames = [load_frame(demo / f"color_img_{i}.png") for i in range(2)]
        print(f"real KGN demo frames: {len(frames)} (no ground truth)")
    else:
        _, frames = generate_scene(seed=0, index=0, mode=a.mode, density=(10, 30), n_views=a.frames)
        print(f"generated {len(frames)} views in {time.perf_counter() - t0:.1f} s; "
              f"{len(frames[0].gt)} GT grasps in view 0")

    forward = None
    try:
        from kgn_viz.network.model import build_model
        from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor

        if a.random_net:
            forward, kind = Predictor(build_model("compact")).forward, "random-weight network"
        else:
            forward, kind = Predictor.load(a.checkpoint or DEFAULT_CHECKPOINT).forward, "network"
    except Exception as e:  # no checkpoint yet: oracle outputs keep the benchmark usable
        kind = f"oracle ({type(e).__name__})"
    if forward is None and frames[0].gt is None:
        raise SystemExit("the demo frames have no ground truth for oracle outputs: pass --random-net or a checkpoint")

    def raw_for(f):
        if forward is not None:
            return forward(f)
        return encoded_labels(f, 4)

    raws = [raw_for(f) for f in frames]
    print(f"raw outputs: {kind}, heatmap {raws[0].hm.shape}")

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        rec = Recorder(path, source="bench")
        size0 = rec.bytes_written()
        frame_bytes, frame_ms, step_bytes, step_ms, switch_bytes = [], [], [], [], []
        step = 0
        for i, (f, raw) in enumerate(zip(frames, raws)):
            s = rec.bytes_written()
            t = time.perf_counter()
            rec.log_frame(f, raw, i)
            frame_ms.append((time.perf_counter() - t) * 1e3)
            frame_bytes.append(rec.bytes_written() - s)
            for k in range(a.steps // len(frames) + 1):
                topk = 100 - 10 * (k % 5)
                params = DecodeParams(threshold=0.0, topk=topk, orientation_check=False)
                g = decode(raw, f, params)
                m = compute_metrics(g.poses, f.gt, 0.02, 30.0) if f.gt is not None else None
                s = rec.bytes_written()
                t = time.perf_counter()
                rec.log_decode(f, g, params, m, step)
                dt = (time.perf_counter() - t) * 1e3
                b = rec.bytes_written() - s
                step += 1
                if k == 0:  # first decode of a frame also draws its GT keypoints
                    continue
                step_ms.append(dt)
                step_bytes.append(b)
            # a keypoint-type switch
            params = DecodeParams(threshold=0.0, topk=100, orientation_check=False, keypoint_type="tail")
            g = decode(raw, f, params)
            s = rec.bytes_written()
            rec.log_decode(f, g, params, compute_metrics(g.poses, f.gt, 0.02, 30.0) if f.gt is not None else None, step)
            switch_bytes.append(rec.bytes_written() - s)
            step += 1
        rec.close()
        total = path.stat().st_size

    med = statistics.median
    print(f"header + blueprint: {size0 / 1e3:.1f} kB")
    print(f"per frame (rgb, depth float32, heatmap overlay + per-class stack, GT strips): "
          f"median {med(frame_bytes) / 1e6:.3f} MB, log_frame median {med(frame_ms):.1f} ms")
    print(f"per decode step (~100 grasps: keypoints, centers, strips, GT colours, metrics, counts, text): "
          f"median {med(step_bytes) / 1e3:.1f} kB, mean {statistics.mean(step_bytes) / 1e3:.1f} kB, "
          f"log_decode median {med(step_ms):.2f} ms")
    print(f"keypoint-type switch step (contexts + GT keypoints re-sent): median {med(switch_bytes) / 1e3:.1f} kB")
    print(f"file after {len(frames)} frames and {step} decode steps: {total / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
