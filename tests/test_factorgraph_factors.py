"""Factors of the hand-eye graph: projection, Jacobians against finite differences, priors, failure modes."""

from __future__ import annotations

import gtsam
import numpy as np
from factorgraph_synthetic import DVRK_HD

from handeye_opt.factorgraph.factors import (
    CallbackCounters,
    LeanCamera,
    axis_prior,
    constant_velocity_factor,
    detection_model,
    linearised_constant_velocity_factor,
    linearised_factor,
    reprojection_factor,
)
from handeye_opt.factorgraph.motion_model import pose_key, velocity_key
from handeye_opt.factorgraph.prequential import residuals, weighted_rows
from handeye_opt.factorgraph.time_offset import OFFSET_KEY

RNG = np.random.default_rng(7)
CORRECTION = gtsam.symbol("b", 0)
UNIT2 = gtsam.noiseModel.Unit.Create(2)


def numerical_jacobians(factor: gtsam.NonlinearFactor, values: gtsam.Values, h: float = 1e-6) -> list[np.ndarray]:
    """Central differences of the unwhitened error through each variable's ``retract`` (GTSAM's tangent)."""
    zero = values.zeroVectors()
    out = []
    for key in factor.keys():
        cols = []
        for i in range(zero.at(key).size):
            delta = np.zeros(zero.at(key).size)
            delta[i] = h
            errors = []
            for sign in (1.0, -1.0):
                step = gtsam.VectorValues()
                step.insert(key, sign * delta)
                errors.append(factor.unwhitenedError(values.retract(step)))
            cols.append((errors[0] - errors[1]) / (2 * h))
        out.append(np.stack(cols, axis=1))
    return out


def analytic_jacobians(factor: gtsam.NonlinearFactor, values: gtsam.Values) -> list[np.ndarray]:
    """The callback's Jacobians: the linearised blocks (the factor must have a unit noise model)."""
    A, _ = factor.linearize(values).jacobian()
    dims = [values.zeroVectors().at(k).size for k in factor.keys()]
    return np.split(A, np.cumsum(dims)[:-1], axis=1)


def random_pose(scale: float = 0.1) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3.Expmap(RNG.normal(size=3) * scale), RNG.normal(size=3) * 0.01)


def test_lean_camera_matches_camera_projection() -> None:
    # the same OpenCV model evaluated with scalars: agreement to rounding (1e-9 px; 1e-9 relative)
    lean = LeanCamera.from_camera(DVRK_HD)
    points = np.column_stack([RNG.uniform(-0.05, 0.05, (50, 2)), RNG.uniform(0.06, 0.2, 50)])
    pixels, J = DVRK_HD.project_with_jacobian(points)
    for p, px, jac in zip(points, pixels, J, strict=False):
        u, v, j = lean.project(*p)
        np.testing.assert_allclose([u, v], px, atol=1e-9)
        np.testing.assert_allclose(np.reshape(j, (2, 3)), jac, rtol=1e-9, atol=1e-6)


def test_reprojection_jacobians_match_finite_differences() -> None:
    # central differences, h = 1e-6: truncation ~h^2 |e'''| ~ 1e-5 px per unit tangent, rounding ~eps |e| / h
    # ~1e-7; the Jacobians are ~1e3-1e4 px/rad, so rtol 1e-5 with atol 1e-3 px/unit has a wide margin
    counters = CallbackCounters()
    lean = LeanCamera.from_camera(DVRK_HD)
    for _ in range(5):
        values = gtsam.Values()
        values.insert(pose_key(0), random_pose())
        values.insert(OFFSET_KEY, np.array([RNG.normal() * 0.02]))
        point = values.atPose3(pose_key(0)).transformTo(np.array([*RNG.uniform(-0.04, 0.04, 2), 0.12]))
        velocity = RNG.normal(size=3) * 0.05
        pixel = np.array([900.0, 600.0])
        values.insert(CORRECTION, RNG.normal(size=3) * 0.003)
        plain = reprojection_factor(pose_key(0), point, pixel, lean, UNIT2, counters)
        shifted = reprojection_factor(pose_key(0), point, pixel, lean, UNIT2, counters, OFFSET_KEY, velocity)
        corrected = reprojection_factor(
            pose_key(0), point, pixel, lean, UNIT2, counters, OFFSET_KEY, velocity, correction_key=CORRECTION
        )
        for factor in (plain, shifted, corrected):
            for a, n in zip(analytic_jacobians(factor, values), numerical_jacobians(factor, values), strict=False):
                np.testing.assert_allclose(a, n, rtol=1e-5, atol=1e-3)
    assert counters.exceptions == 0


