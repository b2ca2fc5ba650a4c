"""`kgn-viz predict`: run KGN on any supported RGB-D file and write the grasps as JSON."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import typer

from kgn_viz.commands import (
    DEFAULTS, check_network, check_output, check_rrd_output, class_ratio_option, decode_params, load_predictor,
    max_height_option, max_range_option, max_reproj_option, min_height_option, min_surface_height_option, nms_option,
    refine_option, runtime_option, workspace_option,
)
from kgn_viz.types import TOPK_RANGE
from kgn_viz.workspace import describe, plane_json


def grasps_to_json(grasps, frame, params, raw) -> dict:
    rows = []
    for i in range(len(grasps)):
        rows.append(
            {
                "pose": grasps.poses[i].tolist(),
                "width": float(grasps.widths[i]),
                "score": float(grasps.scores[i]),
                "orientation_class": int(grasps.classes[i]),
                "reproj_error_px": float(grasps.reproj_errors[i]),
                "center_px": grasps.centers[i].tolist(),
                "keypoints_px": grasps.keypoints[i].tolist(),
            }
        )
    return {
        "frame": frame.name,
        "K": np.asarray(frame.K).tolist(),
        "params": {k: getattr(params, k) for k in params.__dataclass_fields__},
        "counts": grasps.counts,
        "table_plane": plane_json(grasps.plane),
        "forward_ms": raw.forward_ms,
        "frame_convention": "camera frame, OpenCV (x right, y down, z forward); gripper: +x approach, z closing",
        "grasps": rows,
    }


def register(app: typer.Typer) -> None:
    @app.command("predict")
    def predict(
        input: Path = typer.Argument(..., help="RGB-D file: our .npz, a KGN demo folder/file, colour+depth PNG, .rrd ..."),
        json_out: Optional[Path] = typer.Option(None, "--json", help="Write the grasps here (default: print a summary only)."),
        checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="Network checkpoint (default assets/kgn.pt)."),
        keypoints: str = typer.Option(DEFAULTS.keypoint_type, "--keypoints", help="box | tetra | tail"),
        solver: str = typer.Option(DEFAULTS.solver, "--solver", help="ITERATIVE | EPNP | P3P | AP3P | IPPE | IPPE_SQUARE | SQPNP"),
        threshold: float = typer.Option(DEFAULTS.threshold, "--threshold", help="Center heatmap threshold, 0 to 1."),
        topk: int = typer.Option(DEFAULTS.topk, "--topk", help=f"Detections kept before PnP, {TOPK_RANGE[0]} to {TOPK_RANGE[1]}."),
        orientation_check: bool = typer.Option(True, "--orientation-check/--no-orientation-check"),
        depth_refine: str = refine_option(),
        runtime: str = runtime_option(),
        nms_kernel: int = nms_option(),
        class_ratio: float = class_ratio_option(),
        max_reproj: float = max_reproj_option(),
        workspace: bool = workspace_option(),
        max_range: float = max_range_option(),
        min_height: float = min_height_option(),
        max_height: float = max_height_option(),
        min_surface_height: float = min_surface_height_option(),
        rank: str = typer.Option(DEFAULTS.rank, "--rank", help="score | reproj"),
        index: Optional[int] = typer.Option(None, "--index", help="Frame index for a KGN demo folder."),
        rrd: str = typer.Option("auto", "--rrd", help="rerun recording: 'auto' (recordings/<time>_<input>.rrd), a path, or 'off'."),
        report: bool = typer.Option(False, "--report", help="Also say where the grasps land (how many on an object, as `eval --real` counts) and how many of the file's stored reference predictions they match (KGN demo frames)."),
    ) -> None:
        """Grasps with pose (4x4, camera frame), width, score, orientation class, reprojection error."""
        from kgn_viz.decode import decode
        from kgn_viz.io import load_frame
        from kgn_viz.jsonout import dumps, write_json
        from kgn_viz.types import FrameError

        # Everything the user typed is checked before the run, so no work is lost to a typo.
        params = decode_params(threshold=threshold, topk=topk, keypoint_type=keypoints, solver=solver,
                               orientation_check=orientation_check, depth_refine=depth_refine, rank=rank,
                               nms_kernel=nms_kernel, class_ratio=class_ratio, max_reproj=max_reproj,
                               workspace=workspace, max_range=max_range, min_height=min_height, max_height=max_height,
                               min_surface_height=min_surface_height)
        check_output(json_out, "--json")
        check_rrd_output(rrd, f"predict_{Path(input).stem}")
        try:
            frame = load_frame(input, index=index) if index is not None else load_frame(input)
        except FrameError as e:
            raise typer.BadParameter(str(e), param_hint="INPUT") from e
        pred = load_predictor(checkpoint, runtime)
        check_network(pred, params)
        raw = pred.forward(frame, params.keypoint_type)
        grasps = decode(raw, frame, params)
        c = grasps.counts
        typer.echo(
            f"{frame.name}: {len(grasps)} grasps ({c.get('above_threshold', 0)} above threshold, "
            f"{c.get('after_orientation', 0)} orientation-consistent, {c.get('valid_pnp', 0)} valid PnP); "
            f"forward {raw.forward_ms:.0f} ms"
        )
        if describe(c):
            typer.echo(describe(c))
        out = grasps_to_json(grasps, frame, params, raw)
        if report:
            from kgn_viz.real_frames import frame_report

            out["report"] = frame_report(frame, grasps)
            typer.echo(dumps(out["report"]))
        if json_out is not None:
            write_json(json_out, out)
            typer.echo(f"wrote {json_out}")
        _record(rrd, input, frame, raw, grasps, params)


def _record(rrd: str, input: Path, frame, raw, grasps, params) -> None:
    """--rrd: the frame, heatmaps, keypoints, grasps (and metrics at 2 cm / 30 deg with GT) to rerun."""
    from kgn_viz.recording import recorder_for

    rec = recorder_for(rrd, source=f"predict_{Path(input).stem}")
    if rec is None:
        return
    with rec:
        rec.log_frame(frame, raw, frame_index=0)
        metrics = None
        if frame.gt is not None:
            from kgn_viz.metrics import compute_metrics

            metrics = compute_metrics(grasps.poses, frame.gt, 0.02, 30.0)
        rec.log_decode(frame, grasps, params, metrics)
    typer.echo(f"wrote {rec.path}")
