"""Keypoint type x PnP solver ablation: on the network, and on noisy ground-truth keypoints.

Network mode runs the network once per view (the expensive part), then decodes the
cached ``RawOutputs`` with every valid (keypoint type, solver) pair; only decoding and
PnP change between pairs, so the grid costs one forward per view.

Oracle mode needs no network: each ground-truth grasp's keypoints are projected
exactly, Gaussian pixel noise is added (fixed seed), and every solver recovers the
pose. That isolates the keypoint-geometry / PnP effect from the network's errors.

Aggregation over views is pooled (micro): GSR = all matched predictions / all
predictions, GCR = all matched GT grasps / all GT grasps, OSR = all objects with a
matched prediction / all objects with GT. The "avg" columns average over the three
tolerances, as in the paper's ablation figure.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from .conventions import TWIN_FLIP, geodesic_angle
from .keypoints import KEYPOINT_TYPES, project_keypoints
from .types import DecodeParams, GroundTruth, RawOutputs, RGBDFrame

DEFAULT_NOISE_PX = (0.0, 0.5, 1.0, 2.0, 4.0)
PAPER_SOLVERS = ("P3P", "EPNP", "IPPE")  # the solvers of the paper's ablation figure
ORACLE_MAX_GRASPS = 64  # GT grasps recovered per view in oracle mode (subsampled, fixed seed)

_NAN = float("nan")


def _tolerances() -> tuple[tuple[float, float], ...]:
    from .metrics import TOLERANCES

    return tuple(TOLERANCES)


def tol_label(d: float, theta: float) -> str:
    return f"{d * 100:g}cm/{theta:g}deg"


# --------------------------------------------------------------------------- the grid


@dataclass(frozen=True)
class Pair:
    keypoint_type: str
    solver: str
    skipped: str | None  # None when the solver can take this keypoint set, else the reason

    @property
    def valid(self) -> bool:
        return self.skipped is None

    @property
    def label(self) -> str:
        return f"{self.keypoint_type}+{self.solver}"


def grid(keypoint_types: Sequence[str] = KEYPOINT_TYPES, solvers: Sequence[str] | None = None) -> list[Pair]:
    """Every keypoint type x solver pair, in a fixed order, with the reason for invalid ones."""
    from .pnp import SOLVERS, solver_support

    solvers = tuple(SOLVERS) if solvers is None else tuple(solvers)
    out = []
    for t in keypoint_types:
        support = solver_support(t)
        for s in solvers:
            if s not in support:
                out.append(Pair(t, s, f"unknown solver {s!r}"))
            else:
                out.append(Pair(t, s, support[s]))
    return out


# --------------------------------------------------------------------------- rows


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
        tols = _tolerances()
        for name in ("gsr", "gcr", "osr"):
            vals = getattr(self, name)
            for i, (dd, th) in enumerate(tols):
                d[f"{name}@{tol_label(dd, th)}"] = vals[i] if i < len(vals) else _NAN
            d[f"{name}_avg"] = _mean(vals)
        d["skipped"] = self.skipped or ""
        return d


def _mean(v: Sequence[float]) -> float:
    a = np.asarray(v, dtype=float)
    if a.size == 0 or np.all(np.isnan(a)):
        return _NAN
    return float(np.nanmean(a))


class _Accum:
    """Pooled counts for one pair over views (see module docstring)."""

    def __init__(self, ntol: int) -> None:
        self.ntol = ntol
        self.pred_matched = np.zeros(ntol, dtype=np.int64)
        self.gt_matched = np.zeros(ntol, dtype=np.int64)
        self.obj_matched = np.zeros(ntol, dtype=np.int64)
        self.n_pred = 0
        self.n_pred_with_gt = 0  # predictions in views that have GT (GSR denominator)
        self.n_gt = 0
        self.n_objects = 0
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
    ) -> None:
        from .metrics import compute_metrics_multi

        tols = _tolerances()
        P = len(pred_poses)
        self.n_views += 1
        self.n_pred += P
        self.n_inputs += n_inputs
        self.failures += n_fail
        self.ms += ms
        if reproj is not None and len(reproj):
            self.reproj.append(np.asarray(reproj, dtype=float))
        if own_errors is not None:
            self.t_err.append(np.asarray(own_errors[0], dtype=float))
            self.r_err.append(np.asarray(own_errors[1], dtype=float))
        if gt is None:
            return
        self.n_pred_with_gt += P
        self.n_gt += len(gt)
        objs = np.unique(gt.object_ids)
        self.n_objects += len(objs)
        if P == 0 or len(gt) == 0:
            return
        ms_ = compute_metrics_multi(pred_poses, gt, tols)  # one pairwise pass for all tolerances
        for i, m in enumerate(ms_):
            self.pred_matched[i] += int(m.n_pred_matched)
            self.gt_matched[i] += int(m.n_gt_matched)
            self.obj_matched[i] += int(m.n_objects_success)
        last = ms_[-1]
        pm = np.asarray(last.pred_matched, dtype=bool)
        if own_errors is None and pm.any():
            self.t_err.append(np.asarray(last.nearest_t_err, dtype=float)[pm])
            self.r_err.append(np.asarray(last.nearest_r_err_deg, dtype=float)[pm])

    def rates(self) -> tuple[list[float], list[float], list[float]]:
        def ratio(num, den):
            return [float(x) / den if den else _NAN for x in num]

        return ratio(self.pred_matched, self.n_pred_with_gt), ratio(self.gt_matched, self.n_gt), ratio(
            self.obj_matched, self.n_objects
        )

    def row(self, pair: tuple[str, str], mode: str, noise_px: float = _NAN) -> AblationRow:
        gsr, gcr, osr = self.rates()
        r = AblationRow(
            pair[0], pair[1], mode=mode, noise_px=noise_px, gsr=gsr, gcr=gcr, osr=osr,
            n_views=self.n_views, n_inputs=self.n_inputs, n_pred=self.n_pred, n_gt=self.n_gt,
            n_objects=self.n_objects, pnp_failures=self.failures,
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


# --------------------------------------------------------------------------- network mode


class NetworkSweep:
    """Streaming network-mode ablation: feed (raw, frame) per view, read rows at the end."""

    def __init__(self, base_params: DecodeParams | None = None, pairs: Sequence[Pair] | None = None) -> None:
        self.base = base_params or DecodeParams()
        self.pairs = list(grid() if pairs is None else pairs)
        ntol = len(_tolerances())
        self.acc = {(p.keypoint_type, p.solver): _Accum(ntol) for p in self.pairs if p.valid}

    def add(self, raw: RawOutputs, frame: RGBDFrame) -> None:
        from .decode import decode

        for (t, s), acc in self.acc.items():
            t0 = time.perf_counter()
            g = decode(raw, frame, self.base.with_(keypoint_type=t, solver=s))
            ms = (time.perf_counter() - t0) * 1e3
            counts = g.counts or {}
            n_in = int(counts.get("after_orientation", len(g)))
            n_ok = int(counts.get("valid_pnp", len(g)))
            valid = np.all(np.isfinite(g.poses.reshape(len(g), -1)), axis=1) if len(g) else np.zeros(0, bool)
            acc.add(g.poses[valid], frame.gt, n_in, max(n_in - n_ok, 0), g.reproj_errors[valid], ms)

    def rows(self) -> list[AblationRow]:
        out = []
        for p in self.pairs:
            if not p.valid:
                out.append(_skipped_row(p, "network"))
            else:
                out.append(self.acc[(p.keypoint_type, p.solver)].row((p.keypoint_type, p.solver), "network"))
        return out

    def current_avgs(self) -> dict[tuple[str, str], tuple[float, float, float]]:
        """Running (GSR avg, GCR avg, OSR avg) per pair, for live logging."""
        out = {}
        for k, a in self.acc.items():
            g, c, o = a.rates()
            out[k] = (_mean(g), _mean(c), _mean(o))
        return out


def ablate_frame(raw: RawOutputs, frame: RGBDFrame, base_params: DecodeParams | None = None) -> list[AblationRow]:
    """All keypoint type x solver pairs on one frame's cached network outputs (the app panel).

    Only ``keypoint_type`` and ``solver`` of ``base_params`` vary; threshold, top-k etc.
    are kept. Invalid pairs come back with ``skipped`` set to the reason. Without ground
    truth, the rates are nan but counts, PnP failures and reprojection errors are filled.
    """
    sweep = NetworkSweep(base_params)
    sweep.add(raw, frame)
    return sweep.rows()


def gt_forward(stride: int = 8) -> Callable[[RGBDFrame], RawOutputs]:
    """``decode.oracle_outputs`` at ``stride`` frame px per output px, as a forward function."""
    from .decode import oracle_outputs

    return lambda frame: oracle_outputs(frame, stride)


def run_network(
    views: Sequence[str | Path],
    forward: Callable[[RGBDFrame], RawOutputs],
    base_params: DecodeParams | None = None,
    progress: bool = True,
    on_view: Callable[[int, NetworkSweep], None] | None = None,
    prefetch: bool = True,
) -> tuple[list[AblationRow], dict]:
    """Network-mode ablation over view files: one ``forward`` per view, every pair decoded.

    ``forward`` is typically ``Predictor.forward`` (optionally behind a cache). Loading and
    the forward of view i+1 run in a worker thread while view i is decoded (torch and
    OpenCV release the GIL). Returns (rows, timing dict).
    """
    from concurrent.futures import ThreadPoolExecutor

    from tqdm import tqdm

    from .io_npz import load_npz

    sweep = NetworkSweep(base_params)
    timing = {"forward_s": 0.0, "decode_s": 0.0, "load_s": 0.0}

    def job(path):
        t0 = time.perf_counter()
        frame = load_npz(path)
        t1 = time.perf_counter()
        raw = forward(frame)
        return frame, raw, t1 - t0, time.perf_counter() - t1

    t_start = time.perf_counter()
    bar = tqdm(total=len(views), desc="ablate (network)", unit="view", disable=not progress)
    with ThreadPoolExecutor(max_workers=1) as ex:
        pending = ex.submit(job, views[0]) if (prefetch and views) else None
        for i, path in enumerate(views):
            if prefetch:
                frame, raw, tl, tf = pending.result()
                pending = ex.submit(job, views[i + 1]) if i + 1 < len(views) else None
            else:
                frame, raw, tl, tf = job(path)
            timing["load_s"] += tl
            timing["forward_s"] += tf
            t0 = time.perf_counter()
            sweep.add(raw, frame)
            timing["decode_s"] += time.perf_counter() - t0
            if on_view is not None:
                on_view(i, sweep)
            bar.update(1)
    bar.close()
    timing["wall_s"] = time.perf_counter() - t_start
    timing["n_views"] = len(views)
    return sweep.rows(), timing


# --------------------------------------------------------------------------- oracle mode


def pose_errors(poses: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise translation error (m) and rotation error (deg, twin-aware) of poses vs ref."""
    t = np.linalg.norm(poses[:, :3, 3] - ref[:, :3, 3], axis=-1)
    R, Rr = poses[:, :3, :3], ref[:, :3, :3]
    r = np.minimum(geodesic_angle(R, Rr), geodesic_angle(R, Rr @ TWIN_FLIP[:3, :3]))
    return t, np.degrees(r)


