"""GSR / GCR / OSR (the paper's grasp metrics), vectorised over predictions x ground truth.

A prediction matches a ground-truth grasp under (d, theta) when |t - t*| <= d and the
geodesic angle arccos((tr(R^T R*) - 1) / 2) <= theta, also trying R* flipped 180 degrees
about gripper x (the twin is the same grasp).

- GSR: matched predictions / all predictions.
- GCR: ground-truth grasps matched by at least one prediction / all ground truth.
- OSR: objects with at least one matched prediction / objects that have ground truth.

Empty cases: each rate is ``nan`` exactly when its denominator is zero, and follows the
formula otherwise. So no predictions -> gsr nan, gcr 0, osr 0 (when there is ground truth);
no ground truth -> gsr 0 (predictions exist but none can match), gcr nan, osr nan; both
empty -> all nan. The app shows nan as "n/a". Predictions with non-finite poses (invalid
PnP rows) count as predictions that match nothing.

Objects listed in ``GroundTruth.object_types`` without a single ground-truth grasp (for
instance all filtered by collisions) are not in OSR's denominator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from kgn_viz.rates import rate as _rate
from kgn_viz.types import GroundTruth

TOLERANCES = ((0.01, 20.0), (0.02, 30.0), (0.03, 45.0))  # (metres, degrees)


def _split(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    t = poses[:, :3, 3]
    x = poses[:, :3, 0]  # rotation x columns (the approach axis: kept by the twin)
    yz = poses[:, :3, 1:3].reshape(-1, 6)  # y and z columns (negated by the twin)
    return t, x, yz


def _gemm(a: np.ndarray, b: np.ndarray, alpha: float = 1.0, c: np.ndarray | None = None) -> np.ndarray:
    """alpha * a @ b.T (+ c, in place) for (P, k) x (G, k) with tiny k, via cv2.gemm.

    Why not ``a @ b.T``: multithreaded OpenBLAS on a busy 2-core machine was measured
    10-100x slower (spinning threads); ``np.einsum`` is robust but ~3x slower than
    OpenCV's single-threaded gemm, which gives the same float64 result.
    """
    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    if a.shape[0] == 0 or b.shape[0] == 0:
        return np.zeros((a.shape[0], b.shape[0])) if c is None else c
    if c is None:
        return cv2.gemm(a, b, alpha, None, 0.0, flags=cv2.GEMM_2_T)
    return cv2.gemm(a, b, alpha, c, 1.0, dst=c, flags=cv2.GEMM_2_T)


def pairwise(pred_poses: np.ndarray, gt_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared translation distance (P, G) in m^2 and twin-aware cos(angle) (P, G), unclipped.

    tr(Rp^T Rg) = xp.xg + (yp.yg + zp.zg). The twin Rg diag(1, -1, -1) negates the y and z
    columns, so its trace is xp.xg - (yp.yg + zp.zg): the better of the two is A + |B|,
    from two small matrix products with no second full comparison. cos = (A + |B| - 1) / 2
    comes straight out of the products ([xp, 1] . [xg, -1] absorbs the -1), so the big
    (P, G) arrays are touched as few times as possible: they are the whole cost.
    """
    tp, xp, yzp = _split(pred_poses)
    tg, xg, yzg = _split(gt_poses)
    # Center on the GT mean (fewer cancellation digits lost), then one product of augmented
    # vectors gives |tp|^2 + |tg|^2 - 2 tp.tg.
    c = tg.mean(axis=0) if len(tg) else np.zeros(3)
    tp, tg = tp - c, tg - c
    ap = np.concatenate([tp, (tp * tp).sum(1, keepdims=True), np.ones((len(tp), 1))], axis=1)
    ag = np.concatenate([-2.0 * tg, np.ones((len(tg), 1)), (tg * tg).sum(1, keepdims=True)], axis=1)
    t2 = _gemm(ap, ag)
    cos = _gemm(yzp, yzg, 0.5)
    np.abs(cos, out=cos)
    ones = np.ones((len(xp), 1))
    _gemm(np.hstack([xp, ones]), np.hstack([xg, -np.ones((len(xg), 1))]), 0.5, cos)
    return t2, cos


