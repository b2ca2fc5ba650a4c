"""The Ablation tab: every keypoint type x PnP solver pair on the shown frame's cached outputs
(kgn_viz.ablation), a table and a chart, and *Use this pair* to decode with the chosen one."""

from __future__ import annotations

import numpy as np

from kgn_viz.app import text
from kgn_viz.app.callbacks import Callbacks
from kgn_viz.app.panels import AblationTab
from kgn_viz.app.render import Renderer
from kgn_viz.app.state import AppState


class AblationControl:
    """``rows`` holds the last run's AblationRows (skipped pairs included)."""

    def __init__(self, state: AppState, tab: AblationTab, callbacks: Callbacks, renderer: Renderer) -> None:
        self.state, self.tab, self.callbacks, self.renderer = state, tab, callbacks, renderer
        self.rows: list = []
        self._pairs: dict[str, tuple[str, str]] = {}  # dropdown label -> (keypoint type, solver)

    def bind(self) -> None:
        self.tab.ablate_run.on_click(self.callbacks.locked(lambda _e: self.run()))
        self.tab.ablate_apply.on_click(self.callbacks.locked(lambda _e: self.apply()))

    def run(self) -> list:
        """Every valid keypoint type x solver pair on the current frame's cached outputs (under the lock)."""
        from kgn_viz.ablation import ablate_frame, plot_rows  # lazy: matplotlib + rerun (~4 s), only for this tab

        s, tab = self.state, self.tab
        if s.raw is None or s.frame is None:
            raise ValueError("no frame with network outputs loaded")
        rows = ablate_frame(s.raw, s.frame, s.params)
        tab.ablate_table.content = text.ablation_markdown(rows, s.frame.gt is not None)
        run = [r for r in rows if r.skipped is None]
        tab.ablate_chart.image = plot_rows(rows)
        self._pairs = {text.pair_label(r): r.pair for r in run}
        best_first = sorted(run, key=lambda r: -np.nan_to_num(r.gsr_avg, nan=-1.0))
        tab.ablate_pair.options = tuple(text.pair_label(r) for r in best_first)
        self.rows = rows
        return rows

    def apply(self) -> None:
        """*Use this pair*: decode with the dropdown's keypoint type and solver."""
        pair = self._pairs.get(self.tab.ablate_pair.value)
        if pair is None:
            raise ValueError("run the ablation first, then pick a pair")
        self.state.set_params(keypoint_type=pair[0], solver=pair[1])
        self.renderer.render(decode=True)
