"""Generator benchmarks (not tests): one single-object and one multi-object scene.

Run: .venv/bin/python benchmarks/bench_generate.py [--repeats 10]
Prints medians over different scenes (seed 0, indices 0..repeats-1): settle + 5 renders
(+ sensor depth for randomised scenes) + training-density (5 x 11) labels, then the same plus
writing the 5 compressed .npz views and scene.json. Clean scenes render at 640 x 480;
randomised ones (kgn_viz.synth.realism, the `kgn-viz generate` default) at a random common
sensor's resolution per view. CPU time (process time) is printed too: on a shared machine
the wall time includes waiting for a core. Targets on the 2-core dev machine: a clean single-object scene
within 1.5 s, a randomised one within 1.0 s per worker.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from kgn_viz.synth.dataset import write_scene
from kgn_viz.synth.grasp_families import TEST_DENSITY, TRAIN_DENSITY
from kgn_viz.synth.realism import sensor_depth
from kgn_viz.synth.scene import build_scene, generate_scene, get_client, render_views, scene_realism, scene_rng


def _median(ts) -> float:
    return float(np.median(ts))


def bench(mode: str, repeats: int, density, realism: bool = False) -> dict:
    get_client()
    size = dict(K=None, size=None) if realism else {}
    generate_scene(0, 999, mode, realism=realism, **size)  # warm up (imports, caches)
    gen, wr, settle, render, labels, cpu = [], [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            c0 = time.process_time()
            t0 = time.perf_counter()
            desc, world = build_scene(scene_rng(0, i), mode, name=f"b{i}", realism=realism, **size)
            t1, c1 = time.perf_counter(), time.process_time()
            rz = scene_realism(desc)
            for v, cam in enumerate(desc.cameras):
                rgb, depth, _ = world.render(cam, rz.lights[v] if rz else None)
                if rz:
                    sensor_depth(depth, rgb, cam.K, rz, v)
            t2, c2 = time.perf_counter(), time.process_time()
            frames = render_views(desc, world, density)
            t3 = time.perf_counter()
            cpu.append((c1 - c0) + (time.process_time() - c2))  # build + render_views, as gen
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
        "scene_cpu_s": _median(cpu),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--only-random", action="store_true", help="Only the randomised single-object row.")
    args = ap.parse_args()
    rows = [("single", TRAIN_DENSITY, "train 5x11", True)]
    if not args.only_random:
        rows += [("single", TRAIN_DENSITY, "train 5x11", False), ("multi", TRAIN_DENSITY, "train 5x11", False),
                 ("multi", TEST_DENSITY, "test 10x30", False), ("multi", TRAIN_DENSITY, "train 5x11", True)]
    for mode, density, tag, realism in rows:
        r = bench(mode, args.repeats, density, realism)
        kind = "randomised, sensor sizes" if realism else "clean, 640x480"
        print(
            f"{mode:6s} scene ({tag}, 5 views, {kind}): median {r['scene_s']:.3f} s "
            f"[settle {r['build_settle_s']:.3f}, render {r['render_5_views_s']:.3f}, labels {r['labels_s']:.3f}] "
            f"+ write {r['write_s']:.3f} s = {r['scene_plus_write_s']:.3f} s; scene CPU time {r['scene_cpu_s']:.3f} s"
        )


if __name__ == "__main__":
    main()
