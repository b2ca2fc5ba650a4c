"""Issue 14, core library and CLI: each finding filed as real bad input; the message names the
file and the rule, nothing else is read or written."""

from __future__ import annotations

import io as _io
import json
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import rerun as rr
from typer.testing import CliRunner

from kgn_viz.io import frames as kio
from kgn_viz.commands.cli import app
from kgn_viz.io.frames import FrameError, load_frame, save_frame
from kgn_viz.io.uploads import UPLOAD_NAME_CHARS, load_bytes, upload_name
from kgn_viz.jsonout import dumps, finite_or_none
from kgn_viz.limits import DEFAULT_LIMITS, Limits
from kgn_viz.types import TOPK_RANGE, DecodeParams, ParamError, RGBDFrame

from test_io import K0, make_frame

H, W = 24, 32


def _zip(entries: dict[str, bytes]) -> bytes:
    buf = _io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in entries.items():
            z.writestr(name, data)
    return buf.getvalue()


def _png(img) -> bytes:
    ok, enc = cv2.imencode(".png", img)
    assert ok
    return enc.tobytes()


def _strict_json(text: str):
    def bad(c):
        raise AssertionError(f"non-standard JSON constant {c}")
    return json.loads(text, parse_constant=bad)


# --------------------------------------------------------------- 1. uploads reading server files
@pytest.mark.parametrize("entry", ["/etc/hostname", "../../../../etc/hostname", "/no/such/file.png", "sub/../../x.png"])
def test_manifest_in_upload_cannot_name_server_files(tmp_path, entry):
    secret = tmp_path / "secret.png"
    cv2.imwrite(str(secret), np.zeros((H, W, 3), np.uint8))
    man = {"color": entry, "depth": entry, "fx": 30, "fy": 30, "cx": 16, "cy": 12}
    data = _zip({"m.json": json.dumps(man).encode()})
    assert len(data) < 400
    with pytest.raises(FrameError) as e:
        load_bytes("evil.zip", data)
    msg = str(e.value)
    assert "manifest \"color\" entry" in msg and "refused" in msg and "evil.zip" in msg
    assert "/tmp" not in msg and "kgn_" not in msg and "not found" not in msg and "not a readable" not in msg


def test_manifest_message_same_whether_or_not_the_file_exists(tmp_path):
    sub = tmp_path / "a"
    sub.mkdir()
    msgs = []
    for target in ("/etc/hostname", "/etc/definitely-not-here"):
        (sub / "m.json").write_text(json.dumps({"color": target, "depth": target, "fx": 30, "fy": 30, "cx": 16, "cy": 12}))
        with pytest.raises(FrameError) as e:
            load_frame(sub / "m.json")
        msgs.append(str(e.value).replace(target, "X"))
    assert msgs[0] == msgs[1]


def test_manifest_on_disk_outside_its_folder_is_refused_for_predict(tmp_path):
    save_frame(make_frame(), tmp_path / "outside.png")  # real files one level up
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "m.json").write_text(json.dumps({"color": "../outside.png", "depth": "../outside_depth.png",
                                            "fx": 60, "fy": 60, "cx": 16, "cy": 12}))
    with pytest.raises(FrameError, match=r"m\.json: manifest \"color\" entry '\.\./outside\.png' is refused"):
        load_frame(sub / "m.json")
    r = CliRunner().invoke(app, ["predict", str(sub / "m.json"), "--rrd", "off"])
    assert r.exit_code == 2 and "refused" in r.output and "Traceback" not in r.output
    # inside its folder still works
    save_frame(make_frame(), sub / "in.png")
    (sub / "ok.json").write_text(json.dumps({"color": "in.png", "depth": "in_depth.png", "fx": 60, "fy": 60, "cx": 16, "cy": 12}))
    assert load_frame(sub / "ok.json").size == (W, H)