class OracleSweep:
    """Streaming oracle ablation: project GT keypoints, add noise, recover with every solver."""

    def __init__(
        self,
        noise_px: Sequence[float] = DEFAULT_NOISE_PX,
        seed: int = 0,
        max_grasps: int | None = ORACLE_MAX_GRASPS,
        pairs: Sequence[Pair] | None = None,
    ) -> None:
        self.noise = [float(x) for x in noise_px]
        self.rng = np.random.default_rng(seed)
        self.max_grasps = max_grasps
        self.pairs = list(grid() if pairs is None else pairs)
        ntol = len(_tolerances())
        self.acc = {
            (p.keypoint_type, p.solver, n): _Accum(ntol) for p in self.pairs if p.valid for n in self.noise
        }

    def add(self, gt: GroundTruth, K: np.ndarray) -> None:
        from .pnp import solve_batch

        n = len(gt)
        if n == 0:
            return
        idx = np.arange(n)
        if self.max_grasps is not None and n > self.max_grasps:
            idx = np.sort(self.rng.choice(n, self.max_grasps, replace=False))
        sub = GroundTruth(gt.poses[idx], gt.widths[idx], gt.object_ids[idx], gt.object_types)
        # One unit-noise draw per view, shared by every type, solver and level (common random
        # numbers: differences between pairs are not sampling noise).
        unit = self.rng.standard_normal((len(idx), 4, 2))
        kp_cache = {t: project_keypoints(sub.poses, K, t) for t in {p.keypoint_type for p in self.pairs}}
        for p in self.pairs:
            if not p.valid:
                continue
            for sigma in self.noise:
                kp = kp_cache[p.keypoint_type] + sigma * unit
                t0 = time.perf_counter()
                res = solve_batch(kp, K, p.keypoint_type, p.solver)
                ms = (time.perf_counter() - t0) * 1e3
                ok = np.asarray(res.valid, dtype=bool)
                te, re = pose_errors(res.poses[ok], sub.poses[ok])
                self.acc[(p.keypoint_type, p.solver, sigma)].add(
                    res.poses[ok], sub, len(idx), int((~ok).sum()), np.asarray(res.reproj_errors)[ok], ms, (te, re)
                )

    def rows(self) -> list[AblationRow]:
        out = []
        for p in self.pairs:
            if not p.valid:
                out.append(_skipped_row(p, "oracle"))
                continue
            for sigma in self.noise:
                out.append(self.acc[(p.keypoint_type, p.solver, sigma)].row((p.keypoint_type, p.solver), "oracle", sigma))
        return out


