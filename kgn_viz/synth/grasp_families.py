"""Closed-form grasp families per primitive shape, in the object frame (see kgn_viz.synth.shapes).

Gripper frame (KGN): origin at the grasp point between the fingers (the tips reach gripper.FINGER_TIP_X = 7.3 mm beyond it), +x approach, z closing axis
(fingers at +-w/2 along z), y = z x x. A family is a continuous set of grasps; it is
sampled uniformly with ``n_t`` translational and ``n_r`` rotational samples
(training labels 5 x 11, test ground truth 10 x 30: the paper's sparse-to-dense
protocol). Rotations are sampled on [0, 2 pi) without the end point; where a rotation
by pi only gives the 180-degree twin (the same grasp) the range is [0, pi).

Widths are the object's extent along the closing axis (gripper-agnostic: they may
exceed the Panda's 8 cm stroke).

Families (docs/conventions.md table):
- cuboid: per face, approach along the inward face normal, close along either other
  axis, translate along the remaining one (no rotation samples: 12 x n_t grasps).
- cylinder (tube): rim pinches from top and bottom (rotate about the axis); side
  grasps through the axis (rotate about and translate along the axis).
- ring: rim pinches from top and bottom.
- stick: side grasps through the axis.
- sphere: through the centre, from the top (closing axis rotated about the approach)
  and horizontally (approach azimuth x closing-axis tilt); on spheres wider than the
  Panda palm's reach the centre moves towards the gripper (PALM_REACH).
- semi_sphere (bowl, open towards +z): rim pinches from the top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kgn_viz.gripper import FINGER_TIP_X, PALM_X
from kgn_viz.synth.shapes import ShapeParams, bowl_com_offset

# How far the fingertip midpoint goes past a face / below a rim (clipped to the object).
FACE_DEPTH = 0.02
RIM_DEPTH = 0.015
EDGE_MARGIN = 0.01  # keep translated grasps this far from an edge (or h/4 if smaller)
# The Panda fingertips reach FINGER_TIP_X past the grasp centre. On thin objects (rings,
# thin sticks) a centre at mid-height would put the tips through the table, and every
# grasp would be filtered out; such grasps are raised until the tips clear the object's
# far side by TIP_CLEARANCE (centres stay inside the object's hull).
TIP_CLEARANCE = 0.001
# The Panda palm's front is -PALM_X[1] = 3.9 cm behind the grasp centre. A grasp through the
# centre of a round object wider than that (big tubes, spheres) would put the palm into the
# object (the pybullet trials of kgn_viz.trials.world end those in collision_approach), so such
# centres are moved towards the gripper until the palm clears the near surface by
# PALM_CLEARANCE, and the fingers close on the chord there. Where the contact normals would
# then be more than MAX_CONTACT_ANGLE off the closing axis (squeezing pushes the object out
# of the hand), the family is left out.
PALM_CLEARANCE = 0.005
PALM_REACH = -PALM_X[1] - PALM_CLEARANCE
MAX_CONTACT_ANGLE_DEG = 30.0

TRAIN_DENSITY = (5, 11)
TEST_DENSITY = (10, 30)


@dataclass
class GraspSet:
    """Grasps of one object (object frame, or any frame after ``transformed``)."""

    poses: np.ndarray  # (N, 4, 4)
    widths: np.ndarray  # (N,)
    family: np.ndarray  # (N,) int index into ``family_names``
    family_names: list[str]

    def __len__(self) -> int:
        return len(self.poses)

    def subset(self, mask) -> "GraspSet":
        return GraspSet(self.poses[mask], self.widths[mask], self.family[mask], self.family_names)

    def transformed(self, T: np.ndarray) -> "GraspSet":
        return GraspSet(T @ self.poses, self.widths.copy(), self.family.copy(), self.family_names)


def frames(approach: np.ndarray, closing: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Poses (N, 4, 4) with x = approach, z = closing, y = z x x (all unit, orthogonal)."""
    x = approach / np.linalg.norm(approach, axis=-1, keepdims=True)
    z = closing / np.linalg.norm(closing, axis=-1, keepdims=True)
    y = np.cross(z, x)
    T = np.zeros(x.shape[:-1] + (4, 4))
    T[..., :3, 0], T[..., :3, 1], T[..., :3, 2], T[..., :3, 3] = x, y, z, centers
    T[..., 3, 3] = 1.0
    return T


def _angles(n: int, full: bool = True) -> np.ndarray:
    return np.arange(n) / n * (2 * np.pi if full else np.pi)


def _lin(lo: float, hi: float, n: int) -> np.ndarray:
    return np.array([(lo + hi) / 2]) if n == 1 or hi <= lo else np.linspace(lo, hi, n)


def _margin(half: float) -> float:
    return min(EDGE_MARGIN, half / 2)


class _Builder:
    def __init__(self) -> None:
        self.parts: list[tuple[np.ndarray, np.ndarray, str]] = []

    def add(self, name: str, approach, closing, centers, widths) -> None:
        approach, closing, centers = np.broadcast_arrays(
            np.asarray(approach, float), np.asarray(closing, float), np.asarray(centers, float)
        )
        P = frames(approach.reshape(-1, 3), closing.reshape(-1, 3), centers.reshape(-1, 3))
        self.parts.append((P, np.broadcast_to(np.asarray(widths, float), (len(P),)).copy(), name))

    def build(self) -> GraspSet:
        names = [n for _, _, n in self.parts]
        if not self.parts:
            return GraspSet(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0, int), [])
        return GraspSet(
            np.concatenate([p for p, _, _ in self.parts]),
            np.concatenate([w for _, w, _ in self.parts]),
            np.concatenate([np.full(len(p), i) for i, (p, _, _) in enumerate(self.parts)]),
            names,
        )


