"""The Cramer-Rao reference row: the smallest hand-eye error any unbiased estimator can reach on a case.

The hand-eye is perturbed on the right, ``T_cam_ecm = T_true * Exp(xi)``, ``xi = [omega, v]`` (GTSAM's
Pose3 tangent). A detection ``u`` of keypoint ``p_ecm`` has the residual ``u - pi(T_cam_ecm p_ecm)`` with
Gaussian noise of std ``sigma / sqrt(confidence)`` per axis, so its Jacobian is

    J = d pi / d p_cam  @  R_true [-[p_ecm]x, I]        (2 x 6)

and the Fisher information of a set of inlier detections is ``F = sum_i (c_i / sigma^2) J_i^T J_i``.
The bound on the covariance of ``xi`` is ``F^-1``; each metric of the scorer is a linear map ``G xi`` to
first order, so its RMS bound is ``sqrt(mean tr(G F^-1 G^T))``: rotation ``G = [I, 0]`` (rad),
translation ``G = [0, I]`` (m, since ``dt = R v``), the 3-D tip error ``G = R [-[p]x, I]`` and the
reference-point reprojection ``G = d pi/d p @ R [-[p_ref,ecm]x, I]`` (px).

Two bounds: ``static`` uses every frame (for batch methods, which see the whole scene); ``causal`` uses the
information of frames ``< t`` for frame ``t`` (for online methods, scored one step ahead), averaged over
the frames where that information has full rank. The noise level ``sigma`` is measured from the truth:
detections are compared with the clean pixels, normalised by ``sqrt(confidence)``, and ``sigma`` is the
robust (MAD) spread; detections beyond the chi-square(2) 99.9 % radius are outliers (the bound is the
oracle's that knows them). Kinematics are taken as exact, so kinematic error can only raise the real limit.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from handeye_opt.errors import ValidationError
from handeye_opt.factorgraph import bounds as limits
from handeye_opt.geometry import point_jacobian, rotation_error, transform_points, translation_error
from handeye_opt.recording import Recording

OUTLIER_QUANTILE = 0.999
_MAD_TO_SIGMA = 1.4826


def detection_noise(recording: Recording) -> tuple[float, dict[str, NDArray[np.bool_]]]:
    """Inlier noise ``sigma`` (px at confidence 1) and per-keypoint inlier masks ``(N,)``, from the truth."""
    normalised, per_kp = [], {}
    for name, kp in recording.keypoints.items():
        clean = recording.truth.keypoints.get(name)
        if clean is None:
            continue
        r = (kp.pixels - clean) * np.sqrt(np.clip(kp.confidence, 1e-9, None))[:, None]
        per_kp[name] = r
        normalised.append(r[np.isfinite(r).all(axis=1)])
    components = np.concatenate(normalised).ravel() if normalised else np.zeros(0)
    if components.size < 12:
        raise ValidationError("the Cramer-Rao bound needs at least 6 detections with clean truth pixels")
    sigma = float(_MAD_TO_SIGMA * np.median(np.abs(components - np.median(components))))
    if not sigma > 0:
        raise ValidationError("the detections equal the clean pixels exactly; the Cramer-Rao bound is zero")
    radius = np.sqrt(chi2.ppf(OUTLIER_QUANTILE, 2)) * sigma
    masks = {
        name: np.isfinite(r).all(axis=1) & (np.linalg.norm(np.nan_to_num(r, nan=np.inf), axis=1) < radius)
        for name, r in per_kp.items()
    }
    return sigma, masks


def frame_information(recording: Recording) -> tuple[NDArray[np.float64], float, int]:
    """Per-frame Fisher information ``(N, 6, 6)`` of the inlier detections, ``sigma`` px and inlier count.

    The information itself is :func:`handeye_opt.factorgraph.bounds.frame_information`'s, with the
    noise and inliers measured here from the truth.
    """
    recording.require("truth", "keypoints", "kinematics", by="the Cramer-Rao bound")
    sigma, masks = detection_noise(recording)
    inliers = np.stack(
        [masks.get(name, np.zeros(recording.n_frames, dtype=bool)) for name in recording.keypoints], axis=1
    )
    info = limits.frame_information(recording, sigma, inliers)
    return info, sigma, _usable_count(recording, inliers)


def _usable_count(recording: Recording, inliers: NDArray[np.bool_]) -> int:
    """Inlier detections in front of the true camera (those that carry information)."""
    T = recording.truth.T_cam_ecm
    count = 0
    for k, name in enumerate(recording.keypoints):
        p_cam = transform_points(T, recording.points_ecm(name, truth=True))
        count += int((inliers[:, k] & np.isfinite(p_cam).all(axis=1) & (p_cam[:, 2] > 0)).sum())
    return count


def _metric_maps(recording: Recording) -> dict[str, NDArray[np.float64]]:
    """Linear maps ``G`` from ``xi`` to each metric: ``(N, M, d, 6)`` (M items per frame, d components)."""
    T_true = recording.truth.T_cam_ecm
    R = T_true[:, :3, :3]
    n = recording.n_frames
    maps: dict[str, NDArray[np.float64]] = {}
    rot, trans = np.zeros((n, 1, 3, 6)), np.zeros((n, 1, 3, 6))
    rot[:, 0, :, :3], trans[:, 0, :, 3:] = np.eye(3), np.eye(3)
    maps["rotation_rad"], maps["translation_m"] = rot, trans
    maps["reference_px"] = limits.reference_jacobians(recording)
    tips = [
        point_jacobian(R, recording.points_ecm(name, truth=True))
        for name, kp in recording.keypoints.items()
        if kp.psm in recording.truth.T_ecm_psm
    ]
    if tips:
        maps["tip_m"] = np.stack(tips, axis=1)
    return maps


def _rms_bound(G: NDArray[np.float64], cov: NDArray[np.float64], frames: NDArray[np.bool_]) -> float:
    """``sqrt(mean over frames and items of tr(G cov G^T))``; ``cov`` is (6, 6) or (N, 6, 6)."""
    cov_n = np.broadcast_to(cov, (G.shape[0], 6, 6))[frames]
    G = G[frames]
    traces = np.einsum("nmai,nij,nmaj->nm", G, cov_n, G)
    return float(np.sqrt(np.mean(traces)))


def case_bound(recording: Recording) -> dict[str, Any]:
    """The static and causal Cramer-Rao bounds on a recording with truth, in the scorer's units.

    Returns
    -------
    dict
        ``sigma_px``, ``inliers``, ``static`` and ``causal`` (each ``{"rotation_deg", "translation_mm",
        "tip_error_mm", "reference_px"}``, RMS bounds), ``causal_frames`` (frames with full-rank past
        information), ``reference_px_causal_per_frame`` (N,) (NaN before full rank), and the truth's own
        variation ``truth_drift_deg`` / ``truth_drift_mm`` (the bounds assume a constant hand-eye).

    Raises
    ------
    MissingStreamError
        Without truth, keypoints or kinematics.
    ValidationError
        If the detections cannot determine the hand-eye (rank-deficient information).
    """
    info, sigma, count = frame_information(recording)
    total = info.sum(axis=0)
    if np.linalg.matrix_rank(total, tol=1e-9 * np.abs(total).max()) < 6:
        raise ValidationError("the detections do not determine all 6 hand-eye parameters; the bound is infinite")
    maps = _metric_maps(recording)
    all_frames = np.ones(recording.n_frames, dtype=bool)

    def metrics(cov: NDArray[np.float64], frames: NDArray[np.bool_]) -> dict[str, float]:
        out = {
            "rotation_deg": float(np.degrees(_rms_bound(maps["rotation_rad"], cov, frames))),
            "translation_mm": _rms_bound(maps["translation_m"], cov, frames) * 1e3,
            "reference_px": _rms_bound(maps["reference_px"], cov, frames),
        }
        if "tip_m" in maps:
            out["tip_error_mm"] = _rms_bound(maps["tip_m"], cov, frames) * 1e3
        return out

    static = metrics(np.linalg.inv(total), all_frames)
    past = np.concatenate([np.zeros((1, 6, 6)), np.cumsum(info, axis=0)[:-1]])  # information of frames < t
    eig_min = np.linalg.eigvalsh(past)[:, 0]
    full = eig_min > 1e-9 * np.linalg.eigvalsh(total)[-1]
    causal_cov = np.full_like(past, np.nan)
    causal_cov[full] = np.linalg.inv(past[full])
    per_frame = np.full(recording.n_frames, np.nan)
    if full.any():
        traces = np.einsum(
            "nmai,nij,nmaj->nm", maps["reference_px"][full], causal_cov[full], maps["reference_px"][full]
        )
        per_frame[full] = np.sqrt(traces.mean(axis=1))
    T_true = recording.truth.T_cam_ecm
    return {
        "sigma_px": sigma,
        "inliers": count,
        "frames": recording.n_frames,
        "static": static,
        "causal": metrics(np.where(full[:, None, None], causal_cov, 0.0), full) if full.any() else {},
        "causal_frames": int(full.sum()),
        "reference_px_causal_per_frame": per_frame.tolist(),
        "truth_drift_deg": float(np.degrees(rotation_error(T_true, T_true[:1]).max())),
        "truth_drift_mm": float(translation_error(T_true, T_true[:1]).max() * 1e3),
    }
