"""The factors of the hand-eye graph: keypoint reprojection, optical-axis prior, motion priors, noise models.

Every variable ``X_t`` is a ``gtsam.Pose3`` holding ``T_cam_ecm`` at frame ``t``; its tangent is GTSAM's
``[omega, v]`` with ``X = X_hat * Exp(xi)``. Python callbacks (``gtsam.CustomFactor``) are kept lean
(scalar arithmetic, no temporary arrays beyond the Jacobians) and never raise: a failure inside a
callback would leave iSAM2 broken for good (see ``docs/methods/gtsam.md``), so a point behind the
camera or a non-finite value makes the factor inactive (zero error, zero Jacobian) and is counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import gtsam
import numpy as np
from numpy.typing import NDArray
from scipy import integrate

from ..camera import Camera

ROBUST_KERNELS = ("cauchy", "huber")
DEFAULT_ROBUST_K = {"cauchy": 2.3849, "huber": 1.345}
"""Kernel widths in whitened units (sigmas) with 95 % efficiency on Gaussian data."""


@dataclass
class CallbackCounters:
    """Counts of what the callbacks met (shared by all factors of one graph)."""

    calls: int = 0
    behind_camera: int = 0
    non_finite: int = 0
    exceptions: int = 0

    def as_dict(self) -> dict[str, int]:
        return {
            "callback_calls": self.calls,
            "callback_behind_camera": self.behind_camera,
            "callback_non_finite": self.non_finite,
            "callback_exceptions": self.exceptions,
        }


@dataclass(frozen=True)
class LeanCamera:
    """The camera's OpenCV model as plain floats, for per-point projection inside callbacks.

    Same model as :meth:`handeye_opt.camera.Camera.project_with_jacobian` (rational radial, tangential
    and thin-prism terms), evaluated for one point with scalar arithmetic (~10x faster for one point).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    coeffs: tuple[float, ...] = field(default=(0.0,) * 12)

    @classmethod
    def from_camera(cls, camera: Camera) -> LeanCamera:
        full = np.zeros(12)
        full[: camera.dist.size] = camera.dist
        K = camera.K
        return cls(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), tuple(float(c) for c in full))

    def project(self, X: float, Y: float, Z: float) -> tuple[float, float, tuple[float, ...]]:
        """Pixel ``(u, v)`` and the row-major 2x3 Jacobian ``d(u, v)/d(X, Y, Z)`` of one point (m, ``Z > 0``)."""
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = self.coeffs
        inv_z = 1.0 / Z
        x, y = X * inv_z, Y * inv_z
        r2 = x * x + y * y
        num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        radial = num / den
        d_radial = ((k1 + r2 * (2 * k2 + 3 * k3 * r2)) * den - num * (k4 + r2 * (2 * k5 + 3 * k6 * r2))) / (den * den)
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + r2 * (s1 + s2 * r2)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + r2 * (s3 + s4 * r2)
        prism_x, prism_y = s1 + 2 * s2 * r2, s3 + 2 * s4 * r2
        a = radial + 2 * x * x * d_radial + 2 * p1 * y + 6 * p2 * x + 2 * x * prism_x
        b = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y + 2 * y * prism_x
        c = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y + 2 * x * prism_y
        d = radial + 2 * y * y * d_radial + 6 * p1 * y + 2 * p2 * x + 2 * y * prism_y
        fx, fy = self.fx, self.fy
        jac = (
            fx * a * inv_z, fx * b * inv_z, -fx * (a * x + b * y) * inv_z,
            fy * c * inv_z, fy * d * inv_z, -fy * (c * x + d * y) * inv_z,
        )  # fmt: skip
        return fx * xd + self.cx, fy * yd + self.cy, jac


