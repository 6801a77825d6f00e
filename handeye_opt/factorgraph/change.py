"""Change detection for the streaming window: a periodic check of its estimate against the recent data alone.

Every ``check_frames`` (C) frames the window's estimate is checked against the detections of the last
``window_frames`` (M) frames alone. The check fails when both

* the robust kernel has let go of the data: fewer than ``collapse_fraction`` of the recent detections
  were inliers (within ``threshold_sigmas``) of the window's prediction when they arrived, the point at
  which the window linearises their factors and weighs them (the cheap part, evaluated first from
  counts kept per frame; a check that passes here costs a few microseconds), and
* the recent data agree on another pose: one pose fitted to the block independently of the smoother
  (:func:`~handeye_opt.factorgraph.initialise.refine_pose` from the window's estimate, robust PnP when
  that finds no majority) explains a majority of them, and the Mahalanobis distance of
  ``d = Log(T_block^-1 T_recent)`` under ``P_window + Q_block + P_recent`` exceeds the chi-square(6)
  quantile of ``false_alarm`` (``T_block`` is the window's estimate carried back to the block's mean
  time, ``Q_block`` the motion model's noise over the block).

``consecutive_checks`` (K) failed checks in a row declare a change; the window then restarts from the
pose of the frames after the estimated change time (see ``docs/methods/gtsam.md``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from ..camera import Camera
from ..geometry import rotation_error
from .initialise import normalised_residuals, pnp_initialisation, pose_information, refine_pose
from .motion_model import MotionModel

_MIN_POINTS = 6
_RESTART_INFLATION = 2.0
"""The restart's prior is the refit's covariance times this (and the motion noise over its frames)."""
_MAJORITY = 0.5
"""The fraction of a block's detections the recent pose must explain: they agree on one pose."""
_RANSAC_MAX_INTERVAL = 8
"""At most this many collapsed checks between RANSAC attempts that keep finding no pose (see ``_fit``)."""


@dataclass(frozen=True)
class ChangeConfig:
    """Settings of the change detector; ``check_frames`` 0 turns it off.

    ``false_alarm`` is the probability that one check's distance exceeds its threshold under no change
    (the chi-square(6) quantile ``1 - false_alarm``).
    """

    check_frames: int = 10
    window_frames: int = 30
    consecutive_checks: int = 2
    false_alarm: float = 1e-6
    collapse_fraction: float = 0.25
    threshold_sigmas: float = 4.0

    @property
    def enabled(self) -> bool:
        return self.check_frames > 0

    @property
    def chi2_threshold(self) -> float:
        """The chi-square(6) quantile the Mahalanobis distance squared is compared with."""
        return float(chi2.isf(self.false_alarm, 6))

    def detection_delay_bound(self) -> int:
        """Frames from the first changed frame to the frame the change is declared at: ``M + K C - 2``.

        Checks come every C frames; the first whose block (its last M frames) holds only changed frames
        is at most ``M - 1 + C - 1`` frames after the change, and ``K - 1`` more follow ``C`` apart. The
        bound holds when every such check fails, i.e. the fit finds the new pose (LM from the window's
        estimate does for jumps of a few degrees; larger ones rely on RANSAC, which backs off while it
        finds nothing).
        """
        return self.window_frames + self.consecutive_checks * self.check_frames - 2


@dataclass(frozen=True)
class ConsistencyCheck:
    """One check: the recent pose ``(4, 4)``, its covariance ``(6, 6)``, the test statistics and the block of
    detections the pose was fitted to.

    When most recent detections were inliers of the window's predictions (``window_inlier_fraction``)
    the check passes without a fit: the pose, its covariance, ``distance2``, ``recent_inlier_fraction``
    and the block are then None / NaN.
    """

    T_recent: NDArray[np.float64] | None
    covariance: NDArray[np.float64] | None
    distance2: float
    recent_inlier_fraction: float
    window_inlier_fraction: float
    detections: int
    ransac: bool
    failed: bool
    block: DetectionBlock | None = None


