"""Regenerate tests/data/kgn_original/decode/: golden data of the ORIGINAL KGN pipeline's
preprocessing, decoding and pose recovery, for tests/test_original_decode.py.

Dev tool, not part of the package. It runs the reference harness beside the shared facts
(``../shared/kgn_original/harness.py``, which imports the original ivalab/KGN code at run time)
in a subprocess; nothing of the original code or the harness is copied here::

    export KGN_ORIG_SRC=/tmp/kgn_orig_src     # extracted ivalab/KGN checkout (see the harness docstring)
    nice -n 19 .venv/bin/python scripts/make_original_golden_decode.py [--work DIR] [--ckpt-dir DIR]

The interpreter needs the project's packages plus pyrr, progress and easydict (the original's
imports; not project dependencies). Steps:

1. ``harness.py make-ckpt --version v1|v2``: its seeded random checkpoints (seed 317, original
   format), unless ``--ckpt-dir`` already holds ``kgnv1_random.pth`` / ``kgnv2_random.pth``.
2. Two frames: KGN demo frame 0 (640x480) and ``crop``, a 601x451 crop of it (odd sizes, so the
   ``--keep_res`` border is uneven: 4/3 px left/right, 15/14 px top/bottom) with the principal
   point shifted by the crop offset. The test rebuilds the crop from ``assets/kgn_demo``.
3. ``harness.py run`` for v1 (demo option set, refinement inert), v1 with
   ``--kpts_hm_thresh 0.1`` (refinement on) and 0.5 (partly on) and v2, on both frames.
4. Packs one ``<version>_<frame>.npz`` per network run (v1 and v1-refine share the heads):

   * ``head_hm``, ``head_hm_kpts``: the full raw logits (C, H, W) float32 (top-K reads all of them);
   * the other heads (``w``, ``kpts_center_offset``, ``reg``, ``scales``, ``kpts_offset``) only at
     the pixels a decode can read, ``sparse_pix`` (flat y*W+x, a generous superset: the pixels of
     the top 300 class-pixel centre scores and of the top 200 of each ``hm_kpts`` channel),
     ``sparse_<head>`` (C, n); the test fills every other pixel with NaN, so reading a wrong pixel
     shows;
   * the network input as checks only: per-channel sum and sum of squares (float64), its shape,
     two 40x40 corner windows (border + frame) and 4000 seeded sample pixels;
   * per decode variant ``<variant>__*`` (``off`` / ``refine`` for v1, ``off`` for v2): the
     original's detections before (``dets_out``, output pixels, after refinement) and after
     post-processing (``dets_img``), and everything ``KeypointGraspNet.generate`` returned
     (poses, quaternions xyzw, locations, widths, image keypoints and centres, scores, OpenCV
     reprojection errors) plus the demo's 0.9 m mask, poses and widths + 0.05.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HARNESS = ROOT.parent / "shared" / "kgn_original" / "harness.py"
DEMO = ROOT / "assets" / "kgn_demo"
OUT = ROOT / "tests" / "data" / "kgn_original" / "decode"

# The non-640x480 frame: demo frame 0 cut to 601 x 451 from (x0, y0).
CROP = {"x0": 13, "y0": 17, "w": 601, "h": 451}
CASES = [  # (version, variant, extra original opts)
    ("v1", "off", ""),
    ("v1", "refine", "--kpts_hm_thresh 0.1"),  # refinement on: every keypoint snaps to a candidate
    ("v1", "refine05", "--kpts_hm_thresh 0.5"),  # channels with no candidate > 0.5 keep the regressed keypoint
    ("v2", "off", ""),
]
SPARSE_HEADS = ("w", "kpts_center_offset", "reg", "scales", "kpts_offset")


def crop_frame(demo_dir: Path = DEMO, crop: dict = CROP):
    """(bgr uint8, depth float64 m, K 3x3) of the deterministic crop of demo frame 0."""
    bgr = cv2.imread(str(demo_dir / "color_img_0.png"), cv2.IMREAD_COLOR)
    depth = np.load(demo_dir / "depth_raw_0.npy")
    K = np.array(np.load(demo_dir / "poses_0.npz")["intrinsic"], dtype=np.float64)
    x0, y0, w, h = crop["x0"], crop["y0"], crop["w"], crop["h"]
    K2 = K.copy()
    K2[0, 2] -= x0
    K2[1, 2] -= y0
    return bgr[y0:y0 + h, x0:x0 + w].copy(), depth[y0:y0 + h, x0:x0 + w].copy(), K2


def harness(args: list[str], env: dict) -> None:
    cmd = [sys.executable, str(HARNESS)] + args
    print("  $", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, env=env)


def input_checks(x: np.ndarray, seed: int = 0) -> dict:
    """Compact checks of the (1, C, Hp, Wp) network input."""
    x = x[0]
    C, Hp, Wp = x.shape
    rng = np.random.default_rng(seed)
    ys, xs = rng.integers(0, Hp, 4000), rng.integers(0, Wp, 4000)
    x64 = x.astype(np.float64)
    return {
        "input_shape": np.array(x.shape),
        "input_sum": x64.sum(axis=(1, 2)),
        "input_sumsq": (x64 ** 2).sum(axis=(1, 2)),
        "input_tl": x[:, :40, :40].copy(),
        "input_br": x[:, -40:, -40:].copy(),
        "input_sample_yx": np.stack([ys, xs], 1).astype(np.int32),
        "input_sample": x[:, ys, xs].T.copy(),
    }


def needed_pixels(raw, n_center: int = 300, n_kpts: int = 200) -> np.ndarray:
    hm = raw["raw_hm"][0]
    C, H, W = hm.shape
    order = np.argsort(-hm.ravel(), kind="stable")[:n_center]  # logits: same order as sigmoid
    pix = set((order % (H * W)).tolist())
    if "raw_hm_kpts" in raw.files:
        for ch in raw["raw_hm_kpts"][0]:
            pix.update(np.argsort(-ch.ravel(), kind="stable")[:n_kpts].tolist())
    return np.array(sorted(pix), dtype=np.int64)


def pack(version: str, frame: str, tags: dict[str, str], work: Path, frame_info: dict) -> Path:
    first = np.load(work / f"{tags[next(iter(tags))]}_raw.npz")
    out = {}
    hm = first["raw_hm"][0]
    C, H, W = hm.shape
    out["head_hm"] = hm.astype(np.float32)
    if "raw_hm_kpts" in first.files:
        out["head_hm_kpts"] = first["raw_hm_kpts"][0].astype(np.float32)
    pix = needed_pixels(first)
    out["sparse_pix"] = pix
    for h in SPARSE_HEADS:
        if f"raw_{h}" in first.files:
            a = first[f"raw_{h}"][0]
            out[f"sparse_{h}"] = a.reshape(a.shape[0], -1)[:, pix].astype(np.float32)
    out["head_shape"] = np.array([H, W])
    out["heads_json"] = first["heads"]
    out.update(input_checks(first["input"]))
    out["meta_c"], out["meta_s"] = first["meta_c"], first["meta_s"]
    out["meta_out_height"], out["meta_out_width"] = first["meta_out_height"], first["meta_out_width"]
    for variant, tag in tags.items():
        raw = np.load(work / f"{tag}_raw.npz")
        gr = np.load(work / f"{tag}_grasps.npz")
        for k in raw.files:  # every variant must see the same network output
            if k.startswith("raw_"):
                assert np.array_equal(raw[k], first[k]), (tag, k)
        out[f"{variant}__dets_out"] = raw["dets_out"].astype(np.float32)
        out[f"{variant}__dets_img"] = raw["dets_img"].astype(np.float32)
        for k in ("poses", "quaternions_xyzw", "locations", "widths", "kpts_img", "centers_img", "scores",
                  "reproj_errors", "demo_keep", "demo_poses", "demo_widths"):
            out[f"{variant}__{k}"] = np.asarray(gr[k])
        out[f"{variant}__log"] = np.array((work / f"{tag}_log.txt").read_text()[-4000:])
    out["intrinsic"] = frame_info["K"]
    out["frame_json"] = np.array(json.dumps(frame_info["desc"]))
    out["provenance_json"] = np.array(json.dumps({
        "harness_sha256": hashlib.sha256(HARNESS.read_bytes()).hexdigest(),
        "original": "ivalab/KGN 3ce3767 (FACTS.md)", "version": version, "frame": frame,
        "variants": {v: CASES_OPTS[(version, v)] for v in tags},
        "script": "scripts/make_original_golden_decode.py",
    }))
    path = OUT / f"{version}_{frame}.npz"
    np.savez_compressed(path, **out)
    print(f"  wrote {path.relative_to(ROOT)} ({path.stat().st_size / 1e6:.2f} MB)")
    return path


CASES_OPTS = {(v, var): opt for v, var, opt in CASES}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default=None, help="scratch folder (default: a new temp folder)")
    ap.add_argument("--ckpt-dir", default=None, help="folder with kgnv1_random.pth / kgnv2_random.pth to reuse")
    ap.add_argument("--versions", default="v1,v2", help="which versions to (re)make, comma-separated")
    ap.add_argument("--src", default=os.environ.get("KGN_ORIG_SRC", os.path.join(tempfile.gettempdir(), "kgn_orig_src")))
    a = ap.parse_args(argv)
    work = Path(a.work or tempfile.mkdtemp(prefix="kgn_golden_decode_"))
    work.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, KGN_ORIG_SRC=a.src, KGN_ORIG_OUT=str(work))
    common = ["--out-dir", str(work), "--src", a.src]
    ckpt = {}
    for v in ("v1", "v2"):
        p = Path(a.ckpt_dir or work) / f"kgn{v}_random.pth"
        if not p.exists():
            harness(["make-ckpt", "--version", v, "--ckpt", str(p)] + common, env)
        ckpt[v] = p
    bgr, depth, K2 = crop_frame()
    cdir = work / "crop"
    cdir.mkdir(exist_ok=True)
    cv2.imwrite(str(cdir / "color.png"), bgr)
    np.save(cdir / "depth.npy", depth)
    np.savetxt(cdir / "K.txt", K2, fmt="%.17g")
    K0 = np.array(np.load(DEMO / "poses_0.npz")["intrinsic"], dtype=np.float64)
    frames = {
        "frame0": (["--frame", "0"], {"K": K0, "desc": {"source": "assets/kgn_demo frame 0", "size": [640, 480]}}),
        "crop": (["--rgb", str(cdir / "color.png"), "--depth", str(cdir / "depth.npy"), "--intrinsic", str(cdir / "K.txt")],
                 {"K": K2, "desc": {"source": "assets/kgn_demo frame 0", "crop": CROP,
                                    "size": [CROP["w"], CROP["h"]]}}),
    }
    OUT.mkdir(parents=True, exist_ok=True)
    for fname, (fargs, info) in frames.items():
        for version in a.versions.split(","):
            tags = {}
            for v, variant, opt in CASES:
                if v != version:
                    continue
                tag = f"{version}_{variant}_{fname}"
                extra = [f"--opt={opt}"] if opt else []
                harness(["run", "--version", version, "--ckpt", str(ckpt[version]), "--tag", tag] + fargs + extra + common, env)
                tags[variant] = tag
            pack(version, fname, tags, work, info)
    return 0


if __name__ == "__main__":
    sys.exit(main())
