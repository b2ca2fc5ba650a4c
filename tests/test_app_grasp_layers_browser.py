"""Grasp layers from files in real headless Chromium: two uploads on a real development frame, each with its
own colour and Metrics row; hiding one hides its grippers; a refused file changes nothing."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest

from devkit.browser import CHROMIUM, launch_chromium
from kgn_viz.app.scene_layers import shade_for_3d
from kgn_viz.evaluate.compare import nearest_in
from kgn_viz.io.grasp_files import kgn_to_graspnet, write_cgn_npz
from kgn_viz.settings import free_port
from test_app_browser import wait_until

SHARED = Path(__file__).resolve().parents[2] / "shared"
FRAME = SHARED / "data" / "real_dev" / "ucn_1.npz"
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"

if not FRAME.is_file():
    pytest.skip("../shared/data/real_dev not here", allow_module_level=True)
if not os.path.exists(CHROMIUM):
    pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (apt-get install chromium)", pytrace=False)
sync_api = pytest.importorskip("playwright.sync_api")

# Per layer prefix: (instances of its left-finger batched mesh, first instance's colour) in the browser.
LAYER_JS = """(prefix) => {
  if (!window.__viserSceneTree) return [-1, null];
  const st = window.__viserSceneTree.getState();
  for (const [k, v] of Object.entries(st)) {
    if (k.startsWith(prefix) && k.endsWith('/left') && v.message.type === 'BatchedMeshesMessage') {
      const c = new Uint8Array(v.message.props.batched_colors);
      return [v.message.props.batched_positions.byteLength / 12, c.length ? [c[0], c[1], c[2]] : null];
    }
  }
  return [0, null];
}"""
VISIBLE_JS = """(name) => {
  const o = window.__viserMutable.nodeRefFromName[name];
  if (!o) return null;
  let v = true;
  for (let p = o; p; p = p.parent) v = v && p.visible;
  return v;
}"""


@pytest.fixture(scope="module")
def app():
    from kgn_viz.app.server import KgnApp

    a = KgnApp(port=free_port(), rrd="off", verbose=False, scene=str(FRAME))
    a.start(background=True)
    assert a.ready.wait(180), "the app never drew its first grasps"
    a.panels.display.style.value = "light"  # batched meshes, whose instances and colours the page counts
    a.panels.display.draw_max.value = 300  # every grasp drawn
    yield a
    a.stop()


@pytest.fixture(scope="module")
def page(app):
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_api.sync_playwright() as p:
        b = launch_chromium(p)
        pg = b.new_page(viewport={"width": 1500, "height": 950})
        pg.goto(app.url)
        pg.wait_for_function("() => !!window.__viserSceneTree", timeout=60_000)
        yield pg
        b.close()


def _upload(page, app, name: str, data: bytes) -> None:
    up = page.locator(f'[id="file_upload_{app.grasp_layers.upload._impl.uuid}"]')
    up.set_input_files(files=[{"name": name, "mimeType": "application/octet-stream", "buffer": data}])


def test_two_layers_colours_rows_and_hiding(page, app):
    g = app.state.grasps
    assert len(g) > 3, "the network found too few grasps on the frame"
    npy = io.BytesIO()
    np.save(npy, kgn_to_graspnet(g.poses, g.widths, g.scores))  # the network's own grasps, as graspnet-baseline saves
    pushed = g.poses.copy()
    pushed[:, :3, 3] += 0.02 * pushed[:, :3, 0]  # 2 cm further along the approach
    cgn = io.BytesIO()
    write_cgn_npz(cgn, pushed, g.widths, g.scores)

    _upload(page, app, "baseline_copy.npy", npy.getvalue())
    wait_until(lambda: len(app.grasp_layers.layers) == 1, 30, "(first layer)")
    _upload(page, app, "predictions_pushed.npz", cgn.getvalue())
    wait_until(lambda: len(app.grasp_layers.layers) == 2, 30, "(second layer)")
    a, b = app.grasp_layers.layers
    assert (a.name, a.data.format, b.name, b.data.format) == ("baseline_copy", "graspnet-npy", "predictions_pushed",
                                                              "contact-graspnet-npz")
    assert a.color != b.color
    for layer in (a, b):  # every grasp drawn in the browser, in the layer's own colour
        want = [int(c) for c in shade_for_3d(np.array([layer.color]))[0]]
        page.wait_for_function(f"() => {{ const r = ({LAYER_JS})('/scene/layers/{layer.key}/');"
                               f" return r[0] === {len(g)} && JSON.stringify(r[1]) === '{want}'.replace(/ /g, ''); }}",
                               timeout=30_000)

    # one Metrics row per layer (and the network's), the judge's shares in it
    page.get_by_role("tab", name="Metrics").click()
    md = app.panels.metrics_tab.layers.content
    assert "| baseline_copy | " in md and "| predictions_pushed | " in md and "| kgn-viz (shown) | " in md
    page.get_by_text("predictions_pushed").first.wait_for(timeout=20_000)
    page.get_by_text("coll-free").first.wait_for()
    page.wait_for_timeout(1500)
    page.screenshot(path=str(ARTIFACTS / "app_grasp_layers.png"))
    rows = app.grasp_layers.rows()
    assert rows[1].n == rows[0].n == len(g) and rows[1].on_object == rows[0].on_object  # the copy scores as ours
    assert rows[2].collision_free is not None

    # hiding the first layer hides its grippers in the browser; the other stays
    page.locator(f'[id="{a.visible._impl.uuid}"]').click()
    wait_until(lambda: a.visible.value is False, what="(checkbox)")
    page.wait_for_function(f"() => ({VISIBLE_JS})('/scene/layers/{a.key}') === false", timeout=20_000)
    assert page.evaluate(VISIBLE_JS, f"/scene/layers/{b.key}") is True
    page.locator(f'[id="{a.visible._impl.uuid}"]').click()
    page.wait_for_function(f"() => ({VISIBLE_JS})('/scene/layers/{a.key}') === true", timeout=20_000)

    # a network grasp selected: its layer and the nearest grasp in each file layer (the copy: 0 cm away; the pushed
    # layer: its own twin 2 cm on, for a grasp with no other pushed grasp nearer)
    own = [i for i in range(len(g)) if nearest_in(pushed, g.poses[i])[0] == i]
    assert own, "every grasp has another's pushed twin nearer than its own"
    app.pick(own[0])
    note = app.panels.selection_tab.layers.content
    assert "kgn-viz (shown)" in note and "| baseline_copy | #" in note and "| 0.0 cm | 0 deg |" in note
    assert f"| predictions_pushed | #{own[0]} | 2.0 cm" in note


def test_refused_upload_names_the_problem_and_keeps_the_layers(page, app):
    n = len(app.grasp_layers.layers)
    _upload(page, app, "wrong.npy", io.BytesIO(np.save(buf := io.BytesIO(), np.zeros((4, 12))) or buf.getvalue()).getvalue())
    page.get_by_text("Could not add upload wrong.npy").first.wait_for(timeout=20_000)
    page.get_by_text("N x 17", exact=False).first.wait_for()
    assert len(app.grasp_layers.layers) == n and app.state.frame is not None
