"""Write the int8 graph of a checkpoint (default: the shipped one, to assets/kgn_int8.onnx and .json).

    .venv/bin/python scripts/quantize_checkpoint.py [--checkpoint CKPT] [--out PATH]

Calibration frames come from seeded generated scenes (kgn_viz.network.int8.calibration_inputs);
the graph records the weights key it was made from, so a replaced checkpoint never runs a stale graph.
"""

import argparse
import json
import time
from pathlib import Path

from kgn_viz.network.int8 import (CALIBRATION_SCENES, CALIBRATION_SEED, INT8_ASSET, RECIPE, calibration_inputs,
                                  quantize_graph)
from kgn_viz.network.onnx import export_onnx, weights_key
from kgn_viz.network.predictor import Predictor
from kgn_viz.settings import DEFAULT_CHECKPOINT


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--out", type=Path, default=INT8_ASSET)
    a = ap.parse_args()
    model = Predictor.load(a.checkpoint, runtime="torch").model
    t0 = time.perf_counter()
    inputs = calibration_inputs(model.config)
    t1 = time.perf_counter()
    data = quantize_graph(export_onnx(model), inputs, weights_key(model))
    a.out.write_bytes(data)
    a.out.with_suffix(".json").write_text(json.dumps({
        "weights_key": weights_key(model), "recipe": RECIPE, "checkpoint": a.checkpoint.name,
        "calibration": f"{len(inputs)} frames of {CALIBRATION_SCENES} generated scenes, seed {CALIBRATION_SEED}",
        "made": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }, indent=1) + "\n")
    print(f"wrote {a.out} ({len(data) / 1e6:.2f} MB): {len(inputs)} calibration frames in {t1 - t0:.1f} s, "
          f"quantized in {time.perf_counter() - t1:.1f} s")


if __name__ == "__main__":
    main()
