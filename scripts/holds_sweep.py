"""Which decode makes grasps hold: a few decode settings on a generated split (pybullet trials, GSR / GCR / OSR)
and on real frames (graspnet-baseline's collision judge, /work/shared/tools/real_judge.py).

    nice -n 10 .venv/bin/python scripts/holds_sweep.py --sim data/holds_val --variants base,occl \
        --out artifacts/sweep_val            # per-view rows appended to OUT/sim.jsonl (resumable), summary.md
    .venv/bin/python scripts/holds_sweep.py --real /work/shared/data/real_dev --real /work/shared/data/kgn_demo \
        --variants base,occl --out artifacts/sweep_real   # OUT/<variant>/<stem>.json, then the judge per variant

One network forward per frame, every setting decoded from the same outputs. Trials: per view at most
``--max-grasps`` (-1: no trials, metrics only) evenly spaced over the shown grasps (as `kgn-viz eval --sim`), one TrialWorld per view,
outcomes cached by pose so settings that keep a grasp share its trial. Each trial row keeps what the
hand hit (table / object) and how far before the grasp pose, the failure analysis of docs/sim_trials.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from kgn_viz.commands.predict import grasps_to_json
from kgn_viz.decode.pipeline import decode, frame_geometry
from kgn_viz.decode.score import SuccessModel, load_model
from kgn_viz.evaluate.metrics import TOLERANCES, compute_metrics_multi
from kgn_viz.evaluate.real_frames import frames_in
from kgn_viz.io.frames import load_frame
from kgn_viz.io.npz import load_npz
from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor
from kgn_viz.rates import COUNT_KEYS, Pool
from kgn_viz.settings import DEFAULT_RUNTIME, RUNTIMES
from kgn_viz.synth.dataset import list_views
from kgn_viz.trials import DEFAULT_PHYSICS, PHYSICS
from kgn_viz.trials.evaluate import prediction_labels, trial_indices
from kgn_viz.trials.world import OUTCOMES, TrialParams, TrialWorld, load_scene
from kgn_viz.types import DecodeParams

BASE = DecodeParams()
FIRST_SHOWN = 5  # the summary's "first 5": --first 5 tries them
PAPER = dict(threshold=0.3, nms_kernel=3, max_reproj=0.0, rank="score")


def variants() -> dict[str, DecodeParams]:
    """Named settings; new fields are looked up lazily so the script runs on the older decode too."""
    v: dict[str, dict] = {"base": {}, "paper": PAPER}
    fields = set(DecodeParams.__dataclass_fields__)
    if "shadow_depth" in fields:
        for s in (0.01, 0.02, 0.03, 0.05):
            v[f"shadow{s * 100:g}"] = dict(shadow_depth=s)
    if "noise_k" in fields:
        for k in (2.0, 3.0):
            v[f"noise{k:g}"] = dict(noise_k=k)
        for k in (2.0, 3.0):
            for s in (0.02, 0.03):
                v[f"noise{k:g}_shadow{s * 100:g}"] = dict(noise_k=k, shadow_depth=s)
    if "surface_backoff" in fields:
        for name in list(v):
            if name not in ("base", "paper"):
                v[name + "_sb"] = dict(v[name], surface_backoff=True)
    if "width_margin" in fields:
        for m in (0.01, 0.02):
            tag = f"w{m * 100:g}"
            v[tag] = dict(width_margin=m)
            for name in ("shadow2", "shadow3", "noise3", "noise3_shadow3", "noise3_sb", "noise3_shadow3_sb"):
                if name in v:
                    v[f"{tag}_{name}"] = dict(v[name], width_margin=m)
    for m in (0.0, 0.002):  # the surface test's tolerated overlap (default 4 mm)
        tag = f"m{m * 1000:g}"
        v[tag] = dict(collision_margin=m)
        for name in ("noise3", "noise3_sb", "w1_noise3_sb", "w1_noise3_shadow3_sb", "w2_noise3_sb"):
            if name in v:
                v[f"{tag}_{name}"] = dict(v[name], collision_margin=m)
    clear = dict(collision_margin=-0.003, width_margin=0.01, shadow_depth=0.02, noise_k=3.0)
    v["clear"] = clear
    if "min_success" in fields:  # the learned success score's threshold (docs/eval/holds_score_rule.txt)
        for t in (0.5, 0.7, 0.8):
            v[f"base_s{t * 100:g}"] = dict(min_success=t)
            v[f"clear_s{t * 100:g}"] = dict(clear, min_success=t)
    if "repair_turn" in fields:  # the named decodes (coverage, hold, hold-fine, paper) where the code has them
        from kgn_viz.types import DECODE_PRESETS

        v.update(DECODE_PRESETS)
    return {k: BASE.with_(**kw) for k, kw in v.items()}


def parse_variant(name: str) -> DecodeParams:
    """A named setting, fields written out (``shadow_depth=0.02+width_margin=0.01``; booleans as 0 / 1), or
    both: ``clear+repair_width=0.02`` (named settings first, fields on top)."""
    named = variants()
    if name in named:
        return named[name]
    p = BASE
    for part in name.split("+"):
        if part in named:
            p = p.with_(**{f: getattr(named[part], f) for f in named[part].__dataclass_fields__
                           if getattr(named[part], f) != getattr(BASE, f)})
            continue
        k, val = part.split("=")
        kind = type(getattr(BASE, k))
        p = p.with_(**{k: bool(int(val)) if kind is bool else kind(float(val)) if kind is int else kind(val)})
    return p


def sim_sweep(data: Path, names: list[str], out: Path, max_grasps: int, checkpoint: Path,
              score_model: SuccessModel | None = None, physics: str = DEFAULT_PHYSICS, first: int = 0,
              runtime: str = DEFAULT_RUNTIME) -> None:
    params = {n: parse_variant(n) for n in names}
    rows_path = out / "sim.jsonl"
    done = set()
    if rows_path.exists():
        for line in rows_path.read_text().splitlines():
            r = json.loads(line)
            done.add((r["view"], r["variant"]))
    pred = Predictor.load(checkpoint, runtime=runtime)
    views = list_views(data, "test")
    with rows_path.open("a") as fo:
        for vi, path in enumerate(views):
            vname = f"{Path(path).parent.name}/{Path(path).stem}"
            todo = [n for n in names if (vname, n) not in done]
            if not todo:
                continue
            frame = load_npz(path)
            raw = pred.forward(frame)
            cache: dict[bytes, dict] = {}
            runs = max_grasps >= 0 or first > 0
            with (TrialWorld(load_scene(path), TrialParams.physics(physics)) if runs else _NoWorld()) as world:
                T_wc = frame.camera_pose
                for n in todo:
                    p = params[n]
                    g = decode(raw, frame, p, frame_geometry(frame, p), score_model=score_model)
                    ms = compute_metrics_multi(g.poses, frame.gt, TOLERANCES)
                    shapes, matched = prediction_labels(frame, ms, len(g))
                    trials = []
                    idx, spread = trial_indices(len(g), max_grasps, first)
                    for i, even in zip(idx, spread):
                        key = np.round(g.poses[i], 6).tobytes() + np.float64(round(g.widths[i], 6)).tobytes()
                        if key not in cache:
                            T = T_wc @ g.poses[i]
                            r = world.run(T, float(g.widths[i]))
                            last = r.hand_poses[-1] if r.outcome.startswith("collision") else T
                            short = float((T[:3, 3] - last[:3, 3]) @ T[:3, 0])  # how far before the grasp pose
                            cache[key] = {"outcome": r.outcome, "contact": r.contact_body, "short_m": round(short, 4)}
                        trials.append({**cache[key], "i": int(i), "shape": shapes[i],
                                       "matched": bool(matched[i]) if matched is not None else None,
                                       "width": float(g.widths[i]), "score": float(g.scores[i]), "spread": bool(even)})
                    row = {"view": vname, "variant": n, "counts": g.counts, "n_pred": len(g),
                           "metrics": [{k: int(getattr(m, k)) for k in COUNT_KEYS} for m in ms], "trials": trials,
                           "first": first}
                    fo.write(json.dumps(row) + "\n")
                    fo.flush()
            print(f"[{vi + 1}/{len(views)}] {vname}", flush=True)
    summarize_sim(rows_path, names, out / "summary_sim.md")


class _NoWorld:
    """Stands in for a TrialWorld when no trials run (--max-grasps -1: GSR / GCR / OSR only)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def summarize_sim(rows_path: Path, names: list[str], md: Path) -> None:
    rows = [json.loads(x) for x in rows_path.read_text().splitlines()]
    shapes = sorted({t["shape"] for r in rows for t in r["trials"]})
    lines = ["| variant | views | GSR/GCR/OSR 1cm | 2cm | 3cm | trials | SSR % | " + " | ".join(shapes)
             + " | " + " | ".join(OUTCOMES) + " |", "|---" * (7 + len(shapes) + len(OUTCOMES)) + "|"]
    first_lines = []  # the first grasps in each view's order, where the rows have them (--first)
    for n in names:
        rs = [r for r in rows if r["variant"] == n]
        if not rs:
            continue
        pool = Pool(len(TOLERANCES))
        for r in rs:
            for i, m in enumerate(r["metrics"]):
                pool.add(i, **m)
        rates = pool.rates()
        tr = [t for r in rs for t in r["trials"] if t.get("spread", True)]  # rows before --first: all spread
        ok = lambda ts: 100.0 * sum(t["outcome"] == "success" for t in ts) / max(len(ts), 1)
        first_lines += first_grasps_line(n, rs, shapes, ok)
        cell = lambda ts: f"{ok(ts):.1f}" if ts else "-"  # --max-grasps -1: no spread trials, no SSR
        per = [f"{cell([t for t in tr if t['shape'] == s])} ({sum(t['shape'] == s for t in tr)})" for s in shapes]
        oc = [str(sum(t["outcome"] == o for t in tr)) for o in OUTCOMES]
        tol = [f"{100 * x['gsr']:.1f}/{100 * x['gcr']:.1f}/{100 * x['osr']:.1f}" for x in rates]
        lines.append(f"| {n} | {len(rs)} | " + " | ".join(tol) + f" | {len(tr)} | {cell(tr)} | " + " | ".join(per)
                     + " | " + " | ".join(oc) + " |")
    if first_lines:
        lines += ["", "First grasps in each view's order (what the app draws first and a robot tries first):", "",
                  "| variant | views | first grasp SSR % | first 5 SSR % (trials) | " + " | ".join(shapes) + " |",
                  "|---" * (4 + len(shapes)) + "|", *first_lines]
    md.write_text("\n".join(lines) + "\n")
    print(md.read_text())


