"""Options shared by several CLI commands (each command module has ``register(app)``).

Command bodies import the package's heavy parts (torch ~8 s to import here, rerun ~2 s,
pybullet, viser) inside the command, the one place lazy imports are the rule: `kgn-viz --help`
and each command start without the others' dependencies (commands/cli.py registers every module in its ``COMMANDS``).
"""

from __future__ import annotations

import functools
import inspect
import tempfile
import typing
from pathlib import Path

import typer

from kgn_viz.settings import DEFAULT_RUNTIME, RUNTIMES
from kgn_viz.types import check_mode
from kgn_viz.trials import DEFAULT_PHYSICS, MAX_TRIALS_PER_VIEW, PHYSICS
from kgn_viz.types import DECODE_PRESETS, DEFAULT_DECODE, DEFAULT_PRESET, TOPK_RANGE, DecodeParams

DEFAULTS = DEFAULT_DECODE  # the one set of decode defaults: every command and the app start from it

# DecodeParams field -> (option, help): one table for every command that decodes, so the
# options, their defaults (DEFAULTS) and a bad value's message (naming what the user typed) agree.
DECODE_OPTIONS = {
    "keypoint_type": ("--keypoints", "box | tetra | tail"),
    "solver": ("--solver", "ITERATIVE | EPNP | P3P | AP3P | IPPE | IPPE_SQUARE | SQPNP"),
    "threshold": ("--threshold", "Center heatmap threshold, 0 to 1 (the paper: 0.3)."),
    "topk": ("--topk", f"Detections kept before PnP, {TOPK_RANGE[0]} to {TOPK_RANGE[1]} (the paper: 100)."),
    "orientation_check": ("--orientation-check/--no-orientation-check",
                          "Drop detections whose keypoints disagree with their orientation class."),
    "depth_refine": ("--depth-refine", "Depth scale refinement: off | surface (the paper: center on the observed "
                     "depth) | learned (observed depth + the network's dz offset)."),
    "rank": ("--rank", "success (the learned success score, descending: the first grasps are the likeliest to hold) "
                       "| score (the network's; the paper) | reproj."),
    "nms_kernel": ("--nms-kernel", "Peak suppression window per class (odd; 1 = none: more grasps, see "
                   "docs/coverage.md; the paper: 3)."),
    "class_ratio": ("--class-ratio", "Also keep other orientation classes at a peak's location scoring >= this x "
                    "the peak (0 = off)."),
    "max_reproj": ("--max-reproj", "Drop grasps whose PnP reprojection error exceeds this (frame px; 0 = off)."),
    "collision": ("--collision/--no-collision", "Collision check: drop grasps whose hand (fingers opened "
                  "--finger-clearance beyond the width) would overlap the table plane or the observed surface."),
    "collision_margin": ("--collision-margin", "Collision check: overlap tolerated (m; depth noise, pads touching)."),
    "finger_clearance": ("--finger-clearance", "Collision check: each finger opens this much beyond the grasp's "
                         "half width (m; as the simulated trial)."),
    "max_backoff": ("--max-backoff", "Collision check: a grasp reaching into the table plane moves back along its "
                    "approach until it clears, by at most this (m; 0 = drop it)."),
    "shadow_depth": ("--shadow-depth", "Collision check: the space this far (m) behind an observed surface, along "
                     "the camera ray, counts as occupied (0 = off; docs/collision.md)."),
    "noise_k": ("--noise-k", "Collision check: the hand must clear the table plane by this many times the frame's "
                "measured depth noise (0 = off)."),
    "surface_backoff": ("--surface-backoff/--no-surface-backoff", "Collision check: back a grasp off the observed "
                        "surface too (up to --max-backoff), not only off the table plane."),
    "width_margin": ("--width-margin", "Open every grasp this much wider than its regressed width (m, in all; "
                     "before the collision check)."),
    "repair_width": ("--repair-width", "Collision check: a grasp the observed surface or the shadow rules out is "
                     "tried again opened up to this much wider (m, within the hand's stroke; 0 = off)."),
    "repair_turn": ("--repair-turn", "Collision check: a grasp still ruled out is tried again turned about its approach "
                    "axis, up to this many degrees (deg, 0 = off)."),
    "level_angle": ("--level-angle", "Before the collision check, a grasp the table would lift is made top-down when its "
                    "approach is within this many degrees of straight down, else its closing axis is rolled into the "
                    "table plane when within this many degrees of it (deg; 0 = off)."),
    "center_narrow": ("--center-narrow", "Before the collision check, a grasp at most this wide (m, --width-margin in) moves "
                      "along its closing axis to the middle of the observed points between its fingers (0 = off)."),
    "square_narrow": ("--square-narrow", "With --center-narrow, a narrow grasp is first turned about its approach, up to "
                      "this many degrees, to close square across the elongated object between its pads (0 = off)."),
    "square_grid": ("--square-grid", "With --square-narrow, the observed points the turn reads the object's direction "
                    "on: fine (centring's grid, ~2.5 px apart) | surface (the surface test's, --surface-points)."),
    "pregrasp_check": ("--pregrasp-check", "Collision check: the hand backed off this far along its approach (m; the "
                       "pregrasp, 5 cm in the trial) must clear the table plane and the observed surface too (0 = off)."),
    "surface_points": ("--surface-points", "Collision check: observed points on the depth image's pixel grid that the "
                       "surface test reads (more: finer, slower)."),
    "min_success": ("--min-success", "Drop grasps whose learned trial-success probability (decode.score) is below "
                    "this (0 = off; docs/holds.md)."),
    "success_model": ("--success-model", "Which shipped success score: base (15 features) | far-tip (21: also how "
                      "far behind the observed surface the fingertips reach; hold's)."),
    "success_score": ("--success-score/--no-success-score", "Compute the learned success score of every grasp "
                      "(shown and exported; on whenever --min-success or --rank success asks for it)."),
    "workspace": ("--workspace/--no-workspace", "Workspace filter: fit the table plane to the depth image and drop "
                  "grasps beyond --max-range, below --min-height or above --max-height (metres above the plane), or "
                  "over the table (--min-surface-height). Without a dominant plane only the range rule applies."),
    "max_range": ("--max-range", "Workspace filter: drop grasp centers farther than this from the camera (m)."),
    "min_height": ("--min-height", "Workspace filter: drop grasp centers lower than this above the table plane "
                   "(m; negative = a margin below it)."),
    "max_height": ("--max-height", "Workspace filter: drop grasp centers higher than this above the table plane (m)."),
    "min_surface_height": ("--min-surface-height", "Workspace filter: drop grasps whose depth window (around the "
                           "center pixel) has no point this high above the table plane (m): grasps fired on the "
                           "table itself."),
}
PARAM_OPTIONS = {field: opt.split("/")[0] for field, (opt, _) in DECODE_OPTIONS.items()}


