"""Seeded synthetic recordings with a known hand-eye, for the factor-graph tests and benchmark.

Two instrument tips sweep smoothly in front of a dVRK HD camera (1920x1080 with distortion); the
hand-eye is constant or drifts smoothly; detections carry noise ``sigma_px / sqrt(confidence)``,
a fraction of outliers (uniform over the image) and of misses (NaN).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from handeye_opt.estimate import Estimate
from handeye_opt.factorgraph.arm_errors import ARM_ROTATION_SIGMA_RAD
from handeye_opt.factorgraph.methods import GtsamWindowMethod
from handeye_opt.geometry import T_CAM_ISI, inverse, make_transform, se3_exp, se3_log, so3_exp, transform_points
from handeye_opt.methods.base import StreamSpec
from handeye_opt.recording import Keypoint, Recording, Truth
from handeye_opt.sim.cameras import CAMERA_MODELS

DVRK_HD = CAMERA_MODELS["dvrk-hd"]
TIP_OFFSET = np.array([0.0, 0.0, 0.012])
DRIFT_ROT_RAD = np.radians(0.54)
DRIFT_TRANS_M = 2.15e-3


def true_hand_eye(n: int, rng: np.random.Generator, drift: bool) -> np.ndarray:
    """``T_cam_ecm (n, 4, 4)``: the dVRK nominal rig (``T_CAM_ISI``) with a 1.5-deg tilt and a few-mm offset,
    optionally drifting smoothly."""
    axis = rng.normal(size=3)
    axis[2] = 0.0
    R0 = so3_exp(axis / np.linalg.norm(axis) * np.radians(1.5))
    T0 = make_transform(T_CAM_ISI[:3, :3] @ R0, rng.uniform(-0.005, 0.005, 3) + np.array([0.0, 0.0, 0.004]))
    if not drift:
        return np.repeat(T0[None], n, axis=0)
    s = np.linspace(0.0, 1.0, n)
    profile = 0.5 * (1.0 - np.cos(np.pi * s))  # smooth ramp 0 -> 1 (zero rate at both ends)
    direction_rot = rng.normal(size=3)
    direction_trans = rng.normal(size=3)
    xi = np.zeros((n, 6))
    xi[:, :3] = profile[:, None] * DRIFT_ROT_RAD * direction_rot / np.linalg.norm(direction_rot)
    xi[:, 3:] = profile[:, None] * DRIFT_TRANS_M * direction_trans / np.linalg.norm(direction_trans)
    return T0[None] @ se3_exp(xi)


def _smooth_path(rng: np.random.Generator, centre: np.ndarray, amplitude: np.ndarray):
    """A smooth path ``f(t) -> (len(t), 3)``: sums of three slow sines per axis around ``centre``."""
    terms = [(rng.uniform(0.02, 0.25, 3), rng.uniform(0, 2 * np.pi, 3)) for _ in range(3)]

    def path(t: np.ndarray) -> np.ndarray:
        out = np.repeat(centre[None], len(t), axis=0).astype(float)
        for freq, phase in terms:
            out += amplitude / 3.0 * np.sin(2 * np.pi * freq * t[:, None] + phase)
        return out

    return path


def synthetic_recording(
    frames: int = 600,
    seed: int = 0,
    *,
    drift: bool = False,
    sigma_px: float = 2.5,
    outlier_rate: float = 0.05,
    miss_rate: float = 0.10,
    rate_hz: float = 30.0,
    time_offset_s: float = 0.0,
    walk: tuple[float, float] | None = None,
) -> tuple[Recording, np.ndarray]:
    """A recording and its inlier mask ``(frames, 2)`` (detected and not an outlier).

    ``time_offset_s``: the video shows the tips where the kinematics put them ``time_offset_s`` later.
    ``walk``: ``(q_rot, q_trans)`` in rad/sqrt(s), m/sqrt(s): the hand-eye is then a random walk of that
    density from the constant rig, ``X_t = X_{t-1} Exp(w)``, ``w ~ N(0, dt q^2)``: the random-walk
    model's own process, on which its covariances can be checked (drawn from its own generator, so the
    tips and detections are those of the constant recording of the same seed).
    """
    rng = np.random.default_rng(seed)
    T_cam_ecm = true_hand_eye(frames, rng, drift)
    if walk is not None:
        steps = np.random.default_rng([seed, 1]).normal(size=(frames, 6)) * np.sqrt(1.0 / rate_hz)
        steps[:, :3] *= walk[0]
        steps[:, 3:] *= walk[1]
        steps[0] = 0.0
        for t in range(1, frames):
            T_cam_ecm[t] = T_cam_ecm[t - 1] @ se3_exp(steps[t])
    T_ecm_cam = inverse(T_cam_ecm)
    T_ecm_psm, keypoints, clean, inlier = {}, {}, {}, np.zeros((frames, 2), dtype=bool)
    for j, (psm, cx) in enumerate((("psm1", -0.025), ("psm2", 0.025))):
        tip_path = _smooth_path(rng, np.array([cx, 0.0, 0.12]), np.array([0.03, 0.025, 0.03]))
        rot_path = _smooth_path(rng, np.array([0.0, np.pi, 0.0]), np.array([0.5, 0.5, 0.5]))
        t = np.arange(frames) / rate_hz
        tip_cam = tip_path(t)
        R_ecm_psm = T_ecm_cam[:, :3, :3] @ so3_exp(rot_path(t))
        tip_ecm = transform_points(T_ecm_cam, tip_cam)
        T_ecm_psm[psm] = make_transform(R_ecm_psm, tip_ecm - R_ecm_psm @ TIP_OFFSET)
        px_clean = DVRK_HD.project(tip_path(t + time_offset_s))
        conf = rng.uniform(0.3, 1.0, frames)
        noisy = px_clean + rng.normal(size=(frames, 2)) * (sigma_px / np.sqrt(conf))[:, None]
        outlier = rng.random(frames) < outlier_rate
        noisy[outlier] = rng.uniform([0, 0], DVRK_HD.image_size, (int(outlier.sum()), 2))
        missed = (rng.random(frames) < miss_rate) | ~DVRK_HD.in_image(px_clean)
        noisy[missed] = np.nan
        keypoints[f"{psm}_tip"] = Keypoint(noisy, conf, psm, TIP_OFFSET)
        clean[f"{psm}_tip"] = px_clean
        inlier[:, j] = ~outlier & ~missed
    recording = Recording(
        time=np.arange(frames) / rate_hz,
        camera=DVRK_HD,
        T_ecm_psm=T_ecm_psm,
        keypoints=keypoints,
        truth=Truth(T_cam_ecm=T_cam_ecm, T_ecm_psm=T_ecm_psm, keypoints=clean),
        name=f"synthetic-{'walk' if walk else 'drift' if drift else 'constant'}-{seed}",
    )
    return recording.validate(), inlier


CHI2_6_95 = 12.5916
"""The chi-square(6) 95 % quantile: a pose's 95 % ellipsoid in GTSAM's 6-d tangent."""


def truth_d2(estimate: Estimate, recording: Recording, frames: slice = slice(100, None)) -> np.ndarray:
    """Each frame's squared Mahalanobis distance ``(N,)`` of the true hand-eye from the estimate, under its
    covariance (GTSAM's tangent ``[omega, v]``), over ``frames``."""
    xi = se3_log(inverse(estimate.T_cam_ecm[frames]) @ recording.truth.T_cam_ecm[frames])
    return np.einsum("ni,nij,nj->n", xi, np.linalg.inv(estimate.covariance[frames]), xi)


def with_arm_offset(recording: Recording, psm: str, offset_m: np.ndarray, from_frame: int = 0) -> Recording:
    """The recording with ``psm``'s reported kinematics shifted by ``offset_m (3,)`` in the ECM frame from
    frame ``from_frame`` on (its truth and detections unchanged): an arm whose kinematics err by a constant
    translation."""
    reported = dict(recording.T_ecm_psm)
    reported[psm] = reported[psm].copy()
    reported[psm][from_frame:, :3, 3] += offset_m
    return dataclasses.replace(recording, T_ecm_psm=reported)


def with_arm_turn(recording: Recording, psm: str, turn_rad: np.ndarray, centre_m: np.ndarray) -> Recording:
    """The recording with ``psm``'s reported tip points turned by the rotation vector ``turn_rad (3,)``
    (first order) about ``centre_m (3,)`` in the ECM frame (its truth and detections unchanged)."""
    reported = dict(recording.T_ecm_psm)
    reported[psm] = reported[psm].copy()
    tips = recording.points_ecm(f"{psm}_tip")
    reported[psm][:, :3, 3] += np.cross(turn_rad, tips - centre_m)
    return dataclasses.replace(recording, T_ecm_psm=reported)


def without_arm(recording: Recording, psm: str, stop: int, start: int = 0) -> Recording:
    """The recording with ``psm``'s keypoints undetected (NaN pixels, confidence 0) on frames
    ``[start, stop)``: an instrument out of view."""
    keypoints = {}
    for name, keypoint in recording.keypoints.items():
        if keypoint.psm == psm:
            pixels, confidence = np.array(keypoint.pixels), np.array(keypoint.confidence)
            pixels[start:stop], confidence[start:stop] = np.nan, 0.0
            keypoint = dataclasses.replace(keypoint, pixels=pixels, confidence=confidence)
        keypoints[name] = keypoint
    return dataclasses.replace(recording, keypoints=keypoints)


def window_arm_errors(recording: Recording, **params) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """The window's allowance for the arms' errors on ``recording`` with the correction off (as on the
    synthetic rig), ``(N, 6, 6)``: its outputs' covariances less those of arms declared exact; what
    re-running it on moved kinematics gives, ``sigma_w^2 K_w K_w^T + sigma_s^2 K_s K_s^T``, the responses
    ``K`` by finite differences (each arm's points turned by 1 mrad about the session's centre for it, and
    shifted by 0.1 mm; the automatic correction's 2 mm prior); the exact arms' covariances; and the
    session's diagnostics."""
    method = GtsamWindowMethod()
    session = method.open_session(StreamSpec.from_recording(recording), **params)
    outputs = [session.update(frame) for frame in recording.frames()]
    T = np.stack([out.T_cam_ecm for out in outputs])
    exact = method.solve(recording, psm_correction_auto=False, **params)
    share = np.stack([out.covariance for out in outputs]) - exact.covariance

    def response(moved: Recording, step: float) -> np.ndarray:
        return se3_log(inverse(T) @ method.solve(moved, **params).T_cam_ecm) / step

    turns, shifts = [], []
    for psm, centre in zip(("psm1", "psm2"), session._arm_error_rows.centres, strict=True):
        for axis in np.eye(3):
            turns.append(response(with_arm_turn(recording, psm, 1e-3 * axis, centre), 1e-3))
            shifts.append(response(with_arm_offset(recording, psm, 1e-4 * axis), 1e-4))
    K_turns, K_shifts = np.stack(turns, axis=-1), np.stack(shifts, axis=-1)
    expected = ARM_ROTATION_SIGMA_RAD**2 * np.einsum("nik,njk->nij", K_turns, K_turns)
    expected += 2e-3**2 * np.einsum("nik,njk->nij", K_shifts, K_shifts)
    return share, expected, exact.covariance, session.diagnostics()
