"""``gtsam-window``: recovery of a known hand-eye, streaming equals solve, and data faults that must not raise."""

from __future__ import annotations

import copy
import dataclasses
import logging
import pickle

import numpy as np
import pytest
from factorgraph_synthetic import synthetic_recording, without_arm
from test_factorgraph_change import with_jump

from baselines.pnp import PnPMethod
from handeye_opt.errors import DegenerateMotionError, ParameterError, ValidationError
from handeye_opt.factorgraph import bounds
from handeye_opt.factorgraph.methods import GtsamBatchMethod, GtsamWindowMethod
from handeye_opt.methods.base import StreamSpec
from handeye_opt.recording import Keypoint
from handeye_opt.scoring import frame_errors, reference_errors_px
from handeye_opt.sim import simulate

FRAMES = 600
SIGMA_PX = 2.5  # the synthetic rig's detector noise; its kinematics are exact, so no model error to add


def causal_reference_px(recording, **params) -> tuple[np.ndarray, dict]:
    estimate = GtsamWindowMethod().solve(recording, **{"sigma_px": SIGMA_PX, **params})
    return frame_errors(estimate, recording)["handeye"]["reference_px"], estimate.diagnostics


def rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(values**2)))


@pytest.fixture(scope="module")
def constant():
    return synthetic_recording(FRAMES, seed=0)


@pytest.fixture(scope="module")
def constant_run(constant):
    recording, _ = constant
    return causal_reference_px(recording)


def test_recovers_a_constant_hand_eye_near_the_bound(constant, constant_run) -> None:
    # the causal estimate over the last quarter has seen at least 3/4 of the frames, so the CRB of those
    # frames is its yardstick; the static estimate is output on a constant truth, whose error in one
    # realisation is ~CRB * sqrt(chi2_6 / 6): below 1.93x with 99.9 % (measured 0.53-1.51x, seeds 0-5),
    # so 2.5x (robust kernel's efficiency and the one-step filter included) is the failure line
    recording, inliers = constant
    errors, diagnostics = constant_run
    crb = bounds.constant_bound(recording.slice(0, 450), SIGMA_PX, inliers[:450]).reference_px
    assert rms(errors[450:]) < 2.5 * crb
    assert diagnostics["update_errors"] == 0 and diagnostics["init_method"] == "pnp"


def test_tracks_a_drifting_hand_eye_near_the_posterior_bound() -> None:
    # posterior bound of a white-noise-acceleration drift (tuned to the truth's peak acceleration);
    # measured 1.05-1.34x over seeds 0-2 after the first quarter; 2x is the failure line
    recording, inliers = synthetic_recording(FRAMES, seed=1, drift=True)
    errors, _ = causal_reference_px(recording, motion_model="smooth")
    bound = bounds.smooth_drift_bound(recording, SIGMA_PX, inliers=inliers)
    assert rms(errors[150:]) < 2.0 * bound.steady_state_px(150)


def test_streaming_session_gives_the_same_estimates_as_solve(constant) -> None:
    recording, _ = constant
    short = recording.slice(0, 150)
    method = GtsamWindowMethod()
    estimate = method.solve(short, window=20, sigma_px=SIGMA_PX)
    session = method.open_session(StreamSpec.from_recording(short), window=20, sigma_px=SIGMA_PX)
    outputs = [session.update(frame) for frame in short.frames()]
    np.testing.assert_array_equal(np.stack([o.T_cam_ecm for o in outputs]), estimate.T_cam_ecm)
    np.testing.assert_array_equal(np.stack([o.T_cam_ecm_predicted for o in outputs]), estimate.T_cam_ecm_predicted)
    np.testing.assert_array_equal(np.stack([o.covariance for o in outputs]), estimate.covariance)
    leaving = [(o.smoothed_index, o.smoothed) for o in outputs if o.smoothed is not None]
    assert leaving and all(estimate.T_cam_ecm_smoothed[i] is not None for i, _ in leaving)
    for index, smoothed in leaving:
        np.testing.assert_array_equal(estimate.T_cam_ecm_smoothed[index], smoothed)
        assert index == leaving[0][0] + leaving.index((index, smoothed))  # one frame leaves per update
    # after the last frame, the frames still in the window get their smoothed estimates too
    still_in = session.finish()
    assert sorted(still_in) == list(range(130, 150)) and leaving[-1][0] == 130
    for index, smoothed in still_in.items():
        np.testing.assert_array_equal(estimate.T_cam_ecm_smoothed[index], smoothed)


