"""Soak: server memory over 1,000 decode changes with two real browser tabs, recording off and on.

    nice -n 10 .venv/bin/python benchmarks/bench_soak.py [--moves 1000] [--every 100] [--cap-mb 3]

A KgnApp on a real ViserServer (the shipped checkpoint when it loads, else the ground-truth
oracle) with two headless chromium tabs connected. Each move assigns a decode slider
server-side (top-k and threshold in turn, always a real change), which re-decodes, redraws and
sends the scene to both tabs. Every ``--every`` moves the script waits until both tabs show the
current grasp count, then samples the server's RSS (this process: the app runs in it; the
browsers are other processes).

Phase 1, recording off: target RSS flat within 20 MB (max - min after the first sample).
Phase 2, recording on with a ``--cap-mb`` cap: the .rrd file must stop at the cap and the tabs
must get the "Recording stopped" notification.
"""

from __future__ import annotations

import argparse
import gc
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from devkit.browser import launch_chromium  # noqa: E402
from kgn_viz.limits import DEFAULT_LIMITS  # noqa: E402
from kgn_viz.settings import free_port  # noqa: E402

COUNT_JS = """() => { const st = window.__viserSceneTree ? window.__viserSceneTree.getState() : {}; let n = 0;
  for (const [k, v] of Object.entries(st)) if (k.startsWith('/scene/pred') && v.message.type === 'BatchedMeshesMessage')
    n += v.message.props.batched_positions.byteLength / 12; return n; }"""


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def drawn_per_side(app) -> int:
    """Grippers the tab should hold: the count COUNT_JS sees is one instance per drawn grasp
    per batched mesh under /scene/pred (read back once, at a quiet moment, as the unit)."""
    return app.drawn_counts()["pred"]


def run_phase(name: str, moves: int, every: int, scene: str, checkpoint, rrd, limits, playwright) -> dict:
    from kgn_viz.app.models import load_network, labels_forward
    from kgn_viz.app.server import KgnApp

    try:
        fwd, which = load_network(checkpoint), "network"
    except Exception as e:
        fwd, which = labels_forward, f"oracle ({e})"
    kw = {"limits": limits} if limits is not None else {}
    app = KgnApp(port=free_port(), forward=fwd, scene=scene, rrd=rrd, verbose=False, **kw).start(background=False)
    panels = app.panels
    browser = launch_chromium(playwright)
    pages = []
    try:
        for _ in range(2):
            page = browser.new_page(viewport={"width": 1024, "height": 700})
            page.goto(app.url)
            page.wait_for_function(f"() => ({COUNT_JS})() > 0", timeout=180_000)
            pages.append(page)
        panels.kgn.threshold.value = 0.1
        panels.kgn.orientation.value = False
        unit = None

        def sync() -> None:
            nonlocal unit
            time.sleep(0.2)
            n = drawn_per_side(app)
            for page in pages:
                if unit is None:  # instances per drawn grasp, learnt from the first settled tab
                    page.wait_for_timeout(1500)
                    c = page.evaluate(COUNT_JS)
                    unit = max(1, round(c / max(n, 1)))
                page.wait_for_function(f"() => ({COUNT_JS})() === {n * unit}", timeout=120_000, polling=20)

        sync()
        gc.collect()
        curve = [(0, rss_mb(), app.recording.recorder.path.stat().st_size if app.recording.recorder else 0)]
        print(f"[{name}] predictions from {which}; {len(app.state.grasps)} grasps; two tabs connected; "
              f"RSS {curve[0][1]:.1f} MB", flush=True)
        seen = [False] * len(pages)  # the cap's notification, per tab
        t0 = time.perf_counter()
        for i in range(1, moves + 1):
            if i % 2:
                panels.kgn.topk.value = 60 + (i * 7) % 90
            else:
                panels.kgn.threshold.value = round(0.1 + ((i * 3) % 20) / 100, 2)
            if i % every == 0:
                sync()
                seen = [a or page.get_by_text("Recording stopped").count() > 0 for a, page in zip(seen, pages)]
                gc.collect()
                size = app.recording.recorder.path.stat().st_size if app.recording.recorder is not None else 0
                if app.recording.recorder is None and app.recording.last_recording is not None and app.recording.last_recording.exists():
                    size = app.recording.last_recording.stat().st_size
                curve.append((i, rss_mb(), size))
                print(f"[{name}] move {i:5d}: RSS {curve[-1][1]:7.1f} MB  rrd {size / 1e6:7.2f} MB  "
                      f"({(time.perf_counter() - t0) / i * 1e3:.0f} ms/move)", flush=True)
        notified = seen
        rec = app.recording.recorder
        out = {"curve": curve, "notified": notified, "capped": bool(rec is not None and rec.capped),
               "path": None if rec is None else rec.path}
    finally:
        browser.close()
        app.stop()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--moves", type=int, default=1000)
    ap.add_argument("--every", type=int, default=100)
    ap.add_argument("--scene", default="single:0:0")
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--cap-mb", type=float, default=3.0, help="recording cap for phase 2 (MB; about 6 kB a move)")
    ap.add_argument("--skip-off", action="store_true")
    ap.add_argument("--skip-on", action="store_true")
    a = ap.parse_args()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        if not a.skip_off:
            r = run_phase("recording off", a.moves, a.every, a.scene, a.checkpoint, "off", None, p)
            rss = [m for _, m, _ in r["curve"]]
            spread = max(rss[1:]) - min(rss[1:]) if len(rss) > 2 else float("nan")
            print(f"recording off: RSS curve (MB) {' '.join(f'{m:.0f}' for m in rss)}")
            print(f"recording off: spread after move {a.every}: {spread:.1f} MB (target <= 20 MB: "
                  f"{'met' if spread <= 20 else 'MISSED'}); first -> last {rss[-1] - rss[0]:+.1f} MB")
        if not a.skip_on:
            cap = int(a.cap_mb * 1e6)
            with tempfile.TemporaryDirectory() as tmp:
                path = Path(tmp) / "soak.rrd"
                r = run_phase("recording on", a.moves, a.every, a.scene, a.checkpoint, str(path),
                              DEFAULT_LIMITS.with_(recording_max_bytes=cap), p)
                rss = [m for _, m, _ in r["curve"]]
                sizes = [s for _, _, s in r["curve"]]
                print(f"recording on: RSS curve (MB) {' '.join(f'{m:.0f}' for m in rss)}")
                print(f"recording on: rrd size (MB) {' '.join(f'{s / 1e6:.1f}' for s in sizes)}")
                final = path.stat().st_size if path.exists() else 0
                print(f"recording on: cap {cap / 1e6:.1f} MB, file stopped at {final / 1e6:.2f} MB, "
                      f"capped={r['capped']}, notification in tabs {r['notified']}")


if __name__ == "__main__":
    main()
