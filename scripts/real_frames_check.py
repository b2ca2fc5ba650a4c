"""On-object shares of a checkpoint on the real development frames (measuring only, never training).

Run: .venv/bin/python scripts/real_frames_check.py CKPT [learned,surface,off]
Per frame and pooled, box + IPPE, threshold 0.3, top-k 100: `on_obj` is
`evaluate.real_frame_report` (what `kgn-viz predict --report` prints: center within 2 cm of a
point more than 1 cm above the RANSAC table plane); `seg_on` (frames with a segmentation) is
the issue-11 rule: the center projects into a 5 x 5 window holding an object pixel (seg >= 0)
and its depth lies from 3 cm in front of the window's median depth to 10 cm behind it.
`kgn-viz eval --real` is the product's version of this check.
"""
import sys
from pathlib import Path

import numpy as np

from kgn_viz.io import load_frame
from kgn_viz.predictor import Predictor
from kgn_viz.decode import decode
from kgn_viz.types import DecodeParams
from kgn_viz.evaluate import real_frame_report
from kgn_viz.conventions import project_points

# ../shared next to the checkout (a worktree one level deeper looks one level further up).
_REPO = Path(__file__).resolve().parents[1]
SHARED = next((p / "shared" / "data" for p in (_REPO.parent, _REPO.parent.parent) if (p / "shared" / "data").is_dir()),
              _REPO.parent / "shared" / "data")

ck = sys.argv[1]
modes = sys.argv[2].split(",") if len(sys.argv) > 2 else ["learned", "surface", "off"]
pred = Predictor.load(ck)
frames = [load_frame(f) for f in sorted((SHARED / "real_dev").glob("*.npz"))]
frames += [load_frame(SHARED / "kgn_demo", index=i) for i in (0, 1)]
for mode in modes:
    if mode == "learned" and not pred.config.dz_head:
        continue
    params = DecodeParams(threshold=0.3, topk=100, keypoint_type="box", solver="IPPE", orientation_check=True, depth_refine=mode)
    tot = onobj = segtot = segon = 0
    rows = []
    for f in frames:
        raw = pred.forward(f)
        g = decode(raw, f, params)
        r = real_frame_report(f, g)
        tot += r["n_grasps"]; onobj += r["on_object"]
        s = ""
        if f.seg is not None and len(g):
            c = g.poses[:, :3, 3]
            uv = np.round(project_points(c, f.K)).astype(int)
            H, W = f.depth.shape
            ok = 0
            for (u, v), z in zip(uv, c[:, 2]):
                if not (0 <= u < W and 0 <= v < H):
                    continue
                win = (slice(max(0, v - 2), v + 3), slice(max(0, u - 2), u + 3))
                d = f.depth[win]; sg = f.seg[win]
                if (sg >= 0).any() and (d > 0).any():
                    med = np.median(d[d > 0])
                    if med - 0.03 <= z <= med + 0.10:
                        ok += 1
            segtot += len(g); segon += ok
            s = f" seg_on {ok}/{len(g)}"
        ref = f" ref_match {r.get('frac_pred_matching_ref', float('nan')):.2f} ref_cov {r.get('frac_ref_covered', float('nan')):.2f}" if "n_reference" in r else ""
        rows.append(f"  {f.name:24s} n {r['n_grasps']:3d} on_obj {r['on_object']:3d}{s}{ref}")
    print(f"{ck} [{mode}] pooled on_object {onobj}/{tot} = {onobj / max(1, tot):.2f}; seg-frames on-object {segon}/{segtot} = {segon / max(1, segtot):.2f}")
    print("\n".join(rows))
