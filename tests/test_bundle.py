"""The bug bundle (kgn_viz/recording/bundle.py): written by ``predict --bundle`` and by the app, reopened (as predict's
and doctor's input, and in the app) to the same frame, settings, grasps and doctor findings."""

from __future__ import annotations

import json
import time
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from _app_fixtures import synthetic_frame, synthetic_sources
from kgn_viz.app.models import labels_forward
from kgn_viz.commands.cli import app as cli
from kgn_viz.io.frames import load_frame, save_frame
from kgn_viz.recording.bundle import FORMAT, read_bundle
from kgn_viz.settings import free_port
from kgn_viz.types import FrameError

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
DEV = DATA / "real_dev" / "ucn_1.npz"
WIDE = {"COLUMNS": "250"}


def wait_until(cond, timeout=20.0):
    t = time.time()
    while not cond():
        assert time.time() - t < timeout, "condition not met"
        time.sleep(0.05)


@pytest.mark.skipif(not DEV.is_file(), reason=f"shared data not found at {DEV}")
def test_predict_bundle_round_trip(tmp_path):
    src = save_frame(load_frame(DEV), tmp_path / "in.npz")
    out = tmp_path / "bug"
    r = CliRunner().invoke(cli, ["predict", str(src), "--preset", "coverage", "--topk", "7", "--threshold", "0.2", "--rrd", "off",
                                 "--runtime", "torch", "--json", str(tmp_path / "a.json"), "--bundle", str(out)], env=WIDE)
    assert r.exit_code == 0, r.output
    path = tmp_path / "bug.bundle.zip"
    assert path.is_file() and set(zipfile.ZipFile(path).namelist()) == {"bundle.json", "frame.npz"}
    b = read_bundle(path)
    orig = load_frame(src)
    assert np.array_equal(b.frame.rgb, orig.rgb) and np.array_equal(b.frame.depth, orig.depth)
    assert np.array_equal(b.frame.K, orig.K) and b.doc["intrinsics"] == orig.K.tolist()
    assert b.doc["format"] == FORMAT and b.doc["kgn_viz_version"]
    assert b.params.topk == 7 and b.params.threshold == 0.2
    assert b.doc["model"]["file"] == "kgn.pt" and len(b.doc["model"]["sha256"]) == 64
    assert [f["check"] for f in b.doc["doctor"]["findings"]][:2] == ["depth_units", "intrinsics"]
    a = json.loads((tmp_path / "a.json").read_text())
    assert b.doc["outputs"]["n_grasps"] == len(a["grasps"]) > 0
    assert [g["pose"] for g in b.doc["outputs"]["grasps"]] == [g["pose"] for g in a["grasps"]]
    # the bundle as predict's input: its settings come back (no options typed), the same grasps
    r = CliRunner().invoke(cli, ["predict", str(path), "--rrd", "off", "--runtime", "torch",
                                 "--json", str(tmp_path / "b.json")], env=WIDE)
    assert r.exit_code == 0, r.output
    assert "decode settings restored" in r.output and "the same grasps" in r.output
    again = json.loads((tmp_path / "b.json").read_text())
    assert again["params"]["topk"] == 7 and again["grasps"] == a["grasps"]
    assert b.doc["model"]["runtime"] == "torch"
    # replayed in int8 (the default): the grasps move a little, and the message says how to replay it as it was
    r = CliRunner().invoke(cli, ["predict", str(path), "--rrd", "off"], env=WIDE)
    assert r.exit_code == 0, r.output
    assert "they differ (the bundle ran torch, this run onnx-int8: --runtime torch runs it as it was)" in r.output
    # and as the doctor's: the same findings
    r = CliRunner().invoke(cli, ["doctor", str(path), "--json", str(tmp_path / "d.json")], env=WIDE)
    assert r.exit_code in (0, 1), r.output
    assert json.loads((tmp_path / "d.json").read_text())["findings"] == b.doc["doctor"]["findings"]


def test_not_a_bundle(tmp_path):
    p = tmp_path / "x.bundle.zip"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("a.txt", "hi")
    with pytest.raises(FrameError, match="not a kgn-viz bug bundle"):
        read_bundle(p)


@pytest.fixture()
def app(tmp_path, monkeypatch):
    from kgn_viz.app.server import KgnApp

    monkeypatch.chdir(tmp_path)
    a = KgnApp(port=free_port(), forward=labels_forward, sources=synthetic_sources(), rrd="off",
               verbose=False).start(background=False)
    yield a
    a.stop()


def test_app_bundle_reopens_to_the_same_view(app, tmp_path):
    f = synthetic_frame(60, seed=3, size=(320, 240))
    f = replace(f, depth=f.depth * 1000)  # in millimetres: the doctor has something to say, and a fix to apply
    src = save_frame(f, tmp_path / "recordings" / "mm.npz")
    app.loader.refresh_files()
    app.panels.source.file.value = next(k for k, v in app.loader.files.items() if v == src.resolve() or v == src)
    wait_until(lambda: app.state.frame is not None and app.state.frame.name == "synthetic3")
    app.doctor.apply("depth")  # the corrected frame
    with app.state.lock:
        app.state.set_params(topk=9, threshold=0.25, nms_kernel=1)
        app.state.set_tolerance(1)
        app.renderer.render(decode=True)
        saved = (app.state.params, app.state.grasps.poses.copy(), app.state.tolerance_index,
                 app.doctor.report.to_json()["findings"])
    assert len(saved[1]) > 0 and saved[0].topk == 9
    path = app.bundles.save()
    assert path.name == "synthetic3.bundle.zip" and path.parent.name == "recordings"
    # something else on screen, other settings
    with app.state.lock:
        app.state.set_params(topk=100, threshold=0.5, nms_kernel=3)
        app.state.set_tolerance(0)
    app.loader.load_generated()
    assert app.state.frame.name != "synthetic3"
    app.loader.refresh_files()
    label = next(k for k, v in app.loader.files.items() if v.name == path.name)
    app.panels.source.file.value = label
    wait_until(lambda: app.state.frame.name == "synthetic3" and app.bundles.restored is not None)
    with app.state.lock:
        assert app.state.params == saved[0] and app.state.tolerance_index == saved[2]
        assert np.array_equal(app.state.grasps.poses, saved[1])
        assert app.doctor.report.to_json()["findings"] == saved[3]
        assert app.panels.kgn.topk.value == 9
        assert app.state.frame.meta["doctor_fixes"] == [{"depth_scale": 0.001}]
