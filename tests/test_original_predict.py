"""Original KGN checkpoints through the product: the loader picks the kind, `predict` runs the
original pipeline by default, the user's typed options apply on top, and the JSON says which ran."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from kgn_viz.commands.cli import app
from kgn_viz.decode.pipeline import decode
from kgn_viz.io.frames import load_frame
from kgn_viz.io.sources import find_demo_dir
from kgn_viz.network.original_decode import original_grasps
from kgn_viz.network.original_predictor import ORIGINAL_DECODE, OriginalPredictor, load_any
from devkit.original_seeded import write_seeded_checkpoint
from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor


@pytest.fixture(scope="module")
def v2_ckpt(tmp_path_factory):
    return write_seeded_checkpoint("v2", tmp_path_factory.mktemp("orig") / "kgnv2_seeded.pth")


@pytest.fixture(scope="module")
def frame():
    return load_frame(find_demo_dir(), index=0)


def test_load_any_tells_the_two_kinds_apart(v2_ckpt):
    assert isinstance(load_any(v2_ckpt), OriginalPredictor)
    assert isinstance(load_any(DEFAULT_CHECKPOINT, runtime="torch"), Predictor)


def test_default_decode_is_the_original_pipeline(v2_ckpt, frame):
    pred = OriginalPredictor.load(v2_ckpt)
    raw = pred.forward(frame)
    g = decode(raw, frame, ORIGINAL_DECODE)
    o = raw.original
    _, _, ref = original_grasps(o.heads, o.meta, frame.K, frame.depth, o.options, scores=o.scores["hm"])
    assert len(g) == len(ref) > 5
    np.testing.assert_allclose(g.poses, ref.poses, atol=1e-9)
    np.testing.assert_allclose(g.widths, ref.widths, atol=1e-9)
    np.testing.assert_allclose(g.scores, ref.scores, atol=0)
    # v2: every translation's norm is the predicted scale, not a PnP range
    assert np.all(np.linalg.norm(g.poses[:, :3, 3], axis=1) > 0.1)
    # our filters on top change the result (they are really applied)
    g2 = decode(raw, frame, ORIGINAL_DECODE.with_(threshold=0.6))
    assert len(g2) < len(g) and np.all(g2.scores > 0.6)


def test_predict_cli_runs_the_original_decode_and_says_so(v2_ckpt, tmp_path):
    out = tmp_path / "p.json"
    r = CliRunner().invoke(app, ["predict", str(find_demo_dir()), "--index", "0", "--checkpoint", str(v2_ckpt),
                                 "--json", str(out), "--rrd", "off"])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    assert d["decode"].startswith("original KGN pipeline")
    assert d["model"]["kind"] == "original KGN" and d["model"]["version"] == "v2" and len(d["model"]["sha256"]) == 64
    assert d["params"]["threshold"] == 0.3 and d["params"]["topk"] == 100 and d["params"]["collision"] is False
    n = len(d["grasps"])
    r = CliRunner().invoke(app, ["predict", str(find_demo_dir()), "--index", "0", "--checkpoint", str(v2_ckpt),
                                 "--json", str(out), "--rrd", "off", "--threshold", "0.6", "--collision"])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    assert d["params"]["threshold"] == 0.6 and d["params"]["collision"] is True and d["params"]["topk"] == 100
    assert len(d["grasps"]) < n
    # --preset hold (the shipped network's default, so typed only here) puts hold's fields over the original's decode
    r = CliRunner().invoke(app, ["predict", str(find_demo_dir()), "--index", "0", "--checkpoint", str(v2_ckpt),
                                 "--json", str(out), "--rrd", "off", "--preset", "hold"])
    assert r.exit_code == 0, r.output
    d = json.loads(out.read_text())
    assert d["params"]["min_success"] == 0.5 and d["params"]["shadow_depth"] == 0.02 and d["params"]["topk"] == 300
    assert d["params"]["threshold"] == 0.3  # a field hold does not set stays the original's


def test_options_an_original_network_cannot_serve_are_refused(v2_ckpt):
    r = CliRunner().invoke(app, ["predict", str(find_demo_dir()), "--index", "0", "--checkpoint", str(v2_ckpt),
                                 "--rrd", "off", "--keypoints", "tetra", "--solver", "EPNP"])
    text = " ".join(r.output.replace("│", " ").split())
    assert r.exit_code == 2 and "--keypoints" in text and "box keypoints only" in text


def test_a_mismatched_checkpoint_is_a_one_line_refusal(tmp_path):
    import torch

    bad = tmp_path / "bad.pth"
    torch.save({"epoch": 1, "state_dict": {"base.base_layer.0.weight": torch.zeros(16, 4, 7, 7)}}, bad)
    r = CliRunner().invoke(app, ["predict", str(find_demo_dir()), "--index", "0", "--checkpoint", str(bad), "--rrd", "off"])
    text = " ".join(r.output.replace("│", " ").split())
    assert r.exit_code == 2 and "--checkpoint: bad.pth: no 'hm' head" in text


def test_ablate_sweeps_the_pairs_an_original_checkpoint_serves(v2_ckpt, tmp_path):
    from kgn_viz import ablation
    from kgn_viz.network.original_decode import ORIGINAL_SOLVERS
    from kgn_viz.synth.generate import generate_dataset

    data = tmp_path / "data"
    generate_dataset(data, 1, "single", seed=3, test_fraction=1.0, views=1, width=320, height=240, progress=False)
    out = tmp_path / "abl"
    r = CliRunner().invoke(app, ["ablate", "--data", str(data), "--checkpoint", str(v2_ckpt), "--out", str(out),
                                 "--rrd", "off", "--no-progress"])
    assert r.exit_code == 0, r.output
    rows = ablation.read_csv(out / "network.csv")
    run = {r.pair for r in rows if r.skipped is None}
    assert run == {("box", s) for s in ORIGINAL_SOLVERS}
    assert "an original KGN checkpoint predicts box keypoints only" in r.output


def test_predict_records_an_original_checkpoints_heatmaps_to_rerun(v2_ckpt, tmp_path):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "orig.rrd"
    r = CliRunner().invoke(app, ["predict", str(find_demo_dir()), "--index", "1", "--checkpoint", str(v2_ckpt),
                                 "--rrd", str(rrd)])
    assert r.exit_code == 0, r.output
    entities = {ch.entity_path for ch in RrdReader(rrd).stream()}
    assert any("heatmap" in e for e in entities), entities
    assert any("grasps" in e or "gripper" in e for e in entities), entities
    assert "time per stage" in r.output and "forward" in r.output
