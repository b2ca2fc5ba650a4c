"""The CLI's subcommands; each module has ``register(app)``. Options shared by several live here."""

from __future__ import annotations

import typer

from kgn_viz.runtimes import DEFAULT_RUNTIME, RUNTIMES
from kgn_viz.refine import check_mode
from kgn_viz.types import DecodeParams

DEFAULTS = DecodeParams()  # the one set of decode defaults: every command and the app start from it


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
        "below --min-height or above --max-height (metres above the plane). Without a dominant plane only the range rule applies.",
    )


def max_range_option():
    return typer.Option(DEFAULTS.max_range, "--max-range", help="Workspace filter: drop grasp centers farther than this from the camera (m).")


def min_height_option():
    return typer.Option(DEFAULTS.min_height, "--min-height", help="Workspace filter: drop grasp centers lower than this above the table plane (m; negative = a margin below it).")


def max_height_option():
    return typer.Option(DEFAULTS.max_height, "--max-height", help="Workspace filter: drop grasp centers higher than this above the table plane (m).")


def min_surface_height_option():
    return typer.Option(DEFAULTS.min_surface_height, "--min-surface-height", help="Workspace filter: drop grasps whose center pixel sees a surface lower than this above the table plane (m): grasps fired on the table itself.")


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


def decode_params(**kw) -> DecodeParams:
    """DecodeParams from command options; an invalid value is a BadParameter naming it."""
    try:
        return DecodeParams(**kw)
    except ValueError as e:
        raise typer.BadParameter(str(e)) from e
