"""Typed dataclasses at the seams of the pipeline (docs/conventions.md data flow).

source -> RGBDFrame -> RawOutputs (cached) -> Detections -> Grasps -> Metrics
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from kgn_viz.conventions import FINGER_CLEARANCE
from kgn_viz.keypoints import KEYPOINT_TYPES

TOPK_RANGE = (1, 1000)  # detections kept before PnP (the paper uses 100)
NMS_KERNEL_MAX = 99  # peak suppression window, output pixels
SUCCESS_MODELS = ("base", "far-tip")  # the shipped success scores (decode.score.SCORE_FILES)
SQUARE_GRIDS = ("fine", "surface")  # the observed points squaring reads (DecodeParams.square_grid)
RANKS = ("score", "reproj", "success")  # success: decode.score's learned trial-success probability, descending
SOLVERS = ("ITERATIVE", "EPNP", "P3P", "AP3P", "IPPE", "IPPE_SQUARE", "SQPNP")  # OpenCV PnP solvers (decode.pnp says which takes which keypoint set)
REFINE_MODES = ("off", "surface", "learned")  # depth refinement (decode.refine)


def _number(field: str, label: str, v, lo: float, hi: float, whole: bool = False) -> float:
    """``v`` as a finite real number in [lo, hi] (a whole number when ``whole``), else ParamError."""
    kind = "a whole number" if whole else "a number"
    rng = f"in [{lo:g}, {hi:g}]" if math.isfinite(hi) else f">= {lo:g}"
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v) or (whole and v != int(v)):
        raise ParamError(field, f"{label} must be {kind} {rng}, got {v!r}")
    if not lo <= v <= hi:
        raise ParamError(field, f"{label} must be {rng}, got {v:g}")
    return v


class FrameError(ValueError):
    """Bad RGB-D input; the message names the problem."""


class ParamError(ValueError):
    """A decode parameter out of its range; ``field`` names the DecodeParams field."""

    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field = field


def check_mode(mode) -> str:
    """Normalise a refinement mode (bools from older code: True -> "surface")."""
    if mode is True:
        return "surface"
    if mode is False or mode is None:
        return "off"
    if mode not in REFINE_MODES:
        raise ValueError(f"depth refinement must be one of {', '.join(REFINE_MODES)}, got {mode!r}")
    return mode


def require_dz(mode: str, has_dz: bool) -> None:
    """ValueError when ``learned`` refinement is asked of a network (or outputs) without a dz
    head, e.g. a checkpoint trained before it. The one check the CLI, the app and decode share."""
    if check_mode(mode) == "learned" and not has_dz:
        raise ValueError("learned depth refinement needs a network with a dz head; this one has none "
                         "(choose surface or off, or a checkpoint trained with the dz head)")


@dataclass
class GroundTruth:
    """Ground-truth grasps in the camera frame (OpenCV)."""

    poses: np.ndarray  # (N, 4, 4) float64
    widths: np.ndarray  # (N,) metres
    object_ids: np.ndarray  # (N,) int, index into object_types
    object_types: list[str]  # one shape name per object id

    def __post_init__(self) -> None:
        self.poses = np.asarray(self.poses, dtype=np.float64)
        if self.poses.size == 0:
            self.poses = self.poses.reshape(0, 4, 4)  # an empty list of grasps has no shape to check
        if self.poses.ndim != 3 or self.poses.shape[1:] != (4, 4):
            raise FrameError(f"ground-truth poses must be N x 4 x 4, got shape {self.poses.shape}")
        self.widths = np.asarray(self.widths, dtype=np.float64).reshape(-1)
        self.object_ids = np.asarray(self.object_ids, dtype=np.int64).reshape(-1)
        self.object_types = [str(s) for s in self.object_types]
        n = len(self.poses)
        if len(self.widths) != n or len(self.object_ids) != n:
            raise FrameError(
                f"ground truth: {n} poses but {len(self.widths)} widths and "
                f"{len(self.object_ids)} object ids"
            )

    def __len__(self) -> int:
        return len(self.poses)


CAMERA_POSE_KEY = "T_world_cam"  # the one meta key for a frame's camera pose


@dataclass
class RGBDFrame:
    """One RGB-D view. Everything downstream of a source sees only this type."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres, 0 = missing
    K: np.ndarray  # (3, 3) float64 intrinsics
    gt: GroundTruth | None = None
    seg: np.ndarray | None = None  # (H, W) int32 instance ids (object id, -1 = background)
    name: str = "frame"
    reference: dict | None = None  # e.g. the original KGN demo's stored predictions
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.validate()

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return self.rgb.shape[1], self.rgb.shape[0]

    @property
    def camera_pose(self) -> np.ndarray | None:
        """``meta["T_world_cam"]`` (4, 4), the camera pose in a z-up world (the generator
        writes it), or None when the frame has none or it is not a finite 4x4."""
        T = (self.meta or {}).get(CAMERA_POSE_KEY)
        if T is None:
            return None
        T = np.asarray(T, dtype=np.float64)
        return T.reshape(4, 4) if T.size == 16 and np.all(np.isfinite(T)) else None

    def validate(self) -> None:
        rgb, depth, K = self.rgb, self.depth, self.K
        if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise FrameError(f"rgb must be H x W x 3, got shape {getattr(rgb, 'shape', None)}")
        if rgb.dtype != np.uint8:
            raise FrameError(f"rgb must be uint8, got {rgb.dtype}")
        if not isinstance(depth, np.ndarray) or depth.ndim != 2:
            raise FrameError(f"depth must be H x W, got shape {getattr(depth, 'shape', None)}")
        if depth.shape != rgb.shape[:2]:
            raise FrameError(
                f"rgb is {rgb.shape[1]}x{rgb.shape[0]} but depth is {depth.shape[1]}x{depth.shape[0]}"
            )
        if not np.issubdtype(depth.dtype, np.floating):
            raise FrameError(f"depth must be float metres, got {depth.dtype}")
        self.depth = depth.astype(np.float32, copy=False)
        if not np.all(np.isfinite(self.depth)):
            raise FrameError("depth has NaN or infinite values (use 0 for missing depth)")
        if np.any(self.depth < 0):
            raise FrameError("depth has negative values")
        if not np.any(self.depth > 0):
            raise FrameError("depth is empty: every pixel is missing (0)")
        K = np.asarray(K)
        if K.shape != (3, 3):
            raise FrameError(f"K must be 3 x 3, got shape {K.shape}")
        if not np.all(np.isfinite(K)):
            raise FrameError("K has NaN or infinite entries")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise FrameError("K must have positive focal lengths")
        self.K = K.astype(np.float64)
        if self.seg is not None and self.seg.shape != rgb.shape[:2]:
            raise FrameError(f"segmentation shape {self.seg.shape} differs from image {rgb.shape[:2]}")


