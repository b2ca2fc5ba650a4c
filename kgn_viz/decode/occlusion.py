"""Clearance of decoded grasps against what the camera cannot see, and against the frame's depth noise.

The collision check (kgn_viz.decode.collision) treats everything it does not observe as free. Two
things it misses, each a parameter of ``DecodeParams`` (off at 0):

- **shadow** (``shadow_depth``): the space behind an observed surface, along the camera ray, is
  unknown, not free. A hand point that projects onto a pixel whose observed depth D it lies
  behind by more than ``margin`` and less than ``shadow_depth`` is treated as occupied: a finger
  closing behind a large box, inside it. Hand points are a grid inside the palm and finger boxes
  (``gripper.collision_box_arrays``, fingers opened ``clearance`` beyond the half width), shrunk by
  ``margin``; the closing region between the fingers is left out (the object belongs there);
- **noise** (``noise_k``): real depth scatters around the fitted table plane, so a fingertip that
  just meets the plane sits among the table's points. The table must be cleared by ``noise_k``
  times the frame's measured depth noise (``plane_noise``: the robust spread of the table
  inliers' distances to the plane; about 0 on clean renders).

``clear_grasps`` backs each grasp off along its approach axis by the least distance (the exact
table back-off, then ``BACKOFF_STEPS`` further when ``surface_backoff``) at which its hand clears
the raised table plane, the observed surface (the collision check's test) and the shadow, up to
``max_backoff``; a grasp that clears at none is dropped and counted under the first rule it broke.
"""

from __future__ import annotations

import numpy as np

from kgn_viz.conventions import FINGER_CLEARANCE
from kgn_viz.decode.collision import RULE_KEYS as CL_KEYS, CollisionCheck, surface_hits
from kgn_viz.decode.level import rolled
from kgn_viz.decode.workspace import RANSAC_TOL, sample_points
from kgn_viz.gripper import collision_box_arrays, lowest_box_points
from kgn_viz.types import TablePlane

SHADOW_KEY = "cl_shadow"  # Grasps.counts: dropped because the hand reaches into an occluded region
RULE_KEYS = CL_KEYS + (SHADOW_KEY,)
SHADOW_LABEL = "into the occluded space behind the surface"
BACKOFF_STEPS = (0.0, 0.003, 0.006, 0.01, 0.015, 0.02)  # m beyond the table's own back-off
WIDEN_STEPS = (0.005, 0.01, 0.015, 0.02, 0.03)  # m: the openings a repair tries, narrowest first
REPAIRED_KEY = "cl_widened"  # Grasps.counts: kept by opening the hand wider (repair_width)
REPAIRED_LABEL = "opened wider to clear the surface"
TURN_STEPS = (10.0, -10.0, 20.0, -20.0, 30.0, -30.0)  # deg about the approach axis a turn repair tries, smallest first
TURNED_KEY = "cl_turned"  # Grasps.counts: kept by turning the hand about its approach (repair_turn)
TURNED_LABEL = "turned about the approach to clear the surface"
# Grid points per box axis (x approach, y gripper-plane normal, z closing): fingers, palm.
FINGER_GRID = (6, 3, 2)
PALM_GRID = (4, 3, 7)
NOISE_SAMPLES = 1000  # depth pixels on a regular grid: a few hundred table inliers fix a spread well enough


def describe(counts: dict) -> str:
    """One line on what the shadow test removed ('' when it did not run)."""
    return f"clearance removed {counts[SHADOW_KEY]} {SHADOW_LABEL}" if SHADOW_KEY in counts else ""


def plane_noise(depth: np.ndarray, K: np.ndarray, plane: TablePlane | None, max_range: float) -> float:
    """Robust std (1.4826 x MAD, m) of the table inliers' signed distances to the plane; 0 without a plane."""
    if plane is None:
        return 0.0
    h = plane.height(sample_points(depth, K, max_range, NOISE_SAMPLES))
    h = h[np.abs(h) < RANSAC_TOL]
    if len(h) < 10:
        return 0.0
    return float(1.4826 * np.median(np.abs(h - np.median(h))))


