"""End to end in real headless Chromium (Debian's /usr/bin/chromium through Playwright).

One app server and one browser are shared by every test in this module (SwiftShader WebGL
is slow). The app starts exactly as `kgn-viz serve` does (default scene, shipped
checkpoint, or the ground-truth labels when no checkpoint exists), minus recording.
Screenshots land in artifacts/ for a human to look at.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from devkit.browser import CHROMIUM, launch_chromium
from kgn_viz.settings import free_port

ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"

if not os.path.exists(CHROMIUM):
    pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (apt-get install chromium)", pytrace=False)

sync_api = pytest.importorskip("playwright.sync_api")

# Grippers drawn in the browser per layer: instances of the layer's left-finger batched mesh (light
# and mesh styles) or of its click dots (the slim style, kgn_viz.app.slim_grippers).
COUNT_JS = """(prefix) => {
  if (!window.__viserSceneTree) return -1;
  const st = window.__viserSceneTree.getState();
  let n = 0;
  for (const [k, v] of Object.entries(st)) {
    if (k.startsWith(prefix) && (k.endsWith('/left') || k.endsWith('/knobs')) && v.message.type === 'BatchedMeshesMessage')
      n += v.message.props.batched_positions.byteLength / 12;
  }
  return n;
}"""


@pytest.fixture(scope="module")
def app():
    from kgn_viz.app.server import KgnApp

    a = KgnApp(port=free_port(), rrd="off", verbose=False)
    t0 = time.perf_counter()
    a.start(background=True)
    assert a.ready.wait(120), "the app never drew its first grasps"
    a.panels.display.draw_max.value = 300  # every shown grasp drawn, so the page's count is the decode's
    print(f"app ready after {time.perf_counter() - t0:.1f} s ({len(a.state.grasps)} grasps)")
    yield a
    a.stop()


@pytest.fixture(scope="module")
def browser():
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_api.sync_playwright() as p:
        b = launch_chromium(p)
        yield b
        b.close()


def open_page(browser, app):
    page = browser.new_page(viewport={"width": 1500, "height": 950})
    page.goto(app.url)
    page.wait_for_function(f"() => ({COUNT_JS})('/scene/pred/') > 0", timeout=60_000)
    close_webgl_notice(page)
    return page


def close_webgl_notice(page) -> None:
    """viser's "software WebGL" notice sits over the canvas and panels: close it so clicks reach them."""
    notice = page.get_by_text("Software WebGL rendering detected")
    try:
        notice.first.wait_for(timeout=5_000)
        notice.first.locator("xpath=ancestor::div[contains(@class,'Notification-root')]").locator("button").first.click()
    except sync_api.TimeoutError:
        pass


@pytest.fixture(scope="module")
def page(browser, app):
    pg = open_page(browser, app)
    yield pg
    pg.close()


def drawn(page, prefix="/scene/pred/") -> int:
    return page.evaluate(COUNT_JS, prefix)


def wait_drawn(page, n: int, prefix="/scene/pred/", timeout=60_000) -> None:
    page.wait_for_function(f"(n) => ({COUNT_JS})('{prefix}') === n", arg=n, timeout=timeout)


def wait_until(cond, timeout=60.0, what: str = "") -> None:
    t = time.time()
    while not cond():
        if time.time() - t > timeout:
            raise AssertionError(f"condition not met in {timeout} s {what}")
        time.sleep(0.05)


def slider_input(page, handle):
    """The number box next to a viser slider (the slider root carries the handle's uuid)."""
    return page.locator(f'[id="{handle._impl.uuid}"]').locator("xpath=../..").locator("input[type=text]").first


