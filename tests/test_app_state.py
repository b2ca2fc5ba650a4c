"""App state logic without a browser: AppState directly, then KgnApp on a real ViserServer
where assigning a handle's value fires its callback (as a browser edit would)."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from kgn_viz.settings import free_port
from kgn_viz.commands.options import DEFAULTS
from kgn_viz.types import DEFAULT_PRESET, DecodeParams
from _app_fixtures import synthetic_frame, synthetic_sources
from kgn_viz.app.colors import legend_markdown
from kgn_viz.style import grasp_colors, score_colors
from kgn_viz.app.images import draw_keypoints, heatmap_channel, heatmap_overlay, HEATMAP_CHOICES
from kgn_viz.app.models import labels_forward
from kgn_viz.app.sources import GeneratorSpec, parse_scene_arg
from kgn_viz.app.state import AppState
from kgn_viz.app.slim_grippers import DRAW_MAX
from kgn_viz.decode.pnp import SolverError
from kgn_viz.types import FrameError


def counting(forward):
    calls = []

    def f(frame):
        calls.append(frame.name)
        return forward(frame)

    f.calls = calls
    return f


@pytest.fixture()
def state():
    st = AppState(forward=counting(labels_forward), params=DecodeParams())  # coverage: every oracle grasp comes back
    st.set_frame(synthetic_frame(40, seed=1), "synthetic")
    return st


# ---------------------------------------------------------------- AppState
def test_network_runs_once_per_frame_and_decode_changes_redecode(state):
    assert state.stats.n_forward == 1 and state.stats.n_decode == 1
    n0 = len(state.grasps)
    assert n0 > 30  # oracle: nearly every GT grasp comes back
    state.set_params(topk=5)
    assert len(state.grasps) == 5
    state.set_params(threshold=0.5, keypoint_type="tail", solver="SQPNP", orientation_check=False,
                     depth_refine=True, rank="reproj")
    state.set_params(topk=5)  # unchanged value: no re-decode
    assert state.stats.n_forward == 1
    assert state.stats.n_decode == 3
    assert len(state.forward.calls) == 1


def test_oracle_grasps_match_ground_truth_exactly(state):
    m = state.metrics
    assert m is not None and m.gsr == pytest.approx(1.0)
    assert m.osr == pytest.approx(1.0)
    sel = state.select(0)
    assert sel.matched and sel.t_err < 1e-6 and sel.r_err_deg < 1e-3
    g = state.frame.gt.poses[sel.nearest_gt]
    twin = g @ np.diag([1.0, -1.0, -1.0, 1.0])
    assert np.allclose(sel.pose, g, atol=1e-6) or np.allclose(sel.pose, twin, atol=1e-6)


def test_learned_refinement_refused_without_a_dz_head(state):
    state.set_params(depth_refine="learned")  # the oracle's outputs carry dz from the depth image
    assert state.params.depth_refine == "learned" and len(state.grasps) > 0
    state.set_params(depth_refine="off")
    state.raw.dz = None  # as from a checkpoint trained before the dz head
    with pytest.raises(ValueError, match="dz head"):
        state.set_params(depth_refine="learned")
    assert state.params.depth_refine == "off" and len(state.grasps) > 0  # nothing lost


def test_tetra_switches_away_from_ippe_with_reason(state):
    assert state.params.solver == "IPPE"
    notes = state.set_params(keypoint_type="tetra")
    assert state.params.solver != "IPPE"
    assert notes and "IPPE" in notes[0] and "tetra" in notes[0] and "coplanar" in notes[0]
    assert len(state.grasps) > 0
    with pytest.raises(SolverError):
        state.set_params(solver="IPPE")
    assert state.params.solver != "IPPE"  # a refused change leaves the state as it was


def test_tolerance_change_recomputes_metrics_only(state):
    n_dec, n_met = state.stats.n_decode, state.stats.n_metrics
    state.set_tolerance(2)
    assert state.tolerance == (0.03, 45.0)
    assert state.stats.n_decode == n_dec and state.stats.n_metrics == n_met + 1
    with pytest.raises(ValueError):
        state.set_tolerance(7)


def test_redecode_clears_selection_and_frame_without_gt(state):
    state.select(3)
    assert state.selected is not None and state.selected.index == 3
    state.set_params(topk=10)
    assert state.selected is None
    state.set_frame(synthetic_frame(with_gt=False, seed=2), "no gt")
    assert state.metrics is None and len(state.grasps) == 0
    assert state.select(0) is None


def test_no_model_shows_nothing_but_keeps_frame():
    st = AppState(forward=None)
    st.set_frame(synthetic_frame(10), "x")
    assert st.model_error and len(st.grasps) == 0 and st.metrics is not None
    with pytest.raises(FrameError):
        st.set_frame("not a frame")


def test_state_owns_prediction_source_and_trial_outcomes(state):
    from kgn_viz.app.state import LABELS, NETWORK

    assert state.prediction_source == NETWORK and not state.uses_labels
    state.set_prediction_source(LABELS)
    assert state.uses_labels and state.forward is labels_forward
    state.set_prediction_source(NETWORK)
    assert state.forward is state.network
    with pytest.raises(ValueError):
        state.set_prediction_source("a crystal ball")
    assert state.shown_outcomes() is None
    outcomes = ["success"] * len(state.grasps)
    state.set_trial_outcomes(outcomes)
    assert state.shown_outcomes() == outcomes
    state.set_params(topk=3)  # a re-decode: the outcomes were for other grasps
    assert state.shown_outcomes() is None


def test_decode_sliders_clamp_to_decode_params_bounds():
    """The KGN sliders' clamp ranges are DecodeParams' own bounds; their drag ranges lie inside."""
    from kgn_viz.app.panels import DECODE_SLIDERS
    from kgn_viz.types import DECODE_BOUNDS, ParamError

    for sl in DECODE_SLIDERS:
        b = DECODE_BOUNDS[sl.field]
        assert sl.bounds == (b.lo * sl.scale, b.hi * sl.scale)
        assert b.lo * sl.scale <= sl.lo < sl.hi <= b.hi * sl.scale, sl
        assert DecodeParams(**{sl.field: sl.value(sl.bounds[0])})  # the clamped ends are valid values
        if b.hi != float("inf"):
            assert DecodeParams(**{sl.field: sl.value(sl.bounds[1])})
            with pytest.raises(ParamError):
                DecodeParams(**{sl.field: b.hi * 2 + 1})


# ---------------------------------------------------------------- pure helpers
def test_colours_and_legend():
    c = score_colors(np.array([0.0, 0.5, 1.0]))
    assert c.shape == (3, 3) and c.dtype == np.uint8 and not np.array_equal(c[0], c[2])
    m = grasp_colors("match", [0.9, 0.8], [0, 1], matched=np.array([True, False]))
    assert tuple(m[0]) != tuple(m[1])
    assert grasp_colors("class", [0.9, 0.8], [2, 2]).tolist()[0] == grasp_colors("class", [0.1], [2]).tolist()[0]
    with pytest.raises(ValueError):
        grasp_colors("rainbow", [1.0], [0])
    assert "matched" in legend_markdown("match", True, 0.3, (0.01, 20.0))
    assert "no ground truth" in legend_markdown("match", False, 0.3, (0.01, 20.0))


def test_keypoint_drawing_and_heatmap():
    img = np.zeros((60, 80, 3), np.uint8)
    k = np.array([[[10.0, 10.0], [50.0, 10.0], [10.0, 40.0], [50.0, 40.0]]])
    draw_keypoints(img, k, "box", (255, 255, 255), dots=False)
    assert img[10, 30].sum() > 0 and img[40, 30].sum() > 0  # rectangle edges p1-p2 and p3-p4
    assert img[25, 30].sum() == 0  # no diagonal / fill
    draw_keypoints(img, np.full((1, 4, 2), np.nan), "tetra", (255, 0, 0))  # NaN rows skipped
    hm = np.zeros((9, 15, 20), np.float32)
    hm[3, 7, 10] = 1.0
    out = heatmap_overlay(img, hm, None)
    assert out.shape == img.shape
    assert heatmap_channel(HEATMAP_CHOICES[0]) is None and heatmap_channel(HEATMAP_CHOICES[4]) == 3
    with pytest.raises(ValueError):
        heatmap_overlay(img, hm, 9)


@pytest.mark.parametrize("style", ["light", "mesh"])
def test_gripper_parts_rebuild_the_model_at_any_width(style):
    """Batched parts (slid fingers, stretched crossbar) give exactly kgn_viz.gripper's mesh."""
    from kgn_viz.app.scene_layers import _mesh_for, _part_transforms, gripper_parts
    from kgn_viz.conventions import quat_wxyz_to_matrix

    def nearest(a, b):  # distance from each point of a to its nearest point of b (chunked numpy)
        return np.concatenate([np.sqrt(((a[i:i + 256, None] - b[None]) ** 2).sum(-1)).min(1)
                               for i in range(0, len(a), 256)])

    pose = np.eye(4)
    pose[:3, :3] = quat_wxyz_to_matrix(np.array([0.8, 0.2, -0.3, 0.45]))
    pose[:3, 3] = (0.1, -0.05, 0.7)
    for w in (0.0, 0.037, 0.12):
        pts = []
        for part in gripper_parts(style):
            q, t, sc = _part_transforms(part, pose[None], np.array([w]))
            R = quat_wxyz_to_matrix(q[0].astype(np.float64))
            pts.append((part.vertices * sc[0]) @ R.T + t[0])
        ours = np.concatenate(pts)
        ref = np.asarray(_mesh_for(style, w).vertices) @ pose[:3, :3].T + pose[:3, 3]
        assert len(ours) == len(ref)
        d1, d2 = nearest(ours, ref), nearest(ref, ours)
        assert max(d1.max(), d2.max()) < 1e-5, (style, w, d1.max(), d2.max())


