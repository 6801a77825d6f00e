"""The window's per-arm kinematic correction: the filter on synthetic data, and the window on a preset."""

from __future__ import annotations

import dataclasses
import logging

import gtsam
import numpy as np
import pytest
from factorgraph_synthetic import (
    CHI2_6_95,
    synthetic_recording,
    truth_d2,
    window_arm_errors,
    with_arm_offset,
    without_arm,
)
from test_factorgraph_change import with_jump

from handeye_opt.errors import DegenerateMotionError
from handeye_opt.factorgraph.arm_correction import (
    ArmCorrectionConfig,
    ArmCorrectionFilter,
    ArmDetections,
    SampleSegment,
    StartSample,
    contrast_floor_covariance,
    recording_samples,
    start_sample,
    zero_sum_basis,
)
from handeye_opt.factorgraph.factors import LeanCamera
from handeye_opt.factorgraph.methods import GtsamBatchMethod, GtsamWindowMethod
from handeye_opt.factorgraph.time_offset import central_velocities
from handeye_opt.geometry import inverse, make_transform, se3_log, so3_exp
from handeye_opt.scoring import frame_errors, reference_errors_px
from handeye_opt.sim import simulate

SIGMA_PX = 2.5  # the synthetic rig's detector noise


def rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(values**2)))


@pytest.mark.parametrize("arms", [2, 3, 4])
def test_the_contrast_basis_is_orthonormal_and_its_shifts_sum_to_zero(arms: int) -> None:
    basis = zero_sum_basis(arms)
    assert basis.shape == (3 * arms, 3 * (arms - 1))
    np.testing.assert_allclose(basis.T @ basis, np.eye(3 * (arms - 1)), atol=1e-12)
    shifts = (basis @ np.random.default_rng(0).normal(size=basis.shape[1])).reshape(arms, 3)
    np.testing.assert_allclose(shifts.sum(axis=0), 0.0, atol=1e-12)


def test_one_arm_has_nothing_to_correct() -> None:
    with pytest.raises(ValueError, match="at least 2 arms"):
        ArmCorrectionFilter(
            1, ArmCorrectionConfig(2e-3, 1e-4, 1e-5), LeanCamera(1000.0, 1000.0, 960.0, 540.0), "cauchy", None
        )


@pytest.mark.parametrize("seed", [0, 1])
def test_the_filter_splits_an_arms_offset_and_gives_the_hand_eye_the_common_part(seed: int) -> None:
    # psm1's points are reported shifted by b: the model X (p + b_i) with zero-sum shifts has b_1 = -b / 2,
    # b_2 = b / 2 and X = X_true Trans(-b / 2). From a start at the true pose (1 deg, 5 mm prior) the
    # filter's error is its own posterior's: within 4 sigma per component (measured 0.2-1.9 sigma, seeds
    # 0-3); the hand-eye's common part is fixed to ~0.05 mm by the data, 0.3 mm is the failure line
    recording, _ = synthetic_recording(600, seed=seed)
    b = np.array([3.0, -2.0, 1.0]) * 1e-3
    names = list(recording.keypoints)
    arm = np.array([0 if recording.keypoints[n].psm == "psm1" else 1 for n in names])
    points = np.stack([recording.points_ecm(n) for n in names], axis=1) + np.where(arm[:, None] == 0, b, 0.0)
    pixels = np.stack([recording.keypoints[n].pixels for n in names], axis=1)
    camera = LeanCamera.from_camera(recording.camera)
    arm_filter = ArmCorrectionFilter(2, ArmCorrectionConfig(5e-3, 1e-6, 1e-7), camera, "cauchy", None)
    arm_filter.start(recording.truth.T_cam_ecm[0], np.diag([np.radians(1.0)] * 3 + [5e-3] * 3) ** 2)
    for t in range(recording.n_frames):
        seen = np.isfinite(pixels[t]).all(axis=1)
        sigmas = np.full(int(seen.sum()), SIGMA_PX)
        arm_filter.update(ArmDetections(points[t, seen], arm[seen], pixels[t, seen], sigmas), 1.0 / 30.0)
    assert arm_filter.failed_updates == 0
    np.testing.assert_allclose(arm_filter.shifts.sum(axis=0), 0.0, atol=1e-12)
    sigma = arm_filter.shift_sigmas()
    assert np.all(np.abs(arm_filter.shifts - np.stack([-b / 2, b / 2])) < 4.0 * sigma)
    assert np.all(sigma < 1e-4)  # 600 frames at 2.5 px fix the arms' difference to < 0.1 mm
    common = (np.linalg.inv(recording.truth.T_cam_ecm[-1]) @ arm_filter.T_cam_ecm)[:3, 3]
    np.testing.assert_allclose(common, -b / 2, atol=3e-4)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_window_recovers_an_arms_offset_and_the_hand_eye_with_it(seed: int) -> None:
    # as above, through the window: its initial PnP on the disagreeing arms is ~50 mm off on this rig,
    # so the correction starts from the joint fit of pose and shifts to the buffered frames (without it
    # the hand-eye was still 1-6 mm off after 600 frames). Shifts within 4 of their sigmas (measured
    # 0.1-2.2, seeds 0-3); the hand-eye within 1 mm of X_true Trans(-b / 2) (measured 0.03-0.52 mm: the
    # window follows the shifts' small changes after the start at its random walk's pace)
    recording, _ = synthetic_recording(600, seed=seed)
    b = np.array([3.0, -2.0, 1.0]) * 1e-3
    biased = with_arm_offset(recording, "psm1", b)
    estimate = GtsamWindowMethod().solve(biased, sigma_px=SIGMA_PX, psm_correction_mm=5.0)
    shifts = {psm: np.array(mm) * 1e-3 for psm, mm in estimate.diagnostics["psm_correction_mm"].items()}
    sigmas = {psm: np.array(mm) * 1e-3 for psm, mm in estimate.diagnostics["psm_correction_sigma_mm"].items()}
    assert np.all(np.abs(shifts["psm1"] + b / 2) < 4.0 * sigmas["psm1"])
    assert np.all(np.abs(shifts["psm2"] - b / 2) < 4.0 * sigmas["psm2"])
    common = (np.linalg.inv(recording.truth.T_cam_ecm[-1]) @ estimate.T_cam_ecm[-1])[:3, 3]
    np.testing.assert_allclose(common, -b / 2, atol=1e-3)
    # the applied shifts follow the estimate in a few refreshes (measured 2-9, seeds 0-3), not every frame
    refreshes = estimate.diagnostics["psm_correction_refreshes"]
    assert 1 <= refreshes <= 20
    # the estimate records the shifts applied to each frame: none before the start, then the start's and
    # each refresh's, zero-sum
    applied = estimate.psm_correction_m
    assert set(applied) == {"psm1", "psm2"}
    assert not applied["psm1"][: estimate.diagnostics["init_frame"] + 1].any()
    assert int(np.abs(np.diff(applied["psm1"], axis=0)).any(axis=1).sum()) == refreshes + 1
    np.testing.assert_allclose(applied["psm1"] + applied["psm2"], 0.0, atol=1e-15)
    # so the window places the tips where they are: psm1's recorded kinematics are |b| = 3.7 mm off, the
    # hand-eye takes half, and scored as recorded both arms' tips are |b| / 2 = 1.9 mm off (measured
    # 1.84-1.99 mm, seeds 0-3); with the applied shifts 0.17-0.36 mm
    late = slice(300, None)
    placed = frame_errors(estimate, biased)["keypoints"]
    recorded = frame_errors(estimate, biased, use_psm_correction=False)["keypoints"]
    assert rms(np.concatenate([k["tip_error_mm"][late] for k in placed.values()])) < 0.75
    assert rms(np.concatenate([k["tip_error_mm"][late] for k in recorded.values()])) > 1.5


@pytest.mark.parametrize("seed", [2, 3])
def test_with_the_arm_correction_the_windows_ellipsoid_holds_the_truth(seed: int) -> None:
    # exact arms, the correction forced on (2 mm), a constant truth, 1000 frames: the smoother's covariance
    # took the applied shifts as exact while the pose carried the errors of every shift applied since the
    # start, and its 95 % ellipsoid held the truth on 37 % and 0 % of the frames from 100 (ANEES 17 and 20).
    # The correction filter's second moment about the output holds it on 100 % of them (ANEES 0.58, 0.75;
    # 0.35, 0.42 with the arms' common shift at its prior, which these exact arms lack)
    recording, _ = synthetic_recording(1000, seed=seed)
    estimate = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX, psm_correction_mm=2.0)
    d2 = truth_d2(estimate, recording)
    assert np.mean(d2 <= CHI2_6_95) > 0.9 and d2.mean() / 6 < 1.5