def decode_option(field: str):
    """The typer option that sets one DecodeParams field, defaulting to DEFAULTS."""
    opt, help_ = DECODE_OPTIONS[field]
    extra = {"callback": _check_refine} if field == "depth_refine" else {}
    return typer.Option(getattr(DEFAULTS, field), opt, help=help_, **extra)


def preset_option():
    """``--preset coverage|hold|hold-fine|paper`` (DECODE_PRESETS): a named decode; options typed beside it win."""
    return typer.Option(DEFAULT_PRESET, "--preset", callback=_check_preset,
                        help="A named decode: hold (the default: grasps to execute, they hold in physics and clear real "
                             "surfaces; docs/holds.md), coverage (the most grasps and the fastest decode, fewer of them "
                             "hold), hold-fine (hold with a "
                             "finer surface test: more of its grasps hold, its decode up to 1.5 x slower) or paper "
                             "(the paper's decode). Options typed beside it override its values.")


def _check_preset(value: str) -> str:
    if value not in DECODE_PRESETS:
        raise typer.BadParameter(f"choose one of {', '.join(DECODE_PRESETS)}, got {value!r}")
    return value


def decode_options(exclude: tuple[str, ...] = ()):
    """Decorator: the command gets every DECODE_OPTIONS option (but ``exclude``) and receives
    them as one checked ``params: DecodeParams`` argument instead."""

    def wrap(fn):
        hints = typing.get_type_hints(fn)
        fields = [f for f in DECODE_OPTIONS if f not in exclude]
        types = typing.get_type_hints(DecodeParams)
        wants_typed = "typed" in inspect.signature(fn).parameters
        own = [p.replace(annotation=hints[p.name]) for p in inspect.signature(fn).parameters.values()
               if p.name not in ("params", "typed")]
        added = [inspect.Parameter(f, inspect.Parameter.KEYWORD_ONLY, default=decode_option(f), annotation=types[f])
                 for f in fields]

        @functools.wraps(fn)
        def command(*args, **kw):
            values = {f: kw.pop(f) for f in fields}
            ctx, preset = kw.pop("decode_ctx"), kw.pop("decode_preset")
            # by name: typer ships its own copy of click, whose ParameterSource is another enum
            typed = {f for f in fields if getattr(ctx.get_parameter_source(f), "name", "DEFAULT") != "DEFAULT"}
            # typed, even as the default's name (--preset hold): its fields go over a model's own decode too
            if getattr(ctx.get_parameter_source("decode_preset"), "name", "DEFAULT") != "DEFAULT":
                base = DEFAULTS.with_preset(preset)
                values = {f: v if f in typed else getattr(base, f) for f, v in values.items()}
                typed |= set(DECODE_PRESETS[preset]) & set(values)  # over a model's own decode: only these
            if wants_typed:  # which options the user typed: params_for() puts them over a model's defaults
                kw["typed"] = frozenset(typed)
            return fn(*args, params=decode_params(**values), **kw)

        ctx_param = inspect.Parameter("decode_ctx", inspect.Parameter.KEYWORD_ONLY, annotation=typer.Context)
        preset_param = inspect.Parameter("decode_preset", inspect.Parameter.KEYWORD_ONLY, annotation=str,
                                         default=preset_option())
        command.__signature__ = inspect.Signature(own + [preset_param] + added + [ctx_param])
        command.__annotations__ = {p.name: p.annotation for p in own + [preset_param] + added + [ctx_param]}
        return command

    return wrap


