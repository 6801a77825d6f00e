"""``gtsam-batch`` and the bounds: recovery near the Cramer-Rao bound, drift, time offset, bad input."""

from __future__ import annotations

import dataclasses
import logging

import gtsam
import numpy as np
import pytest
from factorgraph_synthetic import CHI2_6_95, synthetic_recording, truth_d2, with_arm_offset, with_arm_turn

from handeye_opt.errors import DegenerateMotionError
from handeye_opt.factorgraph import bounds
from handeye_opt.factorgraph.arm_correction import contrast_floor_covariance, zero_sum_basis
from handeye_opt.factorgraph.arm_errors import ARM_ROTATION_SIGMA_RAD
from handeye_opt.factorgraph.batch import (
    _arm_errors,
    _contrast_floor,
    _joint_covariance,
    build_graph,
    correction_keys,
    corrections_of,
    levenberg_marquardt,
)
from handeye_opt.factorgraph.factors import CallbackCounters, robust_covariance_scale
from handeye_opt.factorgraph.graph import FrameCounts
from handeye_opt.factorgraph.initialise import pose_information, reference_std_px
from handeye_opt.factorgraph.methods import GtsamBatchMethod, GtsamWindowMethod, graph_config
from handeye_opt.factorgraph.motion_model import pose_key
from handeye_opt.factorgraph.selection import choose, poses
from handeye_opt.factorgraph.time_offset import central_velocities, shifted_points
from handeye_opt.geometry import inverse, se3_log, transform_points
from handeye_opt.methods import get_method
from handeye_opt.recording import Keypoint, Recording
from handeye_opt.scoring import frame_errors, reference_errors_px
from handeye_opt.sim import simulate

SIGMA_PX = 2.5  # the synthetic rig's detector noise; its kinematics are exact, so no model error to add


def rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(values**2)))


def test_batch_recovers_a_constant_hand_eye_near_the_cramer_rao_bound() -> None:
    # one realisation: the reference error of an efficient estimator is ~CRB * sqrt(chi2_6 / 6), whose
    # 99.9 % quantile is 1.93; the Cauchy kernel's 95 % efficiency adds 3 %: 2x is the bound's tail
    # and the arms declared exact, so the covariance is the detections' alone (the automatic correction's
    # would carry their common shift at its prior: 27 px at the reference point here)
    recording, inliers = synthetic_recording(600, seed=0)
    estimate = GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, psm_correction_auto=False)
    assert estimate.diagnostics["drift_model"] == "static"  # held-out data show no drift on a constant truth
    errors = reference_errors_px(estimate.T_cam_ecm, recording.truth.T_cam_ecm, recording)
    bound = bounds.constant_bound(recording, SIGMA_PX, inliers)
    assert rms(errors) < 2.0 * bound.reference_px
    assert estimate.covariance is not None and estimate.covariance.shape == (600, 6, 6)
    assert np.all(np.linalg.eigvalsh(estimate.covariance) > 0)
    # its covariance is the estimator's: the CRB / 0.95 efficiency (1.03x in std) up to the outliers and
    # the linearisation at the estimate; the uncorrected GTSAM marginal would be 1.13x
    depth = float(np.median(transform_points(recording.truth.T_cam_ecm[0], recording.points_ecm("psm1_tip"))[:, 2]))
    std_px = reference_std_px(estimate.T_cam_ecm[300], estimate.covariance[300], recording.camera, depth)
    assert 0.95 * bound.reference_px < std_px < 1.10 * bound.reference_px


def test_drift_selection_keeps_the_stiffest_candidate_the_held_out_data_cannot_reject() -> None:
    # paired losses of 4000 held-out detections: equal up to noise -> static (scale 0); a looser model
    # better by 5 standard errors -> that one; better by 1 standard error -> still static
    rng = np.random.default_rng(0)
    base = rng.chisquare(2, 4000) / 2
    noise = rng.normal(0.0, 0.1, 4000)
    se = float(noise.std() * np.sqrt(noise.size))
    scales = [0.0, 1.0]
    assert choose(scales, [base, base + noise]) == 0
    assert choose(scales, [base, base + noise - 5 * se / noise.size]) == 1
    assert choose(scales, [base, base + noise - 1 * se / noise.size]) == 0


