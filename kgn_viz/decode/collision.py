"""Collision check of decoded grasps against what the camera sees: back off or drop what the hand hits.

Every labelled grasp is collision-free against its object and the table (kgn_viz.synth.scene filters
them with ``gripper.collision_boxes``), and the simulated trial (kgn_viz.trials.world) opens the fingers
to the grasp's width plus a clearance before it approaches. A decoded grasp whose hand, opened so,
overlaps what the camera sees can be neither. Two tests:

- **table** (with a fitted table plane, kgn_viz.decode.workspace): a box reaching below the plane. The
  plane is a fit to thousands of points, so it is met exactly, as the labels and the trial meet
  the table. A grasp that reaches into it is first moved back along its approach until it clears,
  if that takes at most ``max_backoff``: the dz head puts thin flat objects' grasps (a stick, a
  ring lying down) a few mm too deep, and the nearest feasible pose is the one just off the table.
  Otherwise it is dropped. Exact for a box and a plane, and it spares the (many) table points the
  second test would read;
- **surface**: an observed point (a regular grid of depth pixels; those on the table plane left
  out when there is one) inside the palm or a finger box shrunk by ``margin``: the overlap
  tolerated for depth noise, boxes a little larger than the Panda's rounded hand, and pads whose
  inner faces touch the object (as the labels put them).

Vectorised over (grasps x points): groups of nearby grasps, each on the points within its hands' bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kgn_viz.conventions import FINGER_CLEARANCE
from kgn_viz.gripper import collision_box_arrays, lowest_box_points
from kgn_viz.types import SURFACE_POINTS, TablePlane
from kgn_viz.decode.workspace import RANSAC_TOL, sample_points  # points within the fit's tolerance are the table

SAMPLE_POINTS = SURFACE_POINTS  # depth pixels on a regular grid (DecodeParams.surface_points' default)
REACH = 0.2  # m: no part of the hand is farther than this from the grasp center
SURFACE_CHUNK = 64  # grasps per group whose points the surface test crops together
BOUNDS_SLACK = 1e-3  # m: far more than the float32 box tests' rounding, so a crop to hand_bounds loses no hit

# Grasps.counts keys: backed off (the table; with surface_backoff the surface too) and kept; dropped for the table;
# for the surface (once each).
RULE_KEYS = ("cl_backed_off", "cl_table", "cl_surface")
PREGRASP_KEY = "cl_pregrasp"  # Grasps.counts: dropped because the hand at the pregrasp meets the table or the surface
PREGRASP_LABEL = "into the table or the surface at the pregrasp"
RULE_LABELS = dict(zip(RULE_KEYS, ("backed off along the approach", "into the table", "into the observed surface")))


def observed_points(depth: np.ndarray, K: np.ndarray, max_range: float, plane: TablePlane | None = None,
                    n: int = SAMPLE_POINTS) -> np.ndarray:
    """Camera-frame points (P, 3) float32 of valid depth on a regular pixel grid, off the table plane."""
    pts = sample_points(depth, K, max_range, n)
    if plane is not None:
        pts = pts[plane.height(pts) > RANSAC_TOL]
    return pts.astype(np.float32)


def describe(counts: dict) -> str:
    """One line on what the collision check did, from ``Grasps.counts`` ('' when it was off)."""
    if "cl_table" not in counts:
        return ""
    line = (f"collision check removed {counts['cl_table'] + counts['cl_surface']} ({counts['cl_table']} "
            f"{RULE_LABELS['cl_table']}, {counts['cl_surface']} {RULE_LABELS['cl_surface']})")
    return line + (f"; {counts['cl_backed_off']} {RULE_LABELS['cl_backed_off']}" if counts["cl_backed_off"] else "") + (
        f"; {counts[PREGRASP_KEY]} {PREGRASP_LABEL}" if PREGRASP_KEY in counts else "")



@dataclass(frozen=True)
class CollisionCheck:
    poses: np.ndarray  # (G, 4, 4): backed off where the table required it
    free: np.ndarray  # (G,) bool: kept
    counts: dict[str, int]  # RULE_KEYS
    widths: np.ndarray | None = None  # (G,) the widths the hands open to, where a check changed them (else None)


def local_axes(points: np.ndarray, R: np.ndarray, t: np.ndarray,
               signed: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, |y|, |z|), each a contiguous (G, P) float32 array: points (P, 3) in each gripper frame (R, t).
    The hand is mirror-symmetric in y and z, so its box tests need only the magnitudes there (``signed``: y
    and z as they are). One (G, 3) x (3, P) product per axis: the tests on strided views of a (G, P, 3)
    array are several times slower."""
    Rf = np.asarray(R, np.float32)
    pts = np.ascontiguousarray(np.asarray(points, np.float32).T)  # (3, P)
    off = np.einsum("gj,gjk->gk", np.asarray(t, np.float32), Rf)  # (G, 3): t in each gripper frame
    axes = []
    for k in range(3):
        a = Rf[:, :, k] @ pts
        a -= off[:, k:k + 1]
        if k and not signed:
            np.abs(a, out=a)
        axes.append(a)
    return tuple(axes)


