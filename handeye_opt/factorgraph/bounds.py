"""Physical limits of a hand-eye estimate: the Cramer-Rao bound and the smooth-drift posterior bound.

Both come from the Fisher information of the detections at the true hand-eye (pixel noise
``sigma_px / sqrt(confidence)``, inlier detections only: the oracle that knows the outliers) and are
expressed in the metric of :func:`handeye_opt.scoring.reference_errors_px`: the RMS reprojection error
(px) of nine reference points fixed in the camera frame, in which rotation and translation errors
combine (they are strongly correlated and mean little alone).

* :func:`constant_bound`: the CRB ``C = (sum_t I_t)^-1`` of one constant hand-eye.
* :func:`smooth_drift_bound`: the posterior (Bayesian) CRB of a white-noise-acceleration drift, by the
  Kalman information recursion of the linearised problem; per frame, for the one-step-ahead prediction
  (the causal score) and after the update.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import MissingStreamError
from ..geometry import inverse, point_jacobian, se3_log
from ..recording import Recording, Truth
from ..scoring import reference_points_cam

_OUTLIER_SIGMAS = 5.0


@dataclass(frozen=True)
class ConstantBound:
    """CRB of a constant hand-eye: tangent covariance (6, 6), reference px, rotation deg, translation mm."""

    covariance: NDArray[np.float64]
    reference_px: float
    rotation_deg: float
    translation_mm: float


@dataclass(frozen=True)
class DriftBound:
    """Posterior bound per frame (reference px RMS): ``predicted (N,)`` (causal) and ``filtered (N,)``.

    ``accel_density (6,)`` is the white-noise-acceleration density the bound assumes (rad^2/s^3, m^2/s^3).
    """

    predicted_px: NDArray[np.float64]
    filtered_px: NDArray[np.float64]
    accel_density: NDArray[np.float64]

    def steady_state_px(self, start: int) -> float:
        """RMS of the causal bound over frames ``start:`` (px)."""
        return float(np.sqrt(np.mean(self.predicted_px[start:] ** 2)))


def inlier_mask(recording: Recording, sigma_px: float, min_confidence: float = 0.0) -> NDArray[np.bool_]:
    """Detections within ``5 sigma / sqrt(conf)`` of the clean pixels and above ``min_confidence`` ``(N, K)``."""
    if recording.truth is None or not recording.truth.keypoints:
        raise MissingStreamError("the bound needs truth/keypoints (clean pixels); use a simulated recording")
    masks = []
    for name, kp in recording.keypoints.items():
        clean = recording.truth.keypoints.get(name)
        if clean is None:
            masks.append(np.zeros(recording.n_frames, dtype=bool))
            continue
        sigma = sigma_px / np.sqrt(np.maximum(kp.confidence, 1e-6))
        with np.errstate(invalid="ignore"):
            masks.append(
                (np.linalg.norm(kp.pixels - clean, axis=1) < _OUTLIER_SIGMAS * sigma)
                & (kp.confidence >= min_confidence)
            )
    return np.stack(masks, axis=1)


def frame_information(
    recording: Recording, sigma_px: float, inliers: NDArray[np.bool_] | None = None, *, truth_kinematics: bool = True
) -> NDArray[np.float64]:
    """Fisher information ``(N, 6, 6)`` of each frame's pose tangent at the true hand-eye.

    ``I_t = sum_k J_tk^T J_tk / sigma_tk^2`` over the inlier detections, ``J = J_pi [-R [p]_x, R]``.
    ``truth_kinematics`` evaluates at the true ECM points (the data's model when kinematics are exact).
    """
    truth = _truth(recording)
    inliers = inlier_mask(recording, sigma_px) if inliers is None else inliers
    T = truth.T_cam_ecm
    R, t = T[:, :3, :3], T[:, :3, 3]
    info = np.zeros((recording.n_frames, 6, 6))
    for k, (name, kp) in enumerate(recording.keypoints.items()):
        p_ecm = recording.points_ecm(name, truth=truth_kinematics)  # (N, 3)
        p_cam = np.einsum("nij,nj->ni", R, p_ecm) + t
        use = inliers[:, k] & np.isfinite(p_cam).all(axis=1) & (p_cam[:, 2] > 0)
        if not use.any():
            continue
        _, J_pi = recording.camera.project_with_jacobian(p_cam[use])
        J = J_pi @ point_jacobian(R[use], p_ecm[use])
        w = np.maximum(kp.confidence[use], 1e-6) / sigma_px**2
        info[use] += np.einsum("n,nki,nkj->nij", w, J, J)
    return info


def reference_jacobians(recording: Recording) -> NDArray[np.float64]:
    """``(N, 9, 2, 6)``: the reference points' pixels w.r.t. the tangent of ``X = X_true Exp(xi)``."""
    truth = _truth(recording)
    p_cam = reference_points_cam(recording)  # (9, 3)
    T = truth.T_cam_ecm
    q_ecm = np.einsum("nji,nmj->nmi", T[:, :3, :3], p_cam[None] - T[:, None, :3, 3])  # R^T (p - t)
    _, J_pi = recording.camera.project_with_jacobian(p_cam)  # (9, 2, 3)
    return J_pi[None] @ point_jacobian(T[:, None, :3, :3], q_ecm)


def reference_px(covariance: NDArray[np.float64], G: NDArray[np.float64]) -> NDArray[np.float64]:
    """Expected reference-point RMS px ``sqrt(mean_j tr(G_j C G_j^T))`` for covariances ``(..., 6, 6)``."""
    return np.sqrt(np.einsum("...mki,...ij,...mkj->...", G, covariance, G) / G.shape[-3])


def constant_bound(recording: Recording, sigma_px: float, inliers: NDArray[np.bool_] | None = None) -> ConstantBound:
    """CRB of one constant hand-eye over the recording (truth at frame 0; truth must be constant)."""
    info = frame_information(recording, sigma_px, inliers).sum(axis=0)
    cov = np.linalg.inv(info)
    G = reference_jacobians(recording)[0]
    return ConstantBound(
        covariance=cov,
        reference_px=float(reference_px(cov, G)),
        rotation_deg=float(np.degrees(np.sqrt(np.trace(cov[:3, :3])))),
        translation_mm=float(np.sqrt(np.trace(cov[3:, 3:])) * 1e3),
    )


def tuned_accel_density(recording: Recording) -> NDArray[np.float64]:
    """White-noise-acceleration density ``(6,)`` matched to the true drift's peak acceleration.

    ``q = a_max^2 dt`` per block (rotation, translation), with ``a_max`` the largest second derivative of
    ``Log(X_0^-1 X_t)`` over the recording: the discrete-white-noise-acceleration rule (acceleration std
    per step ``a_max``) written as a continuous density.
    """
    truth = _truth(recording)
    xi = se3_log(inverse(truth.T_cam_ecm[0])[None] @ truth.T_cam_ecm)
    time_s = recording.time
    dt = float(np.median(np.diff(time_s)))
    accel = np.gradient(np.gradient(xi, time_s, axis=0), time_s, axis=0)
    inner = slice(2, -2) if len(time_s) > 8 else slice(None)  # the finite-difference ends are noisy
    a_rot = max(float(np.abs(accel[inner, :3]).max()), 1e-12)
    a_trans = max(float(np.abs(accel[inner, 3:]).max()), 1e-12)
    return np.array([a_rot**2 * dt] * 3 + [a_trans**2 * dt] * 3)


def smooth_drift_bound(
    recording: Recording,
    sigma_px: float,
    accel_density: NDArray[np.float64] | None = None,
    *,
    inliers: NDArray[np.bool_] | None = None,
    prior_sigmas: NDArray[np.float64] | None = None,
    velocity_sigmas: NDArray[np.float64] | None = None,
) -> DriftBound:
    """Posterior bound for a smooth (white-noise-acceleration) drift, per frame.

    Kalman recursion on ``[xi, V]`` (12): ``P- = F P F^T + Q``; ``P = (P-^-1 + blockdiag(I_t, 0))^-1``.
    ``prior_sigmas`` (6,) and ``velocity_sigmas`` (6,) start the recursion (default: uninformative pose,
    the true peak rate for the velocity).
    """
    density = tuned_accel_density(recording) if accel_density is None else np.asarray(accel_density, dtype=float)
    info = frame_information(recording, sigma_px, inliers)
    G = reference_jacobians(recording)
    n = recording.n_frames
    pose0 = np.full(6, 1.0) if prior_sigmas is None else np.asarray(prior_sigmas, dtype=float)
    vel0 = np.sqrt(density / np.median(np.diff(recording.time))) * 60.0 if velocity_sigmas is None else velocity_sigmas
    P = np.diag(np.concatenate([pose0, vel0]) ** 2)
    predicted = np.empty(n)
    filtered = np.empty(n)
    eye, Qc = np.eye(6), np.diag(density)
    dts = np.diff(recording.time, prepend=recording.time[0])
    for t in range(n):
        if t > 0:
            dt = dts[t]
            F = np.block([[eye, dt * eye], [np.zeros((6, 6)), eye]])
            Q = np.block([[dt**3 / 3 * Qc, dt**2 / 2 * Qc], [dt**2 / 2 * Qc, dt * Qc]])
            P = F @ P @ F.T + Q
        predicted[t] = reference_px(P[:6, :6], G[t])
        Y = np.linalg.inv(P)
        Y[:6, :6] += info[t]
        P = np.linalg.inv(Y)
        P = 0.5 * (P + P.T)
        filtered[t] = reference_px(P[:6, :6], G[t])
    return DriftBound(predicted, filtered, density)


def _truth(recording: Recording) -> Truth:
    if recording.truth is None or recording.truth.T_cam_ecm is None:
        raise MissingStreamError("the bound needs truth/T_cam_ecm; use a simulated recording")
    return recording.truth
