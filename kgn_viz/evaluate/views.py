"""Evaluate a checkpoint on a dataset split: GSR / GCR / OSR at the paper's tolerances.

Rates are pooled over views (sum of matched / sum of totals over all test views), the same
way ``kgn_viz.ablation`` pools them, so the two tables agree. Per-view means are kept in
the JSON too. Per shape: a prediction counts for the object of its nearest ground truth.
Speed: end-to-end = network forward (incl. resize) + decode + PnP per frame, file loading
excluded; FPS = 1000 / median end-to-end ms.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np
from tqdm import tqdm

from kgn_viz.decode.pipeline import decode
from kgn_viz.decode.execution import filter_grasps, object_mask
from kgn_viz.io.npz import load_npz
from kgn_viz.evaluate.metrics import TOLERANCES, Metrics, compute_metrics_multi
from kgn_viz.rates import COUNT_KEYS, Pool, coverage_label, pct, tolerance_label
from kgn_viz.evaluate.results import EvalResult, Rates, Timing
from kgn_viz.types import DEFAULT_DECODE, DecodeParams

# docs/conventions.md / the paper (DLA-34, GTX 1080): GSR / GCR / OSR % per tolerance.
PAPER = {
    "single": [(55.5, 42.9, 97.0), (78.5, 63.3, 99.6), (86.9, 73.2, 99.9)],
    "multi": [(10.8, 5.48, 28.7), (30.6, 18.7, 51.8), (49.6, 33.8, 62.4)],
    "small": {"stick": (37.9, 22.2), "ring": (45.7, 36.3)},  # GCR / OSR averaged over tolerances
    "fps": 9.29,
}
SMALL_OBJECTS = ("stick", "ring")


@dataclass
class ViewResult:
    """One view's decode counts, metrics per tolerance and timings: the unit a backend returns."""

    view: str  # "<scene>/<view stem>"
    n_pred: int
    metrics: list[Metrics]
    counts: dict
    forward_ms: float
    decode_ms: float
    sim: object | None = None  # kgn_viz.trials.evaluate.SimViewResult of the predictions (eval --sim)
    sim_gt: object | None = None  # the same for the ground-truth grasps (eval --sim-gt)


def _sim_view(path, frame, g, ms, sim):
    """Trials of this view's predictions and/or ground truth (``sim``: a SimJob)."""
    from kgn_viz.trials.evaluate import prediction_labels, sim_view, world_from_camera

    T = world_from_camera(path, frame)
    gt = frame.gt
    pred = gt_res = None
    if sim.predictions:
        shapes, matched = prediction_labels(frame, ms, len(g))
        pred = sim_view(path, g.poses, g.widths, shapes, T, sim, matched)
    if sim.ground_truth and gt is not None:
        types = gt.object_types
        shapes = [types[int(o)] if 0 <= int(o) < len(types) else "unassigned" for o in gt.object_ids]
        gt_res = sim_view(path, gt.poses, gt.widths, shapes, T, replace(sim, first=0))  # labels have no order
    return pred, gt_res