def test_zip_member_errors_name_the_archive_not_the_temp_folder(tmp_path):
    data = _zip({"cam.png": _png(np.zeros((H, W, 3), np.uint8)), "cam_depth.png": b"not a png",
                 "cam_intrinsics.json": b'{"fx": 30, "fy": 30, "cx": 16, "cy": 12}'})
    with pytest.raises(FrameError) as e:
        load_bytes("frames.zip", data)
    assert "cam_depth.png" in str(e.value) and "/tmp" not in str(e.value)


@pytest.mark.parametrize("name", ["..", ".", "", "a" * 300 + ".npz", "../../etc/x.npz", "x\x00y.npz", "é ü.npz"])
def test_upload_names_never_reach_the_file_system_raw(tmp_path, name):
    p = save_frame(make_frame(), tmp_path / "v.npz")
    shown, safe = upload_name(name)
    assert "/" not in safe and safe not in (".", "..") and len(safe) <= UPLOAD_NAME_CHARS and len(shown) <= 60
    if name.endswith(".npz"):
        assert load_bytes(name, p.read_bytes()).size == (W, H)
    else:
        with pytest.raises(FrameError) as e:
            load_bytes(name, p.read_bytes())
        msg = str(e.value)
        assert "unknown file type" in msg and "/tmp" not in msg and "IsADirectory" not in msg


def test_long_member_name_in_zip_is_a_message(tmp_path):
    data = _zip({"d" * 300 + ".npz": b"x"})
    with pytest.raises(FrameError) as e:
        load_bytes("long.zip", data)
    assert "long.zip" in str(e.value) and "/tmp" not in str(e.value)


# --------------------------------------------------------------- 2. pixel and archive limits
def test_huge_png_trio_refused_from_its_header_before_decoding(monkeypatch):
    big = np.zeros((6000, 8000), np.uint8)
    data = _zip({"cam.png": _png(big), "cam_depth.png": _png(big.astype(np.uint16)),
                 "cam_intrinsics.json": b'{"fx": 6000, "fy": 6000, "cx": 4000, "cy": 3000}'})
    assert len(data) < 1_000_000
    monkeypatch.setattr(cv2, "imdecode", lambda *a, **k: pytest.fail("decoded an image over the pixel limit"))
    with pytest.raises(FrameError, match=r"cam\.png: image is 8000x6000 = 48,000,000 pixels, over the limit of "
                                         r"8,294,400 \(set KGN_VIZ_MAX_PIXELS to raise it"):
        load_bytes("big.zip", data)


def test_huge_npz_refused_from_its_npy_header(tmp_path, monkeypatch):
    p = tmp_path / "big.npz"
    np.savez_compressed(p, rgb=np.zeros((3000, 4000, 3), np.uint8), depth=np.ones((3000, 4000), np.float32), K=K0)
    lim = DEFAULT_LIMITS.with_(max_pixels=10_000_000)
    monkeypatch.setattr(np, "load", lambda *a, **k: pytest.fail("read an array over the pixel limit"))
    with pytest.raises(FrameError, match=r"big\.npz: image is 4000x3000 = 12,000,000 pixels"):
        load_frame(p, limits=lim)


def test_huge_demo_depth_refused_from_its_npy_header(tmp_path):
    cv2.imwrite(str(tmp_path / "color_img_0.png"), np.zeros((H, W, 3), np.uint8))
    np.save(tmp_path / "depth_raw_0.npy", np.zeros((30, 40)))
    np.savez(tmp_path / "poses_0.npz", intrinsic=K0)
    with pytest.raises(FrameError, match=r"depth_raw_0\.npy: image is 40x30 = 1,200 pixels, over the limit of 1,000"):
        load_frame(tmp_path / "color_img_0.png", limits=Limits(max_pixels=1000))


def test_many_member_zip_refused_before_extracting():
    data = _zip({f"e{i}": b"" for i in range(2000)})
    with pytest.raises(FrameError, match=r"many\.zip: archive holds 2,000 members, over the limit of 256"):
        load_bytes("many.zip", data)


