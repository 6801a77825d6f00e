"""The library call: hand-eye calibration from absolute poses with motion gating, checks and diagnostics.

``calibrate_hand_eye`` solves ``A_k X = X B_k`` for

- eye-in-hand (camera on the hand): ``X = T_cam_hand``, ``A_ij = T_cam_target_i T_cam_target_j^-1``,
  ``B_ij = T_base_hand_i^-1 T_base_hand_j``;
- eye-to-hand (camera fixed, board on the hand): ``X = T_cam_base``, the same ``A_ij`` and
  ``B_ij = T_base_hand_i T_base_hand_j^-1``.

OpenCV's ``cam2gripper`` is ``X^-1`` in both cases (see :mod:`baselines.axxb.opencv_adapter`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_opt.errors import DegenerateMotionError, ParameterError, ValidationError
from handeye_opt.geometry import check_transforms

from .board_moved import moved_board_warning
from .diagnostics import (
    MotionDiagnostics,
    axis_singular_values,
    check_excitation,
    inversion_check,
    large_residual_warning,
    motion_residuals,
    poorly_determined_warning,
    refuse_inconsistent,
    summarise_motions,
    translation_residual_warnings,
    unit_warnings,
)
from .motions import (
    PAIR_SCHEMES,
    SETUPS,
    PairScheme,
    Setup,
    as_float_array,
    check_pose_stack,
    choice,
    gate_motions,
    motions_with_inverted_hand,
    relative_motions,
)
from .ransac import check_ransac_parameters, ransac_motions
from .solvers import SOLVERS

logger = logging.getLogger(__name__)

METHODS: tuple[str, ...] = tuple(SOLVERS)
_POSE_NAMES = ("T_base_hand", "T_cam_target")


@dataclass(frozen=True)
class HandEyeResult:
    """The hand-eye ``X`` and how it was obtained.

    Attributes
    ----------
    X : ndarray, shape (4, 4)
        ``T_cam_hand`` (eye-in-hand) or ``T_cam_base`` (eye-to-hand), metres.
    method : str
        Solver name (``tsai``, ``park``, ``horaud``, ``andreff``, ``daniilidis``).
    setup : str
        ``eye-in-hand`` or ``eye-to-hand``.
    diagnostics : MotionDiagnostics
        Motions used, axis spread, residuals in mm and degrees.
    warnings : tuple of str
        Near-degenerate motion and other things the caller should know about.
    """

    X: NDArray[np.float64]
    method: str
    setup: str
    diagnostics: MotionDiagnostics
    warnings: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict:
        """JSON-serialisable form: ``X`` as nested lists, diagnostics as a dict."""
        return {
            "X": self.X.tolist(),
            "method": self.method,
            "setup": self.setup,
            "diagnostics": self.diagnostics.to_dict(),
            "warnings": list(self.warnings),
        }


def _checked_pose_pairs(
    T_base_hand: ArrayLike, T_cam_target: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Both pose stacks validated by ``check_transforms``, as float64 ``(N, 4, 4)`` of the same ``N``.

    Every check of ``check_transforms`` is per frame, so two stacks of the same shape are checked in
    one call on their concatenation; if that fails, or the shapes differ, each is checked on its own
    for the message that names it (and its bad frame).
    """
    T_base_hand = as_float_array(T_base_hand, "T_base_hand", "(N, 4, 4)")
    T_cam_target = as_float_array(T_cam_target, "T_cam_target", "(N, 4, 4)")
    if T_base_hand.ndim == 3 and T_base_hand.shape == T_cam_target.shape:
        try:
            check_transforms(np.concatenate([T_base_hand, T_cam_target]), "poses")
        except ValidationError:
            pass
        else:
            return T_base_hand, T_cam_target
    T_base_hand = check_pose_stack(T_base_hand, "T_base_hand")
    T_cam_target = check_pose_stack(T_cam_target, "T_cam_target")
    raise ValidationError(
        f"T_base_hand has {T_base_hand.shape[0]} poses and T_cam_target {T_cam_target.shape[0]}; "
        "they must be paired row by row"
    )


