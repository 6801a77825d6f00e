"""RCM solver inputs: poses no X explains, bad arguments, units and many poses, each named with the fix."""

from __future__ import annotations

import time

import numpy as np
import pytest

from baselines.axxb.motions import relative_motions
from baselines.rcm import pivot_point, select_congruent_pairs, solve_rcm_adjoint, solve_rcm_axis, synthetic_rcm_scene
from handeye_opt.errors import ParameterError, ValidationError
from handeye_opt.geometry import inverse

SOLVERS = {"rcm-axis": solve_rcm_axis, "rcm-adjoint": solve_rcm_adjoint}


@pytest.fixture(scope="module")
def scene():
    return synthetic_rcm_scene(20, seed=1, range_deg=10.0, noise_rot_deg=0.1, noise_trans_mm=0.2)


# -- poses no hand-eye explains ---------------------------------------------------------------------


def test_rcm_adjoint_refuses_shuffled_pairing(scene) -> None:
    # board poses shuffled against the ECM poses: rcm-adjoint answered 166 deg off with a 56 deg RMS
    # residual and no warning (on cal-rcm.h5); AX=XB and rcm-axis refuse
    perm = np.random.default_rng(0).permutation(len(scene.T_cam_target))
    with pytest.raises(ValidationError, match=r"rcm-adjoint: no hand-eye explains these poses: the median rotation"):
        solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target[perm], scene.scope_axis_ecm)


@pytest.mark.parametrize("name", SOLVERS)
def test_the_inversion_message_names_the_rcm_arguments(scene, name: str) -> None:
    # it said "T_base_hand looks inverted ... or check setup (given 'eye-in-hand')": the RCM solvers take
    # T_base_ecm and have no setup parameter
    with pytest.raises(ValidationError, match="T_base_ecm looks inverted") as info:
        SOLVERS[name](inverse(scene.T_base_ecm), scene.T_cam_target, scene.scope_axis_ecm)
    message = str(info.value)
    assert "T_base_hand" not in message and "setup" not in message
    assert "ECM-to-base" in message and "T_cam_target" in message


# -- arguments of the wrong type or out of range -------------------------------------------------------


@pytest.mark.parametrize("name", SOLVERS)
def test_poses_numpy_cannot_read_are_named(scene, name: str) -> None:
    solve = SOLVERS[name]
    with pytest.raises(ValidationError, match=r"T_base_ecm: a string"):
        solve("abc", scene.T_cam_target)
    ragged = [scene.T_base_ecm[0], scene.T_base_ecm[1][:3], scene.T_base_ecm[2]]
    with pytest.raises(ValidationError, match=r"T_base_ecm: not an array of numbers"):
        solve(ragged, scene.T_cam_target[:3])


@pytest.mark.parametrize(
    "name, axis",
    [
        (name, axis)
        for name in SOLVERS
        for axis in ("z", ["0", "0", "z"], None)
        if (name, axis) != ("rcm-adjoint", None)
    ],
)  # None is rcm-adjoint's "no axis prior"
def test_a_scope_axis_numpy_cannot_read_is_named(scene, name: str, axis) -> None:
    with pytest.raises(ValidationError, match=r"scope_axis_ecm: .*expected a non-zero direction \(3,\)"):
        SOLVERS[name](scene.T_base_ecm, scene.T_cam_target, axis)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_starts": 2.5}, r"n_starts=2.5: expected a whole number, at least 1"),
        ({"n_starts": 0}, r"n_starts=0: expected a whole number, at least 1"),
        ({"max_iter": -1}, r"max_iter=-1: expected a whole number, at least 1"),
        ({"max_iter": 0}, r"max_iter=0"),
        ({"max_iter": 10.5}, r"max_iter=10.5"),
        ({"min_rotation_deg": 180.0}, r"^min_rotation_deg=180.0: expected 0 <= min_rotation_deg < 180"),
        ({"min_rotation_deg": -1.0}, r"^min_rotation_deg=-1.0"),
        ({"min_rotation_deg": float("nan")}, r"^min_rotation_deg=nan"),
    ],
)
def test_bad_rcm_axis_parameters_are_parameter_errors(scene, kwargs: dict, match: str, capfd) -> None:
    # n_starts=2.5 was a TypeError from range(); max_iter=-1 a casadi RuntimeError with an IPOPT option
    # dump on stdout; min_rotation_deg=180 blamed max_rotation_deg=180.0, a parameter rcm-axis does not have
    with pytest.raises(ParameterError, match=match) as info:
        solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm, **kwargs)
    assert "max_rotation_deg" not in str(info.value)
    assert capfd.readouterr().out == ""


