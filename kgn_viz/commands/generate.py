"""`kgn-viz generate`: pybullet primitive-shape scenes -> dataset folder (``synth.dataset`` layout; the work is ``synth.generate``)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from kgn_viz.backends.executors import BACKENDS, BackendError
from kgn_viz.synth.generate import generate_dataset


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
        backend: str = typer.Option("local", "--backend", help="local (processes) | ray (tasks on a Ray cluster; needs the cluster extra, docs/cluster.md)."),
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
        from kgn_viz.synth.dataset import parse_density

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
