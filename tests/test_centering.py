"""Centring (kgn_viz.decode.centering): a narrow grasp beside a lying stick's axis moves onto it; wide grasps and
grasps with nothing between their fingers stay."""

import numpy as np

from kgn_viz.conventions import make_pose
from kgn_viz.decode.centering import center_on_points
from kgn_viz.decode.pipeline import decode, encoded_labels
from kgn_viz.synth.scene import generate_scene
from kgn_viz.types import DecodeParams

# Top-down in a z-up frame: approach -z, closing axis x, gripper-plane normal y.
R_DOWN = np.stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]], 1)


def _stick_points(x_axis: float, r: float = 0.008, top: float = 0.016) -> np.ndarray:
    """The visible top half of a stick lying along y at x = x_axis (a grid of points on its upper surface)."""
    a = np.linspace(-np.pi / 2, np.pi / 2, 21)
    y = np.linspace(-0.05, 0.05, 41)
    A, Y = np.meshgrid(a, y)
    return np.stack([x_axis + r * np.sin(A), Y, top - r + r * np.cos(A)], -1).reshape(-1, 3).astype(np.float32)


def test_a_narrow_grasp_moves_onto_the_stick_and_others_stay():
    pts = _stick_points(0.004)  # the stick's axis 4 mm along the closing axis from the grasp
    narrow = make_pose(R_DOWN, [0.0, 0.0, 0.01])
    far = make_pose(R_DOWN, [0.3, 0.0, 0.01])  # nothing between its fingers
    poses, moved = center_on_points(np.stack([narrow, narrow, far]), np.array([0.026, 0.06, 0.026]), pts, 0.03)
    assert moved.tolist() == [True, False, False]
    assert abs(poses[0, 0, 3] - 0.004) < 5e-4 and np.allclose(poses[0, 1:3, 3], narrow[1:3, 3])
    assert np.allclose(poses[1], narrow) and np.allclose(poses[2], far)  # too wide; no points


def test_decode_counts_centred_grasps():
    _, frames = generate_scene(seed=4, index=0, mode="single", density=(5, 11), n_views=1)
    f = frames[0]
    base = DecodeParams(depth_refine="surface", max_reproj=0)
    g = decode(encoded_labels(f), f, base.with_(center_narrow=0.04))
    assert "centred" in g.counts and "centred" not in decode(encoded_labels(f), f, base).counts


def test_square_turns_a_skewed_grasp_square_across_the_stick_and_leaves_a_round_object():
    """A top-down grasp whose closing axis is 8 deg off perpendicular to a lying stick turns to exactly
    perpendicular (the stick runs along y: the closing axis becomes x); a sphere's points do not turn it."""
    from kgn_viz.decode.centering import square_on_points

    a = np.deg2rad(8.0)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    skewed = make_pose(Rz @ R_DOWN, [0.0, 0.0, 0.01])
    poses, turned = square_on_points(skewed[None], np.array([0.026]), _stick_points(0.0), 0.03, 20.0)
    assert turned[0] and abs(abs(poses[0, :3, 2] @ [0, 1, 0])) < 0.02  # closing axis now across the stick
    assert np.allclose(poses[0, :3, 0], skewed[:3, 0]) and np.allclose(poses[0, :3, 3], skewed[:3, 3])
    assert np.allclose(poses[0, :3, :3].T @ poses[0, :3, :3], np.eye(3), atol=1e-9)
    small, _ = square_on_points(skewed[None], np.array([0.026]), _stick_points(0.0), 0.03, 5.0)
    assert np.allclose(small, skewed)  # a turn over the limit is not made
    u, v = np.meshgrid(np.linspace(0, np.pi / 2, 15), np.linspace(0, 2 * np.pi, 40))
    ball = np.stack([0.012 * np.sin(u) * np.cos(v), 0.012 * np.sin(u) * np.sin(v), 0.012 * np.cos(u)], -1).reshape(-1, 3)
    round_, t2 = square_on_points(skewed[None], np.array([0.026]), ball.astype(np.float32), 0.03, 20.0)
    assert not t2[0] and np.allclose(round_, skewed)


def test_grasps_with_no_point_between_their_pads_stay_when_points_lie_elsewhere():
    """Centring reads only the points between some grasp's pads (speed): grasps none of whose pads hold a point
    stay put, whether the points lie beside them or nowhere near."""
    from kgn_viz.decode.centering import center_narrow, square_on_points

    far = make_pose(R_DOWN, [0.3, 0.0, 0.01])
    pts = _stick_points(0.0)  # 30 cm from the grasps
    for fn in (lambda p: center_on_points(p, np.array([0.026, 0.02]), pts, 0.03),
               lambda p: square_on_points(p, np.array([0.026, 0.02]), pts, 0.03, 20.0),
               lambda p: center_narrow(p, np.array([0.026, 0.02]), pts, 0.03, 20.0)):
        poses, moved = fn(np.stack([far, far]))
        assert not moved.any() and np.allclose(poses, far)


def test_squaring_reads_the_points_it_is_given_and_centring_keeps_the_fine_grid():
    """center_narrow's ``square_points`` (DecodeParams.square_grid = "surface"): the turn follows the stick in those
    points, and the centring still reads the fine grid. Here the fine grid holds a stick along y 4 mm off the grasp's
    axis and the squaring points a stick skewed 8 deg: the grasp turns by 8 deg and moves onto the fine grid's stick."""
    from kgn_viz.decode.centering import center_narrow

    a = np.deg2rad(8.0)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    grasp = make_pose(R_DOWN, [0.0, 0.0, 0.01])
    fine = _stick_points(0.004)
    skew = (_stick_points(0.0) @ Rz.T).astype(np.float32)  # a stick along Rz's y
    own, _ = center_narrow(grasp[None], np.array([0.026]), fine, 0.03, 20.0)
    assert np.allclose(own[0, :3, :3], grasp[:3, :3])  # square across the fine grid's stick already: no turn
    read, moved = center_narrow(grasp[None], np.array([0.026]), fine, 0.03, 20.0, square_points=skew)
    assert moved[0] and abs(read[0, :3, 2] @ (Rz @ [0, 1, 0])) < 0.02  # now square across the skewed stick
    assert abs(read[0, :3, 3] @ [1, 0, 0] - 0.004) < 2e-3  # and centred on the fine grid's stick


def test_square_grid_is_checked_and_the_surface_grid_changes_only_what_squaring_reads():
    import pytest

    from kgn_viz.types import DEFAULT_DECODE, ParamError

    with pytest.raises(ParamError, match="square grid must be one of fine, surface"):
        DecodeParams(square_grid="coarse")
    _, frames = generate_scene(seed=4, index=0, mode="single", density=(5, 11), n_views=1)
    f = frames[0]
    raw = encoded_labels(f)
    no_square = DEFAULT_DECODE.with_(square_narrow=0.0)
    # without squaring the grid it would read makes no difference
    assert np.array_equal(decode(raw, f, no_square).poses, decode(raw, f, no_square.with_(square_grid="surface")).poses)
    g = decode(raw, f, DEFAULT_DECODE.with_(square_grid="surface"))
    assert len(g) > 0 and "centred" in g.counts