@lru_cache(maxsize=16)
def robust_kernel(robust: str, k: float | None = None) -> gtsam.noiseModel.mEstimator.Base:
    """The Cauchy or Huber M-estimator of width ``k`` sigmas (default 95 % efficiency)."""
    width = DEFAULT_ROBUST_K[robust] if k is None else float(k)
    if robust == "cauchy":
        return gtsam.noiseModel.mEstimator.Cauchy.Create(width)
    if robust == "huber":
        return gtsam.noiseModel.mEstimator.Huber.Create(width)
    raise ValueError(f"robust kernel {robust!r}; choose one of {', '.join(ROBUST_KERNELS)}")


def robust_model(base: gtsam.noiseModel.Base, robust: str, k: float | None = None) -> gtsam.noiseModel.Base:
    """Wrap ``base`` in a Cauchy or Huber M-estimator of width ``k`` sigmas (default 95 % efficiency)."""
    return gtsam.noiseModel.Robust.Create(robust_kernel(robust, k), base)


@lru_cache(maxsize=16)
def robust_covariance_scale(robust: str, k: float | None = None) -> float:
    """Factor taking a marginal covariance of robust 2-D factors to the M-estimator's covariance.

    GTSAM linearises a robust factor with its IRLS weight ``w(s) = rho'(s) / s`` at the whitened residual
    norm ``s``, so marginals are ``(sum w J^T J)^-1 ~ (J^T J)^-1 / E[w]``. The estimator's own covariance is
    the sandwich ``A^-1 B A^-1``; for a 2-D isotropic Gaussian residual (``s`` Rayleigh) ``A = E[w + w'(s)
    s / 2] J^T J`` and ``B = E[w^2 s^2 / 2] J^T J``. The ratio of the two, ``E[w] B / A^2``, depends on the
    kernel only: 0.826 for Cauchy at 2.3849 (the GTSAM marginal is 1.29x the estimator's variance, which
    is 1.06x least squares', its 95 % efficiency), 0.959 for Huber at 1.345. Exact where the detections
    dominate the pose; the motion-model part of a covariance is scaled too, a few-percent approximation.
    """
    width = DEFAULT_ROBUST_K[robust] if k is None else float(k)
    if robust == "cauchy":
        w = lambda s: 1.0 / (1.0 + (s / width) ** 2)  # noqa: E731
        dw = lambda s: -2.0 * s / width**2 / (1.0 + (s / width) ** 2) ** 2  # noqa: E731
    elif robust == "huber":
        w = lambda s: 1.0 if s <= width else width / s  # noqa: E731
        dw = lambda s: 0.0 if s <= width else -width / s**2  # noqa: E731
    else:
        raise ValueError(f"robust kernel {robust!r}; choose one of {', '.join(ROBUST_KERNELS)}")

    def expect(f) -> float:
        # the Rayleigh density beyond 40 sigmas is below 1e-340: a finite range with the kink as break point
        return integrate.quad(lambda s: f(s) * s * math.exp(-0.5 * s * s), 0.0, 40.0, points=[min(width, 40.0)])[0]

    A = expect(lambda s: w(s) + 0.5 * s * dw(s))
    B = expect(lambda s: 0.5 * (w(s) * s) ** 2)
    return expect(w) * B / A**2


def detection_model(sigma_px: float, confidence: float, robust: str, k: float | None = None) -> gtsam.noiseModel.Base:
    """Isotropic pixel noise ``sigma_px / sqrt(confidence)`` under the robust kernel."""
    sigma = sigma_px / math.sqrt(max(confidence, 1e-6))
    return robust_model(gtsam.noiseModel.Isotropic.Sigma(2, sigma), robust, k)