@pytest.mark.parametrize(
    ("seed", "setting"), [(2, {"psm_correction_mm": 2.0}), (3, {"psm_correction_mm": 2.0}), (2, {})]
)
def test_a_shift_common_to_the_arms_is_in_the_covariance_at_its_prior(seed: int, setting: dict) -> None:
    # both arms' kinematics off by the same c: a translation of the hand-eye, which no detection tells apart
    # from it, so the estimates take c (T_true = T Exp([0, c])) and their covariances must hold it. Under the
    # correction's prior (2 mm per arm and axis) the mean shift has sigma 2 / sqrt(2) = 1.4 mm per axis; c is
    # about 1 sigma of it. Without it in the covariance the truth was outside every frame's 95 % ellipsoid
    # (the window's translation sigma ~0.1 mm). The correction set, or the automatic one (the defaults),
    # whose test sees the arms' differences only and stays off here: before its prior's common shift was
    # on every frame, the defaults' ellipsoids held the truth on none of the window's frames from 100
    recording, _ = synthetic_recording(1000, seed=seed)
    c = np.array([1.5, -1.0, 1.2]) * 1e-3
    shifted = with_arm_offset(with_arm_offset(recording, "psm1", c), "psm2", c)
    window = GtsamWindowMethod().solve(shifted, sigma_px=SIGMA_PX, **setting)
    batch = GtsamBatchMethod().solve(shifted, sigma_px=SIGMA_PX, **setting)
    for estimate, frames in ((window, slice(100, None)), (batch, slice(500, 501))):  # the batch: one error
        assert estimate.diagnostics["psm_correction_auto_on"] is False
        xi = se3_log(inverse(estimate.T_cam_ecm[frames]) @ recording.truth.T_cam_ecm[frames])
        np.testing.assert_allclose(np.median(xi[:, 3:], axis=0), c, atol=8e-4)  # measured within 0.45 mm
        d2 = truth_d2(estimate, recording, frames)
        assert np.mean(d2 <= CHI2_6_95) > 0.9, estimate.method


def test_contrasts_known_no_better_than_their_floor_widen_the_pose_covariance() -> None:
    # a joint posterior of a pose (6) and contrasts (3): where the contrasts' posterior is tighter than the
    # floor F, the pose gains K (F - P_cc) K^T along those directions (K = P_xc P_cc^-1: the pose moved by
    # contrasts off by the floor rather than by their posterior); where it is wider, nothing
    rng = np.random.default_rng(0)
    root = rng.normal(size=(9, 9)) * 1e-3
    joint = root @ root.T + 1e-9 * np.eye(9)
    cross, contrasts = joint[:6, 6:], joint[6:, 6:]
    regression = cross @ np.linalg.inv(contrasts)
    variances, axes = np.linalg.eigh(contrasts)
    above = 2.0 * np.sqrt(variances[-1])
    expected = regression @ (above**2 * np.eye(3) - contrasts) @ regression.T
    np.testing.assert_allclose(contrast_floor_covariance(cross, contrasts, above), expected, rtol=1e-9, atol=1e-24)
    assert not contrast_floor_covariance(cross, contrasts, 0.5 * np.sqrt(variances[0])).any()
    between = np.sqrt(variances[1])  # only the tightest direction is below it
    moved = regression @ axes[:, 0]
    np.testing.assert_allclose(
        contrast_floor_covariance(cross, contrasts, between),
        (between**2 - variances[0]) * np.outer(moved, moved),
        rtol=1e-9,
        atol=1e-24,
    )


@pytest.mark.parametrize("seed", [10, 11])
def test_on_a_preset_the_windows_ellipsoid_allows_for_arm_errors_that_are_not_constant_shifts(seed: int) -> None:
    # glove-suturing's arm errors (joint offsets, the shaft's sag, backlash) move with the arms' poses, and
    # the correction's filter took them for constant shifts: its contrasts' posterior shrank with the frames
    # while they stayed millimetres off, and the 95 % ellipsoid held the truth on 27 % and 32 % of these
    # recordings' frames from 100 (ANEES 3.2, 2.6). With the contrasts known no better than 1 mm: 100 %
    # (0.6, 0.9). Prostatectomy's are held less well (0.00-1.00 over seeds 10-14; docs/methods/gtsam.md)
    recording = simulate("glove-suturing", frames=1500, seed=seed)
    estimate = GtsamWindowMethod().solve(recording)
    assert estimate.diagnostics["psm_correction_auto_on"]
    d2 = truth_d2(estimate, recording)
    assert np.mean(d2 <= CHI2_6_95) > 0.9


@pytest.mark.parametrize("static_choice", [False, True])
def test_the_windows_response_to_the_arms_errors_is_what_moved_kinematics_do_to_it(static_choice: bool) -> None:
    # the window follows its estimate's response to each arm's points turned about a fixed centre and, the
    # correction off (it never turns on on this rig), shifted, frame by frame (arm_errors.ArmErrorResponse,
    # for the drift model and the static alternative): it must be what re-running the window on the
    # kinematics turned by 1 mrad, or shifted by 0.1 mm, gives. Measured (largest entry's share, seeds 0-2):
    # 2.5-10 % at the start's fit, median 0.6-10 % over the frames from 100, 0.5-3.5 % at the last; the
    # first frames after the start, whose large steps the first order leaves out, up to 77 %. With fixed
    # kernel weights, not their slope, the medians were 10-53 %
    recording, _ = synthetic_recording(300, seed=0)
    share, expected, exact, diagnostics = window_arm_errors(recording, sigma_px=SIGMA_PX, static_choice=static_choice)
    assert not diagnostics["psm_correction_auto_on"]
    assert np.abs(expected[299]).max() > 10 * np.abs(exact[299]).max()  # it dominates there
    started = slice(diagnostics["init_frame"], None)
    relative = np.abs(share[started] - expected[started]).max(axis=(1, 2)) / np.abs(expected[started]).max(axis=(1, 2))
    assert relative[0] < 0.15 and relative[-1] < 0.1
    assert np.median(relative[100 - diagnostics["init_frame"] :]) < 0.15


@pytest.mark.parametrize("seed", [3, 4, 6])
def test_on_a_preset_the_windows_ellipsoid_allows_for_the_arms_turns_and_shifts(seed: int) -> None:
    # prostatectomy's arm joint offsets turn each arm's points about its centroid, which the window's
    # weakly held rotation took up: its 95 % ellipsoid held the truth on 31 % and 42 % of seeds 3 and 4's
    # frames from 100 (ANEES 3.8, 2.4); with the turns at 1 deg per axis on 100 % (0.9, 0.8). Seed 6's arms
    # are apart within chance of the tests (0.26 mm), so the correction never turns on, but 3.65 mm apart
    # along the camera's axis, which detections barely see and which moves the pose: with the arms' common
    # shift alone in the covariance it held the truth on 23 % (ANEES 7.5); with each arm's shift at the
    # 2 mm prior, through the pose's response, on 100 % (1.3)
    recording = simulate("prostatectomy", frames=600, seed=seed)
    estimate = GtsamWindowMethod().solve(recording)
    assert estimate.diagnostics["psm_correction_auto_on"] == (seed != 6)
    d2 = truth_d2(estimate, recording)
    assert np.mean(d2 <= CHI2_6_95) > 0.9


def test_arms_declared_exact_carry_no_arm_errors() -> None:
    # the automatic correction allows for arm errors at its 2 mm prior, so both methods' covariances carry
    # the arms' turns about their centroids and, the correction off, their shifts (positive semidefinite;
    # tests above and in test_factorgraph_batch); psm_correction_auto=false declares the arms exact: the
    # same estimate, without either
    recording, _ = synthetic_recording(300, seed=0)
    for method in (GtsamWindowMethod(), GtsamBatchMethod()):
        automatic = method.solve(recording, sigma_px=SIGMA_PX)
        exact = method.solve(recording, sigma_px=SIGMA_PX, psm_correction_auto=False)
        assert not automatic.diagnostics["psm_correction_auto_on"]
        np.testing.assert_array_equal(automatic.T_cam_ecm, exact.T_cam_ecm)
        errors_share = automatic.covariance - exact.covariance
        eigenvalues = np.linalg.eigvalsh(0.5 * (errors_share + np.swapaxes(errors_share, 1, 2)))
        assert eigenvalues.min() > -1e-12 * eigenvalues.max() and eigenvalues.max() > 0


