"""The robot options of ``predict`` (and, without the base frame and export, ``eval --data``): gripper, TCP,
camera-to-base, execution filters, export.

Everything the user typed is parsed and checked by ``robot_setup`` before the network runs; a bad
value is a usage error naming the option. ``apply_robot`` applies the execution filters to decoded
grasps (the gripper's width limit and boxes run inside the decode), ``export_for`` builds the export.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from kgn_viz.decode.execution import ExecutionFilters, FilterError, filter_grasps, object_mask, resolve_cone_axis
from kgn_viz.io.grasp_export import ExportError, GraspExport, export_format
from kgn_viz.io.gripper_models import GripperModel, GripperModelError, load_gripper
from kgn_viz.io.robot_frames import CameraToBase, TransformError, load_camera_to_base

MAX_MASK_BYTES = 64 * 1024 * 1024
GRIPPER_CHOICES = "franka_panda | robotiq_2f85 | robotiq_2f140 | a .json / .yaml file (docs/grippers.md)"


# The robot options of predict and eval, one factory each: the commands differ only in the frame an axis or a box
# is read in and in what uses the gripper, which each passes in.
def gripper_option(uses: str):
    return typer.Option(None, "--gripper", help=f"Your hand: {GRIPPER_CHOICES}. Grasps wider than its stroke are "
                                                f"dropped; {uses}. Default: the gripper-agnostic widths, the Panda's boxes.")


def approach_cone_option(axis: str):
    return typer.Option(None, "--approach-cone", help=f"Keep grasps whose approach is within this many degrees of "
                                                      f"--cone-axis ({axis}).")


def cone_axis_option(frame: str):
    return typer.Option(None, "--cone-axis", help=f"x,y,z of the approach cone's axis ({frame}).")


def workspace_box_option(frame: str):
    return typer.Option(None, "--workspace-box", help=f"xmin,ymin,zmin,xmax,ymax,zmax (m): keep grasp points inside "
                                                      f"({frame}).")


def object_mask_option(choices: str):
    return typer.Option(None, "--object-mask", help=f"Keep grasps whose point lands on an object: {choices}.")


def min_width_option():
    return typer.Option(None, "--min-width", help="Keep grasps at least this wide (m).")


def max_width_option():
    return typer.Option(None, "--max-width", help="Keep grasps at most this wide (m).")


@dataclass(frozen=True)
class RobotSetup:
    gripper: GripperModel | None  # None: gripper-agnostic widths, the Panda's boxes (the default)
    camera_to_base: CameraToBase | None
    filters: ExecutionFilters
    cone_axis_given: bool  # False: "down" (base -z, else into the fitted table plane, else the view axis)
    mask_file: Path | None  # --object-mask FILE (None with 'seg' or off)
    export: Path | None
    fmt: str | None

    @property
    def any(self) -> bool:
        return self.gripper is not None or self.camera_to_base is not None or self.filters.active or self.export is not None

    @property
    def hand(self) -> GripperModel:
        return self.gripper if self.gripper is not None else load_gripper(None)


def _floats(text: str, n: int, option: str) -> tuple[float, ...]:
    try:
        v = tuple(float(x) for x in text.replace(" ", "").split(","))
    except ValueError:
        raise typer.BadParameter(f"expected {n} comma-separated numbers, got {text!r}", param_hint=option) from None
    if len(v) != n or not all(np.isfinite(v)):
        raise typer.BadParameter(f"expected {n} comma-separated finite numbers, got {text!r}", param_hint=option)
    return v


def robot_setup(gripper: Optional[str] = None, tcp_offset: Optional[float] = None,
                camera_to_base: Optional[Path] = None, flange_pose: Optional[Path] = None,
                approach_cone: Optional[float] = None, cone_axis: Optional[str] = None,
                workspace_box: Optional[str] = None, object_mask_opt: Optional[str] = None,
                min_width: Optional[float] = None, max_width: Optional[float] = None,
                export: Optional[Path] = None, fmt: Optional[str] = None) -> RobotSetup:
    try:
        model = None if gripper is None else load_gripper(gripper)
    except GripperModelError as e:
        raise typer.BadParameter(str(e), param_hint="--gripper") from None
    if tcp_offset is not None:
        try:
            model = (model or load_gripper(None)).with_tcp_offset(tcp_offset)
        except GripperModelError as e:
            raise typer.BadParameter(str(e), param_hint="--tcp-offset") from None
    if flange_pose is not None and camera_to_base is None:
        raise typer.BadParameter("--flange-pose needs --camera-to-base (the hand-eye calibration)", param_hint="--flange-pose")
    try:
        c2b = None if camera_to_base is None else load_camera_to_base(camera_to_base, flange_pose)
    except TransformError as e:
        raise typer.BadParameter(str(e), param_hint="--camera-to-base") from None
    axis = (0.0, 0.0, -1.0) if cone_axis is None else _floats(cone_axis, 3, "--cone-axis")
    box = None if workspace_box is None else _floats(workspace_box, 6, "--workspace-box")
    mask_file = None
    if object_mask_opt is not None and object_mask_opt != "seg":
        mask_file = Path(object_mask_opt)
        if not mask_file.is_file():
            raise typer.BadParameter(f"mask image {mask_file} does not exist ('seg' uses the frame's segmentation)",
                                     param_hint="--object-mask")
    try:
        filters = ExecutionFilters(cone_deg=approach_cone, cone_axis=axis,
                                   box_min=None if box is None else box[:3], box_max=None if box is None else box[3:],
                                   use_mask=object_mask_opt is not None, width_min=min_width, width_max=max_width)
    except FilterError as e:
        raise typer.BadParameter(str(e), param_hint="--approach-cone / --workspace-box / --min-width") from None
    if export is not None:
        try:
            export_format(export, fmt)
        except ExportError as e:
            raise typer.BadParameter(str(e), param_hint="--export") from None
    return RobotSetup(model, c2b, filters, cone_axis is not None, mask_file, export, fmt)


def _read_mask(path: Path) -> np.ndarray:
    import cv2

    if path.stat().st_size > MAX_MASK_BYTES:
        raise FilterError(f"mask image {path} is larger than {MAX_MASK_BYTES // 2**20} MiB")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FilterError(f"mask image {path} could not be read (expected a PNG / JPEG / TIFF, non-zero = object)")
    return img


def apply_robot(setup: RobotSetup, grasps, frame):
    """The execution filters on decoded grasps: the kept subset with every rule's removals in its counts."""
    f = setup.filters
    if not f.active:
        return grasps
    axis = resolve_cone_axis(f.cone_axis, setup.cone_axis_given, setup.camera_to_base is not None, grasps.plane)
    mask = None
    if f.use_mask:
        mask = object_mask(frame, None if setup.mask_file is None else _read_mask(setup.mask_file))
    T = None if setup.camera_to_base is None else setup.camera_to_base.T_base_cam
    # with a camera-to-base transform the cone's axis and the box are both in the base frame
    return filter_grasps(grasps, frame, replace(f, cone_axis=tuple(axis)), T, mask)


def export_for(setup: RobotSetup, grasps, frame) -> GraspExport:
    return GraspExport(grasps.poses, grasps.widths, grasps.scores, setup.hand, setup.camera_to_base,
                       frame=frame.name)


def describe_stroke(counts: dict, gripper: GripperModel | None) -> str:
    """One line on the gripper's width limit ('' without a gripper)."""
    if gripper is None or "gripper_too_wide" not in counts:
        return ""
    return (f"{gripper.label}: {counts['gripper_too_wide']} grasps wider than its {gripper.stroke * 1e3:.0f} mm stroke "
            f"dropped" + (f", {counts['gripper_too_narrow']} narrower than {gripper.min_width * 1e3:.0f} mm"
                          if counts.get("gripper_too_narrow") else ""))