def test_parse_scene_arg(tmp_path):
    assert parse_scene_arg(None) == GeneratorSpec()
    assert parse_scene_arg("multi:7:3") == GeneratorSpec("multi", 7, 3)
    with pytest.raises(FrameError, match="view"):
        parse_scene_arg("single:1:9")
    with pytest.raises(FrameError, match="no such file"):
        parse_scene_arg(str(tmp_path / "missing.npz"))


# ---------------------------------------------------------------- KgnApp on a real ViserServer
@pytest.fixture(scope="module")
def app():
    from kgn_viz.app.server import KgnApp

    a = KgnApp(port=free_port(), forward=counting(labels_forward), sources=synthetic_sources(), rrd="off",
               verbose=False).start(background=False)
    a.panels.display.draw_max.value = 300  # every shown grasp drawn; the cap's own test sets it lower
    yield a
    a.stop()


def test_app_starts_with_grasps_drawn(app):
    assert app.ready.is_set()
    assert app.state.frame is not None and len(app.state.grasps) > 0
    assert app.drawn_counts()["pred"] == len(app.state.grasps)
    assert "grasps shown" in app.panels.status.content


def test_topk_slider_fires_callback_and_redraws(app):
    n_fwd = app.state.stats.n_forward
    try:
        app.panels.kgn.preset.value = "coverage"  # the decode that keeps all of its top-k here (hold drops some)
        assert app.state.params == DecodeParams()
        app.panels.kgn.topk.value = 7
        assert app.state.params.topk == 7
        assert app.drawn_counts()["pred"] == 7
        slim = app.layers.pred.slim  # the default style: 4 segments and one click dot per grasp
        assert len(slim.knobs.batched_positions) == 7 and len(slim.lines.points) == 7 * 4
        app.panels.display.style.value = "light"
        assert {len(h.batched_positions) for h in app.layers.pred.handles.values()} == {7}  # every part
        app.panels.display.style.value = "slim"
        app.panels.kgn.topk.value = 100
        assert app.drawn_counts()["pred"] == len(app.state.grasps) > 7
        assert app.state.stats.n_forward == n_fwd  # decode changes never re-run the network
    finally:
        app.panels.kgn.preset.value = DEFAULT_PRESET  # the module's app starts every test at the default


