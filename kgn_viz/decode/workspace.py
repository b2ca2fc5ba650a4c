"""Workspace filter: fit the dominant table plane to the depth image, drop grasps outside the workspace.

On real frames a detector trained on renders of one table fires on table edges, the floor and
walls beyond the table and clutter far away. The depth image says where the table is: the
largest plane among the points within ``max_range``. A grasp is kept when its center is

- within ``max_range`` of the camera (Euclidean distance; the original KGN drops grasps
  beyond 0.9 m),
- at least ``min_height`` above the plane (a negative value is a margin below it: sensor
  noise and a refined center lying on the table's surface), and
- at most ``max_height`` above it, and
- over an object: some observed surface in the depth window around its center pixel (the
  window the refinement reads) lies at least ``min_surface_height`` above the plane. A grasp
  whose whole window sees the table fires on the table (table edges, texture), whatever its
  depth. The highest point of the window, not its median, so thin objects (a ring's tube, a
  stick) that fill less than half the window keep their grasps. Ground-truth grasps in our
  renders sit over their object (the lowest centers, flat rings and sticks, are 8 mm above the
  table, the surface under them higher).

Without a dominant plane (fewer than ``MIN_INLIER_FRACTION`` of the in-range points on the
best plane) the plane rules are skipped and only the range rule applies; the counts say so.

RANSAC, vectorised: every hypothesis (three random points) is scored against every sampled
point in one product, then the best plane is refit by least squares to its inliers. The seed
is fixed, so the same depth image always gives the same plane.
"""

from __future__ import annotations



import cv2
import numpy as np

from kgn_viz.conventions import pixels_to_points, window_pixels
from kgn_viz.types import TablePlane

RANSAC_ITERS = 128
RANSAC_TOL = 0.01  # metres from the plane to count as an inlier
MIN_INLIER_FRACTION = 0.2  # of the in-range sampled points, for a plane to be the table
SAMPLE_POINTS = 3000  # depth pixels sampled on a regular grid (~3 ms per fit at 640 x 480)
MIN_DEPTH = 0.1  # metres; closer readings are sensor artefacts

# Removal-count keys in Grasps.counts, one per rule (a grasp failing several counts once, first rule).
RULE_KEYS = ("ws_beyond_range", "ws_below_plane", "ws_above_max_height", "ws_on_table")