def _radial(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Radial and tangential unit vectors (n, 3) in the object xy plane."""
    c, s = np.cos(phi), np.sin(phi)
    z = np.zeros_like(phi)
    return np.stack([c, s, z], -1), np.stack([-s, c, z], -1)


EZ = np.array([0.0, 0.0, 1.0])


def _rim_depth(h: float) -> float:
    """Depth of a rim pinch below the rim: RIM_DEPTH, less on short tubes (tip clearance)."""
    return float(np.clip(min(h / 2, h - FINGER_TIP_X - TIP_CLEARANCE), 0.0, RIM_DEPTH))


def _rim_pinches(b: _Builder, r_in: float, r_out: float, z_top: float, n_r: int, top: bool, bottom: bool, depth: float):
    phi = _angles(n_r)
    u, _ = _radial(phi)
    r_mid = 0.5 * (r_in + r_out)
    if top:
        b.add("rim_top", -EZ, u, r_mid * u + (z_top - depth) * EZ, r_out - r_in)
    if bottom:
        b.add("rim_bottom", EZ, u, r_mid * u - (z_top - depth) * EZ, r_out - r_in)


def _palm_offset(radius: float) -> float | None:
    """How far a through-centre grasp moves towards the gripper so the palm clears (None: leave out)."""
    o = max(0.0, radius - PALM_REACH)
    return None if o > radius * np.sin(np.radians(MAX_CONTACT_ANGLE_DEG)) else o


def _side_through_axis(b: _Builder, radius: float, h: float, n_t: int, n_r: int) -> None:
    phi = _angles(n_r)
    u, t = _radial(phi)
    m = _margin(h / 2)
    s = _lin(-h / 2 + m, h / 2 - m, n_t)
    # (n_t, n_r) grid: approach towards the axis, close across the diameter. Thin rods:
    # centre raised by ``o`` towards the gripper so the fingertips stay inside the rod;
    # wide tubes: moved towards the gripper so the palm clears the near wall.
    palm = _palm_offset(radius)
    if palm is None:
        return
    o = max(FINGER_TIP_X + TIP_CLEARANCE - radius, palm)
    centers = s[:, None, None] * EZ + o * u[None]
    b.add("side", -u[None], t[None], centers, 2 * np.sqrt(radius**2 - o**2))


def grasp_families(shape: ShapeParams, n_t: int = 5, n_r: int = 11) -> GraspSet:
    """All family samples of one shape in its object frame."""
    if n_t < 1 or n_r < 1:
        raise ValueError(f"grasp density must be >= 1, got {n_t} x {n_r}")
    d = shape.dims
    k = shape.kind
    b = _Builder()
    if k == "cuboid":
        h = np.array([d["x"], d["y"], d["z"]]) / 2
        E = np.eye(3)
        for a in range(3):
            for sign in (1.0, -1.0):
                n = sign * E[a]
                base = n * (h[a] - min(h[a], FACE_DEPTH))
                for m in range(3):
                    if m == a:
                        continue
                    kk = 3 - a - m
                    s = _lin(-h[kk] + _margin(h[kk]), h[kk] - _margin(h[kk]), n_t)
                    b.add(f"face{'+-'[sign < 0]}{'xyz'[a]}_close{'xyz'[m]}", -n, E[m], base + s[:, None] * E[kk], 2 * h[m])
    elif k == "cylinder":
        _rim_pinches(b, d["r_in"], d["r_out"], d["h"] / 2, n_r, True, True, _rim_depth(d["h"]))
        _side_through_axis(b, d["r_out"], d["h"], n_t, n_r)
    elif k == "ring":
        _rim_pinches(b, d["r_in"], d["r_out"], d["h"] / 2, n_r, True, True, _rim_depth(d["h"]))
    elif k == "stick":
        _side_through_axis(b, d["r"], d["h"], n_t, n_r)
    elif k == "sphere":
        r = d["r"]
        o = _palm_offset(r)  # never None for the generator's radii (<= 5 cm)
        w = 2 * np.sqrt(r**2 - o**2)
        psi = _angles(n_r, full=False)  # closing axis about the vertical: pi gives the twin
        b.add("top", -EZ, np.stack([np.cos(psi), np.sin(psi), 0 * psi], -1), o * EZ, w)
        phi = _angles(n_r)
        u, t = _radial(phi)
        tilt = _angles(n_t, full=False)
        closing = np.cos(tilt)[:, None, None] * EZ + np.sin(tilt)[:, None, None] * t[None]
        b.add("horizontal", -u[None], closing, o * u[None], w)
    elif k == "semi_sphere":
        r, ri = d["r"], d["r_in"]
        c = bowl_com_offset(r, ri)
        dep = min(RIM_DEPTH, ri / 2)
        ro_d, ri_d = np.sqrt(r**2 - dep**2), np.sqrt(ri**2 - dep**2)  # wall radii at that depth
        phi = _angles(n_r)
        u, _ = _radial(phi)
        b.add("rim_top", -EZ, u, 0.5 * (ro_d + ri_d) * u + (c - dep) * EZ, ro_d - ri_d)
    else:
        raise ValueError(f"unknown shape {k!r}")
    return b.build()