def test_peak_suppression_and_reprojection_cap_controls(app):
    """The KGN panel's coverage controls re-decode the cached outputs (no new forward)."""
    from kgn_viz.app.panels import peak_label

    K, n_fwd = app.panels.kgn, app.state.stats.n_forward
    start = (app.state.params.nms_kernel, app.state.params.max_reproj)
    try:
        K.peaks.value = peak_label(5)
        assert app.state.params.nms_kernel == 5
        n5 = len(app.state.grasps)
        K.peaks.value = peak_label(1)
        assert app.state.params.nms_kernel == 1 and len(app.state.grasps) >= n5
        K.max_reproj.value = 0.5  # oracle keypoints are exact: nothing is dropped
        assert app.state.params.max_reproj == 0.5 and app.drawn_counts()["pred"] == len(app.state.grasps)
        K.max_reproj.value = -3.0  # typed out of range: clamped, not refused
        assert app.state.params.max_reproj == 0.0 == K.max_reproj.value
        assert app.state.stats.n_forward == n_fwd
    finally:
        K.peaks.value = peak_label(start[0])
        K.max_reproj.value = start[1]
    assert (app.state.params.nms_kernel, app.state.params.max_reproj) == start


def test_collision_check_controls(app):
    """Collision check toggle and margin re-decode the cached outputs; Metrics lists what it removed."""
    K, n_fwd = app.panels.kgn, app.state.stats.n_forward
    start = (app.state.params.collision, app.state.params.collision_margin)
    assert start == (True, DEFAULTS.collision_margin) and K.collision_margin.value == DEFAULTS.collision_margin * 1e3  # mm
    try:
        assert "collision: removed, into the table" in app.panels.metrics_tab.metrics.content
        n_on = len(app.state.grasps)
        K.collision.value = False
        assert not app.state.params.collision and len(app.state.grasps) >= n_on
        assert "collision:" not in app.panels.metrics_tab.metrics.content
        K.collision.value = True
        K.collision_margin.value = 8.0
        assert app.state.params.collision_margin == 0.008
        K.collision_margin.value = -2.0  # negative: a clearance the hand must keep from the surface
        assert app.state.params.collision_margin == -0.002
        K.collision_margin.value = -30.0  # typed out of range: clamped to the field's bounds, not refused
        assert app.state.params.collision_margin == -0.02 and K.collision_margin.value == -20.0
        assert app.state.stats.n_forward == n_fwd
    finally:
        K.collision.value = start[0]
        K.collision_margin.value = start[1] * 1e3
    assert (app.state.params.collision, app.state.params.collision_margin) == start


