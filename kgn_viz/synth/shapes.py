"""The six primitive shapes of the generator: random parameters and trimesh meshes.

Every mesh is expressed in its *object frame*: origin at the centre of mass, z the
symmetry axis (tubes, rings, sticks, bowls open towards +z). The pybullet body uses the
same vertices with no inertial offset, so the body's base pose *is* the object pose.
Size ranges follow docs/conventions.md (metres).
"""

from __future__ import annotations

import colorsys
from dataclasses import asdict, dataclass, field

import numpy as np
import trimesh

SHAPES = ("cuboid", "cylinder", "ring", "stick", "sphere", "semi_sphere")
TUBE_RATIO = 1.15  # r_out / r_in for hollow cylinder and ring; r / r_in for the bowl
_SECTIONS = 32  # angular resolution of round meshes (TinyRenderer cost grows with faces)


@dataclass
class ShapeParams:
    """One object's shape: kind plus its dimensions (metres) and an RGB colour in [0, 1]."""

    kind: str
    dims: dict[str, float]
    color: tuple[float, float, float] = (0.8, 0.3, 0.2)
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_json(d: dict) -> "ShapeParams":
        return ShapeParams(d["kind"], {k: float(v) for k, v in d["dims"].items()}, tuple(d["color"]), d.get("extra", {}))


# Size ranges (metres): docs/conventions.md, and the wider ones of randomised scenes (flatter and
# longer boxes, thinner and fatter tubes, bigger bowls), all within the closed-form families.
SIZE_RANGES = {
    "default": {"cuboid": (0.04, 0.12), "tube_r": (0.03, 0.07), "tube_h": (0.05, 0.10), "ring_r": (0.02, 0.05),
                "ring_h": (0.008, 0.024), "stick_r": (0.005, 0.01), "stick_h": (0.05, 0.10), "sphere_r": (0.02, 0.05),
                "bowl_r": (0.04, 0.08)},
    "wide": {"cuboid": (0.02, 0.18), "tube_r": (0.02, 0.08), "tube_h": (0.03, 0.16), "ring_r": (0.015, 0.06),
             "ring_h": (0.006, 0.03), "stick_r": (0.005, 0.014), "stick_h": (0.04, 0.16), "sphere_r": (0.015, 0.06),
             "bowl_r": (0.03, 0.10)},
}


def sample_shape(kind: str, rng: np.random.Generator, ranges: str = "default") -> ShapeParams:
    """Random size and colour. ``ranges="default"``: docs/conventions.md sizes and saturated colours;
    ``"wide"``: the randomised generator's sizes and any colour (dark, grey, white included)."""
    u = rng.uniform
    R = SIZE_RANGES[ranges]
    if kind == "cuboid":
        dims = {"x": u(*R["cuboid"]), "y": u(*R["cuboid"]), "z": u(*R["cuboid"])}
    elif kind == "cylinder":
        r_in = u(*R["tube_r"])
        dims = {"r_in": r_in, "r_out": r_in * TUBE_RATIO, "h": u(*R["tube_h"])}
    elif kind == "ring":
        r_in = u(*R["ring_r"])
        dims = {"r_in": r_in, "r_out": r_in * TUBE_RATIO, "h": u(*R["ring_h"])}
    elif kind == "stick":
        dims = {"r": u(*R["stick_r"]), "h": u(*R["stick_h"])}
    elif kind == "sphere":
        dims = {"r": u(*R["sphere_r"])}
    elif kind == "semi_sphere":
        r = u(*R["bowl_r"])
        dims = {"r": r, "r_in": r / TUBE_RATIO}
    else:
        raise ValueError(f"unknown shape {kind!r}; choose one of {SHAPES}")

    if ranges == "default":
        # HSV with high saturation/value so objects stand out from the grey table.
        h, s, v = u(0, 1), u(0.5, 1.0), u(0.6, 1.0)
    else:
        h, s, v = u(0, 1), u(0.0, 1.0), u(0.1, 1.0)
    color = tuple(float(c) for c in colorsys.hsv_to_rgb(h, s, v))
    return ShapeParams(kind, {k: float(x) for k, x in dims.items()}, color)