def synthetic_detections(frames: int, seed: int, b: np.ndarray):
    """The synthetic rig's detections over ``frames`` with psm1's points shifted by ``b`` (m): the
    recording, the stacked :class:`ArmDetections` and the filter's camera."""
    recording, _ = synthetic_recording(frames, seed=seed)
    names = list(recording.keypoints)
    arm = np.array([0 if recording.keypoints[n].psm == "psm1" else 1 for n in names])
    points = np.stack([recording.points_ecm(n) for n in names], axis=1) + np.where(arm[:, None] == 0, b, 0.0)
    pixels = np.stack([recording.keypoints[n].pixels for n in names], axis=1)
    seen = np.isfinite(pixels).all(axis=2)
    arms = np.broadcast_to(arm, seen.shape)
    detections = ArmDetections(points[seen], arms[seen], pixels[seen], np.full(int(seen.sum()), SIGMA_PX))
    return recording, detections, LeanCamera.from_camera(recording.camera)


@pytest.mark.parametrize("nominal_deg", [0.0, 60.0])
def test_a_joint_start_beyond_the_nominal_tolerance_is_refused(nominal_deg: float) -> None:
    # the joint fit obeys the check a PnP start does: a nominal rig 60 deg from the fitted pose (beyond the
    # 30 deg tolerance) refuses it; at the truth it is the offset's, and it starts the filter (a fit alone
    # leaves the filter as it was)
    recording, detections, camera = synthetic_detections(200, 0, np.array([3.0, -2.0, 1.0]) * 1e-3)
    T_true = recording.truth.T_cam_ecm[0]
    T_nominal = make_transform(so3_exp(np.radians([0.0, 0.0, nominal_deg])), np.zeros(3)) @ T_true
    arm_filter = ArmCorrectionFilter(2, ArmCorrectionConfig(5e-3, 1e-6, 1e-7), camera, "cauchy", None)
    fit = arm_filter.joint_fit(
        T_true, np.diag([np.radians(5.0)] * 3 + [2e-2] * 3) ** 2, detections,
        T_nominal=T_nominal, max_deviation_rad=np.radians(30.0),
    )  # fmt: skip
    assert (fit is not None) == (nominal_deg == 0.0) and not arm_filter.started
    if fit is not None:
        arm_filter.start_from_fit(fit)
    started = arm_filter.started
    if started:  # b_1 = -b / 2, b_2 = b / 2 (as the filter's), within 4 of the fit's sigmas
        b = np.array([3.0, -2.0, 1.0]) * 1e-3
        errors = arm_filter.shifts - np.stack([-b / 2, b / 2])
        assert np.all(np.abs(errors) < 4.0 * arm_filter.shift_sigmas())


@pytest.mark.parametrize("seed", [0, 1])
def test_on_arms_centimetres_apart_the_window_starts_from_the_joint_fit(seed: int) -> None:
    # setup-joint errors of 15 mm per arm on two tips: no single pose is within the 30 deg nominal check
    # (PnP poses 60-160 deg off; the window waited until frame 431, or 1391 on seed 1), and a full
    # Gauss-Newton step from a PnP 17.7 deg off leapt to 69 deg with 40 % of the points behind the camera.
    # The joint fit of pose and shifts from the nominal rig, its steps halved until the cost falls, starts
    # the window by frame 216 (measured 150-259, seeds 0-3) with its rotation inside its own 99 % region
    # (chi-square(3) 11.3; measured 1.1-4.0)
    recording = simulate("glove-suturing", frames=470, seed=seed, overrides=["kinematic_error.suj_translation_mm=15"])
    estimate = GtsamWindowMethod().solve(recording, psm_correction_mm=15.0)
    start = estimate.diagnostics["init_frame"]
    assert estimate.diagnostics["init_joint_fit"] and start <= 300
    xi = gtsam.Pose3.Logmap(
        gtsam.Pose3(recording.truth.T_cam_ecm[start]).between(gtsam.Pose3(estimate.T_cam_ecm[start]))
    )
    assert xi[:3] @ np.linalg.solve(estimate.covariance[start][:3, :3], xi[:3]) < 11.3


@pytest.fixture(scope="module")
def glove():
    return simulate("glove-suturing", frames=1200, seed=0)


def tip_rms_mm(estimate, recording, start: int = 300, *, use_psm_correction: bool = True) -> float:
    keypoints = frame_errors(estimate, recording, use_psm_correction=use_psm_correction)["keypoints"].values()
    errors = np.concatenate([k["tip_error_mm"][start:] for k in keypoints])
    return float(np.sqrt(np.nanmean(errors**2)))


def test_the_window_takes_the_arms_relative_kinematic_error_and_its_tips_move_closer(glove) -> None:
    # glove-suturing seed 0: the arms' kinematic errors differ by ~5 mm, and the plain window's hand-eye
    # explains that by moving the camera along its axis (tips 9.9 mm off after the start-up); with the
    # correction they are 2.9 mm off with the kinematics as recorded, 1.8 mm where the window places them
    # with its shifts (measured). The estimated difference b_2 - b_1 is minus the
    # kinematics' mean error difference: within 0.5 mm across the optical axis (measured 0.07 and 0.35),
    # the axis component less determined and the errors rigid only to ~1 mm (measured 0.1 mm off here,
    # 1.3-2.4 mm on seeds 1-2)
    plain = GtsamWindowMethod().solve(glove, psm_correction_auto=False)
    corrected = GtsamWindowMethod().solve(glove, psm_correction_mm=2.0)
    assert tip_rms_mm(corrected, glove, use_psm_correction=False) < 0.5 * tip_rms_mm(plain, glove)
    assert tip_rms_mm(corrected, glove) < 0.8 * tip_rms_mm(corrected, glove, use_psm_correction=False)
    errors: dict[str, list[np.ndarray]] = {}
    for name, keypoint in glove.keypoints.items():
        errors.setdefault(keypoint.psm, []).append(glove.points_ecm(name) - glove.points_ecm(name, truth=True))
    mean_error = {psm: np.nanmean(np.concatenate(e), axis=0) for psm, e in errors.items()}
    shifts = {psm: np.array(mm) * 1e-3 for psm, mm in corrected.diagnostics["psm_correction_mm"].items()}
    difference_error = (shifts["psm2"] - shifts["psm1"]) + (mean_error["psm2"] - mean_error["psm1"])
    assert np.all(np.abs(difference_error[:2]) < 5e-4)
    assert abs(difference_error[2]) < 2.5e-3
    assert corrected.diagnostics["psm_correction_failed_updates"] == 0
    assert "psm_correction_mm" not in plain.diagnostics


def test_a_start_refused_over_a_full_buffer_says_to_correct_the_arms(caplog) -> None:
    # with the automatic correction off, the same recording's PnP starts stay beyond the nominal check over
    # the full 300-frame buffer (the presets' last refusals came by 126 frames, seeds 0-9): one warning
    # names the parameter. By default the joint fit from the nominal rig finds the arms ~25 mm apart and
    # turns the correction on (saying so); with it asked for, it starts the window and nothing is said
    recording = simulate("glove-suturing", frames=400, seed=1, overrides=["kinematic_error.suj_translation_mm=15"])
    with caplog.at_level(logging.WARNING, logger="handeye_opt.factorgraph.window"):
        with pytest.raises(
            DegenerateMotionError, match=r"never started .* beyond 30 deg .*psm_correction_mm \(e.g. 2\)"
        ):
            GtsamWindowMethod().solve(recording, psm_correction_auto=False)
    warnings = [r.getMessage() for r in caplog.records if "nominal_tolerance_deg" in r.getMessage()]
    assert len(warnings) == 1 and "psm_correction_mm" in warnings[0]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="handeye_opt.factorgraph.window"):
        automatic = GtsamWindowMethod().solve(recording)
    assert automatic.diagnostics["psm_correction_auto_on"] and automatic.diagnostics["init_joint_fit"]
    assert automatic.diagnostics["init_frame"] <= 300 and "psm_correction_mm" in automatic.diagnostics
    assert [r for r in caplog.records if "the arm correction is on" in r.getMessage()]
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="handeye_opt.factorgraph.window"):
        corrected = GtsamWindowMethod().solve(recording, psm_correction_mm=2.0)
    assert corrected.diagnostics["init_joint_fit"] and not corrected.diagnostics["psm_correction_auto_on"]
    assert not caplog.records


