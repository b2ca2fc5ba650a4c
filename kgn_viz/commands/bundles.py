"""``predict --bundle OUT`` and a bundle as ``predict``'s input (kgn_viz.recording.bundle).

Written: the frame as decoded (input fixes applied), the decode settings, the model's identity (file name and
sha256 of the checkpoint), the grasps and the doctor's report. Read: a bundle's decode settings are the defaults
(options typed on the command line go over them), and predict says whether its grasps equal the bundle's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from kgn_viz.types import DecodeParams, RGBDFrame

BUNDLE_HELP = "Also write a bug bundle (one .bundle.zip: frame, intrinsics, decode settings, model file and sha256, " \
              "grasps, doctor report, kgn-viz version; docs/formats.md)."


def bundle_params(frame: RGBDFrame, params: DecodeParams, typed: frozenset) -> DecodeParams:
    """A bundle's decode settings with the options the user typed on top (``params`` for other frames)."""
    from kgn_viz.commands.options import DECODE_OPTIONS, decode_params
    from kgn_viz.recording.bundle import bundle_of

    doc = bundle_of(frame)
    if doc is None:
        return params
    saved = doc.get("decode", {})
    kw = {f: saved.get(f, getattr(params, f)) for f in DECODE_OPTIONS}
    kw.update({f: getattr(params, f) for f in typed})
    typer.echo(f"bundle {doc.get('source')}: decode settings restored (written by kgn-viz {doc.get('kgn_viz_version')}, "
               f"model {doc.get('model', {}).get('file')})")
    return decode_params(**kw)


# Predictor.runtime -> the --runtime value that runs it again
RUNTIME_OPTION = {"onnx-int8": "int8", "onnx": "onnx", "torch": "torch"}


def compare_to_bundle(frame: RGBDFrame, grasps, runtime: str | None = None) -> None:
    """Say whether the grasps equal those the bundle recorded (same model, runtime and settings: they should)."""
    from kgn_viz.recording.bundle import bundle_of

    doc = bundle_of(frame)
    if doc is None:
        return
    saved = np.asarray([g["pose"] for g in doc["outputs"]["grasps"]], np.float64).reshape(-1, 4, 4)
    same = saved.shape == grasps.poses.shape and np.allclose(saved, grasps.poses, atol=1e-6)
    why = "another model or settings?"
    was = doc.get("model", {}).get("runtime")
    if not same and was and runtime and was != runtime:
        why = f"the bundle ran {was}, this run {runtime}: --runtime {RUNTIME_OPTION.get(was, was)} runs it as it was"
    typer.echo(f"bundle: {len(grasps)} grasps, the bundle recorded {len(saved)}: "
               + ("the same grasps" if same else f"they differ ({why})"))


def checkpoint_identity(pred, checkpoint, model: dict) -> dict:
    """``model`` (predict's identity) with the checkpoint's sha256 and file name."""
    from kgn_viz.network.predictor import DEFAULT_CHECKPOINT
    from kgn_viz.recording.bundle import file_sha256

    path = Path(checkpoint) if checkpoint else Path(DEFAULT_CHECKPOINT)
    out = dict(model)
    out.setdefault("file", path.name)
    if not out.get("sha256") and path.is_file():
        out["sha256"] = file_sha256(path)
    return out


def write_predict_bundle(out: Path, frame: RGBDFrame, params: DecodeParams, grasps, model: dict, source: str) -> Path:
    from kgn_viz.doctor import run_doctor
    from kgn_viz.recording.bundle import write_bundle

    report = run_doctor(frame, file=Path(source).name, index=(frame.meta.get("recording") or {}).get("frame"))
    path = write_bundle(out, frame, params, grasps, model, report.to_json(), source=source,
                        settings={"prediction_source": "network"})
    typer.echo(f"wrote {path}")
    return path