def test_whole_number_floats_are_accepted(scene) -> None:
    a = solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm, n_starts=2.0, max_iter=100.0)
    b = solve_rcm_axis(scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm, n_starts=2, max_iter=100)
    assert np.array_equal(a.X, b.X)


def test_pivot_point_validates_its_poses(scene) -> None:
    with pytest.raises(ValidationError, match=r"T_base_ecm: shape \(4, 4\), expected \(N, 4, 4\)"):
        pivot_point(scene.T_base_ecm[0])
    with pytest.raises(ValidationError, match=r"T_base_ecm: a string"):
        pivot_point("abc")
    bad = scene.T_base_ecm.copy()
    bad[2, 0, 0] = np.nan
    with pytest.raises(ValidationError, match=r"T_base_ecm at frame 2"):
        pivot_point(bad)
    # lists of poses are poses
    listed = pivot_point(scene.T_base_ecm.tolist())
    assert np.allclose(listed.p_base, pivot_point(scene.T_base_ecm).p_base)


def test_select_congruent_pairs_validates_its_motions(scene) -> None:
    motions = relative_motions(scene.T_base_ecm, scene.T_cam_target)
    with pytest.raises(ValidationError, match=r"A: shape \(4, 4\), expected \(N, 4, 4\)"):
        select_congruent_pairs(motions.A[0], motions.B[0])
    with pytest.raises(ValidationError, match=r"A has 5 motions and B 4; they must be paired row by row"):
        select_congruent_pairs(motions.A[:5], motions.B[:4])
    with pytest.raises(ValidationError, match=r"B: not an array of numbers"):
        select_congruent_pairs(motions.A[:2], [motions.B[0], motions.B[1][:3]])
    with pytest.raises(ParameterError, match=r"angle_tol_deg=-1.0: expected a positive tolerance"):
        select_congruent_pairs(motions.A, motions.B, angle_tol_deg=-1.0)
    with pytest.raises(ParameterError, match=r"k=0.0: expected a positive number of deviations"):
        select_congruent_pairs(motions.A, motions.B, k=0.0)
    listed = select_congruent_pairs(motions.A.tolist(), motions.B.tolist())
    assert np.array_equal(listed.keep, select_congruent_pairs(motions.A, motions.B).keep)


# -- units ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", SOLVERS)
def test_ecm_poses_in_millimetres_warn(scene, name: str) -> None:
    # rcm-adjoint answered 71 m off without a word; rcm-axis said to widen the yaw/pitch range
    T_base_ecm = scene.T_base_ecm.copy()
    T_base_ecm[:, :3, 3] *= 1e3
    warnings = SOLVERS[name](T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm).warnings
    assert any(w.startswith("T_base_ecm: median translation") and "millimetres" in w for w in warnings), warnings
    assert not any("widen the ECM yaw/pitch range" in w for w in warnings), warnings


@pytest.mark.parametrize("name", SOLVERS)
def test_board_poses_in_centimetres_warn(scene, name: str) -> None:
    T_cam_target = scene.T_cam_target.copy()
    T_cam_target[:, :3, 3] *= 100.0
    warnings = SOLVERS[name](scene.T_base_ecm, T_cam_target, scene.scope_axis_ecm).warnings
    assert any("translation residual" in w and "T_base_ecm and T_cam_target" in w for w in warnings), warnings
    assert not any("widen the ECM yaw/pitch range" in w for w in warnings), warnings


@pytest.mark.parametrize("name", SOLVERS)
def test_a_clean_session_does_not_warn(scene, name: str) -> None:
    assert SOLVERS[name](scene.T_base_ecm, scene.T_cam_target, scene.scope_axis_ecm).warnings == ()


# -- all pairs of many poses -------------------------------------------------------------------------


@pytest.mark.parametrize("name", SOLVERS)
def test_too_many_pairs_are_refused_before_building_them(name: str) -> None:
    poses = np.tile(np.eye(4), (10_000, 1, 1))
    start = time.perf_counter()
    with pytest.raises(ParameterError, match=rf"{name}: pairs='all' on 10000 poses makes 49,995,000 motions"):
        SOLVERS[name](poses, poses)
    assert time.perf_counter() - start < 5.0


def test_rcm_axis_has_the_tighter_bound() -> None:
    # rcm-axis keeps ~6.8 kB per motion (its residual blocks and their QR) against ~1.4 kB for AX=XB:
    # 1000 views (499,500 motions) took 27 s and 3.7 GB; rcm-adjoint (2.3 kB) 10 s and 1.5 GB
    poses = np.tile(np.eye(4), (1000, 1, 1))
    with pytest.raises(ParameterError, match=r"rcm-axis: pairs='all' on 1000 poses makes 499,500 motions"):
        solve_rcm_axis(poses, poses)
