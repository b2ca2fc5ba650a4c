"""Issue 14 in the app: each finding filed against a real KgnApp on a real ViserServer (a real
chromium tab where the browser matters). Checks the message a tab gets, that the app's state
is unchanged and that no file was written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from _app_fixtures import synthetic_frame, synthetic_sources
from _net import listening
from kgn_viz.app.models import labels_forward
from kgn_viz.io.npz import save_npz
from kgn_viz.limits import DEFAULT_LIMITS
from kgn_viz.settings import free_port
from test_limits import _zip

ROOT = Path(__file__).resolve().parents[1]


class Notes:
    """Every notification the app sends (title, body), whatever the client."""

    def __init__(self, app, monkeypatch):
        self.items: list[tuple[str, str]] = []
        orig = app.callbacks.notify
        def notify(ev, title, body, color="red", **kw):
            self.items.append((title, body))
            orig(ev, title, body, color, **kw)

        monkeypatch.setattr(app.callbacks, "notify", notify)

    def text(self) -> str:
        return "\n".join(f"{t}: {b}" for t, b in self.items)


@pytest.fixture()
def app(tmp_path, monkeypatch):
    from kgn_viz.app.server import KgnApp

    monkeypatch.chdir(tmp_path)  # recordings/ goes under the working directory
    lim = DEFAULT_LIMITS.with_(max_upload_bytes=300_000, browser_points=5_000, recording_max_bytes=1_500_000)
    a = KgnApp(port=free_port(), forward=labels_forward, sources=synthetic_sources(), rrd="off", verbose=False,
               limits=lim).start(background=False)
    yield a
    a.stop()


def _snapshot(app):
    s = app.state
    return (s.frame, s.source_label, s.frame_index, len(s.grasps))


def _files(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*"))


# ------------------------------------------------------------------------- 1. server files
@pytest.mark.parametrize("entry", ["/etc/hostname", "../../../../../etc/passwd", "/nonexistent/x.png"])
def test_upload_manifest_cannot_read_server_files(app, monkeypatch, tmp_path, entry):
    notes = Notes(app, monkeypatch)
    before, files = _snapshot(app), _files(tmp_path)
    data = _zip({"m.json": json.dumps({"color": entry, "depth": entry, "fx": 300, "fy": 300,
                                       "cx": 160, "cy": 120}).encode()})
    assert app.loader.open_upload("evil.zip", data) is False
    msg = notes.text()
    assert "Could not open upload evil.zip" in msg and "refused" in msg
    assert "/tmp" not in msg.replace(entry, "") and "kgn_" not in msg and "not found" not in msg
    assert _snapshot(app) == before and _files(tmp_path) == files


@pytest.mark.parametrize("name", ["..", "a" * 300 + ".npz", "../../x.npz"])
def test_odd_upload_names_are_messages_not_exceptions(app, monkeypatch, name):
    notes = Notes(app, monkeypatch)
    before = _snapshot(app)
    assert app.loader.open_upload(name, b"not an npz at all") is False
    msg = notes.text()
    assert "IsADirectory" not in msg and "File name too long" not in msg and "/tmp" not in msg
    assert "kgn_upload" not in msg and len(msg) < 600
    assert _snapshot(app) == before


# ------------------------------------------------------------------------- 2. sizes
def test_huge_png_trio_is_refused_from_its_header(app, monkeypatch):
    notes = Notes(app, monkeypatch)
    before = _snapshot(app)
    big = np.zeros((6000, 8000), np.uint8)
    data = _zip({"cam.png": cv2.imencode(".png", big)[1].tobytes(),
                 "cam_depth.png": cv2.imencode(".png", big.astype(np.uint16))[1].tobytes(),
                 "cam_intrinsics.json": b'{"fx": 6000, "fy": 6000, "cx": 4000, "cy": 3000}'})
    assert len(data) < 300_000
    monkeypatch.setattr(cv2, "imdecode", lambda *a, **k: pytest.fail("decoded an image over the pixel limit"))
    assert app.loader.open_upload("big.zip", data) is False
    assert "8000x6000 = 48,000,000 pixels, over the limit" in notes.text()
    assert _snapshot(app) == before


def test_many_member_zip_is_refused_without_holding_the_lock_long(app, monkeypatch):
    notes = Notes(app, monkeypatch)
    data = _zip({f"e{i}": b"" for i in range(1000)})
    before = _snapshot(app)
    assert app.loader.open_upload("many.zip", data) is False
    assert "1,000 members, over the limit of 256" in notes.text()
    assert _snapshot(app) == before


def test_point_cloud_sent_to_tabs_has_a_budget(app, tmp_path):
    big = synthetic_frame(10, seed=3, size=(1280, 960))  # 1.2 M pixels
    p = save_npz(big, tmp_path / "big.npz")
    assert app.loader.open_upload("big.npz", p.read_bytes()) is True
    assert len(app.layers.cloud.points) <= app.limits.browser_points


def test_slow_upload_does_not_hold_the_lock(app, tmp_path):
    """While an upload's forward runs, another tab's slider change goes through."""
    gate, entered = threading.Event(), threading.Event()

    def slow_forward(frame):
        if frame.name == "slowframe":
            entered.set()
            assert gate.wait(30)
        return labels_forward(frame)

    app.state.forward = slow_forward
    f = synthetic_frame(12, seed=4)
    f.name = "slowframe"
    p = save_npz(f, tmp_path / "slow.npz")
    up = threading.Thread(target=app.loader.open_upload, args=("slow.npz", p.read_bytes()))
    up.start()
    try:
        assert entered.wait(30)
        _slider_goes_through(app, 9, "the upload's forward")
        assert "slow.npz" not in app.state.source_label
    finally:
        gate.set()
        up.join(30)
    assert "slow.npz" in app.state.source_label


def test_generating_a_scene_does_not_hold_the_lock(app):
    """While *New scene* generates, another tab's slider change goes through; the scene then shows."""
    gate, entered = threading.Event(), threading.Event()
    gen = app.sources._generate

    def slow_generate(mode, seed):
        entered.set()
        assert gate.wait(30)
        return gen(mode, seed)

    app.sources._generate = slow_generate
    seed0 = app.state.generator.seed
    click = threading.Thread(target=_click, args=(app.panels.source.new_scene,))
    click.start()
    try:
        assert entered.wait(30)
        _slider_goes_through(app, 11, "the scene generation")
    finally:
        gate.set()
        click.join(30)
        app.sources._generate = gen
    assert app.state.generator.seed == seed0 + 1 and f"seed {seed0 + 1}" in app.state.source_label


