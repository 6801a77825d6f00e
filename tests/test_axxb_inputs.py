"""AX=XB library inputs: every bad argument is a handeye_opt.errors exception naming it and the fix.

Pose stacks that numpy cannot read, parameters of the wrong type or out of the bounds the CLI's method
``Param`` s enforce, pose counts whose all-pairs motions would not fit in memory, and poses whose
translations are in the wrong unit.
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from baselines.axxb import calibrate_hand_eye, motions, ransac
from baselines.axxb.methods import ParkMethod
from baselines.axxb.synthetic import synthetic_scene
from handeye_opt.errors import DegenerateMotionError, ParameterError, ValidationError


@pytest.fixture(scope="module")
def scene():
    return synthetic_scene(10, seed=21, noise_rot_deg=0.1, noise_trans_m=5e-4)


# -- poses numpy cannot read (they escaped as ValueError from np.asarray) ---------------------------


def test_poses_given_as_a_string_are_named(scene) -> None:
    with pytest.raises(ValidationError, match=r"T_base_hand: a string \('abc'\), expected"):
        calibrate_hand_eye("abc", scene.T_cam_target)
    with pytest.raises(ValidationError, match=r"T_cam_target: a string"):
        calibrate_hand_eye(scene.T_base_hand, "abc")


def test_a_ragged_list_of_poses_is_named(scene) -> None:
    ragged = [scene.T_base_hand[0], scene.T_base_hand[1][:3]]
    with pytest.raises(ValidationError, match=r"T_base_hand: not an array of numbers .*\(N, 4, 4\)"):
        calibrate_hand_eye(ragged, scene.T_cam_target[:2])


def test_nested_lists_of_numbers_still_work(scene) -> None:
    result = calibrate_hand_eye(scene.T_base_hand.tolist(), scene.T_cam_target.tolist())
    assert np.allclose(result.X, calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target).X)


def test_no_poses_says_so(scene) -> None:
    with pytest.raises(DegenerateMotionError, match=r"^no poses: .*at least three poses"):
        calibrate_hand_eye(scene.T_base_hand[:0], scene.T_cam_target[:0])
    with pytest.raises(DegenerateMotionError, match=r"^1 pose: .*at least three poses"):
        calibrate_hand_eye(scene.T_base_hand[:1], scene.T_cam_target[:1])


# -- parameters of the wrong type -------------------------------------------------------------------


@pytest.mark.parametrize("kwargs", [{"method": ["park"]}, {"setup": ["eye-in-hand"]}, {"pairs": ["all"]}])
def test_unhashable_choices_are_parameter_errors(scene, kwargs: dict) -> None:
    (name,) = kwargs
    with pytest.raises(ParameterError, match=rf"^{name}=\[.*expected one of"):
        calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, **kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"seed": -1}, r"seed=-1: expected a whole number, at least 0"),
        ({"seed": 1.5}, r"seed=1.5: expected a whole number"),
        ({"seed": "0"}, r"seed='0': expected a whole number"),
        ({"ransac_iterations": 2.5}, r"ransac_iterations=2.5: expected a whole number, at least 1"),
        ({"ransac_iterations": 0}, r"ransac_iterations=0: expected a whole number, at least 1"),
        ({"ransac_iterations": -5}, r"ransac_iterations=-5"),
        ({"ransac_iterations": True}, r"ransac_iterations=True"),
        (
            {"ransac_threshold_deg": -1.0},
            r"ransac_threshold_deg=-1.0: expected a finite threshold of at least 1e-06 deg",
        ),
        ({"ransac_threshold_deg": 0.0}, r"ransac_threshold_deg=0.0"),
        ({"ransac_threshold_deg": float("nan")}, r"ransac_threshold_deg=nan"),
        ({"ransac_threshold_deg": float("inf")}, r"ransac_threshold_deg=inf"),
        ({"ransac_threshold_m": -0.001}, r"ransac_threshold_m=-0.001: expected a finite threshold of at least 1e-09 m"),
        ({"ransac_threshold_m": "5"}, r"ransac_threshold_m='5'"),
    ],
)
def test_bad_ransac_parameters_are_parameter_errors(scene, kwargs: dict, match: str) -> None:
    # ransac_iterations=0 and negative thresholds were blamed on the data ("raise ransac_threshold_..."),
    # seeds and fractions escaped from numpy as ValueError / TypeError
    with pytest.raises(ParameterError, match=match):
        calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, ransac=True, **kwargs)


def test_whole_number_floats_are_accepted_like_the_cli(scene) -> None:
    # Param(int) turns "200.0" into 200; the library takes 200.0 the same way
    a = calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, ransac=True, ransac_iterations=50.0, seed=np.int64(3))
    b = calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, ransac=True, ransac_iterations=50, seed=3)
    assert np.array_equal(a.X, b.X)


def test_ransac_must_be_a_bool(scene) -> None:
    # the string "no" is truthy: it ran RANSAC
    with pytest.raises(ParameterError, match=r"ransac='no': expected True or False"):
        calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, ransac="no")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"screw_tol_deg": -1.0}, r"screw_tol_deg=-1.0: expected a finite tolerance of at least 0 deg"),
        ({"screw_tol_deg": float("nan")}, r"screw_tol_deg=nan"),
        ({"screw_tol_m": -1.0}, r"screw_tol_m=-1.0: expected a finite tolerance of at least 0 m"),
        ({"screw_tol_m": float("inf")}, r"screw_tol_m=inf"),
    ],
)
def test_bad_screw_tolerances_are_parameter_errors(scene, kwargs: dict, match: str) -> None:
    # -1 said "record more poses"; nan silently disabled the gate
    with pytest.raises(ParameterError, match=match):
        calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, **kwargs)


def test_library_bounds_are_the_cli_bounds(scene) -> None:
    params = ParkMethod.params
    assert params["ransac_threshold_deg"].minimum == ransac.MIN_THRESHOLD_DEG
    assert params["ransac_threshold_mm"].minimum == ransac.MIN_THRESHOLD_MM
    assert params["ransac_iterations"].minimum == 1
    assert params["seed"].minimum == 0
    assert params["screw_tol_deg"].minimum == params["screw_tol_mm"].minimum == 0.0
    # the smallest values the CLI accepts are accepted (zero screw tolerances drop every noisy pair,
    # which is the data's problem, not the parameter's)
    with pytest.raises(DegenerateMotionError, match="not screw congruent"):
        calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, screw_tol_deg=0.0)
    with pytest.raises(DegenerateMotionError, match="RANSAC found no X"):
        calibrate_hand_eye(
            scene.T_base_hand,
            scene.T_cam_target,
            ransac=True,
            ransac_threshold_deg=ransac.MIN_THRESHOLD_DEG,
            ransac_threshold_m=1e-3 * ransac.MIN_THRESHOLD_MM,
            ransac_iterations=1,
            seed=0,
        )


# -- all pairs of many poses -------------------------------------------------------------------------


def test_too_many_pairs_are_refused_before_building_them() -> None:
    # 10,000 views: 50 million motions in one 17.9 GiB product, a numpy MemoryError traceback (CLI exit 1)
    poses = np.tile(np.eye(4), (10_000, 1, 1))
    start = time.perf_counter()
    with pytest.raises(
        ParameterError, match=r"pairs='all' on 10000 poses makes 49,995,000 motions.*pairs='consecutive'"
    ):
        calibrate_hand_eye(poses, poses)
    assert time.perf_counter() - start < 5.0


def test_the_pair_bound_admits_the_largest_real_session() -> None:
    # the ethz-asl robot-arm streams: 1687 synchronised pairs, 1.42 M motions, solved in seconds
    assert motions.motion_memory_bytes(1687, "all") < motions.MOTION_MEMORY_LIMIT_BYTES
    assert motions.motion_memory_bytes(10_000, "consecutive") < motions.MOTION_MEMORY_LIMIT_BYTES


# -- units ------------------------------------------------------------------------------------------


def test_board_poses_in_centimetres_warn() -> None:
    # a board 15 cm away in centimetres is 15 "m": below the millimetre hint (20 m), but AX=XB then fits
    # with a translation residual of metres (clean sessions: tenths of a mm; real ones up to ~20 mm)
    scene = synthetic_scene(10, seed=22, distance_m=0.15, noise_rot_deg=0.1, noise_trans_m=5e-4)
    T_cam_target = scene.T_cam_target.copy()
    T_cam_target[:, :3, 3] *= 100.0
    result = calibrate_hand_eye(scene.T_base_hand, T_cam_target)
    assert not any("millimetres" in w for w in result.warnings)
    assert any(
        "translation residual" in w and "T_base_hand and T_cam_target" in w and "centimetres" in w
        for w in result.warnings
    ), result.warnings


def test_clean_and_noisy_sessions_do_not_warn_about_units(scene) -> None:
    assert calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target).warnings == ()
    # 10 views with 3 mm of board noise: X is poorly determined (that is warned of), the units are right
    noisy = synthetic_scene(10, seed=23, noise_rot_deg=0.5, noise_trans_m=3e-3, hand_noise_rot_deg=0.1)
    warnings = calibrate_hand_eye(noisy.T_base_hand, noisy.T_cam_target).warnings
    assert not [w for w in warnings if "metres" in w], warnings


def test_millimetres_warn_once() -> None:
    # poses in mm fit with a residual in "metres" too: the millimetre hint says it, not twice
    scene = synthetic_scene(8, seed=12)
    T_base_hand, T_cam_target = scene.T_base_hand.copy(), scene.T_cam_target.copy()
    T_cam_target[:, :3, 3] *= 1e3
    warnings = calibrate_hand_eye(T_base_hand, T_cam_target).warnings
    assert [w for w in warnings if "millimetres" in w] and not [w for w in warnings if "translation residual" in w]


def test_a_rotation_the_motions_barely_determine_is_warned_of() -> None:
    # three views of an RCM session (hand rotations of a few degrees): Park was 11 deg off, with no warning
    from handeye_opt.geometry import rotation_error
    from handeye_opt.sim import simulate

    rec = simulate("calibration-rcm", seed=0)
    valid = rec.target.valid
    T_base_ecm, T_cam_target = rec.T_base_ecm[valid], rec.target.T_cam_target[valid]
    few = calibrate_hand_eye(T_base_ecm[:3], T_cam_target[:3], "park")
    (warning,) = [w for w in few.warnings if "rotation's 1-sigma" in w]
    sigma_deg = float(re.search(r"1-sigma is about ([\d.]+) deg", warning).group(1))
    # the first-order 1-sigma against the error: within 4 sigma (the error's largest axis, first order)
    assert sigma_deg > 1.0 and np.degrees(rotation_error(few.X, rec.truth.T_cam_ecm[0])) < 4 * sigma_deg
    many = calibrate_hand_eye(T_base_ecm, T_cam_target, "park")
    assert not [w for w in many.warnings if "rotation's 1-sigma" in w]


def test_a_translation_the_motions_barely_determine_is_warned_of() -> None:
    # 10 views with 3 mm of board noise: the rotation is within 0.3 deg, the translation 5.6 mm off (RMS over
    # seeds), and only the rotation was checked. The first-order 1-sigma against the error over the 15 of 20
    # seeds warned of: measured median ratio 1.3 (the estimate is a little optimistic), so within 0.7-2.5.
    from baselines.axxb.diagnostics import POORLY_DETERMINED_MM

    ratios, warned = [], 0
    for seed in range(20):
        noisy = synthetic_scene(10, seed=seed, noise_rot_deg=0.5, noise_trans_m=3e-3, hand_noise_rot_deg=0.1)
        result = calibrate_hand_eye(noisy.T_base_hand, noisy.T_cam_target, "park")
        poorly = [w for w in result.warnings if "poorly determined" in w]
        if poorly:
            (warning,) = poorly
            sigma_mm = float(re.search(r"translation's about ([\d.]+) mm", warning).group(1))
            # the message rounds to 2 digits
            assert sigma_mm >= 0.95 * POORLY_DETERMINED_MM and "translations disagree by" in warning, warning
            assert "refine_hand_eye" in warning and "record larger rotations, tens" not in warning, warning
            ratios.append(1e3 * np.linalg.norm(result.X[:3, 3] - noisy.X[:3, 3]) / sigma_mm)
            warned += 1
    assert warned >= 10 and 0.7 < np.median(ratios) < 2.5, (warned, ratios)
    # the same views with 0.5 mm of board noise: 1-sigma ~0.5 mm, no warning
    clean = synthetic_scene(10, seed=0, noise_rot_deg=0.1, noise_trans_m=5e-4)
    assert calibrate_hand_eye(clean.T_base_hand, clean.T_cam_target, "park").warnings == ()


def test_a_translation_in_another_unit_is_not_called_poorly_determined() -> None:
    # board poses in centimetres: the unit hint says so; a translation 1-sigma in those units would mislead
    scene = synthetic_scene(10, seed=22, distance_m=0.15, noise_rot_deg=0.1, noise_trans_m=5e-4)
    T_cam_target = scene.T_cam_target.copy()
    T_cam_target[:, :3, 3] *= 100.0
    warnings = calibrate_hand_eye(scene.T_base_hand, T_cam_target).warnings
    assert [w for w in warnings if "centimetres" in w] and not [w for w in warnings if "translation's about" in w]


def test_residuals_beyond_the_noise_are_warned_of() -> None:
    # the ECM rotation blocks transposed (row- against column-major): 47 deg off, residual 5.9 deg RMS,
    # under the 10 deg refusal, and no warning; the clean session's residuals are 0.1 deg
    from handeye_opt.sim import simulate

    rec = simulate("calibration-rcm", seed=0)
    valid = rec.target.valid
    T_base_ecm, T_cam_target = rec.T_base_ecm[valid], rec.target.T_cam_target[valid]
    transposed = T_base_ecm.copy()
    transposed[:, :3, :3] = T_base_ecm[:, :3, :3].transpose(0, 2, 1)
    result = calibrate_hand_eye(transposed, T_cam_target, "park")
    (warning,) = [w for w in result.warnings if "median rotation residual" in w]
    assert "rotation blocks are not transposed" in warning
    assert not [w for w in result.warnings if "rotation's 1-sigma" in w], "the residuals explain it, not the motion"
    clean = calibrate_hand_eye(T_base_ecm, T_cam_target, "park")
    assert not [w for w in clean.warnings if "median rotation residual" in w]
