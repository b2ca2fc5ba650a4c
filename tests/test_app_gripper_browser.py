"""The Robot folder in real headless Chromium (Debian's /usr/bin/chromium through Playwright): choosing a
gripper redraws every grasp, the TCP offset moves the selected hand, the approach cone drops side grasps
and Metrics counts them, and the export downloads a file graspnetAPI's own GraspGroup reads.

The app runs on a generated multi-object scene with the ground-truth labels as its predictions (no
checkpoint needed, side and top grasps both present)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from devkit.browser import CHROMIUM, launch_chromium
from kgn_viz.settings import free_port

from test_app_browser import COUNT_JS, NODE_POS_JS, choose, close_webgl_notice, set_slider, wait_drawn, wait_until
from test_grasp_export import _graspnet_grasp_module

ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"

if not os.path.exists(CHROMIUM):
    pytest.fail(f"{CHROMIUM} is missing: install Debian's chromium (apt-get install chromium)", pytrace=False)

sync_api = pytest.importorskip("playwright.sync_api")

# The byte length and a checksum of the predicted layer's left-finger mesh, as the browser holds it.
LEFT_MESH_JS = """() => {
  const st = window.__viserSceneTree.getState();
  const v = st['/scene/pred/left'];
  if (!v) return null;
  const b = new Uint8Array(v.message.props.vertices.buffer || v.message.props.vertices);
  let s = 0; for (let i = 0; i < b.length; i += 7) s = (s * 31 + b[i]) % 1000003;
  return [b.length, s];
}"""


@pytest.fixture(scope="module")
def app():
    from kgn_viz.app.models import labels_forward
    from kgn_viz.app.server import KgnApp
    from kgn_viz.types import DecodeParams

    a = KgnApp(port=free_port(), forward=labels_forward, scene="multi:0:1", rrd="off", verbose=False,
               params=DecodeParams(depth_refine="off"))
    a.start(background=True)
    assert a.ready.wait(180), "the app never drew its first grasps"
    a.panels.display.style.value = "light"  # the finger mesh the page checksums (slim draws lines)
    a.panels.display.draw_max.value = 300
    yield a
    a.stop()


@pytest.fixture(scope="module")
def page(app):
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_api.sync_playwright() as p:
        b = launch_chromium(p)
        pg = b.new_page(viewport={"width": 1500, "height": 1100}, accept_downloads=True)
        pg.goto(app.url)
        pg.wait_for_function(f"() => ({COUNT_JS})('/scene/pred/') > 0", timeout=90_000)
        close_webgl_notice(pg)
        pg.get_by_text("Robot", exact=True).first.click()  # open the (collapsed) Robot folder
        yield pg
        b.close()


def test_choosing_a_gripper_redraws_every_grasp(page, app):
    before = page.evaluate(LEFT_MESH_JS)
    n_any = len(app.state.grasps)
    choose(page, app.panels.robot.gripper, "robotiq_2f140")
    wait_until(lambda: app.state.robot.gripper is not None and app.state.robot.gripper.name == "robotiq_2f140")
    page.wait_for_function(f"(b) => {{ const m = ({LEFT_MESH_JS})(); return m && (m[0] !== b[0] || m[1] !== b[1]); }}",
                           arg=before, timeout=20_000)
    with app.state.lock:
        n = len(app.state.grasps)
    wait_drawn(page, n)
    c = app.state.counts()
    # the stroke drops the widest, the 2F-140's larger boxes may meet the table or the surface more often
    assert "gripper_too_wide" in c and n <= n_any - c["gripper_too_wide"] and c["shown"] == n
    page.wait_for_timeout(800)
    page.screenshot(path=str(ARTIFACTS / "app_gripper_2f140.png"))


def test_tcp_offset_moves_the_selected_gripper(page, app):
    with app.state.lock:
        app.pick(0)
        pose = app.state.selected.pose.copy()
    at = f"(w) => {{ const p = ({NODE_POS_JS})('/scene/robot/hand'); return p && Math.hypot(p[0]-w[0], p[1]-w[1], p[2]-w[2]) < 1e-5; }}"
    # the hand node may exist already (an earlier selection), its new pose a message later: wait for the pose
    page.wait_for_function(at, arg=pose[:3, 3].tolist(), timeout=20_000)
    set_slider(page, app.panels.robot.tcp_offset, 30)
    wait_until(lambda: abs(app.state.robot.offset() - 0.03) < 1e-9, what="(TCP offset 30 mm)")
    want = pose[:3, 3] - 0.03 * pose[:3, 0]
    page.wait_for_function(at, arg=want.tolist(), timeout=20_000)
    tcp = np.array(page.evaluate(NODE_POS_JS, "/scene/robot/tcp"))
    tip_x = app.state.robot.hand.tip_x
    assert np.allclose(tcp, pose[:3, :3] @ np.array([tip_x - 0.03, 0, 0]) + pose[:3, 3], atol=1e-5)
    page.screenshot(path=str(ARTIFACTS / "app_tcp_offset.png"))


def test_approach_cone_drops_side_grasps_and_metrics_counts_them(page, app):
    robot = app.panels.robot
    choose(page, robot.gripper, "any width (Panda drawn)")  # the 2F-140's larger boxes drop this view's side grasp
    wait_until(lambda: app.state.robot.gripper is None)
    choose(page, robot.base, "generator world (z up)")
    wait_until(lambda: app.state.robot.world_base)
    n = len(app.state.grasps)
    page.locator(f'[id="{robot.cone_on._impl.uuid}"]').click()
    wait_until(lambda: "ex_cone" in app.state.counts(), what="(cone filter on)")
    with app.state.lock:
        c, m = app.state.counts(), len(app.state.grasps)
    assert c["ex_cone"] > 0 and m == n - c["ex_cone"]
    wait_drawn(page, m)
    # every kept grasp approaches within 30 deg of the world's straight down
    T = app.state.frame.camera_pose
    a = (T[:3, :3] @ app.state.grasps.poses[:, :3, 0].T).T
    assert np.all(np.degrees(np.arccos(np.clip(-a[:, 2], -1, 1))) <= 30 + 1e-6)
    page.get_by_role("tab", name="Metrics").click()
    page.get_by_text("approach outside the cone", exact=False).first.wait_for(timeout=20_000)
    page.screenshot(path=str(ARTIFACTS / "app_approach_cone.png"))


def test_export_downloads_a_file_graspnetapi_reads(page, app, tmp_path, monkeypatch):
    page.get_by_role("tab", name="Selected grasp").click()
    button = page.get_by_role("button", name="Export all shown")
    button.wait_for()
    with page.expect_download(timeout=30_000) as info:
        button.click()
    path = tmp_path / info.value.suggested_filename
    info.value.save_as(path)
    assert path.suffix == ".npy"
    grasp = _graspnet_grasp_module(monkeypatch)
    gg = grasp.GraspGroup().from_npy(str(path))
    with app.state.lock:
        g = app.state.grasps
        assert len(gg) == len(g)
        assert np.allclose(gg.rotation_matrices[:, :, 0], g.poses[:, :3, 0]) and np.allclose(gg.widths, g.widths)
        assert np.allclose(gg.translations, g.poses[:, :3, 3])
    time.sleep(0.1)