def test_robust_covariance_scale_is_the_m_estimators_variance_over_gtsams_marginal() -> None:
    # Monte Carlo of a 2-D location M-estimate (J = I): its variance times N is B / A^2, and GTSAM's
    # marginal is 1 / (N E[w]); 2000 trials give the variance to 3 % (sqrt(2 / 2000))
    k = 2.3849
    rng = np.random.default_rng(1)
    z = rng.normal(size=(2000, 200, 2))
    mu = np.zeros((2000, 2))
    for _ in range(30):  # IRLS with GTSAM's Cauchy weight w(s) = 1 / (1 + s^2 / k^2)
        w = 1.0 / (1.0 + np.sum((z - mu[:, None]) ** 2, axis=2) / k**2)
        mu = np.einsum("tn,tnd->td", w, z) / w.sum(axis=1)[:, None]
    w = 1.0 / (1.0 + np.sum((z - mu[:, None]) ** 2, axis=2) / k**2)
    estimator_variance = mu.var(axis=0).mean() * 200
    gtsam_variance = 1.0 / w.mean()
    assert robust_covariance_scale("cauchy") == pytest.approx(estimator_variance / gtsam_variance, rel=0.08)
    assert robust_covariance_scale("cauchy", 1e6) == pytest.approx(1.0, abs=1e-9)  # least squares
    assert robust_covariance_scale("huber") == pytest.approx(0.959, abs=1e-3)


def test_batch_tracks_a_drift_at_least_as_well_as_the_causal_window() -> None:
    # the batch uses every frame for every frame; on a slow drift it must not lose to the causal window
    recording, _ = synthetic_recording(600, seed=1, drift=True)
    batch = GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX)
    window = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX)
    batch_errors = reference_errors_px(batch.T_cam_ecm, recording.truth.T_cam_ecm, recording)
    window_errors = frame_errors(window, recording)["handeye"]["reference_px"]
    assert rms(batch_errors[150:]) < rms(window_errors[150:])


def test_batch_estimates_the_time_offset_within_its_uncertainty() -> None:
    # 40 ms offset, no outliers; the marginal sigma is ~1 ms on 400 frames; within 4 sigma of the truth
    recording, _ = synthetic_recording(400, seed=5, time_offset_s=0.04, outlier_rate=0.0)
    diagnostics = GtsamBatchMethod().solve(recording, time_offset=True, covariance=False, sigma_px=SIGMA_PX).diagnostics
    sigma = diagnostics["time_offset_sigma_s"]
    assert 0 < sigma < 0.005
    assert abs(diagnostics["time_offset_s"] - 0.04) < 4 * sigma


def test_a_large_time_offset_is_relinearised_until_it_holds_still() -> None:
    # 250 ms, 7.5 frames: the first-order model p + delta v about zero read 234.2 +- 1.0 ms on this
    # recording (z = -16); relinearised about the estimate (the kinematics interpolated at t + delta) it
    # read 247.9 +- 1.0, and on 12 seeds z had mean -0.3 and sd 0.7
    recording, _ = synthetic_recording(400, seed=1, time_offset_s=0.25, outlier_rate=0.0)
    diagnostics = GtsamBatchMethod().solve(recording, time_offset=True, covariance=False, sigma_px=SIGMA_PX).diagnostics
    assert diagnostics["time_offset_resamples"] >= 1
    assert abs(diagnostics["time_offset_s"] - 0.25) < 4 * diagnostics["time_offset_sigma_s"]


def test_shifted_points_are_the_kinematics_a_shift_later_to_first_order() -> None:
    # a point moving on a parabola: p(t + s) interpolated between frames, and p' + delta v = p(t + delta)
    # to second order in delta - s; NaN beyond the stream and next to a missed reading
    time_s = np.arange(0.0, 1.0, 1.0 / 30.0)
    points = np.stack([time_s, time_s**2, np.zeros_like(time_s)], axis=1)[:, None, :]  # (N, 1, 3)
    points[20] = np.nan
    moved, velocities = shifted_points(points, time_s, 0.11)  # 3.3 frames
    delta = 0.12
    predicted = moved[5, 0] + delta * velocities[5, 0]
    np.testing.assert_allclose(predicted, [time_s[5] + delta, (time_s[5] + delta) ** 2, 0.0], atol=2e-3)
    missing = np.flatnonzero(np.isnan(moved[:, 0, 0]))
    np.testing.assert_array_equal(missing, [16, 17, 26, 27, 28, 29])  # t + s next to frame 20, or past the end
    same, same_velocities = shifted_points(points, time_s, 0.0)
    assert same is points and np.isfinite(same[19]).all()
    np.testing.assert_array_equal(same_velocities, central_velocities(points, time_s))


