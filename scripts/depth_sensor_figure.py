"""Picture of clean vs sensor depth for docs/depth_sensor.md (kgn_viz.synth.depth_sensor).

Run: .venv/bin/python scripts/depth_sensor_figure.py [--out docs/depth_sensor.png]
Renders one randomised single-cuboid scene (seed 3, index 1, view 0, 640 x 480) and shows,
left to right: RGB, the clean rendered depth, the sensor depth with every effect at the
defaults of DepthSensorParams (black = missing), and the network's input after the depth
working range rule (kgn_viz.network.depth_range).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from kgn_viz.synth import depth_sensor
from kgn_viz.conventions import DEFAULT_K
from kgn_viz.network.depth_range import WORKING_RANGE, apply_working_range
from kgn_viz.synth.scene import build_scene, scene_realism, scene_rng


def colour(depth: np.ndarray, lo: float, hi: float) -> np.ndarray:
    t = np.clip((depth - lo) / (hi - lo), 0, 1)
    img = cv2.applyColorMap((t * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    img[depth <= 0] = 0
    return img


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path("docs/depth_sensor.png"))
    args = ap.parse_args()
    desc, world = build_scene(scene_rng(3, 1), "single", n_views=1, K=DEFAULT_K, size=(640, 480), shapes=["cuboid"],
                              realism=True)
    rz = scene_realism(desc)
    cam = desc.cameras[0]
    rgb, clean, _ = world.render(cam, rz.lights[0])
    sensor = depth_sensor.apply(clean, rgb, cam.K, depth_sensor.DepthSensorParams(), seed=0)
    net = apply_working_range(sensor, WORKING_RANGE)
    lo, hi = 0.3, 2.0
    tiles = [rgb[..., ::-1], colour(clean, lo, hi), colour(sensor, lo, hi), colour(net, lo, hi)]
    labels = ["RGB", "clean render", "sensor model (defaults)", f"network input ({WORKING_RANGE[0]}-{WORKING_RANGE[1]} m)"]
    tiles = [cv2.resize(t, (400, 300), interpolation=cv2.INTER_AREA if i == 0 else cv2.INTER_NEAREST) for i, t in enumerate(tiles)]
    for t, s in zip(tiles, labels):
        cv2.putText(t, s, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
    img = np.concatenate([np.concatenate(tiles[:2], 1), np.concatenate(tiles[2:], 1)], 0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), img)
    print(f"wrote {args.out} (depth colours {lo}-{hi} m, black = missing)")


if __name__ == "__main__":
    main()
