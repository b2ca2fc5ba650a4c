"""Gripper models in the KGN gripper frame, parameterised by the open width.

KGN gripper frame (conventions.py): origin at the grasp point between the fingers (the tips
reach ``FINGER_TIP_X`` = 7.3 mm beyond it), +x approach, z the closing axis (left finger at +z,
right finger at -z), y the gripper-plane normal.

The Franka Panda hand in ``pybullet_data/franka_panda`` has z as approach and fingers
sliding along +-y, with its grasp target ("panda_grasptarget") at z = 0.105. So
x_kgn = z_panda, y_kgn = x_panda, z_kgn = y_panda, shifted so the grasptarget is the origin.

The finger pads' inner faces sit at z = +-w/2 for any width w, also beyond the Panda's
8 cm stroke (primitive-shape labels are gripper-agnostic); ``over_stroke`` tells the caller
when to mark that, and ``mesh_gripper`` colours such fingers by default.

Three models:
- ``mesh_gripper``: the Panda's visual hand and finger meshes (a few grasps, details view).
- ``light_gripper`` / ``light_gripper_lines``: a schematic glyph (fingers, crossbar, stem)
  of 4 boxes / 4 segments, cheap to draw hundreds of times.
- ``collision_boxes``: fingers and palm as oriented boxes, for grasp collision filtering.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh
import pybullet_data  # ships the Franka Panda (BSD/Apache licensed meshes)

PANDA_MAX_WIDTH = 0.08  # metres: two fingers of 0..0.04 m each

# Panda geometry (panda.urdf and its meshes, hand frame, metres).
_GRASPTARGET_Z = 0.105  # the Panda's grasp target along the approach axis: the KGN origin
_FINGER_JOINT_Z = 0.0584  # finger joint origin along the approach axis
_FINGER_LENGTH = 0.0539  # finger mesh extent along its z (approach)
_FINGER_HALF_DEPTH = 0.0105  # finger mesh half extent along x_panda (= y_kgn)
_PAD_THICKNESS = 0.0144  # finger pad thickness along the closing axis near the tip
_HAND_Z = (-0.0259, 0.066)  # hand mesh extent along the approach axis
_HAND_HALF_X = 0.0316  # hand half extent along x_panda (= y_kgn)
_HAND_HALF_Y = 0.104  # hand half extent along y_panda (= z_kgn), the hand's long side

# KGN-frame derived numbers.
FINGER_TIP_X = _FINGER_JOINT_Z + _FINGER_LENGTH - _GRASPTARGET_Z  # +0.0073: tips past origin
FINGER_BASE_X = _FINGER_JOINT_Z - _GRASPTARGET_Z  # -0.0466
FINGER_HALF_DEPTH = _FINGER_HALF_DEPTH  # across the gripper plane (y)
PALM_X = (_HAND_Z[0] - _GRASPTARGET_Z, _HAND_Z[1] - _GRASPTARGET_Z)  # (-0.1309, -0.039)

# p_kgn = R @ p_panda + t
_R_KGN_FROM_PANDA = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_T_KGN_FROM_PANDA = np.array([-_GRASPTARGET_Z, 0.0, 0.0])

HAND_COLOR = np.array([225, 225, 230, 255], dtype=np.uint8)
FINGER_COLOR = np.array([90, 90, 95, 255], dtype=np.uint8)
OVER_STROKE_COLOR = np.array([255, 140, 0, 255], dtype=np.uint8)  # fingers past 8 cm


def over_stroke(width) -> np.ndarray | bool:
    """True where an open width exceeds the Panda's stroke (drawn anyway, but marked)."""
    w = np.asarray(width, dtype=np.float64)
    out = w > PANDA_MAX_WIDTH + 1e-9
    return bool(out) if out.ndim == 0 else out


def _check_width(width: float) -> float:
    w = float(width)
    if not np.isfinite(w) or w < 0:
        raise ValueError(f"gripper width must be a finite non-negative number of metres, got {width!r}")
    return w


def _meshes_dir() -> Path:
    return Path(pybullet_data.getDataPath()) / "franka_panda" / "meshes" / "visual"


def _load_panda_mesh(name: str) -> trimesh.Trimesh:
    m = trimesh.load(_meshes_dir() / name, force="mesh", process=True)
    m = trimesh.Trimesh(vertices=np.asarray(m.vertices), faces=np.asarray(m.faces), process=True)
    m.merge_vertices()
    return m


