"""Core benchmarks (not tests): PnP per detection per solver, metrics 100 x 10,000, grippers.

Run: .venv/bin/python benchmarks/bench_core.py [--repeats 15]
Prints medians, wall and CPU time. Targets on the 2-core dev machine: IPPE <= 50 us per
detection, compute_metrics for 100 predictions x 10,000 ground truth <= 20 ms.

On a shared, overloaded machine wall time also counts other processes' time slices: calls
longer than ~1.5 ms (a batch of 100 IPPE solves) get preempted, so wall can read 3x the CPU
time; ``--detections 40`` keeps batches short and wall then matches CPU.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from kgn_viz import gripper
from kgn_viz.evaluate import metrics
from kgn_viz.decode import pnp
from kgn_viz.conventions import DEFAULT_K, make_pose, quat_wxyz_to_matrix
from kgn_viz.keypoints import KEYPOINT_TYPES, project_keypoints
from kgn_viz.types import GroundTruth


def median_s(fn, repeats: int) -> tuple[float, float]:
    """(wall, cpu) medians in seconds. CPU time (this process, all threads) is the cost
    without preemption: on a shared machine the wall time also counts other jobs' slices."""
    fn()  # warm up (caches, lazy imports)
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return float(np.median(wall)), float(np.median(cpu))


def random_poses(rng, n, spread=0.1):
    R = quat_wxyz_to_matrix(rng.normal(size=(n, 4)))
    return make_pose(R, rng.uniform(-spread, spread, (n, 3)) + [0.0, 0.0, 0.75])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--detections", type=int, default=100, help="PnP batch size")
    args = ap.parse_args()
    rng = np.random.default_rng(0)

    n = args.detections
    poses = random_poses(rng, n)
    print(f"PnP: median us per detection over batches of {n} (solve_batch, includes validity and")
    print("reprojection), wall / cpu")
    print(f"{'solver':<12}" + "".join(f"{kt:>16}" for kt in KEYPOINT_TYPES))
    for solver in pnp.SOLVERS:
        row = f"{solver:<12}"
        for kt in KEYPOINT_TYPES:
            if pnp.solver_support(kt)[solver] is not None:
                row += f"{'n/a':>16}"
                continue
            k2 = project_keypoints(poses, DEFAULT_K, kt)
            w, c = median_s(lambda: pnp.solve_batch(k2, DEFAULT_K, kt, solver), args.repeats)
            row += f"{w / n * 1e6:>9.1f} /{c / n * 1e6:>5.1f}"
        print(row)

    P, G = 100, 10_000
    pred, gtp = random_poses(rng, P), random_poses(rng, G)
    gt = GroundTruth(gtp, np.full(G, 0.05), rng.integers(0, 6, G), ["cuboid", "cylinder", "ring", "stick", "sphere", "semi_sphere"])
    print(f"\nMetrics: {P} predictions x {G} ground-truth grasps, median ms, wall / cpu")
    for name, fn in [
        ("match_matrix (one tolerance)", lambda: metrics.match_matrix(pred, gtp, 0.02, 30.0)),
        ("compute_metrics (one tolerance)", lambda: metrics.compute_metrics(pred, gt, 0.02, 30.0)),
        ("compute_metrics_multi (3 tolerances)", lambda: metrics.compute_metrics_multi(pred, gt)),
    ]:
        w, c = median_s(fn, args.repeats)
        print(f"  {name:<38}{w * 1e3:8.2f} /{c * 1e3:7.2f}")

    print("\nGrippers, median ms, wall / cpu")
    widths = iter(np.linspace(0.01, 0.12, 10_000))
    gripper.mesh_gripper(0.05)
    for name, fn in [
        ("mesh_gripper (cached width)", lambda: gripper.mesh_gripper(0.05)),
        ("mesh_gripper (new width)", lambda: gripper.mesh_gripper(next(widths))),
        ("light_gripper (new width)", lambda: gripper.light_gripper(next(widths))),
        ("light_gripper_lines", lambda: gripper.light_gripper_lines(0.05)),
        ("collision_boxes", lambda: gripper.collision_boxes(0.05)),
    ]:
        w, c = median_s(fn, args.repeats)
        print(f"  {name:<38}{w * 1e3:8.3f} /{c * 1e3:7.3f}")


if __name__ == "__main__":
    main()
