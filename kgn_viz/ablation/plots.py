"""Ablation charts: grouped bars (network rows) or curves vs keypoint noise (oracle rows)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg", force=False)  # before any backend is picked; the charts are drawn off-screen
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from kgn_viz.ablation.rows import AblationRow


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
    panels = [("gsr_avg", "GSR (avg over tolerances)"), ("gcr_avg", "GCR (avg over tolerances)"),
              ("osr_avg", "OSR (avg over tolerances)")]
    if any(r.sim_trials for r in rows):  # `ablate --sim`: the pybullet success rate beside them
        panels.append(("ssr", "SSR (pybullet trials)"))
    axes = fig.subplots(1, len(panels), sharey=True)
    x = np.arange(len(solvers))
    wbar = 0.8 / max(len(types), 1)
    for ax, (key, name) in zip(axes, panels):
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
        ax.set_title(name)
        ax.set_ylim(0, 108)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("%")
    handles = [matplotlib_patch(_TYPE_COLORS.get(t), t) for t in types]
    fig.legend(handles=handles, title="keypoints", fontsize=8, title_fontsize=8, loc="upper right", ncol=3, frameon=False)


def matplotlib_patch(color, label):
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