def first_grasps_line(name: str, rows: list[dict], shapes: list[str], ok) -> list[str]:
    """The summary's line on each view's first grasps (top 1 and top ``FIRST_SHOWN``); [] unless every row tried
    them (--first)."""
    if not rows or any(r.get("first", 0) < FIRST_SHOWN for r in rows):
        return []
    top1 = [t for r in rows for t in r["trials"] if t["i"] == 0]
    top = [t for r in rows for t in r["trials"] if t["i"] < FIRST_SHOWN]
    per = [f"{ok([t for t in top if t['shape'] == s]):.1f} ({sum(t['shape'] == s for t in top)})" for s in shapes]
    return [f"| {name} | {len(rows)} | {ok(top1):.1f} | {ok(top):.1f} ({len(top)}) | " + " | ".join(per) + " |"]


def real_sweep(folders: list[Path], names: list[str], out: Path, checkpoint: Path, judge_python: str,
               score_model: SuccessModel | None = None, first: int = 0, runtime: str = DEFAULT_RUNTIME) -> None:
    pred = Predictor.load(checkpoint, runtime=runtime)
    paths = frames_in(folders)
    frames = [(fp, load_frame(fp)) for fp in paths]
    raws = [pred.forward(f) for _, f in frames]
    results = {}
    for n in names:
        d = out / n
        d.mkdir(parents=True, exist_ok=True)
        p = parse_variant(n)
        for (fp, f), raw in zip(frames, raws):
            g = decode(raw, f, p, frame_geometry(f, p), score_model=score_model)
            if first > 0:  # the first grasps in the decode's order only (the app draws its best 30)
                g = g.subset(np.arange(min(first, len(g))))
            (d / f"{Path(fp).stem}.json").write_text(json.dumps(grasps_to_json(g, f, p, raw)))
        env = dict(os.environ, GRASPNET_BASELINE="/work/ext/graspnet+graspnet-baseline",
                   GRASPNETAPI="/work/ext/graspnet+graspnetAPI")
        cmd = [judge_python, "/work/shared/tools/real_judge.py", "--json", str(d / "judge.json"), "judge",
               "--pred-dir", str(d), *map(str, paths)]
        txt = subprocess.run(cmd, env=env, capture_output=True, text=True).stdout
        (d / "judge.txt").write_text(txt)
        results[n] = json.loads((d / "judge.json").read_text())
    lines = ["| variant | grasps | both fine % | coll-free % | empty % | worst frame (both fine %) |", "|---|---|---|---|---|---|"]
    for n, r in results.items():
        t = r["pooled"]
        worst = min(r["frames"], key=lambda f: f["both_fine"] / max(f["n"], 1))
        lines.append(f"| {n} | {t['n']} | {100 * t['both_fine'] / max(t['n'], 1):.1f} | "
                     f"{100 * t['collision_free'] / max(t['n'], 1):.1f} | {100 * t['empty'] / max(t['n'], 1):.1f} | "
                     f"{worst['frame']} {100 * worst['both_fine'] / max(worst['n'], 1):.1f} ({worst['n']}) |")
    (out / "summary_real.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim", type=Path)
    ap.add_argument("--real", type=Path, action="append", default=[])
    ap.add_argument("--variants", default="base")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--max-grasps", type=int, default=20)
    ap.add_argument("--first", type=int, default=0,
                    help="sim: also try each view's first N grasps in the decode's order (the summary's first 1 and 5); "
                         "real: judge only each frame's first N (the app draws 30)")
    ap.add_argument("--physics", default=DEFAULT_PHYSICS, choices=list(PHYSICS),
                    help="trial physics (kgn_viz.trials.PHYSICS); 'fast' reproduces the sweeps before 23 Dec, 21:20 UTC")
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--judge-python", default="/work/judge-venv/bin/python")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--score-model", type=Path, default=None,
                    help="a success-score JSON to decode with instead of assets/success_score.json (a candidate's)")
    ap.add_argument("--runtime", default=DEFAULT_RUNTIME, choices=RUNTIMES, help="the network's runtime (as kgn-viz's)")
    a = ap.parse_args()
    candidate = load_model(a.score_model) if a.score_model is not None else None  # None: the shipped score
    if a.list:
        print("\n".join(variants()))
        return
    names = list(variants()) if a.variants == "all" else a.variants.split(",")
    a.out.mkdir(parents=True, exist_ok=True)
    if a.sim:
        sim_sweep(a.sim, names, a.out, a.max_grasps, a.checkpoint, candidate, a.physics, a.first, a.runtime)
    if a.real:
        real_sweep(a.real, names, a.out, a.checkpoint, a.judge_python, candidate, a.first, a.runtime)


if __name__ == "__main__":
    sys.exit(main())
