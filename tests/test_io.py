"""RGB-D file formats: every loader round-trips, the real KGN demo frames load, bad input is named."""

from __future__ import annotations

import io as _io
import json
import os
import sys
import types
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from kgn_viz.io import frames as kio
from kgn_viz.evaluate.reference import reference_grasps
from kgn_viz.io.frames import FrameError, load_frame, save_frame
from kgn_viz.io.sources import find_demo_dir, list_sources
from kgn_viz.io.uploads import load_bytes
from kgn_viz.limits import DEFAULT_LIMITS
from kgn_viz.io.npz import save_npz
from kgn_viz.settings import REPO_ROOT
from kgn_viz.types import GroundTruth, RGBDFrame

H, W = 24, 32
K0 = np.array([[61.6365, 0.0, 15.0259], [0.0, 61.6203, 11.66], [0.0, 0.0, 1.0]])


def make_frame(seed: int = 0, mm: bool = False, with_gt: bool = True) -> RGBDFrame:
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    depth = rng.uniform(0.3, 2.5, (H, W))
    if mm:
        depth = np.round(depth * 1000) / 1000
    depth[:3, :5] = 0.0  # missing pixels
    gt = None
    seg = None
    if with_gt:
        poses = np.tile(np.eye(4), (3, 1, 1))
        poses[:, :3, 3] = rng.uniform(-0.1, 0.1, (3, 3)) + [0, 0, 0.7]
        gt = GroundTruth(poses, [0.03, 0.05, 0.07], [0, 0, 1], ["cuboid", "ring"])
        seg = rng.integers(-1, 2, (H, W)).astype(np.int32)
    return RGBDFrame(rgb=rgb, depth=depth.astype(np.float32), K=K0.copy(), gt=gt, seg=seg, name="toy",
                     meta={"scene": "s0", "view": 2})


def demo_reference(n: int = 5, seed: int = 1) -> dict:
    rng = np.random.default_rng(seed)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, 3] = rng.uniform(0, 1, (n, 3))
    return {
        "grasp_pose_pred_cam": poses,
        "widths": rng.uniform(0.01, 0.1, n),
        "reproj_errors": rng.uniform(0, 3, n).astype(np.float32),
        "center_scores": rng.uniform(0.3, 1, n),
        "select_idx": np.array(2),
    }


def assert_same_image(a: RGBDFrame, b: RGBDFrame, depth_atol: float = 0.0) -> None:
    np.testing.assert_array_equal(a.rgb, b.rgb)
    assert b.depth.dtype == np.float32 and b.depth.shape == a.depth.shape
    np.testing.assert_allclose(b.depth, a.depth, rtol=0, atol=depth_atol)
    np.testing.assert_array_equal(b.depth == 0, a.depth == 0)
    np.testing.assert_allclose(b.K, a.K, rtol=0, atol=1e-12)


def write_trio(tmp: Path, stem: str = "cam", rgb=None, depth_u16=None, spec=None) -> Path:
    rgb = np.full((H, W, 3), 100, np.uint8) if rgb is None else rgb
    depth_u16 = np.full((H, W), 800, np.uint16) if depth_u16 is None else depth_u16
    cv2.imwrite(str(tmp / f"{stem}.png"), rgb[..., ::-1])
    cv2.imwrite(str(tmp / f"{stem}_depth.png"), depth_u16)
    if spec is not False:
        spec = {"fx": 60.0, "fy": 60.0, "cx": 16.0, "cy": 12.0} if spec is None else spec
        (tmp / f"{stem}_intrinsics.json").write_text(json.dumps(spec))
    return tmp / f"{stem}.png"


def write_demo(tmp: Path, i: int = 0, depth=None, poses: dict | None = None) -> Path:
    cv2.imwrite(str(tmp / f"color_img_{i}.png"), np.full((H, W, 3), 50, np.uint8))
    np.save(tmp / f"depth_raw_{i}.npy", np.full((H, W), 0.7) if depth is None else depth)
    np.savez(tmp / f"poses_{i}.npz", **({"intrinsic": K0} if poses is None else poses))
    return tmp / f"color_img_{i}.png"


