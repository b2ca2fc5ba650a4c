"""Network mode: one forward per view, every valid pair decoded from the cached outputs."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from tqdm import tqdm

from kgn_viz.decode.pipeline import decode, frame_geometry, encoded_labels
from kgn_viz.io.npz import load_npz
from kgn_viz.evaluate.metrics import TOLERANCES
from kgn_viz.rates import rate
from kgn_viz.trials.evaluate import SimJob, prediction_labels, sim_view, subset, world_from_camera
from kgn_viz.types import DEFAULT_DECODE, DecodeParams, RawOutputs, RGBDFrame
from kgn_viz.ablation.grid import Pair, grid
from kgn_viz.ablation.rows import AblationRow, _Accum, _mean, _skipped_row


class NetworkSweep:
    """Streaming network-mode ablation: feed (raw, frame) per view, read rows at the end.

    With ``sim`` (a SimJob), each pair's decoded grasps of a view are also executed in pybullet
    (``sim_eval.sim_view``, at most ``sim.max_grasps`` per pair and view); rows then carry SSR.
    """

    def __init__(self, base_params: DecodeParams | None = None, pairs: Sequence[Pair] | None = None,
                 sim: SimJob | None = None) -> None:
        self.base = base_params or DEFAULT_DECODE
        self.pairs = list(grid() if pairs is None else pairs)
        ntol = len(TOLERANCES)
        self.acc = {(p.keypoint_type, p.solver): _Accum(ntol) for p in self.pairs if p.valid}
        self.sim = sim
        self.sim_outcomes: dict[tuple[str, str], list[str]] = {k: [] for k in self.acc}
        self.sim_s = 0.0

    def add(self, raw: RawOutputs, frame: RGBDFrame, view_path: str | None = None) -> None:
        decoded = {}
        geometry = frame_geometry(frame, self.base)  # the same for every pair: fitted once per view
        for (t, s), acc in self.acc.items():
            t0 = time.perf_counter()
            g = decode(raw, frame, self.base.with_(keypoint_type=t, solver=s), geometry=geometry)
            ms = (time.perf_counter() - t0) * 1e3
            counts = g.counts or {}
            n_in = int(counts.get("after_orientation", len(g)))
            n_ok = int(counts.get("valid_pnp", len(g)))
            valid = np.all(np.isfinite(g.poses.reshape(len(g), -1)), axis=1) if len(g) else np.zeros(0, bool)
            metrics = acc.add(g.poses[valid], frame.gt, n_in, max(n_in - n_ok, 0), g.reproj_errors[valid], ms)
            decoded[(t, s)] = (g.subset(valid), metrics)
        if self.sim is not None:
            if view_path is None:
                raise ValueError("--sim needs the view's file (its scene.json lies beside it)")
            t0 = time.perf_counter()
            self._simulate(view_path, frame, decoded)
            self.sim_s += time.perf_counter() - t0

    def _simulate(self, view_path, frame: RGBDFrame, decoded: dict) -> None:
        """Every pair's subset in one ``sim_view`` call: one pybullet world per view, not per pair.

        Each trial starts from the scene's saved initial state, so the outcomes are those of
        one ``sim_view`` call per pair (tested).
        """
        T = world_from_camera(view_path, frame)
        keys, poses, widths, shapes, matched = [], [], [], [], []
        for k, (g, metrics) in decoded.items():
            sh, mt = prediction_labels(frame, metrics, len(g))
            idx = subset(len(g), self.sim.max_grasps)
            keys += [k] * len(idx)
            poses.append(g.poses[idx])
            widths.append(g.widths[idx])
            shapes += [sh[i] for i in idx]
            matched += [bool(mt[i]) if mt is not None else False for i in idx]
        if not keys:
            return
        res = sim_view(view_path, np.concatenate(poses), np.concatenate(widths), shapes, T,
                       SimJob(max_grasps=0, params=self.sim.params), matched if frame.gt is not None else None)
        for k, o in zip(keys, res.outcomes):
            self.sim_outcomes[k].append(o)

    def rows(self) -> list[AblationRow]:
        out = []
        for p in self.pairs:
            if not p.valid:
                out.append(_skipped_row(p, "network"))
                continue
            k = (p.keypoint_type, p.solver)
            r = self.acc[k].row(k, "network")
            if self.sim is not None:
                o = self.sim_outcomes[k]
                r.sim_trials, r.ssr = len(o), rate(o.count("success"), len(o))
            out.append(r)
        return out

    def current_avgs(self) -> dict[tuple[str, str], tuple[float, float, float]]:
        """Running (GSR avg, GCR avg, OSR avg) per pair, for live logging."""
        out = {}
        for k, a in self.acc.items():
            g, c, o = a.rates()
            out[k] = (_mean(g), _mean(c), _mean(o))
        return out


def ablate_frame(raw: RawOutputs, frame: RGBDFrame, base_params: DecodeParams | None = None) -> list[AblationRow]:
    """All keypoint type x solver pairs on one frame's cached network outputs (the app panel).

    Only ``keypoint_type`` and ``solver`` of ``base_params`` vary; threshold, top-k etc.
    are kept. Invalid pairs come back with ``skipped`` set to the reason. Without ground
    truth, the rates are nan but counts, PnP failures and reprojection errors are filled.
    """
    sweep = NetworkSweep(base_params, pairs=grid(original=raw.original is not None))
    sweep.add(raw, frame)
    return sweep.rows()


def gt_forward(stride: int = 8) -> Callable[[RGBDFrame], RawOutputs]:
    """``decode.encoded_labels`` at ``stride`` frame px per output px, as a forward function
    (``Predictor.forward``'s signature; the labels hold every keypoint type)."""
    return lambda frame, keypoint_types=None: encoded_labels(frame, stride)


def run_network(
    views: Sequence[str | Path],
    forward: Callable[[RGBDFrame], RawOutputs],
    base_params: DecodeParams | None = None,
    progress: bool = True,
    on_view: Callable[[int, NetworkSweep], None] | None = None,
    prefetch: bool = True,
    sim: SimJob | None = None,
    pairs: Sequence[Pair] | None = None,
) -> tuple[list[AblationRow], dict]:
    """Network-mode ablation over view files: one ``forward`` per view, every pair decoded.

    ``forward`` is typically ``Predictor.forward`` (optionally behind a cache). Loading and
    the forward of view i+1 run in a worker thread while view i is decoded (torch and
    OpenCV release the GIL). ``sim``: also pybullet trials per pair (rows get SSR; the
    timing gets ``sim_s``, not counted in ``decode_s``). Returns (rows, timing dict).
    """
    sweep = NetworkSweep(base_params, pairs=pairs, sim=sim)
    timing = {"forward_s": 0.0, "decode_s": 0.0, "load_s": 0.0}

    def job(path):
        t0 = time.perf_counter()
        frame = load_npz(path)
        t1 = time.perf_counter()
        raw = forward(frame)
        return frame, raw, t1 - t0, time.perf_counter() - t1

    t_start = time.perf_counter()
    bar = tqdm(total=len(views), desc="ablate (network)", unit="view", disable=not progress)
    with ThreadPoolExecutor(max_workers=1) as ex:
        pending = ex.submit(job, views[0]) if (prefetch and views) else None
        for i, path in enumerate(views):
            if prefetch:
                frame, raw, tl, tf = pending.result()
                pending = ex.submit(job, views[i + 1]) if i + 1 < len(views) else None
            else:
                frame, raw, tl, tf = job(path)
            timing["load_s"] += tl
            timing["forward_s"] += tf
            t0 = time.perf_counter()
            sim_before = sweep.sim_s
            sweep.add(raw, frame, str(path))
            timing["decode_s"] += time.perf_counter() - t0 - (sweep.sim_s - sim_before)
            if on_view is not None:
                on_view(i, sweep)
            bar.update(1)
    bar.close()
    if sim is not None:
        timing["sim_s"] = sweep.sim_s
    timing["wall_s"] = time.perf_counter() - t_start
    timing["n_views"] = len(views)
    return sweep.rows(), timing