def sample_points(depth: np.ndarray, K: np.ndarray, max_range: float, n: int = SAMPLE_POINTS) -> np.ndarray:
    """Camera-frame points (N, 3) of valid depth within ``max_range`` on a regular pixel grid of about n points,
    row by row. ``pixels_to_points``' arithmetic, on the valid pixels only (a strided view, not a pixel index:
    the fine grids of the clearance decode are most of its per-frame cost otherwise)."""
    H, W = depth.shape
    step = max(1, int(np.sqrt(H * W / n)))
    z = depth[step // 2 :: step, step // 2 :: step].astype(np.float64)
    keep = z > MIN_DEPTH
    zk = z[keep]
    x = np.broadcast_to((np.arange(step // 2, W, step, dtype=np.float64) - K[0, 2]) / K[0, 0], z.shape)[keep] * zk
    y = np.broadcast_to(((np.arange(step // 2, H, step, dtype=np.float64) - K[1, 2]) / K[1, 1])[:, None],
                        z.shape)[keep] * zk
    near = np.sqrt(x * x + y * y + zk * zk) <= max_range
    return np.stack([x[near], y[near], zk[near]], -1)  # masking the columns: a (N, 3) row mask is several times slower


def fit_plane_ransac(points: np.ndarray, iters: int = RANSAC_ITERS, tol: float = RANSAC_TOL,
                     seed: int = 0) -> tuple[np.ndarray, float, np.ndarray] | None:
    """Largest plane (n, d, inlier mask) through points (N, 3); None with fewer than 3 points.

    n is oriented so that d >= 0 (the origin, the camera, on the positive side).
    """
    P = np.asarray(points, np.float64)
    if len(P) < 3:
        return None
    rng = np.random.default_rng(seed)
    tri = P[rng.integers(0, len(P), (iters, 3))]  # (iters, 3 points, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    if not ok.any():
        return None
    n = n[ok] / norm[ok, None]
    d = -np.einsum("ij,ij->i", n, tri[ok, 0])
    # (N, hypotheses) distances in one single-threaded float32 gemm, in place: ~1 ms for 3000 x 128
    # (float64, or threaded BLAS on a busy machine, measured 3-7x slower).
    dist = cv2.gemm(P.astype(np.float32), n.astype(np.float32), 1.0, None, 0.0, flags=cv2.GEMM_2_T)
    dist += d.astype(np.float32)
    counts = (np.abs(dist, out=dist) < tol).sum(0)
    best = int(np.argmax(counts))
    inl = dist[:, best] < tol
    for _ in range(2):  # least-squares refit to the inliers, then re-collect them
        c = P[inl].mean(0)
        nn = np.linalg.svd(P[inl] - c, full_matrices=False)[2][-1]
        dd = -float(nn @ c)
        new = np.abs(P @ nn + dd) < tol
        if new.sum() < 3:
            break
        inl = new
    if dd < 0:
        nn, dd = -nn, -dd
    return nn, dd, inl


def fit_table_plane(depth: np.ndarray, K: np.ndarray, max_range: float = 1.5, seed: int = 0,
                    min_fraction: float = MIN_INLIER_FRACTION) -> TablePlane | None:
    """The dominant plane of a depth image within ``max_range``, or None when there is none."""
    P = sample_points(depth, K, max_range)
    fit = fit_plane_ransac(P, seed=seed)
    if fit is None:
        return None
    n, d, inl = fit
    frac = float(inl.mean())
    if frac < min_fraction:
        return None
    return TablePlane(n, d, frac, len(P))


def window_heights(depth: np.ndarray, K: np.ndarray, uv: np.ndarray, radius: int, plane: TablePlane) -> np.ndarray:
    """Highest observed point above the plane in the depth window around each pixel uv (N, 2); NaN without depth."""
    v, u = window_pixels(depth.shape, uv, radius)
    z = depth[v, u].astype(np.float64)
    h = plane.height(pixels_to_points(np.stack([u, v], -1).astype(np.float64), z, K))
    h = np.where(z > 0, h, -np.inf).max(axis=1) if h.size else np.zeros(len(v))
    return np.where(np.isfinite(h), h, np.nan)


def workspace_mask(centers: np.ndarray, surface: np.ndarray | None, plane: TablePlane | None, max_range: float,
                   min_height: float, max_height: float, min_surface_height: float) -> tuple[np.ndarray, dict[str, int]]:
    """Keep mask for grasp centers (N, 3) and the number each rule removed (``RULE_KEYS``).

    ``surface``: (N,) ``window_heights`` under the centers' pixels, NaN where the depth has
    none (that rule then keeps the grasp); None skips the rule.
    """
    t = np.asarray(centers, np.float64).reshape(-1, 3)
    far = np.linalg.norm(t, axis=1) > max_range
    below = high = table = np.zeros(len(t), bool)
    if plane is not None:
        h = plane.height(t)
        below = ~far & (h < min_height)
        high = ~far & ~below & (h > max_height)
        if surface is not None:
            with np.errstate(invalid="ignore"):
                table = ~(far | below | high) & (np.asarray(surface) < min_surface_height)
    rules = (far, below, high, table)
    counts = {k: int(r.sum()) for k, r in zip(RULE_KEYS, rules)}
    return ~np.any(rules, axis=0), counts


def plane_corners(plane: TablePlane, center: np.ndarray, half_size: float) -> np.ndarray:
    """Four corners (4, 3) of a square patch of the plane around ``center`` projected onto it (for drawing)."""
    n = plane.normal
    c = np.asarray(center, np.float64) - plane.height(center) * n
    a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    return c + half_size * np.array([a + b, a - b, -a - b, -a + b])


RULE_LABELS = dict(zip(RULE_KEYS, ("beyond range", "below the table", "too high", "on the table")))


def describe(counts: dict) -> str:
    """One line on what the workspace filter did, from ``Grasps.counts`` ('' when it was off)."""
    if "table_plane" not in counts:
        return ""
    removed = ", ".join(f"{counts.get(k, 0)} {RULE_LABELS[k]}" for k in RULE_KEYS)
    if not counts["table_plane"]:
        return f"workspace filter: no dominant table plane, plane rules skipped (removed {removed})"
    return f"workspace filter removed {sum(counts.get(k, 0) for k in RULE_KEYS)} ({removed})"


def plane_json(plane: TablePlane | None) -> dict | None:
    return None if plane is None else {"normal": plane.normal.tolist(), "d": plane.d,
                                       "inlier_fraction": plane.inlier_fraction}
