"""The int8 runtime: the shipped graph is the shipped weights', agrees with float32, and is used only for them."""

import numpy as np
import pytest
import torch

from kgn_viz.decode.pipeline import decode
from kgn_viz.evaluate.metrics import match_matrix
from kgn_viz.network import int8
from kgn_viz.network import onnx as onnx_runtime
from kgn_viz.network.model import build_model
from kgn_viz.network.onnx import RuntimeUnavailable, cache_dir, weights_key
from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor
from kgn_viz.synth.scene import generate_scene
from kgn_viz.types import DecodeParams
from test_onnx_runtime import _cache  # noqa: F401  (autouse: every test gets its own export cache)

pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def frame():
    _, frames = generate_scene(seed=321, index=2, mode="multi", density=(10, 30), n_views=1)
    return frames[0]


def test_auto_runs_the_shipped_int8_graph_made_from_the_shipped_weights():
    p = Predictor.load(DEFAULT_CHECKPOINT)  # auto
    assert p.runtime == "onnx-int8" and p.onnx.source == str(int8.INT8_ASSET)
    assert int8.made_from(p.onnx) == weights_key(p.model)


def test_int8_agrees_with_float32_and_finds_the_same_grasps(frame):
    q, f = Predictor.load(DEFAULT_CHECKPOINT), Predictor.load(DEFAULT_CHECKPOINT, runtime="onnx")
    a, b = q.forward(frame), f.forward(frame)
    peaks = b.hm.max(0) > 0.1
    assert peaks.sum() > 20, "the shipped network sees grasps on a generated frame"
    # at the peaks the decode reads (measured on this frame: score 0.025 median, 0.20 at most; keypoints
    # 0.08 output px median): scores within a few hundredths, keypoints within a fraction of an output px
    assert np.median(np.abs(a.hm - b.hm).max(0)[peaks]) < 0.05
    assert np.abs(a.hm - b.hm).max() < 0.3
    for k in b.kpt:
        assert np.median(np.abs(a.kpt[k] - b.kpt[k])[:, peaks]) < 0.3, k
    params = DecodeParams()
    ga, gb = decode(a, frame, params), decode(b, frame, params)
    assert len(gb) > 10 and abs(len(ga) - len(gb)) <= 0.15 * len(gb)
    # nearly every int8 grasp has a float32 twin within 1 cm and 10 degrees (measured 95.5 %)
    hit = match_matrix(ga.poses, gb.poses, 0.01, 10.0).any(1)
    assert hit.mean() >= 0.9, hit.mean()


def test_a_head_subset_is_the_full_graph_cut_down(frame):
    p = Predictor.load(DEFAULT_CHECKPOINT)
    full, box = p.forward(frame), p.forward(frame, "box")
    assert p.runtime == "onnx-int8" and set(box.kpt) == {"box"}
    np.testing.assert_array_equal(full.hm, box.hm)
    np.testing.assert_array_equal(full.kpt["box"], box.kpt["box"])


def test_other_weights_never_run_the_shipped_graph(monkeypatch):
    torch.manual_seed(3)
    m = build_model("compact")
    p = Predictor(m)  # auto: float32 for a checkpoint the asset was not made from
    assert p.runtime == "onnx" and p.int8 is None
    shipped = Predictor.load(DEFAULT_CHECKPOINT, runtime="torch").model
    with torch.no_grad():
        shipped.heads["hm"][-1].bias.add_(0.5)  # a retrained checkpoint of the same shape
    assert Predictor(shipped).runtime == "onnx"