def test_gtsam_optimizer_and_own_lm_agree() -> None:
    # same graph, same minimum: poses agree to 1e-5 (rad, m), ~100x below the CRB on 80 frames (~1 mrad)
    recording, _ = synthetic_recording(80, seed=2)
    common = {"covariance": False, "select_drift": False, "sigma_px": SIGMA_PX}
    ours = GtsamBatchMethod().solve(recording, **common)
    theirs = GtsamBatchMethod().solve(recording, solver="gtsam-lm", **common)
    np.testing.assert_allclose(ours.T_cam_ecm, theirs.T_cam_ecm, atol=1e-5)


def test_batch_without_usable_detections_raises_a_degenerate_motion_error() -> None:
    recording, _ = synthetic_recording(50, seed=3)
    blank = {
        name: Keypoint(np.full_like(kp.pixels, np.nan), kp.confidence, kp.psm, kp.offset)
        for name, kp in recording.keypoints.items()
    }
    with pytest.raises(DegenerateMotionError, match="usable detections"):
        GtsamBatchMethod().solve(dataclasses.replace(recording, keypoints=blank))


def test_constant_bound_matches_the_information_of_the_detections() -> None:
    # the bound's per-frame information (truth, inliers) summed equals the PnP initialiser's information
    recording, inliers = synthetic_recording(200, seed=6)
    T = recording.truth.T_cam_ecm[0]
    points = np.concatenate([recording.points_ecm(name)[inliers[:, k]] for k, name in enumerate(recording.keypoints)])
    sigmas = np.concatenate(
        [SIGMA_PX / np.sqrt(kp.confidence[inliers[:, k]]) for k, kp in enumerate(recording.keypoints.values())]
    )
    expected = np.linalg.inv(pose_information(T, points, recording.camera, sigmas))
    bound = bounds.constant_bound(recording, SIGMA_PX, inliers)
    np.testing.assert_allclose(bound.covariance, expected, rtol=1e-8)
    # linear in sigma, exactly
    assert bounds.constant_bound(recording, 2 * SIGMA_PX, inliers).reference_px == pytest.approx(
        2 * bound.reference_px, rel=1e-10
    )


def test_smooth_drift_bound_tends_to_the_constant_bound_without_process_noise() -> None:
    # with (almost) no acceleration noise and a tight velocity prior the filter is the constant CRB
    recording, inliers = synthetic_recording(200, seed=6)
    constant = bounds.constant_bound(recording, SIGMA_PX, inliers).reference_px
    drift = bounds.smooth_drift_bound(
        recording, SIGMA_PX, np.full(6, 1e-24), inliers=inliers, prior_sigmas=np.full(6, 10.0),
        velocity_sigmas=np.full(6, 1e-12),
    )  # fmt: skip
    assert drift.filtered_px[-1] == pytest.approx(constant, rel=1e-3)
    assert np.all(np.diff(drift.filtered_px[20:]) <= 1e-9)  # information only accumulates


