"""Drawing the state: the 3D layers, the 2D images (cv2 keypoints and heatmap), the panels' text
and the status line. Everything here runs under the state lock and only reads the state."""

from __future__ import annotations

import time

import cv2
import numpy as np

from kgn_viz.evaluate.reference import reference_grasps
from kgn_viz.keypoints import project_keypoints
from kgn_viz.limits import Limits
from kgn_viz.style import COMPARE_COLOR, GT_COLOR, REF_COLOR, grasp_colors, gt_colors
from kgn_viz.app import text
from kgn_viz.app.colors import legend_markdown, style_legend
from kgn_viz.app.callbacks import Callbacks
from kgn_viz.app.images import draw_keypoints, draw_selected, heatmap_channel, heatmap_overlay
from kgn_viz.app.panels import Panels, peak_label, shown_preset
from kgn_viz.app.text import model_note
from kgn_viz.app.recording_control import RecordingControl
from kgn_viz.app.scene_layers import SceneLayers
from kgn_viz.app.state import AppState, solver_note


class Renderer:
    """Draws ``state`` into the scene layers and panels; ``draw_ms`` is the last full draw's time."""

    def __init__(self, server, state: AppState, panels: Panels, layers: SceneLayers, callbacks: Callbacks,
                 recording: RecordingControl, limits: Limits) -> None:
        self.server, self.state, self.panels, self.layers = server, state, panels, layers
        self.callbacks, self.recording, self.limits = callbacks, recording, limits
        self.draw_ms = 0.0
        self._gt_key: tuple | None = None  # what the ground-truth layer was drawn for
        self._heatmap_key: tuple | None = None  # (frame, channel) of the cached heatmap blend
        self._heatmap_base: np.ndarray | None = None
        self.grasp_layers = None  # app/grasp_layers.GraspLayersControl: drawn after each render, told of selections
        self.hooks: list = []  # drawn after every selection draw (app.gripper_panel: base axes, TCP)

    # ------------------------------------------------------------------ status
    def set_status(self, message: str) -> None:
        self.panels.status.content = f"**KGN viewer** &mdash; {message}"

    def draw_status(self) -> None:
        s = self.state
        src = s.source_label or "no scene"
        extra = f"<br>{s.network_note}" if s.network_note else ""
        if s.uses_labels and s.frame is not None and s.frame.gt is None:
            extra += "<br>the oracle needs ground truth, which this frame does not have"
        drawn = self.layers.pred.n_drawn
        capped = f" ({drawn} best drawn)" if drawn < len(s.grasps) else ""
        self.set_status(f"{src}: **{len(s.grasps)}** grasps shown{capped}{extra}")

    # ------------------------------------------------------------------ everything
    def render(self, frame: bool = False, decode: bool = True) -> None:
        """Draw everything that depends on the state: ``frame`` after a new frame, ``decode``
        after a re-decode (which is then also recorded, when recording)."""
        if self.state.frame is None:
            return
        t0 = time.perf_counter()
        if frame:
            self._gt_key = self._heatmap_key = None
        with self.server.atomic():
            if frame:
                self.layers.set_frame(self.state.frame, max_points=self.limits.browser_points)
                self.panels.source.source_info.content = text.source_info_markdown(self.state.frame,
                                                                                   self.state.source_label)
                self.draw_reference()
            if decode:
                self.draw_grasps()
                self.layers.set_plane(self.state.grasps.plane, self.layers.cloud_center)
                self.draw_panels_text()
                self.draw_images()
                self.draw_selection(images=False)
            self.draw_visibility()
            self.draw_status()
            if self.grasp_layers is not None:
                self.grasp_layers.on_render()
        self.draw_ms = (time.perf_counter() - t0) * 1e3
        self.panels.kgn.timing.content = text.timing_markdown(self.state, self.draw_ms)
        if decode and not frame:
            self.recording.log_decode()

    # ------------------------------------------------------------------ 3D
    def pred_colors(self) -> np.ndarray:
        s, g = self.state, self.state.grasps
        matched = s.metrics.pred_matched if s.metrics is not None else None
        return grasp_colors(self.panels.display.color_by.value, g.scores, g.classes, matched, lo=s.params.threshold,
                            outcomes=s.shown_outcomes(), success=g.success)

    def gt_subset(self) -> np.ndarray:
        """Indices of the ground-truth grasps drawn (evenly spread, at most the Display panel's cap)."""
        gt = self.state.frame.gt
        if gt is None:
            return np.zeros(0, int)
        n, cap = len(gt), int(self.panels.display.gt_max.value)
        if n <= cap:
            return np.arange(n)
        return np.unique(np.linspace(0, n - 1, cap).round().astype(int))

    def draw_grasps(self) -> None:
        s, display = self.state, self.panels.display
        style = display.style.value
        g = s.grasps
        n = int(display.draw_max.value)  # the best n by the ranking (the decode's order); metrics see all
        self.layers.pred.update(g.poses[:n], g.widths[:n], self.pred_colors()[:n], style)
        gt = s.frame.gt
        mode = display.color_by.value
        key = (s.frame_index, style, int(display.gt_max.value), mode, s.tolerance_index if mode == "match" else None,
               s.decode_step if mode == "match" else None, self.layers.gt.model)
        self.draw_comparison(style)
        if gt is not None and key != self._gt_key:
            idx = self.gt_subset()
            covered = np.asarray(s.metrics.gt_matched, bool)[idx] if mode == "match" and s.metrics is not None else None
            self.layers.gt.update(gt.poses[idx], gt.widths[idx], gt_colors(covered, len(idx)), style)
            self._gt_key = key
        elif gt is None:
            self.layers.gt.clear()

    def draw_comparison(self, style: str) -> None:
        """The second model's grasps (Model panel: Compare with), in their own colour."""
        c = self.state.comparison
        if c is None or c.grasps is None or not len(c.grasps):
            self.layers.compare.clear()
            return
        n = int(self.panels.display.draw_max.value)  # its best n too (the decode's order)
        g = c.grasps
        self.layers.compare.update(g.poses[:n], g.widths[:n], np.tile(COMPARE_COLOR, (len(g.poses[:n]), 1)), style)

    def draw_reference(self) -> None:
        ref = reference_grasps(self.state.frame)
        if ref is None or not len(ref):
            self.layers.ref.clear()
            return
        style = self.panels.display.style.value
        # Draw at most N applies here too: the best stored predictions by their score
        best = np.argsort(-np.nan_to_num(np.asarray(ref.scores, np.float64), nan=-np.inf), kind="stable")
        best = best[: int(self.panels.display.draw_max.value)]
        self.layers.ref.update(ref.poses[best], ref.widths[best], np.tile(REF_COLOR, (len(best), 1)), style)

    def draw_visibility(self) -> None:
        display, layers = self.panels.display, self.layers
        if layers.cloud is not None:
            layers.cloud.visible = bool(display.show_cloud.value)
        if layers.frustum is not None:
            layers.frustum.visible = bool(display.show_camera.value)
        layers.pred.visible = bool(display.show_pred.value)
        layers.gt.visible = bool(display.show_gt.value)
        layers.ref.visible = bool(display.show_ref.value)
        layers.compare.visible = bool(self.panels.model.show_compare.value)
        if layers.plane is not None:
            layers.plane.visible = bool(display.show_plane.value) and self.state.grasps.plane is not None

    # ------------------------------------------------------------------ panels
    def draw_panels_text(self) -> None:
        """The KGN widgets set to the state's parameters (the solver list to the keypoint set's), the
        legend and the metrics."""
        s, kgn, display = self.state, self.panels.kgn, self.panels.display
        p = s.params
        ok = s.usable_solvers()
        kpts = s.serves()[0]
        with self.callbacks.programmatic():
            if tuple(kgn.solver.options) != tuple(ok):
                kgn.solver.options = ok
            if tuple(kgn.kpt_type.options) != tuple(kpts):
                kgn.kpt_type.options = kpts
            kgn.solver.value = p.solver
            kgn.kpt_type.value = p.keypoint_type
            kgn.depth_refine.value = p.depth_refine
            kgn.workspace.value = p.workspace
            kgn.collision.value = p.collision
            kgn.peaks.value = peak_label(p.nms_kernel)
            for slider, handle in kgn.sliders():  # another model's decode (Model panel) moves them
                if handle.value != slider.shown(p):
                    handle.value = slider.shown(p)
            kgn.orientation.value = p.orientation_check
            kgn.rank.value = p.rank
            kgn.success_model.value = p.success_model
        self.draw_preset()
        kgn.solver_note.content = model_note(s) or solver_note(p.keypoint_type)
        has_gt = s.frame.gt is not None
        display.legend.content = legend_markdown(display.color_by.value, has_gt, p.threshold, s.tolerance) + style_legend(
            display.style.value)
        self.panels.metrics_tab.metrics.content = text.metrics_markdown(s)

    def draw_preset(self) -> None:
        """The Decode preset dropdown set to the preset the state's decode equals (custom: a slider moved off)."""
        with self.callbacks.programmatic():
            self.panels.kgn.preset.value = shown_preset(self.state.params, self.state.preset_base())

    # ------------------------------------------------------------------ 2D (cv2)
    def draw_images(self) -> None:
        s, images = self.state, self.panels.images_tab
        f = s.frame
        img = f.rgb.copy()
        kpt_type = s.params.keypoint_type
        if images.show_gt_kpts.value and f.gt is not None and len(f.gt):
            idx = self.gt_subset()
            gt_kpts = project_keypoints(f.gt.poses[idx], f.K, kpt_type)
            draw_keypoints(img, gt_kpts, kpt_type, tuple(int(v) for v in GT_COLOR), thickness=1, dots=False)
        g = s.grasps
        pred_colors = self.pred_colors()
        if len(g):
            draw_keypoints(img, g.keypoints, kpt_type, pred_colors, thickness=1, dots=len(g) <= 120)
        if s.selected is not None:
            draw_selected(img, s.selected.keypoints, s.selected.center, kpt_type)
        images.keypoint_image.image = img
        # Heatmap: the blend only changes with the frame or the chosen channel.
        channel = heatmap_channel(images.heatmap_choice.value)
        if s.raw is not None:
            key = (s.frame_index, channel)
            if key != self._heatmap_key:
                self._heatmap_base = heatmap_overlay(f.rgb, s.raw.hm, channel)
                self._heatmap_key = key
            heatmap = self._heatmap_base.copy()
            for (u, v), c in zip(g.centers, pred_colors):
                if np.isfinite(u) and np.isfinite(v):
                    cv2.drawMarker(heatmap, (int(u), int(v)), tuple(int(x) for x in c), cv2.MARKER_CROSS, 8, 1)
            images.heatmap_image.image = heatmap

    def draw_selection(self, images: bool = True) -> None:
        s, tab = self.state, self.panels.selection_tab
        sel = s.selected
        if sel is None:
            tab.details.content = text.NO_SELECTION
            self.layers.set_selected(None)
        else:
            tab.details.content = text.selection_markdown(sel, len(s.grasps), s.tolerance)
            self.layers.set_selected(sel.pose, sel.width, self.panels.display.style.value, self.layers.pred.model)
        if self.grasp_layers is not None:
            self.grasp_layers.draw_selection_note()
        for hook in self.hooks:
            hook()
        if images:
            self.draw_images()