@lru_cache(maxsize=1)
def _panda_parts() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Hand and finger meshes, loaded once: (hand_v in KGN frame, hand_f, finger_v panda, finger_f)."""
    hand = _load_panda_mesh("hand.obj")
    finger = _load_panda_mesh("finger.obj")
    hand_v = hand.vertices @ _R_KGN_FROM_PANDA.T + _T_KGN_FROM_PANDA
    return hand_v, np.asarray(hand.faces), np.asarray(finger.vertices), np.asarray(finger.faces)


def _finger_vertices_kgn(finger_v: np.ndarray, width: float, left: bool) -> np.ndarray:
    # panda.urdf: left finger slides +y by w/2; the right one is the same mesh turned
    # 180 degrees about z and slid -y.
    v = finger_v.copy()
    if not left:
        v[:, 0] *= -1.0
        v[:, 1] *= -1.0
    v[:, 1] += width / 2.0 if left else -width / 2.0
    v[:, 2] += _FINGER_JOINT_Z
    return v @ _R_KGN_FROM_PANDA.T + _T_KGN_FROM_PANDA


@lru_cache(maxsize=512)
def _mesh_gripper_cached(width: float, mark_over_stroke: bool) -> trimesh.Trimesh:
    hand_v, hand_f, finger_v, finger_f = _panda_parts()
    left = _finger_vertices_kgn(finger_v, width, left=True)
    right = _finger_vertices_kgn(finger_v, width, left=False)
    nh, nf = len(hand_v), len(finger_v)
    vertices = np.concatenate([hand_v, left, right])
    faces = np.concatenate([hand_f, finger_f + nh, finger_f + nh + nf])
    fcol = OVER_STROKE_COLOR if (mark_over_stroke and over_stroke(width)) else FINGER_COLOR
    colors = np.concatenate(
        [np.tile(HAND_COLOR, (len(hand_f), 1)), np.tile(fcol, (2 * len(finger_f), 1))]
    )
    return trimesh.Trimesh(vertices=vertices, faces=faces, face_colors=colors, process=False)


def mesh_gripper(width: float, mark_over_stroke: bool = True) -> trimesh.Trimesh:
    """Panda hand + fingers (pybullet_data visual meshes) at open width ``width``, KGN frame.

    The hand is white, the fingers grey, or orange when ``width`` is beyond the Panda
    stroke and ``mark_over_stroke``. Assembled meshes are cached per width; a copy is
    returned so callers may transform it in place.
    """
    return _mesh_gripper_cached(_check_width(width), bool(mark_over_stroke)).copy()


def _box_transform(center) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = center
    return T


def collision_box_arrays(widths) -> tuple[np.ndarray, np.ndarray]:
    """The ``collision_boxes`` of many open widths at once: centers (G, 3, 3) and half extents (G, 3, 3).

    Box order: left finger (+z), right finger (-z), palm; every box is axis-aligned in the gripper
    frame, so a center is its whole transform. The one place the collision geometry is defined.
    """
    w = np.asarray(widths, np.float64).reshape(-1)
    G = len(w)
    centers = np.zeros((G, 3, 3))
    halves = np.zeros((G, 3, 3))
    zc = w / 2.0 + _PAD_THICKNESS / 2.0  # inner face exactly at +-w/2
    centers[:, :2, 0] = (FINGER_TIP_X + FINGER_BASE_X) / 2.0
    centers[:, 0, 2], centers[:, 1, 2] = zc, -zc
    halves[:, :2] = [(FINGER_TIP_X - FINGER_BASE_X) / 2.0, _FINGER_HALF_DEPTH, _PAD_THICKNESS / 2.0]
    centers[:, 2, 0] = (PALM_X[0] + PALM_X[1]) / 2.0
    halves[:, 2, 0], halves[:, 2, 1] = (PALM_X[1] - PALM_X[0]) / 2.0, _HAND_HALF_X
    halves[:, 2, 2] = np.maximum(_HAND_HALF_Y, w / 2.0 + _PAD_THICKNESS)
    return centers, halves


def collision_boxes(width: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Collision volume at open width: [(half_extents (3,), T_gripper_box (4,4)), ...].

    Order: left finger (+z), right finger (-z), palm. The palm is the Panda hand's
    bounding box, widened to keep covering the fingers when ``width`` exceeds what the
    hand spans. The space between the fingers is free, so an object in the closing
    region does not count as a collision.

    Each finger box has the pad's thickness (1.44 cm) over the whole finger length; the
    Panda finger's rear 2 cm flare out to 2.6 cm, which the box leaves out (a slight
    under-approximation next to the palm, kept so datasets filtered with it stay valid).
    """
    centers, halves = collision_box_arrays([_check_width(width)])
    return [(halves[0, i].copy(), _box_transform(centers[0, i])) for i in range(3)]


