"""Generate a dataset: pybullet primitive-shape scenes -> dataset folder (``synth.dataset`` layout).

``generate_dataset`` is the library entry point of ``kgn-viz generate`` (tests call it
directly); scenes run on a backend (local processes or Ray), one pybullet client per worker.
Heavy modules are imported inside the worker functions: a Ray worker unpickles this module
before it knows which job it runs.
"""

from __future__ import annotations

import contextlib
import functools
import time
from pathlib import Path

import numpy as np

from kgn_viz.backends.executors import make_backend

# Set by the worker initialiser: one pybullet client per process, reset between scenes.
_JOB: dict = {}


def _init_worker(job: dict) -> None:
    from kgn_viz.synth.scene import get_client

    _JOB.clear()
    _JOB.update(job)
    get_client()


def _run_scene(task: tuple[int, str]) -> tuple[int, int, float]:
    """Generate and write one scene; returns (index, number of GT grasps in view 0, seconds)."""
    from kgn_viz.conventions import DEFAULT_K, DEFAULT_SIZE
    from kgn_viz.synth.dataset import density_for, scene_name, write_scene
    from kgn_viz.synth.scene import generate_scene

    index, split = task
    t0 = time.perf_counter()
    mode, realism = scene_style(_JOB["seed"], index, _JOB["mode"], _JOB["multi_fraction"], _JOB["clean_fraction"])
    K = np.asarray(_JOB["K"], float) if _JOB["K"] is not None else None
    size = tuple(_JOB["size"]) if _JOB["size"] is not None else None
    if not realism:  # clean scenes: today's default camera unless one was given
        K = DEFAULT_K if K is None else K
        size = DEFAULT_SIZE if size is None else size
    density = density_for(split, _JOB.get("train_density"))
    desc, frames = generate_scene(
        _JOB["seed"], index, mode, density, scene_name(index), _JOB["views"], K, size, realism=realism
    )
    desc.meta["split"] = split
    for f in frames:
        f.meta["split"] = split
    write_scene(_JOB["out"], desc, frames)
    return index, len(frames[0].gt) if frames else 0, time.perf_counter() - t0


def _scene_task(job: dict, task: tuple[int, str]) -> tuple[int, int, float]:
    """One scene in any backend's worker: (re)initialise the worker for this job, then run it.

    ``job["fail_scenes"]`` is a test hook (hidden option ``--fail-scenes``): those scene indices
    raise here, in the worker, so tests exercise the real failure report and ``--resume``.
    """
    if _JOB != job:
        _init_worker(job)
    if task[0] in job.get("fail_scenes", ()):
        raise RuntimeError(f"injected failure in scene {task[0]} (--fail-scenes test hook)")
    return _run_scene(task)


def scene_style(seed: int, index: int, mode: str, multi_fraction: float, clean_fraction: float) -> tuple[str, bool]:
    """(mode, realism) of one scene: fixed by (seed, index) alone, so any worker count agrees."""
    r = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 0x5C3]))
    a, b = r.random(2)
    if mode == "mixed":
        mode = "multi" if a < multi_fraction else "single"
    return mode, bool(b >= clean_fraction)


