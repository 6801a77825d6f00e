"""The adjoint-transformation hand-eye: twists related by the adjoint of X, with screw-congruence pair selection.

``A = X B X^-1`` makes the twists ``xi = log(T) = [omega, v]`` of the motions satisfy
``xi_A = Ad(X) xi_B`` with ``Ad(X) = [[R, 0], [[t]x R, R]]``, that is::

    omega_A = R omega_B                              (rotation)
    v_A - R v_B = [t]x R omega_B = -[omega_A]x t     (translation, linear in t given R)

The rotation is the weighted orthogonal Procrustes solution of the first line (SVD; small motions
weigh less because their twists are short), the translation the least-squares solution of the second
with ``omega_A = R omega_B`` taken from the kinematics side, solved at the working point: the twists'
``v`` depend on where they are expressed, and at the ECM origin the nearly unobserved offset along the
shaft spoils ``t``; so the motions are re-centred, ``A' = P^-1 A P`` and ``B' = Q^-1 B Q`` with ``P``
the translation to the board's mean position in the camera and ``Q`` to its image under a first solve,
and ``X = P X' Q^-1`` (conjugation keeps the rotations, angles and pitches). Optionally the scope axis enters the
rotation as one more correspondence ``R a = e_z`` whose weight is the ratio of the motions' residual
variance to ``axis_tol_deg^2``: a Gaussian prior with that standard deviation, which vanishes on
noise-free data (so the answer stays exact) and does not grow with the number of views.

Screw congruence: conjugate motions share their rotation angle and their translation along the screw
axis (``d = t . axis``, the pitch times the angle). A pair whose ``|theta_A - theta_B|`` or
``|d_A - d_B|`` exceeds its tolerance cannot be a conjugate pair and is dropped; by default each
tolerance is ``k`` robust standard deviations (``1.4826 * median |difference|``) of the pairs' own
differences, floored at :data:`ANGLE_FLOOR_DEG` and :data:`PITCH_FLOOR_MM`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.axxb.board_moved import moved_board_warning
from baselines.axxb.diagnostics import (
    POORLY_DETERMINED_DEG,
    check_excitation,
    large_residual_warning,
    motion_residuals,
    refuse_inconsistent,
    rotation_uncertainty_deg,
    translation_residual_warnings,
    unit_warnings,
)
from baselines.axxb.motions import (
    PAIR_SCHEMES,
    Motions,
    PairScheme,
    as_float_array,
    check_motion_memory,
    gate_motions,
    relative_motions,
    screw_parameters,
)
from handeye_opt.errors import ParameterError, ValidationError
from handeye_opt.geometry import check_transforms, inverse, make_transform, se3_log, skew, transform_points

from .inputs import POSE_NAMES, check_axis, check_not_inverted, check_poses
from .result import RcmResult, axis_angle_deg

logger = logging.getLogger(__name__)

ANGLE_FLOOR_DEG = 0.01
PITCH_FLOOR_MM = 0.01
_E_Z = np.array([0.0, 0.0, 1.0])
AXIS_OFF_FACTOR = 5.0
"""An optical axis ending more than this many ``axis_tol_deg`` from the scope axis is warned of: on the
simulated RCM sessions it ends within 1 deg of the truth's tilt (0-3 deg); with the board's rotation
blocks transposed it ended 150 deg away, the answer 160 deg off and no other warning."""
BYTES_PER_MOTION = 2300
"""Peak memory per motion of a solve (measured: 2.3 kB at N = 500 and N = 1000, all pairs; 1000 views took
10 s and 1.5 GB), so the motion budget admits all pairs of up to 1674 views."""


@dataclass(frozen=True)
class CongruenceSelection:
    """Which motion pairs are screw congruent.

    Attributes
    ----------
    keep : ndarray of bool, shape (K,)
        Pairs within both tolerances.
    angle_diff_deg, pitch_diff_mm : ndarray, shape (K,)
        ``theta_A - theta_B`` (degrees) and ``d_A - d_B`` (millimetres) of each pair.
    angle_tol_deg, pitch_tol_mm : float
        The tolerances applied.
    """

    keep: NDArray[np.bool_]
    angle_diff_deg: NDArray[np.float64]
    pitch_diff_mm: NDArray[np.float64]
    angle_tol_deg: float
    pitch_tol_mm: float


def _robust_tolerance(diff: NDArray[np.float64], k: float, floor: float) -> float:
    return max(k * 1.4826 * float(np.median(np.abs(diff))), floor)


def _check_congruence_parameters(
    angle_tol_deg: float | None, pitch_tol_mm: float | None, k: float, k_name: str
) -> None:
    for name, value in (("angle_tol_deg", angle_tol_deg), ("pitch_tol_mm", pitch_tol_mm)):
        if value is not None and not value > 0.0:
            raise ParameterError(f"{name}={value}: expected a positive tolerance (or None for automatic)")
    if not k > 0.0:
        raise ParameterError(f"{k_name}={k}: expected a positive number of deviations")


def select_congruent_pairs(
    A: ArrayLike,
    B: ArrayLike,
    *,
    angle_tol_deg: float | None = None,
    pitch_tol_mm: float | None = None,
    k: float = 3.0,
) -> CongruenceSelection:
    """Screw-congruence test of motion pairs ``A_k X = X B_k`` (``(K, 4, 4)`` each).

    Parameters
    ----------
    A, B : array-like, shape (K, 4, 4)
        Camera and hand motions, paired row by row.
    angle_tol_deg, pitch_tol_mm : float, optional
        Fixed positive tolerances on ``|theta_A - theta_B|`` (degrees) and ``|d_A - d_B|`` (millimetres);
        ``None`` sets each from the data (``k`` robust standard deviations).
    k : float
        Robust standard deviations in an automatic tolerance, positive.

    Raises
    ------
    ValidationError
        ``A`` or ``B`` not rigid transforms ``(K, 4, 4)`` (``geometry.check_transforms``), or of different lengths.
    ParameterError
        A tolerance or ``k`` not positive.
    """
    A = check_transforms(as_float_array(A, "A", "(K, 4, 4)"), "A")
    B = check_transforms(as_float_array(B, "B", "(K, 4, 4)"), "B")
    if A.shape[0] != B.shape[0]:
        raise ValidationError(f"A has {A.shape[0]} motions and B {B.shape[0]}; they must be paired row by row")
    _check_congruence_parameters(angle_tol_deg, pitch_tol_mm, k, "k")
    return _select_congruent_pairs(A, B, angle_tol_deg, pitch_tol_mm, k)


def _select_congruent_pairs(
    A: NDArray[np.float64], B: NDArray[np.float64], angle_tol_deg: float | None, pitch_tol_mm: float | None, k: float
) -> CongruenceSelection:
    """:func:`select_congruent_pairs` on validated motions and parameters."""
    screw_A, screw_B = screw_parameters(A), screw_parameters(B)
    angle_diff = np.degrees(screw_A.angle - screw_B.angle)
    # the sign of d follows the axis, which is undefined without rotation: compare |t| there
    d_A = np.where(screw_A.angle > 0.0, screw_A.d, np.linalg.norm(A[:, :3, 3], axis=-1))
    d_B = np.where(screw_B.angle > 0.0, screw_B.d, np.linalg.norm(B[:, :3, 3], axis=-1))
    pitch_diff = 1e3 * (d_A - d_B)
    angle_tol = _robust_tolerance(angle_diff, k, ANGLE_FLOOR_DEG) if angle_tol_deg is None else float(angle_tol_deg)
    pitch_tol = _robust_tolerance(pitch_diff, k, PITCH_FLOOR_MM) if pitch_tol_mm is None else float(pitch_tol_mm)
    keep = (np.abs(angle_diff) <= angle_tol) & (np.abs(pitch_diff) <= pitch_tol)
    return CongruenceSelection(keep, angle_diff, pitch_diff, angle_tol, pitch_tol)


def _procrustes(
    targets: NDArray[np.float64], sources: NDArray[np.float64], weights: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``R`` minimising ``sum_k w_k |targets_k - R sources_k|^2`` (SVD, proper rotation)."""
    M = np.einsum("k,ki,kj->ij", weights, targets, sources)
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def solve_adjoint(
    motions: Motions,
    scope_axis_ecm: NDArray[np.float64] | None = None,
    axis_tol_deg: float = 3.0,
    n_poses: int | None = None,
) -> tuple[NDArray[np.float64], dict[str, float]]:
    """``X`` ``(4, 4)`` from motion pairs by the adjoint relation, with the optional scope-axis prior.

    Parameters
    ----------
    motions : Motions
        The selected pairs.
    scope_axis_ecm : ndarray, shape (3,), optional
        Unit scope axis; ``None`` solves without the prior.
    axis_tol_deg : float
        The prior's standard deviation, degrees.
    n_poses : int, optional
        Views behind the pairs: their ``n - 1`` independent motions set the data's weight against
        the prior (default: the number of pairs).

    Returns
    -------
    X : ndarray, shape (4, 4)
    info : dict
        ``rotation_residual_rms`` (rad), ``prior_share`` (the prior's share of the rotation weight),
        ``translation_conditioning`` (smallest over largest singular value of the translation system).
    """
    xi_A, xi_B = se3_log(motions.A), se3_log(motions.B)
    omega_A, v_A, omega_B, v_B = xi_A[:, :3], xi_A[:, 3:], xi_B[:, :3], xi_B[:, 3:]
    K = omega_A.shape[0]
    R = _procrustes(omega_A, omega_B, np.ones(K))
    residual_var = float(np.mean(np.sum((omega_A - omega_B @ R.T) ** 2, axis=1))) / 3.0
    prior_share = 0.0
    if scope_axis_ecm is not None and residual_var > 0.0:
        independent = (n_poses - 1) if n_poses is not None else K
        data_weight = independent / K / residual_var
        prior_weight = 1.0 / (0.5 * np.deg2rad(axis_tol_deg) ** 2)
        targets = np.vstack([omega_A, _E_Z])
        sources = np.vstack([omega_B, scope_axis_ecm])
        R = _procrustes(targets, sources, np.r_[np.full(K, data_weight), prior_weight])
        # each correspondence weighs by w |source|^2 in the Procrustes sum (twists are as long as their angle)
        data_total = data_weight * float(np.sum(omega_B**2))
        prior_share = float(prior_weight / (prior_weight + data_total))
    omega = omega_B @ R.T  # omega_A predicted from the kinematics
    design = skew(omega).reshape(-1, 3)
    rhs = (v_B @ R.T - v_A).reshape(-1)
    t = np.linalg.lstsq(design, rhs, rcond=None)[0]
    s = np.linalg.svd(design, compute_uv=False)
    info = {
        "rotation_residual_rms": float(np.sqrt(3.0 * residual_var)),
        "prior_share": prior_share,
        "translation_conditioning": float(s[-1] / s[0]) if s[0] > 0 else 0.0,
    }
    return make_transform(R, t), info