def test_a_session_is_deep_copied_before_it_starts_and_refuses_copies_after(constant) -> None:
    # a shallow copy shared the smoother and counters; a started one failed inside pickle on gtsam's ISAM2
    recording, _ = constant
    frames = list(recording.slice(0, 80).frames())
    session = GtsamWindowMethod().open_session(StreamSpec.from_recording(recording), window=20, sigma_px=SIGMA_PX)
    session.update(frames[0])
    twin = copy.deepcopy(session)  # the start buffer: plain Python state
    for frame in frames[1:]:
        out, twin_out = session.update(frame), twin.update(frame)
        np.testing.assert_array_equal(out.T_cam_ecm, twin_out.T_cam_ecm)
    assert session.diagnostics()["init_frame"] is not None
    with pytest.raises(TypeError, match="started gtsam-window session cannot be pickled or copied"):
        pickle.dumps(session)
    with pytest.raises(TypeError, match="started gtsam-window session"):
        copy.deepcopy(session)
    with pytest.raises(TypeError, match=r"copy\.copy\(session\) would share the smoother"):
        copy.copy(twin)


def _with_pixels(recording, pixels_by_name):
    keypoints = {
        name: Keypoint(pixels_by_name.get(name, kp.pixels), kp.confidence, kp.psm, kp.offset)
        for name, kp in recording.keypoints.items()
    }
    return dataclasses.replace(recording, keypoints=keypoints)


def test_blackout_of_200_frames_and_outlier_burst_do_not_raise_and_recover(constant, constant_run) -> None:
    # the same recording with frames 150-349 undetected and frames 400-429 all outliers: after both the
    # estimate returns to the error of the clean run (within 2x of its last-quarter RMS, plus 0.2 px)
    recording, _ = constant
    rng = np.random.default_rng(3)
    pixels = {}
    for name, kp in recording.keypoints.items():
        px = np.array(kp.pixels)
        px[150:350] = np.nan
        px[400:430] = rng.uniform([0, 0], recording.camera.image_size, (30, 2))
        pixels[name] = px
    errors, diagnostics = causal_reference_px(_with_pixels(recording, pixels))
    clean_errors, _ = constant_run
    assert diagnostics["longest_blackout"] >= 200
    assert diagnostics["frames_without_detections"] >= 200
    # neither is a change of the hand-eye: after the blackout the kernel still holds the data, and the
    # burst's detections agree on no pose, so the change detector never restarts the smoother
    assert diagnostics["change_checks"] > 0 and diagnostics["changes_detected"] == 0
    assert np.isfinite(errors[1:]).all()
    assert rms(errors[500:]) < 2.0 * rms(clean_errors[500:]) + 0.2


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda f: {"points_ecm": f.points_ecm[1:], "pixels": f.pixels[1:], "confidence": f.confidence[1:]},
         r"points_ecm shape \(1, 3\), expected \(2, 3\).*psm1_tip, psm2_tip"),
        (lambda f: {"pixels": None}, r"pixels not real numbers, expected \(2, 2\)"),
        (lambda f: {"pixels": f.pixels + 1j}, r"pixels not real numbers, expected \(2, 2\)"),
        (lambda f: {"confidence": np.array([0.9, 5.0])}, r"confidence 5.0 of psm2_tip is outside \[0, 1\]; normalise"),
        (lambda f: {"keypoint_names": f.keypoint_names[::-1]},
         r"keypoints \('psm2_tip', 'psm1_tip'\), but the session was opened for \('psm1_tip', 'psm2_tip'\)"),
        (lambda f: {"time": None}, r"frame 0: time None, expected seconds"),
        (lambda f: {"index": None}, r"frame index None: expected the video frame's number"),
    ],
)  # fmt: skip
@pytest.mark.parametrize("psm_correction_mm", [0.0, 2.0])
def test_a_frame_unlike_the_stream_spec_is_refused_with_the_fix(constant, change, message, psm_correction_mm) -> None:
    recording, _ = constant
    session = GtsamWindowMethod().open_session(
        StreamSpec.from_recording(recording), psm_correction_mm=psm_correction_mm
    )
    frame = next(recording.frames())
    with pytest.raises(ValidationError, match=message):
        session.update(dataclasses.replace(frame, **change(frame)))
    assert session.diagnostics()["frames"] == 0, "refused before anything was counted or added"
    with pytest.raises(ValidationError, match=r"update takes a handeye_opt.Frame, not dict: iterate Recording"):
        session.update(dataclasses.asdict(frame))


