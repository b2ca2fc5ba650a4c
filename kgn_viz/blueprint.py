"""The default rerun layout for kgn-viz recordings, and the entity paths it refers to.

The entity tree (one place, used by :mod:`kgn_viz.recording.recorder` and :mod:`kgn_viz.io.rrd`):

``world``                        ViewCoordinates: RIGHT_HAND_Z_UP (table frame) when the frame carries
                                 ``meta["T_world_cam"]`` (generator), else RDF (world = camera frame)
``world/camera``                 Transform3D (T_world_cam, identity without one),
                                 Pinhole (K, image size, camera_xyz = RDF), exact K as AnyValues
``world/camera/rgb``             Image (lossless)
``world/camera/depth``           DepthImage float32 metres (meter = 1, lossless)
``world/camera/heatmap``         max-over-classes center heatmap, colour-mapped RGBA over the RGB
``world/camera/keypoints/pred``  Points2D, 4 per detection, class id = detection index + 1,
                                 keypoint ids 0..3; AnnotationContext draws the keypoint shape
``world/camera/keypoints/gt``    the same for the ground-truth grasps
``world/camera/centers/pred``    Points2D grasp centers
``world/grasps``                 Transform3D (the camera pose again: grasps are camera-frame)
``world/grasps/pred``|``gt``     LineStrips3D light gripper skeletons (4 segments per grasp)
``world/grasps/reference``       the KGN demo's stored predictions, when the frame has them
``world/trial/hand``             a pybullet grasp trial (kgn_viz.trials.world): Transform3D of the hand per
                                 sample, Boxes3D palm; ``hand/left``|``right`` finger pads
``world/trial/object_<i>``       Transform3D per sample + Mesh3D of each scene object
``trial/outcome``                TextDocument: the trial's outcome and grasp
``heatmap/per_class``            Tensor (class, height, width) of the center heatmap
``metrics/{gsr,gcr,osr}``        Scalars
``counts/*``                     Scalars: pipeline counts (above_threshold, ..., shown, n_gt)
``params``                       TextDocument: decode parameters, source, metrics as markdown
``notes``                        TextDocument (static): what produced the recording

Timelines: ``frame`` (sequence, one per scene/frame) and ``decode`` (sequence, one per decode
change), so scrubbing ``decode`` replays how a slider moved the result; ``trial`` (duration,
seconds of simulated time) replays a grasp trial.
"""

from __future__ import annotations

import rerun.blueprint as rrb

CAMERA = "world/camera"
RGB = f"{CAMERA}/rgb"
DEPTH = f"{CAMERA}/depth"
HEATMAP = f"{CAMERA}/heatmap"
KPTS_PRED = f"{CAMERA}/keypoints/pred"
KPTS_GT = f"{CAMERA}/keypoints/gt"
CENTERS_PRED = f"{CAMERA}/centers/pred"
GRASPS = "world/grasps"
GRASPS_PRED = f"{GRASPS}/pred"
GRASPS_GT = f"{GRASPS}/gt"
GRASPS_REF = f"{GRASPS}/reference"
HEATMAP_STACK = "heatmap/per_class"
TRIAL = "world/trial"
TRIAL_OUTCOME = "trial/outcome"
METRICS = "metrics"
COUNTS = "counts"
PARAMS = "params"
NOTES = "notes"

FRAME_TIMELINE = "frame"
DECODE_TIMELINE = "decode"
TRIAL_TIMELINE = "trial"


def default_blueprint():
    """Image with keypoints, heatmap over the image, 3D scene, metrics/counts over time."""
    image_view = rrb.Spatial2DView(
        name="RGB + keypoints",
        origin=CAMERA,
        contents=["+ $origin/rgb", "+ $origin/keypoints/**", "+ $origin/centers/**"],
    )
    heat_view = rrb.Spatial2DView(
        name="Center heatmap",
        origin=CAMERA,
        contents=["+ $origin/rgb", "+ $origin/heatmap"],
    )
    view_3d = rrb.Spatial3DView(
        name="3D grasps",
        origin="world",
        contents=["+ $origin/**", f"- /{HEATMAP}", f"- /{CAMERA}/keypoints/**", f"- /{CAMERA}/centers/**"],
    )
    metrics_view = rrb.TimeSeriesView(name="GSR / GCR / OSR", origin=METRICS)
    counts_view = rrb.TimeSeriesView(name="Pipeline counts", origin=COUNTS)
    params_view = rrb.TextDocumentView(name="Decode parameters", origin=PARAMS)
    stack_view = rrb.TensorView(name="Heatmap per class", origin=HEATMAP_STACK)
    notes_view = rrb.TextDocumentView(name="Notes", origin=NOTES)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(image_view, heat_view),
            rrb.Vertical(
                view_3d,
                rrb.Tabs(metrics_view, counts_view, params_view, stack_view, notes_view),
                row_shares=[3, 2],
            ),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline=DECODE_TIMELINE, state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False,
    )
