"""The graph's starting pose: robust PnP from RANSAC and from the nominal rig, checked against the nominal."""

from __future__ import annotations

import math

import numpy as np
import pytest
from factorgraph_synthetic import synthetic_recording

from handeye_opt.errors import DegenerateMotionError
from handeye_opt.estimate import Estimate
from handeye_opt.factorgraph.arm_correction import zero_sum_basis
from handeye_opt.factorgraph.graph import FrameCounts, usable_detections
from handeye_opt.factorgraph.initialise import (
    kinematic_covariance,
    nominal_transform,
    pnp_initialisation,
    pose_information,
    reference_std_px,
    refine_pose,
)
from handeye_opt.factorgraph.methods import GtsamBatchMethod, GtsamWindowMethod
from handeye_opt.geometry import inverse, rotation_error, se3_log, so3_exp, transform_points
from handeye_opt.scoring import frame_errors
from handeye_opt.sim import simulate

SIGMA_PX = 2.5  # the synthetic rig's detector noise (exact kinematics)


def pooled(recording, frames: slice = slice(None), sigma_px: float = SIGMA_PX):
    """Usable detections of ``frames``, pooled: points (M, 3), pixels (M, 2), sigmas (M,)."""
    names = tuple(recording.keypoints)
    points = np.concatenate([recording.points_ecm(k)[frames] for k in names])
    pixels = np.concatenate([recording.keypoints[k].pixels[frames] for k in names])
    confidence = np.concatenate([recording.keypoints[k].confidence[frames] for k in names])
    use = usable_detections(points, pixels, confidence, 0.1, FrameCounts(), recording.camera.image_size)
    sigmas = sigma_px / np.sqrt(confidence[use])  # as graph.detection_sigmas
    return points[use], pixels[use], sigmas


@pytest.fixture(scope="module")
def recording():
    return synthetic_recording(200, seed=4)[0]


def test_the_pose_lies_within_its_covariance_of_the_truth(recording) -> None:
    points, pixels, sigmas = pooled(recording)
    nominal = nominal_transform(recording.scope_axis_ecm)
    init = pnp_initialisation(points, pixels, sigmas, recording.camera, T_nominal=nominal,
                              max_deviation_rad=math.radians(30))  # fmt: skip
    assert init is not None and init.accepted
    xi = se3_log(inverse(init.T_cam_ecm) @ recording.truth.T_cam_ecm[0])
    # Mahalanobis distance of the truth: chi2_6, 99.9 % quantile 22.5 (plus 5 % outliers re-selected away)
    assert float(xi @ np.linalg.solve(init.covariance, xi)) < 22.5
    assert init.inliers > 0.9 * len(points) * 0.95  # 5 % outliers; a few inliers beyond 4 sigma


def test_refinement_from_the_nominal_rig_reaches_the_ransac_pose(recording) -> None:
    # the nominal rig is 1.5 deg and ~5 mm off the truth (tens of px): the annealed gate still converges
    points, pixels, sigmas = pooled(recording)
    nominal = nominal_transform(recording.scope_axis_ecm)
    assert math.degrees(rotation_error(nominal, recording.truth.T_cam_ecm[0])) > 1.0
    ransac = pnp_initialisation(points, pixels, sigmas, recording.camera)
    T, mask, rms = refine_pose(points, pixels, sigmas, recording.camera, nominal)
    assert mask.sum() == ransac.inliers
    # the same LM minimum on the same inliers, to OpenCV LM's stopping rule (~1e-6); the pose std is ~1e-3
    np.testing.assert_allclose(T, ransac.T_cam_ecm, atol=1e-5)
    assert rms < 2 * SIGMA_PX


def test_a_pose_far_from_the_nominal_rig_is_refused(recording) -> None:
    points, pixels, sigmas = pooled(recording)
    turned = nominal_transform(recording.scope_axis_ecm, roll_rad=math.pi / 2)  # camera mounted 90 deg off
    init = pnp_initialisation(points, pixels, sigmas, recording.camera, T_nominal=turned,
                              max_deviation_rad=math.radians(30))  # fmt: skip
    assert init is None
    with pytest.raises(DegenerateMotionError, match="nominal rig.*nominal_roll_deg"):
        GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, nominal_roll_deg=90.0)
    # with the check off the same data give the pose
    assert GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, nominal_tolerance_deg=180.0).n_frames == 200


def test_a_flipped_solution_is_refused_and_the_window_waits() -> None:
    # the mirror of the truth about the optical axis, 180 deg from the nominal: never accepted
    recording, _ = synthetic_recording(120, seed=1)
    points, pixels, sigmas = pooled(recording)
    nominal = nominal_transform(recording.scope_axis_ecm)
    flipped = nominal.copy()
    flipped[:3, :3] = so3_exp(np.array([math.pi, 0.0, 0.0])) @ nominal[:3, :3]
    init = pnp_initialisation(points, pixels, sigmas, recording.camera, T_nominal=flipped,
                              max_deviation_rad=math.radians(30))  # fmt: skip
    assert init is None
    # nominal roll 0 is 180 deg from this rig: the window never starts and says so, naming the fix
    with pytest.raises(DegenerateMotionError, match=r"never started .*120 frames.* set nominal_roll_deg"):
        GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX, nominal_roll_deg=0.0)