def test_points_out_of_reach_and_pixels_off_the_image_are_dropped_and_counted(constant) -> None:
    # one absurd frame in the start's buffer moved the start 3-6 deg (its arms' joint fit saw it)
    recording, _ = constant
    spec = StreamSpec.from_recording(recording)
    width, _ = recording.camera.image_size
    clean = GtsamWindowMethod().open_session(spec, sigma_px=SIGMA_PX)
    faulty = GtsamWindowMethod().open_session(spec, sigma_px=SIGMA_PX)
    whole = [f.index for f in recording.frames(stop=50) if np.isfinite(f.pixels).all() and (f.confidence > 0.5).all()]
    for frame in recording.frames(stop=150):
        clean_out = clean.update(frame)
        if frame.index == whole[0]:
            frame = dataclasses.replace(frame, points_ecm=frame.points_ecm * 100.0)  # 10 m and beyond
        elif frame.index == whole[1]:
            frame = dataclasses.replace(frame, pixels=frame.pixels + [[5.0 * width, 0.0], [0.0, 0.0]])
        out = faulty.update(frame)
    diagnostics = faulty.diagnostics()
    assert diagnostics["dropped_implausible_kinematics"] == 2 and diagnostics["dropped_outside_image"] == 1
    np.testing.assert_allclose(out.T_cam_ecm, clean_out.T_cam_ecm, atol=2e-3)


def test_a_stream_in_millimetres_or_of_another_camera_is_named_not_started_on(constant, caplog) -> None:
    recording, _ = constant
    own = StreamSpec.from_recording(recording)
    small = dataclasses.replace(own, camera=dataclasses.replace(recording.camera, image_size=(160, 120)))
    for problem, spec, scale in (("in millimetres", own, 1000.0), ("outside the camera's 160x120 image", small, 1.0)):
        session = GtsamWindowMethod().open_session(spec, sigma_px=SIGMA_PX)
        for frame in recording.frames(stop=320):
            out = session.update(dataclasses.replace(frame, points_ecm=frame.points_ecm * scale))
        assert session.diagnostics()["init_frame"] is None
        assert problem in caplog.text and "has not started after 300 frames" in caplog.text
        caplog.clear()
    np.testing.assert_array_equal(out.T_cam_ecm, session._T_nominal)


def test_a_recording_without_usable_detections_is_an_error_not_the_nominal_rig(constant) -> None:
    recording, _ = constant
    unsure = {
        name: dataclasses.replace(kp, confidence=np.where(kp.detected, 0.05, 0.0))
        for name, kp in recording.keypoints.items()
    }
    with pytest.raises(
        DegenerateMotionError, match=r"never started .*: 0 of its \d+ detections usable \(\d+ below"
    ) as error:
        GtsamWindowMethod().solve(dataclasses.replace(recording, keypoints=unsure))
    assert "one instrument" not in str(error.value)  # neither arm in view


def test_a_one_frame_recording_is_counted_in_the_singular(constant) -> None:
    recording, _ = constant
    with pytest.raises(DegenerateMotionError, match=r"never started on recording '[^']*' \(1 frame\): "):
        GtsamWindowMethod().solve(recording.slice(0, 1))


