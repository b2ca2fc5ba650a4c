"""ONNX export and ONNX Runtime inference: same raw outputs and decoded grasps as PyTorch, cache, fallback."""

import numpy as np
import pytest
import torch

from kgn_viz.network import onnx as onnx_runtime
from kgn_viz.decode.pipeline import decode
from kgn_viz.network.model import build_model
from kgn_viz.network.onnx import OnnxNetwork, RuntimeUnavailable, cache_dir, export_onnx, weights_key
from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor
from kgn_viz.synth.scene import generate_scene
from kgn_viz.types import DecodeParams

pytest.importorskip("onnxruntime")

TOL = 1e-4


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv(onnx_runtime.CACHE_ENV, str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def frame():
    _, frames = generate_scene(seed=123, index=0, mode="single", density=(10, 30), n_views=1)
    return frames[0]


def _max_diff(a, b) -> float:
    """Largest difference in units of each output's tolerance (< 1 passes): 1e-4 for scores, reg,
    widths and dz; 1e-3 output px (0.008 frame px) for the keypoint offsets, which reach tens of
    output pixels and differ by up to 2.6e-4 px between the runtimes in a full test run (float32
    summation order; 6e-5 when run alone)."""
    pairs = [(a.hm, b.hm, 1e-4), (a.reg, b.reg, 1e-4), (a.w, b.w, 1e-4), (a.dz, b.dz, 1e-4)]
    pairs += [(a.kpt[k], b.kpt[k], 1e-3) for k in a.kpt]
    return max(float(np.abs(x - y).max()) / tol for x, y, tol in pairs)


def test_shipped_network_same_outputs_and_grasps(frame):
    onnx = Predictor.load(DEFAULT_CHECKPOINT, runtime="onnx")
    ref = Predictor.load(DEFAULT_CHECKPOINT, runtime="torch")
    assert onnx.runtime == "onnx" and ref.runtime == "torch"
    a, b = onnx.forward(frame), ref.forward(frame)
    assert a.hm.shape == b.hm.shape and a.scale == b.scale
    assert set(a.kpt) == set(b.kpt)
    assert _max_diff(a, b) < 1.0
    params = DecodeParams(threshold=0.3, topk=100, depth_refine="learned")
    ga, gb = decode(a, frame, params), decode(b, frame, params)
    assert len(gb) > 0, "the shipped network finds grasps on a generated frame"
    assert len(ga) == len(gb) and ga.counts == gb.counts
    np.testing.assert_array_equal(ga.classes, gb.classes)
    np.testing.assert_allclose(ga.scores, gb.scores, atol=TOL)
    np.testing.assert_allclose(ga.centers, gb.centers, atol=1e-3)  # px: offsets x 8 px per output px
    np.testing.assert_allclose(ga.poses, gb.poses, atol=1e-4)
    np.testing.assert_allclose(ga.widths, gb.widths, atol=TOL)


def test_dynamic_input_sizes():
    torch.manual_seed(0)
    m = build_model("compact").eval()
    net = OnnxNetwork(export_onnx(m))
    for h, w in ((240, 320), (176, 224), (480, 640)):
        x = np.random.default_rng(h).standard_normal((1, 4, h, w)).astype(np.float32)
        out = net(x)
        assert out["hm"].shape == (1, 9, h // 4, w // 4)
        assert onnx_runtime.max_difference(m, net, x) < TOL


def test_cache_is_keyed_by_the_weights(tmp_path):
    torch.manual_seed(1)
    m = build_model("compact")
    p1 = Predictor(m, runtime="onnx")
    path = cache_dir() / f"{weights_key(m)}.onnx"
    assert path.is_file() and p1.onnx.source == str(path)
    assert Predictor(m, runtime="onnx").onnx.source == str(path)  # second load reads the cache
    with torch.no_grad():
        m.heads["hm"][-1].bias.add_(1.0)  # a replaced checkpoint: new weights, new file
    assert weights_key(m) != path.stem
    p2 = Predictor(m, runtime="onnx")
    assert p2.onnx.source != str(path)
    frame = _small_frame()
    assert _max_diff(p2.forward(frame), Predictor(m, runtime="torch").forward(frame)) < 1.0


def test_cache_keeps_the_newest_exports(monkeypatch):
    monkeypatch.setattr(onnx_runtime, "CACHE_KEEP", 2)
    keys = []
    for seed in range(3):
        torch.manual_seed(seed)
        m = build_model("compact")
        Predictor(m, runtime="onnx")
        keys.append(weights_key(m))
    assert sorted(p.stem for p in cache_dir().glob("*.onnx")) == sorted(keys[1:])


def test_unwritable_cache_keeps_the_export_in_memory(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv(onnx_runtime.CACHE_ENV, str(blocker / "onnx"))
    p = Predictor(build_model("compact"), runtime="onnx")
    assert p.runtime == "onnx" and p.onnx.source == "memory"


def test_auto_falls_back_to_torch_and_onnx_says_why(monkeypatch):
    def unavailable(*a, **k):
        raise RuntimeUnavailable("onnxruntime is not installed (pip install onnxruntime)")

    monkeypatch.setattr(OnnxNetwork, "from_model", classmethod(lambda cls, *a, **k: unavailable()))
    p = Predictor(build_model("compact"))  # default: auto
    assert p.runtime == "torch" and "onnxruntime is not installed" in p.runtime_note
    assert p.forward(_small_frame()).hm.shape[0] == 9
    with pytest.raises(RuntimeUnavailable, match="onnxruntime is not installed"):
        Predictor(build_model("compact"), runtime="onnx")
    with pytest.raises(ValueError, match="runtime must be one of"):
        Predictor(build_model("compact"), runtime="tensorrt")


def test_export_command(tmp_path):
    from typer.testing import CliRunner

    from kgn_viz.commands.cli import app

    out = tmp_path / "kgn.onnx"
    r = CliRunner().invoke(app, ["export", "--onnx", str(out)])
    assert r.exit_code == 0, r.output
    assert out.stat().st_size > 1e6 and "max abs difference" in r.output
    net = OnnxNetwork(out.read_bytes())
    assert "hm" in net.names and "kpt_box" in net.names
    r = CliRunner().invoke(app, ["eval", "--data", str(tmp_path), "--runtime", "tensorrt"])
    assert r.exit_code != 0 and "--runtime" in r.output


def _small_frame():
    from test_train import sphere_frame

    return sphere_frame(np.random.default_rng(0))


def test_one_keypoint_type_forward_matches_the_full_forward(frame):
    """forward(frame, "box") runs only the box keypoint head (a smaller graph in ONNX Runtime), with
    the same outputs as the full forward; decoding another type from it is refused clearly."""
    onnx = Predictor.load(DEFAULT_CHECKPOINT, runtime="onnx")
    ref = Predictor.load(DEFAULT_CHECKPOINT, runtime="torch")
    full = ref.forward(frame)
    for pred in (onnx, ref):
        one = pred.forward(frame, "box")
        assert set(one.kpt) == {"box"}
        assert _max_diff(one, full) < 1.0  # over the heads `one` has
        params = DecodeParams(threshold=0.3, topk=100, depth_refine="learned")
        np.testing.assert_allclose(decode(one, frame, params).poses, decode(full, frame, params).poses, atol=1e-4)
        with pytest.raises(ValueError, match="no .tetra. keypoint head"):
            decode(one, frame, params.with_(keypoint_type="tetra", solver="P3P"))
    assert set(onnx.forward(frame, ("tetra", "tail")).kpt) == {"tetra", "tail"}
    assert len(onnx._onnx_subsets) == 2  # one session per set of heads, reused
    onnx.forward(frame, "box")
    assert len(onnx._onnx_subsets) == 2
    with pytest.raises(ValueError, match="unknown keypoint type"):
        onnx.forward(frame, "star")