class ChangeDetector:
    """Keeps the last ``M + K C`` frames' detections; checks the window's estimate on the last M every C frames.

    Parameters
    ----------
    config : ChangeConfig
    camera : Camera
    T_nominal : (4, 4) array
        The nominal rig, the check of every pose a check fits or a restart starts from.
    nominal_tolerance_rad : float
        Poses further than this from the nominal rotation are refused (as a PnP start is).
    """

    def __init__(
        self, config: ChangeConfig, camera: Camera, T_nominal: NDArray[np.float64], nominal_tolerance_rad: float
    ) -> None:
        self.config = config
        self.camera = camera
        self.T_nominal = T_nominal
        self.nominal_tolerance_rad = nominal_tolerance_rad
        self._threshold = config.chi2_threshold
        # the checks fit the last M frames; a restart looks for the change over the longest it can be ago
        # when declared in time (M + K C - 2 frames), so the history keeps M + K C frames
        kept = max(config.window_frames + config.consecutive_checks * config.check_frames, 1)
        self._frames: deque[_Frame] = deque(maxlen=kept)
        self._inlier_counts: deque[tuple[int, int]] = deque(maxlen=kept)  # per frame: (inliers, detections)
        self._clock = 0.0
        self._since_check = 0
        self._failed_run = 0
        self.checks = 0
        self.failed_checks = 0
        self.ransac_fits = 0
        self._ransac_wait = 0
        self._ransac_interval = 1

    def reset(self) -> None:
        """Forget the recent detections (after the smoother restarts): the next block starts afresh."""
        self._frames.clear()
        self._inlier_counts.clear()
        self._since_check = 0
        self._failed_run = 0

    def add(
        self,
        index: int,
        dt: float,
        points_ecm: NDArray[np.float64],
        pixels: NDArray[np.float64],
        sigmas_px: NDArray[np.float64],
        arm: NDArray[np.intp],
        innovations: NDArray[np.float64],
    ) -> None:
        """Record frame ``index``'s used detections (``(k, 3)`` m, ``(k, 2)`` px, ``(k,)`` px, each one's arm
        ``(k,)``) after ``dt`` s.

        ``innovations (k,)`` are their whitened residual norms ``|r| / sigma`` at the window's prediction
        of this frame (NaN behind the camera, an outlier).
        """
        self._clock += dt
        k = len(sigmas_px)
        rows = np.column_stack([points_ecm, pixels, sigmas_px, np.full(k, self._clock), np.full(k, float(index)), arm])
        self._frames.append(rows.astype(np.float64, copy=False))
        self._inlier_counts.append((int(np.count_nonzero(innovations < self.config.threshold_sigmas)), k))
        self._since_check += 1

    def due(self) -> bool:
        """Whether a check is due: C frames since the last one and a full block of M frames."""
        return (
            self.config.enabled
            and self._since_check >= self.config.check_frames
            and len(self._frames) >= self.config.window_frames
        )

    def check(
        self,
        T_window: NDArray[np.float64],
        covariance_window: NDArray[np.float64],
        motion: MotionModel,
        velocity: NDArray[np.float64] | None = None,
    ) -> tuple[ConsistencyCheck | None, bool]:
        """Run a due check; return it (None when the block cannot be fitted) and whether a change is declared.

        ``T_window (4, 4)`` and ``covariance_window (6, 6)`` are the window's causal estimate at the newest
        frame and its marginal covariance; ``velocity (6,)`` the drift rate of the smooth model.
        A check without a fit (the recent detections agree on no pose) leaves the count of failed checks
        in a row unchanged.
        """
        self._since_check = 0
        self.checks += 1
        result = self._consistency(T_window, covariance_window, motion, velocity)
        if result is None:
            return None, False
        if not result.failed:
            self._failed_run = 0
            return result, False
        self.failed_checks += 1
        self._failed_run += 1
        return result, self._failed_run >= self.config.consecutive_checks

    # ------------------------------------------------------------------ the check
    def _consistency(
        self,
        T_window: NDArray[np.float64],
        covariance_window: NDArray[np.float64],
        motion: MotionModel,
        velocity: NDArray[np.float64] | None,
    ) -> ConsistencyCheck | None:
        m = self.config.window_frames
        counts = list(self._inlier_counts)[-m:]
        inliers, detections = sum(c[0] for c in counts), sum(c[1] for c in counts)
        if detections < _MIN_POINTS:
            return None
        window_fraction = inliers / detections
        if window_fraction >= self.config.collapse_fraction:  # the kernel holds the data: the check passes
            self._ransac_wait, self._ransac_interval = 0, 1
            return ConsistencyCheck(None, None, math.nan, math.nan, window_fraction, detections, False, False)
        block = DetectionBlock.of([f for f in list(self._frames)[-m:] if len(f)], self._clock)
        fit = self._fit(T_window, block)
        if fit is None:  # the recent detections agree on no pose (an outlier burst): no verdict
            return None
        T_recent, mask, ransac = fit
        cov_recent = self._fit_covariance(T_recent, mask, block)
        if cov_recent is None:
            return None
        # the recent fit is the pose at the block's mean time; the window's estimate is carried back there
        # (the smooth model's drift), and the motion model's noise between the two enters the covariance
        # (a random walk averaged uniformly over a block of duration D differs from its end by D/3 of noise)
        T_block = T_window
        if velocity is not None:
            step_back = gtsam.Pose3.Expmap(-float(np.mean(block.ages)) * np.asarray(velocity))
            T_block = gtsam.Pose3(T_window).compose(step_back).matrix()
        S = covariance_window + block_noise(motion, float(block.ages.max())) + cov_recent
        d = gtsam.Pose3.Logmap(gtsam.Pose3(T_block).between(gtsam.Pose3(T_recent)))
        try:
            distance2 = float(d @ np.linalg.solve(S, d))
        except np.linalg.LinAlgError:
            return None
        recent_fraction = float(mask.mean())
        failed = distance2 > self._threshold  # the kernel has let go, the data agree on a pose: is it another?
        return ConsistencyCheck(
            T_recent, cov_recent, distance2, recent_fraction, window_fraction, len(block.points), ransac, failed,
            block,
        )  # fmt: skip

    def restart_pose(
        self, T_window: NDArray[np.float64], check: ConsistencyCheck, motion: MotionModel
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], int, DetectionBlock | None]:
        """The pose ``(4, 4)`` to restart from, its prior covariance ``(6, 6)``, the estimated change's frame,
        and the detections the pose was fitted to (None: too few).

        The history (the last ``M + K C`` frames, as far back as a change declared in time can be)
        straddles the change, and a single pose can fit both sides of it in the weakly observed
        directions (two tips over a few seconds), so the change time is estimated first: the split of the
        history's frames that minimises the truncated-quadratic cost of the frames before it under the
        window's estimate plus those after it under the recent pose (the maximum-likelihood change point
        of the two-pose model). The frames after the split are refitted alone (all the data the new
        pose has); their covariance, inflated ``_RESTART_INFLATION`` times for the uncertain split and
        the constant-pose assumption, plus the motion noise over them, is the restart's prior. The frame
        index is that of the first frame after the split (the estimated onset of the change). Where they
        cannot be refitted, the check's recent pose and the last M frames' block it was fitted to.
        """
        frames = [f for f in self._frames if len(f)]
        split = self._change_point(T_window, check.T_recent, frames)
        block = DetectionBlock.of(frames[split:], self._clock)
        if block is not None:
            refined = refine_pose(
                block.points, block.pixels, block.sigmas, self.camera, check.T_recent,
                threshold_sigmas=self.config.threshold_sigmas,
            )  # fmt: skip
            mask = None if refined is None else refined[1]
            if mask is not None and mask.mean() >= _MAJORITY and self._plausible(refined[0]):
                cov = self._fit_covariance(refined[0], mask, block)
                if cov is not None:
                    prior = _RESTART_INFLATION * cov + block_noise(motion, float(block.ages.max()))
                    return refined[0], 0.5 * (prior + prior.T), int(frames[split][0, 7]), block
        prior = _RESTART_INFLATION * check.covariance + block_noise(motion, self._clock - float(frames[0][0, 6]))
        return check.T_recent, 0.5 * (prior + prior.T), int(frames[0][0, 7]), check.block

    def _change_point(self, T_before: NDArray[np.float64], T_after: NDArray[np.float64], frames: list[_Frame]) -> int:
        """Index of the first frame after the change: the split of least total cost (see ``restart_pose``)."""
        before = np.array([self._cost(T_before, f) for f in frames])
        after = np.array([self._cost(T_after, f) for f in frames])
        # total(s) = sum(before[:s]) + sum(after[s:]) for s = 0..n
        total = np.concatenate([[0.0], np.cumsum(before)]) + np.concatenate([np.cumsum(after[::-1])[::-1], [0.0]])
        return int(np.argmin(total[:-1]))  # at least one frame after the split

    def _cost(self, T: NDArray[np.float64], frame: _Frame) -> float:
        """Truncated quadratic cost ``sum min(u^2, k^2)`` of a frame's detections, ``u = |r| / sigma``."""
        u = normalised_residuals(self.camera, T, frame[:, :3], frame[:, 3:5], frame[:, 5])
        k = self.config.threshold_sigmas
        return float(np.sum(np.minimum(u, k) ** 2))

    def _fit(
        self, T_window: NDArray[np.float64], block: DetectionBlock
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], bool] | None:
        """A pose most of the block's detections agree on: ``(T (4, 4), inlier mask (n,), by RANSAC)`` or None.

        LM from the window's estimate first (it follows a jump of a few degrees); robust PnP (RANSAC and
        the nominal rig) when that finds no majority; either pose is refused beyond the nominal tolerance
        (a window restarted from such poses, on two tips of arms centimetres apart, walked 107-177 degrees
        away). RANSAC is what a check costs most (~20 ms on ~60 detections, against ~0.2 ms for a passed
        check), and in an outlier burst it finds nothing check after check, so after each RANSAC without a
        majority the next one waits twice as many collapsed checks (1, 2, 4, then every 8th); a passed
        check or a found pose resets it.
        """
        k = self.config.threshold_sigmas
        refined = refine_pose(block.points, block.pixels, block.sigmas, self.camera, T_window, threshold_sigmas=k)
        if refined is not None and refined[1].mean() >= _MAJORITY and self._plausible(refined[0]):
            self._ransac_interval = 1
            return refined[0], refined[1], False
        self._ransac_wait -= 1
        if self._ransac_wait > 0:
            return None
        self.ransac_fits += 1
        init = pnp_initialisation(
            block.points, block.pixels, block.sigmas, self.camera, T_nominal=self.T_nominal,
            max_deviation_rad=self.nominal_tolerance_rad, threshold_sigmas=k,
        )  # fmt: skip
        mask = None if init is None else self._inlier_mask(init.T_cam_ecm, block)
        if mask is None or mask.mean() < _MAJORITY:
            self._ransac_wait = self._ransac_interval
            self._ransac_interval = min(2 * self._ransac_interval, _RANSAC_MAX_INTERVAL)
            return None
        self._ransac_interval = 1
        return init.T_cam_ecm, mask, True

    def _plausible(self, T: NDArray[np.float64]) -> bool:
        """Whether a pose's rotation is within the nominal tolerance of the nominal rig's (as a PnP start's)."""
        return bool(rotation_error(T, self.T_nominal) <= self.nominal_tolerance_rad)

    def _fit_covariance(
        self, T: NDArray[np.float64], mask: NDArray[np.bool_], block: DetectionBlock
    ) -> NDArray[np.float64] | None:
        """Inverse Fisher information ``(6, 6)`` of the inliers, times the a-posteriori variance factor.

        The factor (mean squared normalised residual per pixel coordinate, at least 1) widens the
        covariance when the residuals are wider than ``sigma_px`` says (kinematic errors).
        """
        if mask.sum() < _MIN_POINTS:
            return None
        points, pixels, sigmas = block.points[mask], block.pixels[mask], block.sigmas[mask]
        try:
            cov = np.linalg.inv(pose_information(T, points, self.camera, sigmas))
        except np.linalg.LinAlgError:
            return None
        u = normalised_residuals(self.camera, T, points, pixels, sigmas)  # the inliers are in front of the camera
        variance_factor = max(1.0, float(np.mean(u**2)) / 2.0)
        cov = variance_factor * 0.5 * (cov + cov.T)
        return cov if np.isfinite(cov).all() else None

    def _inlier_mask(self, T: NDArray[np.float64], block: DetectionBlock) -> NDArray[np.bool_]:
        """Detections within ``threshold_sigmas`` of their projection under ``T`` ``(n,)``."""
        u = normalised_residuals(self.camera, T, block.points, block.pixels, block.sigmas)
        return u < self.config.threshold_sigmas