def reprojection_factor(
    key: int,
    point_ecm: NDArray[np.float64],
    pixel: NDArray[np.float64],
    camera: LeanCamera,
    model: gtsam.noiseModel.Base,
    counters: CallbackCounters,
    offset_key: int | None = None,
    velocity_ecm: NDArray[np.float64] | None = None,
    correction_key: int | None = None,
) -> gtsam.CustomFactor:
    """Reprojection of a known ECM point through ``X = T_cam_ecm`` and the distorted camera.

    Error ``e = pi(X * p_ecm) - z`` (px, 2). With ``offset_key`` (a 1-vector variable ``delta``, s) the
    point is ``p_ecm + delta * velocity_ecm``: the kinematics sampled ``delta`` later than the video.
    With ``correction_key`` (a 3-vector ``b``, m, in the ECM frame) the point is shifted by ``b``: its
    arm's kinematic error. Jacobians ``de/dxi = J_pi(p_cam) [-R [p]_x, R]`` (``Pose3.transformFrom``),
    ``de/ddelta = J_pi R v``, ``de/db = J_pi R``.
    """
    px, py, pz = (float(c) for c in point_ecm)
    zu, zv = float(pixel[0]), float(pixel[1])
    vx, vy, vz = (0.0, 0.0, 0.0) if velocity_ecm is None else (float(c) for c in velocity_ecm)
    extra = [k for k in (offset_key, correction_key) if k is not None]
    keys = [key, *extra]
    dims = [6] + [1 if k == offset_key else 3 for k in extra]
    fixed_point = np.array([px, py, pz])

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> NDArray[np.float64]:
        counters.calls += 1
        try:
            pose = values.atPose3(key)
            point = fixed_point
            if offset_key is not None:
                delta = float(values.atVector(offset_key)[0])
                point = np.array([px + delta * vx, py + delta * vy, pz + delta * vz])
            if correction_key is not None:
                point = point + values.atVector(correction_key)
            H_pose = np.empty((3, 6), order="F")
            X, Y, Z = pose.transformFrom(point, H_pose)
            if not Z > 1e-6:
                counters.behind_camera += 1
                return _inactive(H, dims)
            u, v, jac = camera.project(X, Y, Z)
            if not (math.isfinite(u) and math.isfinite(v)):
                counters.non_finite += 1
                return _inactive(H, dims)
            if H is not None:
                J_pi = np.array(jac).reshape(2, 3)
                H[0] = J_pi @ H_pose
                if extra:
                    J_point = J_pi @ pose.rotation().matrix()
                    for i, extra_key in enumerate(extra, start=1):
                        H[i] = (J_point @ np.array([vx, vy, vz])).reshape(2, 1) if extra_key == offset_key else J_point
            return np.array([u - zu, v - zv])
        except Exception:  # a callback must never raise (iSAM2 would stay broken)
            counters.exceptions += 1
            return _inactive(H, dims)

    return gtsam.CustomFactor(model, keys, error)


def linearised_factor(
    key: int, jacobian: NDArray[np.float64], residual: NDArray[np.float64], linearization: gtsam.Values
) -> gtsam.LinearContainerFactor:
    """One pose's factors as GTSAM linearises them at ``linearization`` (which holds ``key``), in one factor.

    ``jacobian (M, 2, 6)`` and ``residual (M, 2)`` are the whitened (and robust-weighted) rows of ``M``
    reprojection factors at that pose: the linear factor ``|J dxi + r|^2`` (``A = J``, ``b = -r``).
    A ``gtsam.LinearContainerFactor`` evaluates it in C++ about its linearisation point, so iSAM2 never
    calls back into Python for it, where each callback also copies the whole window's ``Values``.
    """
    rows = jacobian.reshape(-1, 6)
    b = -residual.reshape(-1)
    linear = gtsam.JacobianFactor(key, rows, b, gtsam.noiseModel.Unit.Create(len(b)))
    return gtsam.LinearContainerFactor(linear, linearization)


def _inactive(H: list | None, dims: list[int]) -> NDArray[np.float64]:
    if H is not None:
        for i, dim in enumerate(dims):
            H[i] = np.zeros((2, dim))
    return np.zeros(2)


def axis_prior(key: int, scope_axis_ecm: NDArray[np.float64], sigma_rad: float) -> gtsam.NonlinearFactor:
    """Optical axis parallel to the scope axis: ``R_cam_ecm @ scope_axis_ecm = e_z`` (2-dof, ``sigma_rad``).

    GTSAM's ``AttitudeFactorPose3(key, nRef, model, bMeasured)`` penalises the angle between
    ``nRef`` and ``R * bMeasured``; with ``R = R_cam_ecm``, ``nRef = e_z`` (camera optical axis) and
    ``bMeasured = scope_axis_ecm``, no callback.
    """
    model = gtsam.noiseModel.Isotropic.Sigma(2, sigma_rad)
    axis = np.asarray(scope_axis_ecm, dtype=np.float64)
    return gtsam.AttitudeFactorPose3(key, gtsam.Unit3(np.array([0.0, 0.0, 1.0])), model, gtsam.Unit3(axis))


