"""Decode cached network outputs into 2D detections and 6-DoF grasps (never re-runs the network).

The steps, in the code's order (docs/conventions.md shows this list; a test keeps the two equal):

<!-- decode steps -->
1. Candidates (`detect`): every heatmap cell by default (`nms_kernel` 1), or the local maxima
   of each class channel in an `nms_kernel` window (the paper: 3), optionally plus other classes
   at a maximum's pixel (`class_ratio`); top-k (`topk`) over all channels at once; scores below
   `threshold` dropped.
2. Read at the integer pixel: keypoints = pixel + that class's offsets; center = pixel + `reg`;
   width = `w` of the class (floored at 0); `dz` where the network has it. Output pixels times
   `RawOutputs.scale` give frame pixels.
3. Orientation consistency (`orientation_check`): a detection whose class, recomputed from its
   decoded left -> right keypoints, differs from its channel is dropped.
4. PnP (`solver`, `decode.pnp`; an impossible keypoint / solver pair is a `SolverError`):
   invalid solutions (NaN, z <= 0) dropped; the reprojection error is kept.
5. Reprojection cap (`max_reproj`, frame px, 0 = off): keypoints no rigid gripper explains.
6. Depth refinement (`depth_refine`, `decode.refine`): "surface" puts the center on the observed
   depth D(center) (the paper), "learned" at D(center) + dz (dz >= `dz_min`); the translation
   moves along its camera ray; a grasp without valid depth there is dropped.
7. Collision check (`collision`, `decode.collision`): the width opened by `width_margin`, fingers
   opened `finger_clearance` beyond it; with `level_angle`, a hand the table would lift is first
   made top-down when its approach is within that many degrees of it, else rolled until its
   closing axis lies in the table plane (`decode.level`); a hand reaching into the table plane
   (raised by `noise_k` times the frame's depth noise, `decode.occlusion`) backs off along its
   approach up to `max_backoff`, else it is dropped; a hand overlapping the observed surface by
   more than `collision_margin` (negative: nearer than that) is dropped, and one reaching up to
   `shadow_depth` behind it (the occluded space along the camera ray) too, unless opening it up
   to `repair_width` wider or turning it up to `repair_turn` degrees about its approach clears it.
   With `center_narrow`, a grasp at most that wide is first moved along its closing axis to the
   middle of the observed points between its pads (`decode.centering`), after, with `square_narrow`,
   turning it about its approach (up to that many degrees) to close square across an elongated
   object; the surface test reads
   `surface_points` grid points; with `pregrasp_check`, the hand that far back along its approach
   (where the approach starts) must clear the table plane and the observed surface too.
8. Workspace filter (`workspace`, `decode.workspace`): centers beyond `max_range`, below
   `min_height` or above `max_height` over the table plane, or over a pixel that sees the table
   itself (`min_surface_height`) are dropped.
9. Success score (`min_success`, `success_score`, `rank` "success"; `decode.score`): a learned
   trial-success probability per grasp, by the shipped score `success_model` names; grasps below `min_success`
   are dropped.
10. Rank (`rank`): by score, descending, by reprojection error, ascending, or by success score, descending.
<!-- /decode steps -->

``counts``: above_threshold, after_orientation, valid_pnp, (within_reproj,) (levelled,) the collision
check's ``collision.RULE_KEYS`` (with the clearance options also ``occlusion.SHADOW_KEY`` and
``occlusion.REPAIRED_KEY`` / ``occlusion.TURNED_KEY``), then with the workspace filter table_plane (1 found, 0 none: the plane rules passed everything) and the
removals per rule (``workspace.RULE_KEYS``), and shown.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from kgn_viz.decode.level import level_low_grasps
from kgn_viz.decode.original import original_candidates
from kgn_viz.decode.collision import (
    PREGRASP_KEY, RULE_KEYS as CL_KEYS, SAMPLE_POINTS, check_collisions, observed_points, pregrasp_clear,
)
from kgn_viz.decode.occlusion import REPAIRED_KEY, SHADOW_KEY, TURNED_KEY, clear_grasps, plane_noise
from kgn_viz.decode.centering import center_narrow, fine_grid
from kgn_viz.decode.score import SuccessModel, shipped_model, success_scores
from kgn_viz.gripper import PANDA_MAX_WIDTH, collision_box_arrays
from kgn_viz.io.gripper_models import GripperModel, stroke_counts
from kgn_viz.keypoints import KEYPOINT_TYPES, NUM_CLASSES, orientation_class
from kgn_viz.decode.pnp import check_solver, solve_batch
from kgn_viz.decode.refine import refine_translations
from kgn_viz.conventions import surface_depth, window_radius
from kgn_viz.types import DecodeParams, Detections, Grasps, RawOutputs, RGBDFrame
from kgn_viz.decode.workspace import RULE_KEYS, fit_table_plane, window_heights, workspace_mask
from kgn_viz.types import TablePlane



def peak_mask(hm: np.ndarray, kernel: int = 3) -> np.ndarray:
    """True where a score is the maximum of its kernel x kernel neighbourhood in its own channel
    (kernel odd; 1 keeps every cell)."""
    if kernel < 1 or kernel % 2 == 0:
        raise ValueError(f"nms_kernel must be an odd number >= 1, got {kernel}")
    r = kernel // 2
    if r == 0:
        return np.ones(hm.shape, bool)
    p = np.pad(hm, ((0, 0), (r, r), (r, r)), mode="constant", constant_values=-np.inf)
    H, W = hm.shape[1:]
    m = p[:, r : H + r, r : W + r].copy()
    for dy in range(kernel):  # separable would be fewer ops; at 3x3 on 9 x 60 x 80 this is ~0.3 ms
        for dx in range(kernel):
            if dy == r and dx == r:
                continue
            np.maximum(m, p[:, dy : dy + H, dx : dx + W], out=m)
    return hm >= m


def candidate_scores(hm: np.ndarray, nms_kernel: int = 3, class_ratio: float = 0.0) -> np.ndarray:
    """Scores (M, H, W) of the cells that may become detections, 0 elsewhere.

    A cell is a candidate when it is a peak of its own class channel. With ``class_ratio`` r
    in (0, 1], a cell is also a candidate when its location holds another class's peak of
    score s and its own score is at least r * s: a second orientation at the same center (a
    cylinder seen from the side has grasps of several in-image angles at one pixel), which
    per-channel suppression drops whenever that class peaks one cell away.
    """
    peak = peak_mask(hm, nms_kernel)
    scores = np.where(peak, hm, 0.0)
    if class_ratio > 0:
        loc = scores.max(axis=0)  # best peak score at each location
        extra = (hm >= class_ratio * loc) & (loc > 0)
        scores = np.where(extra, hm, scores)
    return scores


def detect(raw: RawOutputs, params: DecodeParams) -> Detections:
    """Top-k peaks above the threshold -> centers, keypoints, classes, widths (frame pixels)."""
    hm = raw.hm
    M, H, W = hm.shape
    if params.keypoint_type not in raw.kpt:
        raise ValueError(f"no {params.keypoint_type!r} keypoint head in these outputs (have {sorted(raw.kpt)})")
    if raw.label_mask is not None:  # encoded labels: exactly the labelled cells
        scores = np.where(raw.label_mask, hm, 0.0).reshape(-1)
    else:
        scores = candidate_scores(hm, params.nms_kernel, params.class_ratio).reshape(-1)
    k = int(min(max(params.topk, 0), scores.size))
    counts = {"above_threshold": 0, "after_orientation": 0, "valid_pnp": 0, "shown": 0}
    if k == 0:
        return _empty_detections(counts)
    top = np.argpartition(-scores, k - 1)[:k]
    top = top[np.argsort(-scores[top], kind="stable")]
    top = top[scores[top] >= params.threshold]
    counts["above_threshold"] = len(top)
    if len(top) == 0:
        return _empty_detections(counts)
    m, rem = np.divmod(top, H * W)
    y, x = np.divmod(rem, W)
    s = raw.scale
    centers = np.stack([x + raw.reg[0, y, x], y + raw.reg[1, y, x]], -1) * s
    off = raw.kpt[params.keypoint_type].reshape(M, 4, 2, H, W)[m, :, :, y, x]  # (N, 4, 2)
    kpts = (off + np.stack([x, y], -1)[:, None, :]) * s
    det = Detections(
        centers=centers.astype(np.float64),
        keypoints=kpts.astype(np.float64),
        scores=scores[top].astype(np.float64),
        classes=m.astype(np.int64),
        widths=np.maximum(raw.w[m, y, x].astype(np.float64), 0.0),  # a regressed width can dip below 0
        counts=counts,
        dz=None if raw.dz is None else raw.dz[m, y, x].astype(np.float64),
    )
    if params.orientation_check:
        ok = orientation_class(det.keypoints) == det.classes
        det = _subset(det, ok)
    counts["after_orientation"] = len(det)
    det.counts = counts
    return det


def frame_plane(frame: RGBDFrame, params: DecodeParams) -> TablePlane | None:
    """The table plane the workspace filter uses for this frame (None: filter off or no plane)."""
    return fit_table_plane(frame.depth, frame.K, params.max_range) if params.workspace else None


@dataclass(frozen=True)
class FrameGeometry:
    """What decode reads off a frame's depth image whatever the detections: fitted once per frame by
    callers that re-decode it often (the app's sliders, the ablation's pairs)."""

    plane: TablePlane | None  # the workspace filter's table plane (None: filter off or no plane)
    points: np.ndarray | None  # the collision check's observed points (None: check off), the success score's too
    noise: float | None = None  # the frame's depth noise at the table (decode.occlusion.plane_noise; None: not measured)
    surface: np.ndarray | None = None  # the surface test's points at surface_points (None: ``points``)
    fine: np.ndarray | None = None  # centring's grid (decode.centering.fine_grid; None: centring off)


def frame_geometry(frame: RGBDFrame, params: DecodeParams) -> FrameGeometry:
    """The table plane (workspace filter on) and the observed points (collision check on) of a frame."""
    plane = frame_plane(frame, params)
    points = observed_points(frame.depth, frame.K, params.max_range, plane) if params.collision else None
    noise = plane_noise(frame.depth, frame.K, plane, params.max_range) if params.collision and params.noise_k > 0 else None
    fine = fine_grid(frame.depth, frame.K, params.max_range, plane) if params.center_narrow > 0 else None
    return FrameGeometry(plane, points, noise, _surface_points(frame, params, plane, points), fine)


def geometry_key(params: DecodeParams) -> tuple:
    """The settings ``frame_geometry`` reads: a cached FrameGeometry of the same frame serves while these stay."""
    return (params.workspace, params.collision, params.max_range, params.noise_k > 0, params.surface_points,
            params.center_narrow > 0)


def _surface_points(frame: RGBDFrame, params: DecodeParams, plane, points) -> np.ndarray | None:
    """The surface test's grid when it differs from the default one (None: ``points``)."""
    if not params.collision or params.surface_points == SAMPLE_POINTS:
        return None
    return observed_points(frame.depth, frame.K, params.max_range, plane, params.surface_points)


