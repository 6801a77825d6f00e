"""Estimates (file round trip, validation) and the one scorer (known errors, causal rule, exclusions)."""

import dataclasses

import h5py
import numpy as np
import pytest
from synthetic import synthetic_recording

from handeye_opt import Estimate, load_estimate, save_estimate, score
from handeye_opt.errors import RecordingFormatError, ValidationError
from handeye_opt.geometry import make_transform, so3_exp
from handeye_opt.scoring import frame_errors, reference_errors_px


def test_estimate_round_trip(tmp_path):
    rec = synthetic_recording(20, seed=0)
    est = Estimate(
        method="m",
        T_cam_ecm=rec.truth.T_cam_ecm,
        latency_s=np.linspace(0, 1e-3, 20),
        online=True,
        T_cam_ecm_predicted=rec.truth.T_cam_ecm,
        covariance=np.broadcast_to(np.eye(6) * 1e-6, (20, 6, 6)),
        recording=rec.name,
        params={"window": 30, "robust": "cauchy"},
        diagnostics={"dropped": 3},
    )
    back = load_estimate(save_estimate(est, tmp_path / "e.h5"))
    assert back.method == "m" and back.online and back.recording == rec.name
    assert back.params == est.params and back.diagnostics == est.diagnostics
    for name in ("T_cam_ecm", "latency_s", "T_cam_ecm_predicted", "covariance"):
        assert np.array_equal(getattr(back, name), getattr(est, name))
    assert back.T_cam_ecm_smoothed is None and back.psm_correction_m is None
    shifts = {"psm1": np.linspace(0.0, 2e-3, 60).reshape(20, 3), "psm2": np.zeros((20, 3))}
    corrected = dataclasses.replace(est, psm_correction_m=shifts)
    back = load_estimate(save_estimate(corrected, tmp_path / "c.h5")).psm_correction_m
    assert set(back) == {"psm1", "psm2"} and np.array_equal(back["psm1"], shifts["psm1"])


def test_translation_std_matches_poses_sampled_on_gtsams_tangent():
    import gtsam

    rng = np.random.default_rng(3)
    T_hat = make_transform(so3_exp([0.3, -2.9, 0.2]), [0.004, -0.011, 0.02])
    A = rng.normal(size=(6, 6)) * np.array([1e-3, 1e-3, 1e-3, 1e-4, 3e-4, 3e-5])[:, None]
    cov = A @ A.T  # correlated rotation and translation, ~0.1 deg and ~0.1 mm
    est = Estimate("m", T_hat[None], np.zeros(1), covariance=cov[None])
    xi = rng.multivariate_normal(np.zeros(6), cov, size=20000)
    t = np.array([gtsam.Pose3(T_hat).retract(x).translation() for x in xi])
    # the sample std of 20000 draws is within 1 % of the true std (3 sigma); first order adds ~1e-3
    np.testing.assert_allclose(est.translation_std_m()[0], t.std(axis=0), rtol=0.03)
    assert Estimate("m", T_hat[None], np.zeros(1)).translation_std_m() is None