def evaluate_view(path, predictor, params: DecodeParams, tolerances=TOLERANCES, recorder=None,
                  frame_index: int = 0, sim=None, gripper=None, filters=None) -> ViewResult:
    """Network + decode + PnP + metrics on one view file; pybullet trials too when ``sim`` (a SimJob).
    ``gripper`` (a GripperModel) and ``filters`` (ExecutionFilters; the generator's world is the base
    frame, the mask the view's segmentation) apply after the decode."""
    frame = load_npz(path)
    t0 = time.perf_counter()
    raw = predictor.forward(frame, params.keypoint_type)  # only the keypoint head it decodes
    t1 = time.perf_counter()
    g = decode(raw, frame, params, gripper=gripper)
    if filters is not None and filters.active:
        g = filter_grasps(g, frame, filters, frame.camera_pose, object_mask(frame) if filters.use_mask else None)
    t2 = time.perf_counter()
    ms = compute_metrics_multi(g.poses, frame.gt, tolerances)
    if recorder is not None:
        recorder.log_frame(frame, raw, frame_index=frame_index)
        recorder.log_decode(frame, g, params, ms[len(ms) // 2] if ms else None)
    sim_pred, sim_gt = _sim_view(path, frame, g, ms, sim) if sim is not None else (None, None)
    return ViewResult(f"{Path(path).parent.name}/{Path(path).stem}", len(g), ms, dict(g.counts),
                      (t1 - t0) * 1e3, (t2 - t1) * 1e3, sim_pred, sim_gt)


def pool_views(results: Sequence[ViewResult], params: DecodeParams = DEFAULT_DECODE, tolerances=TOLERANCES) -> EvalResult:
    """Pool per-view results (in view order) into the result of :func:`evaluate`."""
    nt = len(tolerances)
    overall = Pool(nt)
    per_type: dict[str, Pool] = {}
    per_view = []
    counts_sum: dict = {}
    for r in results:
        for k, v in r.counts.items():
            counts_sum[k] = counts_sum.get(k, 0) + v
        row = {"view": r.view, "n_pred": r.n_pred}
        overall.add_metrics(r.metrics)
        for i, m in enumerate(r.metrics):
            for typ, s in m.per_type.items():
                per_type.setdefault(typ, Pool(nt)).add(i, **{k: s[k] for k in COUNT_KEYS})
            row[f"tol{i}"] = {"gsr": m.gsr, "gcr": m.gcr, "osr": m.osr}
        per_view.append(row)
    fwd_ms = [r.forward_ms for r in results]
    dec_ms = [r.decode_ms for r in results]
    e2e_ms = [r.forward_ms + r.decode_ms for r in results]

    def view_mean(i: int, key: str) -> float:
        v = np.array([r[f"tol{i}"][key] for r in per_view], float)
        return float(np.nanmean(v)) if np.any(np.isfinite(v)) else float("nan")

    n = len(results)
    types = {t: p.rates() for t, p in sorted(per_type.items())}
    small = {}
    for t in SMALL_OBJECTS:
        if t in types:
            small[t] = {
                "gcr": float(np.nanmean([r["gcr"] for r in types[t]])),
                "osr": float(np.nanmean([r["osr"] for r in types[t]])),
            }
    med = float(np.median(e2e_ms)) if e2e_ms else float("nan")
    sims = {}
    for key, attr in (("sim", "sim"), ("sim_gt", "sim_gt")):
        vr = [getattr(r, attr) for r in results if getattr(r, attr) is not None]
        if vr:
            from kgn_viz.trials.evaluate import pool_sim

            sims[key] = pool_sim(vr)
    return EvalResult(
        params={k: getattr(params, k) for k in params.__dataclass_fields__},
        tolerances=[list(t) for t in tolerances],
        n_views=n,
        overall=[Rates.from_pool(r) for r in overall.rates()],
        overall_view_mean=[{k: view_mean(i, k) for k in ("gsr", "gcr", "osr")} for i in range(nt)],
        per_type={t: [Rates.from_pool(r) for r in rows] for t, rows in types.items()},
        small_objects=small,
        counts_mean={k: v / max(n, 1) for k, v in counts_sum.items()},
        timing=Timing(float(np.median(fwd_ms)) if fwd_ms else float("nan"),
                      float(np.median(dec_ms)) if dec_ms else float("nan"), med),
        fps=1000.0 / med if med == med and med > 0 else float("nan"),
        per_view=per_view,
        sim=sims.get("sim"),
        sim_gt=sims.get("sim_gt"),
    )


def evaluate(
    views: Sequence[Path],
    predictor,
    params: DecodeParams = DEFAULT_DECODE,
    tolerances=TOLERANCES,
    progress: bool = True,
    recorder=None,
    sim=None,
) -> EvalResult:
    """Run the network + decode on every view (in this process) and pool the metrics.

    ``recorder`` (a :class:`kgn_viz.recording.recorder.Recorder`, optional) logs every view as one frame
    with its decode and the metrics at the middle tolerance. ``kgn_viz.evaluate.tasks`` runs the
    same per-view step on a backend (processes or Ray) and pools it the same way.
    """

    results = [
        evaluate_view(path, predictor, params, tolerances, recorder, i, sim)
        for i, path in enumerate(tqdm(views, desc="eval", disable=not progress, mininterval=5))
    ]
    return pool_views(results, params, tolerances)


def _pct(x: float) -> str:
    return pct(x, missing="n/a", width=5)


def format_table(res: EvalResult, paper_key: str | None = "single", title: str = "") -> str:
    """Markdown table: ours beside the paper's numbers, per tolerance, shapes, small objects."""
    lines = []
    if title:
        lines.append(f"### {title}\n")
    p = res.params
    lines.append(
        f"{res.n_views} views; {p['keypoint_type']} + {p['solver']}, threshold {p['threshold']}, "
        f"top-k {p['topk']}, orientation check {'on' if p['orientation_check'] else 'off'}, "
        f"depth refinement {p['depth_refine']}{coverage_label(p)}, "
        f"workspace filter {'on' if p.get('workspace') else 'off'}. Rates pooled over views.\n"
    )
    lines.append("| tolerance | GSR % | GCR % | OSR % | paper GSR / GCR / OSR % |")
    lines.append("|---|---|---|---|---|")
    paper = PAPER.get(paper_key) if paper_key else None
    for i, (d, th) in enumerate(res.tolerances):
        r = res.overall[i]
        ref = " / ".join(f"{v:g}" for v in paper[i]) if paper else "-"
        lines.append(f"| {tolerance_label(d, th, 'text')} | {_pct(r.gsr)} | {_pct(r.gcr)} | {_pct(r.osr)} | {ref} |")
    lines.append("")
    lines.append("Per shape (GSR / GCR / OSR %, one cell per tolerance):\n")
    lines.append("| shape | objects | " + " | ".join(tolerance_label(d, th, "text") for d, th in res.tolerances) + " |")
    lines.append("|---|---|" + "---|" * len(res.tolerances))
    for t, rows in res.per_type.items():
        cells = [f"{_pct(r.gsr).strip()} / {_pct(r.gcr).strip()} / {_pct(r.osr).strip()}" for r in rows]
        lines.append(f"| {t} | {rows[0].n_objects} | " + " | ".join(cells) + " |")
    if res.small_objects:
        lines.append("")
        lines.append("Small objects (GCR / OSR %, averaged over the three tolerances):\n")
        lines.append("| object | ours GCR / OSR | paper GCR / OSR |")
        lines.append("|---|---|---|")
        for t, s in res.small_objects.items():
            ref = PAPER["small"].get(t)
            lines.append(f"| {t} | {_pct(s['gcr']).strip()} / {_pct(s['osr']).strip()} | {ref[0]} / {ref[1]} |")
    tm = res.timing
    lines.append("")
    lines.append(
        f"Speed{' (' + res.run['runtime'] + ')' if res.run.get('runtime') else ''}: "
        f"forward {tm.forward_median:.1f} ms, decode + PnP {tm.decode_pnp_median:.1f} ms, "
        f"end-to-end {tm.end_to_end_median:.1f} ms median -> {res.fps:.1f} FPS "
        f"(paper: {PAPER['fps']} FPS on a GTX 1080)."
    )
    c = res.counts_mean
    if c:
        lines.append(
            "Mean detections per view: " + ", ".join(f"{k} {v:.1f}" for k, v in c.items()) + "."
        )
    return "\n".join(lines) + "\n" + format_sim_tables(res)


def format_sim_tables(res: EvalResult) -> str:
    """The simulated success tables of ``eval --sim`` / ``--sim-gt`` (empty when not run)."""
    from kgn_viz.trials.evaluate import format_sim_table

    out = ""
    if res.sim is not None:
        mid = len(res.tolerances) // 2
        gsr = {t: rows[mid].gsr for t, rows in res.per_type.items()}
        gsr["all"] = res.overall[mid].gsr
        out += "\n" + format_sim_table(res.sim, "Simulated success of the predictions (pybullet trials):", gsr)
    if res.sim_gt is not None:
        out += "\n" + format_sim_table(res.sim_gt, "Simulated success of the ground-truth grasps (label check):")
    return out


def format_model_comparison(models: dict[str, EvalResult]) -> str:
    """Markdown: one row per model (eval --compare), GSR / GCR / OSR % per tolerance, decode, FPS."""
    first = next(iter(models.values()))
    tols = [tolerance_label(d, th, "text") for d, th in first.tolerances]
    lines = ["### Models side by side (same views, each with the decode it serves)\n",
             "| model | decode | " + " | ".join(f"{t} GSR / GCR / OSR %" for t in tols) + " | FPS |",
             "|---|---|" + "---|" * len(tols) + "---|"]
    for name, r in models.items():
        p = r.params
        dec = f"{p['keypoint_type']} + {p['solver']}, thr {p['threshold']:g}, top-{p['topk']}"
        cells = [f"{_pct(x.gsr).strip()} / {_pct(x.gcr).strip()} / {_pct(x.osr).strip()}" for x in r.overall]
        lines.append(f"| {name} | {dec} | " + " | ".join(cells) + f" | {r.fps:.1f} |")
    return "\n".join(lines) + "\n"