def calibrate_hand_eye(
    T_base_hand: ArrayLike,
    T_cam_target: ArrayLike,
    method: str = "park",
    setup: Setup = "eye-in-hand",
    *,
    pairs: PairScheme = "all",
    min_rotation_deg: float = 1.0,
    max_rotation_deg: float = 179.0,
    screw_tol_deg: float | None = None,
    screw_tol_m: float | None = None,
    ransac: bool = False,
    ransac_threshold_deg: float = 1.0,
    ransac_threshold_m: float = 0.005,
    ransac_iterations: int = 200,
    seed: int = 0,
    check_inversion: bool = True,
) -> HandEyeResult:
    """Solve the hand-eye ``X`` from hand poses and board poses with a classical AX=XB method.

    Parameters
    ----------
    T_base_hand : array-like, shape (N, 4, 4)
        Hand (end-effector) poses in the robot base, metres (OpenCV's ``gripper2base``).
    T_cam_target : array-like, shape (N, 4, 4)
        Board poses in the camera, metres (OpenCV's ``target2cam``), row ``k`` with hand pose ``k``.
    method : {"park", "tsai", "horaud", "andreff", "daniilidis"}
    setup : {"eye-in-hand", "eye-to-hand"}
        Camera on the hand (``X = T_cam_hand``) or fixed with the board on the hand (``X = T_cam_base``).
    pairs : {"all", "consecutive"}
        Motions between every pair of poses, or between consecutive poses only.
    min_rotation_deg, max_rotation_deg : float
        Motions whose hand rotation lies outside this range are dropped: too small (axis is noise) or
        near 180 degrees (axis sign ambiguous). The axis sign is consistent between A and B unless
        noise pushes one of them across 180 degrees, so the default drops only the last degree: large
        rotations are the most informative ones.
    screw_tol_deg, screw_tol_m : float or None
        If given, drop motion pairs whose rotation angles differ by more than ``screw_tol_deg`` degrees
        or whose translations along the screw axis differ by more than ``screw_tol_m`` metres.
    ransac : bool
        Select the motions one X explains by RANSAC before the final solve.
    ransac_threshold_deg, ransac_threshold_m : float
        RANSAC inlier thresholds on the rotation (degrees) and translation (metres) residuals.
    ransac_iterations : int
        RANSAC samples, at least 1.
    seed : int
        RANSAC seed, a non-negative whole number.
    check_inversion : bool
        Compare the fit with that of inverted hand or board poses and raise if one fits far better.

    Returns
    -------
    HandEyeResult
        Its ``warnings`` include the unit hints: a median pose translation above 20 m (millimetres), or a
        median translation residual above ``IMPLAUSIBLE_TRANSLATION_RESIDUAL_MM`` (one stack in another
        unit, e.g. board poses in centimetres).

    Raises
    ------
    ValidationError
        Bad shapes, NaN, non-orthonormal rotations, mismatched lengths, inputs that look inverted, or
        poses no X explains (median rotation residual above ``INCONSISTENT_RESIDUAL_DEG``).
    DegenerateMotionError
        No poses, pure translation, fewer than two informative motions, or a single rotation axis.
    ParameterError
        Unknown method, setup, pairs, inconsistent or out-of-range thresholds (the bounds of the
        registered methods' parameters), a non-whole ``ransac_iterations`` or ``seed``, or all pairs of
        more poses than fit in memory (``pairs="consecutive"`` then).
    """
    T_base_hand, T_cam_target = _checked_pose_pairs(T_base_hand, T_cam_target)
    choice("method", method, METHODS)
    choice("setup", setup, SETUPS)
    choice("pairs", pairs, PAIR_SCHEMES)
    if not isinstance(ransac, bool | np.bool_):
        raise ParameterError(f"ransac={ransac!r}: expected True or False")
    if ransac:
        ransac_threshold_deg, ransac_threshold_m, ransac_iterations, seed = check_ransac_parameters(
            ransac_threshold_deg, ransac_threshold_m, ransac_iterations, seed
        )
    n_poses = int(T_base_hand.shape[0])
    if n_poses < 2:
        raise DegenerateMotionError(
            f"{'no poses' if n_poses == 0 else '1 pose'}: AX=XB needs at least three poses (two motions between "
            f"them); record {'' if n_poses == 0 else 'more '}poses with rotations about at least two non-parallel axes"
        )
    units = unit_warnings(T_base_hand, T_cam_target, _POSE_NAMES)
    warnings = list(units)

    # Motions, their rotation logs and (for the inversion check) the motions with inverted hand poses
    # come from one batched product; the gates, the solver and the checks share them.
    if check_inversion:
        motions, inverted = motions_with_inverted_hand(T_base_hand, T_cam_target, setup, pairs)
    else:
        motions = relative_motions(T_base_hand, T_cam_target, setup, pairs)
    gates = gate_motions(
        motions,
        min_rotation_deg=min_rotation_deg,
        max_rotation_deg=max_rotation_deg,
        screw_tol_deg=screw_tol_deg,
        screw_tol_m=screw_tol_m,
    )
    # Usually every motion passes the gates: then the gated motions are the motions themselves.
    all_kept = bool(gates.keep.all())
    gated_axes_s = axis_singular_values(gates.screw_B.axis if all_kept else gates.screw_B.axis[gates.keep])
    warnings += check_excitation(motions, gates, min_rotation_deg=min_rotation_deg, singular_values=gated_axes_s)

    gated = motions if all_kept else motions.subset(gates.keep)
    used, used_index = gated, None if all_kept else np.flatnonzero(gates.keep)
    n_outliers = 0
    if ransac:
        X, inliers = ransac_motions(
            gated,
            SOLVERS[method],
            threshold_deg=ransac_threshold_deg,
            threshold_m=ransac_threshold_m,
            iterations=ransac_iterations,
            seed=seed,
        )
        n_outliers = int(np.count_nonzero(~inliers))
        used = gated.subset(inliers)
        used_index = np.flatnonzero(gates.keep)[inliers]
    else:
        X = SOLVERS[method](gated.A, gated.B, gated.logs)
    gated_residuals = motion_residuals(gated.A, gated.B, X)
    if check_inversion:
        inverted_gated = inverted if all_kept else inverted.subset(gates.keep)
        inversion_check(
            gated.A,
            gated.B,
            X,
            inverted_gated.B,
            setup,
            residuals=gated_residuals,
            logs_hand_inverted=inverted_gated.logs,
        )

    if ransac:
        residuals = motion_residuals(used.A, used.B, X)
        s = axis_singular_values(gates.screw_B.axis[used_index])
    else:
        residuals, s = gated_residuals, gated_axes_s
    diagnostics = summarise_motions(n_poses, len(motions), gates, used, used_index, n_outliers, s, residuals)
    median_residual_deg = refuse_inconsistent(
        residuals[0], _POSE_NAMES, advice="" if ransac else ", or select the consistent views with ransac=True"
    )
    # the millimetre hint explains a large residual already
    residual_hint = [] if units else translation_residual_warnings(residuals[1], _POSE_NAMES)
    warnings += residual_hint
    large = large_residual_warning(median_residual_deg)
    moved = None if large or units else moved_board_warning(T_base_hand, T_cam_target, setup)
    warnings += [message for message in (large, moved) if message]
    # with consecutive pairs the motions' errors anticorrelate (each pose enters two with opposite signs),
    # which the independent-motion estimate does not see: it overstated the error 3-15x on RCM sessions
    if pairs == "all" and large is None:
        translation = None if units or residual_hint else residuals[1]  # a unit hint explains it
        poorly = poorly_determined_warning(X, used, translation, diagnostics, n_outliers if ransac else None)
        warnings += [poorly] if poorly else []
    for message in warnings:
        logger.warning(message)
    logger.info(
        "%s (%s): %d of %d motions, residual %.3g deg / %.3g mm rms",
        method,
        setup,
        diagnostics.n_used,
        diagnostics.n_motions,
        diagnostics.residual_rotation_deg_rms,
        diagnostics.residual_translation_mm_rms,
    )
    return HandEyeResult(X=X, method=method, setup=setup, diagnostics=diagnostics, warnings=tuple(warnings))