def test_arm_corrections_take_each_arms_kinematic_offset_and_the_hand_eye_its_common_part() -> None:
    # psm1's reported kinematics shifted by b in the ECM frame: no single hand-eye explains both arms.
    # With a correction per arm the model is X (p + b_i): the data fix b_1 - b_2 = -b and X b-shifted by
    # their mean; the shifts sum to zero (the common part is the hand-eye's), so b_1 = -b / 2, b_2 = b / 2
    # and X = X_true Trans(-b / 2). The data's precision (600 frames, 2.5 px) is ~0.1 mm: 0.3 mm is the
    # failure line
    recording, _ = synthetic_recording(600, seed=0)
    b = np.array([3.0, -2.0, 1.0]) * 1e-3
    biased = with_arm_offset(recording, "psm1", b)
    corrected = GtsamBatchMethod().solve(biased, sigma_px=SIGMA_PX, psm_correction_mm=5.0)
    b1, b2 = (np.array(corrected.diagnostics["psm_correction_mm"][psm]) * 1e-3 for psm in ("psm1", "psm2"))
    np.testing.assert_allclose(b1, -b / 2, atol=3e-4)
    np.testing.assert_allclose(b1 + b2, 0.0, atol=1e-7)
    # each shift's sigma is half the arms' difference's, which the data fix (measured 0.014-0.059 mm; the
    # priors' 5 mm / sqrt(2) was the common part's before it was held at zero), and it covers the error
    sigmas = corrected.diagnostics["psm_correction_sigma_mm"]
    sigma1, sigma2 = (np.array(sigmas[psm]) * 1e-3 for psm in ("psm1", "psm2"))
    np.testing.assert_allclose(sigma1, sigma2, rtol=1e-3)
    assert (sigma1 < 1e-4).all() and (np.abs(b1 + b / 2) < 4.0 * sigma1).all()
    shift = np.linalg.inv(recording.truth.T_cam_ecm[300]) @ corrected.T_cam_ecm[300]
    np.testing.assert_allclose(shift[:3, 3], -b / 2, atol=3e-4)
    # the estimate carries the constant shifts, and with them the tips are where they are: X (p + b_i) is
    # the truth to the data's precision (measured 0.03-0.09 mm, seeds 0-3), where the recorded kinematics
    # leave both arms |b| / 2 = 1.9 mm off
    np.testing.assert_allclose(corrected.psm_correction_m["psm1"], np.broadcast_to(b1, (600, 3)), atol=1e-6)
    placed = frame_errors(corrected, biased)["keypoints"]
    recorded = frame_errors(corrected, biased, use_psm_correction=False)["keypoints"]
    assert rms(np.concatenate([k["tip_error_mm"] for k in placed.values()])) < 0.3
    assert rms(np.concatenate([k["tip_error_mm"] for k in recorded.values()])) > 1.5
    # without corrections the hand-eye takes the arms' disagreement: its clean error is several px
    # (b projects to ~20 px at 0.1 m), with them it is the detector noise's (the bound's ~0.2 px)
    plain = GtsamBatchMethod().solve(biased, sigma_px=SIGMA_PX, covariance=False, psm_correction_auto=False)
    clean_plain = rms(frame_errors(plain, recording)["keypoints"]["psm2_tip"]["reproj_clean_px"])
    assert clean_plain > 3.0
    assert "psm_correction_mm" not in plain.diagnostics and plain.psm_correction_m is None
    # by default the start's test on the first frames finds the 3.7 mm beyond chance (chi-square far above
    # the 16.3 of two arms that agree) and the correction turns itself on, at 2 mm per arm
    automatic = GtsamBatchMethod().solve(biased, sigma_px=SIGMA_PX, covariance=False)
    assert automatic.diagnostics["psm_correction_auto_on"] and automatic.diagnostics["arm_disagreement_chi2"] > 16.3
    clean_automatic = rms(frame_errors(automatic, recording)["keypoints"]["psm2_tip"]["reproj_clean_px"])
    assert clean_automatic < 0.2 * clean_plain
    # one arm in view: its shift would be a translation of the hand-eye, so nothing is corrected
    one_arm = dataclasses.replace(biased, keypoints={"psm1_tip": biased.keypoints["psm1_tip"]})
    single = GtsamBatchMethod().solve(one_arm, sigma_px=SIGMA_PX, psm_correction_mm=5.0, covariance=False)
    assert single.psm_correction_m is None and "psm_correction_mm" not in single.diagnostics


def tip_rms_mm(estimate, recording, *, use_psm_correction: bool = True) -> float:
    keypoints = frame_errors(estimate, recording, use_psm_correction=use_psm_correction)["keypoints"].values()
    return rms(np.concatenate([k["tip_error_mm"] for k in keypoints]))