def test_the_arms_disagreement_is_reported_at_the_start_and_acted_on_beyond_chance(glove, caplog) -> None:
    # without the correction the start's joint fit (under the guesses' 2 mm arm sigma) says how far apart
    # the arms are: 4.4 mm on glove-suturing seed 0 (1.0-8.4 on the presets, seeds 0-9), and how far beyond
    # chance (chi-square 30, against 16.3 at the 1e-3 false alarm for two arms); 24 mm with setup-joint
    # errors of 15 mm per arm (10.7-25.8 mm). Beyond chance the correction turns on by itself, said as
    # information (real arms always disagree a little), beyond 10 mm as a warning; with the automatic
    # correction off, arms more than 10 mm apart are warned of and the parameter named
    with caplog.at_level(logging.WARNING, logger="handeye_opt.factorgraph.window"):
        plain = GtsamWindowMethod().solve(glove, psm_correction_auto=False)
    assert 2.0 < plain.diagnostics["arm_disagreement_mm"] < 8.0 and not caplog.records
    assert plain.diagnostics["arm_disagreement_chi2"] > 16.3
    assert not plain.diagnostics["psm_correction_auto_on"] and "psm_correction_mm" not in plain.diagnostics
    with caplog.at_level(logging.INFO, logger="handeye_opt.factorgraph.window"):
        default = GtsamWindowMethod().solve(glove)
    said = [r for r in caplog.records if "the arm correction is on" in r.getMessage()]
    assert len(said) == 1 and said[0].levelno == logging.INFO
    assert default.diagnostics["psm_correction_auto_on"] and default.psm_correction_m is not None
    np.testing.assert_allclose(
        default.T_cam_ecm, GtsamWindowMethod().solve(glove, psm_correction_mm=2.0).T_cam_ecm, atol=1e-12
    )
    caplog.clear()
    recording = simulate("glove-suturing", frames=470, seed=0, overrides=["kinematic_error.suj_translation_mm=15"])
    with caplog.at_level(logging.WARNING, logger="handeye_opt.factorgraph.window"):
        far = GtsamWindowMethod().solve(recording, psm_correction_auto=False)
    assert far.diagnostics["arm_disagreement_mm"] > 15.0 and not far.diagnostics["psm_correction_auto_on"]
    assert [r for r in caplog.records if "disagree" in r.getMessage() and "psm_correction_mm" in r.getMessage()]
    # by default the correction turns on and the tips come out as with it asked for (glove-suturing seed 0
    # here: 12.9 mm against 80 mm uncorrected over 1500 frames), with a warning; asked for, nothing is said
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="handeye_opt.factorgraph.window"):
        automatic = GtsamWindowMethod().solve(recording)
    assert [r for r in caplog.records if "the arm correction is on" in r.getMessage()]
    corrected = GtsamWindowMethod().solve(recording, psm_correction_mm=2.0)
    assert automatic.diagnostics["psm_correction_auto_on"]
    np.testing.assert_allclose(automatic.T_cam_ecm[-1], corrected.T_cam_ecm[-1], atol=1e-9)
    assert tip_rms_mm(automatic, recording, start=0) < 0.5 * tip_rms_mm(far, recording, start=0)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="handeye_opt.factorgraph.window"):
        GtsamWindowMethod().solve(recording, psm_correction_mm=2.0)
    assert corrected.diagnostics["arm_disagreement_mm"] > 15.0 and not caplog.records


@pytest.mark.parametrize(("frames", "drift"), [(1000, False), (1000, True), (300, True)])
def test_exact_kinematics_leave_the_automatic_correction_off(frames: int, drift: bool) -> None:
    # arms that agree: the start's test finds their fitted disagreement within chance (measured chi-square
    # 0.0-6.0 for the window, 0.1-10.9 for the batch on seeds 0-5 of 300-2000 frames, constant and drifting,
    # against 16.3), so neither method corrects. The 300-frame drift is the synthetic rig's fastest (its
    # ramp spans the recording): a constant pose fitted to the batch's first 300 frames took it for a
    # disagreement (chi-square 111 on seed 1), which the batch's drift-tolerant test does not
    recording, _ = synthetic_recording(frames, seed=1, drift=drift)
    window = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX)
    batch = GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, covariance=False)
    for estimate in (window, batch):
        assert estimate.diagnostics["arm_disagreement_chi2"] < 16.3
        assert not estimate.diagnostics["psm_correction_auto_on"] and estimate.psm_correction_m is None
    # the window tests each run of 300 frames with detections, as the batch tests one (measured 0.1-11.0 on
    # seeds 0-5 of 600-2000 frames, constant and drifting): three by frame 1000
    if frames >= 1000:
        tests = window.diagnostics["arm_retests"]
        assert [round(test["frame"] / 300) for test in tests] == [1, 2, 3]
        assert all(test["chi2"] < 16.3 and not test["correction_on"] for test in tests)
        assert window.diagnostics["arm_retest_frame"] == tests[-1]["frame"]


@pytest.mark.parametrize(("seed", "tested"), [(0, "before the change declared at frame 201"), (2, "over 300 frames")])
def test_the_windows_second_test_turns_the_correction_on_where_its_start_could_not_tell(
    seed: int, tested: str, caplog
) -> None:
    # psm1's kinematics 3.7 mm off: the window starts at frames 15-25 on this rig, and its start's few
    # buffered frames leave the arms within chance (chi-square 0.3 and 1.6). Its second test finds them
    # apart: on seed 2 once 300 frames with detections are in (chi-square 834), on seed 0 at the change
    # the disagreement sets off at frame 201, on the frames before its onset (458). The correction turns
    # on there and the window restarts with the fitted shifts, so after frame 400 the placed tips are 0.08
    # and 0.17 mm off, against 6.8 and 5.2 mm with the automatic correction off
    b = np.array([3.0, -2.0, 1.0]) * 1e-3
    recording = with_arm_offset(synthetic_recording(600, seed=seed)[0], "psm1", b)
    with caplog.at_level(logging.INFO, logger="handeye_opt.factorgraph.window"):
        estimate = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX)
    d = estimate.diagnostics
    assert d["arm_disagreement_chi2"] < 16.3 and d["init_frame"] < 50
    assert d["arm_retest_chi2"] > 200.0 and d["psm_correction_auto_on"]
    said = [r.getMessage() for r in caplog.records if "the arm correction is on" in r.getMessage()]
    assert len(said) == 1 and tested in said[0]
    shifts = {psm: np.array(mm) * 1e-3 for psm, mm in d["psm_correction_mm"].items()}
    sigmas = {psm: np.array(mm) * 1e-3 for psm, mm in d["psm_correction_sigma_mm"].items()}
    assert np.all(np.abs(shifts["psm1"] + b / 2) < 4.0 * sigmas["psm1"])
    # no shift is applied up to the test's frame, the test's from the next
    applied = estimate.psm_correction_m["psm1"]
    assert not applied[: d["arm_retest_frame"] + 1].any() and applied[d["arm_retest_frame"] + 1 :].any(axis=1).all()
    uncorrected = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX, psm_correction_auto=False)
    assert uncorrected.diagnostics["arm_retest_frame"] is None
    assert tip_rms_mm(estimate, recording, start=400) < 0.5 < 1.5 < tip_rms_mm(uncorrected, recording, start=400)


def test_the_window_tests_each_run_so_an_arm_that_goes_wrong_later_is_found() -> None:
    # psm1's kinematics 3.7 mm off from frame 650 of 1200 on the synthetic rig, seed 0: the start's test and
    # the first two runs' find the arms within chance (measured chi-square 0.3, 0.6 and 1.7; 0.1-3.7 on
    # seeds 0-3), the third run's, at frame 908, far beyond (713; 376-713), and the correction turns on
    # there. The placed tips are 0.24 mm off after frame 1000, against 2.65 mm uncorrected
    recording = with_arm_offset(synthetic_recording(1200, seed=0)[0], "psm1", ARM_OFFSET_M, from_frame=650)
    estimate = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX)
    d = estimate.diagnostics
    tests = d["arm_retests"]
    assert d["arm_disagreement_chi2"] < 16.3 and d["psm_correction_auto_on"]
    assert [test["correction_on"] for test in tests] == [False, False, True]
    assert tests[0]["chi2"] < 16.3 and tests[1]["chi2"] < 16.3 and tests[2]["chi2"] > 200.0
    assert 650 + 100 < tests[2]["frame"] < 1000  # the run after the onset (the test's sample straddles it)
    uncorrected = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX, psm_correction_auto=False)
    assert tip_rms_mm(estimate, recording, start=1000) < 0.5 < 1.5 < tip_rms_mm(uncorrected, recording, start=1000)


def test_the_window_tests_at_most_10_runs() -> None:
    # exact arms over 3400 frames, seed 1: a test on each of the first 10 runs of 300 frames with detections
    # (measured chi-square 0.4-7.0), none beyond chance, and none after them, so a session's false alarm
    # stays about 10 x 1e-3
    d = GtsamWindowMethod().solve(synthetic_recording(3400, seed=1)[0], sigma_px=SIGMA_PX).diagnostics
    tests = d["arm_retests"]
    assert [round(test["frame"] / 300) for test in tests] == list(range(1, 11))
    assert all(test["chi2"] < 16.3 and not test["correction_on"] for test in tests)
    assert not d["psm_correction_auto_on"]


