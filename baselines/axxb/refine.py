"""Nonlinear refinement of a closed-form hand-eye by minimising board-corner reprojection error.

The model, with ``G`` as in :mod:`baselines.axxb.motions` (``T_hand_base`` eye-in-hand, ``T_base_hand``
eye-to-hand) and the other fixed unknown ``Y`` (``T_base_target`` eye-in-hand, ``T_hand_target``
eye-to-hand)::

    T_cam_target_i = X  G_i  Y
    u_ik = project(K, dist, T_cam_target_i  p_k)          p_k: board corner k in the target frame

``X`` and ``Y`` are refined together (12 parameters, ``X = exp(dx) X0``, ``Y = Y0 exp(dy)``) by
``scipy.optimize.least_squares`` over every observed corner, in pixels. Unlike AX=XB this weighs each
pose by what the image actually measured, so a far, foreshortened board counts for what it is worth.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from handeye_opt.camera import Camera
from handeye_opt.errors import SolverError, ValidationError
from handeye_opt.geometry import check_transforms, inverse, project_to_so3, se3_exp, transform_points

from .motions import Setup, hand_frames

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RefinementResult:
    """A refined hand-eye and the reprojection error before and after.

    Attributes
    ----------
    X : ndarray, shape (4, 4)
        Refined ``T_cam_hand`` (eye-in-hand) or ``T_cam_base`` (eye-to-hand), metres.
    Y : ndarray, shape (4, 4)
        Refined ``T_base_target`` (eye-in-hand) or ``T_hand_target`` (eye-to-hand), metres.
    rms_before_px, rms_after_px : float
        Root-mean-square corner reprojection distance (Euclidean, per corner) of the initial and
        refined ``(X, Y)``, pixels.
    n_corners : int
        Corner observations used.
    warnings : tuple of str
        A start that reprojects the corners :data:`FAR_START_PX` or more off (a camera for another image
        size, or an X far off), said here and logged.
    """

    X: NDArray[np.float64]
    Y: NDArray[np.float64]
    rms_before_px: float
    rms_after_px: float
    n_corners: int
    warnings: tuple[str, ...] = ()


def _mean_transform(T: NDArray[np.float64]) -> NDArray[np.float64]:
    """Chordal mean of transforms ``(N, 4, 4)``: projected mean rotation, mean translation."""
    out = np.eye(4)
    out[:3, :3] = project_to_so3(T[:, :3, :3].mean(axis=0))
    out[:3, 3] = T[:, :3, 3].mean(axis=0)
    return out


FAR_START_PX = 50.0
"""A start reprojecting the board corners this far off (px RMS) is warned of: from an AX=XB X of the
same session it is a few px; with the camera of 1920x1080 frames for corners found in 640x360 ones it
was 737 px, and the refinement came back 23 deg and 224 mm off at a plausible 8.7 px."""


def refine_hand_eye(
    X: ArrayLike,
    T_base_hand: ArrayLike,
    T_cam_target: ArrayLike,
    corners_px: ArrayLike,
    board_points: ArrayLike,
    camera: Camera,
    setup: Setup = "eye-in-hand",
    *,
    loss: str = "linear",
    f_scale_px: float = 1.0,
) -> RefinementResult:
    """Refine ``X`` (and the fixed board pose) by least-squares corner reprojection.

    Parameters
    ----------
    X : array-like, shape (4, 4)
        Initial hand-eye, e.g. ``calibrate_hand_eye(...).X``.
    T_base_hand : array-like, shape (N, 4, 4)
        Hand poses in the robot base, metres.
    T_cam_target : array-like, shape (N, 4, 4)
        Board poses in the camera (e.g. from PnP), metres; only used to initialise ``Y``.
    corners_px : array-like, shape (N, M, 2)
        Observed corners, pixels; NaN where a corner was not detected.
    board_points : array-like, shape (M, 3)
        Corner coordinates in the target frame, metres.
    camera : Camera
        Intrinsics and distortion.
    setup : {"eye-in-hand", "eye-to-hand"}
    loss : str
        ``least_squares`` loss (``"linear"``, ``"huber"``, ``"soft_l1"``, ...).
    f_scale_px : float
        Inlier scale of a robust loss, pixels.
    """
    X0 = check_transforms(X, "X", single=True)
    T_base_hand = check_transforms(T_base_hand, "T_base_hand")
    T_cam_target = check_transforms(T_cam_target, "T_cam_target")
    corners = np.asarray(corners_px, dtype=np.float64)
    points = np.asarray(board_points, dtype=np.float64)
    n = T_base_hand.shape[0]
    if T_cam_target.shape[0] != n:
        raise ValidationError(f"T_cam_target has {T_cam_target.shape[0]} poses, T_base_hand {n}; pair them row by row")
    if points.ndim != 2 or points.shape[1] != 3 or not np.isfinite(points).all():
        raise ValidationError(f"board_points: shape {points.shape} or non-finite, expected finite (M, 3) metres")
    if corners.shape != (n, points.shape[0], 2):
        raise ValidationError(f"corners_px: shape {corners.shape}, expected ({n}, {points.shape[0]}, 2)")
    observed = np.isfinite(corners).all(axis=-1)
    if observed.sum() < 6:
        raise ValidationError(f"corners_px: {int(observed.sum())} observed corners, need at least 6")

    G = hand_frames(T_base_hand, setup)
    Y0 = _mean_transform(inverse(X0 @ G) @ T_cam_target)
    target = corners[observed]
    frame_index = np.nonzero(observed)[0]
    point_index = np.nonzero(observed)[1]

    def poses(params: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return se3_exp(params[:6]) @ X0, Y0 @ se3_exp(params[6:])

    def residuals(params: NDArray[np.float64]) -> NDArray[np.float64]:
        X_, Y_ = poses(params)
        T_cam_target_model = X_ @ G @ Y_
        p_cam = transform_points(T_cam_target_model[frame_index], points[point_index])
        # Points behind the camera project to NaN; a large finite residual keeps the solver away.
        return np.nan_to_num(camera.project(p_cam) - target, nan=1e6).reshape(-1)

    start = np.zeros(12)
    rms_before = float(np.sqrt(np.mean(residuals(start) ** 2) * 2))
    warnings = []
    if rms_before > FAR_START_PX:
        span = np.ptp(target, axis=0)
        warnings.append(
            f"reprojection refinement: the start reprojects the corners {rms_before:.0f} px RMS off (a few px is "
            f"usual): check that the camera ({camera.width}x{camera.height}) is that of the images the corners "
            f"were found in (they span {span[0]:.0f}x{span[1]:.0f} px; Camera.resized for resized frames) and "
            "that X and the board poses are from the same session"
        )
        logger.warning(warnings[-1])
    solution = least_squares(residuals, start, loss=loss, f_scale=f_scale_px, x_scale="jac", method="trf")
    if not solution.success:
        raise SolverError(f"reprojection refinement did not converge: {solution.message}; check the initial X")
    X_ref, Y_ref = poses(solution.x)
    rms_after = float(np.sqrt(np.mean(solution.fun**2) * 2))
    logger.info("reprojection refinement: %.3f px -> %.3f px rms over %d corners", rms_before, rms_after, len(target))
    return RefinementResult(
        X=X_ref, Y=Y_ref, rms_before_px=rms_before, rms_after_px=rms_after, n_corners=int(len(target)),
        warnings=tuple(warnings),
    )  # fmt: skip
