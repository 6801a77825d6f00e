"""Tip PnP: one static hand-eye from all instrument-tip detections (RANSAC, re-selection, robust LM).

Every detection of keypoint k at frame t gives a 2-D/3-D pair: the point ``p_ecm = T_ecm_psm(t) @
offset_k`` in the ECM frame, from kinematics, and its detected pixel. Over the recording these form one
PnP problem whose pose is ``T_cam_ecm``. RANSAC (``cv2.solvePnPRansac``) finds a starting pose; then
all detections are re-scored and a confidence-weighted robust least squares (Cauchy by default) is
solved, which is what brings the estimate to the Cramer-Rao limit (RANSAC's own pose is 1.3-1.5x off it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from handeye_opt.camera import Camera
from handeye_opt.errors import DegenerateMotionError, SolverError, ValidationError
from handeye_opt.estimate import Estimate
from handeye_opt.geometry import make_transform, require_spread, skew, so3_exp, so3_log
from handeye_opt.methods import Method, Param
from handeye_opt.recording import Recording

_MIN_POINTS = 6
_INLIER_SIGMAS = 4.0  # |r| / sigma beyond which a detection counts as an outlier (chi2_2 tail 3e-4)


@dataclass(frozen=True)
class PnPResult:
    """``T_cam_ecm`` (4, 4), its covariance (6, 6) in the Pose3 tangent ``[omega, v]``, the inlier mask."""

    T_cam_ecm: NDArray[np.float64]
    covariance: NDArray[np.float64]
    inliers: NDArray[np.bool_]
    diagnostics: dict[str, Any]


def _left_jacobian(rotvec: NDArray[np.float64]) -> NDArray[np.float64]:
    theta = float(np.linalg.norm(rotvec))
    W = skew(rotvec)
    if theta < 1e-8:
        return np.eye(3) + 0.5 * W
    return np.eye(3) + (1 - np.cos(theta)) / theta**2 * W + (theta - np.sin(theta)) / theta**3 * (W @ W)


def solve_pnp(
    points_ecm: NDArray[np.float64],
    pixels: NDArray[np.float64],
    confidence: NDArray[np.float64],
    camera: Camera,
    *,
    sigma_px: float = 2.5,
    robust: str = "cauchy",
    robust_scale: float = 2.5,
    ransac_px: float | None = None,
    ransac_iterations: int = 300,
) -> PnPResult:
    """Static ``T_cam_ecm`` from point/pixel pairs.

    Parameters
    ----------
    points_ecm : (M, 3) m
        Keypoints in the ECM frame (from kinematics).
    pixels : (M, 2) px
        Their detections (all finite).
    confidence : (M,) in (0, 1]
        Detector confidence; a detection's noise is ``sigma_px / sqrt(confidence)``.
    camera : Camera
    sigma_px : float
        Inlier noise at confidence 1.
    robust : {"cauchy", "huber", "linear"}
        Loss on the normalised residual; ``robust_scale`` is its scale in sigmas.
    ransac_px : float, optional
        RANSAC inlier threshold; default 0.6 % of the image diagonal (about 13 px at 1920x1080).

    Raises
    ------
    DegenerateMotionError
        Fewer than 6 detections, or the points span less than a plane.
    """
    P = np.asarray(points_ecm, dtype=np.float64)
    uv = np.asarray(pixels, dtype=np.float64)
    conf = np.asarray(confidence, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or uv.shape != (P.shape[0], 2) or conf.shape != (P.shape[0],):
        raise ValidationError(f"solve_pnp: shapes {P.shape}, {uv.shape}, {conf.shape}; expected (M,3), (M,2), (M,)")
    if not (np.isfinite(P).all() and np.isfinite(uv).all() and np.isfinite(conf).all()):
        raise ValidationError("solve_pnp: points, pixels and confidence must be finite (drop missed detections)")
    if P.shape[0] < _MIN_POINTS:
        raise DegenerateMotionError(
            f"tip PnP needs at least {_MIN_POINTS} detections, got {P.shape[0]}; "
            "use more frames or lower min_confidence"
        )
    require_spread(P, "tip PnP")
    if ransac_px is None:
        ransac_px = 0.006 * float(np.hypot(*camera.image_size))
    weights = np.sqrt(np.clip(conf, 1e-6, None)) / sigma_px

    try:
        ok, rvec, tvec, ransac_inliers = cv2.solvePnPRansac(
            P.reshape(-1, 1, 3),
            uv.reshape(-1, 1, 2),
            camera.K,
            camera.dist,
            iterationsCount=ransac_iterations,
            reprojectionError=float(ransac_px),
            confidence=0.9999,
            flags=cv2.SOLVEPNP_SQPNP,
        )
    except cv2.error as exc:  # e.g. SQPnP's assertion on points that project to (almost) one spot
        raise SolverError(
            f"tip PnP: OpenCV could not solve ({str(exc).strip().splitlines()[-1]}); check that the pixels are "
            "in pixels of the camera's image and the points in metres"
        ) from None
    if not ok or ransac_inliers is None or len(ransac_inliers) < _MIN_POINTS:
        raise SolverError(
            "tip PnP: RANSAC found no consistent pose; check that keypoint offsets, PSM names and the camera "
            "match the recording (or raise ransac_px)"
        )
    R0 = so3_exp(rvec.reshape(3))
    x0 = np.concatenate([np.zeros(3), tvec.reshape(3)])

    def residuals_and_points(x: NDArray) -> tuple[NDArray, NDArray]:
        R = so3_exp(x[:3]) @ R0
        p_cam = P @ R.T + x[3:]
        return p_cam, R

    def fun(x: NDArray) -> NDArray:
        p_cam, _ = residuals_and_points(x)
        proj = camera.project(p_cam)
        r = (proj - uv) * weights[:, None]
        return np.nan_to_num(r, nan=1e3).reshape(-1)

    def jac(x: NDArray) -> NDArray:
        p_cam, R = residuals_and_points(x)
        _, J_uv = camera.project_with_jacobian(p_cam)  # (M, 2, 3)
        J_rot = -skew(p_cam - x[3:]) @ _left_jacobian(x[:3])  # d p_cam / d delta, (M, 3, 3)
        J = np.concatenate([J_uv @ J_rot, J_uv], axis=2) * weights[:, None, None]
        return np.nan_to_num(J).reshape(-1, 6)

    loss = {"cauchy": "cauchy", "huber": "huber", "linear": "linear"}[robust]
    fit = least_squares(fun, x0, jac=jac, loss=loss, f_scale=robust_scale, method="trf", x_scale="jac", max_nfev=200)
    R_hat = so3_exp(fit.x[:3]) @ R0
    T_cam_ecm = make_transform(R_hat, fit.x[3:])
    r = fit.fun.reshape(-1, 2)
    r_norm = np.linalg.norm(r, axis=1)
    inliers = r_norm < _INLIER_SIGMAS
    # Covariance: the Fisher information of the detections judged inliers (the bound the robust
    # estimator attains), then from the left perturbation [delta_R, delta_t] to GTSAM's right tangent
    # [omega, v] (delta_R = R omega, delta_t = R v).
    J = jac(fit.x).reshape(-1, 2, 6)[inliers]
    info = np.einsum("mki,mkj->ij", J, J)
    try:
        cov_left = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        raise DegenerateMotionError("tip PnP: the information matrix is singular; the pose is not observable") from None
    B = np.zeros((6, 6))
    B[:3, :3] = B[3:, 3:] = R_hat
    covariance = B.T @ cov_left @ B
    pixel_err = np.linalg.norm(r / weights[:, None], axis=1)
    diagnostics = {
        "detections": int(P.shape[0]),
        "ransac_inliers": int(len(ransac_inliers)),
        "inliers": int(inliers.sum()),
        "rms_inlier_px": float(np.sqrt(np.mean(pixel_err[inliers] ** 2))) if inliers.any() else None,
        "evaluations": int(fit.nfev),
        "cost": float(fit.cost),
        "rotation_change_deg": float(np.degrees(np.linalg.norm(so3_log(R_hat @ R0.T)))),
    }
    return PnPResult(T_cam_ecm, covariance, inliers, diagnostics)


def detections(recording: Recording, *, min_confidence: float, frames: slice = slice(None)) -> dict[str, NDArray]:
    """All usable detections of a recording, pooled: ``points_ecm (M,3)``, ``pixels``, ``confidence``, ``frame``."""
    pts, px, conf, frame_idx = [], [], [], []
    index = np.arange(recording.n_frames)[frames]
    low = 0
    for name, kp in recording.keypoints.items():
        det = kp.detected[frames]
        ok = det & (kp.confidence[frames] >= min_confidence)
        low += int((det & ~ok).sum())
        pts.append(recording.points_ecm(name)[frames][ok])
        px.append(kp.pixels[frames][ok])
        conf.append(kp.confidence[frames][ok])
        frame_idx.append(index[ok])
    return {
        "points_ecm": np.concatenate(pts) if pts else np.zeros((0, 3)),
        "pixels": np.concatenate(px) if px else np.zeros((0, 2)),
        "confidence": np.concatenate(conf) if conf else np.zeros(0),
        "frame": np.concatenate(frame_idx) if frame_idx else np.zeros(0, int),
        "low_confidence": low,
    }


class PnPMethod(Method):
    """Static hand-eye by tip PnP over the recording (or its first ``frames`` frames)."""

    name = "pnp"
    family = "tip PnP"
    summary = "static T_cam_ecm from all tip detections: solvePnPRansac, inlier re-selection, robust LM"
    requires = ("kinematics", "keypoints")
    params = {
        "min_confidence": Param(0.5, "drop detections below this confidence", float, minimum=0.0, maximum=1.0),
        "sigma_px": Param(2.5, "inlier pixel noise at confidence 1 (px)", float, minimum=1e-6),
        "robust": Param("cauchy", "robust loss", str, choices=("cauchy", "huber", "linear")),
        "robust_scale": Param(2.5, "robust loss scale, in sigmas", float, minimum=1e-3),
        "ransac_px": Param(None, "RANSAC threshold (px); default 0.6% of the image diagonal", float, minimum=0.1),
        "frames": Param(0, "use only the first N frames (0 = all)", int, minimum=0),
    }

    def fit(self, recording: Recording, params: dict[str, Any]) -> Estimate:
        start = time.perf_counter()
        frames = slice(0, params["frames"] or None)
        data = detections(recording, min_confidence=params["min_confidence"], frames=frames)
        result = solve_pnp(
            data["points_ecm"],
            data["pixels"],
            data["confidence"],
            recording.camera,
            sigma_px=params["sigma_px"],
            robust=params["robust"],
            robust_scale=params["robust_scale"],
            ransac_px=params["ransac_px"],
        )
        elapsed = time.perf_counter() - start
        diagnostics = {**result.diagnostics, "low_confidence_dropped": data["low_confidence"]}
        return Estimate.static(
            self.name, recording, result.T_cam_ecm, elapsed,
            covariance=result.covariance, params=params, diagnostics=diagnostics,
        )  # fmt: skip