@pytest.mark.parametrize("seed", [0, 1])
def test_a_run_of_one_arms_detections_is_not_a_test(seed: int) -> None:
    # psm2 out of view for the first 1000 of 1500 frames, psm1's kinematics 3.7 mm off: the runs before
    # psm2 is in 30 of a run's frames are not tested, where a test of them read chi-square 0.0 and 12.6 and
    # used up the 10 tests (psm2 unseen for 3050 of 3600 frames: only the 10th found the arm). The first run
    # with both arms is tested, beyond chance (measured 785 and 744), and turns the correction on
    recording = with_arm_offset(synthetic_recording(1500, seed=seed)[0], "psm1", ARM_OFFSET_M)
    recording = without_arm(recording, "psm2", 1000)
    d = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX).diagnostics
    (test,) = d["arm_retests"]
    assert 1000 + 30 < test["frame"] < 1400 and test["chi2"] > 200.0 and d["psm_correction_auto_on"]
    for frames_with_psm2, arms in ((29, 1), (30, 2)):  # of a run's 300, two detections a frame
        sample = StartSample()
        for index in range(300):
            arm = np.array([0, int(index >= 300 - frames_with_psm2)])
            sample.add(index, 1 / 30, ArmDetections(np.zeros((2, 3)), arm, np.zeros((2, 2)), np.ones(2)))
        assert sample.full and sample.arms == arms


@pytest.mark.parametrize("seed", [3, 9])
def test_a_change_with_one_arm_in_view_restarts_from_the_corrected_detections(seed: int) -> None:
    # psm1's kinematics 3.7 mm off, psm2 out of view for frames 200-800: the change declared at frame 268
    # (seed 3) or 253 (seed 9) is tested before its onset and turns the correction on. The restart comes
    # from the detections since the onset, psm1's alone, with the fitted shift: on seed 3 a PnP too weakly
    # determined to start a stream (reference std 89 px), on seed 9, where the PnP's pose is a flipped one
    # (163 deg from the nominal rig), the change's restart refined on them. The change's restart, fitted
    # uncorrected, was kept instead and contradicted the applied shift: 135 px over the 100 frames after
    # the change on seed 3. Now 52 and 31 px (measured), against 68 and 52 px with the correction off;
    # 23 and 25 px once settled (frames 500-800)
    recording = with_arm_offset(synthetic_recording(1200, seed=seed)[0], "psm1", ARM_OFFSET_M)
    recording = without_arm(recording, "psm2", 800, start=200)
    window = GtsamWindowMethod()
    estimates = {auto: window.solve(recording, sigma_px=SIGMA_PX, psm_correction_auto=auto) for auto in (True, False)}
    d = estimates[True].diagnostics
    (test,) = d["arm_retests"]
    changed = d["change_frames"][0]
    assert test["frame"] == changed and 200 < changed < 300 and test["correction_on"]
    errors_px = {
        auto: reference_errors_px(estimate.T_cam_ecm, recording.truth.T_cam_ecm, recording)
        for auto, estimate in estimates.items()
    }
    after_change = {auto: rms(errors[changed : changed + 100]) for auto, errors in errors_px.items()}
    assert after_change[True] < after_change[False]
    assert rms(errors_px[True][500:800]) < 30.0


def test_a_window_started_from_the_nominal_rig_is_corrected_by_the_second_test() -> None:
    # init=nominal starts at frame 0 with no start test (no buffer to fit); psm1's kinematics 3.7 mm off
    # are found by the second test once 300 frames with detections are in (chi-square 519 on seed 2, 682
    # on seed 0 after a change at frame 70), and after frame 600 the placed tips are 0.49 mm off (0.28 on
    # seed 0), against 5.7 mm (7.6) with the automatic correction off
    b = np.array([3.0, -2.0, 1.0]) * 1e-3
    recording = with_arm_offset(synthetic_recording(800, seed=2)[0], "psm1", b)
    estimate = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX, init="nominal")
    d = estimate.diagnostics
    assert d["init_frame"] == 0 and d["arm_disagreement_chi2"] is None
    assert 290 <= d["arm_retest_frame"] < 320 and d["arm_retest_chi2"] > 200.0 and d["psm_correction_auto_on"]
    assert d["arm_retests"] == [
        {"frame": d["arm_retest_frame"], "frames": 300, "segments": 1, "chi2": d["arm_retest_chi2"],
         "mm": d["arm_retest_mm"], "correction_on": True, "residual_px": d["arm_retests"][0]["residual_px"]}
    ]  # fmt: skip
    # the test's residual scale is the detector's (SE of a MAD scale on ~240 residuals: ~0.1 sigma)
    assert 0.7 < d["arm_retests"][0]["residual_px"] / SIGMA_PX < 1.3
    uncorrected = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX, init="nominal", psm_correction_auto=False)
    assert tip_rms_mm(estimate, recording, start=600) < 1.0 < 3.0 < tip_rms_mm(uncorrected, recording, start=600)


@pytest.mark.parametrize(("seed", "jump_frame"), [(5, 150), (5, 200)])
def test_a_change_before_the_second_test_restarts_its_sample(seed: int, jump_frame: int) -> None:
    # exact kinematics, the camera knocked at frame 150 or 200: one pose fitted across the jump read it as
    # arms 5.5 and 8.4 mm apart (chi-square 52 and 296) and turned the correction on, which left the
    # hand-eye 2.5 and 5.1 mm off after frame 400. At the declared change the frames before its onset are
    # tested (the arms agree), the sample restarts, and the test 300 frames with detections later finds
    # the arms together too (measured chi-square 1.3-2.1); the hand-eye is 0.07-0.09 mm off
    recording = with_jump(synthetic_recording(700, seed=seed)[0], jump_frame)
    estimate = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX)
    d = estimate.diagnostics
    assert d["changes_detected"] >= 1 and d["change_frames"][0] > jump_frame
    assert d["arm_retest_frame"] > d["change_frames"][0] + 300 and d["arm_retest_chi2"] < 16.3
    # two tests: at the change, on the frames before its onset, then on 300 frames after it
    at_change, later = d["arm_retests"]
    assert at_change["frame"] == d["change_frames"][0] and 100 <= at_change["frames"] <= jump_frame
    assert later["frame"] == d["arm_retest_frame"] and later["frames"] == 300
    assert not (at_change["correction_on"] or later["correction_on"]) and at_change["chi2"] < 16.3
    assert not d["psm_correction_auto_on"]
    late = range(400, recording.n_frames)
    error = [np.linalg.norm(se3_log(inverse(estimate.T_cam_ecm[i]) @ recording.truth.T_cam_ecm[i])[3:]) for i in late]
    assert np.mean(error) < 0.5e-3


EXACT_KINEMATICS = [
    f"kinematic_error.{key}={value}"
    for key, value in {
        "arm_offset_deg": "[0,0]", "insertion_offset_mm": "[0,0]", "roll_offset_deg": "[0,0]",
        "wrist_offset_deg": "[0,0]", "backlash_deg": "[0,0]", "deflection_mm": 0, "suj_rotation_deg": 0,
        "ecm_offset_deg": 0, "ecm_insertion_offset_mm": 0, "suj_translation_mm": 0,
    }.items()
]  # fmt: skip
"""Simulator overrides that zero every kinematic error of a preset."""


def test_changes_before_the_second_test_are_tested_over_the_segments_between_them() -> None:
    # glove-suturing with only 5 mm of setup-joint translation error per arm, seed 8: the start's test
    # finds the arms within chance (chi-square 3.6), then the arms set off changes of the hand-eye every
    # 40-110 frames. Tested on the frames since the last change only, the second test never had 100 frames
    # with detections: seven changes in 460 frames, the correction never on, tips 19.6 mm off after frame
    # 300. Each change now closes a segment of the sample, fitted with a pose of its own: at the second
    # change (frame 198) two segments, 161 frames, put the arms 6.9 mm apart (chi-square 643), the
    # correction turns on, no change is declared after it, and the tips placed with its shifts are 0.51 mm off
    overrides = [*EXACT_KINEMATICS, "kinematic_error.suj_translation_mm=5"]
    recording = simulate("glove-suturing", frames=600, seed=8, overrides=overrides)
    estimate = GtsamWindowMethod().solve(recording, sigma_px=2.5)
    d = estimate.diagnostics
    assert d["arm_disagreement_chi2"] < 16.3 and d["psm_correction_auto_on"]
    (test,) = d["arm_retests"]
    assert test["segments"] >= 2 and test["chi2"] > 100.0 and test["correction_on"]
    assert test["frame"] == d["change_frames"][-1] and d["changes_detected"] <= 3
    uncorrected = GtsamWindowMethod().solve(recording, sigma_px=2.5, psm_correction_auto=False)
    assert uncorrected.diagnostics["changes_detected"] >= 5
    assert tip_rms_mm(estimate, recording, start=300) < 1.5 < 10.0 < tip_rms_mm(uncorrected, recording, start=300)


