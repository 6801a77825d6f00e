"""The axis / fixed-point programme (rcm-axis): exact on noise-free RCM motion, better than AX=XB on narrow motion."""

from __future__ import annotations

import numpy as np
import pytest
import rcm_narrow

from baselines.rcm import pivot_point, solve_rcm_axis, synthetic_rcm_scene
from handeye_opt.errors import DegenerateMotionError, ParameterError, ValidationError
from handeye_opt.geometry import inverse, rotation_error, translation_error

# Noise-free data: IPOPT stops at a search direction too small to take, which it reaches with the
# residuals at double-precision round-off (observed 1e-14); 1e-9 rad / 1e-9 m leaves 5 decades.
EXACT_RAD = 1e-9
EXACT_M = 1e-9


def _errors(X, scene):
    return float(rotation_error(X, scene.T_cam_ecm)), float(translation_error(X, scene.T_cam_ecm))


@pytest.mark.parametrize("mode", ["cone", "hard", "soft", "off"])
def test_noise_free_axis_along_scope_is_exact(mode):
    # the true optical axis is exactly the scope axis: every mode's constraint or prior is satisfied
    scene = synthetic_rcm_scene(20, seed=1, range_deg=10.0)
    result = solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm, axis_mode=mode)
    rot, trans = _errors(result.X, scene)
    assert rot < EXACT_RAD and trans < EXACT_M
    assert result.diagnostics["axis_angle_deg"] < 1e-6


@pytest.mark.parametrize("scope, in_kinematics", [("30up", True), ("30down", True), ("30up", False), ("30down", False)])
def test_thirty_degree_scopes_use_their_axis(scope, in_kinematics):
    # with the tilt left out of the kinematics the optical axis is 30 deg off the ECM z axis, and the
    # recording's scope_axis_ecm says so; the hard constraint then holds exactly at the truth
    scene = synthetic_rcm_scene(20, seed=2, range_deg=10.0, scope=scope, tilt_in_kinematics=in_kinematics)
    expected_tilt = 0.0 if in_kinematics else 30.0
    assert np.degrees(np.arccos(scene.scope_axis_ecm[2])) == pytest.approx(expected_tilt, abs=1e-9)
    result = solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm, axis_mode="hard")
    rot, trans = _errors(result.X, scene)
    assert rot < EXACT_RAD and trans < EXACT_M


def test_tilted_truth_inside_the_cone_is_exact():
    # 2 deg tilt < 3 deg cone: the truth is feasible and fits every residual, so it is the minimiser
    scene = synthetic_rcm_scene(20, seed=3, range_deg=10.0, tilt_deg=2.0)
    result = solve_rcm_axis(
        scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm, axis_mode="cone", axis_tol_deg=3.0
    )
    rot, trans = _errors(result.X, scene)
    assert rot < EXACT_RAD and trans < EXACT_M
    assert result.diagnostics["axis_angle_deg"] == pytest.approx(2.0, abs=1e-6)
    assert not result.diagnostics["axis_constraint_active"]


def test_tilted_truth_hard_constraint_errs_by_the_tilt_and_soft_prior_stays_within_tolerance():
    scene = synthetic_rcm_scene(20, seed=3, range_deg=10.0, tilt_deg=2.0)
    hard = solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm, axis_mode="hard")
    # the hard constraint forces the axis onto the scope axis: the estimate tilts by the true 2 deg
    assert hard.diagnostics["axis_angle_deg"] < 1e-6
    assert np.degrees(_errors(hard.X, scene)[0]) == pytest.approx(2.0, abs=0.2)
    soft = solve_rcm_axis(
        scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm, axis_mode="soft", axis_tol_deg=3.0
    )
    # noise-free residual weights dwarf one prior term: the soft answer stays at the truth, far within 3 deg
    assert np.degrees(_errors(soft.X, scene)[0]) < 1e-6


def test_cone_tighter_than_the_tilt_is_active_and_bounds_the_error():
    scene = synthetic_rcm_scene(20, seed=4, range_deg=10.0, tilt_deg=2.0)
    result = solve_rcm_axis(
        scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm, axis_mode="cone", axis_tol_deg=1.0
    )
    assert result.diagnostics["axis_angle_deg"] == pytest.approx(1.0, abs=1e-6)
    assert result.diagnostics["axis_constraint_active"]
    # the axis sits on the cone, 1 deg short of the true 2 deg: the rotation error is about that 1 deg
    assert np.degrees(_errors(result.X, scene)[0]) == pytest.approx(1.0, abs=0.2)


def test_fixed_point_residuals_are_exact_on_noise_free_data():
    scene = synthetic_rcm_scene(20, seed=5, range_deg=10.0, insertion_m=0.0)
    result = solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm, fixed_point=True)
    rot, trans = _errors(result.X, scene)
    assert rot < EXACT_RAD and trans < EXACT_M
    # without insertion the pivot is the RCM itself (DH frame 0 sits on it)
    assert np.allclose(result.diagnostics["rcm_base_m"], scene.rcm_base, atol=1e-9)
    assert result.diagnostics["fixed_point_residual_mm_rms"] < 1e-6