class Bound(NamedTuple):
    """The valid range of one numeric DecodeParams field."""

    lo: float
    hi: float
    label: str  # how a ParamError names the field
    whole: bool = False  # a whole number (an int field)


SURFACE_POINTS = 6000  # the collision check's observed points on the pixel grid (about 7 px apart at 640 x 480)

# Every numeric DecodeParams field's (lo, hi), in one table: DecodeParams.__post_init__ checks
# against it and the app clamps typed slider values to it.
DECODE_BOUNDS: dict[str, Bound] = {
    "threshold": Bound(0.0, 1.0, "threshold"),
    "topk": Bound(*TOPK_RANGE, "top-k", whole=True),
    "nms_kernel": Bound(1, NMS_KERNEL_MAX, "nms_kernel", whole=True),
    "class_ratio": Bound(0.0, 1.0, "class_ratio"),
    "max_reproj": Bound(0.0, math.inf, "max_reproj (px, 0 = off)"),
    "collision_margin": Bound(-0.02, 0.05, "collision_margin (m; negative: clearance required)"),
    "finger_clearance": Bound(0.0, 0.1, "finger_clearance (m)"),
    "max_backoff": Bound(0.0, 0.1, "max_backoff (m)"),
    "shadow_depth": Bound(0.0, 0.5, "shadow_depth (m, 0 = off)"),
    "noise_k": Bound(0.0, 20.0, "noise_k (x the frame's depth noise, 0 = off)"),
    "width_margin": Bound(0.0, 0.05, "width_margin (m)"),
    "repair_width": Bound(0.0, 0.05, "repair_width (m, 0 = off)"),
    "repair_turn": Bound(0.0, 30.0, "repair_turn (deg, 0 = off)"),
    "level_angle": Bound(0.0, 45.0, "level_angle (deg, 0 = off)"),
    "pregrasp_check": Bound(0.0, 0.2, "pregrasp_check (m, 0 = off)"),
    "center_narrow": Bound(0.0, 0.1, "center_narrow (m, 0 = off)"),
    "square_narrow": Bound(0.0, 45.0, "square_narrow (deg, 0 = off)"),
    "surface_points": Bound(500, 200_000, "surface_points", whole=True),
    "min_success": Bound(0.0, 1.0, "min_success (learned success probability, 0 = off)"),
    "max_range": Bound(1e-6, 100.0, "max_range (m)"),
    "max_height": Bound(1e-6, 10.0, "max_height (m)"),
    "min_height": Bound(-10.0, 10.0, "min_height (m)"),
    "min_surface_height": Bound(-10.0, 10.0, "min_surface_height (m)"),
    "dz_min": Bound(-10.0, 10.0, "dz_min (m)"),
}


