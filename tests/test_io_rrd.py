"""load_rrd: .rrd -> RGBDFrame, exact for our own recordings, clear errors for bad files."""

from __future__ import annotations

import numpy as np
import pytest
import rerun as rr

from kgn_viz.conventions import DEFAULT_K
from kgn_viz.io.sources import find_demo_dir
from kgn_viz.io.frames import load_frame
from kgn_viz.io.rrd import load_rrd
from kgn_viz.recording.recorder import Recorder, save_rrd
from kgn_viz.types import DecodeParams, FrameError, GroundTruth, Grasps, RawOutputs, RGBDFrame

W, H = 160, 120
K = DEFAULT_K * np.array([[0.25], [0.25], [1.0]])


def _frame(seed=0, gt=True, name="view"):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    # full-precision random floats: any rounding on the way would show
    depth = rng.uniform(0.3, 1.5, (H, W)).astype(np.float32)
    depth[rng.random((H, W)) < 0.1] = 0.0
    g = None
    if gt:
        poses = np.tile(np.eye(4), (5, 1, 1))
        poses[:, :3, 3] = rng.uniform(-0.1, 0.1, (5, 3)) + [0, 0, 0.7]
        g = GroundTruth(poses, rng.uniform(0.01, 0.09, 5), [0, 0, 1, 1, 1], ["ring", "stick"])
    return RGBDFrame(rgb, depth, K * (1 + 1e-7 * rng.random()), gt=g, name=name)


def test_round_trip_is_lossless(tmp_path):
    f = _frame()
    p = save_rrd(f, tmp_path / "one.rrd")
    g = load_rrd(p)
    np.testing.assert_array_equal(g.rgb, f.rgb)
    assert g.depth.dtype == np.float32 and g.depth.tobytes() == f.depth.tobytes()  # bit-exact
    np.testing.assert_array_equal(g.K, f.K)  # the float64 twin, not the float32 Pinhole
    assert g.name == "view"
    np.testing.assert_array_equal(g.gt.poses, f.gt.poses)
    np.testing.assert_array_equal(g.gt.widths, f.gt.widths)
    np.testing.assert_array_equal(g.gt.object_ids, f.gt.object_ids)
    assert g.gt.object_types == ["ring", "stick"]


def test_load_frame_dispatches_rrd(tmp_path):
    f = _frame(gt=False)
    save_rrd(f, tmp_path / "x.rrd")
    g = load_frame(tmp_path / "x.rrd")
    assert g.gt is None and g.depth.tobytes() == f.depth.tobytes()
    assert g.meta["format"] == "rrd"