# Schematic glyph: crossbar just behind the finger bases, a short stem behind it.
_BAR_THICK = 0.008
_STEM_LENGTH = 0.06


def _glyph_boxes(w: float) -> list[tuple[np.ndarray, np.ndarray]]:
    boxes = collision_boxes(w)[:2]  # the two fingers
    t = _BAR_THICK / 2.0
    bar_x = FINGER_BASE_X - t
    boxes.append((np.array([t, t, w / 2.0 + _PAD_THICKNESS]), _box_transform([bar_x, 0.0, 0.0])))
    stem_x = FINGER_BASE_X - _BAR_THICK - _STEM_LENGTH / 2.0
    boxes.append((np.array([_STEM_LENGTH / 2.0, t, t]), _box_transform([stem_x, 0.0, 0.0])))
    return boxes


@lru_cache(maxsize=512)
def _light_gripper_cached(w: float) -> trimesh.Trimesh:
    parts = [trimesh.creation.box(extents=2.0 * h, transform=T) for h, T in _glyph_boxes(w)]
    return trimesh.util.concatenate(parts)


def light_gripper(width: float) -> trimesh.Trimesh:
    """Schematic gripper (2 finger boxes, crossbar, stem: 48 triangles) in the KGN frame.

    The finger pads' inner faces are at z = +-w/2 and reach from the finger base to the
    Panda fingertip (x = +0.0073), like ``mesh_gripper``. Returns a fresh copy.
    """
    return _light_gripper_cached(_check_width(width)).copy()


def light_gripper_lines(width: float) -> np.ndarray:
    """Gripper as (4, 2, 3) line segments in the KGN frame: 2 fingers, crossbar, stem.

    The finger lines run along the pads' inner faces (z = +-w/2) from the fingertip
    (x = FINGER_TIP_X) to the base; the crossbar joins the bases; the stem points back
    along -x from the crossbar's middle.
    """
    w = _check_width(width)
    h = w / 2.0
    tip, base = FINGER_TIP_X, FINGER_BASE_X
    back = base - _STEM_LENGTH
    return np.array(
        [
            [[tip, 0.0, h], [base, 0.0, h]],
            [[tip, 0.0, -h], [base, 0.0, -h]],
            [[base, 0.0, h], [base, 0.0, -h]],
            [[base, 0.0, 0.0], [back, 0.0, 0.0]],
        ],
        dtype=np.float64,
    )


def fingertip_points(width: float) -> np.ndarray:
    """(2, 3) points where the finger pads' inner faces cross x = 0: (0, 0, +-w/2)."""
    w = _check_width(width)
    return np.array([[0.0, 0.0, w / 2.0], [0.0, 0.0, -w / 2.0]])


def lowest_box_points(R, t, centers, halves, normal, d) -> np.ndarray:
    """(G,) height above n.p + d = 0 of the lowest point of any box (centers, halves (G, B, 3) in the
    gripper frames R, t)."""
    n_local = np.einsum("gji,j->gi", R, normal)  # the plane normal in each gripper frame
    center_h = np.einsum("gbi,gi->gb", centers, n_local) + (t @ normal + d)[:, None]
    # lowest point of an oriented box: its center's height minus sum_k |n_k| * half_k
    return (center_h - np.einsum("gbi,gi->gb", halves, np.abs(n_local))).min(axis=1)


def boxes_below_plane(poses: np.ndarray, widths: np.ndarray, normal, d: float, margin: float = 0.0) -> np.ndarray:
    """(G,) True where a grasp's collision boxes (at ``widths``, shrunk by margin) reach below a plane."""
    poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
    if len(poses) == 0:
        return np.zeros(0, bool)
    centers, halves = collision_box_arrays(widths)
    return lowest_box_points(poses[:, :3, :3], poses[:, :3, 3], centers, np.maximum(halves - margin, 0.0),
                   np.asarray(normal, np.float64), float(d)) < 0.0
