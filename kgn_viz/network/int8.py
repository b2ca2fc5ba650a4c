"""The network in int8: ONNX Runtime's static quantization of the float export, a ~1.7x faster forward on CPU.

QDQ graph with per-channel int8 weights and uint8 activations, each head's last layer in float32
(``output_nodes``); activation ranges are MinMax over calibration frames that the synthetic generator
renders from seeded scenes (``calibration_inputs``: never real frames). The choice of these settings
and the gates that made int8 the shipped default are in docs/eval/holds_twentysixth_rule.txt;
docs/runtime.md has the numbers.

- The shipped checkpoint's int8 graph ships as ``assets/kgn_int8.onnx``, with ``kgn_int8.json`` beside
  it (``kgn-viz export --int8 --onnx assets/kgn_int8.onnx``: ``write_graph``). Both record the weights
  key it was made from, so ``--runtime auto`` needs no calibration at start-up and a replaced
  checkpoint never runs a stale graph.
- Any other checkpoint is quantized on the first ``--runtime int8`` load (about 10 s: it renders
  the calibration scenes) and cached beside the float exports (``onnx.cached_bytes``).
- Fewer heads (``Predictor.forward(keypoint_types=...)``) are cut out of the full int8 graph with
  onnx's Extractor, so one calibration serves every head set and each keeps its quantization.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch.nn as nn

from kgn_viz.conventions import DEFAULT_K, DEFAULT_SIZE
from kgn_viz.network.model import network_input, prepare_frame
from kgn_viz.network.onnx import OnnxNetwork, cached_bytes, cached_export, weights_key
from kgn_viz.settings import REPO_ROOT

INT8_ASSET = REPO_ROOT / "assets" / "kgn_int8.onnx"  # the shipped checkpoint's int8 graph
INT8_META = INT8_ASSET.with_suffix(".json")  # what it was made from and how (write_graph)
KEY_FIELD = "kgn_viz_weights_key"  # metadata of an int8 graph: the float weights it was made from
RECIPE_FIELD = "kgn_viz_recipe"
RECIPE = "qdq-perchannel-s8w-u8a-minmax-floatheads-v1"  # part of the cache key: a new recipe means a new file
CALIBRATION_SEED = 5151  # its own seed: not a training, validation or test split's
CALIBRATION_SCENES = 12  # x 2 views = 24 frames; single / multi alternating, half clean, half with realism
CALIBRATION_VIEWS = 2


def calibration_inputs(config, scenes: int = CALIBRATION_SCENES, seed: int = CALIBRATION_SEED) -> list[np.ndarray]:
    """Network inputs of generated scenes (the model's own resize and normalisation)."""
    from kgn_viz.synth.scene import generate_scene  # pybullet: only when a graph must be quantized

    inputs = []
    for i in range(scenes):
        mode = "single" if i % 2 == 0 else "multi"
        realism = i % 4 >= 2  # with realism, K and size None: a random common sensor per view
        K, size = (None, None) if realism else (DEFAULT_K, DEFAULT_SIZE)
        _, frames = generate_scene(seed, i, mode, n_views=CALIBRATION_VIEWS, K=K, size=size, realism=realism)
        for f in frames:
            rgb, depth, _, _ = prepare_frame(f.rgb, f.depth, f.K, config)
            inputs.append(network_input(rgb, depth, config.pad_multiple))
    return inputs


def quantize_graph(float_onnx: bytes, inputs: list[np.ndarray], key: str = "") -> bytes:
    """Static int8 quantization of a float graph, activation ranges from ``inputs``; tagged with ``key``."""
    # Lazy: onnx and the quantizer take about a second to import, and only a new quantization needs them.
    import onnx
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Frames(CalibrationDataReader):
        def __init__(self):
            self.it = iter(inputs)

        def get_next(self):
            x = next(self.it, None)
            return None if x is None else {"x": x}

    with tempfile.TemporaryDirectory() as tmp:  # the quantizer reads and writes files
        src, pre, out = (Path(tmp) / n for n in ("float.onnx", "pre.onnx", "int8.onnx"))
        src.write_bytes(float_onnx)
        quant_pre_process(str(src), str(pre))
        quantize_static(str(pre), str(out), Frames(), quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        nodes_to_exclude=output_nodes(onnx.load(str(pre))))
        model = onnx.load(str(out))
    onnx.helper.set_model_props(model, {KEY_FIELD: key, RECIPE_FIELD: RECIPE})
    return model.SerializeToString()


def write_graph(model: nn.Module, path: str | Path) -> tuple[bytes, dict]:
    """Quantize ``model`` afresh; write the graph to ``path`` and what it was made from to ``path``.json."""
    key = weights_key(model)
    data = quantize_graph(cached_export(model)[0], calibration_inputs(model.config), key)
    meta = {"weights_key": key, "recipe": RECIPE,
            "calibration": f"{CALIBRATION_SCENES * CALIBRATION_VIEWS} frames of {CALIBRATION_SCENES} generated scenes, "
                           f"seed {CALIBRATION_SEED}",
            "made": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    path.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")
    return data, meta


def output_nodes(model) -> list[str]:
    """Each head's last node, and the convolution under hm's sigmoid: kept in float32 so that the
    outputs are not rounded to 8 bits (the keypoint offsets would move in steps of ~2 frame pixels)."""
    made = {o: n for n in model.graph.node for o in n.output}
    last = [made[o.name] for o in model.graph.output]
    return [n.name for n in last] + [made[n.input[0]].name for n in last if n.op_type == "Sigmoid"]


def head_subset(graph: bytes, heads: tuple[str, ...]) -> bytes:
    """The part of a graph that computes only ``heads`` (the same nodes and quantization)."""
    import onnx  # lazy, as in quantize_graph
    from onnx.utils import Extractor

    return Extractor(onnx.load_from_string(graph)).extract_model(["x"], list(heads)).SerializeToString()


def made_from(net: OnnxNetwork) -> str:
    """The weights key an int8 session's graph records ("" if none, or another recipe's)."""
    meta = net.session.get_modelmeta().custom_metadata_map
    return meta.get(KEY_FIELD, "") if meta.get(RECIPE_FIELD) == RECIPE else ""


class Int8Graphs:
    """The int8 graph of one set of weights (every head), and its cut-down sessions for fewer heads."""

    def __init__(self, key: str, threads: int | None, data: bytes):
        self.key, self.threads, self.data = key, threads, data

    @classmethod
    def shipped(cls, model: nn.Module, threads: int | None = 1,
                key: str | None = None) -> tuple["Int8Graphs", OnnxNetwork] | None:
        """The shipped int8 graph and its session when it was made from exactly these weights (``key``: theirs)."""
        key = key or weights_key(model)
        try:  # the sidecar first: no session is built for a checkpoint the asset is not for
            meta = json.loads(INT8_META.read_text())
            if meta.get("weights_key") != key or meta.get("recipe") != RECIPE:
                return None
            data = INT8_ASSET.read_bytes()
        except (OSError, ValueError):
            return None
        net = OnnxNetwork(data, threads, source=str(INT8_ASSET))
        return (cls(key, threads, data), net) if made_from(net) == key else None

    @classmethod
    def any(cls, model: nn.Module, threads: int | None = 1) -> tuple["Int8Graphs", OnnxNetwork]:
        """The shipped graph, else the cached one, else a new quantization (cached when the folder is writable)."""
        key = weights_key(model)  # hashes every weight: once
        found = cls.shipped(model, threads, key)
        if found is not None:
            return found
        data, path = cached_bytes(f"{key}-{RECIPE}", lambda: quantize_graph(
            cached_export(model)[0], calibration_inputs(model.config), key))
        return cls(key, threads, data), OnnxNetwork(data, threads, source=str(path) if path else "memory")

    def subset(self, heads: tuple[str, ...]) -> OnnxNetwork:
        """A session of only ``heads`` (cut from the full graph; cached by weights and heads)."""
        data, path = cached_bytes(f"{self.key}-{RECIPE}-{'+'.join(heads)}", lambda: head_subset(self.data, heads))
        return OnnxNetwork(data, self.threads, source=str(path) if path else "memory")
