"""One ablation result (AblationRow) and the per-pair accumulator that fills it."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Sequence

import numpy as np

from kgn_viz.evaluate.metrics import TOLERANCES, compute_metrics_multi
from kgn_viz.rates import Pool, tolerance_label
from kgn_viz.types import GroundTruth
from kgn_viz.ablation.grid import Pair

_NAN = float("nan")


@dataclass
class AblationRow:
    """One (keypoint type, solver[, noise]) result. Rates are in [0, 1] (nan when undefined).

    ``gsr``/``gcr``/``osr`` hold one value per ``metrics.TOLERANCES`` entry.
    Network mode: pose errors are those of predictions matched at the loosest tolerance,
    measured to their nearest GT grasp (metrics' ``nearest_*``); ``n_inputs`` counts the
    detections that reached PnP. Oracle mode: pose errors are every recovered pose
    against the GT grasp its keypoints came from; ``n_inputs`` counts projected GT grasps.
    """

    keypoint_type: str
    solver: str
    mode: str = "network"  # "network" | "oracle"
    noise_px: float = _NAN  # oracle only
    skipped: str | None = None  # why the pair was not run
    gsr: list[float] = field(default_factory=list)
    gcr: list[float] = field(default_factory=list)
    osr: list[float] = field(default_factory=list)
    n_views: int = 0
    n_inputs: int = 0
    n_pred: int = 0
    n_gt: int = 0
    n_objects: int = 0
    pnp_failures: int = 0
    t_err_cm_median: float = _NAN
    t_err_cm_mean: float = _NAN
    t_err_cm_p90: float = _NAN
    r_err_deg_median: float = _NAN
    r_err_deg_mean: float = _NAN
    r_err_deg_p90: float = _NAN
    n_err: int = 0  # how many poses the error statistics are over
    reproj_px_median: float = _NAN
    ms_per_view: float = _NAN  # decode + PnP (network) or PnP (oracle), per view
    ssr: float = _NAN  # network --sim: pybullet trial successes / sim_trials, pooled over views
    sim_trials: int = 0

    @property
    def pair(self) -> tuple[str, str]:
        return self.keypoint_type, self.solver

    @property
    def label(self) -> str:
        return f"{self.keypoint_type}+{self.solver}"

    @property
    def gsr_avg(self) -> float:
        return _mean(self.gsr)

    @property
    def gcr_avg(self) -> float:
        return _mean(self.gcr)

    @property
    def osr_avg(self) -> float:
        return _mean(self.osr)

    @property
    def failure_rate(self) -> float:
        return self.pnp_failures / self.n_inputs if self.n_inputs else _NAN

    def as_dict(self) -> dict:
        """Flat dict (one CSV row): rates per tolerance get their own columns."""
        d: dict = {}
        for f in fields(self):
            if f.name in ("gsr", "gcr", "osr"):
                continue
            d[f.name] = getattr(self, f.name)
        for name in ("gsr", "gcr", "osr"):
            vals = getattr(self, name)
            for i, (dd, th) in enumerate(TOLERANCES):
                d[f"{name}@{tolerance_label(dd, th, 'csv')}"] = vals[i] if i < len(vals) else _NAN
            d[f"{name}_avg"] = _mean(vals)
        d["skipped"] = self.skipped or ""
        return d


def _mean(v: Sequence[float]) -> float:
    a = np.asarray(v, dtype=float)
    if a.size == 0 or np.all(np.isnan(a)):
        return _NAN
    return float(np.nanmean(a))


class _Accum:
    """One pair over views: pooled rates (``rates.Pool``) plus what the row reports beside them."""

    def __init__(self, ntol: int) -> None:
        self.pool = Pool(ntol)
        self.n_pred = 0  # every prediction, also in views without GT (the pool counts those with GT)
        self.n_inputs = 0
        self.failures = 0
        self.n_views = 0
        self.t_err: list[np.ndarray] = []
        self.r_err: list[np.ndarray] = []
        self.reproj: list[np.ndarray] = []
        self.ms = 0.0

    def add(
        self,
        pred_poses: np.ndarray,
        gt: GroundTruth | None,
        n_inputs: int,
        n_fail: int,
        reproj: np.ndarray | None = None,
        ms: float = 0.0,
        own_errors: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> list | None:
        """Add one view; returns its metrics per tolerance (None without GT)."""
        self.n_views += 1
        self.n_pred += len(pred_poses)
        self.n_inputs += n_inputs
        self.failures += n_fail
        self.ms += ms
        if reproj is not None and len(reproj):
            self.reproj.append(np.asarray(reproj, dtype=float))
        if own_errors is not None:
            self.t_err.append(np.asarray(own_errors[0], dtype=float))
            self.r_err.append(np.asarray(own_errors[1], dtype=float))
        if gt is None:
            return None
        ms_ = compute_metrics_multi(pred_poses, gt, TOLERANCES)  # one pairwise pass for all tolerances
        self.pool.add_metrics(ms_)
        last = ms_[-1]
        pm = np.asarray(last.pred_matched, dtype=bool)
        if own_errors is None and pm.any():
            self.t_err.append(np.asarray(last.nearest_t_err, dtype=float)[pm])
            self.r_err.append(np.asarray(last.nearest_r_err_deg, dtype=float)[pm])
        return ms_

    def rates(self) -> tuple[list[float], list[float], list[float]]:
        return self.pool.rate_lists()

    def row(self, pair: tuple[str, str], mode: str, noise_px: float = _NAN) -> AblationRow:
        gsr, gcr, osr = self.rates()
        counts = self.pool.c[0]  # GT and object totals are the same at every tolerance
        r = AblationRow(
            pair[0], pair[1], mode=mode, noise_px=noise_px, gsr=gsr, gcr=gcr, osr=osr,
            n_views=self.n_views, n_inputs=self.n_inputs, n_pred=self.n_pred, n_gt=counts["n_gt"],
            n_objects=counts["n_objects"], pnp_failures=self.failures,
            ms_per_view=self.ms / self.n_views if self.n_views else _NAN,
        )
        if self.t_err:
            t = np.concatenate(self.t_err) * 100.0
            rr = np.concatenate(self.r_err)
            ok = np.isfinite(t) & np.isfinite(rr)
            t, rr = t[ok], rr[ok]
            r.n_err = int(len(t))
            if len(t):
                r.t_err_cm_median, r.t_err_cm_mean = float(np.median(t)), float(np.mean(t))
                r.t_err_cm_p90 = float(np.percentile(t, 90))
                r.r_err_deg_median, r.r_err_deg_mean = float(np.median(rr)), float(np.mean(rr))
                r.r_err_deg_p90 = float(np.percentile(rr, 90))
        if self.reproj:
            rp = np.concatenate(self.reproj)
            rp = rp[np.isfinite(rp)]
            if len(rp):
                r.reproj_px_median = float(np.median(rp))
        return r


def _skipped_row(p: Pair, mode: str) -> AblationRow:
    return AblationRow(p.keypoint_type, p.solver, mode=mode, skipped=p.skipped)