@dataclass(frozen=True)
class DecodeParams:
    """Everything decoding and PnP depend on; changing it never re-runs the network."""

    # Coverage defaults (docs/coverage.md): every heatmap cell above 0.1 is a candidate (no peak
    # suppression: each cell regresses its own keypoints, so neighbours are distinct grasps), up to
    # 150; the reprojection cap drops keypoints no rigid gripper explains and the collision check
    # drops hands that would hit what the camera sees. Chosen on a validation split by a fixed rule:
    # there GSR 91.4 % / GCR 65.7 % at (2 cm, 30 deg) against 88.1 / 53.4 for the paper's decode.
    threshold: float = 0.1
    topk: int = 150
    keypoint_type: str = "box"
    solver: str = "IPPE"
    orientation_check: bool = True
    # "off", "surface" (paper) or "learned" (surface + dz head); see refine.py. Learned is the one
    # default that meets the simulation targets (docs/real_frames.md has the measurements).
    depth_refine: str = "learned"
    # Learned refinement never puts a center more than this far *in front of* the observed surface
    # (metres; dz >= dz_min): a grasp center lies between the fingers, at or behind what the camera
    # sees there. The dz head trained on renders undershoots on real depth (docs/real_frames.md).
    dz_min: float = -0.01
    # The order grasps are listed, drawn (the app draws the best 30) and exported in: "success" (the learned success
    # score, descending: the twenty-fifth pass, docs/eval/holds_twentyfifth_rule.txt; the first grasps are the ones
    # likeliest to hold, the set is unchanged), "score" (the network's) or "reproj" (reprojection error, ascending).
    rank: str = "success"
    nms_kernel: int = 1  # peak suppression window per class channel (odd; 1 = none, paper: 3); decode.peak_mask
    class_ratio: float = 0.0  # also other classes at a peak's location scoring >= ratio * peak (0 = off)
    max_reproj: float = 3.0  # drop grasps whose PnP reprojection error exceeds this many frame px (0 = off)
    # Workspace filter (kgn_viz.decode.workspace): grasp centers beyond max_range (m from the camera), below
    # min_height or above max_height (m above the fitted table plane), or whose pixel sees a surface
    # less than min_surface_height above the plane (the table itself) are dropped.
    workspace: bool = True
    max_range: float = 1.5
    min_height: float = 0.0
    max_height: float = 0.35
    min_surface_height: float = 0.005
    # Collision check (kgn_viz.decode.collision), fingers opened finger_clearance (m) beyond the width: a
    # grasp whose hand reaches into the table plane moves back along its approach up to max_backoff
    # (m), else it is dropped; one whose hand overlaps the observed surface by more than
    # collision_margin (m) is dropped.
    collision: bool = True
    collision_margin: float = 0.004
    finger_clearance: float = FINGER_CLEARANCE
    max_backoff: float = 0.02
    # Clearance (kgn_viz.decode.occlusion): the space up to shadow_depth (m) behind an observed surface
    # counts as occupied; the table must be cleared by noise_k x the frame's measured depth noise;
    # surface_backoff also backs grasps off the observed surface (not just the table). 0 / False = off.
    shadow_depth: float = 0.0
    noise_k: float = 0.0
    surface_backoff: bool = False
    # Open every grasp this much (m, in all) wider than its regressed width, before the collision check
    # sees it: the width head regresses large boxes' widths ~1 cm short (docs/holds.md).
    width_margin: float = 0.0
    # Repair (kgn_viz.decode.occlusion): a grasp the surface or shadow test drops is tried again opened up to
    # this much wider (m, within the hand's stroke) and kept at the narrowest opening that clears (0 = off).
    repair_width: float = 0.0
    # ... and one still ruled out is tried turned about its approach axis, up to this many degrees (0 = off).
    repair_turn: float = 0.0
    # Levelling (kgn_viz.decode.level), before the collision check, of grasps the table would lift: an approach
    # within this many degrees of straight down made straight down, else a closing axis within this many degrees
    # of the table plane rolled into it (0 = off; needs the workspace filter's table plane).
    level_angle: float = 0.0
    # Centring (kgn_viz.decode.centering), before the collision check: a grasp at most this wide (m, width margin in) moves
    # along its closing axis to the middle of the observed points between its fingers (0 = off): lying sticks roll.
    center_narrow: float = 0.0
    # ... after first turning it about its approach, by at most this many degrees (0 = off), to close square across
    # the object between and beside its pads (a stick's labels close at 90 deg to it; docs/eval/holds_eleventh_rule.txt).
    square_narrow: float = 0.0
    # ... reading the object's direction on centring's fine grid ("fine") or on the surface test's grid ("surface",
    # surface_points; several times fewer points, so faster; the centring's extent stays on the fine grid).
    square_grid: str = "fine"
    # The hand backed off this far (m) along its approach, where the trial and a robot start it (5 cm), must also
    # clear the table plane and the observed surface (0 = off): with the grasp pose it bounds the whole approach.
    pregrasp_check: float = 0.0
    # Observed points on the depth image's pixel grid that the surface test reads (finer: a finger clipping an edge
    # between grid points is seen; the success score keeps its own 6000).
    surface_points: int = SURFACE_POINTS
    # Learned success score (kgn_viz.decode.score, docs/holds.md): drop grasps whose predicted trial-success
    # probability is below min_success (0 = off); success_score computes it (for display) without
    # dropping; rank="success" (the default) ranks by it. No threshold by default (the selection rule kept it an
    # option: it would drop the default's coverage).
    min_success: float = 0.0
    success_score: bool = False
    # Which shipped score (SUCCESS_MODELS) computes it: "base" (15 features) or "far-tip" (21, also reading how far
    # behind the observed surface the fingertips reach; hold's, docs/eval/holds_twentythird_rule.txt).
    success_model: str = "base"

    def __post_init__(self):
        """Every field checked here, so the CLI, the app and library callers get the same message;
        the numeric fields against DECODE_BOUNDS."""
        for name, b in DECODE_BOUNDS.items():
            v = _number(name, b.label, getattr(self, name), b.lo, b.hi, whole=b.whole)
            object.__setattr__(self, name, int(v) if b.whole else float(v))
        if self.nms_kernel % 2 == 0:
            raise ParamError("nms_kernel", f"nms_kernel must be an odd number >= 1, got {self.nms_kernel}")
        for name, value, allowed in (("keypoint_type", self.keypoint_type, KEYPOINT_TYPES),
                                     ("solver", self.solver, SOLVERS), ("rank", self.rank, RANKS),
                                     ("success_model", self.success_model, SUCCESS_MODELS),
                                     ("square_grid", self.square_grid, SQUARE_GRIDS)):
            if not isinstance(value, str) or value not in allowed:
                raise ParamError(name, f"{name.replace('_', ' ')} must be one of {', '.join(allowed)}, got {value!r}")
        for name in ("orientation_check", "workspace", "collision", "surface_backoff", "success_score"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ParamError(name, f"{name} must be True or False, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        try:
            object.__setattr__(self, "depth_refine", check_mode(self.depth_refine))  # True -> "surface"
        except ValueError as e:
            raise ParamError("depth_refine", str(e)) from None
        if self.max_height <= self.min_height:
            raise ParamError("max_height", f"max_height must be above min_height, got {self.max_height:g} <= {self.min_height:g}")

    def with_(self, **kw) -> "DecodeParams":
        return replace(self, **kw)

    def with_preset(self, name: str, base: "DecodeParams | None" = None) -> "DecodeParams":
        """These settings with preset ``name`` (DECODE_PRESETS) applied: every field some preset sets takes
        that preset's value, or ``base``'s where it sets none (default ``DecodeParams()``; a model with its
        own decode passes that), so presets replace each other cleanly."""
        if name not in DECODE_PRESETS:
            raise ParamError("preset", f"preset must be one of {', '.join(DECODE_PRESETS)}, got {name!r}")
        chosen = (base or DecodeParams()).with_(**DECODE_PRESETS[name])
        return replace(self, **{f: getattr(chosen, f) for f in PRESET_FIELDS})


# Named decodes (CLI --preset, the app's "Decode preset"). hold is the default since the twenty-eighth pass: the
# setting for grasps a robot will execute (docs/holds.md: chosen on validation splits by docs/eval/holds_level_rule.txt,
# its top-k by holds_fourth_rule.txt, its surface back-off by holds_fifteenth_rule.txt; it holds in pybullet and passes
# graspnet-baseline's collision judge on real frames, at about coverage's GCR and a third to a half of its frame rate);
# coverage is DecodeParams() itself, the default before (the most grasps, the fastest); hold-fine is hold with its
# surface test on every 2nd pixel (the nineteenth pass, docs/eval/holds_nineteenth_rule.txt: more of its grasps hold
# and pass the judge, a little coverage less, its decode up to 1.5 x hold's); paper is the paper's decode (3x3 peaks,
# threshold 0.3, no reprojection cap).
DEFAULT_PRESET = "hold"  # the product's default decode (the twenty-eighth pass, docs/eval/holds_twentyeighth_rule.txt)
_HOLD = dict(collision_margin=-0.003, width_margin=0.01, shadow_depth=0.02, noise_k=3.0,
             level_angle=20.0, repair_width=0.03, repair_turn=20.0,
             # the fifteenth pass (docs/eval/holds_fifteenth_rule.txt): a hand touching the observed surface
             # backs off up to 6 mm (the table's back-off too) instead of being dropped
             surface_backoff=True, max_backoff=0.006,
             # the twenty-third pass (docs/eval/holds_twentythird_rule.txt): the far-tip score, at a bar of 0.5
             success_model="far-tip", min_success=0.5,
             # the twenty-fifth pass: the network's order; by its success score fewer of hold's first 30 grasps
             # passed the judge on the real frames
             rank="score",
             topk=300,  # the fourth pass
             pregrasp_check=0.05, surface_points=12000,  # the sixth pass (docs/eval/holds_sixth_rule.txt)
             center_narrow=0.04,  # the seventh (docs/eval/holds_seventh_rule.txt)
             square_narrow=10.0)  # the eleventh (docs/eval/holds_eleventh_rule.txt)
_NAMED = {
    "hold": _HOLD,
    # hold-fine keeps the base score at 0.3: the far-tip one did not pass its fresh gate (the twenty-second pass)
    "hold-fine": dict(_HOLD, surface_points=48000, success_model="base", min_success=0.3),
    "paper": dict(threshold=0.3, nms_kernel=3, max_reproj=0.0, rank="score"),  # the paper ranks by the network's score
}
PRESET_FIELDS = tuple(dict.fromkeys(f for kw in _NAMED.values() for f in kw))
# coverage spells out DecodeParams()'s own values of those fields, so that over a model with its own decode (an
# original KGN checkpoint) it still means coverage's settings, not "whatever that model's decode has"
DECODE_PRESETS: dict[str, dict] = {"coverage": {f: getattr(DecodeParams(), f) for f in PRESET_FIELDS}, **_NAMED}
# What every command and the app decode with unless told otherwise. DecodeParams()'s own field values are the
# coverage decode (each pipeline step's plain setting, and what a preset leaves the fields it does not set at).
DEFAULT_DECODE = DecodeParams().with_preset(DEFAULT_PRESET)


def preset_name(params: "DecodeParams", base: "DecodeParams | None" = None) -> str | None:
    """The preset whose fields ``params`` has (over ``base``, as ``with_preset``; None: some field differs from
    every preset's)."""
    for name in DECODE_PRESETS:
        chosen = params.with_preset(name, base)
        if all(getattr(chosen, f) == getattr(params, f) for f in PRESET_FIELDS):
            return name
    return None


@dataclass
class RawOutputs:
    """Network outputs for one frame, as numpy, at output resolution (h, w).

    ``scale`` maps output pixels to frame pixels: u_img = u_out * scale (CenterNet
    convention: integer peak + subpixel ``reg``, keypoint offsets in output pixels).
    """

    hm: np.ndarray  # (M, h, w) sigmoid scores
    reg: np.ndarray  # (2, h, w) subpixel center offset, output pixels
    w: np.ndarray  # (M, h, w) open width per class, metres
    kpt: dict[str, np.ndarray]  # type -> (M*8, h, w) center-to-keypoint offsets, output pixels
    scale: float  # frame pixels per output pixel
    forward_ms: float = 0.0
    # Where forward_ms went, ms per stage (e.g. preprocess, forward); empty when not measured.
    stage_ms: dict[str, float] = field(default_factory=dict)
    dz: np.ndarray | None = None  # (M, h, w) grasp center behind the observed surface, metres (dz head)
    # Ground truth encoded as outputs (decode.encoded_labels): (M, h, w) True at the labelled
    # (class, cell)s, the only cells whose offsets hold a grasp, so they are the decode's
    # candidates whatever the peak suppression; and their dz is exact, so the dz floor
    # (DecodeParams.dz_min, a prior on the network's estimate) does not apply.
    label_mask: np.ndarray | None = None
    # An original KGN network's full raw heads and input geometry (network.original_predictor's
    # OriginalOutputs): the decode then runs the original pipeline (decode.original). None for ours.
    original: object | None = None

    @property
    def from_labels(self) -> bool:
        return self.label_mask is not None


@dataclass
class Detections:
    """Decoded 2D detections before PnP."""

    centers: np.ndarray  # (N, 2) frame pixels
    keypoints: np.ndarray  # (N, 4, 2) frame pixels
    scores: np.ndarray  # (N,)
    classes: np.ndarray  # (N,) orientation class (heatmap channel)
    widths: np.ndarray  # (N,) metres
    counts: dict[str, int] = field(default_factory=dict)  # pipeline counts
    dz: np.ndarray | None = None  # (N,) metres, when the network has a dz head

    def __len__(self) -> int:
        return len(self.scores)


@dataclass(frozen=True)
class TablePlane:
    """Plane n.p + d = 0 in the camera frame; n is a unit normal pointing to the camera side (d > 0)."""

    normal: np.ndarray  # (3,)
    d: float
    inlier_fraction: float  # of the in-range sampled points within RANSAC_TOL
    n_points: int  # in-range sampled points the fit saw

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points (..., 3) from the plane, positive on the camera's side."""
        return np.asarray(points, np.float64) @ self.normal + self.d


@dataclass
class Grasps:
    """6-DoF grasps in the camera frame (OpenCV), one row per grasp."""

    poses: np.ndarray  # (N, 4, 4)
    widths: np.ndarray  # (N,)
    scores: np.ndarray  # (N,)
    classes: np.ndarray  # (N,)
    reproj_errors: np.ndarray  # (N,) px, mean over the 4 keypoints
    keypoints: np.ndarray  # (N, 4, 2) the detected 2D keypoints the pose came from
    centers: np.ndarray  # (N, 2) px
    counts: dict[str, int] = field(default_factory=dict)
    plane: TablePlane | None = None  # the table plane the workspace filter used (None: off or no plane)
    stage_ms: dict[str, float] = field(default_factory=dict)  # the decode's time per step (decode.pipeline)
    success: np.ndarray | None = None  # (N,) learned trial-success probability (decode.score; None: not computed)

    def __len__(self) -> int:
        return len(self.poses)

    @staticmethod
    def empty() -> "Grasps":
        z = np.zeros(0)
        return Grasps(np.zeros((0, 4, 4)), z, z, z.astype(int), z, np.zeros((0, 4, 2)), np.zeros((0, 2)))

    def subset(self, idx) -> "Grasps":
        return Grasps(
            self.poses[idx], self.widths[idx], self.scores[idx], self.classes[idx],
            self.reproj_errors[idx], self.keypoints[idx], self.centers[idx], dict(self.counts), self.plane,
            dict(self.stage_ms), None if self.success is None else self.success[idx],
        )