# ------------------------------------------------------------------------------------ round trips
def test_npz_round_trip_keeps_everything(tmp_path):
    f = make_frame()
    f.reference = demo_reference()
    p = save_frame(f, tmp_path / "view.npz")
    g = load_frame(p)
    assert_same_image(f, g)
    np.testing.assert_array_equal(g.gt.poses, f.gt.poses)
    np.testing.assert_array_equal(g.gt.widths, f.gt.widths)
    np.testing.assert_array_equal(g.gt.object_ids, f.gt.object_ids)
    assert g.gt.object_types == ["cuboid", "ring"]
    np.testing.assert_array_equal(g.seg, f.seg)
    assert g.name == "toy"
    assert g.meta["scene"] == "s0" and g.meta["view"] == 2 and g.meta["format"] == "npz"
    assert set(g.reference) == set(f.reference)
    for k, v in f.reference.items():
        np.testing.assert_array_equal(g.reference[k], v)
    # loader bookkeeping (source/format) is not written back on re-save
    save_frame(g, tmp_path / "again.npz")
    with np.load(tmp_path / "again.npz") as z:
        assert "source" not in json.loads(str(z["meta_json"]))


def test_npz_without_ground_truth(tmp_path):
    f = make_frame(with_gt=False)
    g = load_frame(save_frame(f, tmp_path / "plain.npz"))
    assert g.gt is None and g.seg is None and g.reference is None
    assert_same_image(f, g)


