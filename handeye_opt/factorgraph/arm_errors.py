"""The arms' kinematic errors that neither method estimates, allowed for in the covariance (Schmidt).

Offsets of an arm's yaw and pitch joints turn its points about its RCM: about the points' centroid, a shift
(the arm correction's) and a turn, which neither method estimates and which the hand-eye's weakly held
rotation takes up (two tips a frame). Where the correction is off, each arm's shift is not estimated
either: the estimate takes the arms as exact, while their difference along the camera's axis, which
detections barely see, moves the pose. Both methods add a consider covariance: the errors held at zero in
the estimate and allowed for at their priors, ``sigma_w^2 K_w K_w^T`` for the turns
(:data:`ARM_ROTATION_SIGMA_RAD` per axis) and ``sigma_s^2 K_s K_s^T`` for the shifts (the correction's prior
per axis), with ``K (6, 6 A)`` the pose's response to each arm's turn about each axis, then to its shift
along each axis. The batch reads ``K`` off its linearised graph, for turns about each arm's centroid over
the recording; the window follows it frame by frame (:class:`ArmErrorResponse`, with :class:`ArmErrorRows`),
for turns about the centroid where the arm is first seen. A turn about one centre is a turn about another
plus a shift, so the two differ by the shifts' share.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .factors import DEFAULT_ROBUST_K
from .prequential import Residuals
from .spd import solve_spd

ARM_ROTATION_SIGMA_RAD = math.radians(1.0)
"""Prior sigma (rad, per axis) of each arm's turn about its points' centroid, where the session allows for
arm errors. 1 deg is the simulator presets' 0.3-1.2 deg joint offsets and the low end of the dVRK's
0.5-5 deg (``dvrk.md``, *Error magnitudes*)."""


def arm_error_covariance(
    response: NDArray[np.float64], rotation_sigma_rad: float, shift_sigma_m: float = 0.0
) -> NDArray[np.float64]:
    """What the arms' turns and shifts add to the poses' covariance, ``(..., 6, 6)``: ``sigma_w^2 K_w K_w^T +
    sigma_s^2 K_s K_s^T`` from the poses' response ``K (..., 6, 6 A)`` (tangent per rad of each arm's turn
    about each axis, then per m of its shift along each axis), turns at ``rotation_sigma_rad`` and shifts
    at ``shift_sigma_m`` per axis (0: the shifts are estimated, or the arms' shifts are not allowed for)."""
    half = response.shape[-1] // 2
    turns, shifts = response[..., :half], response[..., half:]
    covariance = rotation_sigma_rad**2 * (turns @ np.swapaxes(turns, -1, -2))
    if shift_sigma_m > 0.0:
        covariance = covariance + shift_sigma_m**2 * (shifts @ np.swapaxes(shifts, -1, -2))
    return covariance


@dataclass(frozen=True)
class ErrorRows:
    """One frame's (or fit's) Gauss-Newton products from :class:`ArmErrorRows`: ``information = J^T M J (6, 6)``
    and ``cross = J^T M D (6, 6 A)``."""

    information: NDArray[np.float64]
    cross: NDArray[np.float64]


class ArmErrorRows:
    """Each frame's Gauss-Newton rows and their derivatives in the ``arms`` arms' turns about fixed centres
    (:attr:`centres` ``(A, 3)`` m: the centroid of each arm's points where it is first seen; fixed, so that a
    response is to one turn throughout) and in their shifts, under the graph's ``robust`` kernel (``None``,
    ``"cauchy"`` or ``"huber"``, width ``robust_k`` sigmas).

    A turn ``w`` of arm ``a`` moves a point by ``w x (p - c_a)``, a shift ``s`` by ``s``, and a detection's
    whitened residual by ``D_w w`` and ``D_s s``: ``D_s`` is its translation Jacobian ``J_t`` (``p`` enters as
    ``R p + t``), ``D_w = -J_t [l]x`` with ``l = p - c_a``. A robust step's gradient ``J^T psi(r)`` moves with
    the residual by ``w M``, ``M = I + (psi'(|r|) / w(|r|) - 1) r r^T / |r|^2``: the IRLS weight ``w`` across
    the residual, the kernel's slope along it (Cauchy: ``(1 - u^2/k^2) / (1 + u^2/k^2)`` of ``w`` at
    ``u = |r|``; Huber: 1 inside ``k``, 0 beyond). With ``w`` alone (fixed weights) the window's response was
    10-53 % off re-running it on moved kinematics (median over frames; now 0.6-10 %), a frame's pull
    against its prior overstated.
    """

    def __init__(self, arms: int, robust: str | None, robust_k: float | None) -> None:
        self.centres = np.full((arms, 3), np.nan)
        self._unplaced = True
        self._robust = robust
        self._width = None if robust is None else (DEFAULT_ROBUST_K[robust] if robust_k is None else robust_k)

    def __call__(
        self, at: Residuals, points_ecm: NDArray[np.float64], arm: NDArray[np.intp], *, fit: bool = False
    ) -> ErrorRows | None:
        """The products of the detections in front of the camera, from their kernel-weighted residuals ``at``
        with Jacobians, points ``(K, 3)`` m and arms ``(K,)``; None without any. ``fit``: ``M = I``, for a
        least-squares fit on inliers, which the kernel's weights stand for. An arm seen for the first time
        gets its centre."""
        if self._unplaced:
            for a in set(arm.tolist()):
                if math.isnan(self.centres[a, 0]):
                    self.centres[a] = points_ecm[arm == a].mean(axis=0)
            self._unplaced = bool(np.isnan(self.centres[:, 0]).any())
        jacobian = at.jacobian
        if jacobian is None:
            return None
        valid = np.isfinite(at.distance)
        whitened, distance = at.whitened, at.distance
        if not valid.all():
            if not valid.any():
                return None
            jacobian, arm, points_ecm = jacobian[valid], arm[valid], points_ecm[valid]
            whitened, distance = whitened[valid], distance[valid]
        n, arms = len(arm), len(self.centres)
        MJ = jacobian  # M applied to each detection's rows: along its residual, scaled by the slope ratio
        if not fit and self._robust is not None:
            direction = whitened / np.maximum(np.sqrt((whitened * whitened).sum(axis=1)), 1e-300)[:, None]
            along = (self._slope_ratio(distance) - 1.0)[:, None] * (direction[:, :, None] * jacobian).sum(axis=1)
            MJ = jacobian + direction[:, :, None] * along[:, None, :]
        information = jacobian.reshape(-1, 6).T @ MJ.reshape(-1, 6)
        # J_k^T M_k J_t,k (6, 3) per detection, then summed per arm, turned through -[l]x for the turns
        point = np.swapaxes(MJ, 1, 2) @ jacobian[:, :, 3:]
        skew = np.zeros((n, 3, 3))  # [l]x
        lever = points_ecm - self.centres[arm]
        skew[:, _SKEW_ROWS, _SKEW_COLUMNS] = lever
        skew[:, _SKEW_COLUMNS, _SKEW_ROWS] = -lever
        of_arm = np.zeros((arms, n))
        of_arm[arm, np.arange(n)] = 1.0
        turns = -(of_arm @ (point @ skew).reshape(n, 18)).reshape(arms, 6, 3)
        shifts = (of_arm @ point.reshape(n, 18)).reshape(arms, 6, 3)
        cross = np.concatenate([turns, shifts]).transpose(1, 0, 2).reshape(6, -1)
        return ErrorRows(information, cross)

    def _slope_ratio(self, distance: NDArray[np.float64]) -> NDArray[np.float64]:
        """``psi'(u) / w(u)`` per detection at whitened residual norms ``u (K,)``."""
        if self._robust is None:
            return np.ones_like(distance)
        if self._robust == "cauchy":
            ratio = (distance / self._width) ** 2
            return (1.0 - ratio) / (1.0 + ratio)
        return (distance <= self._width).astype(np.float64)


_SKEW_ROWS, _SKEW_COLUMNS = np.array([2, 0, 1]), np.array([1, 2, 0])
"""Where a vector's components sit in its cross-product matrix (``[l]x[2, 1] = l[0]``, ...)."""


class ArmErrorResponse:
    """The response ``S (6, 6 A)`` of a recursive pose estimate to the ``arms`` arms' turns and shifts, from
    each frame's :class:`ArmErrorRows`.

    A robust Gauss-Newton step from the prediction, which carries ``S``, with posterior covariance ``P+``
    moves the estimate by ``-P+ J^T psi(r)``, so ``S <- S - P+ (J^T M J S + J^T M D)`` (:meth:`update`):
    the window's smoother under its factors linearised at the prediction, and the static filter, with
    ``P+`` its inverted information. A prediction moves the estimate alike for every error, so it leaves
    ``S`` as it is.
    """

    def __init__(self, arms: int) -> None:
        self.response = np.zeros((6, 6 * arms))

    def covariance(self, shift_sigma_m: float) -> NDArray[np.float64]:
        """``(6, 6)``: the errors' share of the pose's covariance, the turns at :data:`ARM_ROTATION_SIGMA_RAD`
        and the shifts at ``shift_sigma_m`` per axis (0: not allowed for)."""
        return arm_error_covariance(self.response, ARM_ROTATION_SIGMA_RAD, shift_sigma_m)

    def reset(self, start: ArmErrorResponse | None = None) -> None:
        """Start from the response of the estimate ``start`` this one starts from, else from zero."""
        self.response = np.zeros_like(self.response) if start is None else start.response.copy()

    def start(
        self, rows: ErrorRows | None, prior_covariance: NDArray[np.float64], covariance: NDArray[np.float64]
    ) -> None:
        """The response of an estimate started from a pose fitted to detections alone (the window's PnP over
        its buffered frames, a restart's refit): the fit's ``S_0 = -(J^T J)^-1 J^T D`` from their rows at it
        (``ArmErrorRows(..., fit=True)``), entering as a prior
        ``prior_covariance (6, 6)`` beside priors that do not move with the errors (the optical axis'),
        posterior ``covariance (6, 6)``: ``S = P Lambda_prior S_0``. Zero without rows."""
        self.reset()
        if rows is None:
            return
        try:
            fit = -solve_spd(rows.information, rows.cross)
            self.response = covariance @ solve_spd(prior_covariance, fit)
        except np.linalg.LinAlgError:  # a fit the kernel left too few detections to hold: none
            self.reset()

    def update(self, rows: ErrorRows | None, covariance: NDArray[np.float64]) -> None:
        """One frame's rows at the prediction and the estimate's posterior ``covariance (6, 6)``."""
        if rows is not None:
            self.response = self.response - covariance @ (rows.information @ self.response + rows.cross)
