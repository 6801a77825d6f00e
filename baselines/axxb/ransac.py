"""RANSAC over motions: find the motions one X explains, then re-select inliers and re-solve.

A bad absolute pose (a flipped PnP solution, a stale robot reading) corrupts every motion it enters.
Minimal samples of ``sample_size`` motions are solved with Park-Martin (cheap and exact on clean
motions); the X with the largest consensus wins, and the final X is re-solved with the requested
solver on its inliers, re-selecting inliers with each new X until the set stops changing.
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from handeye_opt.errors import DegenerateMotionError

from .diagnostics import motion_residuals
from .motions import Motions, bounded_number, whole_number
from .solvers import Solver, solve_park

logger = logging.getLogger(__name__)

_MAX_REFITS = 5
MIN_THRESHOLD_DEG = 1e-6
"""The smallest rotation inlier threshold (deg), the bound of the methods' ``ransac_threshold_deg``."""
MIN_THRESHOLD_MM = 1e-6
"""The smallest translation inlier threshold (mm), the bound of the methods' ``ransac_threshold_mm``."""


def check_ransac_parameters(
    threshold_deg: float, threshold_m: float, iterations: int, seed: int
) -> tuple[float, float, int, int]:
    """The RANSAC parameters as ``(float, float, int, int)`` within the bounds of the methods' ``Param`` s:
    finite thresholds of at least :data:`MIN_THRESHOLD_DEG` deg and :data:`MIN_THRESHOLD_MM` mm, at least
    one iteration, a non-negative whole seed; :class:`~handeye_opt.errors.ParameterError` otherwise."""
    return (
        bounded_number("ransac_threshold_deg", threshold_deg, MIN_THRESHOLD_DEG, "threshold", "deg"),
        bounded_number("ransac_threshold_m", threshold_m, 1e-3 * MIN_THRESHOLD_MM, "threshold", "m"),
        whole_number("ransac_iterations", iterations, 1),
        whole_number("seed", seed, 0),
    )


def _inliers(motions: Motions, X: NDArray[np.float64], threshold_rad: float, threshold_m: float) -> NDArray[np.bool_]:
    rot, trans = motion_residuals(motions.A, motions.B, X)
    return (rot <= threshold_rad) & (trans <= threshold_m)


def _solve_subset(solver: Solver, motions: Motions, selection: NDArray[np.bool_ | np.intp]) -> NDArray[np.float64]:
    """``solver`` on the motions ``selection`` picks (a mask or indices), with their rotation logs when
    ``motions`` has them."""
    subset = motions.subset(selection)
    return solver(subset.A, subset.B, subset.logs)


def ransac_motions(
    motions: Motions,
    solver: Solver,
    *,
    threshold_deg: float,
    threshold_m: float,
    iterations: int = 200,
    sample_size: int = 3,
    seed: int = 0,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Robust X (4, 4) and the inlier mask (K,) over ``motions``.

    Parameters
    ----------
    motions : Motions
        Candidate motions (already gated).
    solver : callable
        ``solver(A, B, logs) -> X`` (see :data:`baselines.axxb.solvers.Solver`) used for the final fits
        on the inliers; the motions' rotation logs are passed on when they have them.
    threshold_deg, threshold_m : float
        A motion is an inlier when its rotation residual is at most ``threshold_deg`` degrees and its
        translation residual at most ``threshold_m`` metres.
    iterations : int
        Number of random minimal samples.
    sample_size : int
        Motions per sample (2 is the minimum for AX=XB; 3 tolerates one near-parallel pair).
    seed : int
        Seed of the sampler; the same seed gives the same answer.

    Raises
    ------
    ParameterError
        A threshold, the iterations or the seed out of the bounds of :func:`check_ransac_parameters`.
    DegenerateMotionError
        Fewer motions than ``sample_size``, or no X that fits two motions within the thresholds.
    """
    threshold_deg, threshold_m, iterations, seed = check_ransac_parameters(threshold_deg, threshold_m, iterations, seed)
    K = len(motions)
    if K < sample_size:
        raise DegenerateMotionError(
            f"RANSAC needs at least {sample_size} informative motions, got {K}; record more poses or disable ransac"
        )
    threshold_rad = float(np.deg2rad(threshold_deg))
    rng = np.random.default_rng(seed)
    best = np.zeros(K, dtype=bool)
    for _ in range(iterations):
        sample = rng.choice(K, size=sample_size, replace=False)
        inliers = _inliers(motions, _solve_subset(solve_park, motions, sample), threshold_rad, threshold_m)
        if inliers.sum() > best.sum():
            best = inliers
    if best.sum() < 2:
        raise DegenerateMotionError(
            f"RANSAC found no X that fits two motions within {threshold_deg:g} deg and {threshold_m:g} m; "
            "raise ransac_threshold_deg / ransac_threshold_m to the noise level of the poses"
        )
    X = _solve_subset(solver, motions, best)
    for _ in range(_MAX_REFITS):
        inliers = _inliers(motions, X, threshold_rad, threshold_m)
        if inliers.sum() < 2 or np.array_equal(inliers, best):
            break
        best = inliers
        X = _solve_subset(solver, motions, best)
    logger.debug("RANSAC kept %d of %d motions", int(best.sum()), K)
    return X, best
