"""A learned success score: the probability that a decoded grasp succeeds in the pybullet trial.

A small model (logistic regression or a one-hidden-layer MLP, plain JSON of its weights in
``assets/success_score.json``, or ``success_score_far_tip.json`` for hold: ``SCORE_FILES``) on cheap geometric
features of each decoded grasp and the depth around it (``FEATURES``): the network's score and PnP error, the width, the approach's angle to the
table normal, the heights of the center and of the hand's lowest point over the table, how much of
the hand lies just behind the observed surface (the shadow) or just in front of it, how far behind it the fingertips
reach and how much the closing axis runs along the camera ray (the far finger's side unseen), how many observed
points the hand boxes and the closing region hold, how far the object between the pads reaches up them, and
how far it extends on either side of the fingers (a stick held near its end). Trained on trial
outcomes of generated scenes only (scripts/score_train.py; docs/holds.md). ``DecodeParams``:
``min_success`` drops grasps scored below it, ``rank="success"`` ranks by it, ``success_score``
computes it without either (for display).
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from kgn_viz.conventions import FINGER_CLEARANCE
from kgn_viz.decode.collision import in_hand_boxes, local_axes, points_near
from kgn_viz.decode.occlusion import TIP_SAMPLES, hand_depths
from kgn_viz.gripper import FINGER_TIP_X, collision_box_arrays, lowest_box_points
from kgn_viz.types import SUCCESS_MODELS, TablePlane

SCORE_FILE = Path(__file__).resolve().parents[2] / "assets" / "success_score.json"
# The shipped scores, by DecodeParams.success_model (types.SUCCESS_MODELS): "base" (15 features; trial outcomes at the
# old fast physics, fourth pass) and "far-tip" (these 21 features; VGN physics, docs/eval/holds_twentysecond_rule.txt:
# it also reads how far the fingertips reach behind the observed surface; hold's, by the twenty-third rule).
# named after them: a new name in SUCCESS_MODELS needs only its file in assets/
SCORE_FILES = {name: SCORE_FILE.with_name("success_score.json" if name == "base"
                                          else f"success_score_{name.replace('-', '_')}.json") for name in SUCCESS_MODELS}
FEATURES = (
    "score", "log_reproj", "width", "approach_down", "center_height", "low_height", "cam_dist",
    "shadow_2cm", "shadow_5cm", "near_surface", "front_gap", "log_in_boxes", "log_in_boxes_5mm",
    "log_between", "fill", "pad_overlap", "side_min", "side_span", "ray_closing", "shadow_10cm", "tip_behind",
)  # not the frame's depth noise: renders have none, so the trials cannot teach what it does
SIDE_REACH = 0.08  # m along the fingers' depth axis: the side features read the object this far either side
CLIP = 6.0  # standardised features are clipped to +-CLIP: a frame unlike the training scenes cannot saturate the score
SHADOW_MIN = 0.004  # m behind the surface before a hand point counts as occluded (the collision margin)


def grasp_features(poses: np.ndarray, widths: np.ndarray, scores: np.ndarray, reproj: np.ndarray,
                   depth: np.ndarray, K: np.ndarray, plane: TablePlane | None, points: np.ndarray | None,
                   clearance: float = FINGER_CLEARANCE, box_arrays=collision_box_arrays) -> np.ndarray:
    """(G, len(FEATURES)) float64, one row per grasp (camera-frame poses; ``points``: the collision
    check's observed points, off the table; None reads as none)."""
    poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
    G = len(poses)
    out = np.zeros((G, len(FEATURES)))
    if G == 0:
        return out
    widths = np.asarray(widths, np.float64).reshape(-1)
    R, t = poses[:, :3, :3], poses[:, :3, 3]
    approach = R[:, :, 0]
    if plane is not None:
        up = np.asarray(plane.normal, np.float64)
        center_h = plane.height(t)
        centers, halves = box_arrays(widths + 2 * clearance)
        low = lowest_box_points(R, t, centers, halves, plane.normal, plane.d)
    else:  # no table: the camera's optical axis stands in for "down"
        up = np.array([0.0, 0.0, -1.0])
        center_h = np.zeros(G)
        low = np.full(G, 0.05)
    f = {"score": np.asarray(scores, np.float64), "log_reproj": np.log1p(np.asarray(reproj, np.float64)),
         "width": widths, "approach_down": -(approach @ up), "center_height": np.clip(center_h, -0.05, 0.3),
         "low_height": np.clip(low, -0.02, 0.05), "cam_dist": np.linalg.norm(t, axis=1)}
    f.update(_depth_features(poses, widths, depth, K, clearance, box_arrays))
    # the far finger's side of the object is unseen when the closing axis runs along the camera ray (twenty-second pass)
    ray = t / np.maximum(np.linalg.norm(t, axis=1), 1e-9)[:, None]
    f["ray_closing"] = np.abs(np.einsum("gi,gi->g", R[:, :, 2], ray))
    f.update(_point_features(R, t, widths, points, clearance, box_arrays))
    for j, name in enumerate(FEATURES):
        out[:, j] = f[name]
    return np.nan_to_num(out)


def _depth_features(poses, widths, depth, K, clearance, box_arrays) -> dict:
    """Where the hand's sample points lie against the observed depth at their pixels (camera z)."""
    z, D, inside = hand_depths(poses, widths, depth, K, clearance, 0.0, box_arrays)
    seen = inside & (D > 0)
    behind = np.where(seen, z - D, np.nan)
    n = np.maximum(seen.sum(1), 1)
    front = np.where(seen & (behind <= SHADOW_MIN), D - z, np.inf).min(1)
    tip = np.where(seen[:, TIP_SAMPLES], z[:, TIP_SAMPLES] - D[:, TIP_SAMPLES], -np.inf).max(1)
    return {"shadow_2cm": ((behind > SHADOW_MIN) & (behind < 0.02)).sum(1) / n,
            "shadow_5cm": ((behind > SHADOW_MIN) & (behind < 0.05)).sum(1) / n,
            "shadow_10cm": ((behind > SHADOW_MIN) & (behind < 0.10)).sum(1) / n,
            # the farthest a fingertip lies behind the observed surface: a wide box's unseen far side is there
            "tip_behind": np.clip(np.where(np.isfinite(tip), tip, 0.0), -0.05, 0.15),
            "near_surface": ((behind > -0.005) & (behind <= SHADOW_MIN)).sum(1) / n,
            "front_gap": np.clip(np.where(np.isfinite(front), front, 0.05), -0.004, 0.05)}


def _point_features(R, t, widths, points, clearance, box_arrays) -> dict:
    """Observed points inside the hand boxes (as they are, and grown by 5 mm) and between the fingers: how many,
    how far across the jaws (fill) and up the pads (pad_overlap) they reach, and how far the object between the
    jaws runs on either side of the fingers, along their depth axis y (side_min, side_span)."""
    G = len(t)
    names = ("log_in_boxes", "log_in_boxes_5mm", "log_between", "fill", "pad_overlap", "side_min", "side_span")
    zero = {k: np.zeros(G) for k in names}
    if points is None or len(points) == 0:
        return zero
    pts = points_near(points, t)
    if len(pts) == 0:
        return zero
    x, y, z = local_axes(pts, R, t, signed=True)  # (G, P) each
    ay, az = np.abs(y), np.abs(z)
    centers, halves = box_arrays(widths + 2 * clearance)
    c, h = centers[:, None].astype(np.float32), halves[:, None].astype(np.float32)

    def inside(grow: float) -> np.ndarray:
        return in_hand_boxes(x, ay, az, centers, halves, grow).sum(1)

    half_w = (widths / 2.0)[:, None].astype(np.float32)
    jaws = (np.abs(x - c[..., 0, 0]) <= h[..., 0, 0]) & (az < half_w)  # along the pads, inside the opening
    between = jaws & (ay <= h[..., 0, 1])
    fill = np.where(between, az, 0.0).max(1) / np.maximum(widths / 2.0, 1e-3)
    top = np.where(between, x, np.inf).min(1)  # the object's observed point nearest the palm
    overlap = np.where(np.isfinite(top), FINGER_TIP_X - top, 0.0)
    side = jaws & (ay <= SIDE_REACH)
    y_hi = np.where(side, y, -np.inf).max(1)
    y_lo = np.where(side, y, np.inf).min(1)
    any_side = side.any(1)
    return {"log_in_boxes": np.log1p(inside(0.0)), "log_in_boxes_5mm": np.log1p(inside(0.005)),
            "log_between": np.log1p(between.sum(1)), "fill": np.clip(fill, 0.0, 1.0),
            "pad_overlap": np.clip(overlap, 0.0, 0.06),
            "side_min": np.where(any_side, np.clip(np.minimum(y_hi, -y_lo), 0.0, SIDE_REACH), 0.0),
            "side_span": np.where(any_side, np.clip(y_hi - y_lo, 0.0, 2 * SIDE_REACH), 0.0)}


class SuccessModel:
    """Standardised features -> logistic regression, or one tanh hidden layer then a logistic output."""

    def __init__(self, spec: dict):
        unknown = [f for f in spec["features"] if f not in FEATURES]
        if unknown:
            raise ValueError(f"success score file has features {unknown} this code does not compute ({list(FEATURES)})")
        self.spec = spec
        self.columns = [FEATURES.index(f) for f in spec["features"]]  # a model reads the columns it names
        self.mean = np.asarray(spec["mean"], np.float64)
        self.std = np.asarray(spec["std"], np.float64)
        self.layers = [(np.asarray(L["W"], np.float64), np.asarray(L["b"], np.float64)) for L in spec["layers"]]

    def predict(self, feats: np.ndarray) -> np.ndarray:
        """(G,) success probability in [0, 1] of ``grasp_features`` rows (all of FEATURES)."""
        h = np.clip((np.asarray(feats, np.float64)[:, self.columns] - self.mean) / self.std, -CLIP, CLIP)
        for i, (W, b) in enumerate(self.layers):
            h = h @ W + b
            if i < len(self.layers) - 1:
                h = np.tanh(h)
        return 1.0 / (1.0 + np.exp(-h.reshape(-1)))

    def to_json(self) -> dict:
        return self.spec


@lru_cache(maxsize=4)
def load_model(path: str | Path = SCORE_FILE) -> SuccessModel:
    """The shipped score (plain JSON, no unpickling); a missing or broken file is a ValueError naming it."""
    p = Path(path)
    try:
        return SuccessModel(json.loads(p.read_text()))
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"cannot load the success score from {p}: {e}") from e


def shipped_model(name: str = "base") -> SuccessModel:
    """One of the shipped scores (``SCORE_FILES``), by its DecodeParams.success_model name."""
    return load_model(SCORE_FILES[name])


def success_scores(poses, widths, scores, reproj, depth, K, plane, points, clearance: float = FINGER_CLEARANCE,
                   box_arrays=collision_box_arrays, model: SuccessModel | None = None) -> np.ndarray:
    """(G,) a model's success probability of each grasp (default the shipped "base" score)."""
    feats = grasp_features(poses, widths, scores, reproj, depth, K, plane, points, clearance, box_arrays)
    return (model or shipped_model()).predict(feats)