def test_zip_unpacking_over_the_limit(tmp_path):
    data = _zip({"z.bin": bytes(5_000_000)})
    with pytest.raises(FrameError, match=r"bomb\.zip: unpacks to 5\.0 MB, over the limit of 1\.0 MB"):
        load_bytes("bomb.zip", data, limits=Limits(max_unpacked_bytes=1_000_000))


def test_upload_size_limit_is_the_upload_setting(tmp_path):
    p = save_frame(make_frame(), tmp_path / "v.npz")
    n = p.stat().st_size
    with pytest.raises(FrameError, match=r"v\.npz: upload is \d+ bytes, over the size limit"):
        load_bytes("v.npz", p.read_bytes(), limits=Limits(max_upload_bytes=n - 1))
    assert load_bytes("v.npz", p.read_bytes(), limits=Limits(max_upload_bytes=10 * n)).size == (W, H)


def test_limits_from_environment():
    lim = Limits.from_env({"KGN_VIZ_MAX_PIXELS": "1000", "KGN_VIZ_MAX_DEPTH_M": "2.5"})
    assert lim.max_pixels == 1000 and lim.max_depth_m == 2.5 and lim.min_side == Limits().min_side
    with pytest.raises(ValueError, match="KGN_VIZ_MAX_PIXELS='lots': expected a number"):
        Limits.from_env({"KGN_VIZ_MAX_PIXELS": "lots"})
    with pytest.raises(ValueError, match="max_pixels must be a positive number"):
        Limits(max_pixels=0)


# --------------------------------------------------------------- 4. plausibility in every format
def _bad(kind: str) -> RGBDFrame:
    f = make_frame(with_gt=False)
    if kind == "K22":
        f.K = f.K.copy(); f.K[2, 2] = 0.0
    elif kind == "cx":
        f.K = f.K.copy(); f.K[0, 2] = 1e9
    elif kind == "focal":
        f.K = f.K.copy(); f.K[0, 0] = 1e-3
    elif kind == "depth":
        f.depth = f.depth.copy(); f.depth[5, 5] = 1e30
    return f


@pytest.mark.parametrize("kind,msg", [
    ("K22", r"K must be \[\[fx, s, cx\], \[0, fy, cy\], \[0, 0, 1\]\]"),
    ("cx", r"principal point cx = 1e\+09 px is implausible for a 32x24 image"),
    ("focal", r"focal length fx = 0\.001 px is implausible for a 32x24 image"),
    ("depth", r"depth reaches 1e\+30 m, over the plausible maximum of 100 m"),
])
@pytest.mark.parametrize("fmt", ["v.npz", "v.png", "m.json", "demo", "v.rrd"])
def test_implausible_frames_refused_in_every_format(tmp_path, kind, msg, fmt):
    f = _bad(kind)
    if fmt in ("v.png", "m.json") and kind == "depth":
        pytest.skip("a 16-bit depth PNG cannot hold 1e30 m")
    if fmt == "demo":
        target = save_frame(f, tmp_path / "demo", index=0)
    elif fmt == "v.rrd":
        _raw_rrd(tmp_path / "v.rrd", f.rgb, f.depth, f.K)
        target = tmp_path / "v.rrd"
    else:
        target = save_frame(f, tmp_path / fmt)
    with pytest.raises(FrameError, match=msg):
        load_frame(target)


def _raw_rrd(path, rgb, depth, K):
    rec = rr.RecordingStream("other-tool", recording_id="z")
    rec.save(path)
    rec.log("cam", rr.Pinhole(image_from_camera=K, resolution=[rgb.shape[1], rgb.shape[0]]))
    rec.log("cam/color", rr.Image(rgb))
    rec.log("cam/depth", rr.DepthImage(depth.astype(np.float32), meter=1.0))
    rec.disconnect()


