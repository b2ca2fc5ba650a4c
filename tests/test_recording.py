"""Recorder: what it writes is read back with rerun's own reader and checked against what was computed.

The fixture runs the real pipeline pieces on ground truth (targets -> raw outputs -> decode ->
PnP -> metrics), so keypoints, grasps and metrics in the file are the ones the app shows.
"""

from __future__ import annotations

import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from kgn_viz import blueprint as bp
from kgn_viz.conventions import DEFAULT_K, make_pose, rotation_from_axis_angle
from kgn_viz.decode.pipeline import decode, raw_from_targets
from kgn_viz.keypoints import flip_left_right, project_keypoints
from kgn_viz.evaluate.metrics import compute_metrics
from kgn_viz import style
from kgn_viz.recording.recorder import Recorder, gripper_segments, recorder_for
from kgn_viz.recording.paths import default_rrd_path, resolve_rrd_option
from kgn_viz.network.targets import encode_targets
from kgn_viz.types import DecodeParams, GroundTruth, Grasps, RGBDFrame

# Decode geometry only: these outputs have no dz head and these frames no table plane.
BARE = DecodeParams(depth_refine="off", workspace=False, collision=False)

W, H, STRIDE = 320, 240, 4
K = DEFAULT_K * np.array([[0.5], [0.5], [1.0]])  # DEFAULT_K at half resolution


