"""How sensitive a lying stick's trial is to the pose: each stick grasp of a validation sweep, tried again in
pybullet as predicted, moved along the table normal, and made top-down (docs/holds.md, third pass).

    nice -n 10 .venv/bin/python scripts/holds_stick_check.py --rows artifacts/val_3/sim.jsonl \
        --variant clear+level_angle=20 --data data/holds_val

Prints the running success rate per variation after each view with stick trials.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from holds_sweep import parse_variant  # noqa: E402  (one parser of variant names)

from kgn_viz.decode.pipeline import decode, frame_geometry
from kgn_viz.io.npz import load_npz
from kgn_viz.network.predictor import Predictor
from kgn_viz.trials.world import TrialParams, TrialWorld, load_scene


def variations(P: np.ndarray, n: np.ndarray) -> dict[str, np.ndarray]:
    """The predicted pose, moved along the table normal n, and made top-down (approach -n, closing axis projected)."""
    out = {"as predicted": P}
    for mm in (-1.5, -0.75, 0.75):
        Q = P.copy()
        Q[:3, 3] += mm * 1e-3 * n
        out[f"{mm:+g} mm"] = Q
    Q = P.copy()
    x = -n
    z = P[:3, 2] - (P[:3, 2] @ x) * x
    z /= np.linalg.norm(z)
    Q[:3, 0], Q[:3, 1], Q[:3, 2] = x, np.cross(z, x), z
    out["top-down"] = Q
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rows", type=Path, required=True, help="a holds_sweep.py sim.jsonl")
    ap.add_argument("--variant", required=True)
    ap.add_argument("--data", type=Path, required=True)
    a = ap.parse_args()
    pred, p = Predictor.load(), parse_variant(a.variant)
    rows = [json.loads(x) for x in a.rows.read_text().splitlines()]
    ok: dict[str, list[bool]] = {}
    for r in rows:
        if r["variant"] != a.variant or not any(t["shape"] == "stick" for t in r["trials"]):
            continue
        scene, view = r["view"].split("/")
        path = a.data / scene / f"{view}.npz"
        f = load_npz(path)
        g = decode(pred.forward(f), f, p, frame_geometry(f, p))
        with TrialWorld(load_scene(path), TrialParams()) as world:
            for t in (t for t in r["trials"] if t["shape"] == "stick"):
                for name, Q in variations(g.poses[t["i"]], g.plane.normal).items():
                    ok.setdefault(name, []).append(world.run(f.camera_pose @ Q, float(g.widths[t["i"]])).outcome == "success")
        print(r["view"], {k: f"{100 * np.mean(v):.0f} % of {len(v)}" for k, v in ok.items()}, flush=True)


if __name__ == "__main__":
    main()