def test_the_contrast_floor_reads_the_poses_regression_on_the_shifts_off_the_graph() -> None:
    # the batch solves the linearised graph with the shifts held at each contrast direction for the poses'
    # regression on the contrasts (one elimination each): it must be each frame's joint marginal's
    # P_xc P_cc^-1, computed here directly (one joint of pose and shifts per frame, ~20 ms each)
    recording, _ = synthetic_recording(150, seed=0)
    biased = with_arm_offset(recording, "psm1", np.array([3.0, -2.0, 1.0]) * 1e-3)
    graph_settings = graph_config(GtsamBatchMethod().resolve_params({"sigma_px": SIGMA_PX}))
    shifts = {psm: np.zeros(3) for psm in ("psm1", "psm2")}
    graph, values = build_graph(
        biased, graph_settings, biased.truth.T_cam_ecm, FrameCounts(), CallbackCounters(), None, 2e-3, shifts
    )
    linear = graph.linearize(values)
    ordering = gtsam.Ordering.ColamdGaussianFactorGraph(linear)
    tree = linear.eliminateMultifrontal(ordering, gtsam.EliminateQR)
    floor = _contrast_floor(linear, ordering, tree, biased, 2e-3)
    keys = list(correction_keys(biased).values())
    basis = zero_sum_basis(len(keys))
    for t in (0, 75, 149):
        P = _joint_covariance(tree, [pose_key(t), *keys])
        expected = contrast_floor_covariance(P[:6, 6:] @ basis, basis.T @ P[6:, 6:] @ basis, 1e-3)
        assert np.abs(expected).max() > 0  # the floor is above the posterior somewhere: a term to compare
        np.testing.assert_allclose(floor[t], expected, rtol=1e-5, atol=1e-6 * np.abs(expected).max())


@pytest.mark.parametrize("estimated", [True, False])
def test_the_arms_errors_read_the_poses_response_off_the_graph(estimated: bool) -> None:
    # the batch reads the poses' response to each arm's points turned about their centroid, and (the shifts
    # not estimated) shifted, off the linearised graph (a right-hand side per move): it must be what
    # re-solving the nonlinear graph with the reported kinematics turned by 1 mrad, or shifted by 0.1 mm,
    # gives, up to the robust kernel's curvature, which the linearisation's fixed weights leave out
    # (measured 0.6-2.2 % of the largest entry)
    recording, _ = synthetic_recording(150, seed=0)
    biased = with_arm_offset(recording, "psm1", np.array([3.0, -2.0, 1.0]) * 1e-3) if estimated else recording
    settings = graph_config(GtsamBatchMethod().resolve_params({"sigma_px": SIGMA_PX}))
    correction_m, shift_sigma_m = (2e-3, 0.0) if estimated else (0.0, 2e-3)
    shifts = {psm: np.zeros(3) for psm in ("psm1", "psm2")} if estimated else None
    rows: list[tuple[int, int, int]] = []
    graph, values = build_graph(
        biased, settings, biased.truth.T_cam_ecm, FrameCounts(), CallbackCounters(), None, correction_m, shifts,
        rows=rows,
    )  # fmt: skip
    values, _ = levenberg_marquardt(graph, values, 100, rel_tol=1e-12)
    linear = graph.linearize(values)
    ordering = gtsam.Ordering.ColamdGaussianFactorGraph(linear)
    consider = _arm_errors(linear, ordering, rows, biased, shift_sigma_m)
    solved = poses(values, 150)
    solved_shifts = corrections_of(biased, values) if estimated else None
    names = tuple(biased.keypoints)

    def response(moved: Recording, step: float) -> np.ndarray:
        graph, values = build_graph(
            moved, settings, solved, FrameCounts(), CallbackCounters(), None, correction_m, solved_shifts
        )
        values, _ = levenberg_marquardt(graph, values, 100, rel_tol=1e-12)
        return se3_log(inverse(solved) @ poses(values, 150)) / step

    turns, moves = [], []
    for psm in ("psm1", "psm2"):
        used = [(t, k) for _, t, k in rows if names[k] == f"{psm}_tip"]
        centre = np.mean([biased.points_ecm(names[k])[t] for t, k in used], axis=0)
        for axis in range(3):
            turns.append(response(with_arm_turn(biased, psm, 1e-3 * np.eye(3)[axis], centre), 1e-3))
            if not estimated:
                moves.append(response(with_arm_offset(biased, psm, 1e-4 * np.eye(3)[axis]), 1e-4))
    K_turns = np.stack(turns, axis=-1)  # (N, 6, 6): d pose / d turn
    expected = ARM_ROTATION_SIGMA_RAD**2 * np.einsum("nik,njk->nij", K_turns, K_turns)
    if not estimated:
        K_shifts = np.stack(moves, axis=-1)  # (N, 6, 6): d pose / d shift
        shifts_share = shift_sigma_m**2 * np.einsum("nik,njk->nij", K_shifts, K_shifts)
        assert np.abs(shifts_share).max() > 1e-6  # the shifts move the poses by more than the detections fix them
        expected = expected + shifts_share
    assert np.abs(expected).max() > 1e-6  # the turns move the poses by more than the detections fix them
    for t in (0, 75, 149):
        np.testing.assert_allclose(consider[t], expected[t], rtol=5e-2, atol=5e-2 * np.abs(expected[t]).max())


