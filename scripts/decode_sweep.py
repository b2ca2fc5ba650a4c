"""Which decode defaults work best: depth refinement x workspace-filter settings on real and simulated frames.

    .venv/bin/python scripts/decode_sweep.py --real $REAL_DEV --real $KGN_DEMO \
        --sim data/filter_test [--checkpoint assets/kgn.pt] [--out docs/eval/decode_sweep.md]

One network forward per frame (cached), every setting decoded from the same outputs. Real frames:
grasp centers on an object (kgn_viz.evaluate.real_frames, as `kgn-viz eval --real`); simulation: pooled
GSR / GCR / OSR at (2 cm, 30 deg) on the split's test views (as `kgn-viz eval`). The setting the
CLI and the app use is DecodeParams() (marked "default").
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from kgn_viz.synth.dataset import list_views
from kgn_viz.decode.pipeline import decode
from kgn_viz.io.frames import load_frame
from kgn_viz.io.npz import load_npz
from kgn_viz.evaluate.metrics import compute_metrics
from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor
from kgn_viz.evaluate.real_frames import frame_report, frames_in
from kgn_viz.types import DecodeParams
from kgn_viz.decode.workspace import RULE_KEYS


def settings() -> list[tuple[str, DecodeParams]]:
    base = DecodeParams()
    out = []
    for ref in ("off", "surface", "learned"):
        out.append((f"{ref}, no filter", base.with_(depth_refine=ref, workspace=False)))
        for mh, ms in ((-0.01, -1.0), (0.0, -1.0), (0.0, 0.005), (0.0, 0.01), (0.01, 0.005)):
            name = f"{ref}, filter: center >= {mh * 100:g} cm" + ("" if ms < -0.5 else f", surface >= {ms * 100:g} cm")
            out.append((name, base.with_(depth_refine=ref, workspace=True, min_height=mh, min_surface_height=ms)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--real", action="append", type=Path, default=[], help="folder of real frames (repeatable)")
    ap.add_argument("--sim", type=Path, default=None, help="generated dataset (its test split)")
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--out", type=Path, default=None, help="also write the Markdown table here")
    a = ap.parse_args()

    pred = Predictor.load(a.checkpoint)
    real = [(f, pred.forward(f)) for f in map(load_frame, frames_in(a.real))]
    sim = [(f, pred.forward(f)) for f in map(load_npz, list_views(a.sim, "test"))] if a.sim else []
    default = DecodeParams()
    lines = [
        f"Checkpoint `{a.checkpoint}`; {len(real)} real frames ({', '.join(map(str, a.real))}); "
        f"{len(sim)} simulated test views ({a.sim}). Filter range {default.max_range:g} m, max height {default.max_height:g} m.\n",
        "| decode | real: on object / grasps | % | frames with >= 1 on object | removed by the filter | sim GSR / GCR / OSR % (2 cm, 30 deg) |",
        "|---|---|---|---|---|---|",
    ]
    for name, p in settings():
        on = n = frames = removed = 0
        for f, raw in real:
            r = frame_report(f, decode(raw, f, p))
            on, n, frames = on + r["on_object"], n + r["n_grasps"], frames + (r["on_object"] > 0)
            removed += sum(r["counts"].get(k, 0) for k in RULE_KEYS)
        c = np.zeros(6)
        for f, raw in sim:
            m = compute_metrics(decode(raw, f, p).poses, f.gt, 0.02, 30.0)
            c += (m.n_pred_matched, m.n_pred, m.n_gt_matched, m.n_gt, m.n_objects_success, m.n_objects)
        simcell = " / ".join(f"{100 * x / y:.1f}" for x, y in zip(c[::2], c[1::2])) if sim else "-"
        mark = " **(default)**" if p == default else ""
        lines.append(f"| {name}{mark} | {on} / {n} | {100 * on / max(n, 1):.1f} | {frames} of {len(real)} | {removed} | {simcell} |")
        print(lines[-1], flush=True)
    md = "\n".join(lines) + "\n"
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(md)
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