def test_changes_that_keep_the_second_test_from_running_are_warned_of(caplog) -> None:
    # a video 100 ms behind exact kinematics (beyond the tests' lag model) sets off changes of the
    # hand-eye, on seed 8 seven in 600 frames, four of them before the next test had 100 frames with
    # detections since the last (its three tests, on two to four segments, find the arms within chance,
    # chi-square 0.3-3.2). The third such change is warned of, naming the fixes
    recording, _ = synthetic_recording(600, seed=8, time_offset_s=0.1)
    with caplog.at_level(logging.WARNING, logger="handeye_opt.factorgraph.window"):
        d = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX).diagnostics
    assert d["arm_retests_starved"] >= 3 and not d["psm_correction_auto_on"]
    assert all(test["chi2"] < 16.3 for test in d["arm_retests"])
    starved = [r.getMessage() for r in caplog.records if "before the arms' next test had" in r.getMessage()]
    assert len(starved) == 1 and "set psm_correction_mm" in starved[0] and "time_offset=true" in starved[0]
    assert any(f"declared by frame {frame}," in starved[0] for frame in d["change_frames"])


@pytest.mark.parametrize("seed", [4, 5])
def test_the_segmented_test_fits_a_pose_per_segment_and_the_arms_across_them(seed: int) -> None:
    # the camera knocked at frame 150 of 300 (exact kinematics): one pose over both sides, even with a drift
    # and a lag allowed for, misfits them, its residuals 3.1-3.9x the detector's sigmas on seeds 0-5 (the
    # helper's sigma ignores the confidences: 1.3-1.4x for a good fit), and at the sigmas reads the jump as
    # arms apart (chi-square 28.0 and 148.0 on seeds 4 and 5; 7.7 and 29.5 scaled to the residuals). A pose
    # per side with the arms' shifts shared leaves them within chance (1.4 and 0.3, 0.0-1.4 on seeds 0-5).
    # psm1's kinematics 3.7 mm off are found across the sides (chi-square 393 and 252), the shifts within
    # 1.5 sigma of -b / 2 and b / 2 (0.3-1.5 sigma on seeds 0-5)
    pose_covariance = np.diag([np.radians(10.0)] * 3 + [0.05] * 3) ** 2
    for offset in (False, True):
        recording = with_jump(synthetic_recording(300, seed)[0], 150)
        if offset:
            recording = with_arm_offset(recording, "psm1", ARM_OFFSET_M)
        arms, T_start, detections, times_s = _start_test_inputs(recording)
        one_pose = _one_run_test(arms, T_start, pose_covariance, detections, times_s)
        sides = [np.flatnonzero(times_s < recording.time[150]), np.flatnonzero(times_s >= recording.time[150])]
        segments = [
            SampleSegment(recording.truth.T_cam_ecm[frame], detections.take(side), times_s[side])
            for frame, side in zip((0, 150), sides, strict=True)
        ]
        segmented = arms.segmented_test(segments, pose_covariance)
        if not offset:
            assert one_pose.fit.disagreement_chi2 > 16.3 > 5.0 > segmented.chi2
            assert one_pose.residual_scale > 2.5 > 1.7 > segmented.residual_scale
            continue
        assert segmented.chi2 > 200.0
        arms.start_from_fit(segmented.fit)
        sigmas = arms.shift_sigmas()
        assert np.all(np.abs(segmented.fit.shifts - np.stack([-ARM_OFFSET_M, ARM_OFFSET_M]) / 2) < 4.0 * sigmas)


def test_the_start_sample_of_a_stream_is_the_batchs_first_run() -> None:
    # frames with detections on every 3rd frame (two arms' tips), as a stream: full after 300 of them, its
    # sample the batch's first run of the same detections (its start_sample), each at its frame's time on
    # the stream's clock
    sample = StartSample()
    dt = 1.0 / 30.0
    for index in range(1200):
        k = 2 if index % 3 == 0 else 0
        points = np.full((k, 3), float(index))
        sample.add(index, dt, ArmDetections(points, np.arange(k), np.zeros((k, 2)), np.ones(k)))
        assert sample.full == (index >= 897)
    T_open = make_transform(np.eye(3), np.array([0.0, 0.0, 0.1]))
    (segment,) = sample.sample(T_open)
    frame = np.repeat(np.arange(0, 900, 3), 2)
    chosen = recording_samples(frame)[0]
    np.testing.assert_array_equal(segment.detections.points_ecm[:, 0], frame[chosen])
    np.testing.assert_allclose(segment.times_s, (frame[chosen] + 1) * dt)
    np.testing.assert_array_equal(segment.T_start, T_open)
    assert sample.clock_s == pytest.approx(1200 * dt) and sample.segments == 1
    # a change from frame 600 on: the frames after it come out, those before stay
    after = sample.split_at(600)
    np.testing.assert_array_equal(after.points_ecm[:, 0], np.repeat(np.arange(600, 900, 3), 2))
    assert sample.frames == 200 and not sample.full
    sample.restart()
    assert sample.frames == 0 and sample.split_at(0) is None and sample.clock_s == pytest.approx(1200 * dt)


def test_the_sample_keeps_the_segments_between_declared_changes() -> None:
    # 2 detections on every frame; changes declared with onsets at frames 40 and 100: three segments, each
    # fitted from its own start pose (the last from the pose the test is given), each sampled to about 120
    # detections; a split inside a closed segment shortens it, a restart drops them all
    sample = StartSample()
    for index in range(150):
        sample.add(index, 0.1, ArmDetections(np.full((2, 3), float(index)), np.arange(2), np.zeros((2, 2)), np.ones(2)))
    poses = [make_transform(np.eye(3), np.array([0.0, 0.0, z])) for z in (0.1, 0.2, 0.3)]
    sample.close_segment(40, poses[0])
    sample.close_segment(100, poses[1])
    sample.close_segment(100, poses[2])  # nothing since the last: no segment
    assert sample.segments == 3 and sample.frames_before(100) == 100
    segments = sample.sample(poses[2])
    assert [len(s.detections.sigmas) for s in segments] == [80, 120, 100]  # all of 300 (< 3 x 120) detections
    for segment, pose, (first, last) in zip(segments, poses, [(0, 39), (40, 99), (100, 149)], strict=True):
        np.testing.assert_array_equal(segment.T_start, pose)
        assert segment.detections.points_ecm[:, 0].min() == first and segment.detections.points_ecm[:, 0].max() == last
        np.testing.assert_allclose(segment.times_s, np.repeat(np.arange(first, last + 1) + 1, 2) * 0.1)
    sample.split_at(70)
    assert sample.segments == 2 and sample.frames == 70
    assert [len(s.detections.sigmas) for s in sample.sample(poses[2])] == [80, 60]
    sample.restart()
    assert sample.segments == 0 and sample.frames == 0


def _start_test_inputs(recording):
    """The inputs of the batch's test of its first run on ``recording``: its filter, the PnP pose, the sample
    (with the points' central-difference velocities, as the batch's) and its times."""
    names = list(recording.keypoints)
    points = np.concatenate([recording.points_ecm(n) for n in names])
    velocities = np.concatenate([central_velocities(recording.points_ecm(n), recording.time) for n in names])
    pixels = np.concatenate([recording.keypoints[n].pixels for n in names])
    arm = np.concatenate([np.full(recording.n_frames, recording.keypoints[n].psm != "psm1") for n in names])
    frame = np.tile(np.arange(recording.n_frames), len(names))
    ok = np.isfinite(pixels).all(axis=1)
    sample = start_sample(frame[ok])
    detections = ArmDetections(
        points[ok][sample], arm[ok][sample].astype(np.intp), pixels[ok][sample], np.full(len(sample), SIGMA_PX),
        velocities[ok][sample],
    )  # fmt: skip
    camera = LeanCamera.from_camera(recording.camera)
    arms = ArmCorrectionFilter(2, ArmCorrectionConfig(2e-3, 0.0, 0.0), camera, "cauchy", None)
    return arms, recording.truth.T_cam_ecm[0], detections, recording.time[frame[ok][sample]]


def _without_velocities(detections: ArmDetections) -> ArmDetections:
    return ArmDetections(detections.points_ecm, detections.arm, detections.pixels, detections.sigmas)