def _slider_goes_through(app, topk: int, blocker: str) -> None:
    """Another tab moves the top-k slider while ``blocker`` runs: it must not wait for it."""
    done = threading.Event()
    threading.Thread(target=lambda: (setattr(app.panels.kgn.topk, "value", topk), done.set())).start()
    assert done.wait(10), f"a slider change waited for {blocker}"
    assert app.state.params.topk == topk


def _click(button) -> None:
    """What a browser click on a viser button runs: its on_click callbacks, in this thread."""
    from viser import GuiEvent

    for cb in button._impl.update_cb:
        cb(GuiEvent(client=None, client_id=None, target=button))


# ------------------------------------------------------------------------- 4. typed values
def test_typed_slider_values_are_clamped_with_a_notification(app, monkeypatch):
    notes = Notes(app, monkeypatch)
    app.panels.kgn.topk.value = 100000
    assert app.state.params.topk == 1000 == app.panels.kgn.topk.value
    assert "Top-k: 100000 is outside 1 to 1000; using 1000." in notes.text()
    app.panels.kgn.threshold.value = -5.0
    assert app.state.params.threshold == 0.0 == app.panels.kgn.threshold.value
    assert "Center threshold: -5.0 is outside 0 to 1; using 0." in notes.text()
    n = len(notes.items)
    app.panels.kgn.threshold.value = 0.0  # on the way to typing 0.05: in range, no note
    app.panels.kgn.threshold.value = 0.05
    assert app.state.params.threshold == 0.05 and len(notes.items) == n