def test_keypoint_type_restricts_solver_dropdown(app):
    panels = app.panels
    panels.kgn.kpt_type.value = "tetra"
    assert "IPPE" not in panels.kgn.solver.options and "IPPE_SQUARE" not in panels.kgn.solver.options
    assert panels.kgn.solver.value in panels.kgn.solver.options and app.state.params.solver == panels.kgn.solver.value
    assert "IPPE" in panels.kgn.solver_note.content and "coplanar" in panels.kgn.solver_note.content
    panels.kgn.solver.value = "EPNP"
    assert app.state.params.solver == "EPNP"
    panels.kgn.kpt_type.value = "box"
    assert "IPPE" in panels.kgn.solver.options and app.state.params.solver == "EPNP"  # still valid: kept
    panels.kgn.solver.value = "IPPE"
    assert app.state.params.solver == "IPPE"


def test_display_controls(app):
    panels = app.panels
    panels.display.color_by.value = "match"
    assert "matched" in panels.display.legend.content
    panels.display.show_gt.value = True
    assert app.layers.gt.visible and app.drawn_counts()["gt"] == len(app.state.frame.gt)
    panels.display.gt_max.value = 0
    assert app.drawn_counts()["gt"] == 0
    panels.display.gt_max.value = 300
    panels.display.style.value = "mesh"
    assert app.layers.pred.style == "mesh" and "left" in app.layers.pred.handles
    panels.display.style.value = "light"
    panels.display.show_pred.value = False
    assert not app.layers.pred.visible
    panels.display.show_pred.value = True
    panels.display.color_by.value = "score"


