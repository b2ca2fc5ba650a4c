"""Ablation results as Markdown tables and CSV (read back for re-plotting committed results)."""

from __future__ import annotations

import csv
import math
from dataclasses import fields
from pathlib import Path
from typing import Sequence

import numpy as np

from kgn_viz.evaluate.metrics import TOLERANCES
from kgn_viz.rates import pct as _pct
from kgn_viz.rates import tolerance_label
from kgn_viz.ablation.grid import PAPER_SOLVERS
from kgn_viz.ablation.rows import _NAN, AblationRow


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
    tl = [tolerance_label(d, th, "table") for d, th in TOLERANCES]
    head = (
        ["keypoints", "solver"]
        + [f"GSR {t}" for t in tl] + [f"GCR {t}" for t in tl] + [f"OSR {t}" for t in tl]
        + ["GSR avg", "GCR avg", "OSR avg", "t err med (cm)", "R err med (°)", "preds", "matched preds (avg)", "PnP fail", "reproj med (px)"]
    )
    sim = any(r.sim_trials for r in run)  # the SSR columns only after `ablate --sim`
    head += ["SSR", "sim trials"] if sim else []
    best = {k: max((getattr(r, k) for r in run if np.isfinite(getattr(r, k))), default=None) for k in ("gsr_avg", "gcr_avg", "osr_avg", "ssr")}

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
        cells += [b(r, "ssr"), str(r.sim_trials)] if sim else []
        out.append("| " + " | ".join(cells) + " |")
    out += [""] + _ranking_lines(run)
    return out


def _ranking_lines(run: list[AblationRow]) -> list[str]:
    """Best pair per averaged metric and where the paper's pick (box + IPPE) ranks."""
    lines = []
    for key, name in (("gsr_avg", "GSR avg"), ("gcr_avg", "GCR avg"), ("osr_avg", "OSR avg"), ("ssr", "SSR")):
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
        lines.append(f"- Best {name}: **{names}** ({_pct(best)} %){tail}")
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
    out = []
    with open(path, newline="") as f:
        for d in csv.DictReader(f):
            kw: dict = {}
            for fl in fields(AblationRow):
                if fl.name in ("gsr", "gcr", "osr"):
                    kw[fl.name] = [_f(d.get(f"{fl.name}@{tolerance_label(a, b, 'csv')}")) for a, b in TOLERANCES]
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