@pytest.mark.parametrize("via", ["color", "depth", "json"])
def test_png_trio_round_trip_exact_to_1mm(tmp_path, via):
    f = make_frame(mm=True)
    color = save_frame(f, tmp_path / "shot.png")
    assert color == tmp_path / "shot.png"
    assert {p.name for p in tmp_path.iterdir()} == {"shot.png", "shot_depth.png", "shot_intrinsics.json"}
    raw = cv2.imread(str(tmp_path / "shot_depth.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.ndim == 2
    path = {"color": color, "depth": tmp_path / "shot_depth.png", "json": tmp_path / "shot_intrinsics.json"}[via]
    g = load_frame(path)
    assert_same_image(f, g, depth_atol=1e-6)  # millimetre depths come back exactly (float32 rounding only)
    np.testing.assert_array_equal(np.rint(g.depth.astype(np.float64) * 1000), np.rint(f.depth.astype(np.float64) * 1000))
    assert g.meta["format"] == "png_trio" and g.meta["depth_scale"] == 0.001 and g.name == "shot"


def test_png_trio_quantises_to_half_a_millimetre(tmp_path):
    f = make_frame(mm=False)
    g = load_frame(save_frame(f, tmp_path / "a.png"))
    assert np.abs(g.depth - f.depth).max() <= 0.0005 + 1e-6


def test_jpeg_trio_depth_exact_colour_close(tmp_path):
    f = make_frame(mm=True)
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:, : W // 2] = (200, 30, 30)  # flat regions survive JPEG; also catches an RGB/BGR swap
    rgb[:, W // 2 :] = (30, 30, 200)
    f.rgb = rgb
    color = save_frame(f, tmp_path / "a.jpg")
    assert color.name == "a.jpg"
    g = load_frame(color)
    np.testing.assert_allclose(g.depth, f.depth, atol=1e-6)
    assert np.abs(g.rgb.astype(int) - f.rgb.astype(int)).mean() < 4
    assert g.rgb[0, 0, 0] > 150 and g.rgb[0, -1, 2] > 150


def test_depth_scale_from_json_and_override(tmp_path):
    f = make_frame(mm=True)
    f.depth = np.clip(f.depth, 0, 6.0)
    color = save_frame(f, tmp_path / "fine.png", depth_scale=0.0001)  # 0.1 mm units
    spec = json.loads((tmp_path / "fine_intrinsics.json").read_text())
    assert spec["depth_scale"] == 0.0001 and spec["K"] == f.K.tolist()
    g = load_frame(color)  # the JSON's depth_scale is used
    np.testing.assert_allclose(g.depth, f.depth, atol=1e-6)
    g2 = load_frame(color, depth_scale=0.001)  # an explicit scale wins
    np.testing.assert_allclose(g2.depth, f.depth * 10, atol=1e-5)


def test_manifest_round_trip(tmp_path):
    f = make_frame(mm=True)
    m = save_frame(f, tmp_path / "view7.json")
    spec = json.loads(m.read_text())
    assert spec["color"] == "view7.png" and spec["depth"] == "view7_depth.png"
    g = load_frame(m)
    assert_same_image(f, g, depth_atol=1e-6)
    assert g.meta["format"] == "manifest"


def test_manifest_names_arbitrary_files(tmp_path):
    cv2.imwrite(str(tmp_path / "rgb_0001.jpg"), np.full((H, W, 3), 90, np.uint8))
    cv2.imwrite(str(tmp_path / "d_0001.png"), np.full((H, W), 1234, np.uint16))
    (tmp_path / "cam.json").write_text(json.dumps(
        {"color": "rgb_0001.jpg", "depth": "d_0001.png", "K": K0.tolist(), "depth_scale": 0.0005}))
    g = load_frame(tmp_path / "cam.json")
    np.testing.assert_allclose(g.depth, 0.617, atol=1e-6)
    np.testing.assert_array_equal(g.K, K0)


@pytest.mark.parametrize("target", ["folder", "color_img_3.png", "depth_raw_3.npy", "poses_3.npz"])
def test_demo_layout_round_trip(tmp_path, target):
    f = make_frame(with_gt=False)
    f.reference = demo_reference()
    out = tmp_path / "demo"
    save_frame(f, out if target == "folder" else out / target, index=3)
    assert {p.name for p in out.iterdir()} == {"color_img_3.png", "depth_raw_3.npy", "poses_3.npz"}
    assert np.load(out / "depth_raw_3.npy").dtype == np.float64
    for src in [out / "color_img_3.png", out / "depth_raw_3.npy", out / "poses_3.npz"]:
        g = load_frame(src)
        assert_same_image(f, g)
        assert g.name == "demo_3" and g.meta["format"] == "kgn_demo"
        for k, v in f.reference.items():
            np.testing.assert_array_equal(g.reference[k], v)
    g = load_frame(out, index=3)
    assert_same_image(f, g)


def test_our_npz_named_like_demo_poses_loads_as_ours(tmp_path):
    f = make_frame()
    save_npz(f, tmp_path / "poses_0.npz")
    g = load_frame(tmp_path / "poses_0.npz")
    assert g.meta["format"] == "npz" and g.gt is not None


def test_intrinsics_override(tmp_path):
    color = write_trio(tmp_path, spec=False)
    g = load_frame(color, intrinsics={"K": K0.tolist()})
    np.testing.assert_array_equal(g.K, K0)
    (tmp_path / "other.json").write_text(json.dumps({"fx": 41.0, "fy": 42.0, "cx": 3.0, "cy": 4.0}))
    g = load_frame(color, intrinsics=tmp_path / "other.json")
    np.testing.assert_array_equal(g.K, [[41, 0, 3], [0, 42, 4], [0, 0, 1]])
    p = save_frame(make_frame(), tmp_path / "v.npz")
    K2 = K0 * [[2, 1, 1], [1, 2, 1], [1, 1, 1]]
    np.testing.assert_array_equal(load_frame(p, intrinsics=K2).K, K2)


def test_load_bytes_npz_and_zip(tmp_path):
    f = make_frame()
    p = save_frame(f, tmp_path / "up.npz")
    g = load_bytes("C:\\Users\\me\\up.npz", p.read_bytes())
    assert_same_image(f, g)
    assert g.gt is not None and g.meta["source"] == "upload:up.npz"

    f2 = make_frame(seed=3, mm=True)
    save_frame(f2, tmp_path / "t" / "pic.png")
    buf = _io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for q in (tmp_path / "t").iterdir():
            zf.write(q, f"inner/{q.name}")
    g2 = load_bytes("pic.zip", buf.getvalue())
    assert_same_image(f2, g2, depth_atol=1e-6)


def test_rrd_dispatches_to_io_rrd(tmp_path, monkeypatch):
    p = tmp_path / "run.rrd"
    p.write_bytes(b"not really rerun")
    seen = []
    fake = types.ModuleType("kgn_viz.io.rrd")
    fake.load_rrd = lambda path, **kw: seen.append(Path(path)) or make_frame()
    monkeypatch.setitem(sys.modules, "kgn_viz.io.rrd", fake)
    g = load_frame(p)
    assert seen == [p] and g.meta["format"] == "rrd"
    assert load_bytes("run.rrd", p.read_bytes()).name == "toy"


def test_rrd_without_reader_is_a_frame_error(tmp_path, monkeypatch):
    p = tmp_path / "run.rrd"
    p.write_bytes(b"x")
    monkeypatch.setitem(sys.modules, "kgn_viz.io.rrd", None)  # import fails
    with pytest.raises(FrameError, match=r"run\.rrd: \.rrd support is not available"):
        load_frame(p)


def test_rrd_reader_errors_are_frame_errors(tmp_path, monkeypatch):
    p = tmp_path / "bad.rrd"
    p.write_bytes(b"x")
    fake = types.ModuleType("kgn_viz.io.rrd")

    def boom(path, **kw):
        raise RuntimeError("decoder exploded")

    fake.load_rrd = boom
    monkeypatch.setitem(sys.modules, "kgn_viz.io.rrd", fake)
    with pytest.raises(FrameError, match="bad.rrd: not a readable rerun recording.*decoder exploded"):
        load_frame(p)


# ------------------------------------------------------------------------------------ real KGN demo
DEMO = find_demo_dir()
needs_demo = pytest.mark.skipif(DEMO is None, reason="KGN demo frames not found (set KGN_VIZ_DEMO_DIR)")


@needs_demo
@pytest.mark.parametrize("i,n", [(0, 69), (1, 28)])
def test_real_demo_frames(i, n):
    f = load_frame(DEMO / f"color_img_{i}.png")
    assert f.rgb.shape == (480, 640, 3) and f.rgb.dtype == np.uint8
    assert f.depth.shape == (480, 640) and f.depth.dtype == np.float32
    raw = np.load(DEMO / f"depth_raw_{i}.npy")
    np.testing.assert_array_equal(f.depth, raw.astype(np.float32))
    np.testing.assert_array_equal(f.rgb, cv2.imread(str(DEMO / f"color_img_{i}.png"))[..., ::-1])  # BGR -> RGB
    with np.load(DEMO / f"poses_{i}.npz") as z:
        np.testing.assert_array_equal(f.K, z["intrinsic"])
        ref = f.reference
        assert ref["grasp_pose_pred_cam"].shape == (n, 4, 4)
        for k in ("widths", "reproj_errors", "center_scores"):
            assert ref[k].shape == (n,)
            np.testing.assert_array_equal(ref[k], z[k])
    assert "intrinsic" not in ref
    # predictions are camera-frame poses in front of the camera with proper rotations
    P = ref["grasp_pose_pred_cam"]
    assert np.all(P[:, 2, 3] > 0.2)
    np.testing.assert_allclose(np.linalg.det(P[:, :3, :3]), 1.0, atol=1e-4)
    # folder + index gives the same frame
    g = load_frame(DEMO, index=i)
    np.testing.assert_array_equal(g.depth, f.depth)


@needs_demo
def test_real_demo_reference_as_grasps():
    f = load_frame(DEMO / "color_img_0.png")
    g = reference_grasps(f)
    assert len(g) == 69 and g.keypoints.shape == (69, 4, 2) and g.centers.shape == (69, 2)
    np.testing.assert_array_equal(g.scores, f.reference["center_scores"])
    np.testing.assert_array_equal(g.reproj_errors, f.reference["reproj_errors"].astype(np.float64))
    # the stored camera-frame predictions project into the image, onto the measured surface
    u = np.round(g.centers).astype(int)
    assert np.all((u[:, 0] >= 0) & (u[:, 0] < 640) & (u[:, 1] >= 0) & (u[:, 1] < 480))
    dz = g.poses[:, 2, 3] - f.depth[u[:, 1], u[:, 0]]
    assert abs(np.median(dz)) < 0.03
    assert np.all((g.classes >= 0) & (g.classes < 9))
    assert reference_grasps(make_frame()) is None


@needs_demo
def test_real_demo_to_npz_keeps_reference(tmp_path):
    f = load_frame(DEMO / "poses_0.npz")
    g = load_frame(save_frame(f, tmp_path / "demo0.npz"))
    assert_same_image(f, g)
    np.testing.assert_array_equal(g.reference["grasp_pose_pred_cam"], f.reference["grasp_pose_pred_cam"])


# ------------------------------------------------------------------------------------ list_sources
def test_list_sources(tmp_path, monkeypatch):
    rec = tmp_path / "recordings"
    (rec / "sub").mkdir(parents=True)
    save_frame(make_frame(), rec / "scene.npz")
    (rec / "run.rrd").write_bytes(b"x")
    save_frame(make_frame(mm=True), rec / "sub" / "shot.png")
    save_frame(make_frame(mm=True), rec / "m.json")
    (rec / "notes.txt").write_text("hi")
    cv2.imwrite(str(rec / "lonely.png"), np.zeros((4, 4, 3), np.uint8))  # no depth: not a frame
    demo = tmp_path / "demo"
    demo.mkdir()
    write_demo(demo, 0)
    write_demo(demo, 1)
    (demo / "color_img_2.png").write_bytes(b"incomplete frame")
    monkeypatch.setenv("KGN_VIZ_DEMO_DIR", str(demo))
    for age, name in enumerate(["run.rrd", "sub/shot.png", "scene.npz", "m.json"]):  # newest first
        os.utime(rec / name, (1.7e9 - age * 60, 1.7e9 - age * 60))
    got = list_sources(recordings_dir=rec)
    assert got == [
        ("recordings/run.rrd", rec / "run.rrd"),
        ("recordings/sub/shot.png", rec / "sub" / "shot.png"),
        ("recordings/scene.npz", rec / "scene.npz"),
        ("recordings/m.json", rec / "m.json"),
        ("KGN demo frame 0", demo / "color_img_0.png"),
        ("KGN demo frame 1", demo / "color_img_1.png"),
    ]
    for label, p in got:
        if p.suffix != ".rrd":
            load_frame(p)  # every listed non-rrd source opens


def test_list_sources_absent_folders(tmp_path, monkeypatch):
    monkeypatch.setenv("KGN_VIZ_DEMO_DIR", str(tmp_path / "nope"))
    assert list_sources(recordings_dir=tmp_path / "missing") == []


def test_list_sources_default_finds_the_shipped_demo(monkeypatch):
    """The repository stands alone: its own assets/kgn_demo feeds the app's file list."""
    monkeypatch.delenv("KGN_VIZ_DEMO_DIR", raising=False)
    labels = dict(list_sources())
    assert labels["KGN demo frame 0"] == REPO_ROOT / "assets" / "kgn_demo" / "color_img_0.png"
    assert labels["KGN demo frame 1"].name == "color_img_1.png"
    assert (REPO_ROOT / "assets" / "kgn_demo" / "NOTICE.md").is_file()  # origin and licence


# ------------------------------------------------------------------------------------ bad input
def test_missing_file(tmp_path):
    with pytest.raises(FrameError, match=r"nothere\.npz: file not found"):
        load_frame(tmp_path / "nothere.npz")


def test_unknown_type(tmp_path):
    p = tmp_path / "cloud.ply"
    p.write_text("ply")
    with pytest.raises(FrameError, match=r"cloud\.ply: unknown file type '\.ply'; supported: \.npz .*\.rrd"):
        load_frame(p)
    with pytest.raises(FrameError, match="unknown file type"):
        load_bytes("cloud.ply", b"ply")


def test_trio_rgb_and_depth_different_sizes(tmp_path):
    color = write_trio(tmp_path, depth_u16=np.full((H // 2, W // 2), 800, np.uint16))
    with pytest.raises(FrameError, match=r"cam\.png is 32x24 but cam_depth\.png is 16x12: RGB and depth must be the same size"):
        load_frame(color)


def test_npz_rgb_and_depth_different_sizes(tmp_path):
    p = tmp_path / "bad.npz"
    np.savez(p, rgb=np.zeros((H, W, 3), np.uint8), depth=np.ones((12, 16), np.float32), K=K0)
    with pytest.raises(FrameError, match=r"bad\.npz: rgb is 32x24 but depth is 16x12"):
        load_frame(p)


def test_demo_rgb_and_depth_different_sizes(tmp_path):
    write_demo(tmp_path, depth=np.full((10, 10), 0.7))
    with pytest.raises(FrameError, match=r"KGN demo frame 0 .*rgb is 32x24 but depth is 10x10"):
        load_frame(tmp_path / "color_img_0.png")


@pytest.mark.parametrize("spec,msg", [
    ({"K": [[1, 0, 0], [0, 1, 0]]}, r"cam_intrinsics\.json: K must be 3 x 3, got shape \(2, 3\)"),
    ({"K": list(range(9))}, r"K must be 3 x 3, got shape \(9,\)"),  # flat lists are not reshaped
    ({"K": [[1, 0], [0, 1, 0], [0, 0, 1]]}, r"\"K\" must be a 3 x 3 list of numbers"),
    ({"fx": float("nan"), "fy": 60, "cx": 16, "cy": 12}, "K has NaN or infinite entries"),
    ({"K": [[60, 0, 16], [0, float("inf"), 12], [0, 0, 1]]}, "K has NaN or infinite entries"),
    ({"fx": 60, "fy": 60}, r"intrinsics need \"K\" \(3 x 3\) or all of \"fx\", \"fy\", \"cx\", \"cy\""),
    ({"fx": "big", "fy": 60, "cx": 16, "cy": 12}, "fx, fy, cx, cy must be numbers"),
    ({"fx": -60, "fy": 60, "cx": 16, "cy": 12}, "K must have positive focal lengths"),
    ({"fx": 60, "fy": 60, "cx": 16, "cy": 12, "width": 640, "height": 480},
     r"intrinsics are for 640x480 but cam\.png is 32x24"),
])
def test_bad_intrinsics_json(tmp_path, spec, msg):
    color = write_trio(tmp_path, spec=spec)
    with pytest.raises(FrameError, match=msg):
        load_frame(color)


def test_bad_K_in_npz_and_demo(tmp_path):
    p = tmp_path / "k.npz"
    np.savez(p, rgb=np.zeros((H, W, 3), np.uint8), depth=np.ones((H, W), np.float32), K=np.eye(3, 4))
    with pytest.raises(FrameError, match=r"k\.npz: K must be 3 x 3, got shape \(3, 4\)"):
        load_frame(p)
    Kn = K0.copy()
    Kn[0, 2] = np.nan
    write_demo(tmp_path, poses={"intrinsic": Kn})
    with pytest.raises(FrameError, match="KGN demo frame 0 .*K has NaN or infinite entries"):
        load_frame(tmp_path / "color_img_0.png")
    with pytest.raises(FrameError, match=r"K must be 3 x 3, got shape \(2, 2\)"):
        load_frame(save_frame(make_frame(), tmp_path / "ok.npz"), intrinsics=np.eye(2))


def test_depth_all_missing(tmp_path):
    color = write_trio(tmp_path, depth_u16=np.zeros((H, W), np.uint16))
    with pytest.raises(FrameError, match=r"cam: depth is empty: every pixel is missing \(0\)"):
        load_frame(color)
    write_demo(tmp_path, depth=np.zeros((H, W)))
    with pytest.raises(FrameError, match="depth is empty"):
        load_frame(tmp_path / "depth_raw_0.npy")


def test_negative_or_non_finite_depth(tmp_path):
    d = np.full((H, W), 0.7)
    d[2, 2] = -0.1
    write_demo(tmp_path, depth=d)
    with pytest.raises(FrameError, match="KGN demo frame 0 .*depth has negative values"):
        load_frame(tmp_path / "color_img_0.png")
    d[2, 2] = np.nan
    write_demo(tmp_path, depth=d)
    with pytest.raises(FrameError, match="depth has NaN or infinite values"):
        load_frame(tmp_path / "color_img_0.png")
    p = tmp_path / "neg.npz"
    np.savez(p, rgb=np.zeros((H, W, 3), np.uint8), depth=-np.ones((H, W), np.float32), K=K0)
    with pytest.raises(FrameError, match=r"neg\.npz: depth has negative values"):
        load_frame(p)
    d[2, 2] = np.inf
    np.savez(p, rgb=np.zeros((H, W, 3), np.uint8), depth=d.astype(np.float32), K=K0)
    with pytest.raises(FrameError, match="depth has NaN or infinite values"):
        load_frame(p)


def test_demo_depth_not_reshaped(tmp_path):
    write_demo(tmp_path, depth=np.full((H, W, 1), 0.7))
    with pytest.raises(FrameError, match=r"depth must be H x W, got shape \(24, 32, 1\)"):
        load_frame(tmp_path / "color_img_0.png")
    write_demo(tmp_path, depth=np.full((H, W), 700, np.uint16))
    with pytest.raises(FrameError, match=r"depth_raw_0\.npy: depth must be float metres, got uint16"):
        load_frame(tmp_path / "color_img_0.png")


def test_size_limit_checked_before_reading(tmp_path, monkeypatch):
    p = save_frame(make_frame(), tmp_path / "big.npz")
    monkeypatch.setattr(np, "load", lambda *a, **k: pytest.fail("read a file over the limit"))
    with pytest.raises(FrameError, match=r"big\.npz: file is \d+ bytes, over the size limit of 100 bytes "
                                         r"\(set KGN_VIZ_MAX_FILE_BYTES to raise it\)"):
        load_frame(p, limits=DEFAULT_LIMITS.with_(max_file_bytes=100))
    monkeypatch.undo()
    color = save_frame(make_frame(), tmp_path / "t.png")
    with pytest.raises(FrameError, match="size limit"):
        load_frame(color, limits=DEFAULT_LIMITS.with_(max_file_bytes=200))
    with pytest.raises(FrameError, match=r"big\.npz: upload is \d+ bytes, over the size limit of 100 bytes"):
        load_bytes("big.npz", p.read_bytes(), limits=DEFAULT_LIMITS.with_(max_upload_bytes=100))
    assert DEFAULT_LIMITS.max_file_bytes == 200 * 1024 * 1024


def test_npz_that_unpacks_over_the_limit(tmp_path):
    p = tmp_path / "bomb.npz"
    np.savez_compressed(p, rgb=np.zeros((1000, 1000, 3), np.uint8), depth=np.zeros((1000, 1000), np.float32), K=K0)
    assert p.stat().st_size < 100_000
    with pytest.raises(FrameError, match=r"bomb\.npz: unpacks to 7\.0 MB, over the limit of 1\.0 MB \(set KGN_VIZ_MAX_UNPACKED_BYTES"):
        load_frame(p, limits=DEFAULT_LIMITS.with_(max_unpacked_bytes=1_000_000))


def test_corrupt_files(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"\x00garbage" * 10)
    with pytest.raises(FrameError, match=r"junk\.npz: not a readable \.npz file"):
        load_frame(tmp_path / "junk.npz")
    # a valid zip whose member is damaged only fails when read: still a FrameError
    good = save_frame(make_frame(), tmp_path / "good.npz").read_bytes()
    bad = bytearray(good)
    mid = len(bad) // 2
    bad[mid : mid + 64] = bytes(64)
    (tmp_path / "damaged.npz").write_bytes(bytes(bad))
    with pytest.raises(FrameError, match=r"damaged\.npz: (corrupt|not a readable)"):
        load_frame(tmp_path / "damaged.npz")
    color = write_trio(tmp_path)
    color.write_bytes(b"\x89PNG not really")
    with pytest.raises(FrameError, match=r"cam\.png: not a readable image"):
        load_frame(color)
    (tmp_path / "x_intrinsics.json").write_text("{fx: 1")
    cv2.imwrite(str(tmp_path / "x.png"), np.zeros((H, W, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "x_depth.png"), np.ones((H, W), np.uint16))
    with pytest.raises(FrameError, match=r"x_intrinsics\.json: not valid JSON"):
        load_frame(tmp_path / "x.png")
    write_demo(tmp_path)
    (tmp_path / "depth_raw_0.npy").write_bytes(b"nope" * 10)
    with pytest.raises(FrameError, match=r"depth_raw_0\.npy: not a readable \.npy array"):
        load_frame(tmp_path / "color_img_0.png")
    (tmp_path / "z.zip").write_bytes(b"PK not a zip")
    with pytest.raises(FrameError, match=r"z\.zip: not a readable \.zip archive"):
        load_frame(tmp_path / "z.zip")
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(FrameError, match=r"empty\.npz: file is empty"):
        load_frame(tmp_path / "empty.npz")


def test_missing_npz_keys(tmp_path):
    p = tmp_path / "nok.npz"
    np.savez(p, rgb=np.zeros((H, W, 3), np.uint8), depth=np.ones((H, W), np.float32))
    with pytest.raises(FrameError, match=r"nok\.npz: missing key\(s\) \['K'\]"):
        load_frame(p)
    f = make_frame()
    np.savez(p, rgb=f.rgb, depth=f.depth, K=f.K, gt_poses=f.gt.poses, gt_widths=f.gt.widths)
    with pytest.raises(FrameError, match="has gt_poses but is missing key 'gt_object_ids'"):
        load_frame(p)
    write_demo(tmp_path, poses={"K": K0})
    with pytest.raises(FrameError, match=r"poses_0\.npz: missing key 'intrinsic'"):
        load_frame(tmp_path / "color_img_0.png")


def test_demo_missing_sibling_and_bad_reference(tmp_path):
    write_demo(tmp_path)
    (tmp_path / "depth_raw_0.npy").unlink()
    with pytest.raises(FrameError, match=r"KGN demo frame 0: missing depth_raw_0\.npy"):
        load_frame(tmp_path / "color_img_0.png")
    ref = demo_reference(4)
    ref["widths"] = ref["widths"][:3]
    write_demo(tmp_path, poses={"intrinsic": K0, **ref})
    with pytest.raises(FrameError, match=r"poses_0\.npz: widths must have shape \(4,\)"):
        load_frame(tmp_path / "color_img_0.png")
    write_demo(tmp_path, poses={"intrinsic": K0, "grasp_pose_pred_cam": np.zeros((4, 3, 4))})
    with pytest.raises(FrameError, match=r"grasp_pose_pred_cam must be N x 4 x 4, got shape \(4, 3, 4\)"):
        load_frame(tmp_path / "color_img_0.png")
    with pytest.raises(FrameError, match=r"KGN demo frame 5: missing color_img_5\.png"):
        load_frame(tmp_path, index=5)


def test_trio_missing_parts(tmp_path):
    color = write_trio(tmp_path, spec=False)
    with pytest.raises(FrameError, match=r"cam\.png: missing intrinsics cam_intrinsics\.json .*intrinsics="):
        load_frame(color)
    (tmp_path / "cam_depth.png").unlink()
    with pytest.raises(FrameError, match=r"cam\.png: missing depth image cam_depth\.png"):
        load_frame(color)
    (tmp_path / "o_intrinsics.json").write_text("{}")
    with pytest.raises(FrameError, match=r"o: missing colour image o\.png"):
        load_frame(tmp_path / "o_intrinsics.json")
    (tmp_path / "plain.json").write_text(json.dumps({"fx": 1}))
    with pytest.raises(FrameError, match=r"plain\.json: a manifest needs \"color\" and \"depth\""):
        load_frame(tmp_path / "plain.json")
    (tmp_path / "m.json").write_text(json.dumps({"color": "cam.png", "depth": "gone.png", "K": K0.tolist()}))
    with pytest.raises(FrameError, match=r"gone\.png: file not found \(manifest \"depth\"\)"):
        load_frame(tmp_path / "m.json")


def test_depth_png_must_be_16_bit(tmp_path):
    color = write_trio(tmp_path)
    cv2.imwrite(str(tmp_path / "cam_depth.png"), np.full((H, W, 3), 80, np.uint8))
    with pytest.raises(FrameError, match=r"cam_depth\.png: depth PNG must be single-channel 16-bit, got uint8 with 3 channel"):
        load_frame(color)
    cv2.imwrite(str(tmp_path / "cam_depth.png"), np.full((H, W), 80, np.uint8))
    with pytest.raises(FrameError, match="got uint8 with 1 channel"):
        load_frame(color)


def test_bad_depth_scale(tmp_path):
    color = write_trio(tmp_path)
    with pytest.raises(FrameError, match="depth_scale must be a positive number"):
        load_frame(color, depth_scale=0)
    write_trio(tmp_path, spec={"K": K0.tolist(), "depth_scale": -1})
    with pytest.raises(FrameError, match=r"depth_scale must be a positive number of metres per unit, got -1"):
        load_frame(color)


def test_save_errors(tmp_path):
    f = make_frame()
    f.depth[0, 0] = 70.0
    with pytest.raises(FrameError, match=r"depth up to 70\.000 m does not fit a 16-bit PNG at depth_scale 0\.001"):
        save_frame(f, tmp_path / "far.png")
    with pytest.raises(FrameError, match="unknown file type '.bmp'"):
        save_frame(f, tmp_path / "x.bmp")
    with pytest.raises(FrameError, match="cannot write .zip"):
        save_frame(f, tmp_path / "x.zip")


def test_zip_errors(tmp_path):
    p = tmp_path / "empty.zip"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("readme.txt", "nothing here")
    with pytest.raises(FrameError, match=r"empty\.zip: archive holds no openable frame"):
        load_frame(p)
    p = tmp_path / "evil.zip"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("../escape.npz", "x")
    with pytest.raises(FrameError, match="points outside the archive"):
        load_frame(p)
    assert not (tmp_path.parent / "escape.npz").exists()
