"""Checks shared by the RCM solvers: pose stacks, the scope axis, and the motions they build."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.axxb.diagnostics import inversion_check
from baselines.axxb.motions import Motions, PairScheme, as_float_array, check_pose_stack, relative_motions
from handeye_opt.errors import ValidationError
from handeye_opt.geometry import inverse

MIN_POSES = 3
POSE_NAMES = ("T_base_ecm", "T_cam_target")
"""The RCM solvers' pose arguments, as the unit warnings of :mod:`baselines.axxb.diagnostics` name them."""


def check_poses(T_base_ecm: ArrayLike, T_cam_target: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validated ``T_base_ecm`` and ``T_cam_target`` ``(N, 4, 4)``, paired row by row, ``N >= 3``.

    Raises
    ------
    ValidationError
        Not numbers, bad shape, NaN, a non-rigid transform, mismatched lengths or fewer than three poses.
    """
    T_base_ecm = check_pose_stack(T_base_ecm, "T_base_ecm")
    T_cam_target = check_pose_stack(T_cam_target, "T_cam_target")
    if T_base_ecm.shape[0] != T_cam_target.shape[0]:
        raise ValidationError(
            f"T_base_ecm has {T_base_ecm.shape[0]} poses and T_cam_target {T_cam_target.shape[0]}; "
            "they must be paired row by row (drop views where the board was not found from both)"
        )
    if T_base_ecm.shape[0] < MIN_POSES:
        raise ValidationError(
            f"{T_base_ecm.shape[0]} poses: the RCM solvers need at least {MIN_POSES} (two motions); record more views"
        )
    return T_base_ecm, T_cam_target


def check_axis(scope_axis_ecm: ArrayLike) -> NDArray[np.float64]:
    """The scope axis as a unit ``(3,)`` vector; ``ValidationError`` if it is not a finite non-zero 3-vector."""
    message = "expected a non-zero direction (3,) in the ECM frame (+z for a straight scope)"
    try:
        axis = as_float_array(scope_axis_ecm, "scope_axis_ecm", "(3,)")
    except ValidationError:
        raise ValidationError(f"scope_axis_ecm: {scope_axis_ecm!r}, {message}") from None
    if axis.shape != (3,) or not np.isfinite(axis).all() or np.linalg.norm(axis) < 1e-9:
        raise ValidationError(f"scope_axis_ecm: {axis.tolist()}, {message}")
    return axis / np.linalg.norm(axis)


def rotation_aligning(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """The smallest rotation ``(3, 3)`` taking unit vector ``a`` to unit vector ``b``."""
    v = np.cross(a, b)
    c = float(a @ b)
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # half turn about any axis perpendicular to a
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        perp /= np.linalg.norm(perp)
        return 2.0 * np.outer(perp, perp) - np.eye(3)
    k = v / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * K @ K


def check_not_inverted(
    T_base_ecm: NDArray[np.float64],
    T_cam_target: NDArray[np.float64],
    pairs: PairScheme,
    motions: Motions,
    used: NDArray[np.bool_],
    X: NDArray[np.float64],
) -> None:
    """``ValidationError`` if ``T_base_ecm`` inverted fits AX=XB far better than as given (AX=XB's check).

    ``motions`` are all the motions of ``pairs``; ``used`` (K,) marks those the solver used; ``X`` its answer.
    """
    inverted = relative_motions(inverse(T_base_ecm), T_cam_target, "eye-in-hand", pairs)
    inversion_check(motions.A[used], motions.B[used], X, inverted.B[used], None, hand="T_base_ecm", frame="ECM")