def set_slider(page, handle, value) -> None:
    """Type into the slider's number box like a user (select all, type, Enter), until the server has it.

    (Playwright's fill() can be swallowed by Mantine's NumberInput right after the slider
    thumb moved by keyboard; real typing is not, but on a loaded machine a keystroke can still be
    lost, so the typing is repeated, up to three times, until the server's handle holds the value.)"""
    for _ in range(3):
        box = slider_input(page, handle)
        box.click(click_count=3)
        box.press("Control+a")
        box.press_sequentially(str(value))
        box.press("Enter")
        t = time.time()
        while time.time() - t < 15.0:
            if handle.value == value:
                return
            time.sleep(0.05)


def choose(page, handle, option: str) -> None:
    page.locator(f'[id="{handle._impl.uuid}"]').click()
    page.get_by_role("option", name=option, exact=True).click()


def dropdown_options(page, handle) -> list[str]:
    page.locator(f'[id="{handle._impl.uuid}"]').click()
    opts = page.get_by_role("option")
    opts.first.wait_for()
    names = [t.strip() for t in opts.all_inner_texts()]  # one read: the list may re-render meanwhile
    page.keyboard.press("Escape")
    return names


def test_page_shows_default_scene_grasps(page, app):
    n = len(app.state.grasps)
    assert n > 0 and app.drawn_counts()["pred"] == n
    wait_drawn(page, n)
    assert page.get_by_text("grasps shown").count() >= 1
    page.wait_for_timeout(1500)  # let SwiftShader paint
    page.screenshot(path=str(ARTIFACTS / "app_default.png"))


def test_topk_slider_changes_grippers_drawn(page, app):
    panels = app.panels
    set_slider(page, panels.kgn.threshold, 0.05)  # low enough that top-k, not the threshold, binds
    wait_until(lambda: abs(app.state.params.threshold - 0.05) < 1e-9)
    set_slider(page, panels.kgn.topk, 1)
    wait_until(lambda: app.state.params.topk == 1)
    wait_drawn(page, len(app.state.grasps))
    one = drawn(page)
    assert one == 1
    set_slider(page, panels.kgn.topk, 300)
    wait_until(lambda: app.state.params.topk == 300)
    wait_drawn(page, len(app.state.grasps))
    assert drawn(page) == app.drawn_counts()["pred"] > one
    # keyboard on the slider itself, as a user would nudge it
    thumb = page.locator(f'[id="{panels.kgn.topk._impl.uuid}"] [role=slider]')
    thumb.focus()
    thumb.press("Home")
    wait_until(lambda: app.state.params.topk == 1)
    wait_drawn(page, 1)
    # (Typing into the number box right after a keyboard move is ignored by viser's client,
    # so the tests below start from whatever top-k this leaves; they do not depend on it.)


def test_collision_check_checkbox_toggles_the_check(page, app):
    K = app.panels.kgn
    box = page.locator(f'[id="{K.collision._impl.uuid}"]')
    assert app.state.params.collision and box.is_checked()
    box.click()
    wait_until(lambda: not app.state.params.collision, what="(collision check off)")
    wait_until(lambda: "cl_table" not in app.state.counts(), what="(re-decoded without the check)")
    wait_drawn(page, len(app.state.grasps))
    box.click()
    wait_until(lambda: app.state.params.collision and "cl_table" in app.state.counts(), what="(back on)")
    wait_drawn(page, len(app.state.grasps))


def test_tetra_removes_and_explains_ippe(page, app):
    panels = app.panels
    assert "IPPE" in dropdown_options(page, panels.kgn.solver)
    choose(page, panels.kgn.kpt_type, "tetra")
    wait_until(lambda: app.state.params.keypoint_type == "tetra")
    page.get_by_text("IPPE needs coplanar object points", exact=False).first.wait_for()
    opts = dropdown_options(page, panels.kgn.solver)
    assert "IPPE" not in opts and "IPPE_SQUARE" not in opts and app.state.params.solver in opts
    page.get_by_text("switched to", exact=False).first.wait_for()  # the notification
    wait_drawn(page, len(app.state.grasps))
    page.screenshot(path=str(ARTIFACTS / "app_tetra.png"))
    choose(page, panels.kgn.kpt_type, "box")
    wait_until(lambda: app.state.params.keypoint_type == "box")
    choose(page, panels.kgn.solver, "IPPE")
    wait_until(lambda: app.state.params.solver == "IPPE")


