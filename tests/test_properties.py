"""Property tests (hypothesis): random bytes, random archives and random parameters fed to the
loaders and to DecodeParams. Every outcome is a frame or a FrameError / ParamError with a
message; never another exception, never a server path in an upload's message."""

from __future__ import annotations

import io as _io
import json
import math
import zipfile

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kgn_viz.io.uploads import load_bytes
from kgn_viz.io.frames import load_frame
from kgn_viz.limits import Limits
from kgn_viz.types import RANKS, DecodeParams, FrameError, ParamError, RGBDFrame

from test_io import make_frame

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                            HealthCheck.too_slow])
SMALL = Limits(max_pixels=4096, max_upload_bytes=2_000_000, max_unpacked_bytes=2_000_000, max_archive_members=16)
EXTS = [".npz", ".rrd", ".zip", ".json", ".png", ".jpg", ".npy", "_depth.png", "_intrinsics.json", "", ".txt"]


def _good_npz() -> bytes:
    buf = _io.BytesIO()
    f = make_frame()
    np.savez(buf, rgb=f.rgb, depth=f.depth, K=f.K)
    return buf.getvalue()


GOOD_NPZ = _good_npz()
_ok, _png = cv2.imencode(".png", np.full((24, 32, 3), 90, np.uint8))
_ok, _dpng = cv2.imencode(".png", np.full((24, 32), 700, np.uint16))
MEMBERS = {  # real parts a random archive draws from
    "cam.png": _png.tobytes(), "cam_depth.png": _dpng.tobytes(),
    "cam_intrinsics.json": b'{"fx": 30, "fy": 30, "cx": 16, "cy": 12}',
    "v.npz": GOOD_NPZ,
    "m.json": b'{"color": "cam.png", "depth": "cam_depth.png", "fx": 30, "fy": 30, "cx": 16, "cy": 12}',
    "evil.json": b'{"color": "/etc/hostname", "depth": "../../x", "fx": 30, "fy": 30, "cx": 16, "cy": 12}',
}


def _outcome(fn):
    """Run a loader: a frame, or a FrameError with a non-empty message; anything else fails."""
    try:
        f = fn()
    except FrameError as e:
        msg = str(e)
        assert msg and "\n" not in msg.strip() or len(msg) < 2000
        assert "kgn_upload_" not in msg and "kgn_zip_" not in msg, msg  # no temporary server paths
        return e
    assert isinstance(f, RGBDFrame)
    W, H = f.size
    assert W * H <= SMALL.max_pixels and np.isfinite(f.depth).all()
    return f


@SETTINGS
@given(data=st.binary(max_size=4096), ext=st.sampled_from(EXTS), stem=st.text(max_size=300))
def test_random_bytes_under_any_name(data, ext, stem):
    _outcome(lambda: load_bytes(stem + ext, data, limits=SMALL))


@SETTINGS
@given(cut=st.integers(0, len(GOOD_NPZ)), flip=st.lists(st.integers(0, len(GOOD_NPZ) - 1), max_size=8),
       ext=st.sampled_from([".npz", ".zip"]))
def test_damaged_npz(cut, flip, ext):
    b = bytearray(GOOD_NPZ[:cut])
    for i in flip:
        if i < len(b):
            b[i] ^= 0xFF
    _outcome(lambda: load_bytes("v" + ext, bytes(b), limits=SMALL))


member_names = st.one_of(st.sampled_from(sorted(MEMBERS)),
                         st.text(st.characters(codec="utf-8", exclude_characters="\x00"), min_size=1, max_size=120),
                         st.sampled_from(["../x.png", "/abs.npz", "a/../../b.json", "sub/cam.png", ".", "x/"]))


@pytest.mark.filterwarnings("ignore:Duplicate name")  # duplicate members are part of the input
@SETTINGS
@given(entries=st.lists(st.tuples(member_names, st.one_of(st.sampled_from(list(MEMBERS.values())),
                                                          st.binary(max_size=256))), max_size=20))
def test_random_archives(entries):
    buf = _io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in entries:
            z.writestr(name, data)
    _outcome(lambda: load_bytes("upload.zip", buf.getvalue(), limits=SMALL))


@SETTINGS
@given(spec=st.dictionaries(st.sampled_from(["color", "depth", "fx", "fy", "cx", "cy", "K", "depth_scale", "width", "height"]),
                            st.one_of(st.text(max_size=40), st.floats(allow_nan=True, allow_infinity=True),
                                      st.integers(-10**12, 10**12), st.none(),
                                      st.lists(st.floats(allow_nan=True), max_size=9))))
def test_random_manifests(tmp_path_factory, spec):
    d = tmp_path_factory.mktemp("m")
    (d / "cam.png").write_bytes(MEMBERS["cam.png"])
    (d / "cam_depth.png").write_bytes(MEMBERS["cam_depth.png"])
    (d / "m.json").write_text(json.dumps(spec))
    _outcome(lambda: load_frame(d / "m.json", limits=SMALL))


@SETTINGS
@given(K=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=9, max_size=9),
       dmax=st.floats(0, 1e38, allow_nan=False), side=st.integers(1, 64))
def test_random_intrinsics_and_depth(tmp_path_factory, K, dmax, side):
    d = tmp_path_factory.mktemp("k")
    rgb = np.zeros((side, side + 1, 3), np.uint8)
    depth = np.full((side, side + 1), np.float32(min(dmax, 3e38)), np.float32)
    np.savez(d / "v.npz", rgb=rgb, depth=depth, K=np.asarray(K).reshape(3, 3))
    out = _outcome(lambda: load_frame(d / "v.npz", limits=SMALL))
    if isinstance(out, RGBDFrame):  # accepted frames are plausible
        assert out.K[2, 2] == 1 and out.K[0, 0] > 0 and float(out.depth.max()) <= SMALL.max_depth_m
        assert min(out.size) >= SMALL.min_side


anything = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
                     st.text(max_size=12), st.sampled_from(["box", "tetra", "tail", "IPPE", "SQPNP", "score", "reproj", "success",
                                                             "off", "surface", "learned"]))


@settings(max_examples=300, deadline=None)
@given(kw=st.dictionaries(st.sampled_from(["threshold", "topk", "keypoint_type", "solver", "orientation_check",
                                           "depth_refine", "rank", "nms_kernel", "class_ratio", "max_reproj"]),
                          anything))
def test_random_decode_params(kw):
    try:
        p = DecodeParams(**kw)
    except ParamError as e:
        assert e.field in kw and str(e)
        return
    assert isinstance(p.threshold, float) and math.isfinite(p.threshold) and 0 <= p.threshold <= 1
    assert isinstance(p.topk, int) and 1 <= p.topk <= 1000
    assert p.keypoint_type in ("box", "tetra", "tail") and p.rank in RANKS
    assert p.depth_refine in ("off", "surface", "learned") and isinstance(p.orientation_check, bool)
    assert isinstance(p.nms_kernel, int) and p.nms_kernel % 2 == 1 and 0 <= p.class_ratio <= 1
    assert math.isfinite(p.max_reproj) and p.max_reproj >= 0
