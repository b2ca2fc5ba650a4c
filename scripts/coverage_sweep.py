"""Sweep decode settings for grasp coverage (GCR) on one split: one forward per view, many decodes.

    PYTHONPATH=. .venv/bin/python scripts/coverage_sweep.py --data /work/data/onnx_test \\
        [--checkpoint assets/kgn.pt] [--json out.json] [--config "threshold=0.2,nms_kernel=1" ...]

    ... --real /work/shared/data/kgn_demo/color_img_0.png /work/shared/data/real_dev/*.npz

Each --config is a comma-separated list of DecodeParams fields over the defaults (``DecodeParams()``,
what every command and the app use); the table prints GSR / GCR / OSR pooled over
views (kgn_viz.evaluate.views.evaluate, the same numbers `kgn-viz eval` prints) at the three tolerances.
With --real FILES (real RGB-D frames, measuring only) it prints instead, per config, the grasps on
those frames and how many land on an object / on the observed surface (kgn_viz.evaluate.real_frames.frame_report)
and, on frames with the original KGN's stored predictions, the share matching them at (2 cm, 30 deg).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import fields
from pathlib import Path

from kgn_viz.synth.dataset import list_views
from kgn_viz.decode.pipeline import decode
from kgn_viz.evaluate.views import PAPER, evaluate
from kgn_viz.evaluate.real_frames import frame_report
from kgn_viz.io.frames import load_frame
from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor
from kgn_viz.types import DecodeParams

DEFAULT_CONFIGS = [
    "",
    "threshold=0.2", "threshold=0.15", "threshold=0.1",
    "nms_kernel=1", "nms_kernel=1,threshold=0.2", "nms_kernel=1,threshold=0.4",
    "class_ratio=0.5", "class_ratio=0.3", "class_ratio=0.5,threshold=0.2",
    "nms_kernel=1,topk=300", "nms_kernel=1,topk=300,threshold=0.2",
]


class CachedForward:
    """Predictor.forward once per view (keyed by the frame's name); keeps only the box head."""

    def __init__(self, predictor: Predictor, keypoint_type: str = "box"):
        self.predictor, self.kpt, self.cache = predictor, keypoint_type, {}

    def forward(self, frame, keypoint_types=None):
        raw = self.cache.get(frame.name)
        if raw is None:
            raw = self.predictor.forward(frame, self.kpt)
            self.cache[frame.name] = raw
        return raw


def parse_config(text: str, base: DecodeParams) -> DecodeParams:
    types = {f.name: f.type for f in fields(DecodeParams)}
    kw = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        k, v = item.split("=")
        kw[k] = {"int": int, "float": float, "bool": lambda s: s.lower() in ("1", "true")}.get(types[k], str)(v)
    return base.with_(**kw)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--real", type=Path, nargs="*", default=None, help="real RGB-D files instead of --data")
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--config", action="append", default=None, help="DecodeParams overrides, e.g. nms_kernel=1,threshold=0.2")
    ap.add_argument("--gt-outputs", type=int, default=0,
                    help="no network: decode ground truth encoded as outputs at this stride (frame px per cell), the ceiling")
    ap.add_argument("--max-views", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    if a.real:
        return real_frames(a)
    views = list_views(a.data, split="test")
    views = views[: a.max_views] if a.max_views else views
    if a.gt_outputs:
        from types import SimpleNamespace

        from kgn_viz.ablation import gt_forward

        fwd = SimpleNamespace(forward=gt_forward(a.gt_outputs))
    else:
        fwd = CachedForward(Predictor.load(a.checkpoint))
    base = DecodeParams()
    paper = PAPER["single"]
    print(f"{len(views)} views of {a.data}{f', GT-encoded outputs at stride {a.gt_outputs}' if a.gt_outputs else ''}; paper GSR/GCR/OSR: " + "  ".join("/".join(f"{v:g}" for v in p) for p in paper))
    print(f"{'config':42s} {'det/view':>8s}  " + "  ".join(f"{'GSR/GCR/OSR @' + str(i):>18s}" for i in range(3)))
    results = []
    for text in a.config or DEFAULT_CONFIGS:
        params = parse_config(text, base)
        res = evaluate(views, fwd, params, progress=False)
        cells = "  ".join(f"{100 * r.gsr:5.1f}/{100 * r.gcr:5.1f}/{100 * r.osr:5.1f}" for r in res.overall)
        n = res.counts_mean.get("shown", 0.0)
        print(f"{text or 'default':42s} {n:8.1f}  {cells}", flush=True)
        results.append({"config": text, "detections_per_view": n, "overall": res.to_json()["overall"], "per_type": res.to_json()["per_type"]})
    if a.json:
        a.json.write_text(json.dumps(results, indent=1, default=float))


def real_frames(a) -> None:
    pred = Predictor.load(a.checkpoint)
    base = DecodeParams()
    frames = [load_frame(p) for p in a.real]
    raws = [pred.forward(f) for f in frames]
    print(f"{len(frames)} real frames: " + ", ".join(f.name for f in frames))
    print(f"{'config':42s} {'grasps':>6s} {'on object':>10s} {'KGN ref matched (2 cm, 30 deg)':>14s}")
    for text in a.config or DEFAULT_CONFIGS:
        params = parse_config(text, base)
        n = obj = ref_n = ref_m = 0
        for f, raw in zip(frames, raws):
            r = frame_report(f, decode(raw, f, params))
            n, obj = n + r["n_grasps"], obj + (r["on_object"] or 0)
            if "n_reference" in r:
                ref_n += r["n_reference"]
                ref_m += round(r["reference_matched"]["2cm_30deg"] * r["n_reference"])
        pct = lambda k, d: f"{100 * k / d:5.1f} %" if d else "  n/a"  # noqa: E731
        print(f"{text or 'default':42s} {n:6d} {pct(obj, n):>10s} {pct(ref_m, ref_n):>14s}", flush=True)


if __name__ == "__main__":
    main()
