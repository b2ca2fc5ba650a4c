"""Oracle mode: ground-truth keypoints projected exactly, Gaussian pixel noise added (fixed
seed), every solver recovers the pose; isolates keypoint geometry / PnP from the network."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from tqdm import tqdm

from kgn_viz.conventions import TWIN_FLIP, geodesic_angle
from kgn_viz.keypoints import project_keypoints
from kgn_viz.evaluate.metrics import TOLERANCES
from kgn_viz.decode.pnp import solve_batch
from kgn_viz.types import GroundTruth
from kgn_viz.ablation.grid import DEFAULT_NOISE_PX, ORACLE_MAX_GRASPS, Pair, grid
from kgn_viz.ablation.rows import AblationRow, _Accum, _skipped_row


def pose_errors(poses: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise translation error (m) and rotation error (deg, twin-aware) of poses vs ref."""
    t = np.linalg.norm(poses[:, :3, 3] - ref[:, :3, 3], axis=-1)
    R, Rr = poses[:, :3, :3], ref[:, :3, :3]
    r = np.minimum(geodesic_angle(R, Rr), geodesic_angle(R, Rr @ TWIN_FLIP[:3, :3]))
    return t, np.degrees(r)


class OracleSweep:
    """Streaming oracle ablation: project GT keypoints, add noise, recover with every solver."""

    def __init__(
        self,
        noise_px: Sequence[float] = DEFAULT_NOISE_PX,
        seed: int = 0,
        max_grasps: int | None = ORACLE_MAX_GRASPS,
        pairs: Sequence[Pair] | None = None,
    ) -> None:
        self.noise = [float(x) for x in noise_px]
        self.rng = np.random.default_rng(seed)
        self.max_grasps = max_grasps
        self.pairs = list(grid() if pairs is None else pairs)
        ntol = len(TOLERANCES)
        self.acc = {
            (p.keypoint_type, p.solver, n): _Accum(ntol) for p in self.pairs if p.valid for n in self.noise
        }

    def add(self, gt: GroundTruth, K: np.ndarray) -> None:
        n = len(gt)
        if n == 0:
            return
        idx = np.arange(n)
        if self.max_grasps is not None and n > self.max_grasps:
            idx = np.sort(self.rng.choice(n, self.max_grasps, replace=False))
        sub = GroundTruth(gt.poses[idx], gt.widths[idx], gt.object_ids[idx], gt.object_types)
        # One unit-noise draw per view, shared by every type, solver and level (common random
        # numbers: differences between pairs are not sampling noise).
        unit = self.rng.standard_normal((len(idx), 4, 2))
        kp_cache = {t: project_keypoints(sub.poses, K, t) for t in {p.keypoint_type for p in self.pairs}}
        for p in self.pairs:
            if not p.valid:
                continue
            for sigma in self.noise:
                kp = kp_cache[p.keypoint_type] + sigma * unit
                t0 = time.perf_counter()
                res = solve_batch(kp, K, p.keypoint_type, p.solver)
                ms = (time.perf_counter() - t0) * 1e3
                ok = np.asarray(res.valid, dtype=bool)
                te, re = pose_errors(res.poses[ok], sub.poses[ok])
                self.acc[(p.keypoint_type, p.solver, sigma)].add(
                    res.poses[ok], sub, len(idx), int((~ok).sum()), np.asarray(res.reproj_errors)[ok], ms, (te, re)
                )

    def rows(self) -> list[AblationRow]:
        out = []
        for p in self.pairs:
            if not p.valid:
                out.append(_skipped_row(p, "oracle"))
                continue
            for sigma in self.noise:
                out.append(self.acc[(p.keypoint_type, p.solver, sigma)].row((p.keypoint_type, p.solver), "oracle", sigma))
        return out


def _load_gt(path: Path) -> tuple[GroundTruth | None, np.ndarray]:
    """Ground truth and K of one view without decoding the images (oracle mode needs neither)."""
    with np.load(path, allow_pickle=False) as z:
        if "gt_poses" not in z.files:
            return None, np.asarray(z["K"], dtype=np.float64)
        gt = GroundTruth(z["gt_poses"], z["gt_widths"], z["gt_object_ids"], list(z["gt_object_types"]))
        return gt, np.asarray(z["K"], dtype=np.float64)


def run_oracle(
    views: Sequence[str | Path] | Iterable[tuple[GroundTruth, np.ndarray]],
    noise_px: Sequence[float] = DEFAULT_NOISE_PX,
    seed: int = 0,
    max_grasps: int | None = ORACLE_MAX_GRASPS,
    progress: bool = True,
) -> tuple[list[AblationRow], dict]:
    """Oracle ablation over view files (or (GroundTruth, K) pairs). Returns (rows, timing)."""
    views = list(views)
    sweep = OracleSweep(noise_px, seed, max_grasps)
    t0 = time.perf_counter()
    n_used = 0
    for v in tqdm(views, desc="ablate (oracle)", unit="view", disable=not progress):
        gt, K = v if isinstance(v, tuple) else _load_gt(Path(v))
        if gt is None:
            continue
        sweep.add(gt, K)
        n_used += 1
    return sweep.rows(), {"wall_s": time.perf_counter() - t0, "n_views": n_used}
