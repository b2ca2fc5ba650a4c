"""Generator benchmarks (not tests): one single-object and one multi-object scene.

Run: .venv/bin/python benchmarks/bench_generate.py [--repeats 10]
Prints medians over different scenes (seed 0, indices 0..repeats-1) at 640 x 480:
settle + 5 renders + training-density (5 x 11) labels, then the same plus writing the
5 compressed .npz views and scene.json. Target on the 2-core dev machine: a
single-object scene within 1.5 s.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from kgn_viz.dataset import write_scene
from kgn_viz.grasp_families import TEST_DENSITY, TRAIN_DENSITY
from kgn_viz.scene import build_scene, generate_scene, get_client, render_views, scene_rng


def _median(ts) -> float:
    return float(np.median(ts))


def bench(mode: str, repeats: int, density) -> dict:
    get_client()
    generate_scene(0, 999, mode)  # warm up (imports, caches)
    gen, wr, settle, render, labels = [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            t0 = time.perf_counter()
            desc, world = build_scene(scene_rng(0, i), mode, name=f"b{i}")
            t1 = time.perf_counter()
            for cam in desc.cameras:
                world.render(cam)
            t2 = time.perf_counter()
            frames = render_views(desc, world, density)
            t3 = time.perf_counter()
            write_scene(tmp, desc, frames)
            t4 = time.perf_counter()
            settle.append(t1 - t0)
            render.append(t2 - t1)
            # render_views renders again: labels = its time minus one render pass.
            labels.append(max(0.0, (t3 - t2) - (t2 - t1)))
            gen.append((t1 - t0) + (t3 - t2))
            wr.append(t4 - t3)
    return {
        "scene_s": _median(gen), "scene_plus_write_s": _median(np.add(gen, wr)), "build_settle_s": _median(settle),
        "render_5_views_s": _median(render), "labels_s": _median(labels), "write_s": _median(wr),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args()
    for mode, density, tag in (("single", TRAIN_DENSITY, "train 5x11"), ("multi", TRAIN_DENSITY, "train 5x11"),
                               ("multi", TEST_DENSITY, "test 10x30")):
        r = bench(mode, args.repeats, density)
        print(
            f"{mode:6s} scene ({tag}, 5 views 640x480): median {r['scene_s']:.3f} s "
            f"[settle {r['build_settle_s']:.3f}, render {r['render_5_views_s']:.3f}, labels {r['labels_s']:.3f}] "
            f"+ write {r['write_s']:.3f} s = {r['scene_plus_write_s']:.3f} s"
        )


if __name__ == "__main__":
    main()
