"""Simulated success rate (SSR) of grasps on generated views: pybullet trials per view, pooled.

``sim_view`` is a plain function of a view file and its grasps (camera frame), so any backend
(this process, worker processes, Ray) can run it; ``pool_sim`` sums its outcomes over views.
Each view runs at most ``max_grasps`` trials: an evenly spaced subset of the grasps in their
given order (predictions come in the decode's ranking, so the subset keeps its spread), which
is deterministic. With ``first`` the first grasps in that order (what the app draws first and a
robot tries first) are tried too, and reported apart: the pooled SSR reads only the even spread.
Per shape: a prediction counts for the object of its nearest ground truth (as in
``kgn_viz.evaluate.views``); a ground-truth grasp for its own object.

Agreement with GSR: each simulated prediction is also marked matched / unmatched at the
middle tolerance (2 cm, 30 deg), giving a 2 x 2 table of (matched, success).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from kgn_viz.trials import MAX_TRIALS_PER_VIEW
from kgn_viz.rates import pct, rate
from kgn_viz.trials.world import OUTCOMES, TrialParams, trial_view


@dataclass(frozen=True)
class SimJob:
    """What to simulate: predictions and/or ground truth, how many trials per view, the trial constants."""

    predictions: bool = True
    ground_truth: bool = False
    max_grasps: int = MAX_TRIALS_PER_VIEW  # trials per view and grasp set (0 = all)
    first: int = 0  # also the first this many grasps of each view in their order (pool_sim's "first")
    params: TrialParams = TrialParams()
    gripper: object | None = None  # io.gripper_models.GripperModel: the hand's boxes and stroke (None: the Panda's boxes)


@dataclass
class SimViewResult:
    """Outcomes of one view's trials (one entry per simulated grasp)."""

    view: str
    shapes: list[str] = field(default_factory=list)
    outcomes: list[str] = field(default_factory=list)
    matched: list[bool] = field(default_factory=list)  # predictions: matched a GT at the middle tolerance
    trial_ms: list[float] = field(default_factory=list)
    ranks: list[int] = field(default_factory=list)  # each trial's place in the grasps' order
    spread: list[bool] = field(default_factory=list)  # in the even spread (the pooled SSR's); else only a first one
    first: int = 0  # the SimJob's first


def subset(n: int, max_grasps: int) -> np.ndarray:
    """Evenly spaced indices of at most ``max_grasps`` of n grasps (all when max_grasps <= 0)."""
    if max_grasps <= 0 or n <= max_grasps:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_grasps).round().astype(int))


def trial_indices(n: int, max_grasps: int, first: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(indices, spread): the even spread of at most ``max_grasps`` of n grasps (``subset``; none when negative)
    and the first ``first`` in their order, sorted; ``spread`` marks the even spread's (the pooled SSR's)."""
    spread = subset(n, max_grasps) if max_grasps >= 0 else np.zeros(0, int)
    idx = np.union1d(spread, np.arange(min(max(first, 0), n)))
    return idx, np.isin(idx, spread)


def sim_view(
    view_path: str | Path,
    poses_cam: np.ndarray,
    widths: np.ndarray,
    shapes: Sequence[str],
    T_world_cam: np.ndarray,
    job: SimJob = SimJob(),
    matched: Sequence[bool] | None = None,
) -> SimViewResult:
    """Trials of (a subset of) one view's camera-frame grasps in the view's scene (scene.json)."""
    idx, spread = trial_indices(len(poses_cam), job.max_grasps, job.first)
    out = SimViewResult(f"{Path(view_path).parent.name}/{Path(view_path).stem}", first=job.first)
    if len(idx) == 0:
        return out
    res = trial_view(view_path, np.asarray(poses_cam)[idx], np.asarray(widths)[idx], T_world_cam, job.params,
                     job.gripper)
    out.shapes = [str(shapes[i]) for i in idx]
    out.outcomes = [r.outcome for r in res]
    out.trial_ms = [r.wall_ms for r in res]
    out.ranks = [int(i) for i in idx]
    out.spread = spread.tolist()
    if matched is not None:
        out.matched = [bool(matched[i]) for i in idx]
    return out


def world_from_camera(view_path, frame) -> np.ndarray:
    """The view's T_world_cam (meta camera_pose), or a ValueError naming the view."""
    if frame.camera_pose is None:
        raise ValueError(f"{view_path}: no T_world_cam in the view's meta, so its grasps cannot be placed in the scene")
    return frame.camera_pose