_Frame = NDArray[np.float64]
"""One frame's detections ``(k, 9)``: ECM point (m), pixel, sigma (px), time on the detector's clock (s),
frame index, arm."""


@dataclass(frozen=True)
class DetectionBlock:
    """The detections of a run of frames, stacked: ECM points ``(n, 3)`` m, pixels ``(n, 2)`` and sigmas
    ``(n,)`` px, each one's age ``(n,)`` s at the newest frame and its arm ``(n,)``."""

    points: NDArray[np.float64]
    pixels: NDArray[np.float64]
    sigmas: NDArray[np.float64]
    ages: NDArray[np.float64]
    arm: NDArray[np.intp]

    @classmethod
    def of(cls, frames: list[_Frame], clock: float) -> DetectionBlock | None:
        """The frames' detections at the detector's ``clock`` (s); None with fewer than a pose needs."""
        rows = np.concatenate(frames) if frames else np.zeros((0, 9))
        if len(rows) < _MIN_POINTS:
            return None
        return cls(
            np.ascontiguousarray(rows[:, :3]), np.ascontiguousarray(rows[:, 3:5]), rows[:, 5], clock - rows[:, 6],
            rows[:, 8].astype(np.intp),
        )  # fmt: skip


def block_noise(motion: MotionModel, duration_s: float) -> NDArray[np.float64]:
    """Pose covariance ``(6, 6)`` between a block's mean pose and its newest pose under the motion model.

    For a random walk averaged uniformly over ``duration_s`` it is the noise of ``duration_s / 3``
    (``sum_j (j / M)^2 ~ M / 3`` increments); the smooth model is given the same duration.
    """
    _, Q = motion.state_transition(max(duration_s / 3.0, 1e-9))
    return Q[:6, :6]