def test_runtime_int8_quantizes_another_checkpoint_once(monkeypatch):
    """--runtime int8 on a checkpoint with no shipped graph: calibrated on generated frames, cached by weights."""
    calls, real = [], int8.calibration_inputs

    def few_frames(config):
        calls.append(1)
        return real(config, scenes=2)

    monkeypatch.setattr(int8, "calibration_inputs", few_frames)
    torch.manual_seed(4)
    m = build_model("compact")
    p = Predictor(m, runtime="int8")
    assert p.runtime == "onnx-int8" and p.onnx.source.startswith(str(cache_dir()))
    assert int8.made_from(p.onnx) == weights_key(m)
    again = Predictor(m, runtime="int8")
    assert again.onnx.source == p.onnx.source and len(calls) == 1  # the cache, not a second calibration
    x = np.random.default_rng(0).standard_normal((1, 4, 240, 320)).astype(np.float32)
    ref = Predictor(m, runtime="onnx").onnx(x)
    got = p.onnx(x)
    assert np.median(np.abs(got["hm"] - ref["hm"])) < 0.02


def test_an_int8_graph_of_another_recipe_or_key_is_not_trusted(tmp_path, monkeypatch):
    torch.manual_seed(5)
    m = build_model("compact")
    monkeypatch.setattr(int8, "INT8_ASSET", tmp_path / "kgn_int8.onnx")
    monkeypatch.setattr(int8, "INT8_META", tmp_path / "kgn_int8.json")
    data = int8.quantize_graph(onnx_runtime.export_onnx(m), int8.calibration_inputs(m.config, scenes=1), "not-this-key")
    int8.INT8_ASSET.write_bytes(data)
    int8.INT8_META.write_text(f'{{"weights_key": "{weights_key(m)}", "recipe": "{int8.RECIPE}"}}')
    assert int8.Int8Graphs.shipped(m) is None  # the sidecar says yes, the graph itself says another key
    int8.INT8_META.write_text("{broken")
    assert Predictor(m).runtime == "onnx"


def test_auto_falls_back_to_float32_when_the_int8_graph_fails(monkeypatch):
    def broken(cls, *a, **k):
        raise RuntimeError("QLinearConv not implemented")

    monkeypatch.setattr(int8.Int8Graphs, "shipped", classmethod(broken))
    p = Predictor.load(DEFAULT_CHECKPOINT)
    assert p.runtime == "onnx" and "int8 graph failed" in p.runtime_note and "QLinearConv" in p.runtime_note


def test_unknown_runtime_is_refused_and_int8_failure_is_clear(monkeypatch):
    with pytest.raises(ValueError, match="runtime must be one of"):
        Predictor(build_model("compact"), runtime="int4")

    def broken(*a, **k):
        raise RuntimeError("quantizer exploded")

    monkeypatch.setattr(int8, "quantize_graph", broken)
    with pytest.raises(RuntimeUnavailable, match=r"\(int8\).*quantizer exploded"):
        Predictor(build_model("compact"), runtime="int8")


def test_export_int8_writes_the_graph_and_what_it_was_made_from(tmp_path, monkeypatch):
    """`kgn-viz export --int8` makes the file --runtime auto trusts: its key is the checkpoint's weights'."""
    import json

    from typer.testing import CliRunner

    from kgn_viz.commands.cli import app

    real = int8.calibration_inputs
    monkeypatch.setattr(int8, "calibration_inputs", lambda config: real(config, scenes=2))  # a faster calibration
    out = tmp_path / "kgn_int8.onnx"
    r = CliRunner().invoke(app, ["export", "--int8", "--onnx", str(out)])
    assert r.exit_code == 0, r.output
    assert "int8" in r.output and "int8 vs float32 scores" in r.output
    meta = json.loads(out.with_suffix(".json").read_text())
    shipped = Predictor.load(DEFAULT_CHECKPOINT, runtime="torch").model
    assert meta["weights_key"] == weights_key(shipped) and meta["recipe"] == int8.RECIPE
    monkeypatch.setattr(int8, "INT8_ASSET", out)
    monkeypatch.setattr(int8, "INT8_META", out.with_suffix(".json"))
    p = Predictor.load(DEFAULT_CHECKPOINT)
    assert p.runtime == "onnx-int8" and p.onnx.source == str(out)
