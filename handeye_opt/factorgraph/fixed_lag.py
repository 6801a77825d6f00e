"""A fixed-lag chain smoother on ``gtsam.ISAM2``: newest keys at the root, oldest marginalised as leaves.

GTSAM's ``IncrementalFixedLagSmoother`` forces the keys it is about to marginalise to be re-eliminated
before removing them, which on a chain re-eliminates the path from the oldest frame to the root, i.e.
the whole window, on every frame (measured: 80 of 200 variables per update at L = 100 with a velocity
state, 7 ms a frame). Here the frames' keys are ordered in time (older keys in group 0, the newest
frame's keys in group 1), so the oldest
frame stays a leaf of the Bayes tree and ``ISAM2.marginalizeLeaves`` removes it without re-elimination;
if it is not a leaf (fill-in after a rebuild), its cliques are re-eliminated first, as GTSAM's smoother
does, and that is counted.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import gtsam
import numpy as np
from numpy.typing import NDArray


class ChainSmoother:
    """Fixed-lag smoothing of ``lag`` frames on iSAM2.

    Parameters
    ----------
    lag : int
        Frames kept in the window; older frames are marginalised.
    params : gtsam.ISAM2Params

    A key shared by every frame (the time offset) breaks the leaf marginalisation (iSAM2 then reports
    "Requested to eliminate a key that is not in the factors"); use :class:`TimestampedLagSmoother` with
    GTSAM's ``IncrementalFixedLagSmoother`` for that case.
    """

    def __init__(self, lag: int, params: gtsam.ISAM2Params) -> None:
        self.lag = int(lag)
        self.isam = gtsam.ISAM2(params)
        self.frames: deque[tuple[int, ...]] = deque()
        self.forced_reeliminations = 0

    def update(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, frames: Sequence[Sequence[int]]) -> None:
        """Add factors and values of new ``frames`` (each a sequence of that frame's keys, in time order)."""
        groups = gtsam.KeyGroupMap()  # keys not in the map are in group 0 (ColamdConstrained's default)
        for key in frames[-1] if frames else ():
            groups.insert2(key, 1)
        self.isam.update(graph, values, [], groups)
        self.frames.extend(tuple(keys) for keys in frames)
        while len(self.frames) > self.lag:
            self._marginalise(self.frames.popleft())

    def _marginalise(self, keys: tuple[int, ...]) -> None:
        leaves = gtsam.KeyList()
        for key in keys:
            leaves.push_back(key)
        try:
            self.isam.marginalizeLeaves(leaves)
        except RuntimeError:
            # not a leaf: re-eliminate its cliques with the keys first, as GTSAM's smoother does
            self.forced_reeliminations += 1
            groups = gtsam.KeyGroupMap()
            for key in keys:
                groups.insert2(key, 0)
            extra = gtsam.KeyList()
            for key in keys:
                extra.push_back(key)
            self.isam.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), [], groups, None, extra)
            self.isam.marginalizeLeaves(leaves)

    def pose(self, key: int) -> NDArray[np.float64]:
        """Current estimate of a ``Pose3`` key as a 4x4 matrix."""
        return self.isam.calculateEstimatePose3(key).matrix()

    def vector(self, key: int) -> NDArray[np.float64]:
        """Current estimate of a vector key."""
        return np.asarray(self.isam.calculateEstimateVector(key))

    def marginal_covariance(self, key: int) -> NDArray[np.float64]:
        """Marginal covariance of ``key`` (tangent at the estimate)."""
        return np.asarray(self.isam.marginalCovariance(key))


class TimestampedLagSmoother:
    """The same interface over GTSAM's timestamped fixed-lag smoothers.

    ``gtsam.BatchFixedLagSmoother`` (Levenberg-Marquardt over the window, its linear solves by QR if
    ``qr`` else Cholesky) when ``params`` is None, else ``gtsam.IncrementalFixedLagSmoother`` (iSAM2, whose
    ``params`` choose the factorisation). Frames are stamped with a running count and the lag is
    ``lag - 0.5`` (a window of ``lag`` integer stamps); persistent keys are re-stamped on every update so
    they never leave.
    """

    def __init__(
        self,
        lag: int,
        persistent_keys: Sequence[int] = (),
        params: gtsam.ISAM2Params | None = None,
        *,
        qr: bool = False,
    ) -> None:
        self.incremental = params is not None
        if params is None:
            lm_params = gtsam.LevenbergMarquardtParams()
            lm_params.setLinearSolverType("MULTIFRONTAL_QR" if qr else "MULTIFRONTAL_CHOLESKY")
            self.smoother = gtsam.BatchFixedLagSmoother(lag - 0.5, lm_params)
        else:
            self.smoother = gtsam.IncrementalFixedLagSmoother(lag - 0.5, params)
        self.persistent = tuple(persistent_keys)
        self.count = 0
        self.forced_reeliminations = 0

    def update(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, frames: Sequence[Sequence[int]]) -> None:
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        for keys in frames:
            for key in keys:
                stamps.insert((key, float(self.count)))
            self.count += 1
        for key in self.persistent:
            stamps.insert((key, float(self.count - 1)))
        self.smoother.update(graph, values, stamps)

    def pose(self, key: int) -> NDArray[np.float64]:
        return self.smoother.calculateEstimatePose3(key).matrix()

    def vector(self, key: int) -> NDArray[np.float64]:
        return np.asarray(self.smoother.calculateEstimateVector(key))

    def marginal_covariance(self, key: int) -> NDArray[np.float64]:
        """iSAM2's marginal; for the batch smoother from the window's factors (with the marginal prior), by QR."""
        if self.incremental:
            return np.asarray(self.smoother.marginalCovariance(key))
        estimate = self.smoother.calculateEstimate()
        linear = self.smoother.getFactors().linearize(estimate)
        tree = linear.eliminateMultifrontal(gtsam.Ordering.ColamdGaussianFactorGraph(linear), gtsam.EliminateQR)
        return np.asarray(tree.marginalCovariance(key))