def test_latest_frame_of_a_session(tmp_path):
    frames = [_frame(i, name=f"f{i}") for i in range(3)]
    frames[2].gt = None
    raw = RawOutputs(hm=np.zeros((9, H // 4, W // 4), np.float32), reg=np.zeros((2, H // 4, W // 4)),
                     w=np.zeros((9, H // 4, W // 4)), kpt={}, scale=4.0)
    with Recorder(tmp_path / "s.rrd", source="s") as rec:
        for i, f in enumerate(frames):
            rec.log_frame(f, raw, i)
            rec.log_decode(f, Grasps.empty(), DecodeParams())
    g = load_rrd(tmp_path / "s.rrd")
    assert g.name == "f2" and g.meta["rrd_time"] == {"frame": 2}
    assert g.rgb.tobytes() == frames[2].rgb.tobytes() and g.depth.tobytes() == frames[2].depth.tobytes()
    assert g.gt is None  # frame 1's ground truth was cleared when frame 2 came without any
    g1 = load_rrd(tmp_path / "s.rrd", frame_index=1)
    assert g1.name == "f1" and g1.depth.tobytes() == frames[1].depth.tobytes()
    np.testing.assert_array_equal(g1.gt.poses, frames[1].gt.poses)
    with pytest.raises(FrameError, match="frame <= -1"):
        load_rrd(tmp_path / "s.rrd", frame_index=-1)


def _foreign(path, *, depth=True, pinhole=True, image="raw"):
    """A recording written with plain rerun calls and other entity names, like another tool's."""
    f = _frame(gt=False)
    if image == "jpeg":  # a smooth picture, so JPEG's loss stays small
        v, u = np.mgrid[0:H, 0:W]
        f.rgb = np.stack([u * 255 // W, v * 255 // H, (u + v) * 255 // (W + H)], -1).astype(np.uint8)
    rec = rr.RecordingStream("other-tool", recording_id="x")
    rec.save(path)
    rec.set_time("tick", sequence=5)
    if pinhole:
        rec.log("cam", rr.Pinhole(image_from_camera=f.K, resolution=[W, H]))
    if image == "raw":
        rec.log("cam/color", rr.Image(f.rgb[..., ::-1].copy(), color_model="BGR"))
    elif image == "jpeg":
        rec.log("cam/color", rr.Image(f.rgb).compress(jpeg_quality=95))
    if depth:
        mm = np.round(f.depth * 1000).astype(np.uint16)
        rec.log("cam/depth", rr.DepthImage(mm, meter=1000.0))
    rec.disconnect()
    return f


def test_foreign_recording_with_millimetre_depth(tmp_path):
    f = _foreign(tmp_path / "o.rrd")
    g = load_rrd(tmp_path / "o.rrd")
    np.testing.assert_array_equal(g.rgb, f.rgb)  # BGR converted
    np.testing.assert_allclose(g.depth, np.round(f.depth * 1000) / 1000, atol=1e-6)
    np.testing.assert_allclose(g.K, f.K, rtol=1e-6)  # float32 Pinhole only
    assert g.meta["rrd_entities"] == {"rgb": "cam/color", "depth": "cam/depth", "pinhole": "cam"}


def test_foreign_recording_with_jpeg_image(tmp_path):
    f = _foreign(tmp_path / "j.rrd", image="jpeg")
    g = load_rrd(tmp_path / "j.rrd")
    assert g.rgb.shape == f.rgb.shape and g.rgb.dtype == np.uint8
    assert np.abs(g.rgb.astype(int) - f.rgb.astype(int)).mean() < 3  # lossy but the same image


@pytest.mark.parametrize("missing,word", [("depth", "DepthImage"), ("pinhole", "Pinhole"), ("image", "RGB Image")])
def test_missing_entities_are_named(tmp_path, missing, word):
    kw = {"depth": {"depth": False}, "pinhole": {"pinhole": False}, "image": {"image": None}}[missing]
    _foreign(tmp_path / "m.rrd", **kw)
    with pytest.raises(FrameError, match=word) as e:
        load_rrd(tmp_path / "m.rrd")
    assert "m.rrd" in str(e.value) and "entities with image or camera data" in str(e.value)


@pytest.mark.parametrize("frac", [0.02, 0.5, 0.97])
def test_truncated_file_is_a_clear_error(tmp_path, frac):
    p = save_rrd(_frame(), tmp_path / "full.rrd")
    data = p.read_bytes()
    t = tmp_path / "cut.rrd"
    t.write_bytes(data[: int(len(data) * frac)])
    with pytest.raises(FrameError, match="truncated"):
        load_rrd(t)
    with pytest.raises(FrameError, match="truncated"):
        load_frame(t)


def test_a_file_cut_between_two_messages_says_it_may_be_truncated(tmp_path):
    """A cut that lands on a message boundary reads without error but holds no image: the message says the footer is
    missing (as while rerun still writes the file), which a complete file of the same content does not."""
    rec = rr.RecordingStream("other-tool", recording_id="cut")
    rec.save(tmp_path / "open.rrd")
    rec.log("cam", rr.Pinhole(image_from_camera=K, resolution=[W, H]))
    rec.flush()  # on disk, no footer yet
    with pytest.raises(FrameError, match="no RGB Image.*no footer: it may be truncated"):
        load_rrd(tmp_path / "open.rrd")
    rec.disconnect()  # the footer written
    with pytest.raises(FrameError, match="no RGB Image") as e:
        load_rrd(tmp_path / "open.rrd")
    assert "footer" not in str(e.value)


def test_not_an_rrd_and_no_file(tmp_path):
    p = tmp_path / "junk.rrd"
    p.write_bytes(b"hello, this is not a rerun file" * 10)
    with pytest.raises(FrameError, match="junk.rrd"):
        load_rrd(p)
    with pytest.raises(FrameError, match="no such file"):
        load_rrd(tmp_path / "absent.rrd")


def test_mismatched_sizes_are_rejected(tmp_path):
    rec = rr.RecordingStream("other-tool", recording_id="y")
    rec.save(tmp_path / "bad.rrd")
    rec.log("cam", rr.Pinhole(image_from_camera=K, resolution=[W, H]))
    rec.log("cam/color", rr.Image(np.zeros((H, W, 3), np.uint8)))
    rec.log("cam/depth", rr.DepthImage(np.ones((H // 2, W // 2), np.float32), meter=1.0))
    rec.disconnect()
    with pytest.raises(FrameError, match="depth image"):
        load_rrd(tmp_path / "bad.rrd")


def test_jpeg_rgb_option_keeps_depth_exact(tmp_path):
    f = _frame()
    v, u = np.mgrid[0:H, 0:W]
    f.rgb = np.stack([u * 255 // W, v * 255 // H, (u + v) * 255 // (W + H)], -1).astype(np.uint8)
    with Recorder(tmp_path / "j.rrd", source="j", rgb_jpeg_quality=90, blueprint=False) as rec:
        rec.log_frame(f, None, 0)
    g = load_rrd(tmp_path / "j.rrd")
    assert np.abs(g.rgb.astype(int) - f.rgb.astype(int)).mean() < 3
    assert g.depth.tobytes() == f.depth.tobytes()
    assert (tmp_path / "j.rrd").stat().st_size < save_rrd(f, tmp_path / "raw.rrd").stat().st_size


@pytest.mark.skipif(find_demo_dir() is None, reason="KGN demo frames not found (set KGN_VIZ_DEMO_DIR)")
def test_kgn_demo_frame_records_its_reference_grasps(tmp_path):
    from kgn_viz.evaluate.reference import reference_grasps
    from kgn_viz.recording.recorder import gripper_segments
    from rerun.chunk import RrdReader

    f = load_frame(find_demo_dir() / "color_img_0.png")
    ref = reference_grasps(f)
    p = save_rrd(f, tmp_path / "demo.rrd")
    strips = [ch.to_record_batch().column("LineStrips3D:strips")[0].as_py()
              for ch in RrdReader(p).stream() if ch.entity_path == "/world/grasps/reference"
              and "LineStrips3D:strips" in ch.to_record_batch().schema.names]
    assert len(strips) == 1 and len(strips[0]) == 4 * len(ref) > 0
    np.testing.assert_allclose(np.asarray(strips[0]).reshape(-1, 2, 3), gripper_segments(ref.poses, ref.widths), atol=1e-6)
    g = load_rrd(p)  # the real frame round-trips exactly too
    assert g.depth.tobytes() == f.depth.tobytes() and g.rgb.tobytes() == f.rgb.tobytes()
    np.testing.assert_array_equal(g.K, f.K)