def params_for(predictor, params: DecodeParams, typed: frozenset[str]) -> DecodeParams:
    """The decode a command runs with ``predictor``: the model's own default decode (the shipped
    network: ``DEFAULTS``; an original KGN checkpoint: the original's, ``ORIGINAL_DECODE``)
    with the options the user typed (``typed``, from ``decode_options``) on top."""
    base = getattr(predictor, "decode_defaults", DEFAULTS)
    if base == DEFAULTS:
        return params
    return decode_params(**{**{f: getattr(base, f) for f in DECODE_OPTIONS},
                            **{f: getattr(params, f) for f in typed}})


def _check_refine(value: str) -> str:
    try:
        return check_mode(value)
    except ValueError as e:
        raise typer.BadParameter(str(e)) from e


def decode_params(**kw) -> DecodeParams:
    """DecodeParams from CLI options; a bad value is a usage error naming its option."""
    from kgn_viz.decode.pnp import SolverError, check_solver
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
    from kgn_viz.recording.paths import resolve_rrd_option

    check_output(resolve_rrd_option(rrd, source), "--rrd")


def check_network(predictor, params) -> None:
    """BadParameter when the checkpoint cannot serve the decode parameters (no dz head)."""
    try:
        predictor.check_params(params)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint=PARAM_OPTIONS.get(getattr(e, "field", ""), "--depth-refine")) from e


def runtime_option():
    """``--runtime auto|int8|onnx|torch`` (serve, predict, eval, ablate): one default everywhere."""
    return typer.Option(
        DEFAULT_RUNTIME, "--runtime",
        help="Network runtime: auto (ONNX Runtime: int8 for the shipped weights, float32 for other checkpoints; "
             "PyTorch if ONNX Runtime is missing) | int8 (quantize any checkpoint on first use, cached) | "
             "onnx (float32) | torch.",
        callback=_check_runtime,
    )


def _check_runtime(value: str) -> str:
    if value not in RUNTIMES:
        raise typer.BadParameter(f"choose one of {', '.join(RUNTIMES)}, got {value!r}")
    return value


def load_predictor(checkpoint, runtime: str = DEFAULT_RUNTIME, demo_extras: bool = False):
    """The predictor of a checkpoint of either kind (ours, or an original KGN one), with its errors
    as BadParameter (a missing or mismatched checkpoint, no ONNX Runtime)."""
    from kgn_viz.network.onnx import RuntimeUnavailable
    from kgn_viz.network.original_checkpoint import OriginalCheckpointError
    from kgn_viz.network.original_predictor import load_any
    from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, CheckpointError

    try:
        return load_any(checkpoint or DEFAULT_CHECKPOINT, runtime=runtime, demo_extras=demo_extras)
    except (CheckpointError, OriginalCheckpointError) as e:
        raise typer.BadParameter(str(e), param_hint="--checkpoint") from e
    except RuntimeUnavailable as e:
        raise typer.BadParameter(str(e), param_hint="--runtime") from e




def sim_physics_option():
    """``--sim-physics`` (eval, ablate): the trials' physics setting by name (kgn_viz.trials.PHYSICS)."""
    return typer.Option(DEFAULT_PHYSICS, "--sim-physics", help=f"Trial physics: {' | '.join(PHYSICS)}. vgn (default): "
                        "VGN's 1/240 s steps x 150 solver iterations, converged; fast: 1/120 s x 30, about 5x cheaper, "
                        "but it lets grasps a millimetre or a degree off a thin stick slip (docs/sim_trials.md).")


def sim_params(physics: str):
    """TrialParams for ``--sim-physics``; an unknown name is a BadParameter naming the choices."""
    from kgn_viz.trials.world import TrialParams  # lazy: pybullet loads only when trials run

    try:
        return TrialParams.physics(physics)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--sim-physics") from e


def sim_max_grasps_option(extra: str = ""):
    """``--sim-max-grasps`` (eval, ablate): trials per view and grasp set."""
    return typer.Option(MAX_TRIALS_PER_VIEW, "--sim-max-grasps", help="Trials per view and grasp set, evenly spaced over "
                        "the grasps (0 = all; a test view has hundreds of ground-truth grasps)." + extra)
