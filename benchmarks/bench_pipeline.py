"""Benchmark the KGN pipeline on one 640 x 480 frame with 100 detections (medians).

    .venv/bin/python benchmarks/bench_pipeline.py [--checkpoint assets/kgn.pt] [--model compact] [--repeats 30]
    .venv/bin/python benchmarks/bench_pipeline.py --preset hold   # a decode preset at its own threshold and top-k
                                                                  # (hold: the default decode as the app runs it)

Two runtimes in the same run, timed in alternation (so a load change on the shared machine
hits both alike), one thread each as the Predictor: ``--baseline`` (PyTorch eager; ``onnx``: float32
ONNX Runtime) and ``--runtime`` (auto: int8 ONNX Runtime for the shipped weights, float32 for others).
forward = resize + input + network + output offsets (Predictor.forward); preprocess = resize +
normalise/pad (no network); decode = peak suppression, top-k, offsets, orientation check (no PnP);
PnP = solve_batch on the 100 keypoint sets; depth = the refinement's depth lookup;
plane = the workspace filter's table-plane fit (RANSAC on the depth image); end-to-end = forward
(only the decoded keypoint head, as predict and eval run it) + full decode (incl. PnP, the depth
refinement and the workspace filter with its plane fit: the default decode's checks, ``DEFAULT_DECODE``).
Forward and end-to-end also print CPU-time medians: on the shared machine wall time = CPU time +
waiting for a core, so CPU time is the frame rate the pipeline reaches with a core to itself.
Threshold 0 so exactly top-k = 100 detections reach PnP (orientation check off for the same reason).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--checkpoint", default=None, help="default: assets/kgn.pt if present, else random weights")
    ap.add_argument("--model", default="compact", help="random-weight model when no checkpoint: compact | dla34")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (Predictor default: 1)")
    ap.add_argument("--baseline", default="torch", choices=["torch", "onnx"], help="the runtime timed beside --runtime")
    ap.add_argument("--runtime", default="auto", choices=["auto", "int8", "onnx"])
    ap.add_argument("--solver", default="IPPE")
    ap.add_argument("--keypoints", default="box")
    ap.add_argument("--preset", default=None,
                    help="time a decode preset (coverage | hold | hold-fine | paper) at its own threshold and top-k, the default "
                         "detections' instead of exactly 100 (threshold 0, top-k 100, orientation check off)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a DecodeParams field (repeatable), e.g. --set shadow_depth=0 to time the previous check")
    ap.add_argument("--depth-refine", default=None, help="off | surface | learned (default: DecodeParams' default)")
    ap.add_argument("--workspace", action=argparse.BooleanOptionalAction, default=None,
                    help="workspace filter (default: DecodeParams' default, on)")
    a = ap.parse_args()
    # the default install's behaviour: ONNX Runtime (auto) next to PyTorch

    import torch

    from kgn_viz.conventions import DEFAULT_K
    from kgn_viz.decode.pipeline import decode, detect, frame_plane
    from kgn_viz.network.model import build_model, count_parameters, network_input, prepare_frame
    from kgn_viz.decode.pnp import solve_batch
    from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor
    from kgn_viz.conventions import surface_depth, window_radius
    from kgn_viz.types import DEFAULT_DECODE, RGBDFrame

    ck = Path(a.checkpoint) if a.checkpoint else (DEFAULT_CHECKPOINT if DEFAULT_CHECKPOINT.is_file() else None)
    model = Predictor.load(ck).model if ck else build_model(a.model)
    pred_t = Predictor(model, threads=a.threads, runtime=a.baseline)
    pred = Predictor(model, threads=a.threads, runtime=a.runtime)
    rng = np.random.default_rng(0)
    frame = RGBDFrame(
        rng.integers(0, 255, (480, 640, 3), dtype=np.uint8),
        rng.uniform(0.5, 1.0, (480, 640)).astype(np.float32),
        DEFAULT_K,
    )
    try:  # a real frame if available: more realistic heatmaps
        from kgn_viz.io.sources import find_demo_dir
        from kgn_viz.io.frames import load_frame

        demo = find_demo_dir()
        if demo is not None and (demo / "color_img_0.png").is_file():
            frame = load_frame(demo / "color_img_0.png")
    except Exception:
        pass
    base = DEFAULT_DECODE  # the default decode's checks (hold's since the twenty-eighth pass)
    refine = a.depth_refine or base.depth_refine
    refine = refine if (refine != "learned" or pred.config.dz_head) else "surface"
    ws = base.workspace if a.workspace is None else a.workspace
    params = base.with_(threshold=0.0, topk=100, keypoint_type=a.keypoints, solver=a.solver, orientation_check=False,
                        depth_refine=refine, workspace=ws)
    if a.preset:  # the preset as the app and the CLI run it: its own (or the default) threshold, top-k, checks
        params = base.with_(keypoint_type=a.keypoints, solver=a.solver, depth_refine=refine,
                            workspace=ws).with_preset(a.preset)
    for kv in a.set:
        k, v = kv.split("=")
        kind = type(getattr(params, k))
        params = params.with_(**{k: bool(int(v)) if kind is bool else kind(v)})

    def med(fn, n=a.repeats):
        for _ in range(3):
            out = fn()
        ts = []
        for _ in range(n):
            t0 = time.perf_counter()
            out = fn()
            ts.append(time.perf_counter() - t0)
        return float(np.median(ts)) * 1e3, out

    def med_pair(fa, fb, n=a.repeats):
        """Wall and CPU-time medians (ms) of two functions timed in alternation: (wall a, wall b, cpu a, cpu b).

        CPU time (this process's, all threads) is what a frame costs when it has a core to itself; on the
        shared machine the wall time is that plus waiting for a core."""
        ts = {k: [] for k in ("wa", "wb", "ca", "cb")}
        for i in range(n + 3):
            for fn, w, c in ((fa, "wa", "ca"), (fb, "wb", "cb")):
                t0, c0 = time.perf_counter(), time.process_time()
                fn()
                if i >= 3:
                    ts[w].append(time.perf_counter() - t0)
                    ts[c].append(time.process_time() - c0)
        return tuple(float(np.median(ts[k])) * 1e3 for k in ("wa", "wb", "ca", "cb"))

    raw = pred.forward(frame)
    load0 = os.getloadavg()[0]
    ft_ms, fo_ms, ftc_ms, foc_ms = med_pair(lambda: pred_t.forward(frame), lambda: pred.forward(frame))
    pre_ms, _ = med(lambda: network_input(*prepare_frame(frame.rgb, frame.depth, frame.K, pred.config)[:2],
                                          pred.config.pad_multiple), n=a.repeats * 5)
    d_ms, det = med(lambda: detect(raw, params), n=a.repeats * 5)
    p_ms, res = med(lambda: solve_batch(det.keypoints, frame.K, a.keypoints, a.solver), n=a.repeats * 5)
    z_ms, _ = med(lambda: surface_depth(frame.depth, det.centers, window_radius(raw.scale)), n=a.repeats * 5)
    pl_ms, plane = med(lambda: frame_plane(frame, params.with_(workspace=True)), n=a.repeats * 5)
    full_ms, g = med(lambda: decode(raw, frame, params), n=a.repeats * 5)
    stages = {}  # per-stage medians of the full decode (Grasps.stage_ms)
    for _ in range(a.repeats * 2):
        for k, v in decode(raw, frame, params).stage_ms.items():
            stages.setdefault(k, []).append(v)
    # end-to-end as `predict` and `eval` run it: the forward computes only the decoded keypoint head
    et_ms, eo_ms, etc_ms, eoc_ms = med_pair(lambda: decode(pred_t.forward(frame, a.keypoints), frame, params),
                            lambda: decode(pred.forward(frame, a.keypoints), frame, params))
    fa_ms, f1_ms, _, _ = med_pair(lambda: pred.forward(frame), lambda: pred.forward(frame, a.keypoints))
    print(f"model {pred.config.name} ({count_parameters(model) / 1e6:.2f} M params), "
          f"input {pred.config.input_width} px wide, checkpoint {ck or 'random weights'}, {torch.get_num_threads()} threads")
    print(f"frame {frame.size[0]}x{frame.size[1]} ({frame.name}), detections {len(det)}, valid PnP {int(np.sum(res.valid))}; "
          f"runtime {pred.runtime}{' (' + pred.runtime_note + ')' if pred.runtime_note else ''}")
    print(f"load average {load0:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (wall times include waiting for a core)")
    print(f"forward     median {ft_ms:7.2f} ms  {pred_t.runtime:13s} (CPU time {ftc_ms:6.2f} ms)")
    print(f"forward     median {fo_ms:7.2f} ms  {pred.runtime:13s} (CPU time {foc_ms:6.2f} ms; {ft_ms / fo_ms:.2f}x {pred_t.runtime}'s speed)")
    print(f"forward     median {f1_ms:7.2f} ms  {pred.runtime:13s} with the {a.keypoints} keypoint head only "
          f"(all three: {fa_ms:.2f} ms)")
    print(f"preprocess  median {pre_ms:7.2f} ms  (resize + normalise/pad, part of forward)")
    print(f"decode      median {d_ms:7.2f} ms  (no PnP)")
    print(f"PnP         median {p_ms:7.2f} ms  ({a.keypoints} + {a.solver}, {len(det)} sets)")
    print(f"depth       median {z_ms:7.2f} ms  (refinement's depth lookup, {len(det)} windows)")
    print(f"plane fit   median {pl_ms:7.2f} ms  ({'table plane found' if plane is not None else 'no dominant plane'})")
    print(f"decode+PnP  median {full_ms:7.2f} ms  (incl. depth refinement: {params.depth_refine}, "
          f"workspace filter: {'on' if params.workspace else 'off'}; {len(g)} grasps kept"
          f"{', preset ' + a.preset if a.preset else ''})")
    print("  stages    " + ", ".join(f"{k} {np.median(v):.2f}" for k, v in stages.items()) + " ms (medians)")
    print(f"end-to-end  median {et_ms:7.2f} ms  -> {1000.0 / et_ms:5.1f} FPS  {pred_t.runtime:7s}  "
          f"(CPU time {etc_ms:6.2f} ms -> {1000.0 / etc_ms:5.1f} FPS on a free core)")
    print(f"end-to-end  median {eo_ms:7.2f} ms  -> {1000.0 / eo_ms:5.1f} FPS  {pred.runtime:7s}  "
          f"(CPU time {eoc_ms:6.2f} ms -> {1000.0 / eoc_ms:5.1f} FPS on a free core)")

if __name__ == "__main__":
    main()
