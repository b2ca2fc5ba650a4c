"""The Model choice in real headless Chromium: switch from the shipped model to an original-format
(v2) checkpoint on a real KGN demo frame, then draw both models' grasps with a metrics row each."""

from __future__ import annotations

import pytest

from devkit.browser import launch_chromium
from devkit.original_seeded import write_seeded_checkpoint
from kgn_viz.app.model_control import FLOAT_LABEL
from kgn_viz.settings import REPO_ROOT, free_port
from test_app_browser import ARTIFACTS, choose, close_webgl_notice, dropdown_options, sync_api, wait_until

FRAME = REPO_ROOT / "assets" / "kgn_demo" / "color_img_0.png"  # with depth_raw_0.npy beside it

# Nodes under a layer's prefix in the browser's scene tree (any gripper style draws some).
NODES_JS = """(prefix) => {
  if (!window.__viserSceneTree) return -1;
  return Object.keys(window.__viserSceneTree.getState()).filter(k => k.startsWith(prefix)).length;
}"""


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    from kgn_viz.app.server import KgnApp

    d = tmp_path_factory.mktemp("models")
    write_seeded_checkpoint("v2", d / "kgnv2_seeded.pth")
    mp = pytest.MonkeyPatch()
    mp.setenv("KGN_VIZ_MODELS", str(d))
    mp.setenv("KGN_VIZ_CACHE", str(tmp_path_factory.mktemp("onnx_cache")))
    a = KgnApp(port=free_port(), rrd="off", verbose=False, scene=str(FRAME))
    a.start(background=True)
    assert a.ready.wait(180), "the app never drew its first grasps"
    yield a
    a.stop()
    mp.undo()


def test_switch_to_an_original_checkpoint_and_compare(app):
    panel, state = app.panels.model, app.state
    assert not state.frame.gt  # a real frame: no labels
    with sync_api.sync_playwright() as p:
        b = launch_chromium(p)
        page = b.new_page(viewport={"width": 1500, "height": 950})
        page.goto(app.url)
        page.wait_for_function(f"() => ({NODES_JS})('/scene/pred/') > 0", timeout=60_000)
        close_webgl_notice(page)
        assert dropdown_options(page, panel.model) == ["shipped (kgn.pt)", FLOAT_LABEL, "kgnv2_seeded.pth"]
        shipped_forwards = state.stats.n_forward

        choose(page, panel.model, "kgnv2_seeded.pth")
        wait_until(lambda: state.raw is not None and state.raw.original is not None and state.stats.n_forward
                   == shipped_forwards + 1, 180, "(the original network ran on the frame)")
        cap = int(app.panels.display.draw_max.value)
        wait_until(lambda: app.drawn_counts()["pred"] == min(len(state.grasps), cap) > 0, 30, "its grasps drawn")
        assert state.params.topk == 100 and state.params.threshold == 0.3  # the original's decode
        page.get_by_text("original KGN v2").first.wait_for(timeout=20_000)  # the model note
        # The dropdowns' new options can reach the browser after the model note: wait for them too
        wait_until(lambda: dropdown_options(page, app.panels.kgn.kpt_type) == ["box"], 20, "box-only keypoint types")
        wait_until(lambda: "IPPE_SQUARE" not in dropdown_options(page, app.panels.kgn.solver), 20, "the solvers offered")

        choose(page, panel.compare, "shipped (kgn.pt)")
        wait_until(lambda: state.comparison is not None and state.comparison.grasps is not None, 120,
                   "the second model ran")
        n_cmp = min(len(state.comparison.grasps), cap)
        assert n_cmp > 0
        wait_until(lambda: app.drawn_counts()["compare"] == n_cmp, 30, "the second model's grasps drawn")
        page.wait_for_function(f"() => ({NODES_JS})('/scene/compare/') > 0", timeout=30_000)
        page.get_by_text("Metrics", exact=True).first.click()
        page.get_by_text("Models on this frame").first.wait_for(timeout=20_000)
        table = page.locator("table", has_text="on object").first.inner_text()
        assert "kgnv2_seeded.pth" in table and "shipped (kgn.pt)" in table
        # the grasp-layer table scores the second model by the same rules (the real-frame judge)
        layers_md = app.panels.metrics_tab.layers.content
        assert "| shipped (kgn.pt) | " in layers_md and "coll-free" in layers_md
        app.pick(0)  # a grasp of the shown model: its nearest grasp in the second model's layer
        assert "shipped (kgn.pt)" in app.panels.selection_tab.layers.content
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "app_two_models.png"))

        # hiding the second model's layer hides it; the shown model's grasps stay
        page.get_by_text("Second model's grippers").first.click()
        wait_until(lambda: not app.layers.compare.visible, 20, "layer hidden")
        assert app.drawn_counts()["pred"] == min(len(state.grasps), cap)

        # the shipped weights (int8) against themselves in float32: what int8 changes on this frame
        choose(page, panel.model, "shipped (kgn.pt)")
        wait_until(lambda: state.raw is not None and state.raw.original is None, 120, "(the shipped network is back)")
        page.get_by_text("runtime onnx-int8").first.wait_for(timeout=20_000)
        choose(page, panel.compare, FLOAT_LABEL)
        wait_until(lambda: state.comparison is not None and state.comparison.grasps is not None
                   and state.comparison.model.label == FLOAT_LABEL, 120, "the float32 run")
        assert state.comparison.model.predictor.runtime == "onnx"
        n_int8, n_float = len(state.grasps), len(state.comparison.grasps)
        assert n_float > 0 and abs(n_int8 - n_float) <= 0.2 * n_float  # nearly the same grasps
        page.get_by_text("Metrics", exact=True).first.click()
        wait_until(lambda: FLOAT_LABEL in page.locator("table", has_text="on object").first.inner_text(), 30,
                   "the float32 row in Models on this frame")
        b.close()