def raised(plane: TablePlane | None, by: float) -> TablePlane | None:
    """The plane moved ``by`` metres towards the camera (heights above it drop by ``by``)."""
    if plane is None or by <= 0:
        return plane
    return TablePlane(plane.normal, plane.d - by, plane.inlier_fraction, plane.n_points)


def _unit_grid(n: tuple[int, int, int]) -> np.ndarray:
    axes = [np.linspace(-1.0, 1.0, k) if k > 1 else np.zeros(1) for k in n]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


_FINGER_UNIT, _PALM_UNIT = _unit_grid(FINGER_GRID), _unit_grid(PALM_GRID)
# hand_samples' columns on the two fingers' tip faces (approach x at its largest: the fingers reach that far)
TIP_SAMPLES = np.concatenate([np.flatnonzero(_FINGER_UNIT[:, 0] == 1.0) + k * len(_FINGER_UNIT) for k in (0, 1)])


def hand_samples(widths: np.ndarray, clearance: float, margin: float, box_arrays=collision_box_arrays) -> np.ndarray:
    """(G, S, 3) gripper-frame points on a grid inside both finger boxes and the palm, shrunk by ``margin``
    (``box_arrays``: the hand's boxes, the Panda's or a gripper model's)."""
    centers, halves = box_arrays(np.asarray(widths, np.float64).reshape(-1) + 2 * clearance)
    halves = np.maximum(halves - margin, 0.0)
    parts = [centers[:, b, None] + halves[:, b, None] * unit[None]
             for b, unit in ((0, _FINGER_UNIT), (1, _FINGER_UNIT), (2, _PALM_UNIT))]
    return np.concatenate(parts, axis=1)


def shadow_hits(poses: np.ndarray, widths: np.ndarray, depth: np.ndarray, K: np.ndarray, shadow_depth: float,
                margin: float = 0.004, clearance: float = FINGER_CLEARANCE, box_arrays=collision_box_arrays) -> np.ndarray:
    """(G,) True where some hand point lies behind the observed surface by more than ``margin`` and less
    than ``shadow_depth`` (m, camera z) at the pixel it projects to (module doc). Pixels without depth
    or outside the image say nothing."""
    poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
    margin = max(margin, 0.0)  # a negative margin (clearance from the surface) is the surface test's business
    if len(poses) == 0 or shadow_depth <= margin:
        return np.zeros(len(poses), bool)
    z, D, inside = hand_depths(poses, widths, depth, K, clearance, margin, box_arrays)
    behind = z - D
    return (inside & (D > 0) & (behind > margin) & (behind < shadow_depth)).any(axis=1)