def _load_gt(path: Path) -> tuple[GroundTruth | None, np.ndarray]:
    """Ground truth and K of one view without decoding the images (oracle mode needs neither)."""
    with np.load(path, allow_pickle=False) as z:
        if "gt_poses" not in z.files:
            return None, np.asarray(z["K"], dtype=np.float64)
        gt = GroundTruth(z["gt_poses"], z["gt_widths"], z["gt_object_ids"], list(z["gt_object_types"]))
        return gt, np.asarray(z["K"], dtype=np.float64)


def run_oracle(
    views: Sequence[str | Path] | Iterable[tuple[GroundTruth, np.ndarray]],
    noise_px: Sequence[float] = DEFAULT_NOISE_PX,
    seed: int = 0,
    max_grasps: int | None = ORACLE_MAX_GRASPS,
    progress: bool = True,
) -> tuple[list[AblationRow], dict]:
    """Oracle ablation over view files (or (GroundTruth, K) pairs). Returns (rows, timing)."""
    from tqdm import tqdm

    views = list(views)
    sweep = OracleSweep(noise_px, seed, max_grasps)
    t0 = time.perf_counter()
    n_used = 0
    for v in tqdm(views, desc="ablate (oracle)", unit="view", disable=not progress):
        gt, K = v if isinstance(v, tuple) else _load_gt(Path(v))
        if gt is None:
            continue
        sweep.add(gt, K)
        n_used += 1
    return sweep.rows(), {"wall_s": time.perf_counter() - t0, "n_views": n_used}