@pytest.mark.parametrize("seed", [2, 3])
def test_on_a_preset_the_batchs_ellipsoid_allows_for_the_arms_turns(seed: int) -> None:
    # glove-suturing's arm joint offsets (0.3-1 deg in yaw and pitch) turn each arm's points about its RCM:
    # a shift, which the correction estimates, and a turn about the points' centroid, which nothing did and
    # which the hand-eye's weakly held rotation took up. The 95 % ellipsoid held the truth on 10 % and 11 %
    # of these recordings' frames from 100 (ANEES 2.8, 3.2); with the turns at 1 deg per axis: 100 %
    # (1.1, 1.3). Prostatectomy's are held less well (docs/methods/gtsam.md, *Coverage*)
    recording = simulate("glove-suturing", frames=600, seed=seed)
    estimate = GtsamBatchMethod().solve(recording)
    d2 = truth_d2(estimate, recording)
    assert np.mean(d2 <= CHI2_6_95) > 0.9


def test_on_arms_centimetres_apart_the_batch_starts_from_the_joint_fit() -> None:
    # setup-joint errors of 15 mm per arm: no single PnP pose is within the nominal check. Uncorrected
    # (the automatic correction off) the batch cannot start, and says which parameter would let it; with
    # the correction it starts from the joint fit of pose and shifts (from the nominal rig). Its tips, placed
    # with its shifts, are far nearer than the true hand-eye's with the recorded kinematics, whose error is
    # the kinematics' own (measured 0.08-0.38 of it, seeds 0-3; its hand-eye with the recorded kinematics
    # 0.72-0.99). By default the correction turns on by itself (2 mm) for arms that far apart (0.16-0.50)
    recording = simulate("glove-suturing", frames=300, seed=1, overrides=["kinematic_error.suj_translation_mm=15"])
    with pytest.raises(DegenerateMotionError, match="psm_correction_mm"):
        GtsamBatchMethod().solve(recording, psm_correction_auto=False)
    estimate = GtsamBatchMethod().solve(recording, psm_correction_mm=15.0)
    assert estimate.diagnostics["init_joint_fit"] and estimate.diagnostics["arm_disagreement_mm"] > 15.0
    truth = dataclasses.replace(estimate, T_cam_ecm=recording.truth.T_cam_ecm, online=False, psm_correction_m=None)
    assert tip_rms_mm(estimate, recording) < 0.6 * tip_rms_mm(truth, recording)
    assert tip_rms_mm(estimate, recording, use_psm_correction=False) < 1.1 * tip_rms_mm(truth, recording)
    automatic = GtsamBatchMethod().solve(recording)
    assert automatic.diagnostics["psm_correction_auto_on"] and "psm_correction_mm" in automatic.diagnostics
    assert tip_rms_mm(automatic, recording) < 0.6 * tip_rms_mm(truth, recording)