def hand_depths(poses: np.ndarray, widths: np.ndarray, depth: np.ndarray, K: np.ndarray, clearance: float,
                margin: float, box_arrays=collision_box_arrays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(z, D, inside), each (G, S): the camera z of the hand's sample points (``hand_samples``), the observed
    depth at the pixel each projects to (0 outside the image) and whether it projects inside."""
    local = hand_samples(widths, clearance, margin, box_arrays).astype(np.float32)
    R, t = poses[:, :3, :3].astype(np.float32), poses[:, :3, 3].astype(np.float32)
    lx, ly, lz = local[..., 0], local[..., 1], local[..., 2]
    # one contiguous (G, S) plane per camera axis: numpy's batched matmul of 3 x 3 frames, and strided
    # views of a (G, S, 3) array, are several times slower
    x, y, z = (lx * R[:, k, 0:1] + ly * R[:, k, 1:2] + lz * R[:, k, 2:3] + t[:, k:k + 1] for k in range(3))
    H, W = depth.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint(K[0, 0] * x / z + K[0, 2])
        v = np.rint(K[1, 1] * y / z + K[1, 2])
    inside = (z > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    D = np.zeros_like(z)
    D[inside] = depth[v[inside].astype(np.int64), u[inside].astype(np.int64)]
    return z, D, inside


def clear_grasps(poses: np.ndarray, widths: np.ndarray, points: np.ndarray, depth: np.ndarray, K: np.ndarray,
                 plane: TablePlane | None, *, margin: float = 0.004, clearance: float = FINGER_CLEARANCE, max_backoff: float = 0.02,
                 table_clearance: float = 0.0, shadow_depth: float = 0.0,
                 surface_backoff: bool = False, repair_width: float = 0.0, max_width: float = np.inf,
                 repair_turn: float = 0.0, box_arrays=collision_box_arrays) -> CollisionCheck:
    """Back grasps off until their hand clears the table (raised by ``table_clearance``), the observed
    surface (``points``: ``collision.observed_points`` with the unraised plane) and the shadow (module doc).

    ``repair_width`` (m, 0 = off): a grasp the surface or the shadow test drops is tried again opened
    ``WIDEN_STEPS`` wider, up to this much and to ``max_width`` (the hand's stroke), and kept at the
    narrowest opening that clears: its pose, which coverage counts, is unchanged. ``repair_turn`` (deg, 0 =
    off): one still dropped is tried turned about its approach axis (through its origin) by ``TURN_STEPS`` up to
    this many degrees, and kept at the smallest turn that clears (its center and approach unchanged).

    The same result type and counts as ``collision.check_collisions`` plus ``SHADOW_KEY`` (and
    ``REPAIRED_KEY`` / ``TURNED_KEY`` with the repairs on); ``widths`` holds the widths the kept grasps open to.
    """
    poses = np.array(poses, np.float64, copy=True).reshape(-1, 4, 4)
    widths = np.array(widths, np.float64, copy=True).reshape(-1)
    G = len(poses)
    if G == 0:
        counts = dict.fromkeys(RULE_KEYS + ((REPAIRED_KEY,) if repair_width > 0 else ())
                               + ((TURNED_KEY,) if repair_turn > 0 else ()), 0)
        return CollisionCheck(poses, np.ones(0, bool), counts, widths)
    kw = dict(margin=margin, clearance=clearance, max_backoff=max_backoff, table_clearance=table_clearance,
              shadow_depth=shadow_depth, surface_backoff=surface_backoff, box_arrays=box_arrays)
    shift, table, reason = _backoffs(poses, widths, points, depth, K, plane, **kw)
    repaired = np.zeros(G, bool)
    extras = np.array([e for e in WIDEN_STEPS if e <= repair_width + 1e-9])
    idx = np.flatnonzero(np.isnan(shift) & ~table)
    if len(extras) and len(idx):  # every opening of every dropped hand in one check; the narrowest that clears
        w = widths[idx][None] + extras[:, None]
        step, s = _first_clearing(np.broadcast_to(poses[idx], (len(extras),) + poses[idx].shape), w,
                                  w <= max_width + 1e-9, points, depth, K, plane, kw)
        ok = step >= 0
        shift[idx[ok]], widths[idx[ok]], repaired[idx[ok]] = s[ok], w[step[ok], ok], True
    turned = np.zeros(G, bool)
    turns = np.deg2rad([d for d in TURN_STEPS if abs(d) <= repair_turn + 1e-9])
    idx = np.flatnonzero(np.isnan(shift) & ~table)
    if len(turns) and len(idx):  # every turn of every hand still dropped in one check; the smallest that clears
        q = rolled(np.repeat(poses[idx][None], len(turns), axis=0), turns[:, None])
        step, s = _first_clearing(q, np.broadcast_to(widths[idx], (len(turns), len(idx))), None,
                                  points, depth, K, plane, kw)
        ok = step >= 0
        shift[idx[ok]], poses[idx[ok]], turned[idx[ok]] = s[ok], q[step[ok], ok], True
    free = ~np.isnan(shift)
    poses[free, :3, 3] -= shift[free, None] * poses[free, :3, 0]
    dropped = ~free & ~table
    counts = {"cl_backed_off": int((free & (shift > 1e-5)).sum()), "cl_table": int(table.sum()),
              "cl_surface": int((dropped & (reason != 2)).sum()), SHADOW_KEY: int((dropped & (reason == 2)).sum())}
    if repair_width > 0:
        counts[REPAIRED_KEY] = int(repaired.sum())
    if repair_turn > 0:
        counts[TURNED_KEY] = int(turned.sum())
    return CollisionCheck(poses, free, counts, widths)


def _first_clearing(poses, widths, valid, points, depth, K, plane, kw) -> tuple[np.ndarray, np.ndarray]:
    """Candidates (S, n, 4, 4) at widths (S, n), in the order tried: per grasp (n,) the first candidate that
    clears (-1: none; ``valid`` (S, n) bool may rule some out) and its back-off."""
    S, n = widths.shape
    tried = np.ones(S * n, bool) if valid is None else np.asarray(valid, bool).reshape(-1)
    s = np.full(S * n, np.nan)  # only the valid candidates are checked: the rest could not be kept anyway
    s[tried], _, _ = _backoffs(poses.reshape(-1, 4, 4)[tried], np.ascontiguousarray(widths).reshape(-1)[tried],
                               points, depth, K, plane, **kw)
    ok = ~np.isnan(s.reshape(S, n))
    step = np.where(ok.any(axis=0), ok.argmax(axis=0), -1)
    return step, s.reshape(S, n)[np.maximum(step, 0), np.arange(n)]


def _backoffs(poses, widths, points, depth, K, plane, *, margin, clearance, max_backoff, table_clearance,
              shadow_depth, surface_backoff, box_arrays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(shift, table, reason), each (G,): the back-off along the approach at which each hand clears (NaN:
    none does), whether the table alone rules it out, and the first rule it broke at the table's own
    back-off (1 surface, 2 shadow, 0 none)."""
    G = len(poses)
    R = poses[:, :3, :3]
    table_plane = raised(plane, table_clearance)
    need = np.zeros(G)
    low0 = rise = None
    centers, full = box_arrays(widths + 2 * clearance)  # the hand opened as executed: the plane meets it exactly
    halves = np.maximum(full - margin, 0.0)  # the surface test's boxes (collision.check_collisions)
    if table_plane is not None:
        low0 = lowest_box_points(R, poses[:, :3, 3], centers, full, table_plane.normal, table_plane.d)
        rise = -(R[:, :, 0] @ table_plane.normal)  # height gained per metre moved back along the approach
        need = np.where(low0 < 0, np.where(rise > 1e-6, -low0 / np.maximum(rise, 1e-6), np.inf), 0.0)
    table = need > max_backoff
    shift = np.full(G, np.nan)  # chosen back-off; NaN: not cleared
    reason = np.zeros(G, np.int8)  # 1 surface, 2 shadow (first failing rule at the table's own back-off)
    steps = BACKOFF_STEPS if surface_backoff else BACKOFF_STEPS[:1]
    # the farthest back-off each grasp may be tried at: a surface point inside its hand all the way there rules out
    # every step between, which then need no test (collision.stays_inside)
    last = np.minimum(need + max(e for e in steps), max_backoff + 1e-9)
    hopeless = np.zeros(G, bool)
    for j, extra in enumerate(steps):
        idx = np.flatnonzero(~table & np.isnan(shift) & ~hopeless)
        s = need[idx] + extra + (1e-6 if j == 0 else 0.0)
        ok_s = s <= max_backoff + 1e-9
        idx, s = idx[ok_s], s[ok_s]
        if len(idx) == 0:
            break
        moved = poses[idx].copy()
        moved[:, :3, 3] -= s[:, None] * R[idx, :, 0]
        ok = np.ones(len(idx), bool)
        if low0 is not None:  # an approach pointing up lowers the hand as it backs off
            ok &= low0[idx] + s * rise[idx] >= -1e-9
        surf, stays = surface_hits(moved[:, :3, :3], moved[:, :3, 3], centers[idx], halves[idx], points,
                                    np.maximum(last[idx] - s, 0.0))
        hopeless[idx[surf & stays]] = True
        shad = np.zeros(len(idx), bool)
        if shadow_depth > 0:  # only where the surface test passed: the cheaper test first
            shad[~surf] = shadow_hits(moved[~surf], widths[idx][~surf], depth, K, shadow_depth, margin, clearance,
                                      box_arrays)
        if j == 0:
            reason[idx] = np.where(surf, 1, np.where(shad, 2, 0))
        ok &= ~surf & ~shad
        shift[idx[ok]] = s[ok]
    return shift, table, reason
