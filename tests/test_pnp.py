"""PnP registry and batch solve: noise-free recovery, documented weaknesses, invalid rows."""

from __future__ import annotations

import numpy as np
import pytest

from kgn_viz.decode import pnp
from kgn_viz.conventions import DEFAULT_K, geodesic_angle, make_pose, pixels_to_points, quat_wxyz_to_matrix, twin
from kgn_viz.keypoints import KEYPOINT_TYPES, keypoints_3d, project_keypoints

T_TOL = 1e-4  # metres
R_TOL = 0.05  # degrees
N_POSES = 200

PAIRS = [(kt, s) for kt in KEYPOINT_TYPES for s in pnp.SOLVERS if pnp.solver_support(kt)[s] is None]


def random_poses(rng, n, K=DEFAULT_K, size=(640, 480)):
    """Uniform rotations; centers anywhere in the view (80/60 px margin), 0.5-1 m away."""
    R = quat_wxyz_to_matrix(rng.normal(size=(n, 4)))
    dist = rng.uniform(0.5, 1.0, n)
    uv = rng.uniform([80, 60], [size[0] - 80, size[1] - 60], size=(n, 2))
    ray = pixels_to_points(uv, 1.0, K)
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    return make_pose(R, ray * dist[:, None])


def errors(res, poses):
    t = np.linalg.norm(res.poses[:, :3, 3] - poses[:, :3, 3], axis=1)
    r = np.degrees(geodesic_angle(res.poses[:, :3, :3], poses[:, :3, :3]))
    bad = ~res.valid
    t[bad], r[bad] = np.inf, np.inf
    return t, r


def test_registry_lists_the_expected_pairs():
    assert pnp.SOLVERS == ("ITERATIVE", "EPNP", "P3P", "AP3P", "IPPE", "IPPE_SQUARE", "SQPNP")
    usable = {kt: {s for s, why in pnp.solver_support(kt).items() if why is None} for kt in KEYPOINT_TYPES}
    assert usable["box"] == set(pnp.SOLVERS)
    assert usable["tail"] == set(pnp.SOLVERS) - {"IPPE_SQUARE"}
    assert usable["tetra"] == {"EPNP", "P3P", "AP3P", "SQPNP"}
    reasons = pnp.solver_support("tetra")
    assert "coplanar" in reasons["IPPE"] and "6" in reasons["ITERATIVE"]
    assert "square" in pnp.solver_support("tail")["IPPE_SQUARE"]


@pytest.mark.parametrize(
    "kt,solver", [(kt, s) for kt in KEYPOINT_TYPES for s in pnp.SOLVERS if (kt, s) not in PAIRS]
)
def test_invalid_pairs_raise_naming_both(kt, solver):
    with pytest.raises(pnp.SolverError) as e:
        pnp.check_solver(kt, solver)
    assert kt in str(e.value) and solver in str(e.value)
    with pytest.raises(pnp.SolverError):
        pnp.solve_batch(np.zeros((1, 4, 2)), DEFAULT_K, kt, solver)


def test_unknown_names_raise():
    with pytest.raises(pnp.SolverError, match="NOPE"):
        pnp.check_solver("box", "NOPE")
    with pytest.raises(pnp.SolverError, match="cube"):
        pnp.check_solver("cube", "IPPE")
    with pytest.raises(pnp.SolverError, match="cube"):
        pnp.solver_support("cube")
    assert issubclass(pnp.SolverError, ValueError)


def test_opencv_really_rejects_what_the_registry_refuses():
    # The registry's reasons are OpenCV facts, not guesses: ITERATIVE on 4 non-coplanar
    # points raises inside OpenCV.
    import cv2

    obj = keypoints_3d("tetra")
    img = project_keypoints(random_poses(np.random.default_rng(1), 1), DEFAULT_K, "tetra")[0]
    with pytest.raises(cv2.error):
        cv2.solvePnP(obj, img, DEFAULT_K, np.zeros(5), flags=cv2.SOLVEPNP_ITERATIVE)


@pytest.mark.parametrize("kt,solver", [p for p in PAIRS if p[1] not in pnp.KNOWN_WEAKNESSES])
def test_exact_solvers_recover_noise_free_poses(kt, solver):
    rng = np.random.default_rng(0)
    poses = random_poses(rng, N_POSES)
    res = pnp.solve_batch(project_keypoints(poses, DEFAULT_K, kt), DEFAULT_K, kt, solver)
    t, r = errors(res, poses)
    assert res.valid.all()
    assert t.max() < T_TOL, f"{solver}/{kt}: worst translation error {t.max():.2e} m"
    assert r.max() < R_TOL, f"{solver}/{kt}: worst rotation error {r.max():.2e} deg"
    assert np.nanmax(res.reproj_errors) < 1e-3
    assert np.allclose(res.poses[:, 3], [0, 0, 0, 1])
    assert np.allclose(np.linalg.det(res.poses[:, :3, :3]), 1.0)


@pytest.mark.parametrize("kt,solver", [p for p in PAIRS if p[1] in pnp.KNOWN_WEAKNESSES])
def test_weak_solvers_stay_within_documented_bounds(kt, solver):
    bounds = pnp.KNOWN_WEAKNESSES[solver]
    rng = np.random.default_rng(0)
    poses = random_poses(rng, N_POSES)
    res = pnp.solve_batch(project_keypoints(poses, DEFAULT_K, kt), DEFAULT_K, kt, solver)
    t, r = errors(res, poses)
    exact = (t < T_TOL) & (r < R_TOL)
    assert np.median(t) < bounds["median"], f"{solver}/{kt}: median {np.median(t):.3g} m"
    assert np.percentile(t, 90) < bounds["p90"], f"{solver}/{kt}: p90 {np.percentile(t, 90):.3g} m"
    assert exact.mean() >= bounds["frac_exact"], f"{solver}/{kt}: {exact.mean():.2f} exact"
    # Whatever it returns is a proper rigid pose in front of the camera, or marked invalid.
    ok = res.valid
    assert np.all(res.poses[ok, 2, 3] > 0)
    assert np.allclose(np.linalg.det(res.poses[ok, :3, :3]), 1.0)
    assert np.all(np.isnan(res.poses[~ok]))