def pose_prior(key: int, T_cam_ecm: NDArray[np.float64], covariance: NDArray[np.float64]) -> gtsam.NonlinearFactor:
    """Gaussian prior on ``X`` around ``T_cam_ecm`` (4, 4) with a (6, 6) tangent covariance."""
    return gtsam.PriorFactorPose3(key, gtsam.Pose3(T_cam_ecm), gtsam.noiseModel.Gaussian.Covariance(covariance))


def random_walk_factor(key_prev: int, key: int, sigmas_per_step: NDArray[np.float64]) -> gtsam.NonlinearFactor:
    """``X_{t-1}^{-1} X_t = I`` with diagonal tangent sigmas ``(6,)`` for this step (rad, m)."""
    return gtsam.BetweenFactorPose3(key_prev, key, gtsam.Pose3(), gtsam.noiseModel.Diagonal.Sigmas(sigmas_per_step))


_D_E1_D_V = np.concatenate([-0.5 * np.eye(6), np.zeros((6, 6))])
"""The constant-velocity error's derivative ``(12, 6)`` in either velocity per second of ``dt``: ``e1`` holds
``-dt (V_{t-1} + V_t) / 2``."""
_D_E2_D_V0 = np.concatenate([np.zeros((6, 6)), -np.eye(6)])
"""The rest of its derivative ``(12, 6)`` in ``V_{t-1}`` (``e2 = V_t - V_{t-1}``); in ``V_t`` it is the negative."""
_ZEROS_6 = np.zeros((6, 6))


def constant_velocity_factor(
    keys: tuple[int, int, int, int],
    dt: float,
    accel_density: NDArray[np.float64],
    counters: CallbackCounters,
    jitter_density: NDArray[np.float64] | None = None,
) -> gtsam.CustomFactor:
    """White-noise-acceleration prior between ``(X_{t-1}, V_{t-1})`` and ``(X_t, V_t)``.

    ``V`` (6-vector, rad/s and m/s) is the body-frame velocity of the hand-eye's drift. The exact
    discretisation of a continuous white-noise acceleration of density ``Qc = diag(accel_density)``
    (rad^2/s^3, m^2/s^3) gives ``e = [Log(X_{t-1}^{-1} X_t) - dt V_{t-1}; V_t - V_{t-1}]`` with covariance
    ``[[dt^3/3, dt^2/2], [dt^2/2, dt]] (x) Qc``. The factor uses the equivalent decorrelated error
    (a unit-determinant linear map of ``e``, so the same likelihood)

        e1 = Log(X_{t-1}^{-1} X_t) - dt (V_{t-1} + V_t) / 2,   cov dt^3/12 Qc
        e2 = V_t - V_{t-1},                                    cov dt Qc

    whose diagonal noise model keeps GTSAM's elimination well conditioned (the correlated 12x12 model
    made it report an indeterminate system). ``jitter_density`` (6,) (rad^2/s, m^2/s) adds a random-walk
    component to ``e1`` (pose jitter on top of the smooth drift); it also bounds the stiffness of the
    chain, which keeps Cholesky elimination (iSAM2's fast path) well posed.
    """
    model = _constant_velocity_noise(dt, accel_density, jitter_density)
    kx0, kv0, kx1, kv1 = keys

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> NDArray[np.float64]:
        counters.calls += 1
        try:
            X0, X1 = values.atPose3(kx0), values.atPose3(kx1)
            e, jacobians = _constant_velocity_error(X0, values.atVector(kv0), X1, values.atVector(kv1), dt)
            if H is not None:
                H[0], H[1], H[2], H[3] = jacobians
            return e
        except Exception:  # never raise from a callback
            counters.exceptions += 1
            if H is not None:
                for i in range(4):
                    H[i] = np.zeros((12, 6))
            return np.zeros(12)

    return gtsam.CustomFactor(model, list(keys), error)


