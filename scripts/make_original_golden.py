#!/usr/bin/env python3
"""Regenerate tests/data/kgn_original: golden outputs of the ORIGINAL KGN code on kgn-viz's
seeded checkpoints (dev tool; needs ../shared/kgn_original/harness.py and the extracted
ivalab/KGN source, neither of which the package or the tests import).

    export KGN_ORIG_SRC=/tmp/kgn_orig_src          # extracted ivalab/KGN (see harness.py)
    nice -n 19 .venv/bin/python scripts/make_original_golden.py [--work DIR] [--keep-raw]

The harness's interpreter needs pyrr, progress and easydict (not kgn-viz dependencies).

Steps: (1) devkit.original_seeded writes the v1 (demo option set: RGD, refinement
heads) and v2 checkpoints in the original format; (2) the frames of frames.json are written
(demo frame 0 as it is, and a crop of demo frame 1 to an odd size with its intrinsics
shifted); (3) ``harness.py run`` runs the original demo pipeline on each (checkpoint, frame):
v1, v1 with keypoint refinement on (``--kpts_hm_thresh 0.1``), v2; (4) the harness's
``<tag>_raw.npz`` / ``<tag>_grasps.npz`` are cut down to the compact files described in
tests/data/kgn_original/README.md.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from devkit.original_seeded import (  # noqa: E402
    DEFAULT_SEED, golden_frame, state_dict_digest, write_seeded_checkpoint)

OUT = REPO / "tests" / "data" / "kgn_original"
SHARED = REPO.parent / "shared"
# runs: (name, checkpoint version, extra original options)
RUNS = [("v1", "v1", ""), ("v1_refine", "v1", "--kpts_hm_thresh 0.1"), ("v2", "v2", "")]
N_SPARSE = 400      # class-pixel entries of hm whose pixels get every head's channels stored
CROP = 12           # crop windows: CROP x CROP output pixels, all channels
INPUT_CROP = 24     # network-input windows (input pixels)


def load_frames_spec() -> dict:
    return json.loads((OUT / "frames.json").read_text())


def windows(h: int, w: int, n: int) -> dict[str, tuple[int, int]]:
    """Top-left corners of the stored windows: the top-left corner (border) and the centre."""
    return {"tl": (0, 0), "c": (h // 2 - n // 2, w // 2 - n // 2)}


def compact(raw: dict, grasps: dict, run: str, frame: str, ckpt: Path, opts: str) -> tuple[dict, dict]:
    heads = json.loads(str(raw["heads"]))
    hm = raw["raw_hm"]
    C, Ho, Wo = hm.shape[1:]
    sig = 1.0 / (1.0 + np.exp(-hm[0].astype(np.float64)))
    top = np.argsort(-sig.ravel(), kind="stable")[:N_SPARSE]
    pix = np.unique(top % (Ho * Wo)).astype(np.int64)
    h = {"version": np.array(run.split("_")[0]), "frame": np.array(frame),
         "heads_json": np.array(json.dumps(heads)), "state_sha256": np.array(weights_digest(ckpt)),
         "seed": np.array(DEFAULT_SEED), "out_height": np.array(Ho), "out_width": np.array(Wo),
         "meta_c": raw["meta_c"], "meta_s": raw["meta_s"], "pix": pix}
    full = ["hm"] + [k for k in ("hm_kpts", "kpts_offset") if k in heads]
    for name in heads:
        a = raw[f"raw_{name}"]
        if name in full:
            h[name] = a.astype(np.float32)
        else:
            h[f"{name}_at_pix"] = a[0].reshape(a.shape[1], -1)[:, pix].astype(np.float32)
        for wn, (y, x) in windows(Ho, Wo, CROP).items():
            h[f"{name}_crop_{wn}"] = a[0, :, y:y + CROP, x:x + CROP].astype(np.float32)
            h[f"crop_{wn}_yx"] = np.array([y, x])
    x = raw["input"][0].astype(np.float64)
    h["input_shape"] = np.array(raw["input"].shape)
    h["input_sum"] = x.sum(axis=(1, 2))
    h["input_sumsq"] = (x * x).sum(axis=(1, 2))
    for wn, (y, xx) in windows(x.shape[1], x.shape[2], INPUT_CROP).items():
        h[f"input_crop_{wn}"] = raw["input"][0, :, y:y + INPUT_CROP, xx:xx + INPUT_CROP].astype(np.float32)
        h[f"input_crop_{wn}_yx"] = np.array([y, xx])
    g = {k: grasps[k] for k in grasps}
    g.update({"dets_out": raw["dets_out"], "dets_img": raw["dets_img"], "dets_columns": raw["dets_columns"],
              "run": np.array(run), "frame": np.array(frame), "original_opts": np.array(opts),
              "heads_file": np.array(f"{run.split('_')[0]}_{frame}_heads.npz"),
              "state_sha256": np.array(weights_digest(ckpt)), "meta_c": raw["meta_c"], "meta_s": raw["meta_s"]})
    return h, g


def weights_digest(p: Path) -> str:
    import torch

    return state_dict_digest(torch.load(p, map_location="cpu", weights_only=True)["state_dict"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=None, help="working folder (default: a temporary one)")
    ap.add_argument("--harness", default=str(SHARED / "kgn_original" / "harness.py"))
    ap.add_argument("--src", default=os.environ.get("KGN_ORIG_SRC",
                                                    os.path.join(tempfile.gettempdir(), "kgn_orig_src")))
    ap.add_argument("--python", default=sys.executable, help="interpreter for the harness")
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args()
    work = Path(a.work or tempfile.mkdtemp(prefix="kgn_golden_"))
    work.mkdir(parents=True, exist_ok=True)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    import cv2

    ckpts = {}
    for v in ("v1", "v2"):
        ckpts[v] = write_seeded_checkpoint(v, work / f"seeded_{v}.pth")
        print(f"checkpoint {ckpts[v]}  weights sha256 {weights_digest(ckpts[v])[:16]}")
    frames = load_frames_spec()
    for fname, spec in frames.items():
        rgb, depth, K = golden_frame(spec)
        fdir = work / fname
        fdir.mkdir(exist_ok=True)
        cv2.imwrite(str(fdir / "color.png"), rgb[:, :, ::-1])
        np.save(fdir / "depth.npy", depth.astype(np.float64))
        np.savez(fdir / "cam.npz", intrinsic=K)
        print(f"frame {fname}: {depth.shape[1]}x{depth.shape[0]}")
        for run, v, opts in RUNS:
            tag = f"{run}_{fname}"
            cmd = [a.python, a.harness, "run", "--version", v, "--ckpt", str(ckpts[v]),
                   "--rgb", str(fdir / "color.png"), "--depth", str(fdir / "depth.npy"),
                   "--intrinsic", str(fdir / "cam.npz"), "--tag", tag, "--out-dir", str(work),
                   "--src", a.src]
            if opts:
                cmd += ["--opt", opts]
            res = subprocess.run(cmd, capture_output=True, text=True)
            if res.returncode:
                sys.exit(f"harness failed for {tag}:\n{res.stdout}\n{res.stderr}")
            print("  " + " ".join(ln.strip() for ln in res.stdout.splitlines() if tag + ":" in ln))
            raw = dict(np.load(work / f"{tag}_raw.npz"))
            gr = dict(np.load(work / f"{tag}_grasps.npz"))
            h, g = compact(raw, gr, run, fname, ckpts[v], opts)
            if run != "v1_refine":             # refinement changes the decode, not the heads
                np.savez_compressed(out / f"{v}_{fname}_heads.npz", **h)
            np.savez_compressed(out / f"{tag}_grasps.npz", **g)
    total = sum(p.stat().st_size for p in out.glob("*.npz"))
    print(f"wrote {out} ({total / 1e6:.2f} MB of npz); work folder {work}")


if __name__ == "__main__":
    main()