ARM_OFFSET_M = np.array([3.0, -2.0, 1.0]) * 1e-3  # psm1's kinematics 3.7 mm off


def _one_run_test(arms, T_start, pose_covariance, detections, times_s):
    """The drift- and lag-tolerant test of one run of ``detections`` at ``times_s``, its fit from ``T_start``."""
    return arms.segmented_test([SampleSegment(T_start, detections, times_s)], pose_covariance)


@pytest.mark.parametrize("seed", [2, 6])
def test_the_drift_tolerant_test_takes_a_drift_as_a_drift_and_an_arms_offset_as_a_disagreement(seed: int) -> None:
    # on the first 300 frames of a 300-frame drifting recording (exact kinematics) a constant pose's fit
    # reads the drift as a disagreement (chi-square 136 and 196 on seeds 2 and 6); with a velocity of the
    # pose in the test it is within chance (measured 2.4 and 2.4, 0.8-9.1 on seeds 0-7, against 16.3). An
    # arm offset by 3.7 mm stays far beyond it (measured 1118 and 743 on constant recordings of 600 frames)
    pose_covariance = np.diag([np.radians(10.0)] * 3 + [0.05] * 3) ** 2
    for recording, agree in (
        (synthetic_recording(300, seed, drift=True)[0], True),
        (with_arm_offset(synthetic_recording(600, seed)[0], "psm1", ARM_OFFSET_M), False),
    ):
        arms, T_start, detections, times_s = _start_test_inputs(recording)
        detections = _without_velocities(detections)
        fit = arms.joint_fit(T_start, pose_covariance, detections)
        tolerant = arms.tolerant_fit(fit, T_start, pose_covariance, detections, times_s).chi2
        if agree:
            assert fit.disagreement_chi2 > 50.0 and tolerant < 16.3
        else:
            assert tolerant > 200.0


@pytest.mark.parametrize("seed", [0, 5])
def test_the_tests_scale_their_statistic_to_the_residuals_so_a_widened_sigma_keeps_their_power(seed: int) -> None:
    # the presets' default sigma_px (20 px) is 8x the synthetic detector's. At the sigmas a test's statistic
    # falls 64-fold: psm1's kinematics 1.1 mm off read chi-square 2.8 and 0.6 at 8x (126 and 27 at 1x), within
    # chance. Scaled to the residuals' own scale (1/8 of the sigmas' at 8x, to 4 %) the test reads the same
    # at either: 82 and 18 at 8x, 85 and 19 at 1x (exact arms 3.7 and 1.0 at 8x, 3.9 and 1.0 at 1x)
    pose_covariance = np.diag([np.radians(10.0)] * 3 + [0.05] * 3) ** 2
    for offset_m in (None, 0.3 * ARM_OFFSET_M):
        recording = synthetic_recording(600, seed)[0]
        if offset_m is not None:
            recording = with_arm_offset(recording, "psm1", offset_m)
        arms, T_start, detections, times_s = _start_test_inputs(recording)
        widened = dataclasses.replace(detections, sigmas=8.0 * detections.sigmas)
        at_sigma = _one_run_test(arms, T_start, pose_covariance, detections, times_s)
        at_widened = _one_run_test(arms, T_start, pose_covariance, widened, times_s)
        assert at_widened.residual_scale * 8.0 == pytest.approx(at_sigma.residual_scale, rel=0.1)
        if offset_m is None:
            assert at_sigma.chi2 < 16.3 and at_widened.chi2 < 16.3
        else:
            assert at_widened.fit.disagreement_chi2 < 16.3 < at_widened.chi2
            assert at_widened.chi2 == pytest.approx(at_sigma.chi2, rel=0.15)


def test_a_tests_residual_scale_allows_for_its_fits_degrees_of_freedom() -> None:
    # a sample of 40 detections (80 rows, 64 beyond the 16 parameters of a drift- and lag-tolerant fit)
    # against its recording's 300 frames, 20 seeds without outliers: scale ratio 0.95 +- 0.03 (0.85 without
    # the allowance sqrt(rows / (rows - parameters))). 20 detections are too few: the sigmas are kept
    pose_covariance = np.diag([np.radians(10.0)] * 3 + [0.05] * 3) ** 2
    ratios = []
    for seed in range(20):
        arms, T_start, detections, times_s = _start_test_inputs(synthetic_recording(300, seed, outlier_rate=0.0)[0])
        full = _one_run_test(arms, T_start, pose_covariance, detections, times_s)
        samples = [np.arange(0, len(times_s), len(times_s) // count)[:count] for count in (40, 20)]
        sample, few = (
            _one_run_test(arms, T_start, pose_covariance, detections.take(taken), times_s[taken]) for taken in samples
        )
        ratios.append(sample.residual_scale / full.residual_scale)
        assert np.isnan(few.residual_scale) and few.residual_px(SIGMA_PX) is None
        assert few.chi2 == few.fit.disagreement_chi2
    assert 0.88 < np.mean(ratios) < 1.08


@pytest.mark.parametrize("seed", [0, 7])
def test_the_tests_take_a_lag_of_the_video_as_a_lag_and_an_arms_offset_as_a_disagreement(seed: int) -> None:
    # the video 40 ms behind the kinematics (exact), constant hand-eye, 600 frames: a constant pose's fit,
    # and the drift-tolerant one, read the lag as arms apart (chi-square 56 and 70; 68 and 26 with the
    # drift, whose residuals are 2.2x and 1.8x the sigmas); with the lag in the test, through the points'
    # velocities, within chance (measured 1.0 and 1.1 with the drift, 0.7 and 2.0 without; 0.2-2.0 and
    # 0.7-3.7 on seeds 0-7, against 16.3). An arm 3.7 mm off stays far beyond it (measured 350 and 603 with
    # the drift, 676 and 785 without)
    pose_covariance = np.diag([np.radians(10.0)] * 3 + [0.05] * 3) ** 2
    for offset_m in (None, ARM_OFFSET_M):
        recording = synthetic_recording(600, seed, time_offset_s=0.04)[0]
        if offset_m is not None:
            recording = with_arm_offset(recording, "psm1", offset_m)
        arms, T_start, detections, times_s = _start_test_inputs(recording)
        fit = arms.joint_fit(T_start, pose_covariance, detections)
        blind = arms.tolerant_fit(fit, T_start, pose_covariance, _without_velocities(detections), times_s).chi2
        with_drift = arms.tolerant_fit(fit, T_start, pose_covariance, detections, times_s).chi2
        lag_only = arms.tolerant_fit(fit, T_start, pose_covariance, detections).chi2
        if offset_m is None:
            assert fit.disagreement_chi2 > 40.0 and blind > 16.3
            assert with_drift < 16.3 and lag_only < 16.3
        else:
            assert with_drift > 200.0 and lag_only > 200.0


def test_a_lag_of_the_video_is_not_taken_for_arms_apart() -> None:
    # the video 40 ms behind the kinematics (exact), 700 frames, seed 3: before the tests allowed for a lag,
    # the window's second test and the batch's read it as arms apart (chi-square 55 in each; 8 of 10 seeds
    # turned the correction on in each method), and the correction took the lag for shifts (reference
    # error 8.8 and 8.2 px from frame 100). Now both stay off (measured chi-square 0.4 and 1.7 in the
    # window, 2.4 in the batch) and read 5.3 and 4.2 px, the lag's own cost to a hand-eye without it
    recording = synthetic_recording(700, seed=3, time_offset_s=0.04)[0]
    for method, params in ((GtsamWindowMethod(), {}), (GtsamBatchMethod(), {"covariance": False})):
        estimate = method.solve(recording, sigma_px=SIGMA_PX, **params)
        d = estimate.diagnostics
        assert not d["psm_correction_auto_on"] and d["arm_disagreement_chi2"] < 16.3
        assert all(test["chi2"] < 16.3 for test in d.get("arm_retests", []))
        reference_px = reference_errors_px(estimate.T_cam_ecm, recording.truth.T_cam_ecm, recording)[100:]
        assert rms(np.asarray(reference_px)) < 6.5


def test_a_lag_that_keeps_a_pnp_start_from_the_nominal_rig_is_not_taken_for_arms_apart() -> None:
    # the video 100 ms behind exact kinematics, seed 1: the nominal check refuses the window's first PnP
    # starts (7 of them), and its joint fit from the nominal rig, untested, put the arms 26 mm apart and
    # turned the correction on at frame 51; the hand-eye read 214 px from frame 100, 22.6 px without the
    # correction. The 10 mm rule there now reads the start's test, whose lag term puts them 0.5-2.3 mm
    # apart (measured); the window waits for a PnP start, whose test finds them within chance (chi-square
    # 3.6), and its estimate is the uncorrected one
    recording = synthetic_recording(600, seed=1, time_offset_s=0.1)[0]
    automatic = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX)
    plain = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX, psm_correction_auto=False)
    d = automatic.diagnostics
    assert d["init_refused_nominal"] > 0 and not d["init_joint_fit"] and not d["psm_correction_auto_on"]
    assert d["arm_disagreement_chi2"] < 16.3
    np.testing.assert_array_equal(automatic.T_cam_ecm, plain.T_cam_ecm)