SUCCESS_KEY = "success_low"  # Grasps.counts: dropped because the learned success score is below min_success


def uses_success(params: DecodeParams) -> bool:
    """Whether decode computes the learned success score (decode.score) of its grasps."""
    return params.success_score or params.min_success > 0 or params.rank == "success"


def uses_clearance(params: DecodeParams) -> bool:
    """Whether the collision step runs decode.occlusion's clearance (shadow, noise margin, surface back-off)."""
    return params.collision and (params.shadow_depth > 0 or params.noise_k > 0 or params.surface_backoff
                                 or params.repair_width > 0 or params.repair_turn > 0)


def decode(raw: RawOutputs, frame: RGBDFrame, params: DecodeParams, geometry: FrameGeometry | None = None,
           gripper: GripperModel | None = None, score_model: SuccessModel | None = None) -> Grasps:
    """Detections -> PnP -> (depth refinement) -> collision check -> workspace filter -> ranked 6-DoF
    grasps (camera frame).

    ``geometry``: a precomputed ``frame_geometry(frame, params)`` (callers that re-decode one frame
    often, with the same workspace, collision and max_range settings); by default it is made here.
    ``gripper``: a hand model applied after the network (io.gripper_models): grasps outside its
    stroke are dropped (counted ``gripper_too_wide`` / ``gripper_too_narrow``) and the collision
    check uses its boxes; None keeps the gripper-agnostic widths and the Panda's boxes.
    ``score_model``: the success score to rank and threshold by (a candidate's, ``score.load_model(path)``);
    None: the shipped one.
    """
    check_solver(params.keypoint_type, params.solver)
    boxes = _hand_boxes(gripper)  # the hand every check sees
    lap = StageClock()
    geometry = geometry or frame_geometry(frame, params)
    plane = geometry.plane if params.workspace else None
    if params.workspace or params.collision:
        lap("geometry")
    if raw.original is not None:  # steps 1-4 by the original code's rules (decode.original)
        det, poses, reproj, counts = original_candidates(raw, frame, params)
        lap("detect + PnP")
        if len(det) == 0:
            return _no_grasps(counts, params, plane, lap.ms)
    else:
        det = detect(raw, params)
        counts = dict(det.counts)
        lap("detect")
        if len(det) == 0:
            return _no_grasps(counts, params, plane, lap.ms)
        res = solve_batch(det.keypoints, frame.K, params.keypoint_type, params.solver)
        ok = np.asarray(res.valid, bool)
        counts["valid_pnp"] = int(ok.sum())
        poses = np.asarray(res.poses)[ok].copy()
        reproj = np.asarray(res.reproj_errors)[ok]
        det = _subset(det, ok)
        lap("PnP")
    if params.max_reproj > 0:
        fit = reproj <= params.max_reproj
        poses, reproj, det = poses[fit], reproj[fit], _subset(det, fit)
        counts["within_reproj"] = int(fit.sum())
    if params.depth_refine != "off" and len(poses):
        D = surface_depth(frame.depth, det.centers, window_radius(raw.scale))
        poses[:, :3, 3], keep = refine_translations(poses[:, :3, 3], D, det.dz, params.depth_refine,
                                                    -np.inf if raw.from_labels else params.dz_min)
        poses, reproj, det = poses[keep], reproj[keep], _subset(det, keep)
        lap("refine")
    if gripper is not None:
        fits, stroke = stroke_counts(gripper, det.widths)
        counts.update(stroke)
        poses, reproj, det = poses[fits], reproj[fits], _subset(det, fits)
        lap("stroke")
    if params.width_margin > 0:  # wider than regressed: the executed hand opens by this too
        det.widths = det.widths + params.width_margin
        if gripper is not None:  # ... as far as its stroke lets it (the stroke check read the regressed widths)
            det.widths = np.minimum(det.widths, gripper.stroke)
    if params.level_angle > 0 and plane is not None:
        poses, levelled = level_low_grasps(poses, det.widths + 2 * params.finger_clearance, plane, params.level_angle,
                                           boxes)
        counts["levelled"] = int(levelled.sum())
    if params.center_narrow > 0:  # before the check, so that it sees the moved hand
        fine = geometry.fine if geometry.fine is not None else fine_grid(frame.depth, frame.K, params.max_range, plane)
        square_points = None
        if params.square_grid == "surface" and params.square_narrow > 0:  # squaring on the surface test's grid
            square_points = _surface_grid(frame, params, geometry, plane)
        poses, centred = center_narrow(poses, det.widths, fine, params.center_narrow, params.square_narrow,
                                       square_points)
        counts["centred"] = int(centred.sum())
    if params.collision:
        points = _surface_grid(frame, params, geometry, plane)
        if uses_clearance(params):
            noise = geometry.noise if geometry.noise is not None else (
                plane_noise(frame.depth, frame.K, plane, params.max_range) if params.noise_k > 0 else 0.0)
            cl = clear_grasps(poses, det.widths, points, frame.depth, frame.K, plane, margin=params.collision_margin,
                              clearance=params.finger_clearance, max_backoff=params.max_backoff,
                              table_clearance=params.noise_k * noise, shadow_depth=params.shadow_depth,
                              surface_backoff=params.surface_backoff, repair_width=params.repair_width,
                              repair_turn=params.repair_turn,
                              max_width=PANDA_MAX_WIDTH if gripper is None else gripper.stroke, box_arrays=boxes)
        else:
            cl = check_collisions(poses, det.widths, points, plane, params.collision_margin, params.finger_clearance,
                                  params.max_backoff, boxes)
        counts.update(cl.counts)
        if cl.widths is not None:
            det.widths = cl.widths
        poses, reproj, det = cl.poses[cl.free], reproj[cl.free], _subset(det, cl.free)
        if params.pregrasp_check > 0:  # the hand where the approach starts (the grasp pose is checked above)
            ok = pregrasp_clear(poses, det.widths, points, plane, params.pregrasp_check, params.collision_margin,
                                params.finger_clearance, boxes)
            counts[PREGRASP_KEY] = int((~ok).sum())
            poses, reproj, det = poses[ok], reproj[ok], _subset(det, ok)
        lap("collision")
    if params.workspace:
        surface = None if plane is None else window_heights(frame.depth, frame.K, det.centers,
                                                            window_radius(raw.scale), plane)
        keep, removed = workspace_mask(poses[:, :3, 3], surface, plane, params.max_range, params.min_height,
                                       params.max_height, params.min_surface_height)
        counts.update(table_plane=int(plane is not None), **removed)
        poses, reproj, det = poses[keep], reproj[keep], _subset(det, keep)
    success = None
    if uses_success(params):
        success = success_scores(poses, det.widths, det.scores, reproj, frame.depth, frame.K, plane,
                                 _observed_points(frame, params, geometry, plane), params.finger_clearance, boxes,
                                 score_model or shipped_model(params.success_model))
        if params.min_success > 0:
            keep = success >= params.min_success
            counts[SUCCESS_KEY] = int((~keep).sum())
            poses, reproj, det, success = poses[keep], reproj[keep], _subset(det, keep), success[keep]
        lap("success score")
    if params.rank == "success" and success is not None:
        order = np.argsort(-success, kind="stable")
    else:
        order = np.argsort(-det.scores, kind="stable") if params.rank == "score" else np.argsort(reproj, kind="stable")
    counts.pop("shown", None)
    counts["shown"] = len(order)  # last: the count after every step
    lap("workspace + rank" if params.workspace else "rank")
    return Grasps(
        poses=poses[order],
        widths=det.widths[order],
        scores=det.scores[order],
        classes=det.classes[order],
        reproj_errors=reproj[order],
        keypoints=det.keypoints[order],
        centers=det.centers[order],
        counts=counts,
        plane=plane,
        stage_ms=lap.ms,
        success=None if success is None else success[order],
    )