def test_a_window_with_one_instrument_in_view_says_so_and_what_to_do() -> None:
    # glove-suturing seed 17 with psm2 out of view from frame 100 on: the PnP starts over the last 300
    # frames, psm1's tip alone, are determined to 15-30 px where the start wants 10 px, and the window never
    # starts. The error says why, and that init=nominal starts it (measured: tips 3.4 mm off from frame 150)
    recording = without_arm(simulate("glove-suturing", frames=900, seed=17), "psm2", 900, start=100)
    one_instrument = r"only one instrument in view in 30 or more of the last 300 frames \(psm1 in \d+, psm2 in 0\)"
    with pytest.raises(DegenerateMotionError, match=one_instrument) as error:
        GtsamWindowMethod().solve(recording)
    assert "set init=nominal" in str(error.value) and "gtsam-batch" in str(error.value)
    assert GtsamWindowMethod().solve(recording, init="nominal").diagnostics["init_frame"] == 0


def test_non_finite_frames_are_dropped_and_counted(constant) -> None:
    recording, _ = constant
    session = GtsamWindowMethod().open_session(StreamSpec.from_recording(recording), sigma_px=SIGMA_PX)
    outputs = []
    for frame in recording.frames(stop=200):
        if frame.index % 10 == 5:  # NaN kinematics, NaN confidence, NaN time
            frame = dataclasses.replace(
                frame,
                points_ecm=np.full_like(frame.points_ecm, np.nan),
                confidence=np.full_like(frame.confidence, np.nan),
                time=float("nan"),
            )
        outputs.append(session.update(frame))
    diagnostics = session.diagnostics()
    assert all(np.isfinite(o.T_cam_ecm).all() and np.isfinite(o.covariance).all() for o in outputs)
    assert diagnostics["dropped_low_confidence"] > 0  # NaN confidence fails the threshold
    assert diagnostics["dt_replaced"] >= 19  # a NaN time and the frame after it
    T_true = recording.truth.T_cam_ecm[199:200]
    assert reference_errors_px(outputs[-1].T_cam_ecm[None], T_true, recording)[0] < 5.0


@pytest.mark.parametrize("robust", ["cauchy", "huber"])
def test_linearised_reprojection_factors_equal_the_nonlinear_ones(constant, robust) -> None:
    # at the default threshold (0.1) a frame's detections enter iSAM2 as one linear factor at the
    # prediction; just below it they are GTSAM's nonlinear robust factors, which iSAM2 linearises at the
    # same point and never relinearises here (one callback per detection): the estimates must agree to
    # rounding, outliers (robust weights) and the static alternative included
    recording, _ = constant
    short = recording.slice(0, 300)
    linear = GtsamWindowMethod().solve(short, sigma_px=SIGMA_PX, robust=robust)
    nonlinear = GtsamWindowMethod().solve(short, sigma_px=SIGMA_PX, robust=robust, relinearize=0.0999)
    assert linear.diagnostics["callback_calls"] == 0
    # each nonlinear factor linearised once: no more callbacks than detections
    assert 0 < nonlinear.diagnostics["callback_calls"] <= nonlinear.diagnostics["detections_used"]
    np.testing.assert_allclose(linear.T_cam_ecm, nonlinear.T_cam_ecm, atol=1e-9)
    # to rounding of the largest entries: a cross term of the arms' errors' share cancels to 1e-8 of them
    np.testing.assert_allclose(linear.covariance, nonlinear.covariance, rtol=1e-6, atol=1e-12)
    assert linear.diagnostics["frames_static_output"] == nonlinear.diagnostics["frames_static_output"]


class _FailingOnce:
    """Stands in for the smoother and raises on the first update, as GTSAM does on a bad system."""

    def __init__(self) -> None:
        self.raised = False

    def update(self, *args):
        self.raised = True
        raise RuntimeError("Indeterminate linear system detected while working near variable x7")


@pytest.mark.parametrize("motion_model", ["smooth", "random-walk"])
def test_an_error_inside_an_update_rebuilds_from_the_last_good_state(constant, motion_model) -> None:
    recording, _ = constant
    session = GtsamWindowMethod().open_session(
        StreamSpec.from_recording(recording), motion_model=motion_model, sigma_px=SIGMA_PX
    )
    failing = _FailingOnce()
    outputs = []
    for frame in recording.frames(stop=300):
        if frame.index == 120:
            session._smoother = failing  # inject: the next update raises inside "GTSAM"
        outputs.append(session.update(frame))
    diagnostics = session.diagnostics()
    assert failing.raised and diagnostics["rebuilds"] == 1 and diagnostics["update_errors"] == 1
    assert "Indeterminate" in diagnostics["last_error"]
    # Cholesky (the random walk's elimination) that reports an indeterminate system is replaced by QR
    assert diagnostics["switched_to_qr"] is (motion_model == "random-walk")
    errors = reference_errors_px(np.stack([o.T_cam_ecm for o in outputs]), recording.truth.T_cam_ecm[:300], recording)
    # the rebuilt smoother carries on from the last state: no jump beyond the normal error level
    assert errors[121:].max() < 3.0 * max(errors[100:120].max(), 1.0)


