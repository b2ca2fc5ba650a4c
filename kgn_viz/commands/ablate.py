"""`kgn-viz ablate`: keypoint type x PnP solver sweep on a test split (network or oracle)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from kgn_viz.commands.options import (check_network, decode_options, load_predictor, params_for, runtime_option,
                                      sim_max_grasps_option, sim_params, sim_physics_option)
from kgn_viz.rates import coverage_label
from kgn_viz.types import DecodeParams


def register(app: typer.Typer) -> None:
    @app.command("ablate")
    @decode_options(exclude=("keypoint_type", "solver", "rank"))  # the pairs are what it sweeps
    def ablate(
        data: Path = typer.Option(..., "--data", help="Dataset folder written by `kgn-viz generate` (has split.json)."),
        out: Path = typer.Option(Path("artifacts/ablation"), "--out", help="Folder for the CSV, Markdown and PNG results."),
        checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="Network checkpoint (default assets/kgn.pt). Not used with --oracle."),
        split: str = typer.Option("test", "--split", help="test | train | all"),
        oracle: bool = typer.Option(False, "--oracle", help="No network: recover noisy projected ground-truth keypoints with every solver."),
        noise_px: str = typer.Option("0,0.5,1,2,4", "--noise-px", help="Oracle: comma-separated Gaussian keypoint noise levels (pixels, std per coordinate)."),
        seed: int = typer.Option(0, "--seed", help="Oracle: noise / subsampling seed."),
        max_grasps: int = typer.Option(64, "--max-grasps", help="Oracle: GT grasps recovered per view (subsampled; 0 = all)."),
        max_views: int = typer.Option(0, "--max-views", help="Use only the first N views (0 = all)."),
        runtime: str = runtime_option(),
        gt_outputs: int = typer.Option(0, "--gt-outputs", help="Network mode without a network: decode GT-encoded outputs at this stride in frame pixels (8 = the compact model's grid); the decode's own ceiling. 0 = off."),
        sim: bool = typer.Option(False, "--sim", help="Network mode: also execute each pair's decoded grasps with a Panda hand in pybullet (as `eval --sim`): an SSR column per pair. About 0.2 s CPU per trial (--sim-physics fast: 40 ms), so up to 17 pairs x --sim-max-grasps trials per view: bound the cost with --max-views and --sim-max-grasps."),
        sim_max_grasps: int = sim_max_grasps_option(" Here per pair and view."),
        sim_physics: str = sim_physics_option(),
        rrd: str = typer.Option("", "--rrd", help="rerun recording path, or 'off' (default: OUT/<mode>.rrd)."),
        name: str = typer.Option("", "--name", help="File stem for the results (default: network | oracle)."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
        *,
        params: DecodeParams,  # the decode options every pair shares (commands.DECODE_OPTIONS), checked
        typed: frozenset = frozenset(),  # which of them the user typed (over an original checkpoint's own decode)
    ) -> None:
        """Every valid (keypoint type, solver) pair: GSR/GCR/OSR per tolerance and averaged,
        pose errors, PnP failures. One network forward per view; every pair decodes the cached outputs."""
        from kgn_viz import ablation
        from kgn_viz.synth.dataset import list_views
        from kgn_viz.jsonout import write_json

        t_start = time.perf_counter()
        trial_params = sim_params(sim_physics) if sim else None  # a bad name fails before any work
        try:
            views = list_views(data, split=split)
        except Exception as e:  # a wrong folder -> one clear line, not a traceback
            raise typer.BadParameter(f"cannot list {split!r} views in {data}: {e}", param_hint="--data") from e
        if max_views > 0:
            views = views[:max_views]
        if not views:
            raise typer.BadParameter(f"no {split!r} views in {data}", param_hint="--data")
        if sim and oracle:
            raise typer.BadParameter("--sim runs the network's grasps: use it without --oracle", param_hint="--sim")
        mode = "oracle" if oracle else "network"
        stem = name or ("gt_outputs" if (gt_outputs > 0 and not oracle) else mode)
        out.mkdir(parents=True, exist_ok=True)
        rec = None
        if rrd.lower() != "off":
            rec = ablation.open_recording(Path(rrd) if rrd else out / f"{stem}.rrd", source=f"ablate-{mode}")

        if oracle:
            try:
                levels = [float(x) for x in noise_px.split(",") if x.strip()]
            except ValueError as e:
                raise typer.BadParameter(f"--noise-px must be comma-separated numbers, got {noise_px!r}") from e
            rows, timing = ablation.run_oracle(views, levels, seed=seed, max_grasps=max_grasps or None, progress=progress)
            notes = [
                f"Oracle: {timing['n_views']} views of `{data}` ({split}), up to {max_grasps or 'all'} GT grasps per view "
                f"(seed {seed}); keypoints projected exactly, Gaussian noise σ per pixel coordinate, recovered by each solver.",
                "Pose errors: every recovered pose vs the GT grasp its keypoints came from (twin-aware). "
                "GSR/GCR: against the projected GT grasps of the view. PnP failures count as unrecovered.",
            ]
            title = "Oracle ablation: keypoint type x PnP solver vs keypoint noise"
        else:
            if gt_outputs > 0:
                forward, ckpt = ablation.gt_forward(gt_outputs), f"none: GT-encoded outputs, stride {gt_outputs} px"
            else:
                from kgn_viz.network.predictor import DEFAULT_CHECKPOINT

                ckpt = checkpoint or DEFAULT_CHECKPOINT
                if not Path(ckpt).exists():
                    raise typer.BadParameter(f"checkpoint {ckpt} does not exist", param_hint="--checkpoint")
                predictor = load_predictor(ckpt, runtime)
                forward = predictor.forward
                params = params_for(predictor, params, typed)
            pairs = ablation.grid(original=gt_outputs <= 0 and getattr(predictor, "kind", "") == "original")
            if gt_outputs <= 0:
                check_network(predictor, params)
            history = ablation.RunningHistory() if rec is not None else None
            sim_job = None
            if sim:
                from kgn_viz.trials.evaluate import SimJob

                sim_job = SimJob(max_grasps=sim_max_grasps, params=trial_params)
            try:
                rows, timing = ablation.run_network(views, forward, params, progress=progress, on_view=history,
                                                    sim=sim_job, pairs=pairs)
            except (ValueError, FileNotFoundError) as e:  # --sim on views without a scene / camera pose
                if not sim:
                    raise
                raise typer.BadParameter(str(e), param_hint="--sim") from e
            if history is not None:
                history.send(rec)
            notes = [
                f"Network: checkpoint `{ckpt}`, {timing['n_views']} views of `{data}` ({split}); "
                f"threshold {params.threshold}, top-k {params.topk}, depth refinement {params.depth_refine}"
                f"{coverage_label(vars(params))}, workspace filter {'on' if params.workspace else 'off'}; "
                "one forward per view, every pair decoded from the same outputs.",
                "Rates pooled over views. Pose errors: predictions matched at the loosest tolerance vs their nearest GT grasp. "
                "PnP fail: detections PnP rejected / detections that reached PnP.",
            ]
            if sim:
                notes.append(f"SSR: pybullet trials (kgn_viz.trials.world) of up to {sim_max_grasps or 'all'} decoded grasps "
                             "per pair and view (evenly spaced over the score order); successes / trials, pooled.")
            title = ("Decode ceiling (GT-encoded outputs): keypoint type x PnP solver" if gt_outputs > 0
                     else "Network ablation: keypoint type x PnP solver")
        timing["total_s"] = time.perf_counter() - t_start
        notes.append(
            "Wall time: " + ", ".join(f"{k} {v:.1f} s" for k, v in timing.items() if k.endswith("_s"))
        )
        md = ablation.rows_to_markdown(rows, title=title, notes=notes)
        csv_path = ablation.write_csv(rows, out / f"{stem}.csv")
        md_path = out / f"{stem}.md"
        md_path.write_text(md)
        png_path = out / f"{stem}.png"
        img = ablation.plot_rows(rows, png_path, title=title)
        write_json(out / f"{stem}_timing.json", timing, indent=2)
        if rec is not None:
            ablation.log_rows(rec, rows, md, img)
            ablation.close_recording(rec)
        typer.echo(md)
        typer.echo(f"wrote {csv_path}, {md_path}, {png_path}" + ("" if rec is None else f", {rrd or out / (stem + '.rrd')}"))