def test_estimate_validation(tmp_path):
    T = np.broadcast_to(np.eye(4), (5, 4, 4))
    with pytest.raises(ValidationError, match="latency_s"):
        Estimate("m", T, np.zeros(4))
    with pytest.raises(ValidationError, match=r"covariance shape \(5, 3, 3\)"):
        Estimate("m", T, np.zeros(5), covariance=np.zeros((5, 3, 3)))
    negative = np.broadcast_to(np.eye(6), (5, 6, 6)).copy()
    negative[3, 2, 2] = -1e-4
    with pytest.raises(ValidationError, match="covariance at frame 3 is not a covariance .a negative eigenvalue"):
        Estimate("m", T, np.zeros(5), covariance=negative)
    with pytest.raises(ValidationError, match="covariance is not finite; leave it out"):
        Estimate("m", T, np.zeros(5), covariance=np.full((5, 6, 6), np.nan))
    predicted = np.array(T)
    predicted[1, 0, 3] = np.nan
    with pytest.raises(ValidationError, match="T_cam_ecm_predicted at frame 1 is partly NaN"):
        Estimate("m", T, np.zeros(5), online=True, T_cam_ecm_predicted=predicted)
    bad = np.array(T)
    bad[2, 0, 0] = 2.0
    with pytest.raises(ValidationError, match="T_cam_ecm at frame 2"):
        Estimate("m", bad, np.zeros(5))
    with pytest.raises(ValidationError, match="JSON"):
        Estimate("m", T, np.zeros(5), params={"x": object()})
    with pytest.raises(ValidationError, match=r"psm_correction_m\['psm1'\] must be \(5, 3\) shifts"):
        Estimate("m", T, np.zeros(5), psm_correction_m={"psm1": np.zeros((4, 3))})
    gap = np.zeros((5, 3))
    gap[2, 1] = np.nan
    with pytest.raises(ValidationError, match=r"psm_correction_m\['psm1'\] is not finite at frame 2"):
        Estimate("m", T, np.zeros(5), psm_correction_m={"psm1": gap})
    with pytest.raises(ValidationError, match="shifts are in metres"):
        Estimate("m", T, np.zeros(5), psm_correction_m={"psm1": np.full((5, 3), 3.0)})  # 3 mm written as 3
    with pytest.raises(ValidationError, match="must be a dict"):
        Estimate("m", T, np.zeros(5), psm_correction_m=np.zeros((5, 3)))
    in_mm = np.array(T)
    in_mm[:, :3, 3] = [12.0, -3.5, -2.8]  # a 12.8 mm hand-eye written in millimetres
    with pytest.raises(ValidationError, match="T_cam_ecm: median translation 12.81 m.*look like millimetres"):
        Estimate("m", in_mm, np.zeros(5))
    with pytest.raises(ValidationError, match="T_cam_ecm_predicted: median translation 12.81 m"):
        Estimate("m", T, np.zeros(5), online=True, T_cam_ecm_predicted=in_mm)
    eye_to_hand = np.array(T)
    eye_to_hand[:, :3, 3] = [1.5, 0.4, 2.0]  # T_cam_base of a fixed camera 2.5 m from the robot's base
    Estimate("m", eye_to_hand, np.zeros(5))
    path = save_estimate(Estimate("m", T, np.zeros(5)), tmp_path / "e.h5")
    with open(path, "r+b") as fh:  # drop the seal, as an editing tool would
        fh.write(b"\0" * 512)
    with h5py.File(path, "a") as fh:
        fh.attrs["format"] = "handeye-opt recording"
    with pytest.raises(RecordingFormatError, match="expected 'handeye-opt estimate'"):
        load_estimate(path)
    path = save_estimate(Estimate("m", T, np.zeros(5)), tmp_path / "f.h5")
    with open(path, "r+b") as fh:
        fh.write(b"\0" * 512)
    with h5py.File(path, "a") as fh:
        fh.attrs["online"] = "false"  # bool("false") is True: read so it would score a batch estimate causally
    with pytest.raises(RecordingFormatError, match="attribute 'online' is 'false', expected a boolean"):
        load_estimate(path)


def test_perfect_estimate_scores_zero_on_clean_metrics():
    rec = synthetic_recording(100, seed=1, sigma_px=0.0)
    s = score(Estimate.static("test", rec, rec.truth.T_cam_ecm[0], 0.0), rec, min_confidence=0.0)
    assert s.overall["reproj_px"].max < 1e-9
    assert s.overall["reproj_clean_px"].max < 1e-9
    assert s.overall["tip_error_mm"].max < 1e-9
    assert s.handeye["rotation_deg"].max < 1e-9 and s.handeye["translation_mm"].max < 1e-9
    assert s.handeye["reference_px"].max < 1e-9
    assert not s.causal and s.frames_scored == 100


def test_known_translation_error_gives_known_tip_error():
    rec = synthetic_recording(50, seed=2, sigma_px=0.0)
    offset = np.array([0.001, -0.002, 0.0])  # 2.236 mm in the camera frame
    T = rec.truth.T_cam_ecm[0].copy()
    T[:3, 3] += offset
    s = score(Estimate.static("test", rec, T, 0.0), rec)
    assert np.isclose(s.overall["tip_error_mm"].mean, np.linalg.norm(offset) * 1e3)
    assert np.isclose(s.overall["tip_error_mm"].std, 0.0, atol=1e-9)
    assert np.isclose(s.handeye["translation_mm"].mean, np.linalg.norm(offset) * 1e3)
    assert s.handeye["rotation_deg"].max < 1e-9
    # a pure camera-frame translation of 2.2 mm at ~12 cm depth moves tips by ~fx * 2.2e-3 / 0.12 ~ 30 px
    assert 15 < s.overall["reproj_clean_px"].mean < 60


