"""The adjoint solver (rcm-adjoint): exact on noise-free data, screw-congruence selection, narrow motion."""

from __future__ import annotations

import numpy as np
import pytest
import rcm_narrow

from baselines.axxb.motions import relative_motions
from baselines.rcm import select_congruent_pairs, solve_rcm_adjoint, synthetic_rcm_scene
from handeye_opt.errors import DegenerateMotionError, ParameterError, ValidationError
from handeye_opt.geometry import inverse, make_transform, rotation_error, so3_exp, translation_error

# Closed form (SVD + least squares) on noise-free twists: round-off only (observed ~1e-14).
EXACT_RAD = 1e-9
EXACT_M = 1e-9


@pytest.mark.parametrize("with_prior", [True, False])
@pytest.mark.parametrize("tilt_deg", [0.0, 2.0])
def test_noise_free_is_exact_with_or_without_the_prior(with_prior, tilt_deg):
    # the prior's weight is the motions' residual variance over tol^2: zero on noise-free data, so
    # even a tilted truth is recovered exactly
    scene = synthetic_rcm_scene(20, seed=1, range_deg=10.0, tilt_deg=tilt_deg)
    axis = scene.scope_axis_ecm if with_prior else None
    result = solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, axis)
    assert rotation_error(result.X, scene.T_cam_ecm) < EXACT_RAD
    assert translation_error(result.X, scene.T_cam_ecm) < EXACT_M
    assert result.diagnostics["n_not_congruent"] == 0


def test_thirty_degree_scope_axis_outside_the_kinematics_is_exact():
    scene = synthetic_rcm_scene(20, seed=2, range_deg=10.0, scope="30down", tilt_in_kinematics=False)
    result = solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm)
    assert rotation_error(result.X, scene.T_cam_ecm) < EXACT_RAD
    assert result.diagnostics["axis_angle_deg"] < 1e-6


def _corrupted_scene(seed: int):
    """Noisy scene (0.05 deg / 0.1 mm) with views 3 and 11 moved by 4 deg and 4 mm (wrong board poses)."""
    scene = synthetic_rcm_scene(20, seed=seed, range_deg=10.0, noise_rot_deg=0.05, noise_trans_mm=0.1)
    T_cam_target = scene.T_cam_target.copy()
    for view, axis in ((3, [1.0, 0.0, 0.0]), (11, [0.0, 1.0, 0.0])):
        T_cam_target[view] = (
            make_transform(so3_exp(np.deg2rad(4.0) * np.array(axis)), [0.004, 0.0, 0.0]) @ T_cam_target[view]
        )
    return scene, T_cam_target


def test_screw_congruence_rejects_corrupted_pairs():
    scene, T_cam_target = _corrupted_scene(seed=3)
    motions = relative_motions(scene.T_base_ecm, T_cam_target)
    selection = select_congruent_pairs(motions.A, motions.B)
    corrupted = np.isin(motions.i, [3, 11]) | np.isin(motions.j, [3, 11])
    # a 4 deg / 4 mm error changes the angle and the pitch of most pairs it touches by degrees and
    # millimetres, 10-100x the automatic tolerances (3 robust sigmas of 0.07 deg / 0.1 mm noise)
    assert selection.keep[corrupted].mean() < 0.15
    # clean pairs: 3 robust sigmas, two tests -> ~1% lost, allow 5%
    assert selection.keep[~corrupted].mean() > 0.95


