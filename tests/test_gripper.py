"""Gripper models: KGN frame (origin at the fingertip midpoint, +x approach, z closing)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from kgn_viz import gripper


def _cut_x0(mesh):
    """Points where the mesh's triangle edges cross the plane x = 0 (a section, in numpy)."""
    v = np.asarray(mesh.vertices)
    e = np.asarray(mesh.edges_unique)
    a, b = v[e[:, 0]], v[e[:, 1]]
    cross = (a[:, 0] < 0) != (b[:, 0] < 0)
    a, b = a[cross], b[cross]
    s = a[:, 0] / (a[:, 0] - b[:, 0])
    return a + s[:, None] * (b - a)


def _inside_box(points, half, T):
    local = (points - T[:3, 3]) @ T[:3, :3]
    return np.all(np.abs(local) <= half + 1e-12, axis=-1)


@pytest.mark.parametrize("w", [0.0, 0.03, 0.08, 0.12])
def test_mesh_gripper_fingertips_at_plus_minus_half_width(w):
    m = gripper.mesh_gripper(w)
    # Cut the mesh with the plane x = 0 (through the grasp center, normal to the approach).
    pts = _cut_x0(m)
    assert len(pts) > 20, "fingers must cross the plane through the grasp center"
    assert np.allclose(pts[:, 0], 0.0, atol=1e-9)
    left, right = pts[pts[:, 2] > 0], pts[pts[:, 2] < 0]
    # Inner faces of the pads at +-w/2 (the Panda finger mesh's pad face lies within 0.5 mm).
    assert abs(left[:, 2].min() - w / 2) < 5e-4
    assert abs(right[:, 2].max() + w / 2) < 5e-4
    # The fingers are centred on the gripper plane y = 0 and symmetric.
    assert abs(left[:, 1].mean()) < 2e-3 and abs(right[:, 1].mean()) < 2e-3
    assert abs(left[:, 2].max() + right[:, 2].min()) < 1e-6


def test_mesh_gripper_geometry_and_frame():
    m = gripper.mesh_gripper(0.05)
    lo, hi = m.bounds
    # Approach is +x: everything but the fingertips (Panda tips end 7.3 mm past the
    # grasptarget) lies behind the origin; the hand is about 13 cm deep in x.
    assert hi[0] == pytest.approx(gripper.FINGER_TIP_X, abs=1e-3)
    assert lo[0] == pytest.approx(-0.1309, abs=1e-3)
    # Panda hand: about 6.3 cm thick along the gripper-plane normal y, 20.8 cm along z.
    assert hi[1] - lo[1] == pytest.approx(0.063, abs=2e-3)
    assert hi[2] - lo[2] == pytest.approx(0.2045, abs=3e-3)
    # Nothing in the closing region between the pads near the tips.
    v = m.vertices
    near = (np.abs(v[:, 0]) < 0.005) & (np.abs(v[:, 1]) < 0.005)
    assert np.all(np.abs(v[near, 2]) >= 0.025 - 5e-4)


def test_mesh_gripper_cache_returns_independent_copies_and_marks_over_stroke():
    a = gripper.mesh_gripper(0.04)
    a.apply_translation([1.0, 0.0, 0.0])
    b = gripper.mesh_gripper(0.04)
    assert b.bounds[1, 0] == pytest.approx(gripper.FINGER_TIP_X, abs=1e-3)
    within = gripper.mesh_gripper(0.08).visual.face_colors
    beyond = gripper.mesh_gripper(0.09).visual.face_colors
    assert not np.any(np.all(within == gripper.OVER_STROKE_COLOR, axis=1))
    assert np.any(np.all(beyond == gripper.OVER_STROKE_COLOR, axis=1))
    assert not np.any(np.all(gripper.mesh_gripper(0.09, mark_over_stroke=False).visual.face_colors
                             == gripper.OVER_STROKE_COLOR, axis=1))
    assert gripper.over_stroke(0.08) is False and gripper.over_stroke(0.081) is True
    assert gripper.over_stroke(np.array([0.02, 0.1])).tolist() == [False, True]


