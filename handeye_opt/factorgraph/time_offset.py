"""A constant video-to-kinematics time offset: the variable, its prior, and the tip velocities it acts through.

Model: the detection in the video frame stamped ``t`` shows the tip where the kinematics put it at
``t + delta``; to first order ``p_ecm(t + delta) = p_ecm(t) + delta * v_ecm(t)`` with ``v_ecm`` the tip's
velocity in the ECM frame from the kinematics, or, about a shift ``s`` near ``delta`` (the batch's
relinearisation, :func:`shifted_points`), ``p_ecm(t + s) + (delta - s) * v_ecm(t + s)``. ``delta`` (s) is
one 1-vector variable shared by every reprojection factor
(:func:`~handeye_opt.factorgraph.factors.reprojection_factor`); its marginal standard deviation is
reported with it. Positive ``delta``: the kinematics lag the video.
"""

from __future__ import annotations

import gtsam
import numpy as np
from numpy.typing import NDArray

OFFSET_KEY = gtsam.symbol("d", 0)
"""Key of the time-offset variable ``delta`` (1-vector, s)."""


def central_velocities(points_ecm: NDArray[np.float64], time_s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Central-difference velocities ``(N, K, 3)`` m/s of points ``(N, K, 3)`` m at times ``(N,)`` s (0 if unknown)."""
    if len(time_s) < 2:
        return np.zeros_like(points_ecm)
    with np.errstate(invalid="ignore", over="ignore"):
        v = np.gradient(points_ecm, time_s, axis=0)
    return np.where(np.isfinite(v), v, 0.0)


def backward_velocities(
    points_ecm: NDArray[np.float64], previous_ecm: NDArray[np.float64] | None, dt: float
) -> NDArray[np.float64]:
    """Causal velocities ``(K, 3)`` m/s from this frame's and the previous frame's points (0 if unknown)."""
    if previous_ecm is None or previous_ecm.shape != points_ecm.shape:
        return np.zeros_like(points_ecm)
    with np.errstate(invalid="ignore", over="ignore"):  # non-finite kinematics (a fault) give 0, as unknown
        v = (points_ecm - previous_ecm) / dt
    return np.where(np.isfinite(v), v, 0.0)


def shifted_points(
    points_ecm: NDArray[np.float64], time_s: NDArray[np.float64], shift_s: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The first-order model about ``shift_s``: points ``(N, K, 3)`` m written so that ``p + delta v`` is
    ``p(t + s) + (delta - s) v(t + s)``, and those velocities ``v(t + s)`` ``(N, K, 3)`` m/s.

    ``p(t + s)`` is interpolated linearly between the frames; NaN outside the stream or next to a NaN point
    (a missed reading), so those detections are dropped as any with non-finite kinematics.
    """
    if shift_s == 0.0:  # the points as they are (interpolating at the frames' own times loses NaN's neighbours)
        return points_ecm, central_velocities(points_ecm, time_s)
    query = time_s + shift_s
    flat = points_ecm.reshape(len(time_s), -1)
    at_shift = np.stack([np.interp(query, time_s, column, left=np.nan, right=np.nan) for column in flat.T], axis=1)
    at_shift = at_shift.reshape(points_ecm.shape)
    velocities = central_velocities(at_shift, time_s)
    return at_shift - shift_s * velocities, velocities