def test_selection_repairs_the_estimate():
    scene, T_cam_target = _corrupted_scene(seed=3)
    clean = solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, None)
    selected = solve_rcm_adjoint(scene.T_base_ecm, T_cam_target, None)
    everything = solve_rcm_adjoint(scene.T_base_ecm, T_cam_target, None, angle_tol_deg=180.0, pitch_tol_mm=1e6)
    err_selected = np.degrees(rotation_error(selected.X, scene.T_cam_ecm))
    err_all = np.degrees(rotation_error(everything.X, scene.T_cam_ecm))
    err_clean = np.degrees(rotation_error(clean.X, scene.T_cam_ecm))
    assert everything.diagnostics["n_not_congruent"] == 0
    assert selected.diagnostics["n_not_congruent"] > 0.8 * 36  # 2 corrupted views touch 36 of the 190 pairs
    # the selected answer loses two views' worth of pairs and keeps the few corrupted pairs whose angle
    # and pitch the corruption hardly moved: measured 1.4-1.5x the uncorrupted error over seeds 3-5;
    # keeping every pair is 15-30x worse
    assert err_selected < 2.0 * err_clean
    assert err_all > 10.0 * err_selected


def test_consecutive_pairs_are_not_gated_unless_tolerances_are_given():
    # each consecutive motion is the only link between its views: on clean simulated sessions the
    # automatic gate dropped 16 % of them, costing 0.63 against 0.24 deg RMS (seeds 0-3)
    scene = synthetic_rcm_scene(20, seed=5, range_deg=10.0, noise_rot_deg=0.05, noise_trans_mm=0.1)
    plain = solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, None, pairs="consecutive")
    assert plain.diagnostics["n_not_congruent"] == 0 and plain.diagnostics["angle_tol_deg"] is None
    motions = relative_motions(scene.T_base_ecm, scene.T_cam_target, pairs="consecutive")
    median_deg = float(np.median(np.abs(select_congruent_pairs(motions.A, motions.B).angle_diff_deg)))
    given = dict(pairs="consecutive", angle_tol_deg=median_deg)  # a tolerance given is applied: half go
    gated = solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, None, **given)
    assert gated.diagnostics["angle_tol_deg"] == median_deg and gated.diagnostics["n_not_congruent"] >= 9
    assert solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, None).diagnostics["angle_tol_deg"] > 0


def test_fixed_tolerances_are_applied():
    scene = synthetic_rcm_scene(10, seed=4, range_deg=10.0)
    motions = relative_motions(scene.T_base_ecm, scene.T_cam_target)
    selection = select_congruent_pairs(motions.A, motions.B, angle_tol_deg=0.5, pitch_tol_mm=0.2)
    assert selection.angle_tol_deg == 0.5 and selection.pitch_tol_mm == 0.2
    assert selection.keep.all()  # noise-free pairs are exactly congruent


def test_narrow_noisy_rcm_motion_beats_every_axxb_solver():
    # the same 2 deg / 0.3 deg / 1 mm sessions as the rcm-axis test. Measured (RMS over 6 seeds):
    # rotation: best AX=XB 2.96 deg (Daniilidis), rcm-adjoint 1.93 deg (the scope-axis prior);
    # reference points: best AX=XB 78 px (Park), rcm-adjoint 55 px (the working point). The margins
    # (0.8x, 0.9x) are about half the observed gains.
    rotation, reference = rcm_narrow.rms_errors(
        lambda s: solve_rcm_adjoint(s.T_base_ecm, s.T_cam_target, s.scope_axis_ecm).X
    )
    best_rotation, best_reference = rcm_narrow.best_axxb()
    assert rotation < 0.8 * best_rotation
    assert reference < 0.9 * best_reference


def test_bad_input_is_named():
    scene = synthetic_rcm_scene(10, seed=0)
    with pytest.raises(ValidationError, match="paired row by row"):
        solve_rcm_adjoint(scene.T_base_ecm[:-1], scene.T_cam_target)
    with pytest.raises(ValidationError, match="scope_axis_ecm"):
        solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, [np.nan, 0.0, 1.0])
    with pytest.raises(ParameterError, match="angle_tol_deg"):
        solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, angle_tol_deg=-1.0)
    with pytest.raises(ParameterError, match="congruence_k"):
        solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, congruence_k=0.0)


