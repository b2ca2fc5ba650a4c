"""Ablation results into a rerun recording: running averages per view, final table, chart, bars or curves."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import rerun as rr

from kgn_viz.recording.recorder import Recorder
from kgn_viz.ablation.network import NetworkSweep
from kgn_viz.ablation.rows import AblationRow


def open_recording(path: str | Path, source: str = "ablate"):
    """A ``kgn_viz.recording.recorder.Recorder`` writing ``path`` (its own stream, no frame blueprint).

    The log functions below take the Recorder or a bare ``rerun.RecordingStream``; close
    with ``close_recording``.
    """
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
    rec = _stream(rec)
    rows = list(rows)
    mode = "oracle" if any(r.mode == "oracle" for r in rows) else "network"
    if markdown is not None:
        rec.log(f"ablation/{mode}/table", rr.TextDocument(markdown, media_type="text/markdown"), static=True)
    if chart is not None:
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
        sim = ("ssr",) if any(r.sim_trials for r in run) else ()  # after `ablate --sim`
        for name in ("gsr_avg", "gcr_avg", "osr_avg") + sim:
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