def test_nan_depth_is_refused_the_same_in_npz_and_rrd(tmp_path):
    f = make_frame(with_gt=False)
    depth = f.depth.copy()
    depth[3, 4] = np.nan
    np.savez(tmp_path / "nan.npz", rgb=f.rgb, depth=depth, K=f.K)
    _raw_rrd(tmp_path / "nan.rrd", f.rgb, depth, f.K)
    msgs = []
    for p in (tmp_path / "nan.npz", tmp_path / "nan.rrd"):
        with pytest.raises(FrameError) as e:
            load_frame(p)
        msgs.append(str(e.value).split(": ", 1))
    assert msgs[0][0] == "nan.npz" and msgs[1][0] == "nan.rrd"
    assert msgs[0][1] == msgs[1][1] == "depth has NaN or infinite values (use 0 for missing depth)"


def test_tiny_image_is_refused_not_zero_grasps(tmp_path):
    f = RGBDFrame(rgb=np.zeros((1, 1, 3), np.uint8), depth=np.ones((1, 1), np.float32),
                  K=np.array([[1.0, 0, 0.5], [0, 1.0, 0.5], [0, 0, 1]]))
    p = save_frame(f, tmp_path / "one.npz")
    with pytest.raises(FrameError, match=r"one\.npz: image is 1x1, smaller than the minimum of 16 pixels a side"):
        load_frame(p)


def test_real_frames_pass_every_check():
    roots = [q / "shared" / "data" / "real_dev" for q in Path(__file__).resolve().parents]
    real = next((r for r in roots if r.is_dir()), None)
    files = sorted(real.glob("*.npz")) if real is not None else []
    if not files:
        pytest.skip("real_dev frames not present")
    for p in files:
        assert load_frame(p).size[0] >= 16


# --------------------------------------------------------------- 4. parameters
@pytest.mark.parametrize("kw,field", [
    ({"threshold": float("nan")}, "threshold"), ({"threshold": -1}, "threshold"), ({"threshold": 2}, "threshold"),
    ({"threshold": float("inf")}, "threshold"), ({"threshold": "0.3"}, "threshold"),
    ({"topk": 0}, "topk"), ({"topk": -5}, "topk"), ({"topk": 100000}, "topk"), ({"topk": 2.5}, "topk"),
    ({"topk": True}, "topk"), ({"rank": "foo"}, "rank"), ({"keypoint_type": "foo"}, "keypoint_type"),
    ({"solver": "foo"}, "solver"), ({"depth_refine": "sideways"}, "depth_refine"),
    ({"orientation_check": "yes"}, "orientation_check"), ({"nms_kernel": 4}, "nms_kernel"),
    ({"nms_kernel": 0}, "nms_kernel"), ({"class_ratio": 1.5}, "class_ratio"), ({"max_reproj": -1}, "max_reproj"),
    ({"max_reproj": float("nan")}, "max_reproj"),
])
def test_decode_params_validates_every_field(kw, field):
    with pytest.raises(ParamError) as e:
        DecodeParams(**kw)
    assert e.value.field == field
    with pytest.raises(ParamError):  # the same through with_ (the app's path)
        DecodeParams().with_(**kw)


def test_decode_params_range_ends_are_accepted():
    assert DecodeParams(threshold=0, topk=TOPK_RANGE[0]).threshold == 0.0
    p = DecodeParams(threshold=1, topk=float(TOPK_RANGE[1]))
    assert p.topk == TOPK_RANGE[1] and isinstance(p.topk, int) and isinstance(p.threshold, float)


# --------------------------------------------------------------- 5. CLI: messages, exit code 2
def _cli(args):
    r = CliRunner().invoke(app, args)
    assert "Traceback" not in r.output and not (r.exception and not isinstance(r.exception, SystemExit)), r.output
    return r


