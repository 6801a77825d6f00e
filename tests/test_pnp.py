"""The `pnp` baseline: recovery of a known T_cam_ecm within the noise's Cramer-Rao tolerance."""

import dataclasses

import numpy as np
import pytest
from synthetic import synthetic_recording

from baselines.pnp import PnPMethod, solve_pnp
from handeye_opt import Keypoint, solve
from handeye_opt.errors import (
    DegenerateMotionError,
    MissingStreamError,
    ParameterError,
    SolverError,
    ValidationError,
)
from handeye_opt.geometry import inverse, se3_log, skew, transform_points

CHI2_6_P9999 = 27.86  # 99.99 % quantile of chi-square with 6 degrees of freedom


def crb_covariance(rec, sigma_px):
    """Inverse Fisher information of the inlier detections at the truth, Pose3 tangent [omega, v]."""
    T = rec.truth.T_cam_ecm[0]
    info = np.zeros((6, 6))
    for name, kp in rec.keypoints.items():
        ok = kp.detected & (kp.confidence >= 0.5)
        p_ecm = rec.points_ecm(name)[ok]
        _, J_uv = rec.camera.project_with_jacobian(transform_points(T, p_ecm))
        R = T[:3, :3]
        J_pose = np.concatenate([-R @ skew(p_ecm), np.broadcast_to(R, (len(p_ecm), 3, 3))], axis=2)
        J = J_uv @ J_pose * (np.sqrt(kp.confidence[ok]) / sigma_px)[:, None, None]
        info += np.einsum("mki,mkj->ij", J, J)
    return np.linalg.inv(info)


def error_twist(T_est, T_true):
    return se3_log(inverse(T_true) @ T_est)


def test_exact_on_noise_free_detections():
    rec = synthetic_recording(200, seed=1, sigma_px=0.0)
    est = solve(rec, "pnp")
    assert np.abs(error_twist(est.T_cam_ecm[0], rec.truth.T_cam_ecm[0])).max() < 1e-9


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_known_transform_within_crb_tolerance(seed):
    sigma = 2.5
    rec = synthetic_recording(400, seed=10 + seed, sigma_px=sigma, outlier_rate=0.05, miss_rate=0.1)
    est = PnPMethod().solve(rec, sigma_px=sigma)
    e = error_twist(est.T_cam_ecm[0], rec.truth.T_cam_ecm[0])
    crb = crb_covariance(rec, sigma)
    # the estimator is efficient (limits.md: robust LM reaches the bound within 1 %), so the error's
    # Mahalanobis distance under the bound is chi-square(6) distributed
    assert e @ np.linalg.solve(crb, e) < CHI2_6_P9999
    # its reported covariance is the bound up to the robust weights (inlier weights are ~1)
    ratio = np.trace(est.covariance[0] @ np.linalg.inv(crb)) / 6
    assert 0.8 < ratio < 1.3
    assert est.diagnostics["inliers"] >= 0.9 * est.diagnostics["detections"]


def test_outliers_do_not_bias_the_estimate():
    rec = synthetic_recording(400, seed=20, outlier_rate=0.2, miss_rate=0.1)
    plain = PnPMethod().solve(rec, robust="linear")
    robust = PnPMethod().solve(rec)
    crb = crb_covariance(rec, 2.5)
    e_rob = error_twist(robust.T_cam_ecm[0], rec.truth.T_cam_ecm[0])
    e_lin = error_twist(plain.T_cam_ecm[0], rec.truth.T_cam_ecm[0])
    assert e_rob @ np.linalg.solve(crb, e_rob) < CHI2_6_P9999
    assert e_lin @ np.linalg.solve(crb, e_lin) > 10 * (e_rob @ np.linalg.solve(crb, e_rob))


def test_estimate_shape_and_diagnostics():
    rec = synthetic_recording(100, seed=2)
    est = solve(rec, "pnp", frames=50)
    assert est.T_cam_ecm.shape == (100, 4, 4) and np.ptp(est.T_cam_ecm, axis=0).max() == 0
    assert not est.online and est.params["frames"] == 50
    assert est.latency_s.sum() == pytest.approx(est.diagnostics["solve_s"])


def test_degenerate_and_bad_input():
    rec = synthetic_recording(100, seed=3)
    with pytest.raises(DegenerateMotionError, match="at least 6 detections"):
        solve_pnp(np.zeros((5, 3)), np.zeros((5, 2)), np.ones(5), rec.camera)
    with pytest.raises(DegenerateMotionError, match="barely move"):
        solve_pnp(np.ones((50, 3)), np.ones((50, 2)), np.ones(50), rec.camera)
    with pytest.raises(ValidationError, match="must be finite"):
        solve_pnp(np.full((10, 3), np.nan), np.zeros((10, 2)), np.ones(10), rec.camera)
    points = rec.points_ecm("psm1_tip")[:60]
    normalised = rec.keypoints["psm1_tip"].pixels[:60] / np.array(rec.camera.image_size)
    seen = np.isfinite(normalised).all(axis=1)
    with pytest.raises(SolverError, match="OpenCV could not solve .*in pixels of the camera's image"):
        solve_pnp(points[seen], normalised[seen], np.ones(int(seen.sum())), rec.camera)
    with pytest.raises(ParameterError, match="unknown parameter 'windw'"):
        solve(rec, "pnp", windw=3)
    with pytest.raises(ParameterError, match="choose one of"):
        solve(rec, "pnp", robust="tukey")
    with pytest.raises(MissingStreamError, match="needs stream 'keypoints'"):
        solve(dataclasses.replace(rec, keypoints={}), "pnp")
    # every detection below the confidence threshold leaves nothing to solve with
    low = {n: Keypoint(kp.pixels, kp.confidence * 0.1, kp.psm, kp.offset) for n, kp in rec.keypoints.items()}
    with pytest.raises(DegenerateMotionError, match="lower min_confidence"):
        solve(dataclasses.replace(rec, keypoints=low), "pnp")