def test_linearised_factor_is_gtsams_linearisation_of_the_robust_factors() -> None:
    # a frame's detections (one an outlier, one behind the camera) as one linear factor: its Hessian and
    # gradient at the linearisation point, and its error a step away, are those of GTSAM's robust
    # nonlinear factors linearised there (behind the camera: an inactive factor, left out)
    lean = LeanCamera.from_camera(DVRK_HD)
    T = random_pose()
    values = gtsam.Values()
    values.insert(pose_key(0), T)
    cam_points = np.array([[0.01, -0.02, 0.1], [-0.03, 0.01, 0.14], [0.02, 0.02, 0.09], [0.0, 0.0, -0.05]])
    points = np.array([T.transformTo(p) for p in cam_points])
    pixels = DVRK_HD.project(cam_points[:3]) + np.array([[3.0, -4.0], [-2.0, 1.0], [60.0, 80.0]])
    pixels = np.vstack([pixels, [800.0, 500.0]])
    confidence = np.array([0.9, 0.5, 0.7, 0.8])
    sigmas = 2.5 / np.sqrt(confidence)
    for robust in ("cauchy", "huber"):
        at = residuals(T.matrix(), points, pixels, sigmas, lean, with_jacobian=True, robust=robust)
        J, r, valid = weighted_rows(at)
        assert valid.tolist() == [True, True, True, False]
        linear = linearised_factor(pose_key(0), J, r, values).linearize(values)
        graph = gtsam.GaussianFactorGraph()
        for i in range(4):
            model = detection_model(2.5, confidence[i], robust)
            factor = reprojection_factor(pose_key(0), points[i], pixels[i], lean, model, CallbackCounters())
            graph.push_back(factor.linearize(values))
        A, b = linear.jacobian()
        A_ref, b_ref = graph.jacobian()
        np.testing.assert_allclose(A.T @ A, A_ref.T @ A_ref, rtol=1e-9)
        np.testing.assert_allclose(A.T @ b, A_ref.T @ b_ref, rtol=1e-9, atol=1e-12)
        step = gtsam.VectorValues()
        step.insert(pose_key(0), RNG.normal(size=6) * 1e-4)
        np.testing.assert_allclose(linear.error(step), graph.error(step), rtol=1e-9)


def test_reprojection_error_is_pixel_residual() -> None:
    # the error is the projected pixel minus the detection, exactly (same camera model)
    lean = LeanCamera.from_camera(DVRK_HD)
    T = random_pose()
    point_ecm = T.transformTo(np.array([0.01, -0.02, 0.1]))
    expected = DVRK_HD.project(np.array([[0.01, -0.02, 0.1]]))[0]
    factor = reprojection_factor(pose_key(0), point_ecm, expected + [3.0, -4.0], lean, UNIT2, CallbackCounters())
    values = gtsam.Values()
    values.insert(pose_key(0), T)
    np.testing.assert_allclose(factor.unwhitenedError(values), [-3.0, 4.0], atol=1e-9)


def test_arm_correction_shifts_the_point_in_the_ecm_frame() -> None:
    # p_ecm + b projects as the uncorrected factor of the shifted point, exactly
    lean = LeanCamera.from_camera(DVRK_HD)
    T = random_pose()
    point_ecm, b = T.transformTo(np.array([0.01, -0.02, 0.1])), np.array([0.002, -0.001, 0.003])
    pixel = np.array([800.0, 500.0])
    values = gtsam.Values()
    values.insert(pose_key(0), T)
    values.insert(CORRECTION, b)
    corrected = reprojection_factor(
        pose_key(0), point_ecm, pixel, lean, UNIT2, CallbackCounters(), correction_key=CORRECTION
    )
    shifted = reprojection_factor(pose_key(0), point_ecm + b, pixel, lean, UNIT2, CallbackCounters())
    np.testing.assert_allclose(corrected.unwhitenedError(values), shifted.unwhitenedError(values), atol=1e-9)


def test_reprojection_factor_is_inactive_on_bad_geometry_and_never_raises() -> None:
    counters = CallbackCounters()
    lean = LeanCamera.from_camera(DVRK_HD)
    values = gtsam.Values()
    values.insert(pose_key(0), gtsam.Pose3())
    values.insert(OFFSET_KEY, gtsam.Pose3())  # wrong type: reading it as a vector raises inside the callback
    cases = [
        reprojection_factor(pose_key(0), np.array([0.0, 0.0, -0.1]), np.zeros(2), lean, UNIT2, counters),
        reprojection_factor(pose_key(0), np.full(3, np.nan), np.zeros(2), lean, UNIT2, counters),
        reprojection_factor(
            pose_key(0), np.array([0, 0, 0.1]), np.zeros(2), lean, UNIT2, counters, OFFSET_KEY, np.ones(3)
        ),
    ]
    for factor in cases:
        A, b = factor.linearize(values).jacobian()
        assert np.all(A == 0) and np.all(b == 0)  # inactive: zero error, zero Jacobian
    assert counters.behind_camera == 2  # z <= 0 and NaN both fail the depth test
    assert counters.exceptions == 1