def test_metrics_panel_and_tolerance(app):
    panels = app.panels
    assert "GSR" in panels.metrics_tab.metrics.content and "100.0%" in panels.metrics_tab.metrics.content
    assert "above threshold" in panels.metrics_tab.metrics.content and "valid PnP" in panels.metrics_tab.metrics.content
    m = app.state.metrics  # the GCR note: labelled grasps vs predictions per object, from this view's counts
    assert f"Here {m.n_gt / m.n_objects:.0f} labelled grasps per object against {m.n_pred / m.n_objects:.0f} predictions" \
        in panels.metrics_tab.metrics.content
    panels.metrics_tab.tolerance.value = panels.metrics_tab.tolerance.options[2]
    assert app.state.tolerance == (0.03, 45.0) and "3 cm / 45 deg" in panels.metrics_tab.metrics.content
    panels.metrics_tab.tolerance.value = panels.metrics_tab.tolerance.options[0]


def test_pick_shows_details_and_highlights(app):
    before = app.panels.images_tab.keypoint_image.image.copy() if hasattr(app.panels.images_tab.keypoint_image, "image") else None
    app.pick(0)
    d = app.panels.selection_tab.details.content
    assert "Grasp #0" in d and "nearest GT" in d and "matched" in d and "reprojection error" in d
    assert app.layers.selected is not None and app.layers.selected.visible
    if before is not None:
        assert not np.array_equal(before, app.panels.images_tab.keypoint_image.image)
    app.panels.selection_tab.clear_selection.value = True  # a button "click" server-side
    assert app.state.selected is None and not app.layers.selected.visible


def test_bad_upload_keeps_scene(app):
    label, frame = app.state.source_label, app.state.frame
    assert app.loader.open_upload("broken.npz", b"this is not a zip file") is False
    assert app.loader.open_upload("empty.npz", b"") is False
    assert app.state.frame is frame and app.state.source_label == label


def test_good_upload_opens(app, tmp_path):
    from kgn_viz.io.npz import save_npz

    p = save_npz(synthetic_frame(12, seed=5), tmp_path / "up.npz")
    assert app.loader.open_upload("up.npz", p.read_bytes()) is True
    assert "up.npz" in app.state.source_label and len(app.state.frame.gt) == 12


def test_generator_controls_load_new_frames(app):
    panels = app.panels
    n_fwd = app.state.stats.n_forward
    panels.source.gen_seed.value = 3
    assert app.state.frame.name == "synthetic30"
    panels.source.gen_view.value = 2
    assert app.state.frame.name == "synthetic32"
    panels.source.new_scene.value = True
    assert panels.source.gen_seed.value == 4 and panels.source.gen_view.value == 0 and app.state.frame.name == "synthetic40"
    assert app.state.stats.n_forward == n_fwd + 3  # one forward per new frame


def test_concurrent_callbacks_stay_consistent(app):
    """Callbacks from several threads (viser's pool) are serialised by the state lock."""
    errors = []

    def worker(values):
        try:
            for v in values:
                app.panels.kgn.topk.value = v
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    ths = [threading.Thread(target=worker, args=(list(range(i + 1, 60, 4)),)) for i in range(4)]
    for t in ths:
        t.start()
    for t in ths:
        t.join()
    assert not errors
    with app.state.lock:
        assert app.drawn_counts()["pred"] == len(app.state.grasps)
        assert app.state.params.topk == app.panels.kgn.topk.value  # the last callback saw the last value