def test_pivot_point_is_fixed_in_the_base_with_insertion():
    scene = synthetic_rcm_scene(15, seed=6, range_deg=10.0, insertion_m=0.02)
    pivot = pivot_point(scene.T_base_ecm)
    back = np.einsum("kij,kj->ki", scene.T_base_ecm[:, :3, :3], pivot.c_ecm) + scene.T_base_ecm[:, :3, 3]
    assert np.allclose(back, pivot.p_base, atol=1e-12)
    # insertion slides the RCM along the shaft in the ECM frame: a spread of the order of +-20 mm
    assert 2.0 < pivot.spread_mm < 20.0


def test_narrow_noisy_rcm_motion_beats_every_axxb_solver():
    # 2 deg half-ranges, board noise 0.3 deg / 1 mm per axis, 1 deg true axis tilt, six seeds. Measured
    # (RMS): Park 3.3 deg / 78 px, Daniilidis 3.0 deg / 109 px, rcm-axis 1.8 deg / 66 px. The margins
    # (0.8x rotation, 0.95x reference points) are about half the observed gains, which vary ~15% by seed.
    rotation, reference = rcm_narrow.rms_errors(
        lambda s: solve_rcm_axis(s.T_base_ecm, s.T_cam_target, s.scope_axis_ecm).X
    )
    best_rotation, best_reference = rcm_narrow.best_axxb()
    assert rotation < 0.8 * best_rotation
    assert reference < 0.95 * best_reference


def test_bad_input_is_named():
    scene = synthetic_rcm_scene(10, seed=0)
    with pytest.raises(ValidationError, match="T_cam_target"):
        solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target[:5], scene.scope_axis_ecm)
    with pytest.raises(ValidationError, match="T_base_ecm.*shape"):
        solve_rcm_axis(scene.T_base_ecm[:, :3], scene.T_cam_target, scene.scope_axis_ecm)
    bad = scene.T_cam_target.copy()
    bad[4, 0, 0] = np.nan
    with pytest.raises(ValidationError, match="T_cam_target at frame 4"):
        solve_rcm_axis(scene.T_base_ecm, bad, scene.scope_axis_ecm)
    with pytest.raises(ValidationError, match="scope_axis_ecm"):
        solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, [0.0, 0.0, 0.0])
    with pytest.raises(ValidationError, match="at least 3"):
        solve_rcm_axis(scene.T_base_ecm[:2], scene.T_cam_target[:2], scene.scope_axis_ecm)
    with pytest.raises(ParameterError, match="axis_mode"):
        solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, axis_mode="tight")
    with pytest.raises(ParameterError, match="axis_tol_deg"):
        solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, axis_tol_deg=0.0)
    with pytest.raises(ParameterError, match="pairs"):
        solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, pairs="every")


def test_a_scope_axis_the_data_contradict_is_named():
    # the axis along ECM x instead of z: IPOPT converged on an X 94 deg off, warned only of a narrow range
    scene = synthetic_rcm_scene(20, seed=1, range_deg=10.0, noise_rot_deg=0.1, noise_trans_mm=0.2)
    with pytest.raises(ValidationError, match=r"no hand-eye with the optical axis within 3 deg of the scope axis"):
        solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, [1.0, 0.0, 0.0])


def test_inverted_ecm_poses_are_caught():
    # base-to-ECM given where ECM-to-base is expected: every pair stays screw congruent but no single X
    # fits; the AX=XB consistency check (median residual ratio) names it instead of answering
    scene = synthetic_rcm_scene(20, seed=1, range_deg=10.0, noise_rot_deg=0.1, noise_trans_mm=0.2)
    with pytest.raises(ValidationError, match="looks inverted"):
        solve_rcm_axis(inverse(scene.T_base_ecm), scene.T_cam_target, scene.scope_axis_ecm)
    # without the inversion check, the residual check still refuses to answer (it cannot say why)
    with pytest.raises(ValidationError, match="no hand-eye with the optical axis .* fits these poses"):
        solve_rcm_axis(inverse(scene.T_base_ecm), scene.T_cam_target, scene.scope_axis_ecm, check_inversion=False)


def test_degenerate_motion_is_named():
    # roll alone: every rotation is about the shaft, so the translation along it is free
    roll_only = synthetic_rcm_scene(12, seed=0, range_deg=0.0, roll_deg=30.0, insertion_m=0.0)
    with pytest.raises(DegenerateMotionError, match="one rotation axis"):
        solve_rcm_axis(roll_only.T_base_ecm, roll_only.T_cam_target, roll_only.scope_axis_ecm)
    # insertion alone: no rotation at all
    insertion_only = synthetic_rcm_scene(12, seed=0, range_deg=0.0, roll_deg=0.0, insertion_m=0.02)
    with pytest.raises(DegenerateMotionError, match="pure translation"):
        solve_rcm_axis(insertion_only.T_base_ecm, insertion_only.T_cam_target, insertion_only.scope_axis_ecm)
