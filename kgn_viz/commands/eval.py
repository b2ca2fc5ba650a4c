"""`kgn-viz eval`: GSR / GCR / OSR on a dataset split, printed beside the paper's table."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer

from kgn_viz.commands.options import (
    check_network, check_output, check_rrd_output, decode_options, load_predictor, params_for, runtime_option,
    sim_max_grasps_option, sim_params, sim_physics_option,
)
from kgn_viz.commands.inputs import color_topic_option, depth_topic_option, every_option, frame_option
from kgn_viz.commands.robot import (
    approach_cone_option, cone_axis_option, gripper_option, max_width_option, min_width_option, object_mask_option,
    robot_setup, workspace_box_option,
)
from kgn_viz.types import DecodeParams


def register(app: typer.Typer) -> None:
    @app.command("eval")
    @decode_options(exclude=("rank",))  # ranking does not change what a prediction matches
    def eval_(
        data: Optional[Path] = typer.Option(None, "--data", help="Dataset folder written by `kgn-viz generate` (has split.json)."),
        real: Optional[List[Path]] = typer.Option(None, "--real", help="Folder of real frames without grasp labels (any supported format; repeatable): per frame the grasps and the share on an object, pooled figures."),
        checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="Network checkpoint (default assets/kgn.pt)."),
        json_out: Optional[Path] = typer.Option(None, "--json", help="Write every number (and per-view rows) here."),
        split: str = typer.Option("test", "--split", help="test | all | train"),
        runtime: str = runtime_option(),
        paper: str = typer.Option("auto", "--paper", help="Paper rows to print beside ours: single | multi | auto (from the data's meta) | none."),
        max_views: int = typer.Option(0, "--max-views", help="Use only the first N views (0 = all)."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
        rrd: str = typer.Option("off", "--rrd", help="rerun recording of every view: 'auto' (recordings/<time>_eval_<data>.rrd), a path, or 'off' (default: a full eval is hundreds of frames)."),
        backend: str = typer.Option("local", "--backend", help="local (this process, or --workers processes) | ray (one task per view on a Ray cluster; needs the cluster extra, docs/cluster.md)."),
        workers: int = typer.Option(1, "--workers", help="Processes (local) or CPUs of the local Ray started without --address."),
        address: Optional[str] = typer.Option(None, "--address", help="Ray cluster to join (e.g. 10.0.0.1:6379); every node must see --data and --checkpoint at the same path."),
        sim: bool = typer.Option(False, "--sim", help="Also execute the predicted grasps with a Panda hand in pybullet (kgn_viz.trials.world): simulated success rate (SSR) per shape with the outcome breakdown."),
        sim_gt: bool = typer.Option(False, "--sim-gt", help="Also execute the ground-truth grasps (checks the labels)."),
        sim_max_grasps: int = sim_max_grasps_option(),
        sim_first: int = typer.Option(0, "--sim-first", min=0, help="Also try each view's first N predicted grasps in the decode's order (what the app draws first and a robot tries first) and report them apart: the first grasp's SSR and the first N's."),
        sim_physics: str = sim_physics_option(),
        compare: Optional[List[Path]] = typer.Option(None, "--compare", help="Another checkpoint (repeatable; e.g. the official kgnv2.pth) evaluated on the same views, each with the decode it serves; a table of every model side by side."),
        frame_i: Optional[int] = frame_option(),
        every: Optional[int] = every_option(),
        color_topic: Optional[str] = color_topic_option(),
        depth_topic: Optional[str] = depth_topic_option(),
        gripper: Optional[str] = gripper_option("the collision check and --sim use its boxes"),
        approach_cone: Optional[float] = approach_cone_option(
            "--data: the generator's world frame, default straight down; --real: the camera frame, default into the "
            "fitted table plane"),
        cone_axis: Optional[str] = cone_axis_option("--data: world frame, z up; --real: camera frame"),
        workspace_box: Optional[str] = workspace_box_option("--data: world frame, --real: camera frame"),
        object_mask_opt: Optional[str] = object_mask_option(
            "'seg', the view's segmentation (--real: frames without one skip the rule)"),
        min_width: Optional[float] = min_width_option(),
        max_width: Optional[float] = max_width_option(),
        *,
        params: DecodeParams,  # the decode options (commands.DECODE_OPTIONS but --rank), checked
        typed: frozenset = frozenset(),  # which of them the user typed (over an original checkpoint's own decode)
    ) -> None:
        """Network + decode + PnP on every view; pooled rates at (1 cm, 20), (2 cm, 30), (3 cm, 45 deg).
        With --real: where the grasps land on real frames (on an object or not), no labels needed."""
        from kgn_viz.backends.executors import BackendError, make_backend
        from kgn_viz.synth.dataset import list_views
        from kgn_viz.evaluate.tasks import EvalJob, evaluate_on
        from kgn_viz.evaluate.views import format_model_comparison, format_table
        from kgn_viz.jsonout import write_json
        from kgn_viz.network.predictor import DEFAULT_CHECKPOINT

        check_output(json_out, "--json")
        trial_params = sim_params(sim_physics) if sim or sim_gt else None  # a bad name fails before any work
        if object_mask_opt not in (None, "seg"):
            raise typer.BadParameter("eval takes only 'seg' (each view's segmentation)", param_hint="--object-mask")
        robot = robot_setup(gripper, None, None, None, approach_cone, cone_axis, workspace_box, object_mask_opt,
                            min_width, max_width)
        if (data is None) == (not real):
            raise typer.BadParameter("give either --data (a generated dataset) or --real (folders of real frames)")
        for c in compare or []:
            if not c.is_file():
                raise typer.BadParameter(f"no checkpoint at {c}", param_hint="--compare")
        if real:
            _eval_real(real, checkpoint, runtime, params, typed, json_out, progress, frame_i, every, compare or [],
                       robot, (color_topic, depth_topic))
            return
        if (color_topic, depth_topic) != (None, None):
            raise typer.BadParameter("--color-topic / --depth-topic pick the topics of a recording given to --real",
                                     param_hint="--color-topic")
        check_rrd_output(rrd, f"eval_{data.name}")
        try:
            views = list_views(data, split=split)
        except Exception as e:
            raise typer.BadParameter(f"cannot list {split!r} views in {data}: {e}", param_hint="--data") from e
        if max_views > 0:
            views = views[:max_views]
        if not views:
            raise typer.BadParameter(f"no {split!r} views in {data}", param_hint="--data")
        pred = load_predictor(checkpoint, runtime)
        base_params, params = params, params_for(pred, params, typed)
        check_network(pred, params)
        try:
            # spawn: this process has run torch, whose OpenMP threads do not survive a fork.
            runner = make_backend(backend, workers, address, start_method="spawn")
        except ValueError as e:
            raise typer.BadParameter(str(e), param_hint="--backend") from e
        if rrd != "off" and (backend != "local" or workers > 1):
            raise typer.BadParameter("--rrd records in this process: use it with --backend local --workers 1",
                                     param_hint="--rrd")
        from kgn_viz.recording.recorder import recorder_for

        sim_job = None
        if sim or sim_gt:
            from kgn_viz.trials.evaluate import SimJob

            sim_job = SimJob(predictions=sim, ground_truth=sim_gt, max_grasps=sim_max_grasps, first=sim_first,
                             gripper=robot.gripper, params=trial_params)
        job = EvalJob(str((checkpoint or DEFAULT_CHECKPOINT).resolve()), params, runtime=runtime, sim=sim_job,
                      gripper=robot.gripper, filters=robot.filters if robot.filters.active else None)
        rec = recorder_for(rrd, source=f"eval_{data.name}")
        try:
            with runner:
                run = evaluate_on(runner, views, job, predictor=pred, recorder=rec, progress=progress)
        except BackendError as e:
            raise typer.BadParameter(str(e), param_hint="--backend") from e
        finally:
            if rec is not None:
                rec.close()
                typer.echo(f"wrote {rec.path}")
        if run.failed:
            for f in run.failed:
                typer.echo(f"  {f['view']} failed: {f['error']}", err=True)
            typer.echo(f"{len(run.failed)} of {len(views)} view(s) failed; nothing pooled", err=True)
            raise typer.Exit(1)
        res = run.result
        res.run.update(data=str(data), split=split, checkpoint=str(checkpoint or DEFAULT_CHECKPOINT),
                       runtime=pred.runtime)
        if paper == "auto":
            try:
                meta = json.loads((data / "split.json").read_text()).get("meta", {})
            except Exception:
                meta = {}
            multi = bool(meta.get("multi")) or "multi" in str(meta.get("mode", "")) or "multi" in data.name
            paper = "multi" if multi else "single"
        typer.echo(format_table(res, None if paper == "none" else paper, title=f"{data} ({split})"))
        out = res.to_json()
        if compare:
            models = {(checkpoint or DEFAULT_CHECKPOINT).name: res}
            for c in compare:  # the same views through each other model, with the decode it serves
                other = load_predictor(c, runtime)
                p2 = params_for(other, base_params, typed)
                check_network(other, p2)
                job2 = EvalJob(str(c.resolve()), p2, runtime=runtime, sim=sim_job)
                with make_backend(backend, workers, address, start_method="spawn") as runner2:
                    run2 = evaluate_on(runner2, views, job2, predictor=other, progress=progress)
                if run2.failed:
                    typer.echo(f"{c.name}: {len(run2.failed)} view(s) failed; left out of the comparison", err=True)
                    continue
                run2.result.run.update(data=str(data), split=split, checkpoint=str(c))
                models[c.name] = run2.result
            typer.echo(format_model_comparison(models))
            out["compare"] = {name: r.to_json() for name, r in models.items()}
        if json_out is not None:
            write_json(json_out, out)
            typer.echo(f"wrote {json_out}")


def _eval_real(folders: list[Path], checkpoint: Optional[Path], runtime: str, params, typed, json_out: Optional[Path],
               progress: bool, frame: Optional[int] = None, every: Optional[int] = None,
               compare: list[Path] = (), robot=None, topics: tuple = (None, None)) -> None:
    """--real: the on-object report over every frame in the folders, printed as a table (and JSON);
    ``robot`` (commands.robot.RobotSetup): the gripper and the execution filters, camera frame; ``topics``: the
    recordings' colour and depth topics (--color-topic / --depth-topic; None: the defaults)."""
    from kgn_viz.jsonout import write_json
    from kgn_viz.network.predictor import DEFAULT_CHECKPOINT
    from kgn_viz.evaluate.real_frames import format_real_comparison, format_real_table, frames_in, real_report
    from kgn_viz.io.bags import is_recording, recording_items
    from kgn_viz.types import FrameError

    for d in folders:
        if not (d.is_dir() or is_recording(d)):
            raise typer.BadParameter(f"{d} is not a folder or a recording", param_hint="--real")
    if topics != (None, None) and not any(is_recording(d) for d in folders):
        raise typer.BadParameter("--color-topic / --depth-topic need a recording (.bag, .mcap, a ROS 2 bag folder) "
                                 "given to --real", param_hint="--color-topic")
    try:  # a recording gives its frames (all, or those --frame / --every pick), with their grasp stability
        paths = recording_items(frames_in([d for d in folders if not is_recording(d)])
                                + [d for d in folders if is_recording(d)], frame, every, topics=topics)
    except (FrameError, ValueError) as e:
        raise typer.BadParameter(str(e), param_hint="--real") from e
    if not paths:
        raise typer.BadParameter(f"no openable frames in {', '.join(map(str, folders))}", param_hint="--real")
    reports = {}
    for ckpt in [checkpoint or DEFAULT_CHECKPOINT, *compare]:  # each model with the decode it serves
        pred = load_predictor(ckpt, runtime)
        p = params_for(pred, params, typed)
        check_network(pred, p)
        try:
            r = real_report(paths, pred, p, progress=progress, gripper=None if robot is None else robot.gripper,
                            filters=None if robot is None or not robot.filters.active else robot.filters,
                            cone_axis_given=robot is not None and robot.cone_axis_given, topics=topics)
        except FrameError as e:
            raise typer.BadParameter(str(e), param_hint="--real") from e
        r["folders"] = [d.name for d in folders]  # names only: a report carries no machine's paths
        r["checkpoint"] = str(ckpt)
        reports[Path(ckpt).name] = r
        typer.echo(format_real_table(r) if not compare else f"## {Path(ckpt).name}\n\n{format_real_table(r)}")
    res = next(iter(reports.values()))
    if compare:
        typer.echo(format_real_comparison(reports))
        res = {**res, "compare": reports}
    if json_out is not None:
        write_json(json_out, res)
        typer.echo(f"wrote {json_out}")
