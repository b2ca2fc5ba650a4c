"""The app's Model choice without a browser: which checkpoints it offers, what switching to an
original KGN checkpoint does to the decode, and a second model's layer and metrics row."""

from __future__ import annotations

import numpy as np
import pytest

from kgn_viz.app.model_control import FLOAT_LABEL, ModelControl, model_choices
from kgn_viz.app.panels import CUSTOM_PRESET, shown_preset
from kgn_viz.app.models import load_model
from kgn_viz.app.state import AppState
from kgn_viz.app import text
from kgn_viz.io.frames import load_frame
from kgn_viz.io.sources import find_demo_dir
from kgn_viz.network.original_decode import ORIGINAL_SOLVERS
from kgn_viz.network.original_predictor import ORIGINAL_DECODE
from kgn_viz.settings import DEFAULT_CHECKPOINT
from kgn_viz.types import DecodeParams, ParamError
from devkit.original_seeded import write_seeded_checkpoint


@pytest.fixture(scope="module")
def models_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    write_seeded_checkpoint("v2", d / "kgnv2_seeded.pth")
    (d / "notes.txt").write_text("not a checkpoint")
    return d


@pytest.fixture(scope="module")
def shipped():
    return load_model(DEFAULT_CHECKPOINT, label="shipped", warmup=False)


@pytest.fixture(scope="module")
def original(models_dir):
    return load_model(models_dir / "kgnv2_seeded.pth", warmup=False)


@pytest.fixture(scope="module")
def frame():
    return load_frame(find_demo_dir(), index=0)


def test_choices_list_the_given_the_shipped_and_the_models_folder(models_dir, tmp_path):
    c = model_choices(None, models_dir)
    assert list(c) == [f"shipped ({DEFAULT_CHECKPOINT.name})", "kgnv2_seeded.pth"]
    # --checkpoint comes first (the app starts on it), and a file is listed once
    c = model_choices(models_dir / "kgnv2_seeded.pth", models_dir)
    assert list(c)[0] == "kgnv2_seeded.pth" and len(c) == 2
    assert list(model_choices(None, tmp_path / "absent")) == [f"shipped ({DEFAULT_CHECKPOINT.name})"]


def test_the_shipped_weights_are_offered_in_float32_beside_int8(tmp_path):
    """With the int8 default the list also has the shipped file in float32, and choosing it loads that runtime."""
    c = model_choices(None, tmp_path / "absent", float_twin=True)
    shipped = f"shipped ({DEFAULT_CHECKPOINT.name})"
    assert list(c) == [shipped, FLOAT_LABEL] and c[FLOAT_LABEL].path == c[shipped].path
    assert c[shipped].runtime is None and c[FLOAT_LABEL].runtime == "onnx"  # the app's runtime, and float32
    control = ModelControl(None, None, None, None, None, c, "auto")
    assert control.get(shipped).predictor.runtime == "onnx-int8"
    twin = control.get(FLOAT_LABEL)
    assert twin.predictor.runtime == "onnx" and "runtime onnx;" in twin.note()


def test_switching_to_an_original_checkpoint_starts_from_its_decode(shipped, original, frame):
    s = AppState(forward=None, params=DecodeParams(topk=77))
    s.set_model(shipped)
    s.set_frame(frame, "demo")
    assert s.params.topk == 77 and s.raw.original is None
    n_ours = len(s.grasps)
    s.set_model(original)
    s.set_frame(frame, "demo")
    assert s.params == ORIGINAL_DECODE and s.raw.original is not None
    assert s.serves() == (("box",), ORIGINAL_SOLVERS)
    assert s.usable_solvers() == [v for v in ("ITERATIVE", "EPNP", "P3P", "AP3P", "IPPE", "SQPNP")]
    assert len(s.grasps) > 0 and s.stats.n_forward == 2
    # what it cannot serve is refused by name, and the state holds
    with pytest.raises(ParamError, match="box keypoints only"):
        s.set_params(keypoint_type="tail", solver="EPNP")
    assert s.params.keypoint_type == "box"
    # the solver choice really changes the poses; the threshold slider works on its outputs
    before = s.grasps.poses.copy()
    s.set_params(solver="SQPNP")
    assert s.stats.n_forward == 2 and not np.allclose(s.grasps.poses, before)
    s.set_params(threshold=0.6)
    assert np.all(s.grasps.scores > 0.6)
    # the original's own decode is no preset; "coverage" over it means coverage's settings, not the original's
    assert shown_preset(ORIGINAL_DECODE, s.preset_base()) == CUSTOM_PRESET
    cov = s.params.with_preset("coverage", s.preset_base())
    assert (cov.threshold, cov.topk, cov.max_reproj) == (DecodeParams().threshold, DecodeParams().topk, 3.0)
    assert shown_preset(cov, s.preset_base()) == "coverage" and cov.collision is False  # the rest stays the original's
    # back to the shipped model: the app's own decode again
    s.set_model(shipped)
    s.set_frame(frame, "demo")
    assert s.params.topk == 77 and len(s.grasps) == n_ours


def test_second_model_gets_its_own_grasps_and_row(shipped, original, frame):
    s = AppState(forward=None)
    s.set_model(shipped)
    s.set_frame(frame, "demo")
    assert s.model_rows() == []
    c = s.comparison_for(original)
    c.run(frame, s.frame_index)
    s.set_comparison(c)
    rows = s.model_rows()
    assert [r.label for r in rows] == ["shipped", "kgnv2_seeded.pth"]
    assert rows[0].n == len(s.grasps) and rows[1].n == len(c.grasps) > 0
    assert c.params == ORIGINAL_DECODE  # the second model runs with the decode it serves
    # a real frame has no labels: the rows give the share of grasps on an object instead
    assert rows[0].metrics is None and rows[0].on_object is not None and 0 <= rows[1].on_object <= 1
    md = text.metrics_markdown(s)
    assert "Models on this frame" in md and "kgnv2_seeded.pth" in md
    # the second model follows the frame: a new frame runs it once
    ran = c.frame_index
    s.set_frame(frame, "again")
    assert c.frame_index == s.frame_index != ran
    s.set_comparison(None)
    assert s.model_rows() == []


def test_timing_readout_names_every_stage(shipped, original, frame):
    s = AppState(forward=None)
    for m in (shipped, original):
        s.set_model(m)
        s.set_frame(frame, "demo")
        md = text.timing_markdown(s, 5.0)
        for stage in ("640x480", "preprocess", "forward", "draw"):
            assert stage in md, (m.label, md)
        assert ("detect + PnP" if m is original else "PnP") in md
