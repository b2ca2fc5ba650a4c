"""Closed-form grasp families: frames, counts, contacts on the surface, centers inside the hull."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from kgn_viz.conventions import TWIN_FLIP, geodesic_angle
from kgn_viz.synth.grasp_families import TEST_DENSITY, TRAIN_DENSITY, frames, grasp_families
from kgn_viz.synth.shapes import SHAPES, ShapeParams, make_mesh, sample_shape, surface_distance


def _shapes(n=4, seed=0):
    rng = np.random.default_rng(seed)
    return [sample_shape(k, rng) for k in SHAPES for _ in range(n)]


@pytest.mark.parametrize("shape", _shapes(), ids=lambda s: s.kind)
def test_frames_are_right_handed_gripper_frames(shape):
    g = grasp_families(shape, *TRAIN_DENSITY)
    assert len(g) > 0
    R = g.poses[:, :3, :3]
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0)
    # y is the gripper-plane normal z x x (KGN frame).
    assert np.allclose(np.cross(R[:, :, 2], R[:, :, 0]), R[:, :, 1], atol=1e-9)
    assert np.all(g.widths > 0) and np.all(np.isfinite(g.widths))
    assert np.allclose(g.poses[:, 3], [0, 0, 0, 1])


@pytest.mark.parametrize("shape", _shapes(), ids=lambda s: s.kind)
def test_fingers_touch_the_surface_and_center_is_inside_hull(shape):
    g = grasp_families(shape, *TEST_DENSITY)
    c = g.poses[:, :3, 3]
    z = g.poses[:, :3, 2]
    # Finger contacts at center +- w/2 along the closing axis lie on the object's surface.
    for s in (1.0, -1.0):
        contact = c + s * (g.widths / 2)[:, None] * z
        assert surface_distance(shape, contact).max() < 1e-6, shape.kind
    # The object's material lies between the fingers (the midpoint is in material or a hole
    # of a tube/bowl, but never beyond the far side of the object).
    hull = ConvexHull(make_mesh(shape).vertices)
    out = (hull.equations[:, :3] @ c.T + hull.equations[:, 3:]).max(axis=0)
    assert out.max() <= 0.01, f"{shape.kind}: a center is {out.max():.4f} m outside the hull"
    assert out.max() <= 1e-6  # stronger: every center is inside the (faceted) hull
    # The approach direction points towards the object's center (never away from it).
    assert np.all(np.einsum("ni,ni->n", g.poses[:, :3, 0], -c) >= -1e-9)


def test_tube_side_grasps_close_across_the_tube_with_the_palm_clear():
    """Side grasps of a narrow tube go through the axis; on a wide one the centre moves towards
    the gripper until the Panda palm clears the near wall, and the fingers close on that chord."""
    from kgn_viz.gripper import PALM_X

    narrow = ShapeParams("cylinder", {"r_in": 0.028, "r_out": 0.032, "h": 0.08})
    g = grasp_families(narrow, 5, 11)
    side = g.family == g.family_names.index("side")
    assert side.sum() == 55
    c = g.poses[side, :3, 3]
    assert np.allclose(c[:, :2], 0.0)
    assert np.allclose(g.widths[side], 0.064)
    # Approach perpendicular to the axis; translation spread along it.
    assert np.allclose(g.poses[side, 2, 0], 0.0)
    assert np.ptp(c[:, 2]) > 0.04
    assert np.allclose(g.widths[~side], 0.004)

    wide = ShapeParams("cylinder", {"r_in": 0.04, "r_out": 0.046, "h": 0.08})
    g = grasp_families(wide, 5, 11)
    side = g.family == g.family_names.index("side")
    c, x = g.poses[side, :3, 3], g.poses[side, :3, 0]
    offset = np.hypot(c[:, 0], c[:, 1])
    assert np.allclose(offset, 0.046 - (-PALM_X[1] - 0.005))
    # the palm front (PALM_X[1] behind the centre along -x) is 5 mm outside the tube
    palm = c + PALM_X[1] * x
    assert np.allclose(np.hypot(palm[:, 0], palm[:, 1]), 0.046 + 0.005)
    assert np.allclose(g.widths[side], 2 * np.sqrt(0.046**2 - offset**2))
    # a tube so wide that the chord's contact normals would be > 30 deg off the closing axis: no side grasps
    huge = ShapeParams("cylinder", {"r_in": 0.07, "r_out": 0.0805, "h": 0.08})
    assert "side" not in grasp_families(huge, 5, 11).family_names


@pytest.mark.parametrize(
    "shape,n_train,n_test",
    [
        (ShapeParams("cuboid", {"x": 0.05, "y": 0.06, "z": 0.07}), 12 * 5, 12 * 10),
        (ShapeParams("cylinder", {"r_in": 0.04, "r_out": 0.046, "h": 0.08}), 2 * 11 + 5 * 11, 2 * 30 + 10 * 30),
        (ShapeParams("ring", {"r_in": 0.03, "r_out": 0.0345, "h": 0.02}), 2 * 11, 2 * 30),
        (ShapeParams("stick", {"r": 0.008, "h": 0.08}), 5 * 11, 10 * 30),
        (ShapeParams("sphere", {"r": 0.04}), 11 + 5 * 11, 30 + 10 * 30),
        (ShapeParams("semi_sphere", {"r": 0.06, "r_in": 0.06 / 1.15}), 11, 30),
    ],
    ids=lambda x: x.kind if isinstance(x, ShapeParams) else str(x),
)
def test_counts_follow_the_density(shape, n_train, n_test):
    assert len(grasp_families(shape, *TRAIN_DENSITY)) == n_train
    assert len(grasp_families(shape, *TEST_DENSITY)) == n_test


@pytest.mark.parametrize("shape", _shapes(1, seed=3), ids=lambda s: s.kind)
def test_no_duplicate_grasps_even_up_to_twin(shape):
    """0 and 2*pi are not both sampled, and a pi rotation that only yields the twin is not sampled."""
    g = grasp_families(shape, *TEST_DENSITY)
    P = g.poses
    dt = np.linalg.norm(P[:, None, :3, 3] - P[None, :, :3, 3], axis=-1)
    ang = geodesic_angle(P[:, None, :3, :3], P[None, :, :3, :3])
    ang_twin = geodesic_angle(P[:, None, :3, :3], (P @ TWIN_FLIP)[None, :, :3, :3])
    same = (dt < 1e-6) & ((ang < 1e-6) | (ang_twin < 1e-6))
    np.fill_diagonal(same, False)
    assert not same.any()


def test_top_down_cuboid_grasp_points_down():
    """Gripper convention: a top-face grasp of an upright cuboid approaches along world -z."""
    shape = ShapeParams("cuboid", {"x": 0.06, "y": 0.06, "z": 0.06})
    g = grasp_families(shape, 1, 1)
    top = g.family == g.family_names.index("face+z_closex")
    assert np.allclose(g.poses[top, :3, 0], [0, 0, -1])
    assert np.allclose(g.poses[top, :3, 2], [1, 0, 0])
    assert np.allclose(g.poses[top, :3, 3], [0, 0, 0.01])  # 2 cm below the top face


def test_thin_shapes_keep_fingertips_inside_the_object():
    """Rings and thin sticks: grasps are raised so the Panda fingertips do not pass the far side."""
    from kgn_viz.gripper import FINGER_TIP_X

    ring = ShapeParams("ring", {"r_in": 0.03, "r_out": 0.0345, "h": 0.008})
    g = grasp_families(ring, 1, 8)
    tips = g.poses[:, :3, 3] + FINGER_TIP_X * g.poses[:, :3, 0]
    assert np.all(np.abs(tips[:, 2]) <= 0.004 + 1e-9)
    stick = ShapeParams("stick", {"r": 0.005, "h": 0.08})
    g = grasp_families(stick, 3, 8)
    tips = g.poses[:, :3, 3] + FINGER_TIP_X * g.poses[:, :3, 0]
    assert np.all(np.hypot(tips[:, 0], tips[:, 1]) <= 0.005)


def test_frames_helper_and_bad_density():
    T = frames(np.array([[0, 0, -1.0]]), np.array([[1.0, 0, 0]]), np.zeros((1, 3)))
    assert np.allclose(T[0, :3, 1], [0, 1, 0]) or np.allclose(T[0, :3, 1], np.cross([1, 0, 0], [0, 0, -1]))
    with pytest.raises(ValueError, match="density"):
        grasp_families(ShapeParams("sphere", {"r": 0.03}), 0, 5)
