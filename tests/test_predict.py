"""Checkpoint save -> Predictor.load -> forward -> decode; the predict and eval commands."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from kgn_viz.conventions import DEFAULT_K
from kgn_viz.decode.pipeline import decode
from kgn_viz.io.sources import find_demo_dir
from kgn_viz.io.npz import save_npz
from kgn_viz.keypoints import KEYPOINT_TYPES, NUM_CLASSES
from kgn_viz.network.model import build_model
from kgn_viz.network.predictor import CheckpointError, Predictor
from kgn_viz.network.train import save_checkpoint
from kgn_viz.types import DecodeParams, RGBDFrame

from test_train import make_dataset, sphere_frame


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    torch.manual_seed(0)
    m = build_model("compact")
    # a confident heatmap so decode has detections to work with
    torch.nn.init.constant_(m.heads["hm"][-1].bias, 2.0)
    # box offsets of a plausible grasp (an 80 px square seen face-on, p1 left of p2) in every
    # class, so PnP has valid inputs to work on
    last = m.heads["kpt_box"][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor([-5.0, 0, 5, 0, -5, -10, 5, -10]).repeat(NUM_CLASSES))
    return save_checkpoint(tmp_path_factory.mktemp("ck") / "kgn.pt", m, step=1)


def _frame640():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)
    depth = np.full((480, 640), 0.8, np.float32)
    return RGBDFrame(rgb, depth, DEFAULT_K)


def test_checkpoint_loads_and_predicts(ckpt):
    p = Predictor.load(ckpt)
    raw = p.forward(_frame640())
    assert raw.hm.shape == (NUM_CLASSES, 60, 80) and raw.scale == 8.0
    assert raw.reg.shape == (2, 60, 80) and raw.w.shape == (NUM_CLASSES, 60, 80)
    assert set(raw.kpt) == set(KEYPOINT_TYPES) and raw.kpt["box"].shape == (NUM_CLASSES * 8, 60, 80)
    assert raw.dz is not None and raw.dz.shape == (NUM_CLASSES, 60, 80)  # the learned-refinement head
    assert np.all((raw.hm >= 0) & (raw.hm <= 1)) and raw.forward_ms > 0
    g = decode(raw, _frame640(), DecodeParams(threshold=0.3, topk=100))
    assert g.counts["above_threshold"] == 100
    assert len(g) == g.counts["shown"] <= 100
    # same weights -> same outputs (deterministic forward)
    raw2 = Predictor.load(ckpt).forward(_frame640())
    assert np.allclose(raw.hm, raw2.hm, atol=1e-6)


def test_other_frame_sizes(ckpt):
    p = Predictor.load(ckpt)
    f = sphere_frame(np.random.default_rng(1), size=(200, 150))
    raw = p.forward(f)
    # resized to 320 wide: 320 x 240 input, 80 x 60 output, 2.5 frame px per output px
    assert raw.hm.shape == (NUM_CLASSES, 60, 80) and raw.scale == pytest.approx(200 / 80)


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(CheckpointError, match="no KGN checkpoint"):
        Predictor.load(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable"):
        Predictor.load(bad)


def test_predict_and_eval_commands(ckpt, tmp_path):
    from typer.testing import CliRunner

    from kgn_viz.commands.cli import app

    f = sphere_frame(np.random.default_rng(2), size=(640, 480))
    path = save_npz(f, tmp_path / "view.npz")
    out = tmp_path / "g.json"
    r = CliRunner().invoke(app, ["predict", str(path), "--json", str(out), "--checkpoint", str(ckpt), "--topk", "20",
                                 "--preset", "coverage", "--no-orientation-check", "--rrd", str(tmp_path / "predict.rrd")])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    assert d["params"]["topk"] == 20 and 0 < len(d["grasps"]) == d["counts"]["shown"] <= 20
    g0 = d["grasps"][0]
    assert set(g0) >= {"pose", "width", "score", "orientation_class", "reproj_error_px"}
    assert np.asarray(g0["pose"]).shape == (4, 4)
    r = CliRunner().invoke(app, ["predict", str(path), "--checkpoint", str(ckpt), "--keypoints", "tetra", "--solver", "IPPE"])
    assert r.exit_code != 0 and "IPPE" in r.output

    root = make_dataset(tmp_path / "data", n_train=1, n_test=2, size=(640, 480))
    ej = tmp_path / "eval.json"
    r = CliRunner().invoke(app, ["eval", "--data", str(root), "--checkpoint", str(ckpt), "--json", str(ej), "--no-progress"])
    assert r.exit_code == 0, r.output
    res = json.loads(ej.read_text())
    assert res["n_views"] == 4 and len(res["overall"]) == 3
    assert "GSR" in r.output and "paper" in r.output and "sphere" in res["per_type"]
    assert res["fps"] > 0


def test_eval_real_reports_grasps_on_objects(ckpt, tmp_path):
    """eval --real on a folder of frames without labels: a row per frame, pooled figures, JSON."""
    from typer.testing import CliRunner

    from kgn_viz.commands.cli import app

    real = tmp_path / "real"
    for i in range(2):
        f = sphere_frame(np.random.default_rng(10 + i), size=(640, 480))
        f.gt = None  # real frames carry no labels
        save_npz(f, real / f"frame_{i}.npz")
    out = tmp_path / "real.json"
    r = CliRunner().invoke(app, ["eval", "--real", str(real), "--checkpoint", str(ckpt), "--json", str(out), "--no-progress"])
    assert r.exit_code == 0, r.output
    res = json.loads(out.read_text())
    assert len(res["rows"]) == 2
    for row in res["rows"]:
        assert 0 <= row["on_object"] <= row["n_grasps"] and row["object_pixels"] in ("seg", "plane")
    q = res["pooled"]
    assert q["frames"] == 2 and q["grasps"] == sum(row["n_grasps"] for row in res["rows"])
    assert q["on_object"] == sum(row["on_object"] for row in res["rows"])
    assert "Pooled:" in r.output and "| frame |" in r.output
    wide = {"COLUMNS": "250"}  # error boxes unwrapped
    r = CliRunner().invoke(app, ["eval", "--real", str(tmp_path / "nowhere"), "--checkpoint", str(ckpt)], env=wide)
    assert r.exit_code != 0 and "not a folder" in r.output
    r = CliRunner().invoke(app, ["eval", "--checkpoint", str(ckpt)], env=wide)
    assert r.exit_code != 0 and "--data" in r.output and "--real" in r.output


DEMO = find_demo_dir() or Path("assets/kgn_demo")


@pytest.mark.skipif(not (DEMO / "color_img_0.png").exists(), reason="KGN demo frames (assets/kgn_demo) not present")
def test_predict_report_on_real_demo_frame(tmp_path):
    """--report on a real frame: counts where grasps land and compares with the stored reference."""
    from typer.testing import CliRunner

    from kgn_viz.commands.cli import app

    out = tmp_path / "demo.json"
    r = CliRunner().invoke(app, ["predict", str(DEMO / "color_img_0.png"), "--report", "--rrd", "off", "--json", str(out)])
    assert r.exit_code == 0, r.output
    rep = json.loads(out.read_text())["report"]
    assert rep["n_reference"] == 69  # the original implementation's stored predictions on frame 0
    assert 0 <= rep["on_object"] <= rep["n_grasps"] and rep["table_plane"] and rep["object_pixels"] == "plane"
    assert set(rep["reference_matched"]) == {"2cm_30deg", "3cm_45deg"}
    assert all(0.0 <= v <= 1.0 for v in rep["reference_matched"].values())


def test_predict_preset_hold_and_typed_options_on_top(tmp_path):
    """hold is the default decode; --preset coverage decodes with DecodeParams() (the previous default), an option
    typed beside a preset wins, and a bad name is a usage error naming the choices."""
    from typer.testing import CliRunner

    from kgn_viz.commands.cli import app
    from kgn_viz.types import DecodeParams

    frame = str(DEMO / "color_img_0.png")
    plain, cov, hold, mine = (tmp_path / f"{n}.json" for n in ("plain", "cov", "hold", "mine"))
    for args, out in (([], plain), (["--preset", "coverage"], cov), (["--preset", "hold"], hold),
                      (["--preset", "hold", "--min-success", "0.7"], mine)):
        r = CliRunner().invoke(app, ["predict", frame, "--rrd", "off", "--json", str(out), *args])
        assert r.exit_code == 0, r.output
        named = {(): "hold", ("--preset", "coverage"): "coverage", ("--preset", "hold"): "hold"}.get(tuple(args))
        assert (f"grasps (decode preset {named})" in r.output) if named else "decode preset" not in r.output
    p_plain, p_cov, p_hold, p_mine = (json.loads(f.read_text()) for f in (plain, cov, hold, mine))
    want = DecodeParams().with_preset("hold")
    assert all(p_hold["params"][f] == getattr(want, f) for f in ("min_success", "level_angle", "repair_turn", "shadow_depth"))
    assert p_plain["params"] == p_hold["params"] and p_plain["grasps"] == p_hold["grasps"]  # the default is hold
    assert all(p_cov["params"][f] == getattr(DecodeParams(), f) for f in p_cov["params"] if hasattr(DecodeParams(), f))
    assert p_cov["params"]["min_success"] == 0.0 and p_mine["params"]["min_success"] == 0.7
    assert p_mine["params"]["repair_turn"] == 20.0  # the rest of the preset stays
    assert len(p_mine["grasps"]) <= len(p_hold["grasps"])
    assert all(g["success"] >= want.min_success for g in p_hold["grasps"])
    r = CliRunner().invoke(app, ["predict", frame, "--rrd", "off", "--preset", "fast"])
    said = " ".join(r.output.replace("│", " ").split())  # the error box wraps its lines
    assert r.exit_code == 2 and "coverage, hold, hold-fine, paper" in said