def test_frozen_instruments_are_degenerate_not_the_prior() -> None:
    # both tips held still for 300 frames (detections noisy about one pixel each): the batch returned about
    # its prior, with only its covariance (4-9 deg) saying so; tip PnP refused; both now say why
    recording, _ = synthetic_recording(300, seed=4, outlier_rate=0.0, miss_rate=0.0)
    held = {psm: np.repeat(T[:1], 300, axis=0) for psm, T in recording.T_ecm_psm.items()}
    rng = np.random.default_rng(0)
    keypoints = {
        name: dataclasses.replace(kp, pixels=kp.pixels[:1] + rng.normal(0.0, SIGMA_PX, (300, 2)))
        for name, kp in recording.keypoints.items()
    }
    frozen = dataclasses.replace(recording, T_ecm_psm=held, keypoints=keypoints, truth=None)
    for method in ("gtsam-batch", "pnp"):
        with pytest.raises(DegenerateMotionError, match="keypoints barely move .* record instrument motion"):
            get_method(method).solve(frozen)


@pytest.mark.parametrize("solver", ["lm", "gtsam-lm"])
def test_a_solve_stopped_by_its_iteration_limit_says_so(solver: str, caplog: pytest.LogCaptureFixture) -> None:
    recording, _ = synthetic_recording(150, seed=1)
    converged = GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, solver=solver).diagnostics
    assert converged["converged"] and converged["iterations"] < 100
    with caplog.at_level("WARNING", logger="handeye_opt.factorgraph.batch"):
        stopped = GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, solver=solver, max_iterations=1)
    assert not stopped.diagnostics["converged"] and stopped.diagnostics["iterations"] == 1
    assert "stopped at max_iterations=1 before converging" in caplog.text


@pytest.mark.parametrize(
    ("method", "message"),
    [("gtsam-window", "has no detections of its keypoints"), ("gtsam-batch", r"has no usable detections \(0 detected")],
)
def test_a_recording_without_detections_is_named_as_such(method: str, message: str) -> None:
    # it was sent after the nominal rig's roll ("0 of them beyond 30 deg", "fits its 0 usable detections")
    recording, _ = synthetic_recording(60, seed=0)
    blind = {
        name: dataclasses.replace(kp, pixels=np.full_like(kp.pixels, np.nan), confidence=np.zeros_like(kp.confidence))
        for name, kp in recording.keypoints.items()
    }
    with pytest.raises(DegenerateMotionError, match=message):
        get_method(method).solve(dataclasses.replace(recording, keypoints=blind))


def test_detections_of_another_resolution_are_named_not_fitted() -> None:
    # a camera of half the detector's resolution: most detections lie outside its image (the median
    # still inside the recordings' bound, so the recording is valid)
    recording, _ = synthetic_recording(200, seed=0)
    width, height = recording.camera.image_size
    half = dataclasses.replace(recording.camera, image_size=(width // 2, height // 2))
    for method in (GtsamBatchMethod(), GtsamWindowMethod()):
        with pytest.raises(DegenerateMotionError, match=rf"detections lie outside the camera's {width // 2}x"):
            method.solve(dataclasses.replace(recording, camera=half))


def test_a_recording_too_short_to_determine_the_hand_eye_is_warned_of(caplog: pytest.LogCaptureFixture) -> None:
    # 60 frames of glove-suturing: the window waits for more, the batch solved 130 px off (the nominal rig
    # is 45 px off) under a covariance 4x too small, without a word. Its PnP start's std (from the detector's
    # noise alone) is 25 px, against the window's 10
    short = simulate("glove-suturing", frames=60, seed=0)
    with caplog.at_level(logging.WARNING, logger="handeye_opt"):
        estimate = GtsamBatchMethod().solve(short, covariance=False)
    assert estimate.diagnostics["init_std_px"] > 10.0
    assert "determine the hand-eye poorly" in caplog.text and "gtsam-window waits for 10" in caplog.text
    caplog.clear()
    recording, _ = synthetic_recording(300, seed=0)
    with caplog.at_level(logging.WARNING, logger="handeye_opt"):
        estimate = GtsamBatchMethod().solve(recording, sigma_px=SIGMA_PX, covariance=False)
    assert estimate.diagnostics["init_std_px"] < 10.0 and "poorly" not in caplog.text
