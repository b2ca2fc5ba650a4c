"""A recording in real headless Chromium: choose a ROS bag under File, move the Frame slider with the keyboard
(every key press sends a value), and the frame shown changes once, to where the slider rests; the Check input
panel shows the doctor's findings of the frame."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from _app_fixtures import synthetic_sources
from _bags import moving_frames, write_bag
from devkit.browser import launch_chromium
from kgn_viz.settings import free_port
from test_app_browser import ARTIFACTS, choose, sync_api, wait_until

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
DEV = DATA / "real_dev" / "ucn_0.npz"
pytestmark = pytest.mark.skipif(not DEV.is_file(), reason=f"shared data not found at {DEV}")


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    from kgn_viz.app.models import labels_forward
    from kgn_viz.app.server import KgnApp
    from kgn_viz.io.frames import load_frame

    root = tmp_path_factory.mktemp("rec")
    (root / "recordings").mkdir()
    write_bag(root / "recordings" / "scrub.bag", moving_frames(load_frame(DEV), 5, step_px=10), "ros1")
    mp = pytest.MonkeyPatch()
    mp.chdir(root)  # the File list shows recordings/ under the working directory
    a = KgnApp(port=free_port(), forward=labels_forward, sources=synthetic_sources(), rrd="off", verbose=False)
    a.start(background=False)
    yield a
    a.stop()
    mp.undo()


def test_open_a_bag_and_scrub(app):
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_api.sync_playwright() as p:
        browser = launch_chromium(p)
        page = browser.new_page(viewport={"width": 1500, "height": 950})
        page.goto(app.url)
        page.get_by_text("Check input").first.wait_for(timeout=60_000)
        choose(page, app.panels.source.file, "recordings/scrub.bag")
        wait_until(lambda: app.state.frame is not None and app.state.frame.name == "scrub#0", what="frame 0 shown")
        page.get_by_text("5 frames; showing frame 0").first.wait_for(timeout=20_000)
        page.get_by_text("error(s)", exact=False).first.wait_for(timeout=20_000)  # the doctor's report
        loads = app.scrubber.loads
        # a user's drag sends values ms apart; SwiftShader redrawing the cloud slows this browser's key presses
        # to one a second or more once a frame loads (3 s seen on a slow 2-core machine), so the rest that counts
        # is made well longer than that here
        app.scrubber.settle_s = 6.0
        thumb = page.locator(f'[id="{app.panels.frames.frame._impl.uuid}"] [role=slider]')
        thumb.focus()
        for _ in range(3):  # three values on the way: 1, 2, 3
            thumb.press("ArrowRight")
        wait_until(lambda: app.state.frame.name == "scrub#3", what="frame 3 shown")
        page.get_by_text("5 frames; showing frame 3").first.wait_for(timeout=20_000)
        time.sleep(0.8)
        assert app.scrubber.loads == loads + 1  # the network ran once, where the slider rested
        assert app.doctor.report.frame == 3
        page.wait_for_timeout(1000)
        page.screenshot(path=str(ARTIFACTS / "app_recording_scrub.png"))
        browser.close()


def test_upload_a_bag_and_scrub(app, tmp_path):
    """A .bag sent through Upload opens in the scrubber too (its Frame slider), not as one frame."""
    from kgn_viz.io.frames import load_frame

    bag = write_bag(tmp_path / "up.bag", moving_frames(load_frame(DEV), 2, step_px=10), "ros1")
    with sync_api.sync_playwright() as p:
        browser = launch_chromium(p)
        page = browser.new_page(viewport={"width": 1500, "height": 950})
        page.goto(app.url)
        page.get_by_text("Check input").first.wait_for(timeout=60_000)
        up = page.locator(f'[id="file_upload_{app.panels.source.upload._impl.uuid}"]')
        up.set_input_files(files=[{"name": "my cam.bag", "mimeType": "application/octet-stream",
                                   "buffer": bag.read_bytes()}])
        wait_until(lambda: app.state.frame is not None and app.state.frame.name == "my_cam#0", what="upload frame 0")
        page.get_by_text("2 frames; showing frame 0").first.wait_for(timeout=20_000)
        assert app.scrubber.upload_folder is not None and app.scrubber.upload_folder.is_dir()
        app.scrubber.settle_s = 1.0
        thumb = page.locator(f'[id="{app.panels.frames.frame._impl.uuid}"] [role=slider]')
        thumb.focus()
        thumb.press("ArrowRight")
        wait_until(lambda: app.state.frame.name == "my_cam#1", what="upload frame 1")
        page.get_by_text("2 frames; showing frame 1").first.wait_for(timeout=20_000)
        browser.close()
