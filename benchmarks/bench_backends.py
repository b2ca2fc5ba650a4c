"""`generate` on local processes vs a local Ray (not a test): scenes per second, Ray's overhead.

Run: .venv/bin/python benchmarks/bench_backends.py [--scenes 40] [--workers 2] [--repeats 3] [--clean]
Prints medians over repeats (seeds 0..repeats-1, backends alternating so machine load hits
both alike) of 5-view single-object scenes with the command's defaults (randomised, a random
sensor per view; --clean: plain 640 x 480 D435 scenes) written to a temporary folder:
wall seconds, scenes per second and the median seconds one scene takes inside its worker.
Ray's overhead per scene is (Ray wall - local wall) / scenes; the bare per-task cost is also
measured by mapping a no-op over --noop items on each backend. Ray's start-up is timed apart
(a cluster starts once for many jobs).
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from kgn_viz.backends.executors import LocalBackend, RayBackend, start_ray
from kgn_viz.commands.generate import generate_dataset


def noop(x):
    return x


def per_item_s(backend, n: int) -> float:
    t0 = time.perf_counter()
    with backend:
        for _ in backend.map(noop, range(n)):
            pass
    return (time.perf_counter() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--noop", type=int, default=400)
    ap.add_argument("--clean", action="store_true", help="no randomisation: 640 x 480 D435 scenes")
    args = ap.parse_args()

    t0 = time.perf_counter()
    start_ray(args.workers)
    ray_start = time.perf_counter() - t0
    wall = {"local": [], "ray": []}
    scene_s = {"local": [], "ray": []}
    with tempfile.TemporaryDirectory() as tmp:
        for b in wall:  # warm-up: Ray workers import kgn_viz and pybullet on their first task
            generate_dataset(f"{tmp}/warm_{b}", 2, seed=99, workers=args.workers, backend=b, progress=False,
                             clean=args.clean)
        for r in range(args.repeats):
            for b in wall:
                meta = generate_dataset(f"{tmp}/{b}_{r}", args.scenes, seed=r, workers=args.workers, backend=b,
                                        progress=False, clean=args.clean)
                wall[b].append(meta["wall_s"])
                scene_s[b].append(meta["median_scene_s"])
    noop_local = per_item_s(LocalBackend(args.workers), args.noop)
    noop_ray = per_item_s(RayBackend(args.workers), args.noop)

    kind = "clean 640x480" if args.clean else "randomised"
    print(f"{args.scenes} single-object scenes (5 views, {kind}), {args.workers} workers, "
          f"median of {args.repeats} repeats; Ray start-up {ray_start:.1f} s (not included)")
    for b in wall:
        w = float(np.median(wall[b]))
        print(f"  {b:5s}: {w:6.1f} s wall = {args.scenes / w:5.2f} scenes/s "
              f"(median {np.median(scene_s[b]):.2f} s per scene inside a worker; walls {wall[b]})")
    over = (np.median(wall["ray"]) - np.median(wall["local"])) / args.scenes
    print(f"  Ray overhead per scene: {over * 1e3:+.0f} ms (wall difference / scenes)")
    print(f"  bare per-task cost, no-op over {args.noop} items: local processes {noop_local * 1e3:.2f} ms, "
          f"Ray {noop_ray * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
