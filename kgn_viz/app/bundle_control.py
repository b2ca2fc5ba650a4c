"""The app's bug bundle (kgn_viz.recording.bundle): *Save bug bundle* writes what is shown; opening one restores it.

Saved: the shown frame (with any fixes applied), the decode settings, the tolerance and prediction source, the
model's identity (checkpoint file name and sha256; the labels when no network runs), the shown grasps and the
doctor's report, to ``recordings/<frame>.bundle.zip`` (listed under File) and as a download to the tab that asked.
Opening a bundle (File or upload) shows its frame; this listener then puts its decode settings and tolerance into
the state and the KGN widgets, once per opened bundle, so the grasps re-decode to the bundle's.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Callable

from kgn_viz.app.panels import peak_label
from kgn_viz.recording.bundle import SUFFIX, bundle_of, model_identity, write_bundle
from kgn_viz.settings import recordings_dir
from kgn_viz.types import DecodeParams, RGBDFrame

APPLIED = "bundle_applied"  # meta flag: this opened bundle's settings are in the state already


class BundleControl:
    def __init__(self, state, panels, callbacks, renderer, doctor, checkpoint: Callable[[], object]) -> None:
        self.state, self.panels, self.callbacks, self.renderer = state, panels, callbacks, renderer
        self.doctor = doctor  # DoctorControl: its report of the shown frame goes into the bundle
        self.checkpoint = checkpoint  # () -> the checkpoint path the network was loaded from (None: default)
        self.restored: dict | None = None  # the last opened bundle's document

    def bind(self) -> None:
        self.panels.doctor.save_bundle.on_click(self.callbacks.unlocked(self.save))

    def model(self) -> dict:
        if self.state.uses_labels or self.state.forward is None:
            return {"kind": "ground-truth labels", "file": None, "sha256": None}
        from kgn_viz.network.predictor import DEFAULT_CHECKPOINT

        runtime = getattr(getattr(self.state.model, "predictor", None), "runtime", None)  # int8 and float32 differ a little
        return model_identity("kgn-viz", self.checkpoint() or DEFAULT_CHECKPOINT,
                              {"runtime": runtime} if runtime else None)

    def save(self, event=None, path: Path | None = None) -> Path | None:
        with self.state.lock:
            s = self.state
            if s.frame is None:
                return None
            frame, params, grasps, label = s.frame, s.params, s.grasps, s.source_label
            report = self.doctor.report.to_json() if self.doctor.report is not None else None
            settings = {"prediction_source": s.prediction_source, "tolerance": list(s.tolerance),
                        "tolerance_index": s.tolerance_index, "source_label": label}
        stem = "".join(c if c.isalnum() or c in "-_" else "_" for c in frame.name)[:80] or "frame"
        out = path or recordings_dir() / f"{stem}{SUFFIX}"
        out = write_bundle(out, frame, params, grasps, self.model(), report, source=label, settings=settings)
        self.callbacks.download(event, out.name, out.read_bytes(), "Bug bundle saved",
                                f"{out.name} in {out.parent}: frame, settings, model, grasps and doctor report in one file")
        return out

    def frame_shown(self, frame: RGBDFrame, label: str) -> None:
        """Listener (under the state lock): a frame opened from a bundle brings its settings back, once."""
        doc = bundle_of(frame)
        if doc is None or frame.meta.get(APPLIED):
            return
        frame.meta[APPLIED] = True
        self.restored = doc
        known = {f.name for f in fields(DecodeParams)}
        decode = {k: v for k, v in doc.get("decode", {}).items() if k in known}
        try:
            notes = self.state.set_params(**decode)
            ti = doc.get("settings", {}).get("tolerance_index")
            if isinstance(ti, int):
                self.state.set_tolerance(ti)
        except Exception as e:  # e.g. learned refinement asked of a model without a dz head: the frame stays shown
            self.callbacks.notify(None, "Bug bundle opened", f"{doc.get('source')}: its decode settings cannot be "
                                  f"used here ({type(e).__name__}: {e}); the frame is shown with the current ones")
            return
        self._sync_widgets()
        self.renderer.render(decode=True)
        model = doc.get("model", {})
        mine = self.model()
        same = model.get("sha256") == mine.get("sha256")
        self.callbacks.notify(None, "Bug bundle opened", f"{doc.get('source')}: decode settings restored; recorded with "
                              f"{model.get('kind')} {model.get('file') or ''} "
                              + ("(the same model as now)" if same else "(another model than the one loaded now: "
                                 "grasps may differ)") + (" " + " ".join(notes) if notes else ""),
                              color="blue" if same else "yellow", auto_close=10.0)

    def _sync_widgets(self) -> None:
        """The KGN widgets the renderer does not set (sliders, orientation check, ranking), set to the state."""
        kgn, p = self.panels.kgn, self.state.params
        with self.callbacks.programmatic():
            for slider, handle in kgn.sliders():
                handle.value = slider.shown(p)
            kgn.orientation.value = p.orientation_check
            kgn.rank.value = p.rank
            kgn.success_model.value = p.success_model
            lab = peak_label(p.nms_kernel)
            if lab not in kgn.peaks.options:
                kgn.peaks.options = (*kgn.peaks.options, lab)
            tol = self.panels.metrics_tab.tolerance
            tol.value = tol.options[self.state.tolerance_index]