def test_inverted_ecm_poses_are_caught():
    # base-to-ECM given where ECM-to-base is expected: every pair stays screw congruent but no single X
    # fits; the AX=XB consistency check (median residual ratio) names it instead of answering
    scene = synthetic_rcm_scene(20, seed=1, range_deg=10.0, noise_rot_deg=0.1, noise_trans_mm=0.2)
    with pytest.raises(ValidationError, match="looks inverted"):
        solve_rcm_adjoint(inverse(scene.T_base_ecm), scene.T_cam_target, scene.scope_axis_ecm)
    # without the inversion check, the residual check (AX=XB's, as rcm-axis has) still refuses to answer
    with pytest.raises(ValidationError, match="rcm-adjoint: no hand-eye explains these poses"):
        solve_rcm_adjoint(inverse(scene.T_base_ecm), scene.T_cam_target, scene.scope_axis_ecm, check_inversion=False)


def test_degenerate_motion_is_named():
    roll_only = synthetic_rcm_scene(12, seed=0, range_deg=0.0, roll_deg=30.0, insertion_m=0.0)
    with pytest.raises(DegenerateMotionError, match="one rotation axis"):
        solve_rcm_adjoint(roll_only.T_base_ecm, roll_only.T_cam_target, roll_only.scope_axis_ecm)
    still = synthetic_rcm_scene(12, seed=0, range_deg=0.0, roll_deg=0.0, insertion_m=0.02)
    with pytest.raises(DegenerateMotionError, match="pure translation"):
        solve_rcm_adjoint(still.T_base_ecm, still.T_cam_target, still.scope_axis_ecm)


def _transposed_board_rotations(scene):
    T = scene.T_cam_target.copy()
    T[:, :3, :3] = np.swapaxes(T[:, :3, :3], 1, 2)  # row- against column-major
    return T


def test_poses_no_hand_eye_fits_well_are_warned_of_as_by_the_axxb_solvers(caplog):
    # the board's rotation blocks transposed (or, on the simulated session, the views paired one off): the
    # answer was 56-160 deg (7-17 deg) off with no warning, where the AX=XB solvers warn of the residual
    # on 5 deg of yaw and pitch the median residual is 5.9-6.6 deg (warned); on 20 deg, 29 deg (refused)
    scene = synthetic_rcm_scene(20, seed=1, range_deg=5.0, noise_rot_deg=0.05, noise_trans_mm=0.1)
    clean = solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm)
    assert clean.warnings == ()
    result = solve_rcm_adjoint(scene.T_base_ecm, _transposed_board_rotations(scene), scene.scope_axis_ecm)
    assert rotation_error(result.X, scene.T_cam_ecm) > np.radians(3.0)
    assert any("X is likely wrong" in w for w in result.warnings), result.warnings


def test_an_optical_axis_far_outside_its_prior_is_warned_of():
    # the recording says a straight scope, the camera looks 30 deg down: the data overrule the 3-deg prior
    scene = synthetic_rcm_scene(20, seed=2, range_deg=10.0, scope="30down", tilt_in_kinematics=False)
    result = solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, np.array([0.0, 0.0, 1.0]))
    assert result.diagnostics["axis_angle_deg"] > 25.0
    assert any("the optical axis ends" in w and "rig/scope_axis_ecm" in w for w in result.warnings), result.warnings


def test_too_few_views_are_warned_of_as_poorly_determined():
    # 3 views of the simulated session: 4.7 deg off, with no warning; the first-order 1-sigma said 5.2 deg
    scene = synthetic_rcm_scene(3, seed=1, range_deg=3.0, noise_rot_deg=0.1, noise_trans_mm=0.2)
    result = solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm)
    assert any("rcm-adjoint: X is poorly determined" in w for w in result.warnings), result.warnings
    many = synthetic_rcm_scene(30, seed=1, range_deg=15.0, noise_rot_deg=0.1, noise_trans_mm=0.2)
    assert solve_rcm_adjoint(many.T_base_ecm, many.T_cam_target, many.scope_axis_ecm).warnings == ()