def test_low_confidence_detections_are_dropped_and_counted(constant) -> None:
    recording, _ = constant
    short = recording.slice(0, 60)
    expected = sum(int((kp.detected & (kp.confidence < 0.5)).sum()) for kp in short.keypoints.values())
    estimate = GtsamWindowMethod().solve(short, min_confidence=0.5, sigma_px=SIGMA_PX)
    assert estimate.diagnostics["dropped_low_confidence"] == expected > 0


def test_nominal_initialisation_smooth_model_and_batch_smoother_run(constant) -> None:
    # the synthetic rig has no 180-deg ISI roll, so the nominal rig is given roll 0; each variant must
    # converge below 5 px on the reference points by the end of 200 frames, with no failed update (the batch
    # smoother's Cholesky failed on 178 of the smooth model's updates, each rebuilt, before it took QR)
    recording, _ = constant
    short = recording.slice(0, 200)
    T_true = short.truth.T_cam_ecm[-1:]
    for params in (
        {"init": "nominal"},
        {"motion_model": "smooth"},
        {"smoother": "batch", "window": 10},
        {"smoother": "batch", "window": 10, "motion_model": "smooth"},
    ):
        estimate = GtsamWindowMethod().solve(short, sigma_px=SIGMA_PX, **params)
        assert reference_errors_px(estimate.T_cam_ecm[-1:], T_true, short)[0] < 5.0, params
        assert estimate.diagnostics["update_errors"] == 0, params


def test_time_offset_is_estimated_with_its_uncertainty() -> None:
    # video 40 ms behind the kinematics. The causal window lets each frame's pose absorb part of the
    # tips' apparent displacement delta * v, which shrinks its estimate (measured 35.7 +- 1.0 ms on seed 4),
    # so it must be within 20 % + 4 sigma; gtsam-batch (test_factorgraph_batch) within 4 sigma
    recording, _ = synthetic_recording(400, seed=4, time_offset_s=0.04, outlier_rate=0.0)
    diagnostics = GtsamWindowMethod().solve(recording, time_offset=True, sigma_px=SIGMA_PX).diagnostics
    sigma = diagnostics["time_offset_sigma_s"]
    assert 0 < sigma < 0.005
    assert abs(diagnostics["time_offset_s"] - 0.04) < 0.2 * 0.04 + 4 * sigma


@pytest.mark.parametrize("seed", [0, 2])
def test_with_the_time_offset_a_lag_of_frames_is_not_taken_for_a_change(seed: int) -> None:
    # 100 ms (3 frames): the gate, the change detector and its fits scored the detections against the
    # kinematics at their own time, tips moving at tens of mm/s centimetres away, and declared 15 and 7
    # changes on these recordings (reference error from frame 300 34.5 and 15.5 px). At the offset's
    # estimate, as the factors model them: 0 of them, 0.9-3.2 px over seeds 0-7 (0.6-0.9 px at 40 ms; the
    # first-order model's error grows as the lag squared)
    recording, _ = synthetic_recording(1000, seed=seed, time_offset_s=0.1)
    estimate = GtsamWindowMethod().solve(recording, time_offset=True, sigma_px=SIGMA_PX)
    assert estimate.diagnostics["changes_detected"] <= 1
    errors = reference_errors_px(estimate.T_cam_ecm[300:], recording.truth.T_cam_ecm[300:], recording)
    assert np.sqrt(np.nanmean(errors**2)) < 5.0