def linearised_constant_velocity_factor(
    keys: tuple[int, int, int, int],
    dt: float,
    accel_density: NDArray[np.float64],
    linearization: gtsam.Values,
    jitter_density: NDArray[np.float64] | None = None,
) -> gtsam.LinearContainerFactor:
    """:func:`constant_velocity_factor` as GTSAM linearises it at ``linearization`` (which holds the four
    ``keys``), as a ``gtsam.LinearContainerFactor`` (C++, evaluated in local coordinates about that point).

    The error and its Jacobians are computed here, once. The wrapper's ``JacobianFactor`` takes at most
    three keys, so a ``CustomFactor`` whose callback only returns them is linearised to the four-key
    factor (60-90 us a frame, where linearising the nonlinear factor through its callback cost 90-130 us).
    """
    X0, X1 = linearization.atPose3(keys[0]), linearization.atPose3(keys[2])
    V0, V1 = linearization.atVector(keys[1]), linearization.atVector(keys[3])
    e, jacobians = _constant_velocity_error(X0, V0, X1, V1, dt)

    def rows(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> NDArray[np.float64]:
        if H is not None:
            H[0], H[1], H[2], H[3] = jacobians
        return e

    factor = gtsam.CustomFactor(_constant_velocity_noise(dt, accel_density, jitter_density), list(keys), rows)
    return gtsam.LinearContainerFactor(factor.linearize(linearization), linearization)


def _constant_velocity_noise(
    dt: float, accel_density: NDArray[np.float64], jitter_density: NDArray[np.float64] | None
) -> gtsam.noiseModel.Diagonal:
    """The diagonal noise of :func:`constant_velocity_factor`'s ``[e1; e2]`` over a step of ``dt`` s."""
    jitter = np.zeros(6) if jitter_density is None else jitter_density
    return gtsam.noiseModel.Diagonal.Sigmas(
        np.sqrt(np.concatenate([dt**3 / 12.0 * accel_density + dt * jitter, dt * accel_density]))
    )


def _constant_velocity_error(
    X0: gtsam.Pose3, V0: NDArray[np.float64], X1: gtsam.Pose3, V1: NDArray[np.float64], dt: float
) -> tuple[NDArray[np.float64], tuple[NDArray[np.float64], ...]]:
    """:func:`constant_velocity_factor`'s unwhitened error ``(12,)`` and its Jacobians ``(12, 6)`` in
    ``X0, V0, X1, V1``."""
    H0, H1, HL = (np.empty((6, 6), order="F") for _ in range(3))
    xi = gtsam.Pose3.Logmap(X0.between(X1, H0, H1), HL)
    jacobians = (
        np.concatenate([HL @ H0, _ZEROS_6]),
        dt * _D_E1_D_V + _D_E2_D_V0,
        np.concatenate([HL @ H1, _ZEROS_6]),
        dt * _D_E1_D_V - _D_E2_D_V0,
    )
    return np.concatenate([xi - 0.5 * dt * (V0 + V1), V1 - V0]), jacobians


def velocity_prior(key: int, sigmas: NDArray[np.float64]) -> gtsam.NonlinearFactor:
    """Zero-mean prior on a drift velocity ``V`` (6,) with sigmas (rad/s, m/s)."""
    return gtsam.PriorFactorVector(key, np.zeros(6), gtsam.noiseModel.Diagonal.Sigmas(sigmas))


def offset_prior(key: int, sigma_s: float, mean_s: float = 0.0) -> gtsam.NonlinearFactor:
    """Prior ``N(mean_s, sigma_s^2)`` on the time offset ``delta`` (1-vector, s)."""
    return gtsam.PriorFactorVector(key, np.array([mean_s]), gtsam.noiseModel.Isotropic.Sigma(1, sigma_s))