def test_ippe_square_maps_our_box_order():
    # Same poses through IPPE and IPPE_SQUARE (which solves in OpenCV's square frame and
    # composes back): identical answers, not a twin or a mirrored pose.
    rng = np.random.default_rng(3)
    poses = random_poses(rng, 50)
    kp = project_keypoints(poses, DEFAULT_K, "box")
    a = pnp.solve_batch(kp, DEFAULT_K, "box", "IPPE_SQUARE")
    b = pnp.solve_batch(kp, DEFAULT_K, "box", "IPPE")
    assert np.allclose(a.poses, poses, atol=1e-8)
    assert np.allclose(a.poses, b.poses, atol=1e-8)
    assert not np.allclose(a.poses, twin(poses), atol=1e-3)


def test_bad_rows_never_sink_the_batch():
    rng = np.random.default_rng(5)
    poses = random_poses(rng, 6)
    kp = project_keypoints(poses, DEFAULT_K, "box")
    kp[1, 2, 0] = np.nan
    kp[3] = np.inf
    kp[4] = 0.0  # all four keypoints on one pixel: degenerate
    for solver in [s for s in pnp.SOLVERS if pnp.solver_support("box")[s] is None]:
        res = pnp.solve_batch(kp, DEFAULT_K, "box", solver)
        assert res.poses.shape == (6, 4, 4) and res.reproj_errors.shape == (6,)
        assert res.valid.dtype == bool
        assert not res.valid[1] and not res.valid[3]
        assert np.all(np.isnan(res.poses[~res.valid])) and np.all(np.isnan(res.reproj_errors[~res.valid]))
        assert np.all(res.poses[res.valid, 2, 3] > 0)
        if solver not in pnp.KNOWN_WEAKNESSES:
            assert res.valid[[0, 2, 5]].all()
            assert np.allclose(res.poses[[0, 2, 5]], poses[[0, 2, 5]], atol=1e-6)


def test_behind_the_camera_failures_and_exceptions_are_invalid(monkeypatch):
    # Wrap the real OpenCV call to inject the outcomes solve_batch must filter per row:
    # a solution behind the camera (z <= 0), a reported failure, an exception, a NaN result.
    import cv2

    real = cv2.solvePnP
    calls = {"n": 0}

    def fake(obj, img, K, dist, flags):
        i = calls["n"]
        calls["n"] += 1
        ok, r, t = real(obj, img, K, dist, flags=flags)
        if i == 1:
            return ok, r, -t
        if i == 2:
            return False, r, t
        if i == 3:
            raise cv2.error("injected")
        if i == 4:
            return ok, r * np.nan, t
        return ok, r, t

    monkeypatch.setattr(cv2, "solvePnP", fake)
    rng = np.random.default_rng(6)
    poses = random_poses(rng, 6)
    res = pnp.solve_batch(project_keypoints(poses, DEFAULT_K, "tail"), DEFAULT_K, "tail", "P3P")
    assert res.valid.tolist() == [True, False, False, False, False, True]
    assert np.allclose(res.poses[[0, 5]], poses[[0, 5]], atol=1e-8)
    assert np.all(np.isnan(res.poses[1:5])) and np.all(np.isnan(res.reproj_errors[1:5]))


def test_reprojection_error_is_mean_pixel_distance():
    rng = np.random.default_rng(7)
    poses = random_poses(rng, 30)
    kp = project_keypoints(poses, DEFAULT_K, "box")
    shift = np.zeros_like(kp)
    shift[:, 0, 0] = 4.0  # move one keypoint 4 px: the ground-truth pose's mean error is 1 px
    assert np.allclose(pnp.reprojection_errors(poses, kp + shift, DEFAULT_K, "box"), 1.0)
    # With noisy keypoints PnP fits the pixels about as well as the true pose does or better
    # (IPPE minimises a homography error, not exactly this mean distance, so not row-wise).
    noisy = kp + rng.normal(scale=1.0, size=kp.shape)
    res = pnp.solve_batch(noisy, DEFAULT_K, "box", "IPPE")
    truth = pnp.reprojection_errors(poses, noisy, DEFAULT_K, "box")
    assert res.valid.all()
    assert res.reproj_errors.mean() <= truth.mean()
    assert np.all(res.reproj_errors <= 1.5 * truth)
    t, _ = errors(res, poses)
    assert np.median(t) < 0.02  # 1 px noise at 0.5-1 m: centimetre-level


def test_empty_batch_and_bad_shapes():
    res = pnp.solve_batch(np.zeros((0, 4, 2)), DEFAULT_K, "box", "IPPE")
    assert res.poses.shape == (0, 4, 4) and res.valid.shape == (0,) and len(res) == 0
    with pytest.raises(ValueError, match=r"\(N, 4, 2\)"):
        pnp.solve_batch(np.zeros((3, 3, 2)), DEFAULT_K, "box", "IPPE")
    with pytest.raises(ValueError, match="3 x 3"):
        pnp.solve_batch(np.zeros((1, 4, 2)), np.eye(4), "box", "IPPE")