def bowl_com_offset(r: float, r_in: float) -> float:
    """Distance of a hemispherical shell's centre of mass below its rim plane."""
    return 3.0 / 8.0 * (r**4 - r_in**4) / (r**3 - r_in**3)


def make_mesh(shape: ShapeParams) -> trimesh.Trimesh:
    """Watertight mesh of the shape in its object frame (origin at the centre of mass)."""
    d = shape.dims
    k = shape.kind
    if k == "cuboid":
        m = trimesh.creation.box(extents=(d["x"], d["y"], d["z"]))
    elif k in ("cylinder", "ring"):
        m = trimesh.creation.annulus(d["r_in"], d["r_out"], d["h"], sections=_SECTIONS)
    elif k == "stick":
        m = trimesh.creation.cylinder(radius=d["r"], height=d["h"], sections=16)
    elif k == "sphere":
        m = trimesh.creation.icosphere(subdivisions=2, radius=d["r"])
    elif k == "semi_sphere":
        r, ri = d["r"], d["r_in"]
        a = np.linspace(-np.pi / 2, 0.0, 10)
        outer = np.c_[r * np.cos(a), r * np.sin(a)]
        inner = np.c_[ri * np.cos(a[::-1]), ri * np.sin(a[::-1])]
        prof = np.vstack([outer, inner, outer[:1]])
        prof[0, 0] = prof[-1, 0] = prof[len(outer) + len(inner) - 1, 0] = 0.0
        m = trimesh.creation.revolve(prof, sections=_SECTIONS)
        # Rim plane at z = +com so the origin is the centre of mass.
        m.apply_translation((0.0, 0.0, bowl_com_offset(r, ri)))
    else:
        raise ValueError(f"unknown shape {k!r}; choose one of {SHAPES}")
    return m


def wall_boxes(shape: ShapeParams, sections: int = _SECTIONS) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """Hollow shapes as oriented boxes [(half extents (3,), T_object_box (4, 4)), ...]; None if convex.

    A dynamic pybullet body collides as the convex hull of its mesh, which fills a tube's hole
    and a bowl's inside. The walls are tiled with one box per mesh facet (tubes: one per
    sector; bowls: sector x latitude band of make_mesh's profile), each as thick as the wall
    and wide enough to close the gaps at the outer surface, so a finger fits into the hole.
    Boxes rather than convex pieces: Bullet's box-box test is the cheapest contact it has.
    ``sections`` boxes around the axis (fewer than the mesh's: flat walls, fewer contacts).
    """
    d = shape.dims
    k = shape.kind
    n = int(sections)
    a = (np.arange(n) + 0.5) * 2 * np.pi / n
    ca, sa = np.cos(a), np.sin(a)
    if k in ("cylinder", "ring"):
        r_in, r_out, h = d["r_in"], d["r_out"], d["h"]
        half = np.array([(r_out - r_in) / 2, r_out * np.tan(np.pi / n), h / 2])
        out = []
        for c, s_ in zip(ca, sa):
            R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])  # box x radial, y tangential
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, R @ np.array([(r_in + r_out) / 2, 0.0, 0.0])
            out.append((half.copy(), T))
        return out
    if k == "semi_sphere":
        r, ri = d["r"], d["r_in"]
        c0 = bowl_com_offset(r, ri)
        lat = np.linspace(-np.pi / 2, 0.0, 10)  # make_mesh's profile samples
        out = []
        for l0, l1 in zip(lat[:-1], lat[1:]):
            lm = (l0 + l1) / 2
            nrm = np.array([np.cos(lm), np.sin(lm)])  # outward normal in the (rho, z) plane
            tan = np.array([-np.sin(lm), np.cos(lm)])
            mid = (r + ri) / 2 * nrm
            rho_max = r * max(np.cos(l0), np.cos(l1))
            half = np.array([(r - ri) / 2, r * np.sin((l1 - l0) / 2), max(rho_max * np.tan(np.pi / n), 1e-4)])
            for c, s_ in zip(ca, sa):
                radial, azim = np.array([c, s_, 0.0]), np.array([-s_, c, 0.0])
                ex = nrm[0] * radial + nrm[1] * np.array([0.0, 0.0, 1.0])
                ey = tan[0] * radial + tan[1] * np.array([0.0, 0.0, 1.0])
                T = np.eye(4)
                T[:3, 0], T[:3, 1], T[:3, 2] = ex, ey, np.cross(ex, ey)
                T[:3, 3] = mid[0] * radial + np.array([0.0, 0.0, mid[1] + c0])
                out.append((half.copy(), T))
        return out
    return None


