"""Train the learned success score (kgn_viz/decode/score.py) on pybullet trial outcomes of generated scenes.

    nice -n 10 .venv/bin/python scripts/score_train.py collect --data data/score_train --out artifacts/score
    .venv/bin/python scripts/score_train.py fit --out artifacts/score --model assets/success_score.json
    (fourth pass: --decodes default,clearance,hold on several splits, one OUT each; fit --rows OUT1 --rows OUT2 ...)
    .venv/bin/python scripts/score_train.py refeature --data data/score_train5 --rows artifacts/score8_5 --out NEW
    (ninth pass: the same rows' features recomputed with new features, outcomes kept, no trials)

collect: per view one network forward, the default and the clearance decode (docs/holds.md), at most
``--max-grasps`` evenly spaced grasps of each, one pybullet trial per distinct grasp (as `kgn-viz eval
--sim`), one row per (decode, grasp) with its features and outcome in OUT/trials.jsonl (resumable).
fit: logistic regression and a small MLP (numpy, full-batch Adam), scene-grouped 5-fold cross-validation
on the training scenes only; the model with the higher cross-validated AUC is written as JSON.
Generated scenes only: real frames never enter.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from kgn_viz.decode.pipeline import decode, frame_geometry
from kgn_viz.decode.score import CLIP, FEATURES, SuccessModel, grasp_features, load_model
from kgn_viz.evaluate.metrics import TOLERANCES, compute_metrics_multi
from kgn_viz.io.npz import load_npz
from kgn_viz.network.predictor import DEFAULT_CHECKPOINT, Predictor
from kgn_viz.synth.dataset import list_views
from kgn_viz.trials.evaluate import prediction_labels, subset
from kgn_viz.trials.world import TrialParams, TrialWorld, load_scene
from kgn_viz.types import DecodeParams

DECODES = {"default": DecodeParams(),
           "clearance": DecodeParams(collision_margin=-0.003, width_margin=0.01, shadow_depth=0.02, noise_k=3.0),
           # the grasps the hold preset scores: levelled and repaired, before its threshold (fourth pass)
           "hold": DecodeParams().with_preset("hold").with_(min_success=0.0),
           # hold with the surface back-off capped at 6 mm / 1 cm, before its threshold (eighth pass)
           "hold_sb6": DecodeParams().with_preset("hold").with_(min_success=0.0, surface_backoff=True, max_backoff=0.006),
           "hold_sb10": DecodeParams().with_preset("hold").with_(min_success=0.0, surface_backoff=True, max_backoff=0.01)}


def _decoded(pred: Predictor, frame, decodes: list[str], max_grasps: int):
    """Per decode with grasps: (name, grasps, features, shapes, the evenly spaced indices that get trials)."""
    raw = pred.forward(frame)
    for dname in decodes:
        p = DECODES[dname]
        geo = frame_geometry(frame, p)
        g = decode(raw, frame, p, geo)
        if len(g) == 0:
            continue
        feats = grasp_features(g.poses, g.widths, g.scores, g.reproj_errors, frame.depth, frame.K, g.plane,
                               geo.points, p.finger_clearance)
        shapes, _ = prediction_labels(frame, compute_metrics_multi(g.poses, frame.gt, TOLERANCES), len(g))
        yield dname, g, feats, shapes, subset(len(g), max_grasps)


def _view_name(data: Path, path) -> str:
    return f"{data.name}/{Path(path).parent.name}/{Path(path).stem}"  # splits share scene names


def collect(data: Path, out: Path, max_grasps: int, checkpoint: Path, decodes: list[str]) -> None:
    rows_path = out / "trials.jsonl"
    done = set()
    if rows_path.exists():
        done = {json.loads(x)["view"] for x in rows_path.read_text().splitlines()}
    pred = Predictor.load(checkpoint)
    views = list_views(data, "test")
    with rows_path.open("a") as fo:
        for vi, path in enumerate(views):
            vname = _view_name(data, path)
            if vname in done:
                continue
            frame = load_npz(path)
            cache: dict[bytes, str] = {}
            rows = []
            with TrialWorld(load_scene(path), TrialParams()) as world:
                for dname, g, feats, shapes, idx in _decoded(pred, frame, decodes, max_grasps):
                    for i in idx:
                        key = np.round(g.poses[i], 6).tobytes() + np.float64(round(g.widths[i], 6)).tobytes()
                        if key not in cache:
                            cache[key] = world.run(frame.camera_pose @ g.poses[i], float(g.widths[i])).outcome
                        rows.append({"view": vname, "decode": dname, "shape": shapes[i], "outcome": cache[key],
                                     "features": [round(float(v), 6) for v in feats[i]]})
            for r in rows:
                fo.write(json.dumps(r) + "\n")
            if not rows:  # still mark the view done
                fo.write(json.dumps({"view": vname, "decode": None, "shape": None, "outcome": None, "features": None}) + "\n")
            fo.flush()
            print(f"[{vi + 1}/{len(views)}] {vname}: {len(rows)} rows", flush=True)


def refeature(data: Path, src: Path, out: Path, max_grasps: int, checkpoint: Path) -> None:
    """Recompute the features of ``src``'s rows (collected on ``data``) with this code, keeping their outcomes: the
    decode is re-run as collected (same decodes, same grasps); a view whose grasps no longer match the features it
    was collected with (1e-4) is dropped and counted. No trials are run."""
    by_view: dict[str, list[dict]] = {}
    for x in (src / "trials.jsonl").read_text().splitlines():
        r = json.loads(x)
        by_view.setdefault(r["view"], []).append(r)
    pred = Predictor.load(checkpoint)
    kept = dropped = 0
    with (out / "trials.jsonl").open("w") as fo:
        for path in list_views(data, "test"):
            old = [r for r in by_view.get(_view_name(data, path), []) if r["features"] is not None]
            if not old:
                continue
            decodes = list(dict.fromkeys(r["decode"] for r in old))
            new = [(dname, i, feats[i]) for dname, g, feats, shapes, idx in _decoded(pred, load_npz(path), decodes,
                                                                                   max_grasps) for i in idx]
            n_old = len(old[0]["features"])
            if len(new) != len(old) or any(d != r["decode"] or np.abs(f[:n_old] - r["features"]).max() > 1e-4
                                           for (d, _, f), r in zip(new, old)):
                dropped += len(old)
                continue
            for (_, _, f), r in zip(new, old):
                fo.write(json.dumps({**r, "features": [round(float(v), 6) for v in f]}) + "\n")
            kept += len(old)
    print(f"{src} -> {out}: {kept} rows refeatured, {dropped} dropped (decode no longer reproduces them)")


def load_rows(outs: list[Path]):
    rows = [json.loads(x) for out in outs for x in (out / "trials.jsonl").read_text().splitlines()]
    rows = [r for r in rows if r["features"] is not None]
    X = np.array([r["features"][:len(FEATURES)] for r in rows], np.float64)  # rows collected before "noise" was dropped keep it last
    y = np.array([r["outcome"] == "success" for r in rows], np.float64)
    groups = np.array([r["view"].rsplit("/", 1)[0] for r in rows])  # the scene (with its split, where recorded)
    return rows, X, y, groups


def train(X, y, hidden: int, steps: int = 1500, l2: float = 1e-3, seed: int = 0) -> dict:
    """Full-batch Adam on the mean log-loss + l2; hidden 0 = logistic regression."""
    mean, std = X.mean(0), X.std(0) + 1e-6
    Z = np.clip((X - mean) / std, -CLIP, CLIP)  # as SuccessModel.predict sees them
    rng = np.random.default_rng(seed)
    shapes = [(Z.shape[1], 1)] if hidden == 0 else [(Z.shape[1], hidden), (hidden, 1)]
    params = []
    for a, b in shapes:
        params += [rng.normal(0, 1 / np.sqrt(a), (a, b)), np.zeros(b)]
    m = [np.zeros_like(q) for q in params]
    v = [np.zeros_like(q) for q in params]
    for it in range(1, steps + 1):
        hs = [Z]
        h = Z
        for li in range(len(shapes)):
            h = h @ params[2 * li] + params[2 * li + 1]
            if li < len(shapes) - 1:
                h = np.tanh(h)
                hs.append(h)
        p = 1 / (1 + np.exp(-h[:, 0]))
        g = ((p - y) / len(y))[:, None]
        grads = [None] * len(params)
        for li in reversed(range(len(shapes))):
            grads[2 * li] = hs[li].T @ g + l2 * params[2 * li]
            grads[2 * li + 1] = g.sum(0)
            if li > 0:
                g = (g @ params[2 * li].T) * (1 - hs[li] ** 2)
        for k, (q, gr) in enumerate(zip(params, grads)):
            m[k] = 0.9 * m[k] + 0.1 * gr
            v[k] = 0.999 * v[k] + 0.001 * gr ** 2
            q -= 0.02 * (m[k] / (1 - 0.9 ** it)) / (np.sqrt(v[k] / (1 - 0.999 ** it)) + 1e-8)
    layers = [{"W": params[2 * i].tolist(), "b": params[2 * i + 1].tolist()} for i in range(len(shapes))]
    return {"features": list(FEATURES), "clip": CLIP, "mean": mean.tolist(), "std": std.tolist(), "layers": layers,
            "kind": "logistic" if hidden == 0 else f"mlp{hidden}"}


def auc(p, y) -> float:
    order = np.argsort(p)
    ranks = np.empty(len(p))
    ranks[order] = np.arange(1, len(p) + 1)
    pos = y > 0.5
    n1, n0 = pos.sum(), (~pos).sum()
    return float((ranks[pos].sum() - n1 * (n1 + 1) / 2) / max(n1 * n0, 1))


def breakdown(rows: list[dict], y: np.ndarray, P: np.ndarray, shipped: np.ndarray) -> list[str]:
    """AUC per decode, and per shape of the hold decode's grasps: cross-validated ``P`` against the shipped score on
    the same rows (a pooled AUC also rewards telling one decode's grasps from another's)."""
    dec = np.array([r["decode"] for r in rows])
    shape = np.array([r["shape"] for r in rows])
    groups = [(f"decode {d}", dec == d) for d in np.unique(dec)]
    groups += [(f"hold, {s}", (dec == "hold") & (shape == s)) for s in np.unique(shape[dec == "hold"])]
    return [f"  {name}: {m.sum()} rows, {100 * y[m].mean():.1f} % success, AUC shipped {auc(shipped[m], y[m]):.3f}, "
            f"cross-validated {auc(P[m], y[m]):.3f}" for name, m in groups if m.sum() >= 50]


def fit(out: Path, model_path: Path, rows_from: list[Path], hiddens: tuple[int, ...]) -> None:
    rows, X, y, groups = load_rows(rows_from or [out])
    scenes = np.unique(groups)
    fold = {s: i % 5 for i, s in enumerate(scenes)}
    fid = np.array([fold[s] for s in groups])
    report = [f"{len(y)} trial rows from {len(scenes)} scenes, {100 * y.mean():.1f} % success"]
    best = None
    shipped = load_model().predict(X)  # the shipped score on the same rows, for every breakdown
    for hidden in hiddens:
        P = np.zeros(len(y))
        for k in range(5):
            tr = fid != k
            P[~tr] = SuccessModel(train(X[tr], y[tr], hidden)).predict(X[~tr])
        ll = float(-np.mean(y * np.log(P + 1e-9) + (1 - y) * np.log(1 - P + 1e-9)))
        line = f"hidden {hidden}: CV log-loss {ll:.4f}, AUC {auc(P, y):.4f}"
        for t in (0.3, 0.5, 0.7):
            keep = P >= t
            line += f"; p>={t}: keeps {100 * keep.mean():.1f} %, success {100 * y[keep].mean():.1f} %"
        report.append(line)
        report += breakdown(rows, y, P, shipped)
        a_ = auc(P, y)
        if best is None or a_ > best[0]:  # ranking is what the score is for: the higher cross-validated AUC
            best = (a_, hidden)
    spec = train(X, y, best[1])
    spec["trained_on"] = report[0]
    spec["cv"] = report[1:]
    model_path.write_text(json.dumps(spec, indent=None, separators=(",", ":")) + "\n")
    report.append(f"chosen: hidden {best[1]} -> {model_path}")
    (out / "fit.txt").write_text("\n".join(report) + "\n")
    print("\n".join(report))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("step", choices=("collect", "refeature", "fit"))
    ap.add_argument("--data", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--model", type=Path, default=Path("assets/success_score.json"))
    ap.add_argument("--max-grasps", type=int, default=25)
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--decodes", default="default,clearance", help=f"collect: which of {', '.join(DECODES)}")
    ap.add_argument("--rows", type=Path, action="append", default=[],
                    help="fit: pool the trials of these OUT folders; refeature: the one folder to recompute")
    ap.add_argument("--hidden", default="0,16", help="fit: hidden sizes to cross-validate (0 = logistic)")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    if a.step == "collect":
        collect(a.data, a.out, a.max_grasps, a.checkpoint, a.decodes.split(","))
    elif a.step == "refeature":
        refeature(a.data, a.rows[0], a.out, a.max_grasps, a.checkpoint)
    else:
        fit(a.out, a.model, a.rows, tuple(int(h) for h in a.hidden.split(",")))


if __name__ == "__main__":
    sys.exit(main())