def test_the_time_offset_survives_a_restart_and_no_arm_correction_takes_a_lag_for_arms_apart() -> None:
    # a restart (here the declared change of a camera moved at frame 200) re-added the offset's prior at
    # zero: 150 ms read 9-10 ms; the window's own bias (above) allows 20 %, and a 2 ms sigma. The lag itself
    # (4.5 frames) sets off no change: before the change detector scored detections at the offset's
    # estimate it declared changes at frames 115 and 225-365
    recording = with_jump(synthetic_recording(400, seed=1, time_offset_s=0.15)[0], 200)
    diagnostics = (
        GtsamWindowMethod().solve(recording, time_offset=True, sigma_px=SIGMA_PX, psm_correction_auto=False).diagnostics
    )
    assert diagnostics["changes_detected"] >= 1 and min(diagnostics["change_frames"]) >= 200
    assert diagnostics["time_offset_s"] > 0.8 * 0.15 - 4 * diagnostics["time_offset_sigma_s"]
    # the automatic arm test has no lag and read a 40 ms one as arms apart: the correction turned on and the
    # offset read 2.0 +- 1.5 ms on this recording (36.0 without it); with a time offset it does not run
    recording, _ = synthetic_recording(400, seed=12, time_offset_s=0.04)
    for method in (GtsamWindowMethod(), GtsamBatchMethod()):
        diagnostics = method.solve(recording, time_offset=True, sigma_px=SIGMA_PX).diagnostics
        assert diagnostics["psm_correction_auto_on"] is False
        assert abs(diagnostics["time_offset_s"] - 0.04) < 0.2 * 0.04 + 4 * diagnostics["time_offset_sigma_s"]


def test_bad_parameters_raise_parameter_errors_naming_them() -> None:
    method = GtsamWindowMethod()
    with pytest.raises(ParameterError, match="smoother"):
        method.resolve_params({"smoother": "ekf"})
    with pytest.raises(ParameterError, match="window"):
        method.resolve_params({"window": "1"})
    with pytest.raises(ParameterError, match="unknown parameter 'lag'"):
        method.resolve_params({"lag": 3})
    with pytest.raises(ParameterError, match=r"window=2.7: must be a whole number"):
        method.resolve_params({"window": 2.7})
    assert method.resolve_params({"window": 40.0})["window"] == 40
    assert method.resolve_params({"window": "40.0"})["window"] == 40  # as --param window=40.0 gives it
    with pytest.raises(ParameterError, match=r"window=None: give a value \(default 30\)"):
        method.resolve_params({"window": None})
    with pytest.raises(ParameterError, match=r"sigma_px=None: give a value"):
        method.resolve_params({"sigma_px": None})
    with pytest.raises(ParameterError, match=r"sigma_px='none': could not convert"):
        method.resolve_params({"sigma_px": "none"})
    # a parameter whose default is None takes it back from the command line (--param ransac_px=None)
    for text in ("None", "none", ""):
        assert PnPMethod().resolve_params({"ransac_px": text})["ransac_px"] is None
    with pytest.raises(ParameterError, match="window=1180591620717411303424: too large"):
        method.resolve_params({"window": "1180591620717411303424"})
    with pytest.raises(ParameterError, match=r"psm_correction_mm=1000000.0: must be <= 100"):
        method.resolve_params({"psm_correction_mm": 1e6})
    # a roll of 1e300 deg made the nominal rig NaN, which the window then blamed on its own estimate
    with pytest.raises(ParameterError, match=r"nominal_roll_deg=1e\+300: must be <= 360"):
        method.resolve_params({"nominal_roll_deg": 1e300})


def test_methods_are_registered_under_their_names() -> None:
    from handeye_opt.methods import get_method

    assert isinstance(get_method("gtsam-window"), GtsamWindowMethod)
    assert isinstance(get_method("gtsam-batch"), GtsamBatchMethod)
    assert get_method("gtsam-window").online and not get_method("gtsam-batch").online


def test_initialisation_retries_geometrically_while_the_pose_is_not_yet_determined() -> None:
    # 40 px residual scale: the pose needs ~100 frames to reach the 10 px acceptance; a retry waits for
    # 20 % more frames, so n frames cost at most ~log(n) / log(1.2) + 5 PnP attempts, not n
    recording, _ = synthetic_recording(400, seed=3)
    diagnostics = GtsamWindowMethod().solve(recording, sigma_px=40.0).diagnostics
    start = diagnostics["init_frame"]
    assert start is not None and start > 30
    assert diagnostics["init_attempts"] <= np.log(start) / np.log(1.2) + 5