def prediction_labels(frame, ms, n: int) -> tuple[list[str], list[bool] | None]:
    """Per prediction: the shape of its nearest GT object and whether it matched (middle tolerance)."""
    types = frame.gt.object_types if frame.gt is not None else []
    m = ms[len(ms) // 2] if ms else None
    if m is None or len(m.pred_object) != n:
        return ["unassigned"] * n, (m.pred_matched if m is not None else None)
    return [types[int(o)] if 0 <= int(o) < len(types) else "unassigned" for o in m.pred_object], m.pred_matched


def _counts(outcomes: Sequence[str]) -> dict:
    c = {o: 0 for o in OUTCOMES}
    for o in outcomes:
        c[o] += 1
    n = len(outcomes)
    return {"n": n, "ssr": rate(c["success"], n), **c}


def pool_sim(results: Sequence[SimViewResult]) -> dict:
    """Pooled SSR with the outcome breakdown, overall and per shape, over the even spread; agreement with GSR
    matches; with ``SimJob.first``, "first": the first grasp of each view and the first N, apart."""
    def spread(r, values):  # a result without spread marks (made by hand): every trial is in the spread
        return [v for v, s in zip(values, r.spread or [True] * len(values)) if s]

    outcomes = [o for r in results for o in spread(r, r.outcomes)]
    shapes = [s for r in results for s in spread(r, r.shapes)]
    per_type = {t: _counts([o for o, s in zip(outcomes, shapes) if s == t]) for t in sorted(set(shapes))}
    ms = [m for r in results for m in r.trial_ms]
    out = {"overall": _counts(outcomes), "per_type": per_type,
           "trial_ms_median": float(np.median(ms)) if ms else float("nan")}
    pairs = [(m, o == "success") for r in results for m, o in zip(spread(r, r.matched), spread(r, r.outcomes))]
    if pairs:
        a = np.array(pairs, bool).reshape(-1, 2)
        out["agreement"] = {
            "matched_success": int((a[:, 0] & a[:, 1]).sum()), "matched_fail": int((a[:, 0] & ~a[:, 1]).sum()),
            "unmatched_success": int((~a[:, 0] & a[:, 1]).sum()), "unmatched_fail": int((~a[:, 0] & ~a[:, 1]).sum()),
        }
    n = min((r.first for r in results), default=0)
    if n > 0:
        ranked = [(k, o) for r in results for k, o in zip(r.ranks, r.outcomes)]
        out["first"] = {"n": n, "top1": _counts([o for k, o in ranked if k == 0]),
                        "top_n": _counts([o for k, o in ranked if k < n])}
    return out


def format_sim_table(sim: dict, title: str, gsr_per_type: dict | None = None) -> str:
    """Markdown: SSR and outcome breakdown per shape (with GSR beside it when given)."""
    cols = ["SSR %"] + (["GSR % (2 cm, 30 deg)"] if gsr_per_type is not None else []) + list(OUTCOMES)
    lines = [f"{title}\n", "| shape | trials | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    rows = list(sim["per_type"].items()) + [("all", sim["overall"])]
    for t, c in rows:
        cells = [pct(c["ssr"], width=5).strip()]
        if gsr_per_type is not None:
            cells.append(pct(gsr_per_type.get(t, float("nan")), width=5).strip())
        cells += [str(c[o]) for o in OUTCOMES]
        lines.append(f"| {t} | {c['n']} | " + " | ".join(cells) + " |")
    ag = sim.get("agreement")
    if ag:
        n_m = ag["matched_success"] + ag["matched_fail"]
        n_u = ag["unmatched_success"] + ag["unmatched_fail"]
        lines.append("")
        lines.append(
            f"Agreement with GSR (2 cm, 30 deg): matched predictions succeed {pct(rate(ag['matched_success'], n_m))}% "
            f"({ag['matched_success']} of {n_m}); unmatched ones {pct(rate(ag['unmatched_success'], n_u))}% "
            f"({ag['unmatched_success']} of {n_u})."
        )
    first = sim.get("first")
    if first:
        one, top = first["top1"], first["top_n"]
        lines.append("")
        lines.append(f"First grasps in each view's order (what the app draws first and a robot tries first): the first "
                     f"holds in {pct(one['ssr']).strip()}% of {one['n']} views; the first {first['n']}, "
                     f"{pct(top['ssr']).strip()}% of {top['n']} trials.")
    lines.append(f"Median wall time per trial: {sim['trial_ms_median']:.1f} ms.")
    return "\n".join(lines) + "\n"