def generate_dataset(
    out: Path, scenes: int, mode: str = "single", seed: int = 0, workers: int = 1, test_fraction: float = 0.2,
    views: int = 5, width: int | None = None, height: int | None = None, K=None, resume: bool = False,
    progress: bool = True, clean: bool = False, clean_fraction: float = 0.0, multi_fraction: float = 0.25,
    backend: str = "local", address: str | None = None, fail_scenes=(), train_density: tuple[int, int] | None = None,
) -> dict:
    """Library entry point of the command (tests call it directly). Returns split meta.

    Scenes are randomised (kgn_viz.synth.realism) unless ``clean``; ``clean_fraction`` makes that
    share of them clean. Randomised scenes without a given size or K get a random common
    sensor per view; clean ones today's 640 x 480 D435 camera. ``mode="mixed"``: each scene
    is multi-object with probability ``multi_fraction``, else single.

    Scenes run on ``backend`` (kgn_viz.backends.executors: local processes or Ray); each worker writes its
    scene into ``out`` as it finishes. A scene that raises is listed in ``meta["failed"]``
    (index, scene, error), the others complete, and ``meta["complete"]`` is False.
    ``train_density`` (translations x rotations) labels the training scenes more densely than
    the default 5 x 11; test scenes are always 10 x 30.
    """
    from tqdm import tqdm

    from kgn_viz.conventions import DEFAULT_K, DEFAULT_SIZE
    from kgn_viz.synth.dataset import make_split, scene_complete, scene_name, write_split
    from kgn_viz.synth.grasp_families import TEST_DENSITY, TRAIN_DENSITY

    if mode not in ("single", "multi", "mixed"):
        raise ValueError(f"--mode must be single, multi or mixed, got {mode!r}")
    if scenes < 1:
        raise ValueError("--scenes must be >= 1")
    if not (0.0 <= clean_fraction <= 1.0 and 0.0 <= multi_fraction <= 1.0):
        raise ValueError("--clean-fraction and --multi-fraction must be in [0, 1]")
    if clean:
        clean_fraction = 1.0
    fixed = bool(width or height or K is not None)
    W, H = width or DEFAULT_SIZE[0], height or DEFAULT_SIZE[1]
    if K is None and fixed:
        # Default intrinsics scaled to the chosen size (keeps the field of view).
        K = DEFAULT_K.copy()
        K[0] *= W / DEFAULT_SIZE[0]
        K[1] *= H / DEFAULT_SIZE[1]
    K = np.asarray(K, float) if K is not None else None
    # Checks --backend and starts (or joins) Ray before anything is written; closed after the scenes.
    stack = contextlib.ExitStack()
    runner = stack.enter_context(make_backend(backend, workers, address))
    train_idx, test_idx = make_split(scenes, test_fraction, seed)
    meta = {
        "mode": mode, "seed": seed, "scenes": scenes, "test_fraction": test_fraction, "views": views,
        "size": [W, H] if fixed else "random common sensor per view (kgn_viz.synth.realism.SENSORS); clean: 640x480",
        "K": K.tolist() if K is not None else None,
        "clean_fraction": clean_fraction, "multi_fraction": multi_fraction if mode == "mixed" else None,
        "realism": "kgn_viz.synth.realism (table, surroundings, lights, cameras, kgn_viz.synth.depth_sensor); "
        "each scene's choices in its scene.json meta.realism",
        "density": {"train": list(train_density or TRAIN_DENSITY), "test": list(TEST_DENSITY)},
        "ground_truth": "OpenCV camera frame; grasps of every object whose center projects inside the image; "
        "collision-filtered against table and other objects",
        "scene_rng": "numpy SeedSequence([seed, scene index])",
    }
    out = Path(out)
    write_split(out, [scene_name(i) for i in train_idx], [scene_name(i) for i in test_idx], meta)
    tasks = [(i, "train") for i in train_idx] + [(i, "test") for i in test_idx]
    tasks.sort()
    if resume:
        tasks = [t for t in tasks if not scene_complete(out, scene_name(t[0]))]
    job = {"out": str(out), "seed": int(seed), "mode": mode, "views": int(views), "size": [W, H] if fixed else None,
           "K": K.tolist() if K is not None else None, "clean_fraction": float(clean_fraction),
           "multi_fraction": float(multi_fraction)}
    if train_density is not None and tuple(train_density) != tuple(TRAIN_DENSITY):
        job["train_density"] = [int(v) for v in train_density]  # only when set: old jobs stay equal
    if fail_scenes:
        job["fail_scenes"] = sorted(int(i) for i in fail_scenes)
    t0 = time.perf_counter()
    secs, failed = [], []
    bar = tqdm(total=len(tasks), desc=f"generate {mode} ({backend})", unit="scene", disable=not progress)
    with stack:
        for o in runner.map(functools.partial(_scene_task, job), tasks):
            if o.ok:
                secs.append(o.value[2])
            else:
                failed.append({"index": o.item[0], "scene": scene_name(o.item[0]), "error": o.error})
                bar.write(f"scene {o.item[0]} failed: {o.error}")
            bar.update(1)
    bar.close()
    failed.sort(key=lambda f: f["index"])
    meta["complete"] = not failed
    if failed:
        meta["failed"] = failed
    meta["wall_s"] = round(time.perf_counter() - t0, 2)
    meta["median_scene_s"] = float(np.median(secs)) if secs else None
    write_split(out, [scene_name(i) for i in train_idx], [scene_name(i) for i in test_idx], meta)
    return meta


