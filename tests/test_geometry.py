"""SE(3)/SO(3) helpers: exactness, agreement with scipy/GTSAM conventions, and validation errors."""

import gtsam
import numpy as np
import pytest

from handeye_opt import geometry as g
from handeye_opt.errors import ValidationError


@pytest.fixture()
def rng():
    return np.random.default_rng(7)


def random_T(rng, n):
    return g.se3_exp(rng.normal(0, 1.0, (n, 6)))


def test_inverse_and_compose(rng):
    T = random_T(rng, 50)
    assert np.allclose(g.compose(T, g.inverse(T)), np.eye(4), atol=1e-12)
    assert np.allclose(g.inverse(T), np.linalg.inv(T), atol=1e-12)
    A, B, C = random_T(rng, 3)
    assert np.allclose(g.compose(A, B, C), A @ B @ C, atol=1e-15)


def test_transform_points_broadcasts(rng):
    T = random_T(rng, 10)
    p = rng.normal(size=3)
    out = g.transform_points(T, p)
    assert out.shape == (10, 3)
    assert np.allclose(out, (T @ np.append(p, 1.0))[:, :3])


@pytest.mark.parametrize("scale", [1e-10, 1e-4, 1.0, 3.0])
def test_exp_log_round_trip_and_gtsam_order(rng, scale):
    xi = rng.normal(0, 1, (20, 6))
    xi[:, :3] *= scale / np.maximum(np.linalg.norm(xi[:, :3], axis=1, keepdims=True), 1e-300)
    T = g.se3_exp(xi)
    assert np.allclose(g.se3_log(T), xi, atol=1e-9)
    for k in range(3):
        assert np.allclose(T[k], gtsam.Pose3.Expmap(xi[k]).matrix(), atol=1e-12)


def test_so3_log_near_pi():
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    R = g.so3_exp(axis * (np.pi - 1e-9))
    assert np.isclose(g.rotation_angle(R), np.pi - 1e-9, atol=1e-8)


def test_errors(rng):
    T = random_T(rng, 5)
    dR = g.make_transform(g.so3_exp(np.array([0.0, 0.0, 0.01])), [0.003, 0.0, 0.004])
    T2 = T @ dR
    assert np.allclose(g.rotation_error(T, T2), 0.01)
    assert np.allclose(g.translation_error(T, T @ g.make_transform(np.eye(3), [0.003, 0.0, 0.004])), 0.005)


def test_project_to_so3(rng):
    R = g.so3_exp(rng.normal(size=(10, 3)))
    noisy = R + rng.normal(0, 1e-4, R.shape)
    P = g.project_to_so3(noisy)
    assert np.allclose(np.swapaxes(P, 1, 2) @ P, np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(P), 1.0)
    assert np.abs(P - R).max() < 1e-3
    # a reflection is projected to the nearest proper rotation
    assert np.isclose(np.linalg.det(g.project_to_so3(np.diag([1.0, 1.0, -1.0]))), 1.0)


def test_rot6d_round_trip_and_columns(rng):
    R = g.so3_exp(rng.normal(size=(10, 3)))
    d6 = g.rot6d_from_matrix(R)
    assert np.allclose(d6[:, :3], R[:, :, 0]) and np.allclose(d6[:, 3:], R[:, :, 1])
    assert np.allclose(g.matrix_from_rot6d(d6), R, atol=1e-12)
    assert np.allclose(g.matrix_from_rot6d(d6 * 3.0 + np.r_[0, 0, 0, d6[0, :3]] * 0), R, atol=1e-12)
    with pytest.raises(ValidationError, match="parallel"):
        g.matrix_from_rot6d(np.array([1.0, 0, 0, 2.0, 0, 0]))


def test_interpolation(rng):
    T0 = g.make_transform(np.eye(3), [0.0, 0.0, 0.0])
    T1 = g.make_transform(g.so3_exp([0.0, 0.0, 0.4]), [1.0, 2.0, 3.0])
    out = g.interpolate_poses([0.0, 2.0], np.stack([T0, T1]), [0.0, 0.5, 2.0])
    assert np.allclose(out[0], T0) and np.allclose(out[2], T1)
    assert np.allclose(g.so3_log(out[1, :3, :3]), [0, 0, 0.1])
    assert np.allclose(out[1, :3, 3], [0.25, 0.5, 0.75])
    with pytest.raises(ValidationError, match="outside the stream"):
        g.interpolate_poses([0.0, 2.0], np.stack([T0, T1]), [2.5])
    with pytest.raises(ValidationError, match="not strictly increasing at index 1"):
        g.interpolate_poses([0.0, 0.0], np.stack([T0, T1]), [0.0])


def test_check_transforms_messages(rng):
    T = random_T(rng, 4)
    assert g.check_transforms(T, "x").shape == (4, 4, 4)
    with pytest.raises(ValidationError, match=r"x: shape \(4, 3, 4\)"):
        g.check_transforms(T[:, :3], "x")
    bad = T.copy()
    bad[2, 0, 0] = np.nan
    with pytest.raises(ValidationError, match="x at frame 2: contains NaN"):
        g.check_transforms(bad, "x")
    bad = T.copy()
    bad[3, :3, :3] *= 1.001
    with pytest.raises(ValidationError, match="x at frame 3: rotation is not orthonormal"):
        g.check_transforms(bad, "x")
    bad = T.copy()
    bad[1, :3, :3] = -bad[1, :3, :3]
    with pytest.raises(ValidationError, match="frame 1.*det = -1"):
        g.check_transforms(bad, "x")
    bad = T.copy()
    bad[0, 3, 0] = 0.5
    with pytest.raises(ValidationError, match="bottom row"):
        g.check_transforms(bad, "x")


def test_check_pose_decides_and_words_as_check_transforms(rng):
    # the live path's scalar check: perturbations either side of the tolerance (1e-6), in each part
    for T in random_T(rng, 30):
        for row, col, size in [(0, 0, 3e-7), (1, 2, 3e-6), (3, 1, 2e-6), (3, 3, 5e-7), (2, 0, 0.5), (0, 3, 1.0)]:
            perturbed = T.copy()
            perturbed[row, col] += size
            try:
                g.check_transforms(perturbed, "x", single=True)
                expected = None
            except ValidationError as exc:
                expected = str(exc)
            try:
                g.check_pose(perturbed, "x")
                got = None
            except ValidationError as exc:
                got = str(exc)
            assert (got is None) == (expected is None), (row, col, size)
            if got is not None:  # the same words; the measured |R^T R - I| and det agree to rounding
                assert got.split("(")[0] == expected.split("(")[0]


def test_point_jacobian_matches_finite_differences() -> None:
    # central differences of T Exp(xi) p at h = 1e-6: truncation ~h^2 |p| ~1e-13, rounding ~1e-10
    rng = np.random.default_rng(7)
    T = g.se3_exp(rng.normal(size=6))
    p = rng.normal(size=3)
    J = g.point_jacobian(T[:3, :3], p)
    h = 1e-6
    numeric = np.stack(
        [
            (g.transform_points(T @ g.se3_exp(h * e), p) - g.transform_points(T @ g.se3_exp(-h * e), p)) / (2 * h)
            for e in np.eye(6)
        ],
        axis=1,
    )
    np.testing.assert_allclose(J, numeric, atol=1e-8)
    # broadcasting: a batch of rotations against a batch of points
    Rs, ps = np.stack([T[:3, :3]] * 4), rng.normal(size=(4, 3))
    np.testing.assert_allclose(g.point_jacobian(Rs, ps)[2], g.point_jacobian(T[:3, :3], ps[2]))