def _scene(seed: int = 0, n: int = 40):
    rng = np.random.default_rng(seed)
    # Grasps 0.6-0.8 m in front of the camera, facing it loosely (approach roughly +z).
    axis = rng.normal(size=(n, 3))
    R = rotation_from_axis_angle(axis, rng.uniform(0, 0.6, n)) @ rotation_from_axis_angle(
        np.tile([0.0, 1.0, 0.0], (n, 1)), np.full(n, -np.pi / 2))
    t = np.c_[rng.uniform(-0.12, 0.12, (n, 2)), rng.uniform(0.6, 0.8, n)]
    poses = flip_left_right(make_pose(R, t), K)
    widths = rng.uniform(0.02, 0.1, n)
    gt = GroundTruth(poses, widths, np.repeat([0, 1], n // 2), ["cuboid", "sphere"])
    v, u = np.mgrid[0:H, 0:W]
    rgb = np.stack([u * 255 // W, v * 255 // H, np.full_like(u, 90)], -1).astype(np.uint8)
    depth = (0.7 + 0.0005 * v + 0.01 * rng.random((H, W))).astype(np.float32)
    depth[:5] = 0.0  # some missing depth
    frame = RGBDFrame(rgb, depth, K, gt=gt, name=f"scene{seed}")
    raw = raw_from_targets(encode_targets(poses, widths, K, (W // STRIDE, H // STRIDE), stride=STRIDE), STRIDE)
    return frame, raw


def _read(path: Path):
    """entity -> rows sorted by (decode, frame, log order); each row {timeline: int, component: arrow cell}."""
    reader = RrdReader(path)
    out = defaultdict(list)
    for ch in reader.stream():
        rb = ch.to_record_batch()
        tl = set(ch.timeline_names)
        cols = {n: (rb.column(n).cast(pa.int64()) if n in tl else rb.column(n))
                for n in rb.schema.names if n != "rerun.controls.RowId"}
        rid = rb.column("rerun.controls.RowId").to_pylist()
        for i in range(rb.num_rows):
            row = {"_rid": rid[i]}
            for n, c in cols.items():
                if n in tl:
                    row[n] = c[i].as_py()
                elif c[i].is_valid:
                    row[n] = c[i].values
            out[ch.entity_path.lstrip("/")].append(row)
    for rows in out.values():
        rows.sort(key=lambda r: (r.get("decode", -1), r.get("frame", -1), r["_rid"]))
    return out, reader


def _rows_with(data, entity, component):
    return [r for r in data[entity] if component in r]


def _record(tmp_path, steps):
    frame, raw = _scene()
    path = tmp_path / "run.rrd"
    computed = []
    with Recorder(path, source="test") as rec:
        rec.log_frame(frame, raw, frame_index=0)
        for params, empty in steps:
            grasps = decode(raw, frame, params)
            if empty:  # e.g. a threshold nothing passes: an empty decode must be recorded too
                grasps = grasps.subset(slice(0, 0))
            m = compute_metrics(grasps.poses, frame.gt, 0.02, 30.0)
            s = rec.log_decode(frame, grasps, params, m)
            computed.append((s, params, grasps, m))
    return path, frame, raw, computed


STEPS = [
    (BARE, False),
    (BARE.with_(topk=10), False),
    (BARE.with_(keypoint_type="tetra", solver="P3P"), False),
    (BARE.with_(keypoint_type="tetra", solver="P3P"), True),
]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path, frame, raw, computed = _record(tmp_path_factory.mktemp("rec"), STEPS)
    data, reader = _read(path)
    return path, frame, raw, computed, data, reader


def test_entity_tree_and_blueprint(recorded):
    path, frame, raw, computed, data, reader = recorded
    expected = {bp.CAMERA, bp.RGB, bp.DEPTH, bp.HEATMAP, bp.HEATMAP_STACK, bp.KPTS_PRED, bp.KPTS_GT,
                bp.CENTERS_PRED, bp.GRASPS, bp.GRASPS_PRED, bp.GRASPS_GT, bp.PARAMS,
                "metrics/gsr", "metrics/gcr", "metrics/osr", "counts/shown", "counts/valid_pnp", "counts/n_gt"}
    assert expected <= set(data), sorted(expected - set(data))
    cam = _rows_with(data, bp.CAMERA, "Pinhole:image_from_camera")[0]
    # rerun stores Mat3x3 column-major.
    np.testing.assert_allclose(np.asarray(cam["Pinhole:image_from_camera"][0].as_py()).reshape(3, 3).T, K, rtol=1e-6)
    assert cam["Pinhole:resolution"][0].as_py() == [W, H]
    assert reader.recordings()[0].application_id == "kgn-viz"
    assert len(reader.blueprints()) == 1  # the default layout travels with the recording
    bp_entities = {ch.entity_path for ch in reader.stream(store=reader.blueprints()[0])}
    assert "/viewport" in bp_entities and sum(e.startswith("/view/") for e in bp_entities) >= 7


def test_frame_images_are_exact(recorded):
    path, frame, raw, computed, data, reader = recorded
    img = _rows_with(data, bp.RGB, "Image:buffer")
    assert len(img) == 1
    buf = img[0]["Image:buffer"][0].values.to_numpy(zero_copy_only=False)
    np.testing.assert_array_equal(buf.reshape(H, W, 3), frame.rgb)
    dep = _rows_with(data, bp.DEPTH, "DepthImage:buffer")[0]
    d = dep["DepthImage:buffer"][0].values.to_numpy(zero_copy_only=False).view(np.float32).reshape(H, W)
    assert d.tobytes() == frame.depth.tobytes()
    assert dep["DepthImage:meter"][0].as_py() == 1.0
    # Heatmap: overlay at frame size, per-class stack at output size.
    heat = _rows_with(data, bp.HEATMAP, "Image:buffer")[0]
    assert heat["Image:format"][0].as_py()["width"] == W
    assert len(heat["Image:buffer"][0].values) == W * H * 4
    stack = _rows_with(data, bp.HEATMAP_STACK, "Tensor:data")[0]["Tensor:data"][0].as_py()
    assert stack["shape"] == list(raw.hm.shape) and stack["names"] == ["class", "height", "width"]


def test_keypoints_per_decode_step(recorded):
    path, frame, raw, computed, data, reader = recorded
    rows = _rows_with(data, bp.KPTS_PRED, "Points2D:keypoint_ids")  # (not the empty reset at the frame)
    assert [r["decode"] for r in rows] == [s for s, *_ in computed]
    assert all(r["frame"] == 0 for r in rows)
    for r, (s, params, grasps, m) in zip(rows, computed):
        pos = np.asarray(r["Points2D:positions"].to_pylist(), np.float64).reshape(-1, 2)
        n = len(grasps)
        assert pos.shape == (4 * n, 2)  # 4 keypoints per detection
        np.testing.assert_allclose(pos.reshape(n, 4, 2), grasps.keypoints, atol=1e-3)
        cls = r["Points2D:class_ids"].to_numpy(zero_copy_only=False)
        kid = r["Points2D:keypoint_ids"].to_numpy(zero_copy_only=False)
        np.testing.assert_array_equal(kid, np.tile(np.arange(4), n))
        # one class per detection, so rerun draws each detection's own keypoint shape
        np.testing.assert_array_equal(cls, np.repeat(np.arange(1, n + 1), 4))
    assert len(computed[0][2]) > 10 and len(computed[1][2]) == 10 and len(computed[-1][2]) == 0


def test_annotation_context_carries_each_keypoint_shape(recorded):
    path, frame, raw, computed, data, reader = recorded
    ctx_rows = _rows_with(data, bp.KPTS_PRED, "AnnotationContext:context")
    # sent once for box and once more when the keypoint type switched to tetra
    assert len(ctx_rows) == 2
    for row, typ in zip(ctx_rows, ("box", "tetra")):
        classes = row["AnnotationContext:context"][0].as_py()
        assert len(classes) >= max(len(c[2]) for c in computed)
        cd = classes[0]["class_description"]
        pairs = {(p["keypoint0"], p["keypoint1"]) for p in cd["keypoint_connections"]}
        assert pairs == set(style.KEYPOINT_EDGES[typ])
        assert [k["id"] for k in cd["keypoint_annotations"]] == [0, 1, 2, 3]
    gt_ctx = _rows_with(data, bp.KPTS_GT, "AnnotationContext:context")
    assert len(gt_ctx[0]["AnnotationContext:context"][0].as_py()) >= len(frame.gt)


def test_gt_keypoints_follow_the_keypoint_type(recorded):
    path, frame, raw, computed, data, reader = recorded
    rows = _rows_with(data, bp.KPTS_GT, "Points2D:keypoint_ids")
    assert len(rows) == 2  # drawn for box, redrawn once for tetra, not on every decode
    for r, typ in zip(rows, ("box", "tetra")):
        pos = np.asarray(r["Points2D:positions"].to_pylist(), np.float64)
        np.testing.assert_allclose(pos.reshape(-1, 4, 2), project_keypoints(frame.gt.poses, K, typ), atol=1e-3)


def test_metrics_and_counts_equal_the_computed_ones(recorded):
    path, frame, raw, computed, data, reader = recorded
    for name in ("gsr", "gcr", "osr"):
        rows = _rows_with(data, f"metrics/{name}", "Scalars:scalars")
        got = [r["Scalars:scalars"].to_pylist()[0] for r in rows]
        want = [float(getattr(m, name)) for *_, m in computed]
        assert [r["decode"] for r in rows] == [s for s, *_ in computed]
        np.testing.assert_array_equal(np.array(got, float), np.array(want, float))  # exact, nan included
    assert computed[0][3].gsr > 0.9  # decoded ground truth matches itself
    for key in ("above_threshold", "valid_pnp", "shown"):
        got = [r["Scalars:scalars"].to_pylist()[0] for r in _rows_with(data, f"counts/{key}", "Scalars:scalars")]
        assert got == [float(g.counts[key]) for _, _, g, _ in computed]
    docs = [r["TextDocument:text"].to_pylist()[0] for r in _rows_with(data, bp.PARAMS, "TextDocument:text")]
    assert len(docs) == len(STEPS)
    assert "| keypoint_type | tetra |" in docs[2] and "| solver | P3P |" in docs[2]
    assert "| topk | 10 |" in docs[1] and "2 cm, 30 deg" in docs[0]


def test_grasp_strips_and_colours(recorded):
    path, frame, raw, computed, data, reader = recorded
    rows = _rows_with(data, bp.GRASPS_PRED, "LineStrips3D:colors")
    for r, (s, params, grasps, m) in zip(rows, computed):
        strips = r["LineStrips3D:strips"].to_pylist()
        assert len(strips) == 4 * len(grasps)
        np.testing.assert_allclose(np.asarray(strips, np.float64).reshape(-1, 2, 3),
                                   gripper_segments(grasps.poses, grasps.widths), atol=1e-6)
        cols = np.asarray(r["LineStrips3D:colors"].to_pylist(), np.uint32)[::4]
        green = (cols >> 8 & 0xFF) > (cols >> 24)  # matched predictions are drawn green
        np.testing.assert_array_equal(green, m.pred_matched)
    # GT strips are sent once; only their colours follow each decode (coverage).
    gt_rows = _rows_with(data, bp.GRASPS_GT, "LineStrips3D:strips")
    assert len(gt_rows) == 1 and len(gt_rows[0]["LineStrips3D:strips"]) == 4 * len(frame.gt)
    col_rows = [r for r in _rows_with(data, bp.GRASPS_GT, "LineStrips3D:colors") if "decode" in r]
    last = np.asarray(col_rows[-1]["LineStrips3D:colors"].to_pylist(), np.uint32)[::4]
    # the app's uncovered-GT colour: nothing covered by the empty last decode
    assert set(last.tolist()) == {_u32(style.GT_COLOR)}


def test_rerun_rrd_verify_passes(recorded):
    path = recorded[0]
    exe = Path(sys.executable).with_name("rerun")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "rerun_cli"]
    res = subprocess.run(cmd + ["rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "verified without error" in res.stdout + res.stderr


def test_frames_and_decode_timelines(tmp_path):
    f0, raw0 = _scene(0)
    f1, raw1 = _scene(1, n=20)
    path = tmp_path / "two.rrd"
    with Recorder(path, source="two", blueprint=False) as rec:
        rec.log_frame(f0, raw0)  # frame 0
        for _ in range(3):
            rec.log_decode(f0, decode(raw0, f0, BARE), BARE)  # steps 0, 1, 2
        rec.log_decode(f1, decode(raw1, f1, BARE), BARE)  # unseen frame: logged first
        assert rec.frame_index == 1 and rec.step == 3
    data, reader = _read(path)
    assert reader.blueprints() == []
    rgb = _rows_with(data, bp.RGB, "Image:buffer")
    assert [(r["frame"], r["decode"]) for r in rgb] == [(0, 0), (1, 3)]
    kp = _rows_with(data, bp.KPTS_PRED, "Points2D:keypoint_ids")
    assert [(r["frame"], r["decode"]) for r in kp] == [(0, 0), (0, 1), (0, 2), (1, 3)]
    # the new frame empties the previous predictions without a Clear, which would also drop
    # the AnnotationContext that was sent once and still serves frame 1
    resets = [r for r in _rows_with(data, bp.KPTS_PRED, "Points2D:positions") if "Points2D:keypoint_ids" not in r]
    assert [(r["frame"], len(r["Points2D:positions"])) for r in resets] == [(0, 0), (1, 0)]
    assert not any("Clear:is_recursive" in r for r in data[bp.KPTS_PRED])
    assert len(_rows_with(data, bp.KPTS_PRED, "AnnotationContext:context")) == 1
    # frame 1 came without raw outputs: its heatmap is cleared, not left over from frame 0
    assert any("Clear:is_recursive" in r and r["frame"] == 1 for r in data[bp.HEATMAP])
    assert len(_rows_with(data, bp.GRASPS_GT, "LineStrips3D:strips")) == 2


def test_frame_without_ground_truth(tmp_path):
    f, raw = _scene(0)
    f.gt = None
    g = Grasps.empty()
    with Recorder(tmp_path / "nogt.rrd", source="x") as rec:
        rec.log_frame(f, None, 0)
        rec.log_decode(f, g, BARE, None)
    data, _ = _read(tmp_path / "nogt.rrd")
    assert bp.KPTS_PRED in data and "metrics/gsr" not in data and "counts/n_gt" not in data
    assert any("Clear:is_recursive" in r for r in data[bp.GRASPS_GT])


def test_closed_recorder_ignores_logs(tmp_path):
    f, raw = _scene(0)
    rec = Recorder(tmp_path / "c.rrd", source="x", blueprint=False)
    rec.log_frame(f, raw, 0)
    rec.close()
    size = (tmp_path / "c.rrd").stat().st_size
    rec.log_frame(f, raw, 1)
    rec.log_decode(f, Grasps.empty(), BARE)
    rec.close()
    assert rec.closed and (tmp_path / "c.rrd").stat().st_size == size


def test_rrd_option_and_default_paths(tmp_path):
    assert resolve_rrd_option("off", "predict") is None
    assert resolve_rrd_option("OFF", "predict") is None
    p = resolve_rrd_option(None, "demo/color_img_0.png")
    assert p.parent == Path.cwd() / "recordings" and re.fullmatch(r"\d{8}-\d{6}_color_img_0\.rrd", p.name)
    assert resolve_rrd_option("", "eval").parent == Path.cwd() / "recordings"
    assert resolve_rrd_option(str(tmp_path / "x.rrd"), "s") == tmp_path / "x.rrd"
    assert resolve_rrd_option(str(tmp_path / "x"), "s") == tmp_path / "x.rrd"
    d = resolve_rrd_option(str(tmp_path), "generator scene 3")
    assert d.parent == tmp_path and d.name.endswith("_generator-scene-3.rrd")
    a = default_rrd_path("s", directory=tmp_path)
    a.write_bytes(b"")
    assert default_rrd_path("s", directory=tmp_path, when=None) != a  # never overwrites
    assert recorder_for("off", "s") is None
    rec = recorder_for(str(tmp_path / "r.rrd"), "s")
    try:
        assert isinstance(rec, Recorder) and rec.path == tmp_path / "r.rrd" and rec.web_url is None
    finally:
        rec.close()


def test_served_web_viewer_loads_the_live_recording(tmp_path):
    """The bundled web viewer, opened from Recorder.web_url in headless Chromium, starts and
    connects to the recording being written (its viewer state names our recording id)."""
    from playwright.sync_api import sync_playwright

    from devkit.browser import launch_chromium

    f, raw = _scene(0)
    rec = Recorder(tmp_path / "live.rrd", source="live", serve_web=True)
    try:
        assert rec.web_url.startswith("http://127.0.0.1:") and "url=rerun%2Bhttp" in rec.web_url
        rec.log_frame(f, raw, 0)
        rec.log_decode(f, decode(raw, f, BARE), BARE)
        rec.flush()
        with sync_playwright() as p:
            browser = launch_chromium(p)
            try:
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(rec.web_url, wait_until="load", timeout=60_000)
                page.wait_for_function("() => window._handle !== undefined", timeout=120_000)  # app started
                assert "visible" in page.evaluate("() => document.getElementById('the_canvas_id').className")
                # viewer_state() is the viewer's serialized state; it lists the open recordings.
                page.wait_for_function(
                    "(rid) => { const s = window._handle.viewer_state();"
                    " return s && String.fromCharCode(...s).includes(rid); }",
                    arg=rec.recording_id, timeout=60_000,
                )
                assert not page.evaluate("() => window._handle.has_panicked()")
            finally:
                browser.close()
    finally:
        rec.close()
    assert (tmp_path / "live.rrd").stat().st_size > 0  # the file sink kept writing alongside


def test_concurrent_callers_are_serialised(tmp_path):
    """viser calls back from worker threads: concurrent log calls must not interleave."""
    import threading

    f, raw = _scene(0)
    g = decode(raw, f, BARE.with_(topk=5))
    path = tmp_path / "threads.rrd"
    with Recorder(path, source="threads", blueprint=False) as rec:
        rec.log_frame(f, raw, 0)
        workers = [threading.Thread(target=lambda: [rec.log_decode(f, g, BARE.with_(topk=5)) for _ in range(15)])
                   for _ in range(3)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        assert rec.step == 44
    data, _ = _read(path)
    rows = _rows_with(data, bp.KPTS_PRED, "Points2D:keypoint_ids")
    assert sorted(r["decode"] for r in rows) == list(range(45))  # every step once, none lost
    assert all(len(r["Points2D:positions"]) == 20 for r in rows)


def _u32(rgb) -> int:
    r, g, b = (int(v) for v in rgb)
    return (r << 24) | (g << 16) | (b << 8) | 0xFF


def test_heatmap_layer_colours_and_alpha():
    """The recording's heatmap layer is style.heatmap_rgba (the app's colouring), normalised to the peak."""
    hm = np.zeros((9, 6, 8), np.float32)
    hm[3, 1:5, 2:7] = 0.2  # a weak plateau in one class (upsampled exactly inside)
    hm[7, 4, 1] = 0.1
    over = style.heatmap_rgba(hm.max(axis=0), (32, 24), normalize=True)
    assert over.shape == (24, 32, 4) and over.dtype == np.uint8
    assert over[0, 0, 3] == 0  # no score: fully transparent
    np.testing.assert_array_equal(over[10, 16, :3], style.HEAT_LUT[255])  # the peak spans the whole scale
    assert over[10, 16, 3] == round(255 * style.HEAT_ALPHA) and 0 < over[17, 5, 3] < over[10, 16, 3]
    raw = style.heatmap_rgba(hm.max(axis=0), (32, 24))  # absolute scale
    np.testing.assert_array_equal(raw[10, 16, :3], style.HEAT_LUT[51])  # 0.2 * 255
    assert raw[10, 16, 3] == round(255 * style.HEAT_ALPHA * 0.2**0.35)


def test_recording_heatmap_is_the_apps_colouring(recorded):
    path, frame, raw, computed, data, reader = recorded
    row = _rows_with(data, bp.HEATMAP, "Image:buffer")[0]
    img = np.asarray(row["Image:buffer"].to_pylist()[0], np.uint8).reshape(H, W, 4)
    np.testing.assert_array_equal(img, style.heatmap_rgba(raw.hm.max(axis=0), (W, H), normalize=True, smooth=False))


def test_predict_and_eval_commands_write_recordings(tmp_path):
    """`kgn-viz predict --rrd PATH` records the frame and its decode; `--rrd off` writes nothing;
    `kgn-viz eval --rrd PATH` records every view."""
    import json as _json

    from typer.testing import CliRunner

    from kgn_viz.commands.cli import app
    from kgn_viz.io.npz import save_npz
    from kgn_viz.network.predictor import DEFAULT_CHECKPOINT

    f, _ = _scene(0)
    npz = save_npz(f, tmp_path / "scene" / "view_0.npz")
    out = tmp_path / "pred.rrd"
    r = CliRunner().invoke(app, ["predict", str(npz), "--checkpoint", str(DEFAULT_CHECKPOINT), "--threshold", "0.05",
                                 "--rrd", str(out)])
    assert r.exit_code == 0, r.output
    assert f"wrote {out}" in r.output
    data, reader = _read(out)
    kp = _rows_with(data, bp.KPTS_PRED, "Points2D:keypoint_ids")
    n = int(re.search(r"(\d+) grasps", r.output).group(1))
    assert len(kp) == 1 and len(kp[0]["Points2D:positions"]) == 4 * n
    assert len(_rows_with(data, "metrics/gsr", "Scalars:scalars")) == 1  # the frame has ground truth
    assert _rows_with(data, bp.HEATMAP_STACK, "Tensor:data")  # network outputs were recorded
    r = CliRunner().invoke(app, ["predict", str(npz), "--checkpoint", str(DEFAULT_CHECKPOINT), "--rrd", "off"])
    assert r.exit_code == 0 and "wrote" not in r.output

    data_dir = tmp_path / "data"
    for name, seed in (("scene_a", 1), ("scene_b", 2)):
        save_npz(_scene(seed, n=20)[0], data_dir / name / "view_0.npz")
        (data_dir / name / "scene.json").write_text("{}")  # marks the scene complete
    (data_dir / "split.json").write_text(_json.dumps({"train": [], "test": ["scene_a", "scene_b"], "meta": {}}))
    ev = tmp_path / "eval.rrd"
    r = CliRunner().invoke(app, ["eval", "--data", str(data_dir), "--checkpoint", str(DEFAULT_CHECKPOINT),
                                 "--no-progress", "--paper", "none", "--rrd", str(ev)])
    assert r.exit_code == 0, r.output
    data, _ = _read(ev)
    assert [r["frame"] for r in _rows_with(data, bp.RGB, "Image:buffer")] == [0, 1]
    assert len(_rows_with(data, "metrics/gcr", "Scalars:scalars")) == 2


def test_reference_grasps_use_the_apps_colour(tmp_path):
    """One style: the reference layer is drawn in style.REF_COLOR, the colour the app uses."""
    from kgn_viz.app import colors as app_colors

    assert app_colors.REF_COLOR is style.REF_COLOR and app_colors.GT_COLOR is style.GT_COLOR
    frame, _ = _scene()
    ref_frame = RGBDFrame(frame.rgb, frame.depth, frame.K, gt=frame.gt, name="ref",
                          reference={"grasp_pose_pred_cam": frame.gt.poses[:3], "widths": frame.gt.widths[:3]})
    with Recorder(tmp_path / "ref.rrd", source="test") as rec:
        rec.log_frame(ref_frame)
    data, _ = _read(tmp_path / "ref.rrd")
    cols = _rows_with(data, bp.GRASPS_REF, "LineStrips3D:colors")[0]["LineStrips3D:colors"].to_pylist()
    assert set(np.asarray(cols, np.uint32).tolist()) == {_u32(style.REF_COLOR)}


# ------------------------------------------------------------------ issue 14: bounded sessions
def _verify(path) -> subprocess.CompletedProcess:
    from kgn_viz.recording.web import rerun_binary

    return subprocess.run([str(rerun_binary()), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)


def test_pause_and_resume_keep_one_file(tmp_path):
    f, raw = _scene(0)
    path = tmp_path / "session.rrd"
    with Recorder(path, source="s") as rec:
        rec.log_frame(f, raw, 0)
        rec.log_decode(f, decode(raw, f, BARE), BARE)
        rec.paused = True
        before = rec.bytes_written()
        for k in (5, 6, 7):
            rec.log_decode(f, decode(raw, f, BARE.with_(topk=k)), BARE.with_(topk=k))
        assert rec.bytes_written() == before and rec.step == 0  # nothing logged while paused
        rec.paused = False
        rec.log_decode(f, decode(raw, f, BARE.with_(topk=9)), BARE.with_(topk=9))
        assert rec.step == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["session.rrd"]
    assert _verify(path).returncode == 0


def test_size_cap_finalises_the_file(tmp_path):
    f, raw = _scene(0)
    path = tmp_path / "capped.rrd"
    cap = 1_500_000
    with Recorder(path, source="s", max_bytes=cap) as rec:
        rec.log_frame(f, raw, 0)
        steps = 0
        while not rec.capped and steps < 2000:
            k = 5 + steps % 30
            rec.log_decode(f, decode(raw, f, BARE.with_(topk=k)), BARE.with_(topk=k))
            steps += 1
        assert rec.capped, f"never reached the cap after {steps} decodes ({path.stat().st_size} bytes)"
        size = path.stat().st_size
        rec.log_decode(f, decode(raw, f, BARE.with_(topk=3)), BARE.with_(topk=3))
        rec.log_frame(f, raw, 1)
        assert path.stat().st_size == size  # nothing more after the cap
    assert cap <= size < cap + 300_000, size  # one decode plus the footer past the cap
    assert _verify(path).returncode == 0
    from kgn_viz.io.rrd import load_rrd

    assert load_rrd(path).size == f.size


def test_web_viewer_mid_session_is_loopback_and_stops(tmp_path):
    """Turning the web viewer on keeps the same file; it listens on 127.0.0.1 only and its
    process and gRPC server are gone once turned off."""
    import os
    import socket

    sys.path.insert(0, str(Path(__file__).parent))
    from _net import listening

    f, raw = _scene(0)
    path = tmp_path / "one.rrd"
    with Recorder(path, source="s") as rec:
        rec.log_frame(f, raw, 0)
        rec.log_decode(f, decode(raw, f, BARE), BARE)
        url = rec.start_web()
        viewer = rec.web_viewer
        assert url.startswith("http://127.0.0.1:") and viewer.running
        socks = listening(os.getpid())
        ports = {p for _, p in socks}
        assert viewer.port in ports and int(rec.grpc_url.rsplit(":", 1)[1].split("/")[0]) in ports
        assert all(a in ("127.0.0.1", "::1") for a, _ in socks), socks
        rec.log_decode(f, decode(raw, f, BARE.with_(topk=7)), BARE.with_(topk=7))
        port = viewer.port
        rec.stop_web()
        assert not viewer.running
        with pytest.raises(OSError):
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
        rec.log_decode(f, decode(raw, f, BARE.with_(topk=8)), BARE.with_(topk=8))
        assert rec.step == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.rrd"]
    assert _verify(path).returncode == 0