def test_batch_starts_from_a_pose_the_window_would_still_wait_on() -> None:
    # 40 frames at a residual scale of 20 px: the pose's reference std exceeds the window's 10 px
    # acceptance, but the batch sees the same detections and must solve (it raised before)
    recording, _ = synthetic_recording(40, seed=2)
    points, pixels, sigmas = pooled(recording, sigma_px=20.0)
    init = pnp_initialisation(points, pixels, sigmas, recording.camera)
    assert init is not None and not init.accepted
    estimate = GtsamBatchMethod().solve(recording, sigma_px=20.0)
    errors_deg = np.degrees(rotation_error(estimate.T_cam_ecm, recording.truth.T_cam_ecm))
    # reference std of the init ~ its rotation std: a few tenths of a degree at most on 40 frames
    assert errors_deg.max() < 1.0


def test_the_kinematic_covariance_predicts_the_pose_error_of_shifted_arms() -> None:
    # noise-free pixels of the true points; the fit sees each arm's points shifted by a zero-sum constant
    # (sigma 2 mm per contrast and axis): the spread of the refitted poses is the covariance's added term
    recording, _ = synthetic_recording(40, seed=3)
    T_true = recording.truth.T_cam_ecm[0]
    names = tuple(recording.keypoints)
    points = np.concatenate([recording.points_ecm(k) for k in names])
    arm = np.repeat(np.arange(len(names)), recording.n_frames)
    pixels = recording.camera.project(transform_points(T_true, points))
    sigmas = np.full(len(points), SIGMA_PX)
    sigma_m = 2e-3
    rng = np.random.default_rng(0)
    basis = zero_sum_basis(len(names))
    errors = []
    for _ in range(300):
        shifts = (basis @ rng.normal(0.0, sigma_m, basis.shape[1])).reshape(-1, 3)
        T, _, _ = refine_pose(points + shifts[arm], pixels, sigmas, recording.camera, T_true, threshold_sigmas=1e3)
        errors.append(se3_log(inverse(T_true) @ T))
    measured = np.cov(np.array(errors).T)
    detections_only = np.linalg.inv(pose_information(T_true, points, recording.camera, sigmas))
    predicted = kinematic_covariance(T_true, points, arm, recording.camera, sigmas, sigma_m) - detections_only
    depth = float(np.median(transform_points(T_true, points)[:, 2]))
    std_measured = reference_std_px(T_true, measured, recording.camera, depth)
    std_predicted = reference_std_px(T_true, predicted, recording.camera, depth)
    # 300 samples: the std's sampling error is ~4 %; the fit is nonlinear in 2-mm shifts by a few %
    assert std_predicted == pytest.approx(std_measured, rel=0.15)
    assert std_predicted > 3 * reference_std_px(T_true, detections_only, recording.camera, depth)
    # one arm: a shift is a translation of the hand-eye, nothing to consider
    one_arm = kinematic_covariance(T_true, points, np.zeros(len(points), dtype=np.intp), recording.camera, sigmas,
                                   sigma_m)  # fmt: skip
    np.testing.assert_allclose(one_arm, detections_only, rtol=1e-9)


def test_the_window_keeps_the_nominal_rig_until_a_guess_survives_the_arms_kinematic_errors() -> None:
    # glove-suturing seed 0: before the window starts (frame ~180) PnP over the frames so far fits the
    # detections to a few px but is 100-140 px off in the reference metric, where the nominal rig is ~45;
    # a guess whose std includes the arms' relative kinematic errors (2 mm) is not output until it is good
    recording = simulate("glove-suturing", frames=200, seed=0)
    estimate = GtsamWindowMethod().solve(recording)
    start = estimate.diagnostics["init_frame"]
    assert start is not None and start > 100
    nominal = np.repeat(nominal_transform(recording.scope_axis_ecm)[None], recording.n_frames, axis=0)
    nominal_estimate = Estimate(method="nominal", T_cam_ecm=nominal, latency_s=np.zeros(recording.n_frames),
                                online=False, recording=recording.name)  # fmt: skip
    output_px = frame_errors(estimate, recording)["handeye"]["reference_px"][:start]
    nominal_px = frame_errors(nominal_estimate, recording)["handeye"]["reference_px"][:start]
    rms = lambda e: float(np.sqrt(np.nanmean(e**2)))  # noqa: E731
    assert rms(output_px) < 1.25 * rms(nominal_px)  # was 2.3x with the detections-only std
