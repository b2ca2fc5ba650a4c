"""`kgn-viz predict`: run KGN on any supported RGB-D file and write the grasps as JSON."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from kgn_viz.commands.options import (check_network, check_output, check_rrd_output, decode_options, load_predictor,
                                      params_for, runtime_option)
from kgn_viz.decode.collision import describe as describe_collisions
from kgn_viz.decode.occlusion import describe as describe_shadow
from kgn_viz.decode.pipeline import format_stage_times, stage_times
from kgn_viz.types import DecodeParams, preset_name
from kgn_viz.decode.workspace import describe, plane_json
from kgn_viz.commands.bundles import (BUNDLE_HELP, bundle_params, checkpoint_identity, compare_to_bundle,
                                      write_predict_bundle)
from kgn_viz.commands.inputs import (DEPTH_SCALE_HELP, INTRINSICS_HELP, SHIFT_HELP, color_topic_option,
                                     depth_topic_option, every_option, frame_option, open_frames, parse_fixes)
from kgn_viz.commands.robot import (
    apply_robot, approach_cone_option, cone_axis_option, describe_stroke, export_for, gripper_option, max_width_option,
    min_width_option, object_mask_option, robot_setup, workspace_box_option,
)
from kgn_viz.decode.execution import FilterError, describe as describe_execution
from kgn_viz.io.grasp_export import export_json, write_export


def grasps_to_json(grasps, frame, params, raw, model: dict | None = None, decode_ms: float | None = None) -> dict:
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
        if grasps.success is not None:  # the learned success score (decode.score), when it was computed
            rows[-1]["success"] = float(grasps.success[i])
    return {
        "frame": frame.name,
        "K": np.asarray(frame.K).tolist(),
        "params": {k: getattr(params, k) for k in params.__dataclass_fields__},
        "counts": grasps.counts,
        "table_plane": plane_json(grasps.plane),
        "forward_ms": raw.forward_ms,
        "decode_ms": decode_ms,
        # ms per stage (network: preprocess, forward; decode: detect, PnP, refine, collision, filters)
        "stage_ms": stage_times(raw, grasps),
        "model": model or {},
        # which decode ran: the original KGN pipeline's steps 1-4 for an original checkpoint
        "decode": "original KGN pipeline (ivalab/KGN), then kgn-viz's enabled filters" if raw.original is not None
        else "kgn-viz",
        "frame_convention": "camera frame, OpenCV (x right, y down, z forward); gripper: +x approach, z closing",
        "grasps": rows,
    }


def model_identity(pred, checkpoint) -> dict:
    """Which network made the grasps: its kind, file, runtime (int8 and float32 grasps differ by a little) and
    (original checkpoints) hash and option set."""
    spec = getattr(pred, "spec", None)
    if spec is not None:
        return {"kind": "original KGN", "file": spec.source, "sha256": spec.sha256, "version": spec.version,
                "input": spec.input_mod, "heads": dict(spec.heads), "runtime": pred.runtime}
    return {"kind": "kgn-viz", "file": Path(checkpoint).name if checkpoint else "kgn.pt", "runtime": pred.runtime}


def register(app: typer.Typer) -> None:
    @app.command("predict")
    @decode_options()
    def predict(
        input: Path = typer.Argument(..., help="RGB-D file: our .npz, a KGN demo folder/file, colour+depth PNG, .rrd ..."),
        json_out: Optional[Path] = typer.Option(None, "--json", help="Write the grasps here (default: print a summary only)."),
        checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="Network checkpoint (default assets/kgn.pt)."),
        runtime: str = runtime_option(),
        index: Optional[int] = typer.Option(None, "--index", help="Frame index for a KGN demo folder."),
        rrd: str = typer.Option("auto", "--rrd", help="rerun recording: 'auto' (recordings/<time>_<input>.rrd), a path, or 'off'."),
        report: bool = typer.Option(False, "--report", help="Also say where the grasps land (how many on an object, as `eval --real` counts) and how many of the file's stored reference predictions they match (KGN demo frames)."),
        demo_extras: bool = typer.Option(False, "--demo-extras", help="Original KGN checkpoints: also the original demo's extras (widths + 5 cm, grasps beyond 0.9 m dropped)."),
        frame_i: Optional[int] = frame_option(),
        every: Optional[int] = every_option(),
        depth_scale: Optional[float] = typer.Option(None, "--depth-scale", help=DEPTH_SCALE_HELP),
        intrinsics: Optional[str] = typer.Option(None, "--intrinsics", help=INTRINSICS_HELP),
        shift_depth: Optional[str] = typer.Option(None, "--shift-depth", help=SHIFT_HELP),
        bundle: Optional[Path] = typer.Option(None, "--bundle", help=BUNDLE_HELP),
        color_topic: Optional[str] = color_topic_option(),
        depth_topic: Optional[str] = depth_topic_option(),
        gripper: Optional[str] = gripper_option("the collision check and the export use it"),
        tcp_offset: Optional[float] = typer.Option(None, "--tcp-offset", help="TCP: this far (m) behind the fingertip midpoint along the approach (default: the gripper's own)."),
        camera_to_base: Optional[Path] = typer.Option(None, "--camera-to-base", help="Camera pose in the robot's base frame: JSON 4x4 list, {translation, quaternion_xyzw}, or eye-in-hand {mode, T_flange_cam[, T_base_flange]}."),
        flange_pose: Optional[Path] = typer.Option(None, "--flange-pose", help="Eye-in-hand: the flange pose in the base frame when this frame was taken (same formats)."),
        approach_cone: Optional[float] = approach_cone_option("default straight down: base -z, else into the fitted table"),
        cone_axis: Optional[str] = cone_axis_option("base frame with --camera-to-base, else camera frame"),
        workspace_box: Optional[str] = workspace_box_option("base frame with --camera-to-base, else camera frame"),
        object_mask_opt: Optional[str] = object_mask_option("'seg' (the frame's segmentation) or a mask image (non-zero = object)"),
        min_width: Optional[float] = min_width_option(),
        max_width: Optional[float] = max_width_option(),
        export: Optional[Path] = typer.Option(None, "--export", help="Write the grasps for a robot: .json (TCP poses, camera and base frames), .npy (graspnetAPI GraspGroup), .mcap (ROS 2 PoseArray in the base frame + .mcap.json sidecar); docs/formats.md."),
        export_fmt: Optional[str] = typer.Option(None, "--format", help="json | graspnet | mcap (default: from --export's extension)."),
        *,
        params: DecodeParams,  # the decode options (commands.DECODE_OPTIONS), checked
        typed: frozenset = frozenset(),  # which of them the user typed
    ) -> None:
        """Grasps with pose (4x4, camera frame), width, score, orientation class, reprojection error."""
        from kgn_viz.decode.pipeline import decode
        from kgn_viz.jsonout import dumps, write_json
        from kgn_viz.types import FrameError

        # Everything the user typed is checked before the run (the decode options already), so no work
        # is lost to a typo.
        check_output(json_out, "--json")
        check_output(bundle, "--bundle")
        check_output(export, "--export")
        if bundle is not None and every is not None:
            raise typer.BadParameter("a bundle holds one frame: use --frame N", param_hint="--bundle")
        check_rrd_output(rrd, f"predict_{Path(input).stem}")
        setup = robot_setup(gripper, tcp_offset, camera_to_base, flange_pose, approach_cone, cone_axis, workspace_box,
                            object_mask_opt, min_width, max_width, export, export_fmt)
        fixes = parse_fixes(depth_scale, intrinsics, shift_depth)
        frames = open_frames(input, frame_i, every, index, fixes, topics=(color_topic, depth_topic))
        try:
            i, frame = next(frames)
        except (FrameError, ValueError) as e:
            raise typer.BadParameter(str(e), param_hint="INPUT") from e
        pred = load_predictor(checkpoint, runtime, demo_extras)
        params = bundle_params(frame, params_for(pred, params, typed), typed)  # a bundle's settings, typed on top
        check_network(pred, params)
        if every is not None:  # a recording, frame by frame: one JSON with a row per frame
            _predict_every(input, (i, frame), frames, pred, params, model_identity(pred, checkpoint), json_out)
            return
        frames.close()  # one frame: the recording (if any) is closed now
        raw = pred.forward(frame, params.keypoint_type)
        t0 = time.perf_counter()
        grasps = decode(raw, frame, params, gripper=setup.gripper)
        try:
            grasps = apply_robot(setup, grasps, frame)
        except FilterError as e:
            raise typer.BadParameter(str(e), param_hint="--object-mask") from None
        decode_ms = (time.perf_counter() - t0) * 1e3
        c = grasps.counts
        # an original checkpoint runs its own decode (said below), which no preset names
        preset = None if getattr(pred, "decode_defaults", None) else preset_name(params)
        typer.echo(
            f"{frame.name}: {len(grasps)} grasps{f' (decode preset {preset})' if preset else ''} "
            f"({c.get('above_threshold', 0)} above threshold, "
            f"{c.get('after_orientation', 0)} orientation-consistent, {c.get('valid_pnp', 0)} valid PnP); "
            f"forward {raw.forward_ms:.0f} ms, decode {decode_ms:.0f} ms ({frame.size[0]}x{frame.size[1]})"
        )
        typer.echo(f"time per stage ({pred.runtime}) {format_stage_times(stage_times(raw, grasps), frame.size)}")
        for line in (describe_collisions(c), describe_shadow(c), describe(c), describe_execution(c),
                     describe_stroke(c, setup.gripper)):
            if line:
                typer.echo(line)
        out = grasps_to_json(grasps, frame, params, raw, model_identity(pred, checkpoint), decode_ms)
        if report:
            from kgn_viz.evaluate.real_frames import frame_report

            out["report"] = frame_report(frame, grasps)
            typer.echo(dumps(out["report"]))
        if setup.any:
            out["robot"] = export_json(export_for(setup, grasps, frame))
        if export is not None:
            typer.echo("wrote " + ", ".join(str(p) for p in write_export(export, export_for(setup, grasps, frame), export_fmt)))
        if json_out is not None:
            write_json(json_out, out)
            typer.echo(f"wrote {json_out}")
        compare_to_bundle(frame, grasps, pred.runtime)
        if bundle is not None:
            write_predict_bundle(bundle, frame, params, grasps, checkpoint_identity(pred, checkpoint, out["model"]),
                                 str(input))
        _record(rrd, input, frame, raw, grasps, params)


def _record(rrd: str, input: Path, frame, raw, grasps, params) -> None:
    """--rrd: the frame, heatmaps, keypoints, grasps (and metrics at 2 cm / 30 deg with GT) to rerun."""
    from kgn_viz.recording.recorder import recorder_for

    rec = recorder_for(rrd, source=f"predict_{Path(input).stem}")
    if rec is None:
        return
    with rec:
        rec.log_frame(frame, raw, frame_index=0)
        metrics = None
        if frame.gt is not None:
            from kgn_viz.evaluate.metrics import compute_metrics

            metrics = compute_metrics(grasps.poses, frame.gt, 0.02, 30.0)
        rec.log_decode(frame, grasps, params, metrics)
    typer.echo(f"wrote {rec.path}")


def _predict_every(input: Path, first, rest, pred, params, model: dict, json_out) -> None:
    """--every K: the grasps of each picked frame (one line each), and one JSON ``{"file", "frames": [...]}``."""
    from kgn_viz.decode.pipeline import decode
    from kgn_viz.jsonout import write_json
    from kgn_viz.types import FrameError

    def picked():
        yield first
        yield from rest

    rows, it = [], picked()
    while True:
        try:
            i, frame = next(it)
        except StopIteration:
            break
        except (FrameError, ValueError) as e:
            raise typer.BadParameter(str(e), param_hint="INPUT") from e
        raw = pred.forward(frame, params.keypoint_type)
        grasps = decode(raw, frame, params)
        typer.echo(f"frame {i}: {len(grasps)} grasps")
        rows.append({"index": i, **grasps_to_json(grasps, frame, params, raw, model)})
    if json_out is not None:
        write_json(json_out, {"file": Path(input).name, "frames": rows})
        typer.echo(f"wrote {json_out}")