def test_the_innovation_gate_drops_the_outliers_and_counts_them(constant) -> None:
    # uniform outliers over a 1920x1080 image land within 4 sigma (~10 px with the prediction's spread)
    # of their prediction with probability ~2e-4, inliers fall outside it with 3.4e-4 (chi2_2): after
    # the window starts, the gate drops the outliers (90 % is the failure line) and almost nothing else
    recording, inliers = constant
    estimate = GtsamWindowMethod().solve(recording, sigma_px=SIGMA_PX, gate_sigmas=4.0)
    start = estimate.diagnostics["init_frame"] + 1
    detected = np.stack([kp.detected for kp in recording.keypoints.values()], axis=1)
    outliers = int((detected & ~inliers)[start:].sum())
    assert 0.9 * outliers <= estimate.diagnostics["dropped_gated"] <= outliers + 2


def test_a_pause_in_the_stream_is_stepped_over_and_a_broken_stamp_replaced() -> None:
    # the smooth model's velocity extrapolated over a 10-minute pause sent the estimate 0.3 m away, and
    # a stamp of 1e300 s raised an OverflowError out of update
    recording, _ = synthetic_recording(450, seed=1, drift=True)
    spec = StreamSpec.from_recording(recording)
    errors = {}
    for pause_s in (0.0, 600.0):
        session = GtsamWindowMethod().open_session(spec, sigma_px=SIGMA_PX, motion_model="smooth")
        for frame in recording.frames():
            if frame.index == 200:
                session.update(dataclasses.replace(frame, time=1e300))
            out = session.update(dataclasses.replace(frame, time=frame.time + pause_s * (frame.index >= 300)))
        errors[pause_s] = reference_errors_px(out.T_cam_ecm[None], recording.truth.T_cam_ecm[-1:], recording)[0]
        diagnostics = session.diagnostics()
        assert diagnostics["dt_replaced"] == 2 and diagnostics["update_errors"] == 0  # the stamp, and the next
        assert diagnostics["long_pauses"] == int(pause_s > 0)
    assert errors[600.0] < 1.5 * errors[0.0] + 0.5


def test_a_stream_without_its_rate_at_another_rate_is_warned_of(constant, caplog) -> None:
    # without rate_hz the window counts its horizons at 30 fps: at 60 fps a live session left solve's
    # estimates from frame 304 on (up to 2.6 px), without a word
    recording, _ = constant
    fast = dataclasses.replace(recording.slice(0, 5), time=np.arange(5) / 60.0)
    for stream, warned in ((fast, True), (recording.slice(0, 5), False)):
        spec = dataclasses.replace(StreamSpec.from_recording(stream), rate_hz=None)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="handeye_opt"):
            session = GtsamWindowMethod().open_session(spec)
            for frame in stream.frames():
                session.update(frame)
        assert ("16.7 ms apart (60 fps) but its StreamSpec has no rate_hz" in caplog.text) is warned
        assert caplog.text.count("no rate_hz") == int(warned)


def test_a_window_that_never_started_names_the_arm_correction_only_for_two_arms(constant) -> None:
    # with one arm in view a shift is a translation of the hand-eye, so psm_correction_mm cannot help:
    # the message suggested it all the same
    from handeye_opt.factorgraph.methods import WINDOW_PARAMS, _never_started

    recording, _ = constant
    params = {name: param.default for name, param in WINDOW_PARAMS.items()}
    diagnostics = {
        "detections": 900, "detections_used": 900, "dropped_low_confidence": 0, "dropped_outside_image": 0,
        "dropped_implausible_kinematics": 0, "init_attempts": 34, "init_refused_nominal": 15,
    }  # fmt: skip
    first = next(iter(recording.keypoints))
    one_arm = dataclasses.replace(recording, keypoints={first: recording.keypoints[first]}, truth=None)
    assert "psm_correction_mm (e.g. 2)" in _never_started(recording, diagnostics, params)
    message = _never_started(one_arm, diagnostics, params)
    assert "psm_correction_mm" not in message and "nominal_roll_deg / nominal_tolerance_deg" in message