def bounding_radius(shape: ShapeParams) -> float:
    """Radius of a sphere about the object origin that contains the whole object."""
    d = shape.dims
    k = shape.kind
    if k == "cuboid":
        return 0.5 * float(np.linalg.norm([d["x"], d["y"], d["z"]]))
    if k in ("cylinder", "ring"):
        return float(np.hypot(d["r_out"], d["h"] / 2))
    if k == "stick":
        return float(np.hypot(d["r"], d["h"] / 2))
    if k == "sphere":
        return d["r"]
    if k == "semi_sphere":
        c = bowl_com_offset(d["r"], d["r_in"])
        return float(max(np.hypot(d["r"], c), d["r"] - c))
    raise ValueError(k)


def _rect_sdf(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Signed distance of points q (N, D) to the axis-aligned box [lo, hi]."""
    c, h = (lo + hi) / 2, (hi - lo) / 2
    d = np.abs(q - c) - h
    return np.linalg.norm(np.maximum(d, 0), axis=-1) + np.minimum(d.max(-1), 0)


def surface_distance(shape: ShapeParams, pts: np.ndarray) -> np.ndarray:
    """Unsigned distance (N,) of object-frame points to the ideal (unfaceted) shape surface."""
    return np.abs(signed_distance(shape, pts))


def signed_distance(shape: ShapeParams, pts: np.ndarray) -> np.ndarray:
    """Signed distance (N,) of object-frame points to the ideal solid (< 0 inside material)."""
    p = np.asarray(pts, float).reshape(-1, 3)
    d = shape.dims
    k = shape.kind
    rho = np.hypot(p[:, 0], p[:, 1])
    rz = np.stack([rho, p[:, 2]], -1)
    if k == "cuboid":
        h = np.array([d["x"], d["y"], d["z"]]) / 2
        s = _rect_sdf(p, -h, h)
    elif k in ("cylinder", "ring"):
        s = _rect_sdf(rz, np.array([d["r_in"], -d["h"] / 2]), np.array([d["r_out"], d["h"] / 2]))
    elif k == "stick":
        s = _rect_sdf(rz, np.array([-d["r"], -d["h"] / 2]), np.array([d["r"], d["h"] / 2]))
    elif k == "sphere":
        s = np.linalg.norm(p, axis=-1) - d["r"]
    elif k == "semi_sphere":
        r, ri = d["r"], d["r_in"]
        c = bowl_com_offset(r, ri)
        q = p - np.array([0, 0, c])  # sphere centre on the rim plane
        n = np.linalg.norm(q, axis=-1)
        shell = np.abs(n - (r + ri) / 2) - (r - ri) / 2
        # Above the rim plane: distance to the rim annulus (rho in [ri, r], z = 0).
        rim = np.hypot(np.maximum(np.maximum(ri - np.hypot(q[:, 0], q[:, 1]), np.hypot(q[:, 0], q[:, 1]) - r), 0), q[:, 2])
        s = np.where(q[:, 2] <= 0, np.maximum(shell, q[:, 2]), rim)
    else:
        raise ValueError(k)
    return s