def test_generated_scene_end_to_end():
    """Real pybullet scene -> labels encoded as outputs -> decode -> PnP -> metrics: every grasp matches."""
    from kgn_viz.app.server import KgnApp

    # refinement off: this checks that decode, PnP and metrics are exact on labels (the depth
    # window of learned refinement can shift by a pixel at an object edge)
    a = KgnApp(port=free_port(), forward=labels_forward, scene="multi:0:1", rrd="off", verbose=False,
               params=DecodeParams(depth_refine="off"))
    try:
        a.start(background=False)
        s = a.state
        assert s.frame.meta.get("T_world_cam") is not None and len(s.frame.gt) > 50
        assert len(s.grasps) > 20 and a.drawn_counts()["pred"] == min(len(s.grasps), DRAW_MAX)
        assert s.metrics.gsr == pytest.approx(1.0) and s.metrics.osr == pytest.approx(1.0)
        # the drawing cap draws the best grasps only; the decode and the metrics are unchanged by it
        from kgn_viz.app import text

        before = (len(s.grasps), s.metrics.n_pred, s.metrics.gsr, s.metrics.gcr, text.metrics_markdown(s),
                  s.stats.n_decode, s.stats.n_metrics)
        a.panels.display.draw_max.value = 5
        assert a.drawn_counts()["pred"] == 5 and list(a.layers.pred.index_map) == [0, 1, 2, 3, 4]
        assert "5 best drawn" in a.panels.status.content
        assert (len(s.grasps), s.metrics.n_pred, s.metrics.gsr, s.metrics.gcr, text.metrics_markdown(s),
                s.stats.n_decode, s.stats.n_metrics) == before
        a.panels.display.draw_max.value = 300
        assert a.drawn_counts()["pred"] == len(s.grasps)
        a.panels.source.gen_view.value = 3  # same scene, other camera: cached, no new physics
        assert s.frame.meta["view"] == 3 and s.metrics.gsr == pytest.approx(1.0)
    finally:
        a.stop()


def test_recording_toggle_writes_rrd(app, tmp_path):
    panels = app.panels
    app.recording.rrd = str(tmp_path / "session.rrd")
    try:
        panels.recording.record.value = True
        rec = app.recording.recorder
        assert rec is not None and f"`{rec.path.name}`" in panels.recording.record_path.content
        assert str(rec.path) not in panels.recording.record_path.content  # outside the cwd: its name only
        step0 = rec.step
        panels.kgn.topk.value = 11
        panels.kgn.topk.value = 12
        assert rec.step >= step0 + 2  # one decode step per slider change
        panels.recording.record.value = False  # pauses: the same file goes on when ticked again
        assert app.recording.recorder is rec and rec.paused and "session.rrd" in panels.recording.record_path.content
        panels.kgn.topk.value = 13
        assert rec.step == step0 + 2
        panels.recording.record.value = True
        assert app.recording.recorder is rec and not rec.paused and rec.step > step0 + 2
        assert (tmp_path / "session.rrd").stat().st_size > 10_000
    finally:
        panels.recording.record.value = False
        if app.recording.recorder is not None:
            app.recording.recorder.close()
        app.recording.recorder = None
        app.recording.rrd = "off"


