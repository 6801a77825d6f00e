"""The simulated calibration session: streams, detection rate, agreement with truth, errors, bad configs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handeye_opt.errors import ValidationError
from handeye_opt.geometry import inverse, make_transform, rotation_error, se3_log, translation_error
from handeye_opt.sim.calibration import CalibrationConfig, simulate_calibration
from handeye_opt.sim.charuco import CharucoTarget, pose_covariance
from handeye_opt.sim.kinematic_error import KinematicErrorConfig
from handeye_opt.sim.rig import Rig, RigConfig
from handeye_opt.sim.scenario import Scenario

SMALL = {"n_views": 10}


@pytest.fixture(scope="module", params=["rcm", "free"])
def session(request):
    return simulate_calibration(CalibrationConfig(motion=request.param, **SMALL), seed=4)


def true_T_cam_target(rec) -> np.ndarray:
    """``T_cam_ecm @ inv(T_base_ecm) @ T_base_target`` from the truth (exact kinematics in these sessions)."""
    T_base_target = np.array(rec.meta["calibration"]["T_base_target"])
    return rec.truth.T_cam_ecm @ inverse(rec.T_base_ecm) @ T_base_target


def test_session_is_a_valid_recording_for_axxb(session) -> None:
    rec = session.validate()
    assert rec.n_frames == SMALL["n_views"] and not rec.psms
    for stream in ("T_base_ecm", "target", "truth", "images"):
        assert rec.has(stream)
    assert rec.images.shape == (SMALL["n_views"], 360, 640)
    assert rec.camera.image_size == (1920, 1080)  # the full-resolution calibration the poses refer to
    report = rec.meta["calibration"]
    assert report["detected_views"] == int(rec.target.valid.sum())
    # the default motions keep the board (partly) in view: ChArUco finds it in nearly every view
    assert report["detected_fraction"] >= 0.8
    np.testing.assert_array_equal(rec.truth.T_cam_ecm, np.repeat(rec.truth.T_cam_ecm[:1], rec.n_frames, axis=0))


def test_detected_board_poses_agree_with_the_truth(session) -> None:
    # Each detection's error is bounded by its own first-order covariance: the corners are re-detected
    # from the recorded image, their localisation sigma measured against the true projection and
    # propagated through the PnP Jacobian; |error| < 4 sqrt(trace) per block (P < 1e-3 per view).
    rec = session
    view = rec.camera.resized(rec.images.shape[2:0:-1])
    config = rec.meta["calibration"]["config"]
    target = CharucoTarget(
        tuple(config["board_squares"]), config["board_square_m"], config["board_marker_m"], config["board_dictionary"]
    )
    T_true = true_T_cam_target(rec)
    for i in np.flatnonzero(rec.target.valid):
        detection = target.detect(np.asarray(rec.images[i]), view, min_corners=config["min_corners"])
        np.testing.assert_allclose(detection.T_cam_target, rec.target.T_cam_target[i], atol=1e-12)
        projected = view.project(detection.corners_target @ T_true[i, :3, :3].T + T_true[i, :3, 3])
        sigma = max(float(np.sqrt(np.mean((detection.pixels - projected) ** 2))), 0.02)
        assert sigma < 0.3
        covariance = pose_covariance(view, T_true[i], detection.corners_target, sigma)
        error = se3_log(rec.target.T_cam_target[i] @ inverse(T_true[i]))
        assert np.linalg.norm(error[:3]) < 4 * np.sqrt(np.trace(covariance[:3, :3])), f"view {i}"
        assert np.linalg.norm(error[3:]) < 4 * np.sqrt(np.trace(covariance[3:, 3:])), f"view {i}"


def test_same_seed_same_arrays_other_seed_other_session() -> None:
    config = CalibrationConfig(n_views=4)
    a, b = simulate_calibration(config, seed=9), simulate_calibration(config, seed=9)
    c = simulate_calibration(config, seed=10)
    assert a.images.tobytes() == b.images.tobytes()
    np.testing.assert_array_equal(a.T_base_ecm, b.T_base_ecm)
    np.testing.assert_array_equal(a.target.T_cam_target, b.target.T_cam_target)
    assert not np.allclose(a.truth.T_cam_ecm, c.truth.T_cam_ecm)


def test_ecm_joint_offsets_reach_the_reported_kinematics_only() -> None:
    errors = KinematicErrorConfig(ecm_offset_deg=1.0, ecm_insertion_offset_mm=2.0)
    scenario = Scenario(kind="calibration", calibration=CalibrationConfig(n_views=4), kinematic_error=errors)
    rec = simulate_calibration(scenario, seed=2)
    joints = rec.meta["calibration"]["ecm_joints"]
    q_true, q_measured = np.array(joints["true"]), np.array(joints["measured"])
    # the offsets are per session: the same +-1 deg (+-2 mm) on every view
    np.testing.assert_allclose(
        np.abs(q_measured - q_true), np.tile([np.radians(1.0), np.radians(1.0), 2e-3, np.radians(1.0)], (4, 1))
    )
    rig = Rig.from_config(scenario.rig)
    np.testing.assert_allclose(rec.T_base_ecm, rig.T_base_ecm(q_measured), atol=1e-12)
    # the board is seen where the TRUE kinematics put it, not where the reported ones do: three 1 deg
    # joint offsets turn the camera by ~1.7 deg and move the board by ~4 mm, while a detection is good
    # to ~0.1 deg / 0.1 mm (0.5 deg / 0.25 mm with only 6 corners near the image edge)
    T_base_target = np.array(rec.meta["calibration"]["T_base_target"])
    T_true = rec.truth.T_cam_ecm @ inverse(rig.T_base_ecm(q_true)) @ T_base_target
    T_reported = true_T_cam_target(rec)
    valid = rec.target.valid
    detected = rec.target.T_cam_target[valid]
    assert np.all(rotation_error(detected, T_true[valid]) < 0.5 * rotation_error(detected, T_reported[valid]))
    assert np.all(translation_error(detected, T_true[valid]) < 0.25 * translation_error(detected, T_reported[valid]))
    assert np.all(1e3 * translation_error(T_reported, T_true) > 1.0)


def test_scenario_camera_and_rig_are_used() -> None:
    scenario = Scenario(kind="calibration", calibration=CalibrationConfig(n_views=3, image_size=(320, 180)))
    rec = simulate_calibration(scenario, seed=0)
    assert rec.camera == scenario.camera.build() and rec.images.shape == (3, 180, 320)
    lower = Rig.from_config(RigConfig(ecm_rcm_m=(0.0, 0.0, 0.30)))
    moved = simulate_calibration(scenario, seed=0, rig=lower)
    np.testing.assert_allclose(moved.T_base_ecm[:, 2, 3] - rec.T_base_ecm[:, 2, 3], -0.13, atol=1e-9)


def test_free_motion_is_well_conditioned_rcm_motion_is_not() -> None:
    # The contrast the session exists for, with OpenCV's Park-Martin solver on the same detector:
    # free 6-DoF views recover the hand-eye to a few hundredths of a degree and mm (target poses are
    # good to ~0.1 deg / 0.05 mm per view, averaged over 16 views); the RCM's small rotations about
    # axes through one point leave the translation about 3 times less determined (measured over
    # seeds 0-4 at 40 views: 0.18 mm against 0.06 mm).
    results = {}
    for motion in ("free", "rcm"):
        rec = simulate_calibration(CalibrationConfig(motion=motion, n_views=16), seed=3, images=False)
        v = rec.target.valid
        A, B = rec.T_base_ecm[v], rec.target.T_cam_target[v]
        R, t = cv2.calibrateHandEye(
            A[:, :3, :3], A[:, :3, 3], B[:, :3, :3], B[:, :3, 3], method=cv2.CALIB_HAND_EYE_PARK
        )
        T_cam_ecm = inverse(make_transform(R, t.ravel()))
        truth = rec.truth.T_cam_ecm[0]
        results[motion] = (np.degrees(rotation_error(T_cam_ecm, truth)), 1e3 * translation_error(T_cam_ecm, truth))
    assert results["free"][0] < 0.2 and results["free"][1] < 0.5
    assert results["rcm"][1] > 2 * results["free"][1]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"motion": "spiral"}, "calibration.motion"),
        ({"n_views": 2}, "calibration.n_views"),
        ({"n_views": -5}, "calibration.n_views"),
        ({"board_squares": (1, 5)}, "calibration.board_squares"),
        ({"board_marker_m": 0.009}, "calibration.board_marker_m"),
        ({"board_dictionary": "DICT_FOO"}, "calibration.board_dictionary"),
        ({"board_squares": (12, 12)}, "holds 50 markers"),
        ({"rcm_pitch_deg": 50.0}, "calibration.rcm_pitch_deg.*pitch range"),
        ({"rcm_roll_deg": 95.0}, "calibration.rcm_roll_deg"),
        ({"ecm_insertion_m": 0.25}, "calibration.ecm_insertion_m.*insertion range"),
        ({"motion": "free", "free_translation_m": 0.08}, "calibration.free_translation_m"),
        ({"image_size": (0, 360)}, "calibration.image_size"),
        ({"board_distance_m": float("nan")}, "calibration.board_distance_m"),
        ({"min_corners": 3}, "calibration.min_corners"),
    ],
)
def test_bad_config_is_rejected_naming_the_field(kwargs: dict, message: str) -> None:
    with pytest.raises(ValidationError, match=message):
        CalibrationConfig(**kwargs)


def test_a_near_board_is_refused_for_free_motion_only_the_one_it_would_reach() -> None:
    # the rcm motion has no free translation: a 3 cm board was refused over free_translation_m's limit
    assert CalibrationConfig(motion="rcm", board_distance_m=0.03).board_distance_m == 0.03
    with pytest.raises(ValidationError, match=r"calibration.free_translation_m: 0.02 must be <= 0.015"):
        CalibrationConfig(motion="free", board_distance_m=0.03)


def test_bad_sources_are_rejected() -> None:
    with pytest.raises(ValidationError, match="expected a CalibrationConfig or a Scenario"):
        simulate_calibration({"motion": "rcm"}, seed=0)
    with pytest.raises(ValidationError, match="seed"):
        simulate_calibration(CalibrationConfig(n_views=3), seed=1.5)
    with pytest.raises(ValidationError, match="camera is str"):
        simulate_calibration(CalibrationConfig(n_views=3), seed=0, camera="dvrk-hd")
    with pytest.raises(ValidationError, match="calibration.views"):
        Scenario().with_overrides(["calibration.views=3"])


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["calibration-rcm", "calibration-free"])
def test_presets_detect_the_board_and_feed_axxb(preset: str) -> None:
    # the shipped presets (40 views) through the simulator's entry point, as the CLI runs them
    from handeye_opt.sim.simulate import simulate

    rec = simulate(preset, seed=11, images=True)
    assert rec.meta["calibration"]["detected_fraction"] >= 0.9
    # each pose to ~0.1 deg / 0.06 mm RMS (docs/calibration-session.md); 3x leaves room for a seed's spread
    assert rec.meta["calibration"]["target_rotation_error_deg_rms"] < 0.3
    assert rec.meta["calibration"]["target_translation_error_mm_rms"] < 0.2
    v = rec.target.valid
    A, B = rec.T_base_ecm[v], rec.target.T_cam_target[v]
    R, t = cv2.calibrateHandEye(A[:, :3, :3], A[:, :3, 3], B[:, :3, :3], B[:, :3, 3], method=cv2.CALIB_HAND_EYE_PARK)
    T_cam_ecm = inverse(make_transform(R, t.ravel()))
    # the measured medians (0.08 deg / 0.18 mm rcm, 0.03 deg / 0.06 mm free) with a 3x margin
    bound_deg, bound_mm = (0.25, 0.55) if preset == "calibration-rcm" else (0.1, 0.2)
    assert np.degrees(rotation_error(T_cam_ecm, rec.truth.T_cam_ecm[0])) < bound_deg
    assert 1e3 * translation_error(T_cam_ecm, rec.truth.T_cam_ecm[0]) < bound_mm
