"""The original KGN network (DLA-34 + DCN) against the ORIGINAL code's outputs.

Golden data (tests/data/kgn_original, see its README.md) was made by
``scripts/make_original_golden.py``: the original ivalab/KGN code, run through
``../shared/kgn_original/harness.py``, on checkpoints written by
``devkit.original_seeded``.  Here the same checkpoints are rebuilt, checked against
the shared state-dict key lists, loaded through ``load_original_checkpoint`` and run; the head
outputs must equal the original's within 1e-4 of each head's largest magnitude.
"""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from kgn_viz.network import deform_conv
from kgn_viz.network.deform_conv import DCN, modulated_deform_conv2d, modulated_deform_conv2d_reference
from kgn_viz.network.dla_dcn import HEADS_V1, HEADS_V2, KGNOriginalNet
from kgn_viz.network.original_checkpoint import (
    CheckpointMismatchError,
    OriginalCheckpointError,
    UnsafeCheckpointError,
    is_original_checkpoint,
    load_original_checkpoint,
)
from devkit.original_seeded import (
    build_seeded_model,
    golden_frame,
    keep_res_input,
    state_dict_digest,
    write_seeded_checkpoint,
)

GOLDEN = Path(__file__).parent / "data" / "kgn_original"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "kgn_original"
FRAMES = json.loads((GOLDEN / "frames.json").read_text())
REL_TOL = 1e-4
MARKER_ENV = "KGN_VIZ_TEST_MARKER"


@pytest.fixture(autouse=True, scope="module")
def _threads():
    n = torch.get_num_threads()
    torch.set_num_threads(min(n, 2))
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("kgn_original")
    return {v: write_seeded_checkpoint(v, d / f"seeded_{v}.pth") for v in ("v1", "v2")}


@pytest.fixture(scope="module")
def models(ckpts):
    return {v: load_original_checkpoint(p) for v, p in ckpts.items()}


def frame(name: str):
    """(rgb, depth, K) of a frames.json entry (as scripts/make_original_golden.py derives it)."""
    return golden_frame(FRAMES[name])


def network_input(version: str, name: str, golden) -> torch.Tensor:
    rgb, depth, _ = frame(name)
    x = keep_res_input(rgb, depth, "RGD" if version == "v1" else "RGBD")
    # the input must be the original's: shape, per-channel sums, border and centre windows
    assert tuple(x.shape) == tuple(golden["input_shape"])
    x64 = x[0].astype(np.float64)
    n = x64[0].size                     # per-pixel means: float32 round-off ~1e-6 per value
    np.testing.assert_allclose(x64.sum(axis=(1, 2)) / n, golden["input_sum"] / n, atol=1e-5)
    np.testing.assert_allclose((x64 * x64).sum(axis=(1, 2)) / n, golden["input_sumsq"] / n, rtol=1e-5)
    for wn in ("tl", "c"):
        y, xx = golden[f"input_crop_{wn}_yx"]
        n = golden[f"input_crop_{wn}"].shape[-1]
        np.testing.assert_allclose(x[0, :, y:y + n, xx:xx + n], golden[f"input_crop_{wn}"], rtol=0, atol=1e-6)
    return torch.from_numpy(x)


def head_errors(out: dict[str, torch.Tensor], golden) -> dict[str, float]:
    """max |ours - original| / max |original| per head, over everything the golden file stores."""
    heads = json.loads(str(golden["heads_json"]))
    pix = golden["pix"]
    errs = {}
    for name in heads:
        ours = out[name][0].numpy()
        pairs = []
        if name in golden.files:
            pairs.append((ours, golden[name][0]))
        if f"{name}_at_pix" in golden.files:
            pairs.append((ours.reshape(ours.shape[0], -1)[:, pix], golden[f"{name}_at_pix"]))
        for wn in ("tl", "c"):
            y, x = golden[f"crop_{wn}_yx"]
            g = golden[f"{name}_crop_{wn}"]
            pairs.append((ours[:, y:y + g.shape[1], x:x + g.shape[2]], g))
        scale = max(float(np.abs(g).max()) for _, g in pairs)
        errs[name] = max(float(np.abs(a - g).max()) for a, g in pairs) / scale
    return errs


CASES = [(v, f) for f in FRAMES for v in ("v1", "v2")]


@pytest.mark.parametrize("version,name", CASES, ids=[f"{v}-{f}" for v, f in CASES])
def test_heads_equal_original_code(models, version, name):
    golden = np.load(GOLDEN / f"{version}_{name}_heads.npz")
    model, spec = models[version]
    x = network_input(version, name, golden)
    with torch.inference_mode():
        out = model(x)
    assert list(out) == list(json.loads(str(golden["heads_json"])))
    for k, v in out.items():
        assert tuple(v.shape[-2:]) == (int(golden["out_height"]), int(golden["out_width"])), k
    errs = head_errors(out, golden)
    bad = {k: e for k, e in errs.items() if not e <= REL_TOL}
    assert not bad, f"heads differ from the original code (relative to each head's max): {errs}"