def test_file_dropdown_and_reference_layer(app):
    panels = app.panels
    label = "recordings/default_scene.npz"  # ships with the repository
    assert label in panels.source.file.options
    panels.source.file.value = label
    assert app.state.source_label == label and app.state.frame.gt is not None
    assert app.drawn_counts()["pred"] == len(app.state.grasps) > 0
    panels.source.gen_seed.value = 9  # back to the generator: the file choice resets so it can be picked again
    assert panels.source.file.value != label
    # A frame carrying the KGN demo's stored predictions draws them as the reference layer.
    f = synthetic_frame(10, seed=3)
    f.reference = {"grasp_pose_pred_cam": f.gt.poses[:6], "widths": f.gt.widths[:6]}
    with app.state.lock:
        app.show_frame(f, "with reference")
    assert app.drawn_counts()["ref"] == 6 and "6 reference predictions" in panels.source.source_info.content
    panels.display.draw_max.value = 3  # the drawing cap applies to the reference layer too
    assert app.drawn_counts()["ref"] == 3 and "6 reference predictions" in panels.source.source_info.content
    panels.display.draw_max.value = 300
    assert app.drawn_counts()["ref"] == 6
    panels.display.show_ref.value = False
    assert not app.layers.ref.visible
    panels.display.show_ref.value = True


def test_over_stroke_widths_get_dark_fingers(app):
    from kgn_viz.style import OVER_STROKE

    f = app.state.frame
    poses = np.stack([np.eye(4), np.eye(4)])
    poses[:, 2, 3] = 0.6
    with app.state.lock:
        app.layers.ref.update(poses, np.array([0.05, 0.11]), np.array([[10, 20, 30], [10, 20, 30]]), "light")
        h = app.layers.ref.handles
        from kgn_viz.app.scene_layers import shade_for_3d

        c = shade_for_3d(np.array([10, 20, 30])).tolist()
        assert h["left"].batched_colors[0].tolist() == c
        assert h["left"].batched_colors[1].tolist() == shade_for_3d(OVER_STROKE).tolist()
        assert h["fixed"].batched_colors[1].tolist() == c  # the rest keeps the colour mode
        app.renderer.draw_reference()
    assert f is app.state.frame



def test_ablation_panel_runs_every_pair_and_jumps(app):
    """The Ablation tab: one row per pair (invalid ones named with a reason), cached outputs only,
    and 'Use this pair' applies the chosen keypoint type and solver."""
    from kgn_viz.ablation import grid

    n_fwd = app.state.stats.n_forward
    app.panels.ablation_tab.ablate_run.value = True  # a button "click" server-side
    rows = app.ablation.rows
    assert app.state.stats.n_forward == n_fwd
    assert len({r.pair for r in rows}) == len(rows) == len(grid())
    assert {("tetra", "IPPE"), ("tetra", "ITERATIVE")} <= {r.pair for r in rows if r.skipped}
    valid = [r for r in rows if r.skipped is None]
    assert len(app.panels.ablation_tab.ablate_pair.options) == len(valid)
    assert "box + IPPE" in app.panels.ablation_tab.ablate_table.content and "Skipped" in app.panels.ablation_tab.ablate_table.content
    app.panels.ablation_tab.ablate_pair.value = "tetra + P3P"
    app.panels.ablation_tab.ablate_apply.value = True
    assert (app.state.params.keypoint_type, app.state.params.solver) == ("tetra", "P3P")
    assert app.panels.kgn.kpt_type.value == "tetra" and app.panels.kgn.solver.value == "P3P"


def test_workspace_filter_toggle_and_its_counts_in_metrics():
    """The app's workspace toggle re-decodes; the Metrics tab lists what each rule removed."""
    from kgn_viz.app.text import metrics_markdown

    st = AppState(forward=labels_forward)
    st.set_frame(synthetic_frame(40, seed=3))
    assert st.params.workspace and st.grasps.plane is not None  # the synthetic table at 0.7 m
    c = st.counts()
    assert c["table_plane"] == 1 and all(k in c for k in ("ws_beyond_range", "ws_below_plane", "ws_on_table"))
    md = metrics_markdown(st)
    assert "workspace: table plane | found" in md and "removed, on the table" in md
    n_on = len(st.grasps)
    st.set_params(workspace=False)
    assert st.grasps.plane is None and "table_plane" not in st.counts() and len(st.grasps) >= n_on
    assert "workspace" not in metrics_markdown(st)