def test_colour_by_match_shows_its_legend(page, app):
    panels = app.panels
    choose(page, panels.display.color_by, "match")
    wait_until(lambda: "matched" in panels.display.legend.content)
    page.get_by_text("unmatched", exact=False).first.wait_for()
    choose(page, panels.display.color_by, "score")
    wait_until(lambda: "score:" in panels.display.legend.content)


def test_bad_upload_shows_error_and_keeps_scene(page, app):
    frame, n = app.state.frame, drawn(page)
    up = page.locator(f'[id="file_upload_{app.panels.source.upload._impl.uuid}"]')
    up.set_input_files(files=[{"name": "broken.npz", "mimeType": "application/octet-stream",
                               "buffer": b"definitely not an npz"}])
    page.get_by_text("Could not open upload broken.npz").first.wait_for(timeout=20_000)
    page.get_by_text("current scene is kept", exact=False).first.wait_for()
    page.screenshot(path=str(ARTIFACTS / "app_bad_upload.png"))
    assert app.state.frame is frame and drawn(page) == n


def test_click_gripper_shows_details(page, app):
    panels = app.panels
    panels.display.show_camera.value = False  # the frustum image would catch the click
    set_slider(page, panels.kgn.topk, 1)
    wait_until(lambda: app.state.params.topk == 1)
    wait_drawn(page, 1)
    page.wait_for_timeout(500)
    # The slim style's click dot at the palm (the light style's crossbar is there too), projected
    # with the viewer's camera.
    import numpy as np
    from kgn_viz.gripper import FINGER_BASE_X

    p = app.state.grasps.poses[0] @ np.array([FINGER_BASE_X, 0.0, 0.0, 1.0])
    xy = page.evaluate(
        """([x, y, z]) => {
          const m = window.__viserMutable; const o = m.nodeRefFromName['/scene'];
          o.updateWorldMatrix(true, false);
          const v = m.camera.position.clone().set(x, y, z).applyMatrix4(o.matrixWorld).project(m.camera);
          const r = m.canvas.getBoundingClientRect();
          return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height];
        }""",
        [float(p[0]), float(p[1]), float(p[2])],
    )
    page.mouse.click(xy[0], xy[1])
    wait_until(lambda: app.state.selected is not None)
    assert app.state.selected.index == 0
    page.get_by_role("tab", name="Selected grasp").click()
    page.get_by_text("Grasp #0").first.wait_for()
    page.screenshot(path=str(ARTIFACTS / "app_selected.png"))
    panels.display.show_camera.value = True
    set_slider(page, panels.kgn.topk, 100)
    wait_until(lambda: app.state.params.topk == 100)


def _settled_pred_count(app) -> int:
    """Predicted grippers drawn once the callback in flight is done: it holds the state lock
    from setting the parameter to the last draw, so params can change before the redraw."""
    with app.state.lock:
        return app.drawn_counts()["pred"]


def test_second_tab_sees_same_state(browser, page, app):
    panels = app.panels
    set_slider(page, panels.kgn.topk, 5)
    wait_until(lambda: app.state.params.topk == 5)
    second = open_page(browser, app)
    try:
        wait_drawn(second, _settled_pred_count(app))
        assert slider_input(second, panels.kgn.topk).input_value() == "5"
        set_slider(second, panels.kgn.topk, 2)  # the second tab drives, the first follows
        wait_until(lambda: app.state.params.topk == 2)
        n = _settled_pred_count(app)
        wait_drawn(page, n)
        wait_drawn(second, n)
        assert drawn(page) == drawn(second) == app.drawn_counts()["pred"]
        page.wait_for_function(f"() => document.querySelector('[id=\"{panels.kgn.topk._impl.uuid}\"]') !== null")
        wait_until(lambda: slider_input(page, panels.kgn.topk).input_value() == "2", timeout=10)
        second.screenshot(path=str(ARTIFACTS / "app_second_tab.png"))
    finally:
        second.close()
        set_slider(page, panels.kgn.topk, 100)