@pytest.mark.parametrize("opt,value,hint,text", [
    ("--rank", "foo", "--rank", "rank must be one of score, reproj"),
    ("--threshold", "nan", "--threshold", "threshold must be a number in [0, 1]"),
    ("--threshold", "2", "--threshold", "threshold must be in [0, 1], got 2"),
    ("--topk", "0", "--topk", "top-k must be in [1, 1000]"),
    ("--topk", "100000", "--topk", "top-k must be in [1, 1000]"),
    ("--keypoints", "foo", "--keypoints", "keypoint type must be one of box, tetra, tail"),
    ("--nms-kernel", "4", "--nms-kernel", "nms_kernel must be an odd number"),
    ("--max-reproj", "nan", "--max-reproj", "max_reproj (px, 0 = off) must be a number >= 0"),
    ("--collision-margin", "-0.03", "--collision-margin", "collision_margin (m; negative: clearance required) must be in [-0.02, 0.05]"),
    ("--finger-clearance", "1", "--finger-clearance", "finger_clearance (m) must be in [0, 0.1]"),
])
def test_predict_bad_option_names_that_option(tmp_path, opt, value, hint, text):
    p = save_frame(make_frame(), tmp_path / "v.npz")
    r = _cli(["predict", str(p), opt, value, "--rrd", "off"])
    out = " ".join(r.output.replace("│", " ").split())
    assert r.exit_code == 2 and hint in out and text in out


def test_every_decoding_command_takes_the_same_decode_options_and_defaults():
    import typer.main

    from kgn_viz.commands.options import DECODE_OPTIONS, DEFAULTS
    from kgn_viz.types import DecodeParams

    cli = typer.main.get_command(app)
    swept = {"eval": {"rank"}, "ablate": {"keypoint_type", "solver", "rank"}}
    for name in ("predict", "eval", "ablate", "serve"):
        params = {p.name: p for p in cli.commands[name].params}
        for field in DECODE_OPTIONS:
            if field in swept.get(name, ()):
                assert field not in params
                continue
            assert params[field].default == getattr(DEFAULTS, field), (name, field)
    assert set(DECODE_OPTIONS) == {f for f in DecodeParams.__dataclass_fields__} - {"dz_min"}


@pytest.mark.parametrize("where", ["folder", "under_file", "unwritable"])
@pytest.mark.parametrize("opt", ["--json", "--rrd"])
def test_predict_checks_output_paths_before_running(tmp_path, where, opt, monkeypatch):
    p = save_frame(make_frame(), tmp_path / "v.npz")
    (tmp_path / "afile").write_text("x")
    target = {"folder": tmp_path / "adir", "under_file": tmp_path / "afile" / "out.x",
              "unwritable": Path("/proc/kgn_out.x")}[where]
    (tmp_path / "adir").mkdir()
    if opt == "--rrd" and where == "folder":  # --rrd DIR writes a default-named file inside: make it unwritable
        target = Path("/proc/self")
    import kgn_viz.network.predictor as pr
    monkeypatch.setattr(pr.Predictor, "load", lambda *a, **k: pytest.fail("ran before checking the output path"))
    before = sorted(q.name for q in tmp_path.rglob("*"))
    args = ["predict", str(p), opt, str(target)] + (["--rrd", "off"] if opt == "--json" else [])
    r = _cli(args)
    assert r.exit_code == 2 and opt in r.output
    assert sorted(q.name for q in tmp_path.rglob("*")) == before


def test_predict_bad_input_files_are_one_line(tmp_path):
    (tmp_path / "text.npz").write_text("just some text\n")
    r = _cli(["predict", str(tmp_path / "text.npz"), "--rrd", "off"])
    assert r.exit_code == 2 and "not a zip archive" in r.output and "pickled" not in r.output


def test_user_errors_inside_a_command_are_one_line_exit_2(monkeypatch, tmp_path):
    p = save_frame(make_frame(), tmp_path / "v.npz")
    import kgn_viz.network.predictor as pr

    def boom(*a, **k):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(pr.Predictor, "load", boom)
    r = _cli(["predict", str(p), "--rrd", "off"])
    assert r.exit_code == 2 and "No space left on device" in r.output


