"""`kgn-viz train`: train KGN on a generated dataset (also under torchrun for DDP)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    @app.command("train")
    def train(
        data: Path = typer.Option(..., "--data", help="Dataset folder written by `kgn-viz generate` (has split.json)."),
        out: Path = typer.Option(Path("runs/kgn"), "--out", help="Run folder: train.log, ckpt_latest.pt, summary.json."),
        epochs: int = typer.Option(20, "--epochs"),
        batch_size: int = typer.Option(16, "--batch-size", help="Global batch size (split over DDP ranks)."),
        lr: float = typer.Option(1e-3, "--lr", help="Adam learning rate, cosine decay after warmup (paper: 1.25e-4, 400 epochs)."),
        model: str = typer.Option("compact", "--model", help="compact | dla34"),
        resume: Optional[Path] = typer.Option(None, "--resume", help="Continue from a checkpoint (weights, optimizer, step)."),
        seed: int = typer.Option(0, "--seed"),
        ckpt_every: int = typer.Option(200, "--ckpt-every", help="Write ckpt_latest.pt every N steps (and every epoch)."),
        threads: int = typer.Option(2, "--threads", help="torch CPU threads in total (split over DDP ranks)."),
        crop: str = typer.Option("192x144", "--crop", help="Training crop WxH at network-input resolution, or 'full'."),
        max_views: int = typer.Option(0, "--max-views", help="Use only the first N training views (0 = all)."),
        max_steps: int = typer.Option(0, "--max-steps", help="Stop after N steps (0 = run all epochs)."),
        time_budget: float = typer.Option(0.0, "--time-budget-min", help="Cosine-decay the lr over this many minutes of wall time and stop then (0 = by steps)."),
        init: Optional[Path] = typer.Option(None, "--init", help="Start from a checkpoint's weights (heads it lacks start fresh; new optimizer and schedule)."),
        restart_schedule: bool = typer.Option(False, "--restart-schedule", help="With --resume: warmup + cosine again from the resumed step (warm restart), over --epochs / --time-budget-min."),
        no_aug: bool = typer.Option(False, "--no-aug", help="Disable augmentation."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
    ) -> None:
        """Train with the paper's losses (focal + L1, weights 1/1/1/10, + dz 10), checkpoints and resume."""
        # On a shared CPU, spinning OpenMP workers slow every step 2-3x; must be set before torch loads.
        os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
        from kgn_viz.network.model import CONFIGS
        from kgn_viz.network.train import AugConfig, TrainConfig, train as run

        if model not in CONFIGS:
            raise typer.BadParameter(f"unknown model {model!r}; choose one of {sorted(CONFIGS)}", param_hint="--model")
        if not (data / "split.json").is_file():
            raise typer.BadParameter(f"{data} has no split.json (make one with `kgn-viz generate --out {data}`)", param_hint="--data")
        aug = None
        if not no_aug:
            if crop == "full":
                aug = AugConfig(crop=None)
            else:
                try:
                    w, h = (int(v) for v in crop.lower().split("x"))
                except ValueError as e:
                    raise typer.BadParameter(f"--crop must be WxH or 'full', got {crop!r}") from e
                aug = AugConfig(crop=(w, h))
        cfg = TrainConfig(
            data=str(data), out=str(out), model=model, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed,
            resume=str(resume) if resume else None, init=str(init) if init else None, ckpt_every=ckpt_every, threads=threads,
            max_views=max_views or None, max_steps=max_steps or None,
            time_budget_min=time_budget or None, restart_schedule=restart_schedule, aug=aug, progress=progress,
        )
        summary = run(cfg)
        if int(os.environ.get("RANK", "0")) != 0:
            return  # under torchrun only rank 0 reports
        final = summary.get("final") or {}
        typer.echo(
            f"trained {summary['steps']} steps / {summary['epochs']} epochs in {summary['wall_s'] / 60:.1f} min; "
            f"final loss {final.get('loss', float('nan')):.4f}; checkpoint {summary['checkpoint']}"
        )
