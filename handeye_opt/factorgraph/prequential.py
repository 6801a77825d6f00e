"""Online choice between the window's drift model and a static hand-eye, by one-step-ahead prediction.

A drift model costs accuracy when nothing drifts: a random walk forgets what a constant hand-eye would
keep (``limits.md``: 3-6x the bound). The batch chooses its model on held-out frames
(:mod:`.selection`); online, the held-out data are the next frame. Each frame's detections are first
predicted by both estimates, neither having seen them, and the robust cost of those predictions is
their prequential score (Dawid 1984). The static estimate is output until the drift model predicts
better by ``standard_errors`` standard errors of an exponentially weighted mean over ``horizon``
frames, and again as soon as it no longer does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from .factors import DEFAULT_ROBUST_K, LeanCamera
from .graph import GraphConfig
from .selection import robust_loss, robust_root_weight
from .spd import solve_spd

_ZERO_ROWS = ((0.0,) * 6, (0.0,) * 6)

_MIN_EFFECTIVE_FRAMES = 10.0
"""The drift model is not chosen on fewer (effective) scored frames than this."""

_ARRAYS_FROM = 40
"""From this many detections :func:`residuals` runs on arrays, below it point by point: its cost on arrays
hardly grows with the detections (~0.35 ms for 4 to 120 on a loaded machine, point by point 0.05 and 0.7),
so a test's sample of ~120 takes half the time, one frame's few a seventh."""


@dataclass(frozen=True)
class StaticChoiceConfig:
    """``horizon_s``: time constant of the score's exponential weighting (s); ``standard_errors``: the
    margin by which the drift model must predict better before it is output.

    The batch's rule is 2 standard errors for its one test; the online choice is tested on every frame,
    so chance crossings add up: at 2 the default random walk was output for a few hundred frames on 3 of
    5 constant synthetic recordings (2000 frames), at 3 on 1 of 5, with no loss on a drift.
    """

    horizon_s: float = 5.0
    standard_errors: float = 3.0


@dataclass(frozen=True)
class Residuals:
    """Whitened reprojection residuals of K detections at one pose (the graph's reprojection factors),
    for the static filter, the prediction scores and the window's innovation gate.

    ``distance (K,)`` is ``|pi(X p) - z| / sigma``, NaN where the point is behind the camera;
    ``whitened (K, 2)`` the residual over sigma; ``jacobian (K, 2, 6)`` its derivative in the pose's
    tangent (rotation, translation; GTSAM's ``Pose3`` convention), when asked for. ``weighted``: both
    are scaled by the root of a robust kernel's IRLS weight at ``distance``, the rows GTSAM linearises
    a robust factor to (:func:`weighted_rows`).
    """

    distance: NDArray[np.float64]
    whitened: NDArray[np.float64]
    jacobian: NDArray[np.float64] | None
    weighted: bool = False


def residuals(
    T_cam_ecm: NDArray[np.float64],
    points_ecm: NDArray[np.float64],
    pixels: NDArray[np.float64],
    sigmas: NDArray[np.float64],
    camera: LeanCamera,
    *,
    with_jacobian: bool,
    robust: str | None = None,
    robust_k: float | None = None,
) -> Residuals:
    """The residuals of detections ``(K, 3)`` m, ``(K, 2)`` px with sigmas ``(K,)`` px at ``T_cam_ecm``;
    with a ``robust`` kernel (``"cauchy"`` or ``"huber"``, width ``robust_k`` sigmas) weighted by it.

    Point by point in scalar arithmetic with the factors' camera (:func:`.factors.reprojection_factor`'s
    model): for the few detections of one frame several times faster than array operations, and run on
    every frame; on arrays from :data:`_ARRAYS_FROM` detections (the tests' samples and joint fits). The
    pose Jacobian is ``J_pi [-R [p]_x, R] = [p x (J_pi R), J_pi R]`` row by row.
    """
    if len(points_ecm) >= _ARRAYS_FROM:
        return _array_residuals(
            T_cam_ecm, points_ecm, pixels, sigmas, camera, with_jacobian=with_jacobian, robust=robust, robust_k=robust_k
        )
    (r00, r01, r02, tx), (r10, r11, r12, ty), (r20, r21, r22, tz) = T_cam_ecm[:3].tolist()
    if robust is not None:
        width = DEFAULT_ROBUST_K[robust] if robust_k is None else robust_k
    distance, whitened, jacobian = [], [], []
    for (px, py, pz), (u0, v0), sigma in zip(points_ecm.tolist(), pixels.tolist(), sigmas.tolist(), strict=True):
        Z = r20 * px + r21 * py + r22 * pz + tz
        if not Z > 1e-6:  # behind the camera (or NaN): no residual, no gradient
            distance.append(math.nan)
            whitened.append((0.0, 0.0))
            jacobian.append(_ZERO_ROWS)
            continue
        X = r00 * px + r01 * py + r02 * pz + tx
        Y = r10 * px + r11 * py + r12 * pz + ty
        u, v, (a, b, c, d, e, f) = camera.project(X, Y, Z)
        wu, wv = (u - u0) / sigma, (v - v0) / sigma
        norm = math.hypot(wu, wv)
        distance.append(norm)
        if not math.isfinite(norm):
            whitened.append((0.0, 0.0))
            jacobian.append(_ZERO_ROWS)
            continue
        root_weight = 1.0 if robust is None else robust_root_weight(norm, robust, width)
        whitened.append((wu * root_weight, wv * root_weight))
        if with_jacobian:
            inv = root_weight / sigma
            # translation block J_pi R / sigma, then the rotation block p x (that row)
            t0 = ((a * r00 + b * r10 + c * r20) * inv, (a * r01 + b * r11 + c * r21) * inv,
                  (a * r02 + b * r12 + c * r22) * inv)  # fmt: skip
            t1 = ((d * r00 + e * r10 + f * r20) * inv, (d * r01 + e * r11 + f * r21) * inv,
                  (d * r02 + e * r12 + f * r22) * inv)  # fmt: skip
            jacobian.append((
                (py * t0[2] - pz * t0[1], pz * t0[0] - px * t0[2], px * t0[1] - py * t0[0], *t0),
                (py * t1[2] - pz * t1[1], pz * t1[0] - px * t1[2], px * t1[1] - py * t1[0], *t1),
            ))  # fmt: skip
    k = len(distance)
    return Residuals(
        np.array(distance, dtype=np.float64),
        np.array(whitened, dtype=np.float64).reshape(k, 2),
        np.array(jacobian, dtype=np.float64).reshape(k, 2, 6) if with_jacobian else None,
        robust is not None,
    )


def _array_residuals(
    T_cam_ecm: NDArray[np.float64],
    points_ecm: NDArray[np.float64],
    pixels: NDArray[np.float64],
    sigmas: NDArray[np.float64],
    camera: LeanCamera,
    *,
    with_jacobian: bool,
    robust: str | None,
    robust_k: float | None,
) -> Residuals:
    """:func:`residuals` on arrays: the same model (the camera's scalar formulas broadcast) and values."""
    R = T_cam_ecm[:3, :3]
    X, Y, Z = (points_ecm @ R.T + T_cam_ecm[:3, 3]).T
    in_front = Z > 1e-6  # NaN compares false: behind the camera, no residual
    u, v, (a, b, c, d, e, f) = camera.project(X, Y, np.where(in_front, Z, 1.0))
    wu, wv = (u - pixels[:, 0]) / sigmas, (v - pixels[:, 1]) / sigmas
    distance = np.where(in_front, np.hypot(wu, wv), np.nan)
    valid = np.isfinite(distance)
    root_weight = np.ones_like(distance)
    if robust is not None:
        width = DEFAULT_ROBUST_K[robust] if robust_k is None else robust_k
        with np.errstate(invalid="ignore", divide="ignore"):
            if robust == "cauchy":
                root_weight = width / np.sqrt(width * width + distance * distance)
            else:
                root_weight = np.where(distance <= width, 1.0, np.sqrt(width / distance))
    root_weight = np.where(valid, root_weight, 0.0)
    whitened = np.where(valid[:, None], np.stack([wu, wv], axis=1) * root_weight[:, None], 0.0)
    jacobian = None
    if with_jacobian:
        J_pi = np.stack([np.stack([a, b, c], axis=1), np.stack([d, e, f], axis=1)], axis=1)  # (K, 2, 3)
        scale = np.where(valid, root_weight / sigmas, 0.0)
        translation = (J_pi @ R) * scale[:, None, None]
        rotation = np.cross(points_ecm[:, None, :], translation)
        jacobian = np.where(valid[:, None, None], np.concatenate([rotation, translation], axis=2), 0.0)
    return Residuals(distance, whitened, jacobian, robust is not None)


def weighted_rows(at: Residuals) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]] | None:
    """The Gauss-Newton rows of the detections in front of the camera, as GTSAM linearises a robust
    factor: Jacobian ``(M, 2, 6)`` and residual ``(M, 2)`` of :func:`residuals` evaluated with the kernel
    and the Jacobian, and the mask ``(K,)`` of those detections; None when there are none."""
    if not (at.weighted and at.jacobian is not None):
        raise ValueError("weighted_rows needs residuals evaluated with a robust kernel and the Jacobian")
    valid = np.isfinite(at.distance)
    if valid.all():  # the usual case: no copies
        return at.jacobian, at.whitened, valid
    if valid.any():
        return at.jacobian[valid], at.whitened[valid], valid
    return None


class StaticFilter:
    """A constant hand-eye ``T_cam_ecm (4, 4)`` and its information ``(6, 6)``, refined frame by frame.

    Each update is one Gauss-Newton step of the robust reprojection cost (the graph's factors, weighted
    as GTSAM weights a robust factor) around a Gaussian summary of the frames so far: an information
    filter with no process noise, the recursive form of the batch's static model, at a cost that does
    not grow with the frames seen. A single pose has no graph to eliminate, so the step is solved
    directly; GTSAM's Python factors would cost ~35 us per detection here, on every frame. The frames'
    residuals come weighted by the graph's kernel (:func:`residuals`).
    """

    def __init__(self) -> None:
        self.T_cam_ecm = np.eye(4)
        self.information = np.eye(6)
        self.failed_updates = 0

    def reset(self, T_cam_ecm: NDArray[np.float64], covariance: NDArray[np.float64]) -> None:
        """Start again from ``(T_cam_ecm, covariance)``: the past the filter summarised is dropped. A
        covariance that cannot be inverted is counted in :attr:`failed_updates` and the state kept."""
        try:
            information = np.linalg.inv(covariance)
        except np.linalg.LinAlgError:
            information = None
        if information is None or not (np.isfinite(information).all() and np.isfinite(T_cam_ecm).all()):
            self.failed_updates += 1
            return
        self.T_cam_ecm = np.array(T_cam_ecm, dtype=np.float64)
        self.information = information

    def update(self, at_estimate: Residuals) -> None:
        """One step with a frame's residuals at :attr:`T_cam_ecm` (weighted by the graph's kernel, with
        Jacobians); a failed step is counted and the frame skipped."""
        rows = weighted_rows(at_estimate)
        if rows is None:
            return
        J, r = rows[0].reshape(-1, 6), rows[1].reshape(-1)
        information = self.information + J.T @ J
        gradient = J.T @ r
        try:
            step = -solve_spd(information, gradient)
        except np.linalg.LinAlgError:
            self.failed_updates += 1
            return
        T = gtsam.Pose3(self.T_cam_ecm).retract(step).matrix()
        if not math.isfinite(T.sum() + information.sum()):  # a sum of finite values of this size is finite
            self.failed_updates += 1
            return
        self.T_cam_ecm = T
        self.information = information  # symmetric: J^T J is (numpy's product of a matrix with its transpose)


def prediction_costs(static: Residuals, drift: Residuals, graph: GraphConfig) -> tuple[float, float, int]:
    """Robust cost (the graph's: ``sum rho(|r| / sigma)``) of one frame's detections under two predictions.

    Returns the static and the drift cost and the number of detections scored: those in front of the
    camera under both poses, so the two sums compare like with like.
    """
    scored = np.isfinite(static.distance) & np.isfinite(drift.distance)
    static_cost = float(robust_loss(static.distance[scored], graph.robust, graph.robust_k).sum())
    drift_cost = float(robust_loss(drift.distance[scored], graph.robust, graph.robust_k).sum())
    return static_cost, drift_cost, int(scored.sum())


class ModelChoice:
    """Whether to output the drift model: an exponentially weighted test of the prediction-cost gap.

    The gap ``d_t = cost_static - cost_drift`` (positive where the drift model predicted frame ``t``
    better) is averaged with weights ``(1 - 1/horizon)^age``; its standard error uses the effective
    number of frames of those weights, and no switch is made on fewer than ten. Frames are taken as
    independent, so on correlated residuals (kinematic errors) the standard error is too small and the
    drift model is chosen more readily. Once chosen it stays while its mean gap is positive (hysteresis).
    """

    def __init__(self, horizon_frames: float, standard_errors: float) -> None:
        self._decay = 1.0 - 1.0 / max(horizon_frames, 1.0)
        self._k = standard_errors
        self.switches = 0
        self.reset()

    def reset(self) -> None:
        """Forget the scores; the static estimate is output."""
        self.drift = False
        self._weight = self._weight2 = self._sum = self._sum2 = 0.0

    def add(self, cost_static: float, cost_drift: float) -> None:
        """One frame's prediction costs; updates :attr:`drift`."""
        gap = cost_static - cost_drift
        self._weight = self._decay * self._weight + 1.0
        self._weight2 = self._decay**2 * self._weight2 + 1.0
        self._sum = self._decay * self._sum + gap
        self._sum2 = self._decay * self._sum2 + gap * gap
        mean = self._sum / self._weight
        variance = max(self._sum2 / self._weight - mean * mean, 0.0)
        effective = self._weight**2 / self._weight2
        if self.drift:  # hysteresis: the drift model stays while it predicts better at all
            drift = mean > 0.0
        else:
            drift = effective >= _MIN_EFFECTIVE_FRAMES and mean > self._k * math.sqrt(variance / effective)
        self.switches += int(drift != self.drift)
        self.drift = drift