def test_an_arm_correction_places_the_keypoints_where_the_method_puts_them():
    # psm1's recorded kinematics 3 mm off in the ECM frame: the true hand-eye with the kinematics as
    # recorded puts psm1's tip 3.7 mm off; with the correction that undoes the error exactly, 0. The
    # hand-eye's own metrics do not change, and use_psm_correction=False scores the recorded kinematics
    rec = synthetic_recording(40, seed=3, sigma_px=0.0)
    b = np.array([0.003, -0.002, 0.001])
    reported = dict(rec.T_ecm_psm)
    reported["psm1"] = reported["psm1"].copy()
    reported["psm1"][:, :3, 3] += b
    biased = dataclasses.replace(rec, T_ecm_psm=reported)
    plain = Estimate("truth", rec.truth.T_cam_ecm, np.zeros(40), recording=rec.name)
    corrected = dataclasses.replace(plain, psm_correction_m={"psm1": np.broadcast_to(-b, (40, 3))})
    as_recorded = score(plain, biased)
    assert not as_recorded.psm_corrected
    np.testing.assert_allclose(as_recorded.keypoints["psm1_tip"]["tip_error_mm"].mean, np.linalg.norm(b) * 1e3)
    assert as_recorded.keypoints["psm2_tip"]["tip_error_mm"].max < 1e-9
    placed = score(corrected, biased)
    assert placed.psm_corrected
    for metric in ("tip_error_mm", "reproj_clean_px", "reproj_px"):
        assert placed.overall[metric].max < 1e-6
    assert placed.handeye == as_recorded.handeye
    assert score(corrected, biased, use_psm_correction=False).overall == as_recorded.overall
    elsewhere = dataclasses.replace(plain, psm_correction_m={"psm3": np.zeros((40, 3))})
    with pytest.raises(ValidationError, match=r"corrects arms \['psm3'\] that recording"):
        score(elsewhere, biased)


def test_reference_points_see_rotation_error():
    rec = synthetic_recording(10, seed=3)
    dT = make_transform(so3_exp([0.0, 0.0, 1e-3]), np.zeros(3))
    err = reference_errors_px(rec.truth.T_cam_ecm @ dT, rec.truth.T_cam_ecm, rec)
    assert err.shape == (10,) and (err > 0.1).all()


def test_low_confidence_detections_are_excluded_and_counted():
    rec = synthetic_recording(200, seed=4)
    est = Estimate.static("test", rec, rec.truth.T_cam_ecm[0], 0.0)
    s = score(est, rec, min_confidence=0.75)
    for name, kp in rec.keypoints.items():
        low = int((kp.detected & (kp.confidence < 0.75)).sum())
        assert s.keypoints[name]["low_confidence_excluded"] == low
        assert s.keypoints[name]["reproj_px"].n == int(kp.detected.sum()) - low
        assert s.keypoints[name]["not_detected"] == int((~kp.detected).sum())


def test_causal_scoring_uses_the_prediction_or_the_previous_frame():
    rec = synthetic_recording(30, seed=5, sigma_px=0.0)
    T_true = rec.truth.T_cam_ecm
    wrong = np.array(T_true)
    wrong[:, :3, 3] += [0.01, 0.0, 0.0]
    # an online estimate that is right "after" each frame but whose prediction is wrong scores badly
    est = Estimate("m", T_true, np.zeros(30), online=True, T_cam_ecm_predicted=wrong)
    s = score(est, rec)
    assert s.causal and np.isclose(s.handeye["translation_mm"].mean, 10.0)
    assert score(est, rec, causal=False).handeye["translation_mm"].max < 1e-9
    # without a prediction, frame t is scored with the estimate after frame t-1; frame 0 is unscored
    T_seq = np.array(T_true)
    T_seq[:, 0, 3] += np.arange(30) * 1e-3
    est = Estimate("m", T_seq, np.zeros(30), online=True)
    errors = frame_errors(est, rec)
    assert np.isnan(errors["handeye"]["translation_mm"][0])
    assert np.allclose(errors["handeye"]["translation_mm"][1:], np.arange(29) * 1.0)


def test_frame_count_mismatch_is_an_error():
    rec = synthetic_recording(30, seed=6)
    with pytest.raises(ValidationError, match="has 10 frames but recording"):
        score(Estimate.static("test", rec[:10], np.eye(4), 0.0), rec)