def test_predict_json_is_strict_and_has_no_nan(tmp_path):
    f = save_frame(make_frame(with_gt=False), tmp_path / "v.npz")
    out = tmp_path / "g.json"
    r = _cli(["predict", str(f), "--json", str(out), "--rrd", "off", "--threshold", "0", "--topk", "5"])
    assert r.exit_code == 0, r.output
    d = _strict_json(out.read_text())
    assert d["params"]["threshold"] == 0.0 and len(d["grasps"]) <= 5


def test_json_never_nan_or_infinity():
    obj = {"a": float("nan"), "b": [np.float32(np.inf), 1.5, np.int64(3)], "c": np.array([np.nan, 2.0]),
           "d": {"e": -np.inf}, "f": np.bool_(True)}
    text = dumps(obj)
    assert _strict_json(text) == {"a": None, "b": [None, 1.5, 3], "c": [None, 2.0], "d": {"e": None}, "f": True}
    assert finite_or_none(float("nan")) is None


def _target(tmp_path, fmt: str) -> Path:
    """One frame written in each readable layout (the zip holds a PNG trio)."""
    f = make_frame(with_gt=False)
    if fmt == "demo":
        return save_frame(f, tmp_path / "demo", index=0)
    if fmt == "v.rrd":
        _raw_rrd(tmp_path / "v.rrd", f.rgb, f.depth, f.K)
        return tmp_path / "v.rrd"
    if fmt == "t.zip":
        trio = save_frame(f, tmp_path / "inner" / "t.png")
        with zipfile.ZipFile(tmp_path / "t.zip", "w") as z:
            for p in trio.parent.iterdir():
                z.write(p, p.name)
        return tmp_path / "t.zip"
    return save_frame(f, tmp_path / fmt)


LOADER_FORMATS = ["v.npz", "v.png", "m.json", "demo", "v.rrd", "t.zip"]


@pytest.mark.parametrize("fmt", LOADER_FORMATS)
def test_limits_argument_is_honoured_by_every_loader(tmp_path, fmt):
    """``limits=`` is read at call time: a 10-byte file limit refuses every layout, naming the setting."""
    target = _target(tmp_path, fmt)
    assert load_frame(target).size == (W, H)  # opens with the defaults
    with pytest.raises(FrameError, match=r"over the size limit of 10 bytes \(set KGN_VIZ_MAX_FILE_BYTES to raise it\)"):
        load_frame(target, limits=Limits(max_file_bytes=10))
    with pytest.raises(FrameError, match=r"KGN_VIZ_MAX_PIXELS"):
        load_frame(target, limits=Limits(max_pixels=W * H - 1))


@pytest.mark.parametrize("fmt", ["v.npz", "t.zip"])
def test_archive_limits_are_honoured(tmp_path, fmt):
    target = _target(tmp_path, fmt)
    with pytest.raises(FrameError, match=r"over the limit of 1 "):
        load_frame(target, limits=Limits(max_archive_members=1))
    with pytest.raises(FrameError, match=r"unpacks to .* over the (size )?limit"):
        load_frame(target, limits=Limits(max_unpacked_bytes=100))


def test_the_app_source_honours_its_limits(tmp_path):
    from kgn_viz.app.sources import SceneSources

    target = _target(tmp_path, "v.npz")
    with pytest.raises(FrameError, match=r"size limit of 10 bytes"):
        SceneSources().open_path(target, limits=Limits(max_file_bytes=10))
    with pytest.raises(FrameError, match=r"upload is \d+ bytes, over the size limit of 10 bytes \(set KGN_VIZ_MAX_UPLOAD_BYTES"):
        SceneSources.open_bytes("v.npz", target.read_bytes(), limits=Limits(max_upload_bytes=10))
