"""Motion models of the hand-eye over time: a random walk, or a smooth drift with a velocity state.

Both are given per second and discretised with the actual frame interval ``dt``, so the frame rate does
not change the model. Process noise is a continuous-time spectral density:

* random walk: ``X_t = X_{t-1} Exp(w)``, ``w ~ N(0, dt diag(q^2))`` with ``q`` in rad/sqrt(s), m/sqrt(s);
* smooth drift (white-noise acceleration): state ``(X_t, V_t)``, ``X_t = X_{t-1} Exp(dt V_{t-1} + ...)``,
  acceleration density ``a^2`` with ``a`` in rad/s^1.5 and m/s^1.5 (see
  :func:`~handeye_opt.factorgraph.factors.constant_velocity_factor`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import gtsam
import numpy as np
from numpy.typing import NDArray

from .factors import (
    CallbackCounters,
    constant_velocity_factor,
    linearised_constant_velocity_factor,
    random_walk_factor,
)

MOTION_MODELS = ("random-walk", "smooth")


def pose_key(step: int) -> int:
    """Key of ``X_step`` (``T_cam_ecm`` at graph step ``step``)."""
    return gtsam.symbol("x", step)


def velocity_key(step: int) -> int:
    """Key of ``V_step`` (the drift velocity, smooth model only)."""
    return gtsam.symbol("v", step)


@dataclass(frozen=True)
class RandomWalk:
    """Random walk with rotation ``q_rot`` (rad/sqrt(s)) and translation ``q_trans`` (m/sqrt(s)) noise."""

    q_rot: float
    q_trans: float
    has_velocity: ClassVar[bool] = False

    def step_dt(self, dt: float) -> float:
        """The interval the model steps over for a frame interval ``dt`` (s): ``dt`` itself."""
        return dt

    def step_sigmas(self, dt: float) -> NDArray[np.float64]:
        """Tangent sigmas ``(6,)`` of one step of ``dt`` seconds."""
        s = np.sqrt(dt)
        return np.array([self.q_rot * s] * 3 + [self.q_trans * s] * 3)

    def step_factors(
        self, step: int, dt: float, counters: CallbackCounters, linearization: gtsam.Values | None = None
    ) -> list[gtsam.NonlinearFactor]:
        """Factors linking step ``step - 1`` to ``step`` (a built-in between factor; ``linearization`` unused)."""
        return [random_walk_factor(pose_key(step - 1), pose_key(step), self.step_sigmas(dt))]

    def predict(
        self, T_prev: NDArray[np.float64], V_prev: NDArray[np.float64] | None, dt: float
    ) -> NDArray[np.float64]:
        """The mean of ``X_t`` given ``X_{t-1}``: unchanged."""
        return T_prev

    def state_transition(self, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Linearised ``(F, Q)`` of one step on the 6-dof tangent (for bounds and covariance growth)."""
        return np.eye(6), np.diag(self.step_sigmas(dt) ** 2)


@dataclass(frozen=True)
class SmoothDrift:
    """White-noise acceleration with densities ``a_rot`` (rad/s^1.5), ``a_trans`` (m/s^1.5).

    ``velocity_sigmas`` (rad/s, m/s) is the zero-mean prior on the first velocity. A pause in the stream
    longer than ``longest_step_s`` is stepped over as that long (:meth:`step_dt`): the constant-velocity
    factor enters linearised, valid for the tiny per-frame drift, and a velocity extrapolated over a pause
    of 10 minutes sent the estimate 0.3 m away.
    """

    a_rot: float
    a_trans: float
    velocity_rot: float
    velocity_trans: float
    jitter_rot: float = 0.0
    jitter_trans: float = 0.0
    longest_step_s: float = 10.0
    has_velocity: ClassVar[bool] = True

    def step_dt(self, dt: float) -> float:
        """The interval the model steps over for a frame interval ``dt`` (s): at most ``longest_step_s``."""
        return min(dt, self.longest_step_s)

    @property
    def accel_density(self) -> NDArray[np.float64]:
        return np.array([self.a_rot**2] * 3 + [self.a_trans**2] * 3)

    @property
    def velocity_sigmas(self) -> NDArray[np.float64]:
        return np.array([self.velocity_rot] * 3 + [self.velocity_trans] * 3)

    def step_factors(
        self, step: int, dt: float, counters: CallbackCounters, linearization: gtsam.Values | None = None
    ) -> list[gtsam.NonlinearFactor]:
        """The constant-velocity factor from step ``step - 1`` to ``step``.

        With ``linearization`` (values of the four variables) it is returned linearised there, as a
        ``gtsam.LinearContainerFactor`` (C++, evaluated in local coordinates about that point; the prior is
        linear in ``V`` and its pose part is linear to ``O(|xi| |delta|)`` for the tiny per-frame drift).
        """
        keys = (pose_key(step - 1), velocity_key(step - 1), pose_key(step), velocity_key(step))
        jitter = np.array([self.jitter_rot**2] * 3 + [self.jitter_trans**2] * 3)
        if linearization is None:
            return [constant_velocity_factor(keys, dt, self.accel_density, counters, jitter)]
        return [linearised_constant_velocity_factor(keys, dt, self.accel_density, linearization, jitter)]

    def predict(
        self, T_prev: NDArray[np.float64], V_prev: NDArray[np.float64] | None, dt: float
    ) -> NDArray[np.float64]:
        """``X_{t-1} Exp(dt V_{t-1})``."""
        if V_prev is None:
            return T_prev
        return gtsam.Pose3(T_prev).compose(gtsam.Pose3.Expmap(dt * np.asarray(V_prev))).matrix()

    def state_transition(self, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Linearised ``(F, Q)`` on the 12-dim ``[xi, V]`` state."""
        eye = np.eye(6)
        Qc = np.diag(self.accel_density)
        F = np.block([[eye, dt * eye], [np.zeros((6, 6)), eye]])
        Q = np.block([[dt**3 / 3.0 * Qc, dt**2 / 2.0 * Qc], [dt**2 / 2.0 * Qc, dt * Qc]])
        Q[:6, :6] += dt * np.diag([self.jitter_rot**2] * 3 + [self.jitter_trans**2] * 3)
        return F, Q


MotionModel = RandomWalk | SmoothDrift
