"""Screenshot of one recorded frame in rerun's bundled web viewer (headless Debian chromium).

    .venv/bin/python scripts/rerun_screenshot.py --out artifacts/rerun.png [--demo]

Logs a generator view (network outputs when assets/kgn.pt loads, else the ground-truth
oracle) decoded with the paper's defaults and its metrics, or with ``--demo`` the first KGN
demo frame with its reference predictions, through a live Recorder (``serve_web=True``), then
opens the viewer link and saves a PNG. Uses only the Recorder's public API, so the same
script shows any version's colours. Never downloads a browser.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from devkit.browser import screenshot
from kgn_viz.decode.pipeline import decode, encoded_labels
from kgn_viz.io.sources import find_demo_dir
from kgn_viz.io.frames import load_frame
from kgn_viz.evaluate.metrics import compute_metrics
from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor
from kgn_viz.recording.recorder import Recorder
from kgn_viz.synth.scene import generate_scene
from kgn_viz.types import DecodeParams


def _frame_and_raw(demo: bool):
    if demo:
        frame = load_frame(find_demo_dir() / "color_img_0.png")
    else:
        _, frames = generate_scene(seed=7, index=0, mode="single", density=(10, 30), n_views=1)
        frame = frames[0]
    try:
        return frame, Predictor.load(DEFAULT_CHECKPOINT).forward(frame)
    except Exception:
        return frame, encoded_labels(frame, 4)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="artifacts/rerun.png")
    ap.add_argument("--demo", action="store_true", help="the KGN demo frame (reference layer) instead of a generator view")
    ap.add_argument("--size", default="1600x1000")
    ap.add_argument("--wait-ms", type=int, default=20_000)
    a = ap.parse_args()
    frame, raw = _frame_and_raw(a.demo)
    params = DecodeParams()
    g = decode(raw, frame, params)
    m = compute_metrics(g.poses, frame.gt, 0.02, 30.0) if frame.gt is not None else None
    with tempfile.TemporaryDirectory() as tmp:
        rec = Recorder(Path(tmp) / "shot.rrd", source="screenshot", serve_web=True)
        rec.log_frame(frame, raw, 0)
        rec.log_decode(frame, g, params, m)
        rec.flush()
        # the viewer renders in software WebGL here: give it time, and the capture too
        screenshot(rec.web_url, a.out, a.size, lambda page: page.wait_for_timeout(a.wait_ms), timeout_ms=180_000)
        rec.close()
    print(f"saved {a.out}: {frame.name}, {len(g)} grasps")


if __name__ == "__main__":
    main()