def score_grasps(grasps: Grasps, frame: RGBDFrame, params: DecodeParams, geometry: FrameGeometry | None = None,
                 gripper: GripperModel | None = None, index=None) -> np.ndarray:
    """The learned success score of decoded ``grasps`` (those at ``index``; default all), as ``decode`` computes
    it with ``success_score`` on, for the same frame, settings and hand: for a caller that shows one grasp's
    score without scoring every grasp (each grasp's score depends on that grasp alone)."""
    idx = np.arange(len(grasps)) if index is None else np.atleast_1d(np.asarray(index, np.int64))
    if len(idx) == 0:
        return np.zeros(0)
    geometry = geometry or frame_geometry(frame, params)
    plane = grasps.plane if params.workspace else None
    return success_scores(grasps.poses[idx], grasps.widths[idx], grasps.scores[idx], grasps.reproj_errors[idx],
                          frame.depth, frame.K, plane, _observed_points(frame, params, geometry, plane),
                          params.finger_clearance, _hand_boxes(gripper), shipped_model(params.success_model))


def _hand_boxes(gripper: GripperModel | None):
    """widths -> (centers, halves) of the hand's boxes: a gripper model's, else the Panda's."""
    return collision_box_arrays if gripper is None else gripper.collision_box_arrays


def _surface_grid(frame: RGBDFrame, params: DecodeParams, geometry: FrameGeometry, plane) -> np.ndarray:
    """The surface test's observed points (at ``surface_points``): the frame geometry's, else made now."""
    if params.surface_points == SAMPLE_POINTS:
        return _observed_points(frame, params, geometry, plane)
    if geometry.surface is not None:
        return geometry.surface
    return observed_points(frame.depth, frame.K, params.max_range, plane, params.surface_points)


