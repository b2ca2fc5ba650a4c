"""Do two versions of the code decode alike? Decode frames with each preset, save every result, compare two saves.

    PYTHONPATH=/path/to/old/checkout .venv/bin/python scripts/decode_identity.py save old.npz \
        --sim data/cov_fresh10 --real /work/shared/data/real_dev --real /work/shared/data/kgn_demo
    .venv/bin/python scripts/decode_identity.py save new.npz --sim data/cov_fresh10 --real ...   # this checkout
    .venv/bin/python scripts/decode_identity.py compare old.npz new.npz

A speed-up of the decode counts as such only if ``compare`` finds the same kept grasps in the same order, the same
widths, scores and per-rule counts, and poses and success scores within ``--tol`` (docs/eval/holds_sixteenth_rule.txt).
The network's outputs are computed afresh by each run (its code is not what is compared). PYTHONPATH picks the
checkout: the editable install's finder comes after it.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

FLOAT_FIELDS = ("poses", "success")  # compared within --tol: summation order may change their last bits
EXACT_FIELDS = ("widths", "scores", "counts")


def save(out: Path, sims: list[str], reals: list[str], presets: list[str]) -> None:
    import kgn_viz
    from kgn_viz.decode.pipeline import decode
    from kgn_viz.evaluate.real_frames import frames_in
    from kgn_viz.io.frames import load_frame
    from kgn_viz.io.npz import load_npz
    from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor
    from kgn_viz.synth.dataset import list_views
    from holds_sweep import parse_variant  # presets with fields on top: hold+surface_points=48000

    print("kgn_viz from", kgn_viz.__file__, flush=True)
    pred = Predictor.load(DEFAULT_CHECKPOINT, runtime="auto")
    paths = [(p, load_npz) for d in sims for p in list_views(d, "test")]
    paths += [(p, load_frame) for p in frames_in([Path(d) for d in reals])]
    res, ms = {}, {p: [] for p in presets}
    for path, load in paths:
        frame = load(path)
        raw = pred.forward(frame)
        for preset in presets:
            t0 = time.perf_counter()
            g = decode(raw, frame, parse_variant(preset))
            ms[preset].append(time.perf_counter() - t0)
            key = f"{os.path.abspath(path)}|{preset}|"  # absolute: saves made from other folders compare
            res.update({key + "poses": g.poses, key + "widths": g.widths, key + "scores": g.scores,
                        key + "success": np.zeros(0) if g.success is None else g.success,
                        key + "counts": np.array(json.dumps(g.counts, sort_keys=True))})
    np.savez(out, **res)
    print(f"{len(paths)} frames to {out}; median decode " +
          ", ".join(f"{p} {np.median(v) * 1e3:.2f} ms" for p, v in ms.items()))


def compare(a_path: Path, b_path: Path, tol: float) -> int:
    a, b = np.load(a_path), np.load(b_path)
    if set(a.files) != set(b.files):
        print(f"different frames or presets: {len(set(a.files) ^ set(b.files))} arrays in one save only")
        return 1
    bad, worst = 0, dict.fromkeys(FLOAT_FIELDS, 0.0)
    for k in sorted(a.files):
        field = k.rsplit("|", 1)[1]
        x, y = a[k], b[k]
        if x.shape != y.shape:
            bad += 1
            print("differs in shape:", k, x.shape, y.shape)
            continue
        if field in FLOAT_FIELDS:
            d = float(np.abs(x - y).max()) if x.size else 0.0
            worst[field] = max(worst[field], d)
            same = d <= tol
        else:
            same = np.array_equal(x, y)
        if not same:
            bad += 1
            print("differs:", k)
    frames = len({k.split("|")[0] for k in a.files})
    print(f"{frames} frames, {len(a.files)} arrays: {bad} differ; largest difference "
          + ", ".join(f"{f} {v:.3g}" for f, v in worst.items()) + f" (tol {tol:g}; {', '.join(EXACT_FIELDS)} exact)")
    return int(bad > 0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("save")
    s.add_argument("out", type=Path)
    s.add_argument("--sim", action="append", default=[], help="a generated split: every test view")
    s.add_argument("--real", action="append", default=[], help="a folder of real frames")
    s.add_argument("--preset", action="append", default=None, help="default: coverage and hold; fields on top: hold+surface_points=48000")
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    c.add_argument("--tol", type=float, default=1e-9)
    args = ap.parse_args()
    if args.cmd == "save":
        save(args.out, args.sim, args.real, args.preset or ["coverage", "hold"])
    else:
        raise SystemExit(compare(args.a, args.b, args.tol))


if __name__ == "__main__":
    main()
