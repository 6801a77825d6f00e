"""Choosing the batch's drift noise from the data: held-out robust reprojection cost over a few candidates.

The smooth-drift model's acceleration noise trades following a drift against averaging the noise: too
stiff and a real drift is smoothed away, too loose and every frame fits its own noise. The detections of
odd frames are held out, the graph is solved on the even frames for each candidate scale of
``(a_rot, a_trans)`` and for a static hand-eye, and each held-out detection is scored at its frame's pose
with the factors' own robust loss (Cauchy or Huber, in sigmas). The stiffest candidate within two
standard errors of the smallest total wins. A held-out frame's pose comes from its neighbours through the
motion model only, so a model that wiggles with the noise or lags the drift pays for it on data it did
not fit.
"""

from __future__ import annotations

import math
from dataclasses import replace

import gtsam
import numpy as np
from numpy.typing import NDArray

from ..recording import Recording
from .factors import DEFAULT_ROBUST_K
from .graph import GraphConfig, detection_sigmas
from .motion_model import RandomWalk, SmoothDrift, pose_key

STANDARD_ERRORS = 2.0
"""A looser candidate must beat the stiffest by this many paired standard errors of the held-out loss.

The one-standard-error rule of cross-validation (k = 1) let a constant hand-eye be taken for a drift on
1 of 20 seeds (2000 frames: 2.4x the Cramer-Rao bound there); k = 2 is a one-sided test at ~2 %. A real
drift clears it by far: static against smooth on the drifting rig differs by ~45 standard errors."""
SCALES = (0.0, 0.2, 1.0, 5.0)
"""Candidate multipliers of the configured acceleration noise; 0 is the static hand-eye (:data:`STATIC`)."""
STATIC = RandomWalk(q_rot=1e-8, q_trans=1e-9)
"""The static candidate: a random walk of 1e-8 rad/sqrt(s) and 1e-9 m/sqrt(s), under 1e-6 rad and 1e-7 m in
an hour, far below any Cramer-Rao bound. A smooth-drift model, however stiff, is no stand-in: its velocity
state leaves a linear trend over the recording nearly free (only the first velocity's prior holds it)."""


def robust_loss(u: NDArray[np.float64], robust: str, k: float | None) -> NDArray[np.float64]:
    """GTSAM's M-estimator loss of whitened residual norms ``u`` (Cauchy or Huber of width ``k``)."""
    width = DEFAULT_ROBUST_K[robust] if k is None else k
    if robust == "cauchy":
        return 0.5 * width**2 * np.log1p((u / width) ** 2)
    return np.where(u <= width, 0.5 * u**2, width * (u - 0.5 * width))


def robust_root_weight(u: float, robust: str, width: float) -> float:
    """The root of GTSAM's M-estimator IRLS weight ``rho'(u) / u`` at one whitened residual norm ``u`` (Cauchy
    or Huber of ``width`` sigmas): the factor by which GTSAM scales a robust factor's whitened rows."""
    if robust == "cauchy":
        return width / math.sqrt(width * width + u * u)
    return 1.0 if u <= width else math.sqrt(width / u)


def heldout_cost(
    recording: Recording,
    config: GraphConfig,
    T_cam_ecm: NDArray[np.float64],
    heldout: NDArray[np.bool_],
    corrections: dict[str, NDArray[np.float64]] | None = None,
) -> NDArray[np.float64]:
    """Robust loss of each usable detection of the ``heldout (N,)`` frames at poses ``(N, 4, 4)`` ``(M,)``;
    ``corrections`` ``{psm: (3,)}`` m shift each arm's points (the batch's ``psm_correction``)."""
    losses = []
    for name, kp in recording.keypoints.items():
        points = recording.points_ecm(name)
        if corrections is not None:
            points = points + corrections[kp.psm]
        use = heldout & kp.detected & (kp.confidence >= config.min_confidence) & np.isfinite(points).all(axis=1)
        if not use.any():
            continue
        T = T_cam_ecm[use]
        p_cam = np.einsum("nij,nj->ni", T[:, :3, :3], points[use]) + T[:, :3, 3]
        residual = np.linalg.norm(recording.camera.project(p_cam) - kp.pixels[use], axis=1)
        u = residual / detection_sigmas(config, kp.confidence[use])
        losses.append(robust_loss(np.where(np.isfinite(u), u, 1e6), config.robust, config.robust_k))
    return np.concatenate(losses) if losses else np.zeros(0)


def choose(scales: list[float], losses: list[NDArray[np.float64]]) -> int:
    """Index of the stiffest candidate within :data:`STANDARD_ERRORS` standard errors of the least total loss.

    The k-standard-error rule of cross-validation, with the paired standard error of each candidate's
    difference to the best over the same held-out detections, ``std(l_c - l_best) sqrt(M)``: candidates
    the held-out data cannot tell apart from the best are settled in favour of the smoother model.
    """
    totals = [float(loss.sum()) for loss in losses]
    best = int(np.argmin(totals))
    within = []
    for i, loss in enumerate(losses):
        diff = loss - losses[best]
        if totals[i] - totals[best] <= STANDARD_ERRORS * float(diff.std() * np.sqrt(diff.size)):
            within.append(i)
    return min(within, key=lambda i: scales[i])


def candidate_configs(config: GraphConfig) -> list[tuple[float, GraphConfig]]:
    """``(scale, config)`` for each candidate multiplier of the acceleration noise (smooth model only).

    Scale 0 is the static hand-eye (:data:`STATIC`), the stiffest candidate.
    """
    motion = config.motion
    if not isinstance(motion, SmoothDrift):
        return [(1.0, config)]
    return [
        (
            scale,
            replace(config, motion=replace(motion, a_rot=motion.a_rot * scale, a_trans=motion.a_trans * scale))
            if scale > 0
            else replace(config, motion=STATIC),
        )
        for scale in SCALES
    ]


def poses(values: gtsam.Values, n: int) -> NDArray[np.float64]:
    """``(n, 4, 4)`` poses of frames ``0..n-1`` from a solution."""
    return np.stack([values.atPose3(pose_key(t)).matrix() for t in range(n)])