@pytest.mark.parametrize("wrong", ["swap_dy_dx", "planar"])
def test_head_comparison_catches_dcn_offset_order(models, monkeypatch, wrong):
    """Reading DCN offsets as (dx, dy) pairs, or as planar [dy..., dx...], must fail the comparison."""
    name = "frame1crop"
    golden = np.load(GOLDEN / f"v2_{name}_heads.npz")
    x = network_input("v2", name, golden)
    fast = deform_conv.modulated_deform_conv2d

    def wrong_order(inp, offset, mask, *a, **k):
        B, C2, H, W = offset.shape
        if wrong == "swap_dy_dx":
            offset = offset.reshape(B, C2 // 2, 2, H, W).flip(2).reshape(B, C2, H, W)
        else:
            offset = offset.reshape(B, 2, C2 // 2, H, W).transpose(1, 2).reshape(B, C2, H, W)
        return fast(inp, offset, mask, *a, **k)

    monkeypatch.setattr(deform_conv, "modulated_deform_conv2d", wrong_order)
    with torch.inference_mode():
        out = models["v2"][0](x)
    errs = head_errors(out, golden)
    assert min(errs.values()) > 100 * REL_TOL, errs


def test_seeded_checkpoints_match_shared_key_lists(ckpts):
    if not SHARED.is_dir():
        pytest.skip(f"{SHARED} (the shared facts beside the clone) is absent")
    for v, p in ckpts.items():
        doc = json.loads((SHARED / f"kgn{v}_state_dict.json").read_text())
        ck = torch.load(p, map_location="cpu", weights_only=True)
        assert set(ck) == {"epoch", "state_dict"} and isinstance(ck["epoch"], int)
        got = [[k, list(t.shape), str(t.dtype).replace("torch.", "")] for k, t in ck["state_dict"].items()]
        assert got == doc["keys"], v
        assert sum(t.numel() for k, t in ck["state_dict"].items()
                   if not k.endswith(("running_mean", "running_var", "num_batches_tracked"))) == doc["num_parameters"]
        if v == "v1":   # the train/test option set: RGBD, no refinement heads
            var = doc["variant_train_test_kgnv1_sh"]
            with torch.device("meta"):
                sd2 = KGNOriginalNet(var["heads"], 4).state_dict()
            assert [k for k, _, _ in doc["keys"] if k not in sd2] == var["keys_absent"]
            for k, (_, shape2) in var["shape_changes"].items():
                assert list(sd2[k].shape) == shape2


def test_loader_reads_the_variant_from_the_file(models, ckpts):
    (m1, s1), (_, s2) = models["v1"], models["v2"]
    assert (s1.version, s1.in_channels, s1.input_mod, s1.has_kpts_refine, s1.has_scales) == ("v1", 3, "RGD", True, False)
    assert (s2.version, s2.in_channels, s2.input_mod, s2.has_kpts_refine, s2.has_scales) == ("v2", 4, "RGBD", False, True)
    assert s1.head_channels == HEADS_V1 and s2.head_channels == HEADS_V2
    assert s1.epoch == 0 and s1.source == "seeded_v1.pth" and len(s1.sha256) == 64
    assert not m1.training
    with pytest.raises(Exception):
        s1.epoch = 3                      # frozen


def test_loader_accepts_module_prefix_bare_dict_and_optimizer(ckpts, tmp_path, models):
    sd = torch.load(ckpts["v2"], map_location="cpu", weights_only=True)["state_dict"]
    ref = models["v2"][0].state_dict()
    files = {   # DataParallel-prefixed keys + optimizer state (model_last.pth), and a bare state dict
        "prefixed.pth": {"epoch": 7, "state_dict": {"module." + k: v for k, v in sd.items()},
                         "optimizer": {"state": {}, "param_groups": [{"lr": 1e-4, "params": [0, 1]}]}},
        "bare.pth": dict(sd),
    }
    specs = {}
    for name, obj in files.items():
        torch.save(obj, tmp_path / name)
        m, specs[name] = load_original_checkpoint(tmp_path / name)
        assert is_original_checkpoint(tmp_path / name)
        assert specs[name].version == "v2"
        assert all(torch.equal(m.state_dict()[k], ref[k]) for k in ref)
    p, b = specs["prefixed.pth"], specs["bare.pth"]
    assert (p.module_prefix, p.epoch, p.has_optimizer) == (True, 7, True)
    assert (b.module_prefix, b.epoch, b.has_optimizer) == (False, None, False)


def test_is_original_checkpoint_tells_ours_apart(ckpts, tmp_path):
    assert is_original_checkpoint(ckpts["v1"])
    ours = {"model": {"backbone.stem.0.0.weight": torch.zeros(1)}, "config": {"name": "compact"},
            "format": "kgn-viz/1", "epoch": 3}
    assert not is_original_checkpoint(ours)
    torch.save(ours, tmp_path / "ours.pt")
    assert not is_original_checkpoint(tmp_path / "ours.pt")
    shipped = Path(__file__).resolve().parents[1] / "assets" / "kgn.pt"
    if shipped.is_file():
        assert not is_original_checkpoint(shipped)
    with pytest.raises(OriginalCheckpointError, match="kgn-viz checkpoint"):
        load_original_checkpoint(tmp_path / "ours.pt")


def test_wrong_missing_extra_keys_are_refused_with_the_list(ckpts, tmp_path):
    sd = dict(torch.load(ckpts["v1"], map_location="cpu", weights_only=True)["state_dict"])
    bad = dict(sd)
    del bad["ida_up.node_2.conv.conv_offset_mask.bias"]
    del bad["kpts_offset.2.bias"]
    bad["base.level9.weight"] = torch.zeros(3)
    bad["dla_up.ida_0.up_1.weight"] = torch.zeros(256, 1, 2, 2)
    bad["w.2.weight"] = torch.zeros(8, 256, 1, 1)
    torch.save({"epoch": 1, "state_dict": bad}, tmp_path / "bad.pth")
    with pytest.raises(CheckpointMismatchError) as ei:
        load_original_checkpoint(tmp_path / "bad.pth")
    e = ei.value
    assert sorted(e.missing) == ["ida_up.node_2.conv.conv_offset_mask.bias", "kpts_offset.2.bias"]
    assert e.unexpected == ["base.level9.weight"]
    assert sorted(k for k, _, _ in e.mismatched) == ["dla_up.ida_0.up_1.weight", "w.2.weight"]
    msg = str(e)
    for k in ("ida_up.node_2.conv.conv_offset_mask.bias", "kpts_offset.2.bias", "base.level9.weight",
              "dla_up.ida_0.up_1.weight", "(8, 256, 1, 1)", "(9, 256, 1, 1)", "bad.pth"):
        assert k in msg

    # a 4-channel first layer is read as RGBD: the whole net is then built for 4 channels
    four = dict(sd)
    four["base.base_layer.0.weight"] = torch.zeros(16, 4, 7, 7)
    torch.save({"epoch": 1, "state_dict": four}, tmp_path / "rgbd.pth")
    m, s = load_original_checkpoint(tmp_path / "rgbd.pth")
    assert (s.in_channels, s.input_mod) == (4, "RGBD")
    # an unknown head name is an unexpected key, not a silently added head
    extra = dict(sd)
    extra["foo.0.weight"], extra["foo.2.weight"] = torch.zeros(256, 64, 3, 3), torch.zeros(2, 256, 1, 1)
    torch.save({"epoch": 1, "state_dict": extra}, tmp_path / "extra.pth")
    with pytest.raises(CheckpointMismatchError, match="foo.2.weight"):
        load_original_checkpoint(tmp_path / "extra.pth")
    torch.save({"epoch": 1, "state_dict": {"hm.2.weight": torch.zeros(9, 256, 1, 1)}}, tmp_path / "nobase.pth")
    with pytest.raises(OriginalCheckpointError, match="base.base_layer.0.weight"):
        load_original_checkpoint(tmp_path / "nobase.pth")


def _write_marker(path):
    Path(path).write_text("code ran")


class _RunsCode:
    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (_write_marker, (self.path,))


def test_pickle_that_runs_code_is_refused(ckpts, tmp_path):
    marker = tmp_path / "marker.txt"
    evil = tmp_path / "evil.pth"
    sd = torch.load(ckpts["v2"], map_location="cpu", weights_only=True)["state_dict"]
    torch.save({"epoch": 0, "state_dict": sd, "extra": _RunsCode(marker)}, evil)
    for fn in (load_original_checkpoint, is_original_checkpoint):
        with pytest.raises(UnsafeCheckpointError, match="evil.pth"):
            fn(evil)
        assert not marker.exists()
    # the file really would run code with an unrestricted load (so the refusal above matters)
    torch.load(evil, map_location="cpu", weights_only=False)
    assert marker.exists()


def test_seeded_weights_are_deterministic(ckpts):
    a = build_seeded_model("v2")
    b = torch.load(ckpts["v2"], map_location="cpu", weights_only=True)["state_dict"]
    assert all(torch.equal(v, b[k]) for k, v in a.state_dict().items())
    # the golden data's weights: the same bits on the machine that made them; on another CPU the
    # calibration's float32 round-off may differ (the head comparison's tolerance covers that)
    golden = str(np.load(GOLDEN / "v2_frame0_heads.npz")["state_sha256"])
    if state_dict_digest(b) != golden:
        warnings.warn("seeded v2 weights differ in the last bits from those the golden data was made with")


# ----------------------------------------------------------------------- the DCN itself
@pytest.mark.parametrize("stride,pad,dil,groups", [(1, 1, 1, 1), (2, 1, 1, 1), (1, 2, 2, 2), (2, 0, 1, 3)])
def test_fast_dcn_equals_im2col_reference(stride, pad, dil, groups):
    g = torch.Generator().manual_seed(stride * 100 + pad * 10 + dil + groups)
    B, C, H, W, Co = 2, 6, 9, 11, 5
    Ho = (H + 2 * pad - (2 * dil + 1)) // stride + 1
    Wo = (W + 2 * pad - (2 * dil + 1)) // stride + 1
    x = torch.randn(B, C, H, W, generator=g)
    off = 3.0 * torch.randn(B, 18 * groups, Ho, Wo, generator=g)    # many samples off the image
    off[0, 0, 0, 0], off[0, 1, 0, 1] = -1.0, 0.25                    # the "> -1" boundary
    mask = torch.rand(B, 9 * groups, Ho, Wo, generator=g)
    w = torch.randn(Co, C, 3, 3, generator=g)
    b = torch.randn(Co, generator=g)
    a = modulated_deform_conv2d(x, off, mask, w, b, stride, pad, dil, groups)
    r = modulated_deform_conv2d_reference(x, off, mask, w, b, stride, pad, dil, groups)
    torch.testing.assert_close(a, r, rtol=1e-5, atol=1e-5)
    # zero offsets and unit mask: a plain convolution
    z = modulated_deform_conv2d(x, torch.zeros_like(off), torch.ones_like(mask), w, b, stride, pad, dil, groups)
    torch.testing.assert_close(z, F.conv2d(x, w, b, stride, pad, dil), rtol=1e-5, atol=1e-5)


def _conv_shifted(x, w, dy, dx):
    """conv2d (3x3, pad 1) reading x at (y + dy, x + dx), zero outside."""
    P = 1 + abs(dy) + abs(dx)
    xp = F.pad(x, (P, P, P, P))
    H, W = x.shape[-2:]
    return F.conv2d(xp[..., P - 1 + dy:P - 1 + dy + H + 2, P - 1 + dx:P - 1 + dx + W + 2], w)


@pytest.mark.parametrize("fn", [modulated_deform_conv2d, modulated_deform_conv2d_reference])
def test_dcn_offset_layout_is_interleaved_dy_dx(fn):
    """Offset channel 2k moves tap k down, channel 2k+1 moves it right."""
    g = torch.Generator().manual_seed(5)
    x = torch.randn(1, 3, 7, 8, generator=g)
    w = torch.randn(4, 3, 3, 3, generator=g)
    for ch in (0, 1, 8, 9, 17):
        k, axis = ch // 2, ch % 2
        off = torch.zeros(1, 18, 7, 8)
        off[:, ch] = 2.0
        wk = torch.zeros_like(w)
        wk.view(4, 3, 9)[:, :, k] = w.view(4, 3, 9)[:, :, k]
        ref = F.conv2d(x, w - wk, padding=1) + _conv_shifted(x, wk, 2 * (1 - axis), 2 * axis)
        torch.testing.assert_close(fn(x, off, torch.ones(1, 9, 7, 8), w, None, 1, 1, 1, 1), ref,
                                   rtol=1e-5, atol=1e-5)


def test_dcn_module_split_and_init():
    m = DCN(3, 4, kernel_size=3, stride=1, padding=1)
    assert sorted(n for n, _ in m.named_parameters()) == ["bias", "conv_offset_mask.bias",
                                                         "conv_offset_mask.weight", "weight"]
    assert m.conv_offset_mask.out_channels == 27
    x = torch.randn(1, 3, 6, 7)
    with torch.no_grad():
        m.bias.normal_()
        torch.testing.assert_close(m(x), 0.5 * F.conv2d(x, m.weight, None, padding=1) + m.bias.view(1, -1, 1, 1))
        # conv_offset_mask channel 1 = dx of tap 0, channels 18.. = mask logits
        m.conv_offset_mask.bias[1] = 1.0
        m.conv_offset_mask.bias[18:] = 30.0
        wk = torch.zeros_like(m.weight)
        wk.view(4, 3, 9)[:, :, 0] = m.weight.view(4, 3, 9)[:, :, 0]
        ref = F.conv2d(x, m.weight - wk, m.bias, padding=1) + _conv_shifted(x, wk, 0, 1)
        torch.testing.assert_close(m(x), ref, rtol=1e-5, atol=1e-5)