def solve_rcm_adjoint(
    T_base_ecm: ArrayLike,
    T_cam_target: ArrayLike,
    scope_axis_ecm: ArrayLike | None = (0.0, 0.0, 1.0),
    *,
    axis_tol_deg: float = 3.0,
    pairs: PairScheme = "all",
    min_rotation_deg: float = 0.5,
    max_rotation_deg: float = 170.0,
    angle_tol_deg: float | None = None,
    pitch_tol_mm: float | None = None,
    congruence_k: float = 3.0,
    check_inversion: bool = True,
) -> RcmResult:
    """The hand-eye ``T_cam_ecm`` by the adjoint-transformation method with screw-congruence selection.

    Parameters
    ----------
    T_base_ecm : array-like, shape (N, 4, 4)
        ECM tip poses in the base frame, metres.
    T_cam_target : array-like, shape (N, 4, 4)
        Board poses in the camera, metres, paired with ``T_base_ecm`` row by row.
    scope_axis_ecm : array-like, shape (3,), optional
        Nominal optical axis in the ECM frame; ``None`` for no axis prior.
    axis_tol_deg : float
        Standard deviation of the axis prior, degrees.
    pairs : {"all", "consecutive"}
    min_rotation_deg, max_rotation_deg : float
        ECM rotation gate: smaller motions carry a noise-dominated axis, larger ones an ill-defined twist.
    angle_tol_deg, pitch_tol_mm : float, optional
        Screw-congruence tolerances (``None``: from the data, ``congruence_k`` robust deviations; with
        ``pairs="consecutive"`` and neither given, no congruence gate: each motion is the only link
        between its two views, and the gate's drops of clean ones cost more than its outliers).
    congruence_k : float
    check_inversion : bool
        Raise if the ECM poses inverted fit AX=XB far better (base-to-ECM given for ECM-to-base).

    Returns
    -------
    RcmResult
        ``X``; diagnostics ``n_poses``, ``n_motions``, ``n_gated``, ``n_not_congruent``, ``n_used``,
        ``angle_tol_deg``, ``pitch_tol_mm``, ``axis_prior``, ``axis_tol_deg``, ``prior_share``,
        ``axis_angle_deg``, ``residual_rotation_deg_rms``, ``residual_translation_mm_rms``,
        ``translation_conditioning``.

    Raises
    ------
    ValidationError
        Bad poses or scope axis, inputs that look inverted, or poses no X explains (median rotation
        residual above ``INCONSISTENT_RESIDUAL_DEG``: shuffled pairing, a time offset, a moved board).
    ParameterError
        Bad ``pairs`` or tolerances, or all pairs of more views than fit in memory.
    DegenerateMotionError
        Pure translation, fewer than two informative congruent motions, or one rotation axis.

    Notes
    -----
    ``warnings`` include the AX=XB solvers' unit hints: a median translation above 20 m (millimetres),
    or a median translation residual above ``IMPLAUSIBLE_TRANSLATION_RESIDUAL_MM`` (e.g. board poses in
    centimetres).
    """
    T_base_ecm, T_cam_target = check_poses(T_base_ecm, T_cam_target)
    axis = None if scope_axis_ecm is None else check_axis(scope_axis_ecm)
    if pairs not in PAIR_SCHEMES:
        raise ParameterError(f"pairs={pairs!r}: expected one of {', '.join(PAIR_SCHEMES)}")
    if not 0.0 < axis_tol_deg < 90.0:
        raise ParameterError(f"axis_tol_deg={axis_tol_deg}: expected an angle in (0, 90) degrees")
    _check_congruence_parameters(angle_tol_deg, pitch_tol_mm, congruence_k, "congruence_k")
    check_motion_memory(T_base_ecm.shape[0], pairs, bytes_per_motion=BYTES_PER_MOTION, who="rcm-adjoint")
    units = unit_warnings(T_base_ecm, T_cam_target, POSE_NAMES)

    motions = relative_motions(T_base_ecm, T_cam_target, "eye-in-hand", pairs)
    gates = gate_motions(motions, min_rotation_deg=min_rotation_deg, max_rotation_deg=max_rotation_deg)
    gated = motions.subset(gates.keep)
    if len(gated) < 2:
        check_excitation(motions, gates, min_rotation_deg=min_rotation_deg)  # raises, naming the missing motion
    # with consecutive pairs each motion is the only link between its two views: the automatic gate dropped
    # 16 % of clean ones and cost accuracy (0.63 against 0.24 deg RMS; 3.6 against 1.1 with a noisy sensor)
    congruence_gate = pairs == "all" or angle_tol_deg is not None or pitch_tol_mm is not None
    if not congruence_gate:
        angle_tol_deg = pitch_tol_mm = math.inf
    selection = _select_congruent_pairs(gated.A, gated.B, angle_tol_deg, pitch_tol_mm, congruence_k)
    keep = gates.keep.copy()
    keep[gates.keep] = selection.keep
    congruent = dataclasses.replace(gates, keep=keep, not_congruent=gates.not_congruent | (gates.keep & ~keep))
    warnings = units + check_excitation(motions, congruent, min_rotation_deg=min_rotation_deg)
    used = motions.subset(keep)
    X_first, _ = solve_adjoint(used, axis, axis_tol_deg, n_poses=T_base_ecm.shape[0])
    # re-centre the motions at the working point (the board's mean position, camera side, and its image
    # under the first answer, ECM side); conjugation keeps the rotations, so only the translation changes
    p_cam = T_cam_target[:, :3, 3].mean(axis=0)
    P = make_transform(np.eye(3), p_cam)
    Q = make_transform(np.eye(3), transform_points(inverse(X_first), p_cam))
    centred = Motions(inverse(P) @ used.A @ P, inverse(Q) @ used.B @ Q, used.i, used.j)
    X_centred, info = solve_adjoint(centred, axis, axis_tol_deg, n_poses=T_base_ecm.shape[0])
    X = P @ X_centred @ inverse(Q)
    if check_inversion:
        check_not_inverted(T_base_ecm, T_cam_target, pairs, motions, keep, X)
    rot, trans = motion_residuals(used.A, used.B, X)
    large = large_residual_warning(refuse_inconsistent(rot, POSE_NAMES, who="rcm-adjoint: "), "rcm-adjoint: ")
    moved = None if large or units else moved_board_warning(T_base_ecm, T_cam_target, "eye-in-hand", "rcm-adjoint: ")
    warnings += [message for message in (large, moved) if message]
    # as for the AX=XB solvers, with all pairs only (consecutive ones anticorrelate); the axis prior is left
    # out, which overstates it a little: on 3 views of calibration-rcm 5.2 deg (the answer 4.7 deg off),
    # 40 views 0.13-0.17 deg
    std_deg = rotation_uncertainty_deg(X, used) if pairs == "all" and not (large or moved) else 0.0
    if std_deg > POORLY_DETERMINED_DEG:
        warnings.append(
            f"rcm-adjoint: X is poorly determined: its rotation's 1-sigma is about {std_deg:.2g} deg (first order, "
            f"from the {len(used)} motions' residuals); add views, with the ECM's yaw and pitch spread over their range"
        )
    if not units:  # the millimetre hint explains a large residual already
        warnings += translation_residual_warnings(trans, POSE_NAMES)
    diagnostics: dict[str, Any] = {
        "n_poses": int(T_base_ecm.shape[0]),
        "n_motions": len(motions),
        "n_gated": int((~gates.keep).sum()),
        "n_not_congruent": int((~selection.keep).sum()),
        "n_used": len(used),
        "angle_tol_deg": selection.angle_tol_deg if congruence_gate else None,  # None: no gate
        "pitch_tol_mm": selection.pitch_tol_mm if congruence_gate else None,
        "axis_prior": axis is not None,
        "axis_tol_deg": float(axis_tol_deg),
        "prior_share": info["prior_share"],
        "axis_angle_deg": axis_angle_deg(X, axis if axis is not None else np.array([0.0, 0.0, 1.0])),
        "residual_rotation_deg_rms": float(np.degrees(np.sqrt(np.mean(rot**2)))),
        "residual_translation_mm_rms": float(1e3 * np.sqrt(np.mean(trans**2))),
        "translation_conditioning": info["translation_conditioning"],
    }
    if axis is not None and large is None and diagnostics["axis_angle_deg"] > AXIS_OFF_FACTOR * axis_tol_deg:
        warnings.append(
            f"rcm-adjoint: the optical axis ends {diagnostics['axis_angle_deg']:.3g} deg from the scope axis, under a "
            f"prior of {axis_tol_deg:g} deg: X is likely wrong (poses paired wrongly, rotation blocks transposed) "
            "or the recording's scope axis is not this scope's (rig/scope_axis_ecm; a 30-degree scope's tilt)"
        )
    for message in warnings:
        logger.warning(message)
    logger.info(
        "rcm-adjoint: %d of %d motions (%d not congruent), residual %.3g deg / %.3g mm rms",
        len(used),
        len(motions),
        diagnostics["n_not_congruent"],
        diagnostics["residual_rotation_deg_rms"],
        diagnostics["residual_translation_mm_rms"],
    )
    return RcmResult(X=X, method="rcm-adjoint", diagnostics=diagnostics, warnings=tuple(warnings))
