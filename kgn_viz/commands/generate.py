"""`kgn-viz generate`: pybullet primitive-shape scenes -> dataset folder (kgn_viz.dataset layout)."""

from __future__ import annotations

import multiprocessing as mp
import time
from pathlib import Path

import numpy as np
import typer

# Set by the worker initialiser: one pybullet client per process, reset between scenes.
_JOB: dict = {}


def _init_worker(job: dict) -> None:
    from kgn_viz.scene import get_client

    _JOB.clear()
    _JOB.update(job)
    get_client()


def _run_scene(task: tuple[int, str]) -> tuple[int, int, float]:
    """Generate and write one scene; returns (index, number of GT grasps in view 0, seconds)."""
    from kgn_viz.dataset import density_for, scene_name, write_scene
    from kgn_viz.scene import generate_scene

    index, split = task
    t0 = time.perf_counter()
    K = np.asarray(_JOB["K"], float)
    desc, frames = generate_scene(
        _JOB["seed"], index, _JOB["mode"], density_for(split), scene_name(index), _JOB["views"], K, tuple(_JOB["size"])
    )
    desc.meta["split"] = split
    for f in frames:
        f.meta["split"] = split
    write_scene(_JOB["out"], desc, frames)
    return index, len(frames[0].gt) if frames else 0, time.perf_counter() - t0


def generate_dataset(
    out: Path, scenes: int, mode: str = "single", seed: int = 0, workers: int = 1, test_fraction: float = 0.2,
    views: int = 5, width: int | None = None, height: int | None = None, K=None, resume: bool = False,
    progress: bool = True,
) -> dict:
    """Library entry point of the command (tests call it directly). Returns split meta."""
    from tqdm import tqdm

    from kgn_viz.conventions import DEFAULT_K, DEFAULT_SIZE
    from kgn_viz.dataset import make_split, scene_complete, scene_name, write_split
    from kgn_viz.grasp_families import TEST_DENSITY, TRAIN_DENSITY

    if mode not in ("single", "multi"):
        raise ValueError(f"--mode must be single or multi, got {mode!r}")
    if scenes < 1:
        raise ValueError("--scenes must be >= 1")
    W, H = width or DEFAULT_SIZE[0], height or DEFAULT_SIZE[1]
    if K is None:
        # Default intrinsics scaled to the chosen size (keeps the field of view).
        K = DEFAULT_K.copy()
        K[0] *= W / DEFAULT_SIZE[0]
        K[1] *= H / DEFAULT_SIZE[1]
    K = np.asarray(K, float)
    train_idx, test_idx = make_split(scenes, test_fraction, seed)
    meta = {
        "mode": mode, "seed": seed, "scenes": scenes, "test_fraction": test_fraction, "views": views,
        "size": [W, H], "K": K.tolist(),
        "density": {"train": list(TRAIN_DENSITY), "test": list(TEST_DENSITY)},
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
    job = {"out": str(out), "seed": int(seed), "mode": mode, "views": int(views), "size": [W, H], "K": K.tolist()}
    t0 = time.perf_counter()
    secs = []
    bar = tqdm(total=len(tasks), desc=f"generate {mode}", unit="scene", disable=not progress)
    if workers <= 1:
        _init_worker(job)
        for t in tasks:
            secs.append(_run_scene(t)[2])
            bar.update(1)
    else:
        ctx = mp.get_context("fork")
        with ctx.Pool(workers, initializer=_init_worker, initargs=(job,)) as pool:
            for _, _, s in pool.imap_unordered(_run_scene, tasks, chunksize=1):
                secs.append(s)
                bar.update(1)
    bar.close()
    meta["complete"] = True
    meta["wall_s"] = round(time.perf_counter() - t0, 2)
    meta["median_scene_s"] = float(np.median(secs)) if secs else None
    write_split(out, [scene_name(i) for i in train_idx], [scene_name(i) for i in test_idx], meta)
    return meta


def register(app: typer.Typer) -> None:
    @app.command("generate")
    def generate(
        out: Path = typer.Option(..., "--out", help="Dataset folder (split.json + one folder per scene)."),
        scenes: int = typer.Option(100, "--scenes", help="Number of scenes."),
        mode: str = typer.Option("single", "--mode", help="single (one random shape) | multi (one of each shape)."),
        seed: int = typer.Option(0, "--seed", help="Same seed, same images and grasps (any worker count)."),
        workers: int = typer.Option(1, "--workers", help="Processes, one pybullet client each."),
        test_fraction: float = typer.Option(0.2, "--test-fraction", help="Share of test scenes (dense 10x30 ground truth)."),
        views: int = typer.Option(5, "--views", help="Cameras per scene."),
        width: int = typer.Option(640, "--width", help="Image width (default intrinsics are scaled)."),
        height: int = typer.Option(480, "--height", help="Image height."),
        intrinsics: str = typer.Option("", "--intrinsics", help="fx,fy,cx,cy in pixels (default: D435 scaled to the size)."),
        resume: bool = typer.Option(False, "--resume", help="Skip scenes already complete in --out."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
    ) -> None:
        """Generate pybullet primitive-shape RGB-D scenes with dense ground-truth grasps."""
        K = None
        if intrinsics:
            try:
                fx, fy, cx, cy = (float(x) for x in intrinsics.split(","))
            except ValueError as e:
                raise typer.BadParameter(f"--intrinsics must be fx,fy,cx,cy, got {intrinsics!r}") from e
            K = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
        try:
            meta = generate_dataset(out, scenes, mode, seed, workers, test_fraction, views, width, height,
                                    K=K, resume=resume, progress=progress)
        except ValueError as e:
            raise typer.BadParameter(str(e)) from e
        typer.echo(f"wrote {scenes} {mode} scenes to {out} in {meta['wall_s']} s "
                   f"(median {meta['median_scene_s']:.2f} s per scene per worker)")