@pytest.mark.parametrize("bad", [-0.01, float("nan"), float("inf")])
def test_bad_width_raises(bad):
    for fn in (gripper.mesh_gripper, gripper.light_gripper, gripper.light_gripper_lines,
               gripper.collision_boxes):
        with pytest.raises(ValueError, match="width"):
            fn(bad)


@pytest.mark.parametrize("w", [0.02, 0.08, 0.15])
def test_light_gripper_matches_the_mesh_fingers(w):
    lg = gripper.light_gripper(w)
    assert isinstance(lg, trimesh.Trimesh)
    assert len(lg.faces) == 48  # 4 boxes: cheap to batch
    z = _cut_x0(lg)[:, 2]
    assert z[z > 0].min() == pytest.approx(w / 2, abs=1e-9)
    assert z[z < 0].max() == pytest.approx(-w / 2, abs=1e-9)
    assert lg.bounds[1, 0] == pytest.approx(gripper.FINGER_TIP_X, abs=1e-9)


def test_light_gripper_lines():
    w = 0.06
    seg = gripper.light_gripper_lines(w)
    assert seg.shape == (4, 2, 3)
    assert np.allclose(seg[:, :, 1], 0.0)  # all in the gripper plane
    left, right, bar, stem = seg
    assert np.allclose(left[:, 2], w / 2) and np.allclose(right[:, 2], -w / 2)
    assert left[0, 0] > 0 > left[1, 0]  # finger lines pass the grasp center's plane x = 0
    assert np.allclose(sorted(bar[:, 2]), [-w / 2, w / 2])
    assert stem[1, 0] < stem[0, 0] < 0  # stem points back, away from the approach


@pytest.mark.parametrize("w", [0.01, 0.05, 0.08, 0.2])
def test_collision_boxes_cover_fingers_and_palm_but_not_the_closing_region(w):
    boxes = gripper.collision_boxes(w)
    assert len(boxes) == 3
    for half, T in boxes:
        assert half.shape == (3,) and T.shape == (4, 4) and np.all(half > 0)
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))

    def hit(p):
        p = np.asarray(p, dtype=float)[None]
        return any(_inside_box(p, h, T)[0] for h, T in boxes)

    # Between the pads (an object being grasped) is free; the fingers themselves are not.
    assert not hit([0.0, 0.0, 0.0])
    assert not hit([0.0, 0.0, 0.49 * w])
    assert not hit([0.0, 0.0, -0.49 * w])
    assert hit([0.0, 0.0, w / 2 + 0.005])
    assert hit([0.0, 0.0, -w / 2 - 0.005])
    assert not hit([0.0, 0.0, w / 2 + 0.03])  # beyond the finger's outer face
    # In front of the fingertips is free; the palm sits behind them.
    assert not hit([gripper.FINGER_TIP_X + 0.002, 0.0, w / 2 + 0.005])
    assert hit([-0.08, 0.0, 0.0])
    assert hit([-0.08, 0.0, w / 2 + 0.005])  # palm covers the fingers' bases even when wide
    assert not hit([-0.08, 0.05, 0.0])  # the hand is only ~6.3 cm thick along y


def test_collision_boxes_agree_with_the_mesh_fingers():
    # Sample the mesh fingers' surfaces near the pads: they lie inside the finger boxes
    # (within the pad thickness), so filtering by boxes matches the drawn gripper.
    w = 0.05
    m = gripper.mesh_gripper(w)
    v = m.vertices
    pads = (v[:, 0] > -0.02) & (np.abs(v[:, 2]) < w / 2 + gripper._PAD_THICKNESS - 1e-3)
    boxes = gripper.collision_boxes(w)
    inside = np.zeros(len(v), bool)
    for h, T in boxes:
        inside |= _inside_box(v, h + 1e-3, T)
    assert pads.sum() > 50
    assert inside[pads].mean() > 0.97
