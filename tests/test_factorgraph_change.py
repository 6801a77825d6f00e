"""``gtsam-window`` change detection: a jump of the true hand-eye is declared in time and followed; no false alarms."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest
from factorgraph_synthetic import synthetic_recording, window_arm_errors

from handeye_opt.errors import ParameterError
from handeye_opt.factorgraph import bounds, window
from handeye_opt.factorgraph.change import ChangeConfig, ChangeDetector
from handeye_opt.factorgraph.methods import WINDOW_PARAMS, GtsamWindowMethod
from handeye_opt.factorgraph.motion_model import RandomWalk
from handeye_opt.geometry import compose, make_transform, so3_exp, transform_points
from handeye_opt.recording import Keypoint, Truth
from handeye_opt.scoring import frame_errors

SIGMA_PX = 2.5  # the synthetic rig's detector noise (exact kinematics)
JUMP = make_transform(so3_exp(np.radians([0.0, 1.0, 1.5])), [0.003, -0.002, 0.002])  # 1.8 deg, 4.1 mm
JUMP_FRAME = 300
FRAMES = 700
DEFAULTS = ChangeConfig(
    check_frames=WINDOW_PARAMS["change_check_frames"].default,
    window_frames=WINDOW_PARAMS["change_window_frames"].default,
    consecutive_checks=WINDOW_PARAMS["change_checks"].default,
)
DETECTION_BOUND = DEFAULTS.detection_delay_bound()  # M + K C - 2 frames: 48 with the defaults
SETTLED = 100
"""Frames after the jump from which the followed estimate is scored: the detection bound plus about 50
frames (1.7 s) for the restarted window to gather data (declared 35-43 frames after the jump, seeds 5-8)."""


def with_jump(recording, frame: int):
    """The recording with the camera moved by ``JUMP`` from ``frame`` on: truth and detections follow."""
    T_true = recording.truth.T_cam_ecm.copy()
    T_true[frame:] = compose(JUMP, T_true[frame:])
    keypoints, clean = {}, {}
    for name, kp in recording.keypoints.items():
        p_cam = transform_points(recording.truth.T_cam_ecm, recording.points_ecm(name, truth=True))
        shift = recording.camera.project(transform_points(JUMP, p_cam)) - recording.camera.project(p_cam)
        shift[:frame] = 0.0
        keypoints[name] = Keypoint(kp.pixels + shift, kp.confidence, kp.psm, kp.offset)
        clean[name] = recording.truth.keypoints[name] + shift
    truth = Truth(T_cam_ecm=T_true, T_ecm_psm=recording.truth.T_ecm_psm, keypoints=clean)
    return dataclasses.replace(recording, keypoints=keypoints, truth=truth)


@pytest.fixture(scope="module")
def jumped():
    recording, inliers = synthetic_recording(FRAMES, seed=5)
    return with_jump(recording, JUMP_FRAME), inliers


def run(recording, **params):
    estimate = GtsamWindowMethod().solve(recording, **{"sigma_px": SIGMA_PX, **params})
    return frame_errors(estimate, recording)["handeye"]["reference_px"], estimate.diagnostics


def rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(values**2)))


def test_the_detection_bound_follows_from_check_period_block_and_count() -> None:
    # the first check whose block holds only post-change frames is at most M - 1 + C - 1 frames after the
    # first changed frame, then K - 1 more checks C frames apart
    assert ChangeConfig(check_frames=10, window_frames=30, consecutive_checks=2).detection_delay_bound() == 48
    assert ChangeConfig(check_frames=15, window_frames=60, consecutive_checks=3).detection_delay_bound() == 103


def test_a_jump_is_declared_within_the_bound_and_followed_to_the_noise(jumped) -> None:
    recording, inliers = jumped
    errors, diagnostics = run(recording)
    assert diagnostics["changes_detected"] == 1
    assert JUMP_FRAME <= diagnostics["last_change_frame"] <= JUMP_FRAME + DETECTION_BOUND
    assert diagnostics["change_frames"] == [diagnostics["last_change_frame"]]
    # the estimated onset (the split of least cost in the last block) is the jump within a few frames;
    # measured exact to 2 frames (frames without detections and outliers blur the split)
    assert abs(diagnostics["last_change_onset_frame"] - JUMP_FRAME) <= 5
    assert diagnostics["change_restart_failures"] == 0 and diagnostics["change_check_errors"] == 0
    # followed: from SETTLED frames after the jump on, the causal estimate has seen at least the post-jump
    # frames up to then, and the CRB of those frames (constant truth, ~1 px) is the scale of its error;
    # measured 0.4-1.2x over seeds 5-8 (later frames add data, the random walk forgets), so 3x fails a
    # restart from a wrong pose or a window still held at the old one (the jump is ~45 px here)
    start = JUMP_FRAME + SETTLED
    after = recording.slice(JUMP_FRAME, start)
    crb = bounds.constant_bound(after, SIGMA_PX, inliers[JUMP_FRAME:start]).reference_px
    assert rms(errors[start:]) < 3.0 * crb


def test_with_the_arm_correction_a_jump_restarts_the_pose_and_keeps_the_shifts(jumped) -> None:
    # the camera moves, the arms do not: after the restart the correction's pose starts again from the
    # recent data's and its shifts carry on. The kinematics are exact, so the shifts stay at their noise
    # (~0.1 mm on this rig), and the free shifts cost the pose precision (2-6 px before the jump against
    # 0.5-1.7 without them, seeds 5-7); after the jump the window is back at least to that level
    # (measured 0.4-1.2x the last 100 frames before it, seeds 5-7)
    recording, _ = jumped
    errors, diagnostics = run(recording, psm_correction_mm=2.0)
    assert diagnostics["changes_detected"] == 1 and diagnostics["psm_correction_failed_updates"] == 0
    before = rms(errors[JUMP_FRAME - 100 : JUMP_FRAME])
    assert rms(errors[JUMP_FRAME + SETTLED :]) < 2.0 * before
    for shift, sigma in zip(
        diagnostics["psm_correction_mm"].values(), diagnostics["psm_correction_sigma_mm"].values(), strict=True
    ):
        assert np.all(np.abs(shift) < 4.0 * np.array(sigma) + 0.05)


def test_after_a_restart_the_response_to_the_arms_errors_is_the_refits(jumped) -> None:
    # a declared change restarts the window from the pose fitted to the last block's detections, which
    # moves with the arms' kinematics as the start's PnP does: the restarted estimate's response to them is
    # the refit's, followed from there (it was reset to zero, so the first frames after a restart allowed
    # for no arm error). Re-running on moved kinematics must give it (the response test in
    # test_factorgraph_arm_correction, across the restart)
    recording = jumped[0].slice(0, 420)
    share, expected, _, diagnostics = window_arm_errors(recording, sigma_px=SIGMA_PX)
    assert diagnostics["changes_detected"] == 1 and not diagnostics["psm_correction_auto_on"]
    restart = diagnostics["last_change_frame"]
    after = slice(restart, None)
    relative = np.abs(share[after] - expected[after]).max(axis=(1, 2)) / np.abs(expected[after]).max(axis=(1, 2))
    assert relative[0] < 0.1 and np.median(relative) < 0.1  # measured 1-5 %, 1-3 % (seeds 5-7)


def test_without_change_detection_the_jump_is_held_out_by_the_kernel(jumped) -> None:
    # the failure the detector exists for: the Cauchy kernel rejects every post-jump detection and the
    # random walk holds the old pose, so the error stays near the jump's ~45 px on the reference points
    recording, _ = jumped
    errors, diagnostics = run(recording, change_check_frames=0)
    assert diagnostics["change_checks"] == 0 and diagnostics["changes_detected"] == 0
    assert rms(errors[JUMP_FRAME + SETTLED :]) > 20.0


@pytest.mark.parametrize(("seed", "drift"), [(0, False), (1, False), (2, True)])
def test_no_change_is_declared_on_a_constant_or_drifting_rig_with_outliers(seed, drift) -> None:
    # 5 % outliers uniform in the image, 10 % misses, 2.5 px noise: every check must pass (the window's
    # estimate keeps ~90 % of the recent detections as inliers, the collapse line is 25 %)
    recording, _ = synthetic_recording(1200, seed, drift=drift)
    _, diagnostics = run(recording)
    assert diagnostics["change_checks"] >= (1200 - 300) // DEFAULTS.check_frames  # the checks did run
    assert diagnostics["changes_detected"] == 0 and diagnostics["last_change_frame"] is None


def test_a_restart_does_not_add_the_optical_axis_prior_again(jumped, monkeypatch) -> None:
    recording, _ = jumped
    calls = []
    original = window.axis_prior

    def counting_axis_prior(*args, **kwargs):
        calls.append(args[0])
        return original(*args, **kwargs)

    monkeypatch.setattr(window, "axis_prior", counting_axis_prior)
    _, diagnostics = run(recording.slice(0, 420))
    assert diagnostics["changes_detected"] == 1
    assert len(calls) == 1  # once per stream, on the first frame of the graph


def test_change_parameters_are_validated() -> None:
    method = GtsamWindowMethod()
    with pytest.raises(ParameterError, match="change_window_frames"):
        method.resolve_params({"change_window_frames": 1})
    with pytest.raises(ParameterError, match="change_checks"):
        method.resolve_params({"change_checks": 0})
    with pytest.raises(ParameterError, match="change_inlier_fraction"):
        method.resolve_params({"change_inlier_fraction": 1.5})


@pytest.mark.parametrize("refused", [False, True])
def test_a_recent_pose_beyond_the_nominal_tolerance_is_no_verdict(jumped, refused) -> None:
    # the block's detections agree on the jumped camera, the window holds the old one (all innovations
    # outliers): with the nominal rig at the truth the fit finds the new pose and the check fails; with
    # the nominal rig 60 deg away the same fit is refused (LM from the window and RANSAC alike), as a PnP
    # start would be, so there is no verdict and no restart there (on two tips of arms centimetres apart
    # such restarts walked the window 90-180 degrees away)
    recording, _ = jumped
    T_true = recording.truth.T_cam_ecm[-1]
    T_nominal = (
        compose(make_transform(so3_exp(np.radians([0.0, 0.0, 60.0])), np.zeros(3)), T_true) if refused else T_true
    )
    detector = ChangeDetector(DEFAULTS, recording.camera, T_nominal, np.radians(30.0))
    for frame in list(recording.frames())[-DEFAULTS.window_frames :]:
        seen = np.isfinite(frame.pixels).all(axis=1)
        sigmas = np.full(int(seen.sum()), SIGMA_PX)
        arm = np.zeros(len(sigmas), dtype=np.intp)
        detector.add(
            frame.index, 1.0 / 30.0, frame.points_ecm[seen], frame.pixels[seen], sigmas, arm, np.full(len(sigmas), 99.0)
        )
    T_before = recording.truth.T_cam_ecm[0]
    check, _ = detector.check(T_before, np.diag([1e-6] * 3 + [1e-8] * 3), RandomWalk(2e-4, 2e-5))
    if refused:
        assert check is None
    else:
        assert check is not None and check.failed
        # the new pose within the fit's own 99.9 % region (chi-square(6) 22.5), the old one far outside
        for T, inside in ((T_true, True), (T_before, False)):
            d = gtsam.Pose3.Logmap(gtsam.Pose3(T).between(gtsam.Pose3(check.T_recent)))
            assert (d @ np.linalg.solve(check.covariance, d) < 22.5) == inside
