"""Ablation sweep: grid coverage, oracle exactness and noise growth, network mode on GT-encoded outputs.

Fixtures: small fabricated views (random grasp poses 0.55-0.9 m in front of the default
camera, two objects) saved in our .npz format; network mode uses RawOutputs built from the
encoded ground truth (targets.encode_targets -> decode.raw_from_targets), so decoding is
exact up to float32 rounding and the solvers' own behaviour shows.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from kgn_viz import ablation
from kgn_viz.conventions import DEFAULT_K, make_pose
from kgn_viz.io.npz import save_npz
from kgn_viz.keypoints import KEYPOINT_TYPES
from kgn_viz.types import SOLVERS
from kgn_viz.decode.pnp import solver_support
from kgn_viz.types import DecodeParams, GroundTruth, RGBDFrame

# Decode geometry only: these outputs have no dz head and these frames no table plane.
BARE = DecodeParams(depth_refine="off", workspace=False, collision=False)

EXACT = {  # docs/conventions.md: exact for every set they accept
    "IPPE": ("box", "tail"),
    "P3P": KEYPOINT_TYPES,
    "AP3P": KEYPOINT_TYPES,
    "ITERATIVE": ("box", "tail"),
}
W, H = 320, 240
K_SMALL = DEFAULT_K.copy()
K_SMALL[:2] /= 2.0  # 320 x 240 keeps the fixtures cheap


def _random_rotations(rng, n):
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _fake_frame(rng, n=40, name="v") -> RGBDFrame:
    R = _random_rotations(rng, n)
    t = np.stack([rng.uniform(-0.08, 0.08, n), rng.uniform(-0.06, 0.06, n), rng.uniform(0.55, 0.9, n)], -1)
    gt = GroundTruth(make_pose(R, t), rng.uniform(0.02, 0.08, n), rng.integers(0, 2, n), ["cuboid", "sphere"])
    rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    depth = np.full((H, W), 0.8, np.float32)
    return RGBDFrame(rgb=rgb, depth=depth, K=K_SMALL, gt=gt, name=name)


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    rng = np.random.default_rng(1)
    d = tmp_path_factory.mktemp("split")
    paths = []
    for i in range(3):
        paths.append(save_npz(_fake_frame(rng, name=f"s0_v{i}"), d / f"scene_000/view_{i}.npz"))
    (d / "scene_000" / "scene.json").write_text("{}")  # the dataset's completion marker
    (d / "split.json").write_text(json.dumps({"train": [], "test": ["scene_000"], "meta": {}}))
    return d, paths


def _valid_pairs():
    return {(t, s) for t in KEYPOINT_TYPES for s, r in solver_support(t).items() if r is None}


def test_grid_covers_every_pair_once_with_reasons():
    g = ablation.grid()
    assert len(g) == len(KEYPOINT_TYPES) * len(SOLVERS)
    assert len({(p.keypoint_type, p.solver) for p in g}) == len(g)
    assert {(p.keypoint_type, p.solver) for p in g if p.valid} == _valid_pairs()
    skipped = {(p.keypoint_type, p.solver): p.skipped for p in g if not p.valid}
    assert ("tetra", "IPPE") in skipped and "coplanar" in skipped[("tetra", "IPPE")]
    assert ("tail", "IPPE_SQUARE") in skipped
    assert all(isinstance(r, str) and r for r in skipped.values())


def test_oracle_zero_noise_exact_and_errors_grow(views):
    _, paths = views
    rows, timing = ablation.run_oracle(paths, noise_px=(0.0, 1.0, 4.0), seed=3, max_grasps=30, progress=False)
    assert timing["n_views"] == 3
    run = [r for r in rows if r.skipped is None]
    # every valid pair once per noise level; invalid pairs once, with their reason
    assert sorted((r.keypoint_type, r.solver, r.noise_px) for r in run) == sorted(
        (t, s, n) for t, s in _valid_pairs() for n in (0.0, 1.0, 4.0)
    )
    skipped = [r for r in rows if r.skipped is not None]
    assert {(r.keypoint_type, r.solver) for r in skipped} == {
        (t, s) for t in KEYPOINT_TYPES for s in SOLVERS
    } - _valid_pairs()
    by = {(r.keypoint_type, r.solver, r.noise_px): r for r in run}
    for solver, types in EXACT.items():
        for t in types:
            r = by[(t, solver, 0.0)]
            assert r.n_inputs == 90 and r.n_gt == 90
            assert r.pnp_failures <= 1, (t, solver)
            assert min(r.gsr) >= 0.98 and min(r.gcr) >= 0.98, (t, solver, r.gsr, r.gcr)
            assert r.osr == [1.0, 1.0, 1.0]
            assert r.t_err_cm_median < 1e-3 and r.r_err_deg_median < 1e-2, (t, solver)
    # errors grow with noise, for every pair
    for t, s in _valid_pairs():
        e0, e1, e4 = (by[(t, s, n)].t_err_cm_median for n in (0.0, 1.0, 4.0))
        assert e0 <= e1 < e4, (t, s, e0, e1, e4)
        r0, r4 = by[(t, s, 0.0)].r_err_deg_median, by[(t, s, 4.0)].r_err_deg_median
        assert r0 < r4, (t, s)
    for t in ("box", "tail"):
        assert by[(t, "IPPE", 4.0)].gsr_avg < by[(t, "IPPE", 0.0)].gsr_avg
    # EPNP with four points is biased even without noise (docs/conventions.md): the oracle must show it
    assert by[("box", "EPNP", 0.0)].t_err_cm_median > 10 * by[("box", "IPPE", 0.0)].t_err_cm_median


def test_oracle_is_deterministic(views):
    _, paths = views
    a, _ = ablation.run_oracle(paths[:1], noise_px=(2.0,), seed=7, max_grasps=10, progress=False)
    b, _ = ablation.run_oracle(paths[:1], noise_px=(2.0,), seed=7, max_grasps=10, progress=False)
    assert [r.t_err_cm_mean for r in a] == pytest.approx([r.t_err_cm_mean for r in b], nan_ok=True)


def _raw_from_gt(frame):
    from kgn_viz.decode.pipeline import raw_from_targets
    from kgn_viz.network.targets import encode_targets

    t = encode_targets(frame.gt.poses, frame.gt.widths, frame.K, (W // 4, H // 4), stride=4)
    return raw_from_targets(t, 4.0)


def test_ablate_frame_on_gt_encoded_outputs():
    rng = np.random.default_rng(5)
    frame = _fake_frame(rng, n=60)
    raw = _raw_from_gt(frame)
    rows = ablation.ablate_frame(raw, frame, BARE.with_(threshold=0.5, topk=100))
    pairs = [(r.keypoint_type, r.solver) for r in rows]
    assert len(pairs) == len(set(pairs)) == len(KEYPOINT_TYPES) * len(SOLVERS)
    assert {p for p, r in zip(pairs, rows) if r.skipped is None} == _valid_pairs()
    for r in rows:
        if r.skipped is not None:
            assert r.n_pred == 0 and math.isnan(r.gsr_avg)
    by = {(r.keypoint_type, r.solver): r for r in rows}
    n_det = by[("box", "IPPE")].n_inputs
    assert n_det >= 20  # most of the 60 GT centers survive as peaks
    for solver, types in EXACT.items():
        for t in types:
            r = by[(t, solver)]
            assert r.n_inputs == n_det  # detections do not depend on the keypoint type
            # float32 offsets only: exact solvers recover the GT poses
            assert r.gsr[0] >= 0.95, (t, solver, r.gsr)
            assert r.t_err_cm_median < 0.1
            assert r.n_inputs == r.n_pred + r.pnp_failures
    # one grasp per (pixel, class) and top-k: coverage is partial, success is not
    assert by[("box", "IPPE")].gcr[0] < by[("box", "IPPE")].gsr[0]
    md = ablation.rows_to_markdown(rows, title="one frame")
    assert "| box | IPPE |" in md and "tetra + IPPE:" in md


def test_ablate_frame_without_ground_truth_still_counts():
    rng = np.random.default_rng(6)
    frame = _fake_frame(rng, n=30)
    raw = _raw_from_gt(frame)
    bare = RGBDFrame(rgb=frame.rgb, depth=frame.depth, K=frame.K)
    rows = ablation.ablate_frame(raw, bare, BARE)
    r = next(r for r in rows if r.pair == ("box", "IPPE"))
    assert r.n_pred > 0 and r.n_gt == 0 and math.isnan(r.gsr_avg)
    assert r.reproj_px_median < 0.05


def test_network_sweep_pools_views_and_reports(views, tmp_path):
    from kgn_viz.io.npz import load_npz

    _, paths = views
    frames = {str(p): load_npz(p) for p in paths}
    raws = {f.name: _raw_from_gt(f) for f in frames.values()}
    calls = []

    def forward(frame):
        calls.append(frame.name)
        return raws[frame.name]

    rows, timing = ablation.run_network(paths, forward, BARE.with_(threshold=0.5), progress=False)
    assert len(calls) == len(paths)  # one forward per view, whatever the grid size
    by = {r.pair: r for r in rows}
    single = [ablation.ablate_frame(raws[f.name], f, BARE.with_(threshold=0.5)) for f in frames.values()]
    # pooling: totals are the sums over views
    for pair in [("box", "IPPE"), ("tetra", "EPNP")]:
        per = [next(r for r in s if r.pair == pair) for s in single]
        assert by[pair].n_pred == sum(r.n_pred for r in per)
        assert by[pair].n_gt == sum(r.n_gt for r in per)
        assert by[pair].n_views == 3
    # outputs: CSV round trip, Markdown, PNG
    csv_path = ablation.write_csv(rows, tmp_path / "n.csv")
    back = ablation.read_csv(csv_path)
    assert [r.pair for r in back] == [r.pair for r in rows]
    assert back[0].gsr == pytest.approx(rows[0].gsr, nan_ok=True)
    assert [r.skipped for r in back] == [r.skipped for r in rows]
    img = ablation.plot_rows(rows, tmp_path / "n.png")
    assert (tmp_path / "n.png").stat().st_size > 10_000 and img.ndim == 3 and img.shape[2] == 3
    assert ablation.best_row(rows) is not None


def test_encoded_labels_and_rerun(views, tmp_path):
    import rerun as rr

    _, paths = views
    rows, _ = ablation.run_oracle(paths[:2], noise_px=(0.0, 2.0), max_grasps=8, progress=False)
    md = ablation.rows_to_markdown(rows, title="oracle")
    assert "Median translation error" in md and "σ=2px" in md
    img = ablation.plot_rows(rows, tmp_path / "o.png")
    rec = ablation.open_recording(tmp_path / "o.rrd")
    ablation.log_rows(rec, rows, md, img)
    ablation.close_recording(rec)
    # read the recording back with rerun's own reader
    entities = {c.entity_path for c in rr.chunk.RrdReader(tmp_path / "o.rrd").stream()}
    assert "/ablation/oracle/table" in entities and "/ablation/oracle/chart" in entities
    assert "/ablation/oracle/t_err_cm_median/box/IPPE" in entities
    assert not any("tetra/IPPE" in e for e in entities)  # skipped pairs log nothing


def test_cli_oracle_and_network(views, tmp_path):
    """`kgn-viz ablate` end to end: oracle, then network mode on a random-init checkpoint."""
    import torch
    from typer.testing import CliRunner

    from kgn_viz.commands.cli import app
    from kgn_viz.network.model import build_model
    from kgn_viz.network.train import save_checkpoint

    d, _ = views
    runner = CliRunner()
    out = tmp_path / "oracle"
    res = runner.invoke(app, ["ablate", "--data", str(d), "--oracle", "--noise-px", "0,2", "--max-grasps", "5",
                              "--out", str(out), "--rrd", "off", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert {p.name for p in out.iterdir()} >= {"oracle.csv", "oracle.md", "oracle.png", "oracle_timing.json"}
    rows = ablation.read_csv(out / "oracle.csv")
    assert len([r for r in rows if r.skipped is None]) == 2 * len(_valid_pairs())

    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "rand.pt", build_model("compact"))
    out = tmp_path / "net"
    res = runner.invoke(app, ["ablate", "--data", str(d), "--checkpoint", str(ckpt), "--threshold", "0",
                              "--no-workspace", "--out", str(out), "--no-progress"])  # flat frames: no table
    assert res.exit_code == 0, res.output
    rows = ablation.read_csv(out / "network.csv")
    assert {r.pair for r in rows if r.skipped is None} == _valid_pairs()
    assert all(r.n_views == 3 for r in rows if r.skipped is None)
    assert (out / "network.png").exists()
    import rerun as rr

    chunks = list(rr.chunk.RrdReader(out / "network.rrd").stream())
    entities = {c.entity_path for c in chunks}
    assert {"/ablation/network/table", "/ablation/network/chart", "/ablation/network/bars/gsr_avg"} <= entities
    # running averages, one row per view on the `view` timeline (OSR is defined from view 1 on)
    curve = [c for c in chunks if c.entity_path == "/ablation/network/osr_avg/box/IPPE"]
    assert sum(c.num_rows for c in curve) == 3 and curve[0].timeline_names == ["view"]

    # the decode's own ceiling: GT-encoded outputs, exact solvers recover every detection
    out = tmp_path / "gt"
    res = runner.invoke(app, ["ablate", "--data", str(d), "--gt-outputs", "4", "--no-workspace", "--out", str(out),
                              "--rrd", "off", "--no-progress"])
    assert res.exit_code == 0, res.output
    by = {r.pair: r for r in ablation.read_csv(out / "gt_outputs.csv")}
    assert by[("box", "IPPE")].n_pred > 30 and by[("box", "IPPE")].gsr[0] >= 0.95
    assert "box + IPPE" in (out / "gt_outputs.md").read_text()

    res = runner.invoke(app, ["ablate", "--data", str(tmp_path / "nope"), "--oracle", "--out", str(out)])
    assert res.exit_code != 0 and "split.json" in res.output


def test_cli_network_sim_adds_ssr_per_pair(tmp_path):
    """`ablate --sim` on a generated view: an SSR column per pair, equal to sim_view on that pair's grasps."""
    from typer.testing import CliRunner

    from kgn_viz.commands.cli import app
    from kgn_viz.commands.options import DEFAULTS
    from kgn_viz.commands.generate import generate_dataset
    from kgn_viz.synth.dataset import list_views
    from kgn_viz.decode.pipeline import decode, encoded_labels
    from kgn_viz.io.npz import load_npz
    from kgn_viz.trials.evaluate import SimJob, pool_sim, sim_view

    data = tmp_path / "data"
    generate_dataset(data, 1, "single", seed=3, test_fraction=1.0, views=2, progress=False)
    out = tmp_path / "sim"
    res = CliRunner().invoke(app, ["ablate", "--data", str(data), "--gt-outputs", "8", "--sim", "--sim-max-grasps", "3",
                                   "--max-views", "1", "--out", str(out), "--rrd", "off", "--no-progress"])
    assert res.exit_code == 0, res.output
    rows = {r.pair: r for r in ablation.read_csv(out / "gt_outputs.csv")}
    run = [r for r in rows.values() if r.skipped is None]
    assert {r.pair for r in run} == _valid_pairs()
    for r in run:
        assert 0 < r.sim_trials <= 3 and 0.0 <= r.ssr <= 1.0, (r.pair, r.sim_trials, r.ssr)
    assert all(r.sim_trials == 0 and math.isnan(r.ssr) for r in rows.values() if r.skipped is not None)
    md = (out / "gt_outputs.md").read_text()
    assert "| SSR | sim trials |" in md and "Best SSR" in md

    # the same pair's grasps through sim_view directly, on their own (one world per call)
    view = list_views(data, "test")[0]
    frame = load_npz(view)
    for pair in [("tetra", "P3P"), ("tail", "EPNP")]:  # exact poses, and EPNP's biased ones
        g = decode(encoded_labels(frame, 8), frame, DEFAULTS.with_(keypoint_type=pair[0], solver=pair[1]))
        direct = pool_sim([sim_view(view, g.poses, g.widths, ["x"] * len(g), frame.camera_pose, SimJob(max_grasps=3))])
        assert rows[pair].sim_trials == direct["overall"]["n"]
        assert rows[pair].ssr == pytest.approx(direct["overall"]["ssr"]), pair

    # the chart gets an SSR panel and the recording an SSR bar chart, only with trials
    import dataclasses

    import rerun as rr

    plain = [dataclasses.replace(r, sim_trials=0) for r in rows.values()]
    assert not np.array_equal(ablation.plot_rows(list(rows.values())), ablation.plot_rows(plain))
    for name, rs in (("sim", list(rows.values())), ("plain", plain)):
        rec = ablation.open_recording(tmp_path / f"{name}.rrd")
        ablation.log_rows(rec, rs)
        ablation.close_recording(rec)
        entities = {c.entity_path for c in rr.chunk.RrdReader(tmp_path / f"{name}.rrd").stream()}
        assert "/ablation/network/bars/gsr_avg" in entities
        assert ("/ablation/network/bars/ssr" in entities) == (name == "sim")

    # without --sim the column is absent
    res = CliRunner().invoke(app, ["ablate", "--data", str(data), "--gt-outputs", "8", "--max-views", "1",
                                   "--out", str(tmp_path / "nosim"), "--rrd", "off", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "SSR" not in (tmp_path / "nosim" / "gt_outputs.md").read_text()
