"""Pooled GSR / GCR / OSR over views, and how rates and tolerances are written.

One pooling for ``kgn_viz.evaluate.views`` and ``kgn_viz.ablation`` (micro average): GSR = all
matched predictions / all predictions, GCR = all matched GT grasps / all GT grasps, OSR =
all objects with a matched prediction / all objects with GT, each summed over views.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

COUNT_KEYS = ("n_pred", "n_pred_matched", "n_gt", "n_gt_matched", "n_objects", "n_objects_success")


def rate(num, den) -> float:
    """num / den, nan when there is nothing to divide by."""
    return float(num) / den if den > 0 else float("nan")


def pct(x, missing: str = "-", suffix: str = "", width: int = 0) -> str:
    """A rate in [0, 1] as a percentage with one decimal; ``missing`` for nan / None.

    Non-numeric values come back as text (panel cells may hold labels).
    """
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not np.isfinite(x):
        return missing.rjust(width)
    return f"{100 * x:{width}.1f}{suffix}"


# How each output writes a (metres, degrees) tolerance. "csv" names CSV columns: committed
# results are read back by those names, so it must not change.
TOLERANCE_FORMATS = {
    "panel": "{cm:.0f} cm / {deg:.0f} deg",  # the app's dropdown
    "csv": "{cm:g}cm/{deg:g}deg",
    "table": "{cm:g}cm/{deg:g}°",  # ablation table headers
    "text": "{cm:g} cm, {deg:g} deg",  # evaluation tables, recordings
}


def tolerance_label(d: float, theta: float, style: str = "panel") -> str:
    return TOLERANCE_FORMATS[style].format(cm=d * 100, deg=theta)


class Pool:
    """Counts summed over views, one set per tolerance."""

    def __init__(self, ntol: int) -> None:
        self.c = [dict.fromkeys(COUNT_KEYS, 0) for _ in range(ntol)]

    def add(self, i: int, **counts) -> None:
        for k, v in counts.items():
            self.c[i][k] += int(v)

    def add_metrics(self, ms: Sequence) -> None:
        """One view: ``compute_metrics_multi``'s result (one ``metrics.Metrics`` per tolerance)."""
        for i, m in enumerate(ms):
            self.add(i, **{k: getattr(m, k) for k in COUNT_KEYS})

    def rates(self) -> list[dict]:
        """Per tolerance: gsr, gcr, osr and the counts behind them."""
        return [
            {
                "gsr": rate(c["n_pred_matched"], c["n_pred"]),
                "gcr": rate(c["n_gt_matched"], c["n_gt"]),
                "osr": rate(c["n_objects_success"], c["n_objects"]),
                **c,
            }
            for c in self.c
        ]

    def rate_lists(self) -> tuple[list[float], list[float], list[float]]:
        """(GSR per tolerance, GCR per tolerance, OSR per tolerance)."""
        r = self.rates()
        return [x["gsr"] for x in r], [x["gcr"] for x in r], [x["osr"] for x in r]


def coverage_label(p: dict) -> str:
    """The decode's coverage options (docs/coverage.md) for a report line, from a params dict."""
    k, r, e = p.get("nms_kernel", 3), p.get("class_ratio", 0.0), p.get("max_reproj", 0.0)
    b = p.get("max_backoff", 0.0)
    off = " off the table and the surface" if p.get("surface_backoff") else ""
    collision = (f", collision check (margin {1e3 * p.get('collision_margin', 0.0):g} mm"
                 + (f", back-off up to {1e2 * b:g} cm{off})" if b else ")")) if p.get("collision") else ""
    return ((f", peak suppression {k}x{k}" if k != 1 else ", no peak suppression")
            + (f", class ratio {r:g}" if r else "") + (f", max reprojection {e:g} px" if e else "") + collision)
