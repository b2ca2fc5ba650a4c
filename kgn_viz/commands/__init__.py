"""The CLI's subcommands; each module has ``register(app)``. Options shared by several live here.

Command bodies import the package's heavy parts (torch ~8 s to import here, rerun ~2 s,
pybullet, viser) inside the command, the one place lazy imports are the rule: `kgn-viz --help`
and each command start without the others' dependencies (kgn_viz/cli.py registers all six).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import typer

from kgn_viz.runtimes import DEFAULT_RUNTIME, RUNTIMES
from kgn_viz.refine import check_mode
from kgn_viz.types import DecodeParams

DEFAULTS = DecodeParams()  # the one set of decode defaults: every command and the app start from it

# DecodeParams field -> the option that sets it (so a message names what the user typed).
PARAM_OPTIONS = {"threshold": "--threshold", "topk": "--topk", "keypoint_type": "--keypoints",
                 "solver": "--solver", "rank": "--rank", "depth_refine": "--depth-refine",
                 "orientation_check": "--orientation-check", "nms_kernel": "--nms-kernel",
                 "class_ratio": "--class-ratio", "max_reproj": "--max-reproj"}


def refine_option(default: str = DEFAULTS.depth_refine):
    """``--depth-refine off|surface|learned`` (serve, predict, eval, ablate)."""
    return typer.Option(
        default, "--depth-refine",
        help="Depth scale refinement: off | surface (the paper: center on the observed depth) | "
        "learned (observed depth + the network's dz offset).",
        callback=_check_refine,
    )


def _check_refine(value: str) -> str:
    try:
        return check_mode(value)
    except ValueError as e:
        raise typer.BadParameter(str(e)) from e


def decode_params(**kw) -> DecodeParams:
    """DecodeParams from CLI options; a bad value is a usage error naming its option."""
    from kgn_viz.pnp import SolverError, check_solver
    from kgn_viz.types import ParamError

    try:
        params = DecodeParams(**kw)
    except ParamError as e:
        raise typer.BadParameter(str(e), param_hint=PARAM_OPTIONS.get(e.field)) from None
    try:
        check_solver(params.keypoint_type, params.solver)
    except SolverError as e:
        raise typer.BadParameter(str(e), param_hint="--solver") from None
    return params


def check_output(path: str | Path | None, option: str) -> None:
    """Usage error before any work when ``path`` cannot be written as a file.

    Refuses a folder, a path under an existing file and a place this process cannot write (a
    real probe file, since ``os.access`` says yes to root everywhere). Nothing is created.
    """
    if path is None:
        return
    p = Path(path).expanduser().absolute()
    if p.is_dir():
        raise typer.BadParameter(f"{p} is a folder; give a file name", param_hint=option)
    anc = p.parent
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise typer.BadParameter(f"{p} is under {anc}, which is a file, not a folder", param_hint=option)
    try:
        if p.exists():
            with open(p, "ab"):  # append mode: opens for writing, changes nothing
                pass
        else:
            with tempfile.NamedTemporaryFile(dir=anc, prefix=".kgn_probe_"):
                pass
    except OSError as e:
        raise typer.BadParameter(f"cannot write {p}: {e.strerror or e}", param_hint=option) from None


def check_rrd_output(rrd: str, source: str) -> None:
    """``--rrd`` as :func:`check_output` sees it (after 'auto' / folder resolution)."""
    from kgn_viz.recording import resolve_rrd_option

    check_output(resolve_rrd_option(rrd, source), "--rrd")


def check_network(predictor, params) -> None:
    """BadParameter when the checkpoint cannot serve the decode parameters (no dz head)."""
    try:
        predictor.check_params(params)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--depth-refine") from e


def workspace_option():
    """``--workspace/--no-workspace``: the table-plane workspace filter (serve, predict, eval, ablate)."""
    return typer.Option(
        DEFAULTS.workspace, "--workspace/--no-workspace",
        help="Workspace filter: fit the table plane to the depth image and drop grasps beyond --max-range, "
        "below --min-height or above --max-height (metres above the plane), or over the table (--min-surface-height). "
        "Without a dominant plane only the range rule applies.",
    )


def max_range_option():
    return typer.Option(DEFAULTS.max_range, "--max-range", help="Workspace filter: drop grasp centers farther than this from the camera (m).")


def min_height_option():
    return typer.Option(DEFAULTS.min_height, "--min-height", help="Workspace filter: drop grasp centers lower than this above the table plane (m; negative = a margin below it).")


def max_height_option():
    return typer.Option(DEFAULTS.max_height, "--max-height", help="Workspace filter: drop grasp centers higher than this above the table plane (m).")


def min_surface_height_option():
    return typer.Option(DEFAULTS.min_surface_height, "--min-surface-height", help="Workspace filter: drop grasps whose depth window (around the center pixel) has no point this high above the table plane (m): grasps fired on the table itself.")


def runtime_option():
    """``--runtime auto|onnx|torch`` (serve, predict, eval, ablate): one default everywhere."""
    return typer.Option(
        DEFAULT_RUNTIME, "--runtime",
        help="Network runtime: auto (ONNX Runtime when installed, else PyTorch) | onnx | torch.",
        callback=_check_runtime,
    )


def _check_runtime(value: str) -> str:
    if value not in RUNTIMES:
        raise typer.BadParameter(f"choose one of {', '.join(RUNTIMES)}, got {value!r}")
    return value


def load_predictor(checkpoint, runtime: str = DEFAULT_RUNTIME):
    """Predictor.load with its errors as BadParameter (a missing checkpoint, no ONNX Runtime)."""
    from kgn_viz.onnx_runtime import RuntimeUnavailable
    from kgn_viz.predictor import DEFAULT_CHECKPOINT, CheckpointError, Predictor

    try:
        return Predictor.load(checkpoint or DEFAULT_CHECKPOINT, runtime=runtime)
    except CheckpointError as e:
        raise typer.BadParameter(str(e), param_hint="--checkpoint") from e
    except RuntimeUnavailable as e:
        raise typer.BadParameter(str(e), param_hint="--runtime") from e


def nms_option():
    """``--nms-kernel`` (predict, eval): peak suppression window; 1 keeps every cell above threshold."""
    return typer.Option(DEFAULTS.nms_kernel, "--nms-kernel", help="Peak suppression window per class (odd; 1 = none: more grasps, see docs/coverage.md).")


def class_ratio_option():
    """``--class-ratio`` (predict, eval)."""
    return typer.Option(DEFAULTS.class_ratio, "--class-ratio", help="Also keep other orientation classes at a peak's location scoring >= this x the peak (0 = off).")


def max_reproj_option():
    """``--max-reproj`` (predict, eval)."""
    return typer.Option(DEFAULTS.max_reproj, "--max-reproj", help="Drop grasps whose PnP reprojection error exceeds this (frame px; 0 = off).")



SIM_MAX_GRASPS = 20  # = sim_eval.SimJob.max_grasps (not imported: pybullet stays out of CLI start-up)


def sim_max_grasps_option(extra: str = ""):
    """``--sim-max-grasps`` (eval, ablate): trials per view and grasp set."""
    return typer.Option(SIM_MAX_GRASPS, "--sim-max-grasps", help="Trials per view and grasp set, evenly spaced over "
                        "the grasps (0 = all; a test view has hundreds of ground-truth grasps)." + extra)