def in_hand_boxes(x: np.ndarray, ay: np.ndarray, az: np.ndarray, centers: np.ndarray, halves: np.ndarray,
                  grow: float = 0.0) -> np.ndarray:
    """(G, P) bool: points (``local_axes``) inside a finger or the palm box (centers, halves (G, 3, 3):
    ``box_arrays``), every box grown by ``grow``. Fingers are mirror images in z, so |z| tests both at
    once; the palm is centred on z = 0."""
    c, h = centers.astype(np.float32)[..., None], (halves + grow).astype(np.float32)[..., None]  # (G, 3, 3, 1)
    finger = np.abs(x - c[:, 0, 0]) <= h[:, 0, 0]
    finger &= ay <= h[:, 0, 1]
    finger &= np.abs(az - c[:, 0, 2]) <= h[:, 0, 2]
    palm = np.abs(x - c[:, 2, 0]) <= h[:, 2, 0]
    palm &= ay <= h[:, 2, 1]
    palm &= az <= h[:, 2, 2]
    return finger | palm


def points_near(points: np.ndarray, t: np.ndarray, reach: float = REACH) -> np.ndarray:
    """The points (P, 3) inside the box around the grasp centers ``t`` (G, 3) grown by ``reach``: the only ones a
    hand (or the part of it a test reads) reaching at most that far from its center can meet."""
    return points_in_box(points, t.min(0) - reach, t.max(0) + reach)