# --------------------------------------------------------------------------- reporting


def _pct(x: float) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{100 * x:.1f}"


def _num(x: float, fmt: str = "{:.2f}") -> str:
    return "-" if x is None or not np.isfinite(x) else fmt.format(x)


def best_row(rows: Sequence[AblationRow], key: str = "gsr_avg") -> AblationRow | None:
    """The run (not skipped) row with the highest ``key`` (a property or field name)."""
    cand = [r for r in rows if r.skipped is None and np.isfinite(getattr(r, key))]
    return max(cand, key=lambda r: getattr(r, key)) if cand else None


def rows_to_markdown(rows: Sequence[AblationRow], title: str | None = None, notes: Sequence[str] = ()) -> str:
    """Markdown tables for network rows (one table) or oracle rows (tables vs noise)."""
    rows = list(rows)
    lines: list[str] = []
    if title:
        lines += [f"## {title}", ""]
    lines += [f"{n}" for n in notes]
    if notes:
        lines.append("")
    run = [r for r in rows if r.skipped is None]
    skipped = [r for r in rows if r.skipped is not None]
    if any(r.mode == "oracle" for r in run):
        lines += _oracle_markdown(run)
    elif run:
        lines += _network_markdown(run)
    if skipped:
        lines += ["", "Skipped pairs:", ""]
        lines += [f"- {r.keypoint_type} + {r.solver}: {r.skipped}" for r in skipped]
    return "\n".join(lines).rstrip() + "\n"