def test_the_batch_corrects_arms_apart_that_keep_a_pnp_from_the_nominal_rig() -> None:
    # glove-suturing with 3 mm of setup-joint error per arm, 300 frames, seed 2: no PnP pose over all the
    # detections is within the nominal check, and the joint fit from the nominal rig puts the arms 8.8 mm
    # apart, short of the 10 mm rule; untested, the batch refused the recording (the window corrected it).
    # The start's test now runs from the nominal rig (measured chi-square 2379): beyond chance, it turns
    # the correction on. The window can wait for a PnP start on more frames, the batch cannot. Its tips,
    # placed with its shifts, are nearer than the true hand-eye's with the recorded kinematics (measured
    # 0.44 of them; 0.16-0.50 with 15 mm per arm, below). Uncorrected it is still refused, and the error
    # names the parameter
    recording = simulate("glove-suturing", frames=300, seed=2, overrides=["kinematic_error.suj_translation_mm=3"])
    automatic = GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, covariance=False)
    d = automatic.diagnostics
    assert d["psm_correction_auto_on"] and d["init_joint_fit"] and d["arm_disagreement_chi2"] > 16.3
    truth = dataclasses.replace(automatic, T_cam_ecm=recording.truth.T_cam_ecm, online=False, psm_correction_m=None)
    assert tip_rms_mm(automatic, recording, start=0) < 0.6 * tip_rms_mm(truth, recording, start=0)
    with pytest.raises(DegenerateMotionError, match=r"no PnP pose .*psm_correction_mm \(e.g. 2\)"):
        GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, covariance=False, psm_correction_auto=False)


def test_a_batch_refused_after_the_automatic_test_says_what_the_test_found() -> None:
    # exact arms, the video 300 ms behind, 120 frames, seed 0: no PnP pose is within the nominal check. The
    # joint fit from the nominal rig, untested, put the arms 18 mm apart and turned the correction on, which
    # took the lag for shifts (reference error 146 px). The test from the nominal rig finds them within
    # chance (measured 5.3 mm, chi-square 15.1), so the correction stays off and the batch refuses; the
    # error says the correction was tried, and what it saw
    recording = synthetic_recording(120, seed=0, time_offset_s=0.3)[0]
    with pytest.raises(DegenerateMotionError, match=r"no PnP pose .*test, from the nominal rig.* within chance"):
        GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, covariance=False)


def test_the_batchs_10_mm_rule_is_the_lag_tolerant_tests() -> None:
    # 120 frames, the video 40 ms behind exact kinematics, seed 1: the joint fit over every detection puts
    # the arms 10.2 mm apart, and its 10 mm rule turned the correction on although the test, with the lag
    # allowed for, finds them within chance (chi-square 0.7); the reference error was 28.4 px, 11.9 px
    # uncorrected. The rule now reads the test's fit
    recording = synthetic_recording(120, seed=1, time_offset_s=0.04)[0]
    d = GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, covariance=False).diagnostics
    assert d["arm_disagreement_mm"] > 10.0 and d["arm_disagreement_chi2"] < 16.3
    assert not d["psm_correction_auto_on"]


def test_the_batchs_test_gathers_the_whole_recording_segment_by_segment() -> None:
    # psm1 0.6 mm off on the synthetic rig, 1200 frames, seed 0: over the first 300 frames alone the test
    # reads chi-square 10.1, within chance, as the batch's test did when it read no more; over the
    # recording's four segments of 300 frames, each with its own pose and drift, 65.5. The non-centrality
    # adds up over the segments (4x the first's on average; measured 2.9-6.5x on seeds 0-2 at 0.6 and 1.2 mm,
    # as each segment's motion sees the offset differently), and the correction turns on
    b = np.array([1.0, -0.6, 0.4]) / np.linalg.norm([1.0, -0.6, 0.4]) * 0.6e-3
    recording = with_arm_offset(synthetic_recording(1200, seed=0)[0], "psm1", b)
    whole = GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, covariance=False).diagnostics
    first = GtsamBatchMethod().solve(recording.slice(0, 300), sigma_px=SIGMA_PX, covariance=False).diagnostics
    assert first["arm_disagreement_chi2"] < 16.3 < whole["arm_disagreement_chi2"]
    assert 2.0 < whole["arm_disagreement_chi2"] / first["arm_disagreement_chi2"] < 8.0
    assert whole["psm_correction_auto_on"] and not first["psm_correction_auto_on"]


@pytest.mark.parametrize(
    ("frames_with_detections", "runs"),
    [
        (np.arange(0, 1200, 2), [(0, 598), (600, 1198)]),
        (np.arange(1050), [(0, 299), (300, 599), (600, 899), (900, 1049)]),
        (np.arange(950), [(0, 299), (300, 599), (600, 949)]),
        (np.arange(350, 500), [(350, 499)]),
        (np.zeros(0, dtype=int), []),
        (np.arange(4500), [(300 * r, 300 * r + 299) for r in (0, 2, 3, 5, 6, 8, 9, 11, 12, 14)]),
    ],
)
def test_the_batch_samples_its_recording_in_runs_of_300_frames_with_detections(
    frames_with_detections: np.ndarray, runs: list[tuple[int, int]]
) -> None:
    # two detections a frame: runs of 300 frames with detections (every 2nd frame: 600 frames apart), a
    # last one of 100 or more its own (150 frames), one of fewer joined to the one before (50), at most 10
    # runs spread from the first to the last (15 runs); of each run whole frames, every k-th of them, about
    # 120 detections, from its first to within a stride of its last. The first run's is the start sample,
    # as the window's second test samples its stream
    frame = np.repeat(frames_with_detections, 2)
    samples = recording_samples(frame)
    assert len(samples) == len(runs)
    for sample, (first, last) in zip(samples, runs, strict=True):
        chosen = frame[sample]
        assert chosen.min() == first and last - 10 < chosen.max() <= last
        assert 100 <= len(sample) <= 130 and len(set(chosen)) * 2 == len(sample)
    if runs:  # the first 300 frames with detections, or all of fewer
        np.testing.assert_array_equal(samples[0], start_sample(frame))


def test_with_a_time_offset_arms_apart_are_warned_of(caplog) -> None:
    # time_offset=true keeps the automatic correction off; an arm 3.7 mm off (40 ms lag, 400 frames, seed 12)
    # went unsaid although the batch's test read chi-square 354. Now it is warned of, naming the fix; the
    # same recording with exact arms (chi-square 1.4) is not
    for offset_m, warned in ((ARM_OFFSET_M, True), (None, False)):
        recording = synthetic_recording(400, seed=12, time_offset_s=0.04)[0]
        if offset_m is not None:
            recording = with_arm_offset(recording, "psm1", offset_m)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="handeye_opt.factorgraph.batch"):
            d = GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, time_offset=True, covariance=False).diagnostics
        messages = [r.getMessage() for r in caplog.records if "with time_offset=true" in r.getMessage()]
        assert not d["psm_correction_auto_on"]
        assert (d["arm_disagreement_chi2"] > 16.3) == warned
        assert len(messages) == int(warned) and all("set psm_correction_mm" in m for m in messages)


@pytest.mark.parametrize(
    ("frames_with_detections", "keypoints"),
    [(np.arange(0, 1200, 4), 2), (np.arange(1, 1200, 2), 3), (np.arange(0, 1200, 2), 3), (np.arange(350, 1200), 4)],
)
def test_the_start_sample_takes_about_120_detections_of_the_first_300_frames_with_any(
    frames_with_detections: np.ndarray, keypoints: int
) -> None:
    # detections on every 4th frame, on odd or even frames only, or none before frame 350: the stride is
    # counted over the frames that have detections, so it neither aliases with their cadence (an empty
    # sample, or twice the size) nor misses a late start
    frame = np.repeat(frames_with_detections, keypoints)
    sample = start_sample(frame)
    first = np.unique(frame)[:300]
    assert 100 <= len(sample) <= 130
    assert set(frame[sample]) <= set(first) and frame[sample].min() == first[0]
    assert len(set(frame[sample])) * keypoints == len(sample)  # whole frames