def test_score_refuses_swapped_arguments_an_invalid_recording_and_a_bad_threshold():
    rec = synthetic_recording(30, seed=6)
    est = Estimate.static("test", rec, np.eye(4), 0.0)
    with pytest.raises(ValidationError, match=r"got \(Recording, Estimate\); pass the method's Estimate first"):
        score(rec, est)
    for threshold in (float("nan"), 2.0, -0.1):
        with pytest.raises(ValidationError, match="min_confidence=.*in \\[0, 1\\]"):
            score(est, rec, min_confidence=threshold)
    conf = rec.keypoints["psm1_tip"].confidence.copy()
    conf[3] = 7.0
    bad = dataclasses.replace(
        rec, keypoints={**rec.keypoints, "psm1_tip": dataclasses.replace(rec.keypoints["psm1_tip"], confidence=conf)}
    )
    with pytest.raises(ValidationError, match="psm1_tip/confidence at frame 3: 7.0 is outside"):
        score(est, bad)


def test_score_without_truth_has_detection_metrics_only():
    rec = dataclasses.replace(synthetic_recording(30, seed=7), truth=None)
    s = score(Estimate.static("test", rec, np.eye(4), 0.0), rec)
    assert set(s.overall) == {"reproj_px"} and s.handeye == {}


def test_points_behind_the_camera_are_counted_not_silently_left_out(caplog):
    # the truth flipped half a turn about the camera's x axis in the second half: its reference points and
    # tips fall behind the camera, and the reference metric used to report 0.00 px over the first half alone
    rec = synthetic_recording(20, seed=0)
    T = np.array(rec.truth.T_cam_ecm)
    T[10:] = make_transform(so3_exp([np.pi, 0.0, 0.0]), [0.0, 0.0, 0.0]) @ T[10:]
    s = score(Estimate("m", T, np.zeros(20), recording=rec.name), rec)
    assert s.handeye["reference_px"].n == 10 and s.handeye["reference_px"].max < 1e-9
    truth = score(Estimate("m", rec.truth.T_cam_ecm, np.zeros(20)), rec)
    assert s.unprojected["reference_frames"] == 10 and truth.unprojected["reference_frames"] == 0
    # this rig's psm1 tip is behind the true camera (never detected); flipped, psm2's is instead, and
    # psm1's lands far out of view (beyond the distortion model's range) in the flipped frames
    assert [(k["behind_camera"], k["outside_model"]) for k in s.keypoints.values()] == [(10, 10), (10, 1)]
    assert s.unprojected["keypoint_points"] == 31
    assert [k["behind_camera"] for k in truth.keypoints.values()] == [20, 0]


def test_latency_counts_the_frames_from_the_start_and_another_recording_is_warned_of(caplog):
    rec = synthetic_recording(20, seed=0)
    latency = np.r_[np.full(15, 1e-5), np.full(5, 1e-3)]  # 15 buffered frames, then the estimates
    est = Estimate("m", rec.truth.T_cam_ecm, latency, online=True, recording="other", diagnostics={"init_frame": 15})
    s = score(est, rec)
    assert s.latency_ms.n == 5 and s.latency_ms.median == pytest.approx(1.0)
    assert est.summary()["latency_ms"]["median"] == pytest.approx(1.0)
    assert est.summary()["latency_ms"]["total_s"] == pytest.approx(15e-5 + 5e-3)
    assert f"estimate 'm' was made on recording 'other', scored here on '{rec.name}'" in caplog.text


def test_projections_beyond_the_distortion_models_range_are_left_out_and_counted():
    # a tip 100 mm off along -z under a barrel-distorted camera: its pixel error came out 1.5e24 px, one frame
    # dominating any mean; beyond the model's fold the polynomial means nothing
    rec = synthetic_recording(20, seed=0)
    camera = dataclasses.replace(rec.camera, dist=np.array([-0.4044, 0.5816, 0.0, 0.0, -0.2155]))
    rec = dataclasses.replace(rec, camera=camera)
    T = np.array(rec.truth.T_cam_ecm)
    T[:, 2, 3] -= 0.115
    s = score(Estimate("m", T, np.zeros(20)), rec)
    finite = [k["reproj_clean_px"].max for k in s.keypoints.values() if k["reproj_clean_px"].n]
    assert all(v < 1e5 for v in finite), finite
    assert s.unprojected["keypoint_points"] > 0 and s.unprojected["reference_frames"] > 0
    assert camera.model_radius == pytest.approx(1.298, abs=2e-3)