_ONE = 1.0 + 1e-12  # "<= 1" with room for rounding at exact boundaries


def match_matrix(pred_poses: np.ndarray, gt_poses: np.ndarray, d: float, theta_deg: float) -> np.ndarray:
    """(P, G) bool: prediction i matches ground truth j under (d, theta), twin counted."""
    t2, cos = pairwise(pred_poses, gt_poses)
    # angle <= theta  <=>  cos(angle) >= cos(theta): no arccos needed for the test itself.
    return (t2 <= d * d * _ONE) & (cos >= np.cos(np.radians(theta_deg)) - 1e-12)


@dataclass
class Metrics:
    """Metrics of one frame's predictions at one tolerance.

    ``nearest_gt[i]`` is the ground truth closest to prediction i in the tolerance-scaled
    sense argmin_j max(t_ij / d, r_ij / theta): a prediction matches iff that score is
    <= 1, so its nearest is one it matches whenever it matches anything. -1 (with nan
    errors) when there is no ground truth or the pose is not finite.
    """

    gsr: float
    gcr: float
    osr: float
    n_pred: int
    n_gt: int
    n_objects: int  # objects with at least one ground-truth grasp
    per_object: dict[int, dict]
    per_type: dict[str, dict]
    pred_matched: np.ndarray  # (P,) bool
    gt_matched: np.ndarray  # (G,) bool
    nearest_gt: np.ndarray  # (P,) int, -1 = none
    nearest_t_err: np.ndarray  # (P,) metres to nearest_gt
    nearest_r_err_deg: np.ndarray  # (P,) degrees to nearest_gt (twin counted)
    d: float = 0.0
    theta_deg: float = 0.0
    n_pred_matched: int = 0
    n_gt_matched: int = 0
    n_objects_success: int = 0
    pred_object: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # (P,) object of nearest_gt, -1

    def summary(self) -> dict[str, float]:
        return {"gsr": self.gsr, "gcr": self.gcr, "osr": self.osr}


def _type_name(types: list[str], oid: int) -> str:
    return types[oid] if 0 <= oid < len(types) else f"object_{oid}"


def compute_metrics(pred_poses: np.ndarray, gt: GroundTruth | None, d: float, theta_deg: float) -> Metrics:
    """GSR / GCR / OSR of camera-frame predictions (P, 4, 4) against ``gt`` at (d, theta).

    ``gt`` None is treated as no ground truth. See the module docstring for empty cases.
    """
    return compute_metrics_multi(pred_poses, gt, ((d, theta_deg),))[0]