# ------------------------------------------------------------------------- 3. recordings
def test_recording_one_file_per_session_and_cap(app, monkeypatch, tmp_path):
    notes = Notes(app, monkeypatch)
    app.recording.rrd = "auto"
    R = app.panels.recording
    R.record.value = True
    rec = app.recording.recorder
    assert rec.path.parent == tmp_path / "recordings"  # under the working directory
    for k in range(3):
        R.record.value = False
        app.panels.kgn.topk.value = 20 + k
        R.record.value = True
    assert _files(tmp_path / "recordings") == [rec.path.name]  # toggling never starts a new file
    moves = 0
    while not rec.capped and moves < 3000:
        app.panels.kgn.topk.value = 5 + moves % 200
        moves += 1
    assert rec.capped and "Recording stopped" in notes.text() and R.record.value is False
    size = rec.path.stat().st_size
    app.panels.kgn.topk.value = 3
    assert rec.path.stat().st_size == size < app.limits.recording_max_bytes + 300_000
    assert _files(tmp_path / "recordings") == [rec.path.name]
    from kgn_viz.recording.web import rerun_binary

    r = subprocess.run([str(rerun_binary()), "rrd", "verify", str(rec.path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


# ------------------------------------------------------------------------- 6. loopback only
def test_every_listening_socket_is_loopback_with_every_toggle_on(app):
    R = app.panels.recording
    app.recording.rrd = "auto"
    R.record.value = True
    R.serve_web.value = True
    viewer = app.recording.recorder.web_viewer
    assert viewer is not None and viewer.running and "127.0.0.1" in R.web_link.content
    socks = listening(os.getpid())
    ports = {p for _, p in socks}
    assert app.port in ports and viewer.port in ports
    assert all(a in ("127.0.0.1", "::1") for a, _ in socks), socks
    try:  # also what `ss -ltnp` says, when it is installed
        out = subprocess.run(["ss", "-ltnp"], capture_output=True, text=True, timeout=10).stdout
        mine = [ln for ln in out.splitlines() if f"pid={os.getpid()}," in ln or f"pid={viewer.pid}," in ln]
        assert mine and all("127.0.0.1:" in ln or "[::1]:" in ln for ln in mine), mine
    except FileNotFoundError:
        pass
    R.serve_web.value = False
    assert not viewer.running
    assert viewer.port not in {p for _, p in listening(os.getpid())}


def test_sigterm_closes_the_recording_cleanly(tmp_path):
    """`kgn-viz serve` stopped with SIGTERM leaves a recording that rerun verifies."""
    frame = save_npz(synthetic_frame(20, seed=2), tmp_path / "start.npz")
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "kgn_viz.commands.cli", "serve", "--port", str(port), "--scene", str(frame),
                             "--rrd", "auto"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines = []
    try:
        t0 = time.time()
        for line in proc.stdout:
            lines.append(line)
            if "first grasps drawn" in line or time.time() - t0 > 240:
                break
        assert any("recording to" in ln and str(tmp_path / "recordings") in ln for ln in lines), lines
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
    files = list((tmp_path / "recordings").glob("*.rrd"))
    assert len(files) == 1, lines
    from kgn_viz.recording.web import rerun_binary

    r = subprocess.run([str(rerun_binary()), "rrd", "verify", str(files[0])], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


# ------------------------------------------------------------------------- in a real tab
def test_browser_upload_over_the_limit_is_refused_at_the_start(app, tmp_path):
    """A real chromium tab uploads a file over max_upload_bytes: the tab is told, viser buffers
    nothing, the scene stays. A good upload then opens and its bytes are released."""
    from playwright.sync_api import sync_playwright

    from devkit.browser import launch_chromium

    before = _snapshot(app)
    states = app.server.gui._current_file_upload_states
    up = app.panels.source.upload
    with sync_playwright() as p:
        b = launch_chromium(p)
        try:
            page = b.new_page()
            page.goto(app.url)
            box = page.locator(f'[id="file_upload_{up._impl.uuid}"]')
            box.wait_for(state="attached", timeout=60_000)
            box.set_input_files(files=[{"name": "huge.npz", "mimeType": "application/octet-stream",
                                        "buffer": os.urandom(600_000)}], timeout=120_000)
            page.get_by_text("huge.npz: upload is 0.6 MB, over the size limit of 0.3 MB").first.wait_for(timeout=60_000)
            time.sleep(1.0)
            assert not states and _snapshot(app) == before
            good = save_npz(synthetic_frame(12, seed=6), tmp_path / "good.npz").read_bytes()
            box.set_input_files(files=[{"name": "good.npz", "mimeType": "application/octet-stream", "buffer": good}],
                                timeout=120_000)
            t0 = time.time()
            while "good.npz" not in app.state.source_label and time.time() - t0 < 60:
                time.sleep(0.1)
            assert "good.npz" in app.state.source_label
            assert up.value.content == b"" and up.value.name == "good.npz"  # the bytes were released
        finally:
            b.close()