def test_constant_velocity_jacobians_match_finite_differences() -> None:
    # four variables (X0, V0, X1, V1); Jacobians are O(1) and O(dt); atol 1e-6 is ~100x the FD error
    counters = CallbackCounters()
    keys = (pose_key(0), velocity_key(0), pose_key(1), velocity_key(1))
    factor = constant_velocity_factor(keys, 1 / 30, np.ones(6), counters)
    values = gtsam.Values()
    values.insert(keys[0], random_pose(0.3))
    values.insert(keys[1], RNG.normal(size=6) * 0.1)
    values.insert(keys[2], random_pose(0.3))
    values.insert(keys[3], RNG.normal(size=6) * 0.1)
    whitened = [a / factor.noiseModel().sigmas()[:, None] for a in numerical_jacobians(factor, values)]
    for a, n in zip(analytic_jacobians(factor, values), whitened, strict=False):
        np.testing.assert_allclose(a, n, rtol=1e-5, atol=1e-4 * np.abs(n).max())
    assert counters.exceptions == 0


def test_linearised_constant_velocity_factor_is_gtsams_linearisation_of_the_nonlinear_one() -> None:
    # the same rows as GTSAM's linearisation of the callback factor at the same point: both whiten the same
    # arrays with the same model, so equal to rounding (a swapped or mis-scaled block is O(1) off)
    keys = (pose_key(0), velocity_key(0), pose_key(1), velocity_key(1))
    dt, density, jitter = 1 / 30, np.array([1e-4] * 3 + [1e-6] * 3), np.array([1e-8] * 3 + [1e-10] * 3)
    values = gtsam.Values()
    values.insert(keys[0], random_pose(0.3))
    values.insert(keys[1], RNG.normal(size=6) * 0.01)
    values.insert(keys[2], random_pose(0.3))
    values.insert(keys[3], RNG.normal(size=6) * 0.01)
    counters = CallbackCounters()
    nonlinear = constant_velocity_factor(keys, dt, density, counters, jitter)
    linear = linearised_constant_velocity_factor(keys, dt, density, values, jitter)
    A, b = nonlinear.linearize(values).jacobian()
    A_linear, b_linear = linear.linearize(values).jacobian()
    np.testing.assert_allclose(A_linear, A, rtol=1e-12, atol=1e-12 * np.abs(A).max())
    np.testing.assert_allclose(b_linear, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
    assert counters.exceptions == 0


def test_constant_velocity_error_is_zero_on_a_constant_velocity_path() -> None:
    dt = 0.05
    V = np.array([0.01, -0.02, 0.005, 0.001, 0.002, -0.003])
    X0 = random_pose()
    X1 = X0.compose(gtsam.Pose3.Expmap(dt * V))
    keys = (pose_key(0), velocity_key(0), pose_key(1), velocity_key(1))
    values = gtsam.Values()
    for key, value in zip(keys, (X0, V, X1, V), strict=False):
        values.insert(key, value)
    factor = constant_velocity_factor(keys, dt, np.ones(6), CallbackCounters())
    np.testing.assert_allclose(factor.unwhitenedError(values), 0.0, atol=1e-12)


def test_axis_prior_measures_the_angle_between_optical_and_scope_axes() -> None:
    # a tilt of theta about x moves the optical axis by theta; the whitened error norm is theta / sigma to
    # second order (Unit3's local coordinates differ from the angle by ~theta^2 / 6 relative: 5e-4 at 3 deg)
    sigma = np.radians(2.0)
    factor = axis_prior(pose_key(0), np.array([0.0, 0.0, 1.0]), sigma)
    for theta in (0.0, np.radians(1.0), np.radians(3.0)):
        values = gtsam.Values()
        values.insert(pose_key(0), gtsam.Pose3(gtsam.Rot3.Rx(theta), np.zeros(3)))
        assert np.isclose(np.linalg.norm(factor.whitenedError(values)), theta / sigma, rtol=1e-3, atol=1e-9)
    # a roll about the optical axis leaves it parallel: no error
    values = gtsam.Values()
    values.insert(pose_key(0), gtsam.Pose3(gtsam.Rot3.Rz(np.pi), np.zeros(3)))
    assert np.linalg.norm(factor.whitenedError(values)) < 1e-9