def compute_metrics_multi(
    pred_poses: np.ndarray, gt: GroundTruth | None, tolerances=TOLERANCES
) -> list[Metrics]:
    """``compute_metrics`` at several (d, theta) tolerances, sharing the pairwise work."""
    pred = np.asarray(pred_poses, dtype=np.float64).reshape(-1, 4, 4)
    if gt is None:
        gt = GroundTruth(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0, dtype=np.int64), [])
    P, G = len(pred), len(gt)
    finite = np.all(np.isfinite(pred), axis=(1, 2))
    t2, cos = pairwise(np.where(finite[:, None, None], pred, 0.0), gt.poses)
    # In place and in radians: the (P, G) passes are the whole cost at 100 x 10,000.
    np.maximum(t2, 0.0, out=t2)  # rounding can dip below zero for identical points
    t_err = np.sqrt(t2, out=t2)
    np.clip(cos, -1.0, 1.0, out=cos)
    r_err = np.arccos(cos, out=cos)
    t_err[~finite] = np.inf
    r_err[~finite] = np.inf

    oids = gt.object_ids
    objects = np.unique(oids)
    obj_index = np.searchsorted(objects, oids)  # (G,) position of each GT's object
    rows = np.arange(P)
    score = np.empty((P, G))
    out = []
    for d, theta in tolerances:
        d, theta = float(d), float(theta)
        if not (d > 0 and theta > 0):
            raise ValueError(f"tolerance must be positive metres and degrees, got ({d}, {theta})")
        # score = d * max(t / d, r / theta) in metres: <= d <=> match. A prediction matches
        # iff its nearest (argmin) does and a GT iff its column minimum does, so no boolean
        # (P, G) array is needed.
        np.multiply(r_err, d / np.radians(theta), out=score)
        np.maximum(score, t_err, out=score)
        lim = d * _ONE
        if P and G:
            nearest = np.argmin(score, axis=1)
            best = score[rows, nearest]
            pred_matched = best <= lim
            gt_matched = score.min(axis=0) <= lim
            nt = t_err[rows, nearest].copy()
            nr = np.degrees(r_err[rows, nearest])
            nearest[~finite] = -1
            nt[~finite] = np.nan
            nr[~finite] = np.nan
        else:
            pred_matched, gt_matched = np.zeros(P, bool), np.zeros(G, bool)
            nearest = np.full(P, -1, dtype=np.int64)
            nt = np.full(P, np.nan)
            nr = np.full(P, np.nan)
        pred_object = np.where(nearest >= 0, oids[np.maximum(nearest, 0)] if G else -1, -1)

        # An object succeeds when any of its GT grasps is matched. A prediction is assigned
        # to its nearest GT's object for the per-object GSR.
        obj_hit = np.zeros(len(objects), bool)
        np.logical_or.at(obj_hit, obj_index, gt_matched)
        per_object: dict[int, dict] = {}
        for k, oid in enumerate(objects.tolist()):
            g_sel = obj_index == k
            p_sel = pred_object == oid
            n_g, n_gm = int(g_sel.sum()), int(gt_matched[g_sel].sum())
            n_p, n_pm = int(p_sel.sum()), int(pred_matched[p_sel].sum())
            per_object[oid] = {
                "type": _type_name(gt.object_types, oid),
                "n_gt": n_g,
                "n_gt_matched": n_gm,
                "gcr": _rate(n_gm, n_g),
                "n_pred": n_p,
                "n_pred_matched": n_pm,
                "gsr": _rate(n_pm, n_p),
                "success": bool(obj_hit[k]),
            }
        per_type: dict[str, dict] = {}
        for o in per_object.values():
            s = per_type.setdefault(
                o["type"],
                {"n_objects": 0, "n_objects_success": 0, "n_gt": 0, "n_gt_matched": 0, "n_pred": 0, "n_pred_matched": 0},
            )
            s["n_objects"] += 1
            s["n_objects_success"] += int(o["success"])
            for key in ("n_gt", "n_gt_matched", "n_pred", "n_pred_matched"):
                s[key] += o[key]
        for s in per_type.values():
            s["gsr"] = _rate(s["n_pred_matched"], s["n_pred"])
            s["gcr"] = _rate(s["n_gt_matched"], s["n_gt"])
            s["osr"] = _rate(s["n_objects_success"], s["n_objects"])

        n_pm, n_gm, n_os = int(pred_matched.sum()), int(gt_matched.sum()), int(obj_hit.sum())
        out.append(
            Metrics(
                gsr=_rate(n_pm, P),
                gcr=_rate(n_gm, G),
                osr=_rate(n_os, len(objects)),
                n_pred=P,
                n_gt=G,
                n_objects=len(objects),
                per_object=per_object,
                per_type=per_type,
                pred_matched=pred_matched,
                gt_matched=gt_matched,
                nearest_gt=nearest.astype(np.int64),
                nearest_t_err=nt,
                nearest_r_err_deg=nr,
                d=d,
                theta_deg=theta,
                n_pred_matched=n_pm,
                n_gt_matched=n_gm,
                n_objects_success=n_os,
                pred_object=pred_object.astype(np.int64),
            )
        )
    return out
