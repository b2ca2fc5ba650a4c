"""Ablation cost per view: every valid keypoint/solver pair decoded + scored, and the oracle.

    .venv/bin/python benchmarks/bench_ablate.py [--data data/single_test200] [--views 20]

Network side: RawOutputs built from each view's ground truth (targets -> raw_from_targets,
stride 4, threshold 0.3, top-k 100), so the detection count is realistic without a
checkpoint; the network forward itself is not included (it runs once per view whatever
the grid size). Prints medians in ms per view. Without --data, fabricated views are used.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=Path("data/single_test200"))
    ap.add_argument("--views", type=int, default=20)
    args = ap.parse_args()

    import numpy as np

    from kgn_viz import ablation
    from kgn_viz.decode.pipeline import encoded_labels
    from kgn_viz.io.npz import load_npz
    from kgn_viz.types import DecodeParams

    if (args.data / "split.json").exists():
        from kgn_viz.synth.dataset import list_views

        frames = [load_npz(p) for p in list_views(args.data, "test")[: args.views]]
        src = f"{args.data} (test)"
    else:
        import sys

        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from test_ablation import _fake_frame  # noqa: E402

        rng = np.random.default_rng(0)
        frames = [_fake_frame(rng, n=200) for _ in range(args.views)]
        src = "fabricated"

    grid_ms, n_det, oracle_ms = [], [], []
    params = DecodeParams()
    for f in frames:
        raw = encoded_labels(f, 4)
        t0 = time.perf_counter()
        rows = ablation.ablate_frame(raw, f, params)
        grid_ms.append((time.perf_counter() - t0) * 1e3)
        n_det.append(next(r for r in rows if r.pair == ("box", "IPPE")).n_inputs)
        sweep = ablation.OracleSweep(seed=0)
        t0 = time.perf_counter()
        sweep.add(f.gt, f.K)
        oracle_ms.append((time.perf_counter() - t0) * 1e3)
    n_pairs = sum(p.valid for p in ablation.grid())
    n_gt = statistics.median(len(f.gt) for f in frames)
    print(f"source: {src}, {len(frames)} views, median GT grasps/view {n_gt:.0f}, median detections {statistics.median(n_det):.0f}")
    print(f"network grid ({n_pairs} pairs, decode+PnP+metrics): median {statistics.median(grid_ms):.1f} ms/view")
    print(f"oracle ({n_pairs} pairs x {len(ablation.DEFAULT_NOISE_PX)} noise levels, "
          f"<= {ablation.ORACLE_MAX_GRASPS} grasps): median {statistics.median(oracle_ms):.1f} ms/view")


if __name__ == "__main__":
    main()
