"""The arms' turns: each arm's kinematic points turned about their centroid, allowed for in the covariance.

Offsets of an arm's yaw and pitch joints turn its points about its RCM: about the points' centroid, a shift
(the arm correction's) and a turn, which neither method estimates and which the hand-eye's weakly held
rotation takes up (two tips a frame). Both methods add a consider covariance (Schmidt): the turns held at
zero in the estimate and allowed for at :data:`ARM_ROTATION_SIGMA_RAD` per axis, ``sigma^2 K K^T`` with
``K (6, 3 A)`` the pose's response to each arm's turn about each axis. The batch reads ``K`` off its
linearised graph, for turns about each arm's centroid over the recording; the window follows it frame by
frame (:class:`TurnResponse`, with :class:`TurnRows`), for turns about the centroid where the arm is first
seen. A turn about one
centre is a turn about another plus a shift, so the two differ by the shifts' share.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .prequential import Residuals
from .spd import solve_spd

ARM_ROTATION_SIGMA_RAD = math.radians(1.0)
"""Prior sigma (rad, per axis) of each arm's turn about its points' centroid, where the session allows for
arm errors. 1 deg is the simulator presets' 0.3-1.2 deg joint offsets and the low end of the dVRK's
0.5-5 deg (``dvrk.md``, *Error magnitudes*)."""


def rotation_consider_covariance(response: NDArray[np.float64], sigma_rad: float) -> NDArray[np.float64]:
    """What the arms' turns add to the poses' covariance, ``(..., 6, 6)``: ``sigma^2 K K^T`` from the
    poses' response ``K (..., 6, 3 A)`` (tangent per rad of each arm's turn about each axis)."""
    return sigma_rad**2 * (response @ np.swapaxes(response, -1, -2))


class TurnRows:
    """Each frame's Gauss-Newton rows and their derivatives in the ``arms`` arms' turns about fixed centres
    (:attr:`centres` ``(A, 3)`` m: the centroid of each arm's points where it is first seen; fixed, so that a
    response is to one turn throughout).

    A turn ``w`` of arm ``a`` moves a point by ``w x (p - c_a)`` and a detection's whitened residual by
    ``D w``, ``D = (l x j_i)_i`` over the rows ``j_i`` of its translation Jacobian (``p`` enters as
    ``R p + t``) with ``l = p - c_a``.
    """

    def __init__(self, arms: int) -> None:
        self.centres = np.full((arms, 3), np.nan)
        self._unplaced = True

    def __call__(
        self, at: Residuals, points_ecm: NDArray[np.float64], arm: NDArray[np.intp]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The rows ``J (2 M, 6)`` of the detections in front of the camera, from their kernel-weighted
        residuals ``at`` with Jacobians, points ``(K, 3)`` m and arms ``(K,)``, and ``J^T D (6, 3 A)``; None
        without any. An arm seen for the first time gets its centre."""
        if self._unplaced:
            for a in set(arm.tolist()):
                if math.isnan(self.centres[a, 0]):
                    self.centres[a] = points_ecm[arm == a].mean(axis=0)
            self._unplaced = bool(np.isnan(self.centres[:, 0]).any())
        jacobian = at.jacobian
        if jacobian is None:
            return None
        valid = np.isfinite(at.distance)
        if not valid.all():
            if not valid.any():
                return None
            jacobian, arm, points_ecm = jacobian[valid], arm[valid], points_ecm[valid]
        lever = points_ecm - self.centres[arm]
        skew = np.zeros((len(arm), 3, 3))  # [l]x, so that a row j gives j [l]x = -(l x j)
        skew[:, _SKEW_ROWS, _SKEW_COLUMNS] = lever
        skew[:, _SKEW_COLUMNS, _SKEW_ROWS] = -lever
        D = np.zeros((len(arm), 2, len(self.centres), 3))
        D[np.arange(len(arm)), :, arm, :] = -(jacobian[:, :, 3:] @ skew)
        J = jacobian.reshape(-1, 6)
        return J, J.T @ D.reshape(len(J), -1)


_SKEW_ROWS, _SKEW_COLUMNS = np.array([2, 0, 1]), np.array([1, 2, 0])
"""Where a vector's components sit in its cross-product matrix (``[l]x[2, 1] = l[0]``, ...)."""


class TurnResponse:
    """The response ``S (6, 3 A)`` of a recursive pose estimate to the ``arms`` arms' turns, from each
    frame's :class:`TurnRows`.

    A Gauss-Newton update from the prediction, which carries ``S``, with rows ``J`` and posterior
    covariance ``P+`` gives ``S <- (I - P+ J^T J) S - P+ J^T D``: the window's smoother under its factors
    linearised at the prediction (:meth:`update`), the static filter with its information
    (:meth:`update_information`). A prediction moves the estimate alike for every turn, so it leaves
    ``S`` as it is.
    """

    def __init__(self, arms: int) -> None:
        self.response = np.zeros((6, 3 * arms))

    @property
    def covariance(self) -> NDArray[np.float64]:
        """``(6, 6)``: the turns' share of the pose's covariance at :data:`ARM_ROTATION_SIGMA_RAD`."""
        return rotation_consider_covariance(self.response, ARM_ROTATION_SIGMA_RAD)

    def reset(self, start: TurnResponse | None = None) -> None:
        """Start from the response of the estimate ``start`` this one starts from, else from zero (a pose
        refitted alone: a restart)."""
        self.response = np.zeros_like(self.response) if start is None else start.response.copy()

    def start(
        self,
        rows: tuple[NDArray[np.float64], NDArray[np.float64]] | None,
        prior_covariance: NDArray[np.float64],
        covariance: NDArray[np.float64],
    ) -> None:
        """The response of an estimate started from a pose fitted to detections alone (the window's PnP over
        its buffered frames): the fit's ``S_0 = -(J^T J)^-1 J^T D`` from their rows at it, entering as a
        prior ``prior_covariance (6, 6)`` beside priors that do not move with the turns (the optical
        axis'), posterior ``covariance (6, 6)``: ``S = P Lambda_prior S_0``."""
        if rows is None:
            return
        J, JtD = rows
        try:
            fit = -solve_spd(J.T @ J, JtD)
            self.response = covariance @ solve_spd(prior_covariance, fit)
        except np.linalg.LinAlgError:  # a fit the kernel left too few detections to hold: none
            self.response = np.zeros_like(self.response)

    def update(self, rows: tuple[NDArray[np.float64], NDArray[np.float64]] | None, covariance: NDArray) -> None:
        """One frame's rows at the prediction and the estimate's posterior ``covariance (6, 6)``."""
        if rows is not None:
            J, JtD = rows
            self.response = self.response - covariance @ ((J.T @ J) @ self.response + JtD)

    def update_information(
        self,
        rows: tuple[NDArray[np.float64], NDArray[np.float64]] | None,
        information_before: NDArray[np.float64],
        information_after: NDArray[np.float64],
    ) -> None:
        """One frame of a filter kept as information ``(6, 6)`` (before and after the frame), with the
        frame's rows: ``S <- (Lambda+)^-1 (Lambda- S - J^T D)``."""
        if rows is not None:
            self.response = solve_spd(information_after, information_before @ self.response - rows[1])