# Position of a scene node as the browser holds it (its latest pose message).
NODE_POS_JS = """(name) => {
  const m = window.__viserMutable; const o = m && m.nodeRefFromName[name];
  return o ? [o.position.x, o.position.y, o.position.z] : null;
}"""


def test_try_in_simulation_plays_the_trial_back(page, app):
    """The Simulation tab's button runs the selected grasp in pybullet and the browser shows the
    hand (and the object) moving through the recorded trial."""
    panels = app.panels
    # The previous test's last slider move re-decodes (which clears any selection) after the
    # browser sends it: wait for it to land and for its callback to finish before selecting.
    wait_until(lambda: app.state.params.topk == 100)
    _settled_pred_count(app)
    app.pick(0)
    assert app.state.selected is not None
    page.get_by_role("tab", name="Selected grasp").click()
    button = page.get_by_role("button", name="Try in simulation")
    button.wait_for()
    start_z = []
    button.click()
    page.get_by_text("grasp #0:").first.wait_for(timeout=120_000)
    r = app.simulation.last_trial
    assert r is not None and r.outcome in ("success", "empty", "slip", "collision_pregrasp", "collision_approach")
    page.wait_for_function(f"() => ({NODE_POS_JS})('/sim/hand') !== null", timeout=30_000)
    start_z.append(page.evaluate(NODE_POS_JS, "/sim/hand")[2])
    # playback ends at the last recorded hand pose (lifted 10 cm when the grasp got that far)
    wait_until(lambda: not app.simulation.simulator.playing.is_set(), timeout=60)
    end = page.evaluate(NODE_POS_JS, "/sim/hand")
    page.wait_for_function(
        f"(z) => Math.abs(({NODE_POS_JS})('/sim/hand')[2] - z) < 1e-4", arg=float(r.hand_poses[-1][2, 3]), timeout=10_000
    )
    if r.outcome in ("success", "slip"):
        assert r.hand_poses[-1][2, 3] - r.hand_poses[0][2, 3] > 0.0  # it moved during playback
        assert abs(end[2] - start_z[0]) > 0.01 or app.simulation.simulator.played_samples > 10
    page.screenshot(path=str(ARTIFACTS / "app_simulation.png"))
    # the Physics dropdown (eval's --sim-physics) sets the trials' solver; the cheap one for the many trials below
    sim = app.simulation.simulator
    assert panels.simulation_tab.physics.value == "vgn" and sim.params.solver_iterations == 150
    choose(page, panels.simulation_tab.physics, "fast")
    wait_until(lambda: sim.params.solver_iterations == 30 and sim.params.time_step == 1 / 120, timeout=10,
               what="fast physics")
    # Try all shown colours the grippers by outcome and puts SSR beside GSR / GCR / OSR
    page.get_by_role("button", name="Try all shown").click()
    page.get_by_text("shown grasps succeed in simulation").first.wait_for(timeout=300_000)
    assert panels.display.color_by.value == "simulation"
    assert app.state.shown_outcomes() is not None and len(app.state.shown_outcomes()) == len(app.state.grasps)
    page.get_by_text("SSR").first.wait_for()
    page.screenshot(path=str(ARTIFACTS / "app_simulation_all.png"))
    assert sim._world is not None and sim._world.params.solver_iterations == 30  # the trials ran at it
    choose(page, panels.simulation_tab.physics, "vgn")
    wait_until(lambda: sim.params.solver_iterations == 150, timeout=10, what="vgn physics back")
    panels.display.color_by.value = "score"