def points_in_box(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The points (P, 3) with lo <= p <= hi in every camera axis."""
    lo, hi = np.asarray(lo), np.asarray(hi)  # as ``points >= lo`` would read them
    inside = np.ones(len(points), bool)
    for k in range(3):  # a column at a time: np.all over the rows of a (P, 3) mask is several times slower
        inside &= (points[:, k] >= lo[k]) & (points[:, k] <= hi[k])
    return points[inside]


def nearby_groups(t: np.ndarray, size: int) -> list[np.ndarray]:
    """Indices of the grasp centers ``t`` (G, 3) in groups of at least ``size`` (all in one when fewer), neighbours
    along the camera x axis together: each group's points can be cropped to its own box."""
    return np.array_split(np.argsort(t[:, 0], kind="stable"), max(1, len(t) // size))


def hand_bounds(R, t, centers, halves) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), each (G, 3): the camera-frame box around each hand's boxes (centers, halves (G, B, 3) in the
    gripper frames R, t), grown by ``BOUNDS_SLACK``."""
    mid = np.einsum("gik,gbk->gbi", R, centers) + t[:, None]
    ext = np.einsum("gik,gbk->gbi", np.abs(R), halves) + BOUNDS_SLACK
    return (mid - ext).min(1), (mid + ext).max(1)


def surface_hits(R, t, centers, halves, points, sweep=None) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """(G,) bool: an observed point inside a palm or finger box. Many grasps go in ``nearby_groups``, each against
    the points within its hands' ``hand_bounds``: the same hits for far fewer (grasp, point) pairs.

    ``sweep`` (G,) m: also (hits, stays), stays True where a point stays inside a box however far the hand backs
    off along its approach, up to sweep: every back-off in that range hits too (``stays_inside``; False where
    sweep is 0 or not known)."""
    pts = points_near(points, t)
    G = len(t)
    hits = np.zeros(G, bool)
    stays = np.zeros(G, bool)
    if len(pts) == 1 or G == 1:  # one product: see below
        groups = [(slice(None), pts)]
    elif len(pts) == 0:
        groups = []
    else:
        lo, hi = hand_bounds(R, t, centers, halves)
        groups = []
        for g in nearby_groups(t, SURFACE_CHUNK):
            near = points_in_box(pts, lo[g].min(0), hi[g].max(0))
            # numpy rounds a (G, 3) x (3, P) product otherwise (BLAS's matrix-vector product) for a single grasp or
            # point; with two or more of each, every value is the one the product over all of them gives
            groups.append((g, pts if len(near) == 1 else near))
    for g, near in groups:
        if len(near):
            axes = local_axes(near, R[g], t[g])
            hits[g] = in_hand_boxes(*axes, centers[g], halves[g]).any(axis=1)
            if sweep is not None and hits[g].any() and sweep[g].max() > 0:
                stays[g] = stays_inside(*axes, centers[g], halves[g], sweep[g]).any(axis=1)
    return hits if sweep is None else (hits, stays)


STAYS_SLACK = 1e-5  # m: far more than the float32 local axes' rounding, so a point that stays inside by this much
# is inside at every back-off the check computes afresh


def stays_inside(x, ay, az, centers, halves, sweep) -> np.ndarray:
    """(G, P) bool: points (``local_axes``) inside a finger or the palm box for every back-off 0..sweep (G,) m along
    the approach, with ``STAYS_SLACK`` to spare. Backing off by s moves a point's x to x + s, and y, z not at all."""
    sweep = np.asarray(sweep, np.float64)[:, None]
    c, h = np.array(centers, np.float64), np.array(halves, np.float64) - STAYS_SLACK
    c[:, :, 0] -= sweep / 2  # x + s within [c - h, c + h] for all s in [0, sweep]
    h[:, :, 0] -= sweep / 2
    return in_hand_boxes(x, ay, az, c, h)  # a half below 0 (sweep longer than the box) holds no point


def check_collisions(poses: np.ndarray, widths: np.ndarray, points: np.ndarray, plane: TablePlane | None = None,
                     margin: float = 0.004, clearance: float = FINGER_CLEARANCE, max_backoff: float = 0.02,
                     box_arrays=collision_box_arrays) -> CollisionCheck:
    """Back grasps off the table plane, then keep the ones whose hand is free (module doc).

    ``points``: ``observed_points`` of the frame (with the same ``plane``); fingers open to
    ``widths + 2 * clearance``; a grasp needing more than ``max_backoff`` (m) is dropped.
    ``box_arrays``: widths -> (centers, halves) of the hand's boxes (a ``GripperModel``'s
    ``collision_box_arrays``; default the Panda's); mirror-image fingers and a palm centred on z = 0.
    """
    poses = np.array(poses, np.float64, copy=True).reshape(-1, 4, 4)
    G = len(poses)
    if G == 0:
        return CollisionCheck(poses, np.ones(0, bool), dict.fromkeys(RULE_KEYS, 0))
    centers, full = box_arrays(np.asarray(widths, np.float64).reshape(G) + 2 * clearance)
    halves = np.maximum(full - margin, 0.0)  # for the observed surface; the plane is met exactly
    R, t = poses[:, :3, :3], poses[:, :3, 3]  # t is a view: the back-off moves the poses
    table = np.zeros(G, bool)
    backed = np.zeros(G, bool)
    if plane is not None:
        low = lowest_box_points(R, t, centers, full, plane.normal, plane.d)
        rise = -(R[:, :, 0] @ plane.normal)  # height gained per metre moved back along the approach
        need = np.where(rise > 1e-6, -low / np.maximum(rise, 1e-6), np.inf)
        backed = (low < 0) & (need <= max_backoff)
        t[backed] -= (need[backed] + 1e-6)[:, None] * R[backed, :, 0]
        table = (low < 0) & ~backed
    surface = np.zeros(G, bool)
    if len(points):
        surface = surface_hits(R, t, centers, halves, points)
    free = ~table & ~surface
    return CollisionCheck(poses, free, {"cl_backed_off": int((backed & free).sum()), "cl_table": int(table.sum()),
                                        "cl_surface": int((surface & ~table).sum())})


def pregrasp_clear(poses: np.ndarray, widths: np.ndarray, points: np.ndarray, plane: TablePlane | None,
                   distance: float, margin: float = 0.004, clearance: float = FINGER_CLEARANCE,
                   box_arrays=collision_box_arrays) -> np.ndarray:
    """(G,) True where the hand backed off ``distance`` along its approach (the pregrasp, where the trial and a
    robot start it) clears the table plane and the observed points. With the grasp pose this bounds the whole
    approach: a box corner's height is linear along the straight path, and the palm's two positions overlap
    (5 cm < its 9 cm length) while the fingers sweep through where the palm and fingers stand at the grasp."""
    poses = np.array(poses, np.float64, copy=True).reshape(-1, 4, 4)
    poses[:, :3, 3] -= distance * poses[:, :3, 0]
    return check_collisions(poses, widths, points, plane, margin, clearance, 0.0, box_arrays).free