def _network_markdown(run: list[AblationRow]) -> list[str]:
    tols = _tolerances()
    tl = [f"{d * 100:g}cm/{th:g}°" for d, th in tols]
    head = (
        ["keypoints", "solver"]
        + [f"GSR {t}" for t in tl] + [f"GCR {t}" for t in tl] + [f"OSR {t}" for t in tl]
        + ["GSR avg", "GCR avg", "OSR avg", "t err med (cm)", "R err med (°)", "preds", "matched preds (avg)", "PnP fail", "reproj med (px)"]
    )
    best = {k: max((getattr(r, k) for r in run if np.isfinite(getattr(r, k))), default=None) for k in ("gsr_avg", "gcr_avg", "osr_avg")}

    def b(r, k):
        s = _pct(getattr(r, k))
        return f"**{s}**" if best[k] is not None and getattr(r, k) == best[k] else s

    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in run:
        cells = [r.keypoint_type, r.solver] + [_pct(x) for x in r.gsr] + [_pct(x) for x in r.gcr] + [_pct(x) for x in r.osr]
        cells += [b(r, "gsr_avg"), b(r, "gcr_avg"), b(r, "osr_avg")]
        matched = "-" if not np.isfinite(r.gsr_avg) else f"{r.gsr_avg * r.n_pred:.0f}"  # GSR x preds: not hidden by rejections
        cells += [_num(r.t_err_cm_median), _num(r.r_err_deg_median, "{:.1f}"), str(r.n_pred), matched,
                  f"{r.pnp_failures}/{r.n_inputs}", _num(r.reproj_px_median)]
        out.append("| " + " | ".join(cells) + " |")
    out += [""] + _ranking_lines(run)
    return out


def _ranking_lines(run: list[AblationRow]) -> list[str]:
    """Best pair per averaged metric and where the paper's pick (box + IPPE) ranks."""
    lines = []
    for key, name in (("gsr_avg", "GSR"), ("gcr_avg", "GCR"), ("osr_avg", "OSR")):
        at = [r for r in run if np.isfinite(getattr(r, key))]
        if not at:
            continue
        best = max(getattr(r, key) for r in at)
        top = [r.label.replace("+", " + ") for r in at if getattr(r, key) >= best - 1e-12]
        ref = next((r for r in at if r.pair == ("box", "IPPE")), None)
        tail = ""
        if ref is not None:
            v = getattr(ref, key)
            rank = 1 + sum(getattr(r, key) > v + 1e-12 for r in at)
            tail = f"; box + IPPE {_pct(v)} % (rank {rank} of {len(at)})"
        names = ", ".join(top[:4]) + (f" and {len(top) - 4} more (tied)" if len(top) > 4 else "")
        lines.append(f"- Best {name} avg: **{names}** ({_pct(best)} %){tail}")
        paper = [r for r in at if r.solver in PAPER_SOLVERS]
        if paper:
            pbest = max(getattr(r, key) for r in paper)
            ptop = [r.label.replace("+", " + ") for r in paper if getattr(r, key) >= pbest - 1e-12]
            pn = ", ".join(ptop[:4]) + (f" and {len(ptop) - 4} more (tied)" if len(ptop) > 4 else "")
            lines.append(f"  - within the paper's grid (P3P, EPNP, IPPE): {pn} ({_pct(pbest)} %)")
    # GSR rewards rejecting detections; the matched count does not (PnP failures are not "wrong").
    at = [r for r in run if np.isfinite(r.gsr_avg)]
    if at:
        m = {r.pair: r.gsr_avg * r.n_pred for r in at}
        best = max(at, key=lambda r: m[r.pair])
        ref = m.get(("box", "IPPE"))
        tail = "" if ref is None else f"; box + IPPE {ref:.0f} (rank {1 + sum(v > ref + 1e-9 for v in m.values())} of {len(at)})"
        lines.append(f"- Most matched predictions (GSR avg x preds): **{best.keypoint_type} + {best.solver}** ({m[best.pair]:.0f}){tail}")
    return lines


