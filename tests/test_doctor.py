"""The input doctor (kgn_viz/doctor): each check on frames made wrong on purpose, fixes round-trip, JSON, CLI.

Synthetic frames (a tilted table with boxes, sensor-like noise and a stereo border band) always
run. The real frames (``../shared/data/real_dev``, nine captures, and the two KGN demo frames in
``../shared/data/kgn_demo``) run when that folder sits beside the clone, as in CI: every unmodified
frame gets no error and at most one warning; depth x1000 / 1000, K of twice the resolution, depth
shifted by 12 px and depth aligned to nothing are each flagged by the right check with the right
cause and number.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from kgn_viz.doctor import (CHECKS, Finding, Report, TrainedRange, apply_fix, apply_fixes, doctor_arrays,
                            run_doctor, scale_K, shift_image)
from kgn_viz.doctor import checks as C
from kgn_viz.doctor.cli import doctor_main, format_report
from kgn_viz.io.frames import load_frame, save_frame
from kgn_viz.types import RGBDFrame

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
REAL_DEV, KGN_DEMO = DATA / "real_dev", DATA / "kgn_demo"
HAVE_DATA = REAL_DEV.is_dir() and KGN_DEMO.is_dir()
needs_data = pytest.mark.skipif(not HAVE_DATA, reason=f"shared data not found at {DATA}")


# ------------------------------------------------------------------------------------ synthetic frames
def synthetic_frame(W: int = 640, H: int = 480, tilt_deg: float = 40.0, d: float = 0.55, noise_m: float = 0.001,
                    band_px: int = 20, seed: int = 0, boxes: int = 5) -> RGBDFrame:
    """A table plane seen tilted ``tilt_deg`` from straight down, ``d`` m away, with boxes 6 cm proud of it;
    colour edges where the depth steps, a stereo band of missing depth at the left, Gaussian depth noise."""
    rng = np.random.default_rng(seed)
    f = 0.94 * W
    K = np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]])
    t = np.radians(tilt_deg)
    n = np.array([0.0, -np.sin(t), -np.cos(t)])
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    ray_n = n[0] * (u - K[0, 2]) / f + n[1] * (v - K[1, 2]) / f + n[2]
    depth = np.where(ray_n < -0.05, -d / np.minimum(ray_n, -0.05), 0.0)
    rgb = np.empty((H, W, 3), np.float64)
    rgb[:] = (150, 120, 90)
    rgb += rng.normal(0, 4, (H, W, 1))  # table texture
    rgb[(u // 37) % 5 == 0] += (25, 20, 15)  # painted stripes: colour edges without a depth edge
    for i in range(boxes):
        cx, cy = rng.uniform(0.2 * W, 0.8 * W), rng.uniform(0.25 * H, 0.8 * H)
        w, h = rng.uniform(0.06 * W, 0.14 * W), rng.uniform(0.08 * H, 0.18 * H)
        box = (np.abs(u - cx) < w / 2) & (np.abs(v - cy) < h / 2)
        depth[box] -= 0.06
        rgb[box] = rng.uniform(30, 230, 3)
        shadow = (u >= cx - w / 2 - 6) & (u < cx - w / 2) & (np.abs(v - cy) < h / 2)
        depth[shadow & ~box] = 0.0
    depth = np.where(depth > 0, depth + rng.normal(0, noise_m, depth.shape), 0.0)
    depth[:, :band_px] = 0.0
    return RGBDFrame(rgb=np.clip(rgb, 0, 255).astype(np.uint8), depth=depth.astype(np.float32), K=K, name="synthetic")


@pytest.fixture(scope="module")
def synth() -> RGBDFrame:
    return synthetic_frame()


def shuffled_blocks(depth: np.ndarray, b: int = 8, seed: int = 0) -> np.ndarray:
    """The depth cut into b x b blocks, put back in a random order: depth aligned to nothing."""
    H, W = depth.shape
    h, w = H // b, W // b
    blocks = depth[: h * b, : w * b].reshape(b, h, b, w).transpose(0, 2, 1, 3).reshape(b * b, h, w)
    blocks = blocks[np.random.default_rng(seed).permutation(b * b)]
    out = np.zeros_like(depth)
    out[: h * b, : w * b] = blocks.reshape(b, b, h, w).transpose(0, 2, 1, 3).reshape(h * b, w * b)
    return out


def test_clean_synthetic_frame(synth):
    r = run_doctor(synth)
    assert [f.check for f in r.findings] == list(CHECKS)
    assert not r.of("error") and len(r.of("warning")) <= 1, format_report(r)
    ev = {f.check: f.evidence for f in r.findings}
    assert ev["depth_units"]["cause"] == "metres"
    assert ev["intrinsics"]["cause"] == "ok"
    assert ev["registration"]["cause"] == "aligned"
    assert np.hypot(*ev["registration"]["shift_px"]) < 1.5
    assert ev["table"]["cause"] == "ok"
    assert ev["table"]["distance_m"] == pytest.approx(0.55, abs=0.01)
    assert ev["table"]["tilt_deg"] == pytest.approx(40.0, abs=1.0)
    assert ev["noise"]["noise_mm"] == pytest.approx(1.0, rel=0.25)
    assert ev["missing_depth"]["border_band_px"]["left"] == 20
    assert "border band" in ev["missing_depth"]["where"] and ev["missing_depth"]["table_found"]


@pytest.mark.parametrize("factor, scale", [(1000.0, 0.001), (0.001, 1000.0), (100.0, 0.01)])
def test_depth_units_scale_and_fix(synth, factor, scale):
    bad = replace(synth, depth=synth.depth * factor)
    r = run_doctor(bad)
    f = r.get("depth_units")
    assert f.severity == "error" and f.evidence["cause"] == "scale"
    assert f.evidence["scale"] == pytest.approx(scale, rel=0.01)
    assert f.fix["depth_scale"] == pytest.approx(scale, rel=0.01)
    # the later checks ran on the rescaled depth: one cause, one error
    assert [g.check for g in r.of("error")] == ["depth_units"]
    assert r.get("table").evidence["assumed"]["depth_scale"] == pytest.approx(scale)
    fixed = apply_fix(bad, f.fix)
    assert C.depth_units(fixed).severity == "info"
    np.testing.assert_allclose(fixed.depth, synth.depth, rtol=1e-5)


def test_depth_units_far_is_a_warning_without_fix(synth):
    f = C.depth_units(replace(synth, depth=synth.depth * 5))
    assert f.severity == "warning" and f.evidence["cause"] == "far" and not f.fix


def test_intrinsics_of_twice_the_resolution(synth):
    bad = replace(synth, K=scale_K(synth.K, 2.0))
    r = run_doctor(bad)
    f = r.get("intrinsics")
    assert f.severity == "error" and f.evidence["cause"] == "resolution"
    assert f.evidence["factor"] == pytest.approx(2.0, rel=0.01)
    assert f.evidence["K_size"] == [1280, 960]
    assert f.fix["K_scale"] == pytest.approx(0.5)
    assert [g.check for g in r.of("error")] == ["intrinsics"]
    fixed = apply_fix(bad, f.fix)
    assert C.intrinsics(fixed).severity == "info"
    np.testing.assert_allclose(fixed.K, synth.K, atol=1e-3)


def test_intrinsics_of_another_aspect_ratio(synth):
    K = synth.K.copy()
    K[0, 2], K[1, 2] = 639.5, 359.5  # a 1280 x 720 K on this 640 x 480 image
    f = C.intrinsics(replace(synth, K=K))
    assert f.severity == "error" and f.evidence["cause"] == "resolution"
    assert f.evidence["factor"] == pytest.approx([2.0, 1.5])
    assert f.evidence["K_size"] == [1280, 720] and f.fix["approximate"] is True


@pytest.mark.parametrize("edit, cause, severity", [
    (lambda K: K.__setitem__((0, 2), 80.0), "principal_point", "error"),
    (lambda K: K.__setitem__((0, 0), K[0, 0] * 1.2), "non_square", "error"),
    (lambda K: K.__setitem__((0, 0), K[0, 0] * 1.05), "non_square", "warning"),
    (lambda K: (K.__setitem__((0, 0), 80.0), K.__setitem__((1, 1), 80.0)), "fov", "error"),
    (lambda K: (K.__setitem__((0, 0), 2000.0), K.__setitem__((1, 1), 2000.0)), "fov", "warning"),
])
def test_intrinsics_other_problems(synth, edit, cause, severity):
    K = synth.K.copy()
    edit(K)
    f = C.intrinsics(replace(synth, K=K))
    assert f.evidence["cause"] == cause and f.severity == severity, f.message


def test_registration_shift_and_fix(synth):
    bad = replace(synth, depth=shift_image(synth.depth, 12, 0))
    f = run_doctor(bad).get("registration")
    assert f.severity == "error" and f.evidence["cause"] == "shifted"
    np.testing.assert_allclose(f.evidence["shift_px"], [12, 0], atol=2)
    assert f.fix["shift_depth_px"] == [-12, 0]
    fixed = apply_fix(bad, f.fix)
    g = C.registration(fixed)
    assert g.severity == "info" and g.evidence["cause"] == "aligned"


def test_registration_diagonal_shift(synth):
    f = C.registration(replace(synth, depth=shift_image(synth.depth, -7, 9)))
    assert f.evidence["cause"] == "shifted"
    np.testing.assert_allclose(f.evidence["shift_px"], [-7, 9], atol=2)


def test_registration_aligned_to_nothing(synth):
    f = C.registration(replace(synth, depth=shuffled_blocks(synth.depth)))
    assert f.evidence["cause"] == "unmatched" and f.severity in ("warning", "error")
    other = synthetic_frame(seed=5, boxes=30)
    g = C.registration(replace(synth, depth=other.depth))
    assert g.evidence["cause"] == "unmatched"


def test_registration_without_depth_edges_is_not_measured(synth):
    flat = synthetic_frame(seed=1)
    ctx_depth = np.where(flat.depth > 0, 0.7, 0.0).astype(np.float32)  # no discontinuities at all
    f = C.registration(replace(flat, depth=ctx_depth))
    assert f.severity == "info" and f.evidence["cause"] == "unmeasurable"


def test_missing_depth(synth):
    rng = np.random.default_rng(0)
    holes = replace(synth, depth=np.where(rng.random(synth.depth.shape) < 0.6, 0, synth.depth).astype(np.float32))
    f = C.missing_depth(holes)
    assert f.severity == "warning" and "everywhere" in f.evidence["where"]
    keep = np.zeros_like(synth.depth)
    keep[200:230, 300:340] = synth.depth[200:230, 300:340]  # 96 % missing
    g = run_doctor(replace(synth, depth=keep)).get("missing_depth")
    assert g.severity == "error" and g.evidence["share"] > 0.9 and g.evidence["cause"] == "too_much"
    seg = np.full(synth.depth.shape, -1, np.int32)
    seg[100:200, 100:200] = 0
    d = synth.depth.copy()
    d[100:200, 100:200] = 0
    h = C.missing_depth(replace(synth, depth=d, seg=seg))
    assert h.severity == "error" and h.evidence["cause"] == "objects" and h.evidence["objects_missing_share"] == 1.0


def test_range_against_the_trained_range(synth):
    assert TrainedRange().input_size((1280, 720)) == (320, 180, 320, 192)
    assert TrainedRange().input_size((516, 386)) == (320, 239, 320, 240)
    f = C.range(synth)
    assert f.severity == "info" and "resized by 0.5 to 320x240" in f.message
    near = TrainedRange(name="near", depth_range=(0.15, 0.5))
    g = run_doctor(synth, near).get("range")
    assert g.severity == "error" and g.evidence["cause"] == "depth" and g.evidence["inside_share"] < 0.1
    big = C.range(synth, C.Context(synth.depth, synth.K, TrainedRange(focal_px=1600.0)))
    assert big.severity == "warning" and big.evidence["cause"] == "apparent_size"
    assert big.evidence["apparent_size_vs_training"] < 0.5


def test_range_from_a_model_config():
    from kgn_viz.network.model import CONFIGS

    t = TrainedRange.from_config(CONFIGS["dla34"])
    assert t.input_width == 640 and t.pad_multiple == 32 and t.depth_range == (0.15, 1.5)


def test_table_not_found_and_upside_down(synth):
    rng = np.random.default_rng(0)
    noise = rng.uniform(0.3, 1.4, synth.depth.shape).astype(np.float32)
    f = C.table(replace(synth, depth=noise))
    assert f.severity == "warning" and f.evidence["cause"] == "not_found"
    K = synth.K.copy()
    K[1, 2] = synth.size[1] - 1 - K[1, 2]
    flipped = replace(synth, rgb=synth.rgb[::-1].copy(), depth=synth.depth[::-1].copy(), K=K)
    g = C.table(flipped)
    assert g.severity == "warning" and g.evidence["cause"] == "upside_down"


def test_behind_camera_from_raw_arrays(synth):
    r = doctor_arrays(synth.rgb, -synth.depth, synth.K)
    f = r.get("table")
    assert f.severity == "error" and f.evidence["cause"] == "behind_camera" and f.fix["negate_depth"] is True
    assert r.get("depth_units").severity == "info"  # the rest ran on the flipped depth


def test_noise(synth):
    noisy = synthetic_frame(noise_m=0.015)
    r = run_doctor(noisy)
    f = r.get("noise")
    assert f.severity == "warning" and f.evidence["cause"] == "noisy" and f.evidence["noise_mm"] > 7
    assert r.get("registration").evidence["cause"] == "aligned"  # noise is not misregistration
    clean = synthetic_frame(noise_m=0.0)
    assert C.noise(clean).evidence["noise_mm"] < 0.05


def test_report_json_shape(synth):
    r = run_doctor(replace(synth, depth=synth.depth * 1000), file="x.npz", index=3)
    doc = json.loads(json.dumps(r.to_json(), allow_nan=False))
    assert set(doc) == {"file", "frame", "findings"} and doc["file"] == "x.npz" and doc["frame"] == 3
    for f in doc["findings"]:
        assert set(f) == {"check", "severity", "message", "evidence", "fix"}
        assert f["check"] in CHECKS and f["severity"] in ("error", "warning", "info")
        assert isinstance(f["evidence"], dict) and isinstance(f["fix"], dict)
    assert [f["check"] for f in doc["findings"]] == list(CHECKS)


def test_finding_is_typed_and_frozen():
    with pytest.raises(ValueError):
        Finding("colour", "info", "x")
    with pytest.raises(ValueError):
        Finding("noise", "fatal", "x")
    f = Finding("noise", "info", "x", {"a": np.float32(1.5), "b": np.arange(2)})
    assert f.evidence == {"a": 1.5, "b": [0, 1]}
    with pytest.raises(AttributeError):
        f.severity = "error"  # type: ignore[misc]
    assert Report(None, None, (f,)).worst == "info"


def test_apply_fixes_applies_every_fix(synth):
    bad = replace(synth, depth=shift_image(synth.depth, 12, 0) * 1000, K=scale_K(synth.K, 2.0))
    r = run_doctor(bad)
    assert {f.check for f in r.of("error")} >= {"depth_units", "intrinsics"}
    fixed = apply_fixes(bad, r)
    after = run_doctor(fixed)
    assert not after.of("error"), format_report(after)
    assert len(fixed.meta["doctor_fixes"]) == len(r.fixes)


def test_doctor_is_fast(synth):
    run_doctor(synth)
    best = min(_timed(lambda: run_doctor(synth)) for _ in range(2))
    assert best < 1.0, f"the doctor took {best:.2f} s on 640 x 480"


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def test_cli(synth, tmp_path, capsys):
    p = save_frame(replace(synth, depth=synth.depth * 1000, name="mm"), tmp_path / "mm.npz")
    out = tmp_path / "report.json"
    assert doctor_main(str(p), str(out), None) == 1
    text = capsys.readouterr().out
    assert "depth_units" in text and "--depth-scale 0.001" in text and "ERROR" in text
    doc = json.loads(out.read_text())
    assert doc["file"] == str(p) and doc["findings"][0]["fix"]["depth_scale"] == 0.001
    ok = save_frame(synth, tmp_path / "ok.npz")
    assert doctor_main(str(ok), None, None) == 0
    np.savez(tmp_path / "neg.npz", rgb=synth.rgb, depth=-synth.depth, K=synth.K)
    assert doctor_main(str(tmp_path / "neg.npz"), None, None) == 1
    assert "behind the camera" in capsys.readouterr().out
    assert doctor_main(str(tmp_path / "missing.npz"), None, None) == 2


# ------------------------------------------------------------------------------------ real frames
def _real_frames() -> dict[str, RGBDFrame]:
    frames = {p.stem: load_frame(p) for p in sorted(REAL_DEV.glob("*.npz"))}
    for i in (0, 1):
        frames[f"kgn_demo_{i}"] = load_frame(KGN_DEMO, index=i)
    return frames


REAL_NAMES = ([p.stem for p in sorted(REAL_DEV.glob("*.npz"))] + ["kgn_demo_0", "kgn_demo_1"]) if HAVE_DATA else []


@pytest.fixture(scope="module")
def real():
    frames = _real_frames()
    reports = {k: run_doctor(f, file=k) for k, f in frames.items()}
    return frames, reports


@needs_data
def test_real_data_present():
    assert len(REAL_NAMES) == 11


@needs_data
@pytest.mark.parametrize("name", REAL_NAMES)
def test_clean_real_frame_has_no_error_and_at_most_one_warning(real, name):
    r = real[1][name]
    assert not r.of("error") and len(r.of("warning")) <= 1, format_report(r)


@needs_data
@pytest.mark.parametrize("name", REAL_NAMES)
def test_real_frame_depth_x1000_and_over_1000(real, name):
    frame = real[0][name]
    for factor, scale in ((1000.0, 0.001), (0.001, 1000.0)):
        bad = replace(frame, depth=frame.depth * factor)
        r = run_doctor(bad)
        f = r.get("depth_units")
        assert f.severity == "error" and f.evidence["cause"] == "scale", f.message
        assert f.evidence["scale"] == pytest.approx(scale, rel=0.01)
        assert [g.check for g in r.of("error")] == ["depth_units"], format_report(r)
        assert C.depth_units(apply_fix(bad, f.fix)).severity == "info"


@needs_data
@pytest.mark.parametrize("name", REAL_NAMES)
def test_real_frame_K_of_twice_the_resolution(real, name):
    frame = real[0][name]
    bad = replace(frame, K=scale_K(frame.K, 2.0))
    r = run_doctor(bad)
    f = r.get("intrinsics")
    assert f.severity == "error" and f.evidence["cause"] == "resolution", f.message
    assert f.evidence["factor"] == pytest.approx(2.0, rel=0.01)
    assert [g.check for g in r.of("error")] == ["intrinsics"], format_report(r)
    assert C.intrinsics(apply_fix(bad, f.fix)).severity == "info"


@needs_data
@pytest.mark.parametrize("name", REAL_NAMES)
def test_real_frame_depth_shifted_by_12_px(real, name):
    frame, clean = real[0][name], real[1][name].get("registration")
    bad = replace(frame, depth=shift_image(frame.depth, 12, 0))
    f = C.registration(bad)
    if clean.evidence["cause"] != "aligned":
        # registration is not measurable on this frame (few depth edges that match colour edges):
        # the doctor says so instead of guessing a shift
        assert clean.evidence["cause"] == "unmeasurable" and f.evidence["cause"] in ("unmeasurable", "unmatched")
        return
    assert f.severity in ("warning", "error") and f.evidence["cause"] == "shifted", f.message
    # the shift on top of the frame's own (sub-3 px) offset, within 2 px
    moved = np.subtract(f.evidence["shift_px"], clean.evidence["shift_px"])
    np.testing.assert_allclose(moved, [12, 0], atol=2)
    g = C.registration(apply_fix(bad, f.fix))
    assert g.evidence["cause"] == "aligned", g.message


@needs_data
@pytest.mark.parametrize("name", REAL_NAMES)
def test_real_frame_depth_aligned_to_nothing(real, name):
    frames = real[0]
    frame = frames[name]
    donor = frames["ucn_1" if name != "ucn_1" else "kgn_demo_1"]  # a cluttered scene from another camera
    import cv2

    other = cv2.resize(donor.depth, frame.size, interpolation=cv2.INTER_NEAREST)
    f = C.registration(replace(frame, depth=other))
    assert f.severity in ("warning", "error") and f.evidence["cause"] == "unmatched", f.message
    g = C.registration(replace(frame, depth=shuffled_blocks(frame.depth)))
    assert g.evidence["cause"] in ("unmatched", "unmeasurable"), g.message
    if g.evidence["depth_edge_share"] >= C.REG_UNMATCHED_WARN:
        assert g.evidence["cause"] == "unmatched" and g.severity in ("warning", "error")
