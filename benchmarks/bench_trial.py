"""Grasp trial benchmark (not a test): wall and CPU time per pybullet trial on one core.

Run: .venv/bin/python benchmarks/bench_trial.py [--scenes 3] [--grasps 20] [--physics vgn|fast]
Single-object: ``--scenes`` generated scenes per shape (seed 0), ``--grasps`` training-density
ground-truth grasps each (evenly spaced), TrialParams at the named physics (default: the trials' own).
Multi-object: ``--scenes`` multi scenes (all six shapes), the same number of grasps. The process is pinned to one CPU.
Prints medians per shape and pooled, the share of full trials (close + lift + hold run,
i.e. success / slip, the slow kind), and the one-off world build per scene.
Target: at most 50 ms per single-object trial (Try all shown on 100 grasps in about 5 s), met with
``--physics fast``; the default (vgn) costs about 5x that (docs/sim_trials.md).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from kgn_viz.synth.scene import build_scene, get_client, scene_rng, world_grasps
from kgn_viz.synth.shapes import SHAPES
from kgn_viz.trials.evaluate import subset
from kgn_viz.trials import DEFAULT_PHYSICS, PHYSICS
from kgn_viz.trials.world import TrialParams, TrialWorld


def _trials(desc, n: int, params: TrialParams) -> tuple[list[float], list[float], list[str], float]:
    g = [x for x in world_grasps(desc) if len(x)]
    poses = np.concatenate([x.poses for x in g])
    widths = np.concatenate([x.widths for x in g])
    idx = subset(len(poses), n)
    t0 = time.perf_counter()
    world = TrialWorld(desc, params)
    build = (time.perf_counter() - t0) * 1e3
    wall, cpu, out = [], [], []
    with world:
        for i in idx:
            c0, w0 = time.process_time(), time.perf_counter()
            r = world.run(poses[i], widths[i])
            wall.append((time.perf_counter() - w0) * 1e3)
            cpu.append((time.process_time() - c0) * 1e3)
            out.append(r.outcome)
    return wall, cpu, out, build


def _line(name: str, wall, cpu, out, builds) -> str:
    full = np.mean([o in ("success", "slip") for o in out]) * 100
    return (f"{name:12s} trials {len(wall):4d}  wall median {np.median(wall):6.1f} ms  cpu median {np.median(cpu):6.1f} ms"
            f"  full trials {full:5.1f} %  world build median {np.median(builds):6.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--grasps", type=int, default=20)
    ap.add_argument("--physics", default=DEFAULT_PHYSICS, choices=list(PHYSICS))
    a = ap.parse_args()
    params = TrialParams.physics(a.physics)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    cid = get_client()
    print(f"one core; load average {os.getloadavg()[0]:.1f} (other processes share this machine)")
    pooled = ([], [], [], [])
    for shape in SHAPES:
        acc = ([], [], [], [])
        for i in range(a.scenes):
            desc, _ = build_scene(scene_rng(0, 100 + i), "single", cid, shapes=[shape])
            w, c, o, b = _trials(desc, a.grasps, params)
            for dst, v in zip(acc, (w, c, o, [b])):
                dst.extend(v)
        for dst, v in zip(pooled, acc):
            dst.extend(v)
        print(_line(shape, *acc))
    print(_line("single (all)", *pooled))
    multi = ([], [], [], [])
    for i in range(a.scenes):
        desc, _ = build_scene(scene_rng(0, 200 + i), "multi", cid)
        w, c, o, b = _trials(desc, a.grasps, params)
        for dst, v in zip(multi, (w, c, o, [b])):
            dst.extend(v)
    print(_line("multi", *multi))
    print(f"single-object target <= 50 ms: median wall {np.median(pooled[0]):.1f} ms")


if __name__ == "__main__":
    main()
