"""The KGN panel: where predictions come from and every decode setting. A change re-decodes the
cached network outputs (``AppState.set_params``) and redraws; a typed slider value outside its
field's bounds (``DECODE_BOUNDS``) is clamped with a notification."""

from __future__ import annotations

import functools
import math
from typing import Callable

import viser

from kgn_viz.app.callbacks import Callbacks
from kgn_viz.app.loading import FrameLoader
from kgn_viz.app.panels import CUSTOM_PRESET, DecodeSlider, KgnPanel, peak_kernel
from kgn_viz.app.render import Renderer
from kgn_viz.app.state import AppState
from kgn_viz.types import PRESET_FIELDS


class DecodeControls:
    """Binds the KGN panel to the state."""

    def __init__(self, state: AppState, panel: KgnPanel, callbacks: Callbacks, renderer: Renderer,
                 loader: FrameLoader) -> None:
        self.state, self.panel, self.callbacks, self.renderer, self.loader = state, panel, callbacks, renderer, loader
        self._typed_notes: list[str] = []  # typed slider values clamped in the callback running now

    def bind(self) -> None:
        kgn, locked, change = self.panel, self.callbacks.locked, self._change
        for slider, handle in kgn.sliders():
            handle.on_update(locked(change(**{slider.field: functools.partial(self._typed, handle, slider)})))
        kgn.solver.on_update(locked(change(solver=lambda: kgn.solver.value)))
        kgn.orientation.on_update(locked(change(orientation_check=lambda: bool(kgn.orientation.value))))
        kgn.depth_refine.on_update(locked(change(depth_refine=lambda: kgn.depth_refine.value)))
        kgn.workspace.on_update(locked(change(workspace=lambda: bool(kgn.workspace.value))))
        kgn.collision.on_update(locked(change(collision=lambda: bool(kgn.collision.value))))
        kgn.peaks.on_update(locked(change(nms_kernel=lambda: peak_kernel(kgn.peaks.value))))
        kgn.rank.on_update(locked(change(rank=lambda: kgn.rank.value)))
        kgn.success_model.on_update(locked(change(success_model=lambda: kgn.success_model.value)))
        kgn.kpt_type.on_update(locked(change(keypoint_type=lambda: kgn.kpt_type.value)))

        @kgn.preset.on_update
        @locked
        def _(event) -> None:
            if kgn.preset.value == CUSTOM_PRESET:  # nothing to apply: show the preset the decode matches again
                self.renderer.draw_preset()
                return
            p = self.state.params.with_preset(kgn.preset.value, self.state.preset_base())
            self.state.set_params(**{f: getattr(p, f) for f in PRESET_FIELDS})
            self.renderer.render(decode=True)  # the renderer sets the sliders to the new decode

        @kgn.pred_source.on_update
        @locked
        def _(event) -> None:
            self.state.set_prediction_source(kgn.pred_source.value)
            if self.state.frame is not None:  # the same frame again, from the chosen predictions
                self.loader.load_or_keep(event, lambda: self.state.frame, self.state.source_label)

    def _typed(self, handle: viser.GuiSliderHandle, slider: DecodeSlider) -> float:
        """A slider's value clamped to its field's bounds (DECODE_BOUNDS): its number box lets
        users type anything. Not the slider's own, narrower range, which the values a user passes
        through while typing (0 on the way to 0.05) would trip."""
        v = handle.value
        lo, hi = slider.bounds
        ok = isinstance(v, (int, float)) and math.isfinite(v)
        c = min(max(v, lo), hi) if ok else lo
        if slider.whole:
            c = int(round(c))
        if not ok or c != v:
            valid = f"{lo:g} to {hi:g}" if math.isfinite(hi) else f"{lo:g} and up"
            self._typed_notes.append(f"{slider.label}: {v!r} is outside {valid}; using {c:g}.")
            with self.callbacks.programmatic():
                handle.value = c
        return slider.value(c)

    def _change(self, **read: Callable[[], object]) -> Callable:
        """Callback that applies decode settings read from the widgets, then redraws."""

        def changed(event) -> None:
            self._typed_notes.clear()
            kw = {k: f() for k, f in read.items()}
            if self._typed_notes:
                self.callbacks.notify(event, "Value out of range", " ".join(self._typed_notes), color="yellow")
            notes = self.state.set_params(**kw)
            if notes:
                self.callbacks.notify(event, "PnP solver", " ".join(notes), color="yellow")
            self.renderer.render(decode=True)

        return changed
