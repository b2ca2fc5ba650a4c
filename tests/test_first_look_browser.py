"""The first look in real headless Chromium: every tab opens at the default view (behind and above
the sensor), the view buttons move only the clicking tab's camera, a new frame re-aims every tab,
and the slim grippers reach the page as one line-segments object."""

from __future__ import annotations

import os

import numpy as np
import pytest

from _app_fixtures import synthetic_sources
from test_app_browser import wait_until
from devkit.browser import CHROMIUM, launch_chromium
from kgn_viz.app.models import labels_forward
from kgn_viz.settings import free_port

if not os.path.exists(CHROMIUM):
    pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (apt-get install chromium)", pytrace=False)

sync_api = pytest.importorskip("playwright.sync_api")

# The three.js camera's distance to the sensor (the /scene node's origin is the camera frame's).
SENSOR_DISTANCE_JS = """() => {
  const m = window.__viserMutable; const o = m.nodeRefFromName['/scene'];
  if (!o) return -1;
  o.updateWorldMatrix(true, false);
  const s = m.camera.position.clone().set(0, 0, 0).applyMatrix4(o.matrixWorld);
  return m.camera.position.distanceTo(s);
}"""
# The /scene node's origin (the shown frame's sensor) in the three.js world: whether a tab has the new frame's pose yet.
SENSOR_AT_JS = """() => {
  const o = window.__viserMutable.nodeRefFromName['/scene'];
  if (!o) return null;
  o.updateWorldMatrix(true, false);
  const e = o.matrixWorld.elements; return [e[12], e[13], e[14]];
}"""
LINES_JS = """() => { const st = window.__viserSceneTree ? window.__viserSceneTree.getState() : {};
  const v = st['/scene/pred/lines']; return v ? v.message.type : ''; }"""


@pytest.fixture(scope="module")
def app():
    from kgn_viz.app.server import KgnApp

    a = KgnApp(port=free_port(), forward=labels_forward, sources=synthetic_sources(), rrd="off",
               verbose=False).start(background=False)
    yield a
    a.stop()


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = launch_chromium(p)
        yield b
        b.close()


def _open(browser, app):
    page = browser.new_page(viewport={"width": 1200, "height": 800})
    page.goto(app.url)
    page.wait_for_function(f"() => ({LINES_JS})() === 'LineSegmentsMessage'", timeout=60_000)
    return page


def _sensor_distance(page, expected: float, timeout_ms=20_000) -> float:
    page.wait_for_function(f"() => Math.abs(({SENSOR_DISTANCE_JS})() - {expected}) < 0.01", timeout=timeout_ms)
    return page.evaluate(SENSOR_DISTANCE_JS)


def _expected_default(app) -> float:
    v = app.layers.default_view()
    return float(np.linalg.norm(v.eye - app.layers.world_from_cam[:3, 3]))


def _at_default(page, app, which: str, sensor_before, timeout=40.0) -> None:
    seen = []

    def there() -> bool:
        seen.append((page.evaluate(SENSOR_DISTANCE_JS), _expected_default(app)))
        return abs(seen[-1][0] - seen[-1][1]) < 0.01

    try:
        wait_until(there, timeout=timeout)
    except AssertionError as e:
        # whether the tab's /scene node moved with the new frame: if it did, the tab got the frame but not the re-aim;
        # if not, it got neither
        at = page.evaluate(SENSOR_AT_JS)
        raise AssertionError(f"the {which} tab is not at the default view: distance to the sensor {seen[-1][0]:.3f} m, "
                             f"the app's default {seen[-1][1]:.3f} m ({len(seen)} polls); its sensor node (three.js "
                             f"world) was at {sensor_before} before the new frame, at {at} now") from e


def test_tabs_open_at_the_default_view_and_buttons_move_one_tab(browser, app):
    first, second = _open(browser, app), _open(browser, app)
    try:
        d = _expected_default(app)
        assert d > 0.05  # behind the sensor, not at it
        _sensor_distance(first, d)
        _sensor_distance(second, d)
        first.get_by_role("button", name="View from sensor").click()
        _sensor_distance(first, 0.0)
        assert abs(second.evaluate(SENSOR_DISTANCE_JS) - d) < 0.01  # the other tab keeps its view
        first.get_by_role("button", name="Top view").click()
        t = app.layers.top_view()
        _sensor_distance(first, float(np.linalg.norm(t.eye - app.layers.world_from_cam[:3, 3])))
        first.get_by_role("button", name="Reset view").click()
        _sensor_distance(first, d)
        # a new frame re-aims every tab at its own default view
        second.get_by_role("button", name="View from sensor").click()
        _sensor_distance(second, 0.0)
        old = app.layers.view_points
        before = {which: page.evaluate(SENSOR_AT_JS) for page, which in ((first, "first"), (second, "second"))}
        app.panels.source.gen_view.value = 2
        # the new frame's views are known once set_frame has stored its cloud (a busy machine loads slowly)
        wait_until(lambda: app.layers.view_points is not old, what="the new frame's cloud")
        # each tab ends at the app's default view of the new frame, read as the tabs are polled (a busy machine
        # delivers the re-aim late); a failure says where the tab was
        for page, which in ((first, "first"), (second, "second")):
            _at_default(page, app, which, before[which])
    finally:
        first.close()
        second.close()