def _oracle_markdown(run: list[AblationRow]) -> list[str]:
    noise = sorted({r.noise_px for r in run})
    pairs = list(dict.fromkeys(r.pair for r in run))
    by = {(r.pair, r.noise_px): r for r in run}
    out: list[str] = ["### Best pair per noise level (GSR averaged over the tolerances)", "",
                      "| σ (px) | best | GSR avg | box + IPPE GSR avg | box + IPPE rank | best of the paper's grid (P3P, EPNP, IPPE) |",
                      "|---|---|---|---|---|---|"]
    for n in noise:
        at = sorted((r for r in run if r.noise_px == n and np.isfinite(r.gsr_avg)), key=lambda r: -r.gsr_avg)
        if not at:
            continue
        top = [r for r in at if r.gsr_avg >= at[0].gsr_avg - 1e-12]  # ties share first place
        names = ", ".join(f"{r.keypoint_type} + {r.solver}" for r in top[:4]) + (" ..." if len(top) > 4 else "")
        ref = next((r for r in at if r.pair == ("box", "IPPE")), None)
        ref_cell = "-" if ref is None else _pct(ref.gsr_avg)
        rank = "-" if ref is None else f"{1 + sum(r.gsr_avg > ref.gsr_avg + 1e-12 for r in at)} of {len(at)}"
        paper = [r for r in at if r.solver in PAPER_SOLVERS]
        paper_cell = "-"
        if paper:
            ptop = [r for r in paper if r.gsr_avg >= paper[0].gsr_avg - 1e-12]
            paper_cell = ", ".join(f"{r.keypoint_type} + {r.solver}" for r in ptop[:3]) + f" ({_pct(paper[0].gsr_avg)})"
        out.append(f"| {n:g} | {names} | {_pct(at[0].gsr_avg)} | {ref_cell} | {rank} | {paper_cell} |")
    out.append("")
    tables = [
        ("Median translation error (cm)", lambda r: _num(r.t_err_cm_median, "{:.3f}")),
        ("90th percentile translation error (cm)", lambda r: _num(r.t_err_cm_p90, "{:.3f}")),
        ("Median rotation error (deg)", lambda r: _num(r.r_err_deg_median, "{:.2f}")),
        ("GSR averaged over the tolerances (%)", lambda r: _pct(r.gsr_avg)),
        ("GCR averaged over the tolerances (%)", lambda r: _pct(r.gcr_avg)),
        ("PnP failures (%)", lambda r: _pct(r.failure_rate)),
    ]
    for name, fn in tables:
        head = ["keypoints", "solver"] + [f"σ={n:g}px" for n in noise]
        out += [f"### {name}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for p in pairs:
            cells = [p[0], p[1]] + [fn(by[(p, n)]) if (p, n) in by else "-" for n in noise]
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
    return out


def write_csv(rows: Sequence[AblationRow], path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dicts = [r.as_dict() for r in rows]
    keys = list(dict.fromkeys(k for d in dicts for k in d))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for d in dicts:
            w.writerow({k: _csv_cell(d.get(k)) for k in keys})
    return path


def _csv_cell(v):
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.6g}"
    return "" if v is None else v


def read_csv(path: str | Path) -> list[AblationRow]:
    """Rows back from ``write_csv`` (for re-plotting committed results)."""
    tols = _tolerances()
    out = []
    with open(path, newline="") as f:
        for d in csv.DictReader(f):
            kw: dict = {}
            for fl in fields(AblationRow):
                if fl.name in ("gsr", "gcr", "osr"):
                    kw[fl.name] = [_f(d.get(f"{fl.name}@{tol_label(a, b)}")) for a, b in tols]
                elif fl.name in d:
                    v = d[fl.name]
                    if fl.name in ("keypoint_type", "solver", "mode"):
                        kw[fl.name] = v
                    elif fl.name == "skipped":
                        kw[fl.name] = v or None
                    elif fl.type in ("int",) or fl.name.startswith("n_") or fl.name == "pnp_failures":
                        kw[fl.name] = int(float(v)) if v else 0
                    else:
                        kw[fl.name] = _f(v)
            out.append(AblationRow(**kw))
    return out


def _f(v) -> float:
    return float(v) if v not in (None, "") else _NAN


# --------------------------------------------------------------------------- charts

_SOLVER_COLORS = {
    "ITERATIVE": "#1f77b4", "EPNP": "#d62728", "P3P": "#2ca02c", "AP3P": "#9467bd",
    "IPPE": "#ff7f0e", "IPPE_SQUARE": "#8c564b", "SQPNP": "#17becf",
}
_TYPE_COLORS = {"box": "#ff7f0e", "tetra": "#1f77b4", "tail": "#2ca02c"}


def plot_rows(rows: Sequence[AblationRow], path: str | Path | None = None, title: str | None = None) -> np.ndarray:
    """Chart of network rows (grouped bars) or oracle rows (curves vs noise).

    Writes a PNG when ``path`` is given; always returns the image as (H, W, 3) uint8 (for
    viser's ``add_image`` / rerun).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    rows = list(rows)
    oracle = any(r.mode == "oracle" and r.skipped is None for r in rows)
    fig = Figure(figsize=(13, 7.5) if oracle else (13, 4.6), dpi=100)
    FigureCanvasAgg(fig)
    if oracle:
        _plot_oracle(fig, rows)
    else:
        _plot_network(fig, rows)
    if title:
        fig.suptitle(title, x=0.02, ha="left")
    # leave the top band for the title and the figure-level legend
    fig.tight_layout(rect=(0, 0, 1, 0.95 if oracle else 0.92))
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    return img


def _solver_order(rows):
    return list(dict.fromkeys(r.solver for r in rows))


def _type_order(rows):
    return list(dict.fromkeys(r.keypoint_type for r in rows))


def _plot_network(fig, rows):
    solvers, types = _solver_order(rows), _type_order(rows)
    by = {r.pair: r for r in rows}
    axes = fig.subplots(1, 3, sharey=True)
    x = np.arange(len(solvers))
    wbar = 0.8 / max(len(types), 1)
    for ax, key, name in zip(axes, ("gsr_avg", "gcr_avg", "osr_avg"), ("GSR", "GCR", "OSR")):
        for j, t in enumerate(types):
            xs = x + (j - (len(types) - 1) / 2) * wbar
            for xi, s in zip(xs, solvers):
                r = by.get((t, s))
                if r is None or r.skipped is not None:
                    ax.text(xi, 0.01, "n/a", rotation=90, ha="center", va="bottom", fontsize=7, color="0.5")
                    continue
                v = getattr(r, key)
                h = 100 * v if np.isfinite(v) else 0.0
                ax.bar(xi, h, wbar, color=_TYPE_COLORS.get(t))
                ax.text(xi, h + 1, "-" if not np.isfinite(v) else f"{h:.0f}", rotation=90, ha="center", va="bottom", fontsize=6)
        ax.set_xticks(x, solvers, rotation=35, ha="right", fontsize=8)
        ax.set_title(f"{name} (avg over tolerances)")
        ax.set_ylim(0, 108)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("%")
    handles = [matplotlib_patch(_TYPE_COLORS.get(t), t) for t in types]
    fig.legend(handles=handles, title="keypoints", fontsize=8, title_fontsize=8, loc="upper right", ncol=3, frameon=False)


def matplotlib_patch(color, label):
    from matplotlib.patches import Patch

    return Patch(color=color, label=label)


def _plot_oracle(fig, rows):
    run = [r for r in rows if r.skipped is None]
    types, solvers = _type_order(run), _solver_order(run)
    axes = fig.subplots(2, len(types), sharex=True, sharey="row", squeeze=False)
    for j, t in enumerate(types):
        for s in solvers:
            rs = sorted((r for r in run if r.pair == (t, s)), key=lambda r: r.noise_px)
            if not rs:
                continue
            nx = [r.noise_px for r in rs]
            ls = "-" if s in ("IPPE", "IPPE_SQUARE") else "--" if s in ("EPNP", "SQPNP") else ":"
            lw = 2.5 if s == "IPPE" else 1.5
            axes[0, j].plot(nx, [r.t_err_cm_median for r in rs], ls, marker="o", ms=3, lw=lw, color=_SOLVER_COLORS.get(s), label=s)
            axes[1, j].plot(nx, [100 * r.gsr_avg for r in rs], ls, marker="o", ms=3, lw=lw, color=_SOLVER_COLORS.get(s), label=s)
        axes[0, j].set_title(f"{t}: median translation error")
        axes[1, j].set_title(f"{t}: GSR avg over tolerances")
        # symlog: EPNP's metre-scale errors and the exact solvers' zeros share one readable axis
        axes[0, j].set_yscale("symlog", linthresh=0.1)
        axes[0, j].set_ylabel("cm (symlog)")
        axes[1, j].set_ylabel("%")
        axes[1, j].set_xlabel("keypoint noise σ (px)")
        axes[1, j].set_ylim(0, 102)
        for a in axes[:, j]:
            a.grid(alpha=0.3)
        skipped = sorted({r.solver for r in rows if r.keypoint_type == t and r.skipped is not None})
        if skipped:
            axes[0, j].text(0.02, 0.97, "n/a: " + ", ".join(skipped), transform=axes[0, j].transAxes, va="top", fontsize=7, color="0.4")
    for a in axes[0]:
        a.legend(fontsize=7, loc="lower right", ncol=2)


# --------------------------------------------------------------------------- rerun


def open_recording(path: str | Path, source: str = "ablate"):
    """A ``kgn_viz.recording.Recorder`` writing ``path`` (its own stream, no frame blueprint).

    The log functions below take the Recorder or a bare ``rerun.RecordingStream``; close
    with ``close_recording``.
    """
    from .recording import Recorder

    return Recorder(path, source=source, blueprint=False)


def _stream(rec):
    return getattr(rec, "rec", rec)


def close_recording(rec) -> None:
    if hasattr(rec, "close"):
        rec.close()
    else:
        rec.flush()
        rec.disconnect()


class RunningHistory:
    """Running GSR/GCR/OSR averages per pair after each view (``run_network``'s ``on_view``).

    ``send(rec)`` logs them as one column per entity on the ``view`` timeline: one
    ``send_columns`` call per curve instead of a row per view keeps the recording small.
    """

    def __init__(self) -> None:
        self.views: list[int] = []
        self.values: dict[tuple[str, str], list[tuple[float, float, float]]] = {}

    def __call__(self, view_index: int, sweep: NetworkSweep) -> None:
        self.views.append(int(view_index))
        for k, v in sweep.current_avgs().items():
            self.values.setdefault(k, []).append(v)

    def send(self, rec) -> None:
        import rerun as rr

        rec = _stream(rec)
        idx = np.asarray(self.views, dtype=np.int64)
        for (t, s), vals in self.values.items():
            arr = 100.0 * np.asarray(vals, dtype=np.float64)  # (V, 3)
            for j, name in enumerate(("gsr_avg", "gcr_avg", "osr_avg")):
                col = arr[:, j]
                ok = np.isfinite(col)
                if ok.any():
                    rec.send_columns(
                        f"ablation/network/{name}/{t}/{s}",
                        indexes=[rr.TimeColumn("view", sequence=idx[ok])],
                        columns=rr.Scalars.columns(scalars=col[ok]),
                    )


def log_rows(rec, rows: Sequence[AblationRow], markdown: str | None = None, chart: np.ndarray | None = None) -> None:
    """Final results: the Markdown table, the chart image, bar charts (network) or curves vs noise (oracle)."""
    import rerun as rr

    rec = _stream(rec)
    rows = list(rows)
    mode = "oracle" if any(r.mode == "oracle" for r in rows) else "network"
    if markdown is not None:
        rec.log(f"ablation/{mode}/table", rr.TextDocument(markdown, media_type="text/markdown"), static=True)
    if chart is not None:
        import cv2

        # PNG-encoded: the raw RGB chart would be ~2 MB of the recording
        ok, png = cv2.imencode(".png", np.ascontiguousarray(chart[..., ::-1]))
        if ok:
            rec.log(f"ablation/{mode}/chart", rr.EncodedImage(contents=png.tobytes(), media_type="image/png"), static=True)
        else:
            rec.log(f"ablation/{mode}/chart", rr.Image(chart), static=True)
    run = [r for r in rows if r.skipped is None]
    if mode == "network":
        labels = "\n".join(f"{i}: {r.label}" for i, r in enumerate(run))
        rec.log("ablation/network/pairs", rr.TextDocument(labels), static=True)
        for name in ("gsr_avg", "gcr_avg", "osr_avg"):
            vals = np.array([100.0 * getattr(r, name) for r in run], dtype=np.float64)
            rec.log(f"ablation/network/bars/{name}", rr.BarChart(np.nan_to_num(vals)), static=True)
    else:
        # x axis = noise in milli-pixels (sequence timelines are integers).
        for r in run:
            rec.set_time("noise_mpx", sequence=int(round(r.noise_px * 1000)))
            base = f"ablation/oracle/{{}}/{r.keypoint_type}/{r.solver}"
            for name, v in (("t_err_cm_median", r.t_err_cm_median), ("r_err_deg_median", r.r_err_deg_median),
                            ("gsr_avg", 100.0 * r.gsr_avg), ("gcr_avg", 100.0 * r.gcr_avg)):
                if np.isfinite(v):
                    rec.log(base.format(name), rr.Scalars([v]))