def _observed_points(frame: RGBDFrame, params: DecodeParams, geometry: FrameGeometry, plane) -> np.ndarray:
    """The collision check's observed points (off the table): the frame geometry's, else made now."""
    return geometry.points if geometry.points is not None else observed_points(frame.depth, frame.K, params.max_range,
                                                                               plane)


def stage_times(raw: RawOutputs, grasps: Grasps) -> dict[str, float]:
    """ms per stage of one frame, network then decode (preprocess, forward, detect, PnP, refine, ...)."""
    net = dict(raw.stage_ms) or {"forward": raw.forward_ms}
    return {**net, **grasps.stage_ms}


def format_stage_times(ms: dict[str, float], size: tuple[int, int] | None = None) -> str:
    """One line: "640x480: preprocess 4 ms, forward 300 ms, ... (total 320 ms)"."""
    parts = ", ".join(f"{k} {v:.1f} ms" for k, v in ms.items())
    head = f"{size[0]}x{size[1]}: " if size else ""
    return f"{head}{parts} (total {sum(ms.values()):.0f} ms)"


class StageClock:
    """``lap(name)`` adds the time since the previous lap to ``ms[name]`` (the per-stage readout)."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t = time.perf_counter()

    def __call__(self, name: str) -> None:
        t = time.perf_counter()
        self.ms[name] = self.ms.get(name, 0.0) + (t - self._t) * 1e3
        self._t = t


def _no_grasps(counts: dict, params: DecodeParams, plane: TablePlane | None, stage_ms: dict | None = None) -> Grasps:
    """No detection reached PnP: zero counts for every later step that is on."""
    g = Grasps.empty()
    counts = {k: v for k, v in counts.items() if k != "shown"}
    if params.collision:
        counts.update(dict.fromkeys(CL_KEYS + ((SHADOW_KEY,) if uses_clearance(params) else ())
                                    + ((REPAIRED_KEY,) if params.repair_width > 0 else ())
                                    + ((TURNED_KEY,) if params.repair_turn > 0 else ()), 0))
    if params.workspace:
        counts.update(table_plane=int(plane is not None), **dict.fromkeys(RULE_KEYS, 0))
    if params.min_success > 0:
        counts[SUCCESS_KEY] = 0
    g.counts, g.plane, g.stage_ms = {**counts, "shown": 0}, plane, dict(stage_ms or {})
    return g


def _subset(det: Detections, idx) -> Detections:
    return Detections(det.centers[idx], det.keypoints[idx], det.scores[idx], det.classes[idx], det.widths[idx],
                      dict(det.counts), None if det.dz is None else det.dz[idx])


def _empty_detections(counts: dict) -> Detections:
    return Detections(np.zeros((0, 2)), np.zeros((0, 4, 2)), np.zeros(0), np.zeros(0, np.int64), np.zeros(0), dict(counts))


def encoded_labels(frame: RGBDFrame, stride: int = 8) -> RawOutputs:
    """A stand-in "perfect network": RawOutputs encoding the frame's ground truth.

    ``stride`` is in frame pixels per output pixel (the compact model's is 8: 320-wide input,
    output stride 4). Decoding these shows the ceiling the decode itself sets (one grasp per
    (pixel, class), peak suppression, top-k) with exact keypoints; ``dz`` comes from the
    frame's depth. A frame without ground truth gives empty outputs, not an error.
    """
    from kgn_viz.network.targets import encode_targets  # lazy: targets imports torch (~8 s here), decode must not

    W, H = frame.size
    gt = frame.gt
    poses = gt.poses if gt is not None else np.zeros((0, 4, 4))
    widths = gt.widths if gt is not None else np.zeros(0)
    t = encode_targets(poses, widths, frame.K, (W // stride, H // stride), stride=stride,
                       max_grasps=max(len(poses), 1), depth=frame.depth, depth_radius=window_radius(stride))
    raw = raw_from_targets(t, float(stride))
    if raw.dz is None:  # no grasp with depth (e.g. no ground truth): still a dz head, so any mode decodes
        raw.dz = np.zeros_like(raw.w)
    return raw


def raw_from_targets(t: dict[str, np.ndarray], scale: float) -> RawOutputs:
    """Ground-truth targets written as network outputs (for tests and label debugging).

    Heatmap = the target heatmap; reg/kpt/w hold the target values at the target pixels.
    """
    M, H, W = t["hm"].shape
    n = int(t["count"])
    ind, cls = t["ind"][:n], t["cls"][:n]
    y, x = np.divmod(ind, W)
    reg = np.zeros((2, H, W), np.float32)
    reg[:, y, x] = t["reg"][:n].T
    w = np.zeros((M, H, W), np.float32)
    w[cls, y, x] = t["wid"][:n]
    dz = None
    if "dz_mask" in t and t["dz_mask"][:n].any():  # targets encoded with depth
        dz = np.zeros((M, H, W), np.float32)
        dz[cls, y, x] = t["dz"][:n]
    kpt = {}
    for i, typ in enumerate(KEYPOINT_TYPES):
        k = np.zeros((M, 8, H, W), np.float32)
        k[cls, :, y, x] = t["kpt"][:n, i]
        kpt[typ] = k.reshape(M * 8, H, W)
    assert M == NUM_CLASSES
    labelled = np.zeros((M, H, W), bool)
    labelled[cls, y, x] = True
    return RawOutputs(hm=t["hm"].copy(), reg=reg, w=w, kpt=kpt, scale=scale, dz=dz, label_mask=labelled)
