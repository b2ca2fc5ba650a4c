"""`kgn-viz generate`: pybullet primitive-shape scenes -> dataset folder (kgn_viz.dataset layout)."""

from __future__ import annotations

import contextlib
import functools
import time
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from kgn_viz.backends import BACKENDS, BackendError, make_backend

# Set by the worker initialiser: one pybullet client per process, reset between scenes.
_JOB: dict = {}


def _init_worker(job: dict) -> None:
    from kgn_viz.scene import get_client

    _JOB.clear()
    _JOB.update(job)
    get_client()


def _run_scene(task: tuple[int, str]) -> tuple[int, int, float]:
    """Generate and write one scene; returns (index, number of GT grasps in view 0, seconds)."""
    from kgn_viz.conventions import DEFAULT_K, DEFAULT_SIZE
    from kgn_viz.dataset import density_for, scene_name, write_scene
    from kgn_viz.scene import generate_scene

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

    Scenes are randomised (kgn_viz.realism) unless ``clean``; ``clean_fraction`` makes that
    share of them clean. Randomised scenes without a given size or K get a random common
    sensor per view; clean ones today's 640 x 480 D435 camera. ``mode="mixed"``: each scene
    is multi-object with probability ``multi_fraction``, else single.

    Scenes run on ``backend`` (kgn_viz.backends: local processes or Ray); each worker writes its
    scene into ``out`` as it finishes. A scene that raises is listed in ``meta["failed"]``
    (index, scene, error), the others complete, and ``meta["complete"]`` is False.
    ``train_density`` (translations x rotations) labels the training scenes more densely than
    the default 5 x 11; test scenes are always 10 x 30.
    """
    from tqdm import tqdm

    from kgn_viz.conventions import DEFAULT_K, DEFAULT_SIZE
    from kgn_viz.dataset import make_split, scene_complete, scene_name, write_split
    from kgn_viz.grasp_families import TEST_DENSITY, TRAIN_DENSITY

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
        "size": [W, H] if fixed else "random common sensor per view (kgn_viz.realism.SENSORS); clean: 640x480",
        "K": K.tolist() if K is not None else None,
        "clean_fraction": clean_fraction, "multi_fraction": multi_fraction if mode == "mixed" else None,
        "realism": "kgn_viz.realism (table, surroundings, lights, cameras, kgn_viz.depth_sensor); "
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


def register(app: typer.Typer) -> None:
    @app.command("generate")
    def generate(
        out: Path = typer.Option(..., "--out", help="Dataset folder (split.json + one folder per scene)."),
        scenes: int = typer.Option(100, "--scenes", help="Number of scenes."),
        mode: str = typer.Option("single", "--mode", help="single (one random shape) | multi (one of each shape) | mixed."),
        seed: int = typer.Option(0, "--seed", help="Same seed, same images and grasps (any worker count)."),
        workers: int = typer.Option(1, "--workers", help="Processes, one pybullet client each."),
        test_fraction: float = typer.Option(0.2, "--test-fraction", help="Share of test scenes (dense 10x30 ground truth)."),
        train_density: str = typer.Option(
            "5x11", "--train-density",
            help="Grasp families labelled on training scenes, translations x rotations "
                 "(10x30: as dense as test scenes, fewer unlabelled true grasps taught as negatives)."),
        views: int = typer.Option(5, "--views", help="Cameras per scene."),
        width: int = typer.Option(0, "--width", help="Image width (default intrinsics are scaled); 0: a random common sensor per view (clean scenes: 640)."),
        height: int = typer.Option(0, "--height", help="Image height; 0 as --width (clean: 480)."),
        intrinsics: str = typer.Option("", "--intrinsics", help="fx,fy,cx,cy in pixels (default: D435 scaled to the size)."),
        clean: bool = typer.Option(False, "--clean", help="Plain scenes (grey table, no surroundings, clean depth, 640x480) instead of randomised ones."),
        clean_fraction: float = typer.Option(0.0, "--clean-fraction", help="Share of clean scenes among randomised ones."),
        multi_fraction: float = typer.Option(0.25, "--multi-fraction", help="--mode mixed: share of multi-object scenes."),
        resume: bool = typer.Option(False, "--resume", help="Skip scenes already complete in --out."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
        backend: str = typer.Option("local", "--backend", help="local (processes) | ray (tasks on a Ray cluster; pip install -e '.[cluster]')."),
        address: Optional[str] = typer.Option(None, "--address", help="Ray cluster to join (e.g. 10.0.0.1:6379); without it --backend ray starts a local Ray with --workers CPUs."),
        fail_scenes: str = typer.Option("", "--fail-scenes", hidden=True, help="Test hook: comma-separated scene indices that raise in the worker."),
    ) -> None:
        """Generate pybullet primitive-shape RGB-D scenes with dense ground-truth grasps (randomised unless --clean)."""
        K = None
        if intrinsics:
            try:
                fx, fy, cx, cy = (float(x) for x in intrinsics.split(","))
            except ValueError as e:
                raise typer.BadParameter(f"--intrinsics must be fx,fy,cx,cy, got {intrinsics!r}") from e
            K = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
        if backend not in BACKENDS:
            raise typer.BadParameter(f"must be one of {', '.join(BACKENDS)}, got {backend!r}", param_hint="--backend")
        try:
            fail = [int(i) for i in fail_scenes.split(",") if i.strip()]
        except ValueError as e:
            raise typer.BadParameter(f"--fail-scenes must be comma-separated integers, got {fail_scenes!r}") from e
        from kgn_viz.dataset import parse_density

        try:
            density = parse_density(train_density)
        except ValueError as e:
            raise typer.BadParameter(str(e), param_hint="--train-density") from e
        try:
            meta = generate_dataset(out, scenes, mode, seed, workers, test_fraction, views, width, height,
                                    K=K, resume=resume, progress=progress, clean=clean, clean_fraction=clean_fraction,
                                    multi_fraction=multi_fraction, backend=backend, address=address,
                                    fail_scenes=fail, train_density=density)
        except BackendError as e:
            raise typer.BadParameter(str(e), param_hint="--backend") from e
        except ValueError as e:
            raise typer.BadParameter(str(e)) from e
        failed = meta.get("failed", [])
        med = meta["median_scene_s"]
        typer.echo(f"wrote {scenes - len(failed)} {mode} scenes" + (f" of {scenes}" if failed else "")
                   + f" to {out} in {meta['wall_s']} s"
                   + (f" (median {med:.2f} s per scene per worker)" if med is not None else ""))
        if failed:
            for f in failed:
                typer.echo(f"  scene {f['index']} ({f['scene']}) failed: {f['error']}", err=True)
            typer.echo(f"{len(failed)} scene(s) failed: {[f['index'] for f in failed]}; "
                       f"rerun the same command with --resume to fill them in", err=True)
            raise typer.Exit(1)
