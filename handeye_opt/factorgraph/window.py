"""The streaming session of ``gtsam-window``: a fixed-lag smoother over the last L frames' hand-eye poses.

Per frame: the one-step-ahead prediction (from frames before this one), the causal estimate after the
update with this frame, its marginal covariance, and the smoothed estimate of the frame that leaves the
window next. Data never make it raise: unusable detections are dropped and counted, outliers are
down-weighted (robust kernel) or gated, a GTSAM error inside an update rebuilds the smoother from the
last good state, and a change of the hand-eye that the robust kernel would hold out (a knocked camera)
restarts it from the recent data's pose (counted in :meth:`WindowSession.diagnostics`). Beside the
smoother a static hand-eye is filtered, and output while it predicts the incoming frames as well as the
drift model (:mod:`.prequential`).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from ..errors import ValidationError
from ..geometry import rotation_error
from ..methods.base import FrameEstimate, StreamSpec
from ..recording import Frame, check_pixel_scale
from .arm_correction import (
    DISAGREEMENT_DETECTIONS,
    DISAGREEMENT_FRAMES,
    DISAGREEMENT_MIN_FRAMES,
    DISAGREEMENT_RUNS,
    DISAGREEMENT_WARNED_MM,
    ArmCorrectionConfig,
    ArmCorrectionFilter,
    ArmDetections,
    JointFit,
    StartSample,
    TolerantFit,
    common_shift_covariance,
    disagreement_calls_for_correction,
    disagreement_warning,
    largest_difference_mm,
    log_auto_correction,
    millimetres_by_psm,
    offset_disagreement_warning,
    setup_joint_advice,
)
from .arm_errors import ArmErrorResponse, ArmErrorRows, ErrorRows
from .change import ChangeConfig, ChangeDetector, ConsistencyCheck
from .factors import (
    CallbackCounters,
    LeanCamera,
    axis_prior,
    linearised_factor,
    offset_prior,
    pose_prior,
    velocity_prior,
)
from .fixed_lag import ChainSmoother, TimestampedLagSmoother
from .graph import (
    FrameCounts,
    GraphConfig,
    detection_sigmas,
    reprojection_factors,
    safe_dt,
    unusable_data,
    usable_detections,
)
from .initialise import (
    MAX_START_STD_PX,
    UNCORRECTED_ARM_SIGMA_M,
    detections_covariance,
    nominal_transform,
    pnp_initialisation,
    refine_pose,
)
from .motion_model import pose_key, velocity_key
from .prequential import (
    ModelChoice,
    Residuals,
    StaticChoiceConfig,
    StaticFilter,
    prediction_costs,
    residuals,
    weighted_rows,
)
from .time_offset import OFFSET_KEY, backward_velocities

logger = logging.getLogger(__name__)

_STARVED_TESTS_WARNED = 3
"""Declared changes that come before a later test's sample has frames enough to test the arms, of which
the third is warned of (changes every ~200 frames are what arms 3.7 mm apart set off on the synthetic rig)."""

_ASSUMED_RATE_HZ = 30.0
"""The frame rate of a stream whose spec gives none (:func:`_warn_if_not_assumed_rate`)."""

SMOOTHERS = ("isam2", "batch")
INITIALISERS = ("pnp", "nominal")
FACTORIZATIONS = ("auto", "cholesky", "qr")
_GUESS_STD_PX = 50.0
"""A PnP pose not yet accepted replaces the nominal output when its reference std is below this (px),
the arms' relative kinematic errors included."""
_GATE_PATIENCE = 15
"""Frames in a row whose every detection is gated after which one frame is let through ungated."""
_INIT_RETRY_FRACTION = 5
"""After a failed PnP initialisation over ``n`` buffered frames, the next is tried ``n / 5`` frames later."""
_START_INLIER_SIGMAS = 4.0
"""A joint-fit start counts the detections within this many sigmas as its inliers (as a PnP start's)."""
_LINEARISE_FROM = 0.1
"""At a relinearisation threshold of at least this (rad or m) the reprojection factors enter linearised:
iSAM2 was measured never to relinearise them there (one callback per detection on the presets and the
synthetic rigs); below it they stay nonlinear, so that a lower threshold means what it says."""
_CHANGE_FRAMES_KEPT = 20
"""How many of the latest change frames ``diagnostics()["change_frames"]`` lists (bounded memory)."""


@dataclass(frozen=True)
class WindowConfig:
    """The session's settings: the factors (``graph``) and how the window runs."""

    graph: GraphConfig
    window: int = 30
    smoother: str = "isam2"
    init: str = "pnp"
    init_max_frames: int = 300
    gate_sigmas: float = 10.0
    relinearize_threshold: float = 0.1
    factorization: str = "auto"
    nominal_roll_rad: float = math.pi
    nominal_tolerance_rad: float = math.radians(30.0)
    change: ChangeConfig = ChangeConfig()
    static_choice: StaticChoiceConfig | None = StaticChoiceConfig()
    arm_correction: ArmCorrectionConfig | None = None
    auto_arm_correction: ArmCorrectionConfig | None = None
    """Without ``arm_correction``: the correction turned on when the arms disagree beyond chance
    (:data:`~handeye_opt.factorgraph.arm_correction.DISAGREEMENT_FALSE_ALARM`) or by more than
    :data:`~handeye_opt.factorgraph.arm_correction.DISAGREEMENT_WARNED_MM`, at the start or in the second
    test once the first 300 frames with detections are in; not with the graph's time offset."""


@dataclass(frozen=True)
class _PendingFrame:
    index: int
    dt: float
    points_ecm: NDArray[np.float64]
    pixels: NDArray[np.float64]
    confidence: NDArray[np.float64]
    sigmas: NDArray[np.float64]
    """``sigma_px / sqrt(confidence)`` per detection (px), computed once for every consumer."""
    velocities_ecm: NDArray[np.float64] | None
    arm: NDArray[np.intp]
    """Each detection's arm (index into the session's arms)."""


class WindowSession:
    """A live fixed-lag smoother; feed :class:`~handeye_opt.recording.Frame` objects in time order.

    Parameters
    ----------
    spec : StreamSpec
        Camera, keypoints and scope axis, known before the first frame.
    config : WindowConfig
        Factors, window length L (frames), smoother, initialisation.
    """

    def __init__(self, spec: StreamSpec, config: WindowConfig) -> None:
        self.spec = spec
        self.config = config
        self._g = config.graph
        self._lean = LeanCamera.from_camera(spec.camera)
        self._image_size = spec.camera.image_size
        self._callbacks = CallbackCounters()
        self._counts = FrameCounts()
        self._nominal_dt = 1.0 / (spec.rate_hz if spec.rate_hz and spec.rate_hz > 0 else _ASSUMED_RATE_HZ)
        self._prior_cov = np.diag(np.asarray(self._g.prior_sigmas, dtype=np.float64) ** 2)
        self._T_nominal = nominal_transform(spec.scope_axis_ecm, config.nominal_roll_rad)
        self._T = self._T_nominal
        self._cov = self._prior_cov.copy()
        self._V = np.zeros(6) if self._g.motion.has_velocity else None
        self._offset = (0.0, self._g.offset_sigma_s)
        self._smoother: ChainSmoother | TimestampedLagSmoother | None = None
        self._reeliminations = 0
        self._step = -1
        self._frames_in_window: deque[tuple[int, int]] = deque()
        self._buffer: deque[_PendingFrame] = deque(maxlen=max(config.init_max_frames, 1))
        self._prev_time: float | None = None
        self._prev_points: NDArray[np.float64] | None = None
        self._axis_prior_used = False
        # "auto": QR for the smooth-drift chain, whose per-frame sigmas (~1e-6) make the normal equations
        # too ill-conditioned for GTSAM's Cholesky; Cholesky (faster) for the random walk
        self._use_qr = config.factorization == "qr" or (config.factorization == "auto" and self._g.motion.has_velocity)
        self._linear_reprojection = (
            config.relinearize_threshold >= _LINEARISE_FROM
            and not self._g.estimate_offset
            and config.smoother != "batch"
        )
        self._all_gated_run = 0
        self._blackout = 0
        self._init_wait = 0
        self._refusal_warned = False
        self._change = ChangeDetector(config.change, spec.camera, self._T_nominal, config.nominal_tolerance_rad)
        self._change_frames: deque[int] = deque(maxlen=_CHANGE_FRAMES_KEPT)
        # a static hand-eye beside the drift model, output while it predicts the frames at least as well;
        # not with the time offset, which only the drift model's factors estimate
        choice = config.static_choice if not self._g.estimate_offset else None
        horizon_frames = choice.horizon_s / self._nominal_dt if choice else 0.0
        self._static = StaticFilter() if choice else None
        self._choice = ModelChoice(horizon_frames, choice.standard_errors) if choice else None
        self._static_reset_every = max(1, round(horizon_frames))
        self._since_static_reset = 0
        # the arms' relative kinematic shifts, filtered beside the smoother and applied to each new frame
        self._arm_psms = tuple(dict.fromkeys(spec.keypoint_psms))
        self._keypoint_arm = np.array([self._arm_psms.index(p) for p in spec.keypoint_psms], dtype=np.intp)
        self._arms = None
        self._applied_shifts: NDArray[np.float64] | None = None
        self._shift_refreshes = 0
        if config.arm_correction is not None and len(self._arm_psms) >= 2:
            self._arms = self._arm_filter(config.arm_correction)
        # the automatic correction, tested at the start and on each of the next runs of 300 frames with
        # detections, up to 10 of them; not with the time offset: the tests allow for a lag to first order
        # about zero, and a 150 ms one (4.5 frames) read as arms apart on 3 of 10 synthetic recordings,
        # against none at 40 ms
        self._auto_arms = None if self._g.estimate_offset else config.auto_arm_correction
        retest = self._auto_arms is not None and self._arms is None and len(self._arm_psms) >= 2
        # where the session allows for arm errors (the correction set, or automatic; two arms or more), its
        # prior per arm and axis, at which every output allows for the arms' errors its estimate does not
        # take (:meth:`_with_arm_errors`; :mod:`.arm_errors`), through the drift model's and the static
        # alternative's responses to them
        prior = config.arm_correction or self._auto_arms
        self._arm_sigma_m = prior.sigma_m if prior is not None and len(self._arm_psms) >= 2 else None
        self._common_shift = (
            None if self._arm_sigma_m is None else common_shift_covariance(self._arm_sigma_m, len(self._arm_psms))
        )
        allowed = self._arm_sigma_m is not None
        self._arm_error_rows = ArmErrorRows(len(self._arm_psms), self._g.robust, self._g.robust_k) if allowed else None
        self._arm_response = ArmErrorResponse(len(self._arm_psms)) if allowed else None
        self._static_arm_response = (
            ArmErrorResponse(len(self._arm_psms)) if allowed and self._static is not None else None
        )
        self._retest = StartSample() if retest else None
        self._arm_tests: list[dict[str, Any]] = []  # every later test, in the diagnostics
        self._stats: dict[str, Any] = {
            "frames": 0, "init_frame": None, "init_method": None, "init_inliers": None, "init_rms_px": None,
            "init_joint_fit": False, "arm_disagreement_mm": None, "arm_disagreement_chi2": None,
            "arm_disagreement_residual_px": None,
            "psm_correction_auto_on": False,
            "init_attempts": 0, "init_refused_nominal": 0,
            "rebuilds": 0, "update_errors": 0, "non_finite_estimates": 0, "covariance_fallbacks": 0, "dt_replaced": 0,
            "long_pauses": 0,
            "gate_resets": 0, "longest_blackout": 0, "last_error": None, "switched_to_qr": False,
            "changes_detected": 0, "last_change_frame": None, "last_change_onset_frame": None,
            "arm_retests_starved": 0,
            "change_restart_failures": 0, "change_check_errors": 0,
            "static_choice": self._static is not None, "frames_static_output": 0, "static_resets": 0,
        }  # fmt: skip

    def __getstate__(self) -> dict[str, Any]:
        """The state to pickle or ``copy.deepcopy``: only before the smoother starts (GTSAM's iSAM2 does
        not pickle)."""
        if self._smoother is not None:
            raise TypeError(
                "a started gtsam-window session cannot be pickled or copied: its iSAM2 smoother is a C++ "
                "object without a serialised form; keep the session in its process, or open a new session "
                "and feed it the frames again (before the window starts, copy.deepcopy(session) works)"
            )
        return self.__dict__

    def __copy__(self) -> WindowSession:
        raise TypeError(
            "copy.copy(session) would share the smoother and counters of the original, so each copy's "
            "frames would change the other; use copy.deepcopy(session) before the window starts, or open "
            "a new session"
        )

    # ------------------------------------------------------------------ public API
    def update(self, frame: Frame) -> FrameEstimate:
        """Add one frame; return the prediction, the causal estimate, its covariance, a smoothed frame, and
        with the arm correction the shifts applied to this frame's kinematic points."""
        applied = self._applied_shifts
        out = self._update(frame)
        if self._arms is None:
            return out
        shifts = np.zeros((len(self._arm_psms), 3)) if applied is None else applied
        return replace(out, psm_correction_m=dict(zip(self._arm_psms, shifts.copy(), strict=True)))

    def _with_arm_errors(
        self, covariance: NDArray[np.float64], response: ArmErrorResponse | None
    ) -> NDArray[np.float64]:
        """An output's ``covariance (6, 6)`` plus the arms' errors the estimate does not take, where the session
        allows for arm errors (``psm_correction_mm``, or the automatic correction) with two arms or more:
        their turns' share (``response``: the output's response to the arms' errors), and their shifts'.

        With the correction on, the shifts' mean ``c`` is what it cannot estimate: it moves every kinematic
        point alike, a translation of the hand-eye no detection determines
        (:func:`.arm_correction.common_shift_covariance`). With it off (not yet on, or never), each arm's
        shift at the prior, through the output's response to it, which holds the common shift's: the
        arms' difference along the camera's axis, which the automatic
        correction's tests barely see, moves the pose too (prostatectomy seed 6, the correction never on:
        its ellipsoid held the truth on 23 % of the frames with the common shift alone). Before the
        window starts, the common shift. Before this was on every frame, the presets' frames before the
        correction turned on held the truth as rarely as 0.5 % of the time (``docs/methods/gtsam.md``,
        *Coverage*). ``psm_correction_auto=false`` declares the arms exact.
        """
        if self._arm_sigma_m is None:
            return covariance
        if response is None:
            return covariance + self._common_shift
        if self._arms is not None and self._arms.started:
            return covariance + self._common_shift + response.covariance(0.0)
        return covariance + response.covariance(self._arm_sigma_m)

    def _arm_covariance(self, T: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """With the arm correction started, the covariance of the output ``T (4, 4)``: the correction
        filter's posterior second moment about it, ``P_arm + delta delta^T`` with ``delta = Log(T^-1 T_arm)``
        (``P_arm`` the filter's pose covariance, the shifts' uncertainty integrated out and held at least
        at their floor: :attr:`.ArmCorrectionFilter.output_covariance`), as the static output's; None
        without the correction.

        The window's own covariance takes the applied shifts as exact, but its pose carries the errors of
        every shift applied since the start (its factors keep theirs): with exact arms on the synthetic rig
        (1000 frames, seeds 0-4, from frame 100) the window was 24 mrad off over frames 100-200 where the
        filter was 5, and its 95 % ellipsoid held the truth on 28-36 % of the frames; this one on 90-94 %.
        """
        if self._arms is None or not self._arms.started:
            return None
        return _second_moment(self._arms.output_covariance, T, self._arms.T_cam_ecm)

    def _update(self, frame: Frame) -> FrameEstimate:
        points, pixels, confidence = _frame_arrays(frame, self.spec.keypoint_names)
        dt_raw = self._nominal_dt if self._prev_time is None else frame.time - self._prev_time
        dt, replaced = safe_dt(dt_raw, self._nominal_dt)
        self._stats["dt_replaced"] += int(replaced and self._prev_time is not None)
        if self._stats["frames"] == 1 and not replaced and self.spec.rate_hz is None:
            _warn_if_not_assumed_rate(dt)
        self._stats["frames"] += 1
        if math.isfinite(frame.time):
            self._prev_time = frame.time
        velocities = self._velocities(points, dt)
        step_dt = self._g.motion.step_dt(dt)
        if step_dt < dt:  # a pause the motion model steps over as shorter
            self._stats["long_pauses"] += 1
            dt = step_dt
        kinematic_points = points
        if self._arms is not None:
            if self._applied_shifts is not None:
                points = points + self._applied_shifts[self._keypoint_arm]
        use = usable_detections(points, pixels, confidence, self._g.min_confidence, self._counts, self._image_size)
        self._counts.detections += int(np.isfinite(pixels).all(axis=1).sum())
        initialised = self._stats["init_frame"] is not None
        if initialised:
            predicted = self._g.motion.predict(self._T, self._V, dt)
            use = self._gate(use, self._at_offset(points, velocities), pixels, confidence, predicted, dt)
        else:
            predicted = self._T
        pending = _PendingFrame(
            frame.index, dt, points[use], pixels[use], confidence[use], detection_sigmas(self._g, confidence[use]),
            None if velocities is None else velocities[use], self._keypoint_arm[use],
        )  # fmt: skip
        self._counts.used += int(use.sum())
        self._count_blackout(int(use.sum()))
        if self._retest is not None:
            self._retest.add(frame.index, dt, _frame_detections(pending))
        static_predicted = None
        if initialised:
            # the frame's residuals at the prediction: the static choice's score and the graph's factors
            at_predicted = self._residuals(pending, predicted)
            error_rows = None  # the frame's rows and their derivatives in the arms' errors, for both estimates
            if self._arm_error_rows is not None and at_predicted is not None:
                error_rows = self._arm_error_rows(at_predicted, pending.points_ecm, pending.arm)
            static_predicted = self._predict_static(pending, at_predicted, error_rows)
            self._add(pending, predicted, dt, at_predicted)
            if self._arm_response is not None:
                self._arm_response.update(error_rows, self._cov)
            self._check_for_change(pending, at_predicted)
            self._follow_drift()
            if self._arms is not None:
                at_video = self._at_offset(kinematic_points[use], pending.velocities_ecm)
                detections = ArmDetections(at_video, pending.arm, pending.pixels, pending.sigmas)
                self._arms.update(detections, dt)
                self._refresh_shifts()
            elif self._retest is not None and self._retest.full:
                self._test_run(pending)
        else:
            self._buffer.append(pending)
            if not self._try_initialise():
                if self._stats["frames"] == self.config.init_max_frames:
                    self._warn_unusable()
                return FrameEstimate(self._T.copy(), predicted.copy(), self._with_arm_errors(self._cov.copy(), None))
            self._reset_static()
            if self._arms is not None:
                if not self._arms.started:  # init=nominal, or the joint fit failed
                    self._arms.start(self._T, self._cov)
                self._applied_shifts = self._arms.shifts.copy()
        return self._output(predicted, static_predicted)

    def finish(self) -> dict[int, NDArray[np.float64]]:
        """After the last frame: the smoothed ``T_cam_ecm (4, 4)`` of each frame still in the window, by frame
        index (no later frame will push them out); empty before the window starts. The session goes on
        taking frames after it, if any come."""
        if self._smoother is None:
            return {}
        if self._choice is not None and self._static is not None and not self._choice.drift:
            return {index: self._static.T_cam_ecm.copy() for _, index in self._frames_in_window}
        out = {}
        for step, index in self._frames_in_window:
            try:
                T = self._smoother.pose(pose_key(step))
            except Exception:  # GTSAM's errors have no common type; such a frame keeps its causal estimate
                continue
            if np.isfinite(T).all():
                out[index] = T
        return out

    def diagnostics(self) -> dict[str, Any]:
        """Counts of everything the session dropped, down-weighted, gated or recovered from."""
        out = dict(self._stats)
        latest = self._arm_tests[-1] if self._arm_tests else {}
        out.update(
            arm_retest_frame=latest.get("frame"), arm_retest_mm=latest.get("mm"), arm_retest_chi2=latest.get("chi2")
        )  # the latest test's
        out["arm_retests"] = [dict(test) for test in self._arm_tests]
        out.update(self._counts.as_dict())
        out.update(self._callbacks.as_dict())
        out["forced_reeliminations"] = self._reeliminations + (getattr(self._smoother, "forced_reeliminations", 0))
        out["change_checks"] = self._change.checks
        out["change_checks_failed"] = self._change.failed_checks
        out["change_ransac_fits"] = self._change.ransac_fits
        out["change_frames"] = list(self._change_frames)
        out["model_switches"] = self._choice.switches if self._choice else 0
        out["static_failed_updates"] = self._static.failed_updates if self._static else 0
        if self._arms is not None:
            out["psm_correction_mm"] = millimetres_by_psm(dict(zip(self._arm_psms, self._arms.shifts, strict=True)))
            out["psm_correction_sigma_mm"] = millimetres_by_psm(
                dict(zip(self._arm_psms, self._arms.shift_sigmas(), strict=True))
            )
            out["psm_correction_failed_updates"] = self._arms.failed_updates
            out["psm_correction_refreshes"] = self._shift_refreshes
        out["window"] = self.config.window
        out["smoother"] = self.config.smoother
        if self._g.estimate_offset:
            out["time_offset_s"], out["time_offset_sigma_s"] = self._offset
        return out

    @property
    def time_offset(self) -> tuple[float, float]:
        """Current time-offset estimate and its sigma (s); the prior when not estimated."""
        return self._offset

    # ------------------------------------------------------------------ initialisation
    def _try_initialise(self) -> bool:
        frames = list(self._buffer)
        if self.config.init == "pnp":
            # a PnP over the buffer costs ~5 ms at a few hundred frames; the pose it can give improves with
            # the data, so after a failed attempt the next waits for 20 % more frames (bounded attempts)
            self._init_wait -= 1
            if self._init_wait > 0:
                return False
            self._init_wait = max(1, len(frames) // _INIT_RETRY_FRACTION)
            self._stats["init_attempts"] += 1
            points = np.concatenate([f.points_ecm for f in frames])
            if len(points) < 6:
                return False
            pixels = np.concatenate([f.pixels for f in frames])
            sigmas = np.concatenate([f.sigmas for f in frames])
            arm_sigma_m = self.config.arm_correction.sigma_m if self.config.arm_correction else UNCORRECTED_ARM_SIGMA_M
            init = pnp_initialisation(
                points, pixels, sigmas, self.spec.camera, T_nominal=self._T_nominal,
                arm=np.concatenate([f.arm for f in frames]), arm_sigma_m=arm_sigma_m,
            )  # fmt: skip
            if init is not None and rotation_error(init.T_cam_ecm, self._T_nominal) > self.config.nominal_tolerance_rad:
                self._refused_start(len(frames))
                init = None
            if init is None:
                # no single pose (or none within the nominal tolerance): with the arm correction, arms that
                # disagree by centimetres (setup-joint errors) may still agree on one once each is shifted
                if self._arms is not None:
                    return self._try_joint_start(self._arms, frames)
                # automatically for arms more than 10 mm apart in the start's test, whose lag term keeps a
                # lagging video from counting (a 100 ms lag, which also keeps a PnP from the nominal rig, put
                # exact arms 26 mm apart in the joint fit alone, and the hand-eye then read 214 px). Arms
                # less far apart are left to a later PnP start: from the first buffers they started worse
                # (6 of 20 preset recordings, 2-15 px more from frame 100)
                if self._auto_arms is not None and len(self._arm_psms) >= 2:
                    test = self._start_test(frames, self._T_nominal)
                    if test is None or not largest_difference_mm(test.fit.shifts) > DISAGREEMENT_WARNED_MM:
                        return False
                    return self._try_joint_start(self._arm_filter(self._auto_arms), frames)
                return False
            if not init.accepted:
                # a usable guess, output until the graph starts: on a narrow view the arms' kinematic errors
                # put a PnP pose 15-40 mm off while its detections alone claim a few pixels
                if init.kinematic_std_px < _GUESS_STD_PX:
                    self._T, self._cov = init.T_cam_ecm, init.kinematic_covariance
                return False
            self._T = init.T_cam_ecm
            self._stats["init_inliers"], self._stats["init_rms_px"] = init.inliers, init.rms_px
            # the buffered frames' detections are summarised by the PnP pose and its covariance (inflated
            # 4x, i.e. 2 sigma, for the constant-pose assumption over the buffer); the graph starts at the
            # latest frame (its detections already in the summary), which keeps the first update small and
            # well conditioned for Cholesky
            prior_cov = 4.0 * init.covariance
            arms = self._arms
            if arms is None and len(self._arm_psms) >= 2 and self._check_disagreement(frames, init.T_cam_ecm):
                arms = self._arm_filter(self._auto_arms)
            fit = self._joint_fit(arms, _arm_detections(frames), init.T_cam_ecm) if arms is not None else None
            if fit is not None:
                self._start_arms(arms, fit)
                self._T, prior_cov = fit.T_cam_ecm, 4.0 * fit.pose_covariance
            buffered, frames = frames, [_without_detections(frames[-1])]
        else:
            buffered, prior_cov = [], self._prior_cov
        self._begin(frames, prior_cov)
        self._start_arm_response(self._as_fitted(buffered), prior_cov)
        return True

    def _as_fitted(self, frames: list[_PendingFrame]) -> ArmDetections | None:
        """The ``frames``' detections as the start's fit saw them: with the arm correction's shifts, where it
        started; None without frames (a nominal start)."""
        if not frames:
            return None
        detections = _arm_detections(frames)
        if self._arms is None or not self._arms.started:
            return detections
        return replace(detections, points_ecm=detections.points_ecm + self._arms.shifts[detections.arm])

    def _start_arm_response(self, fitted: ArmDetections | None, prior_cov: NDArray[np.float64]) -> None:
        """The (re)started window's response to the arms' errors: that of the fit of ``self._T`` to the
        detections ``fitted`` (their points as fitted), summarised as the prior ``prior_cov (6, 6)`` beside
        the axis prior, if any; zero without them (a nominal start). A joint fit's is taken as the pose's
        alone. The static alternative restarts from it (:meth:`_reset_static`)."""
        if self._arm_response is None:
            return
        rows = None
        if fitted is not None and len(fitted.sigmas):
            at_fit = residuals(
                self._T, fitted.points_ecm, fitted.pixels, fitted.sigmas, self._lean,
                with_jacobian=True, robust=self._g.robust, robust_k=self._g.robust_k,
            )  # fmt: skip
            rows = self._arm_error_rows(at_fit, fitted.points_ecm, fitted.arm, fit=True)
        self._arm_response.start(rows, prior_cov, self._cov)

    def _warn_unusable(self) -> None:
        """Once, when the window has not started after ``init_max_frames`` frames: detections dropped as
        not of this camera, or points as not in metres, if they outnumber those used; pixels normalised."""
        problems = unusable_data(self.diagnostics(), self.spec.camera.image_size)
        if self._buffer:
            try:  # the recordings' rule: normalised coordinates, or detections centred on no part of the image
                check_pixel_scale("the buffered detections", np.concatenate([f.pixels for f in self._buffer]),
                                  self.spec.camera.image_size)  # fmt: skip
            except ValidationError as exc:
                problems.append(str(exc))
        if problems:
            logger.warning(
                "gtsam-window has not started after %d frames: %s", self._stats["frames"], "; ".join(problems)
            )

    def _refused_start(self, frames: int) -> None:
        """Count a PnP start over ``frames`` buffered frames refused by the nominal check. Early refusals
        are flipped solutions on few frames (measured up to 126 frames on the presets, seeds 0-9); over a
        full buffer, without the arm correction, a warning says what else it can be (once per session)."""
        self._stats["init_refused_nominal"] += 1
        if frames < self.config.init_max_frames or self._arms is not None or self._refusal_warned:
            return
        self._refusal_warned = True
        logger.warning(
            "gtsam-window: the PnP start over %d buffered frames is more than nominal_tolerance_deg=%g from the "
            "nominal rig, and the window has not started. A camera mounted otherwise is told by "
            "nominal_roll_deg / nominal_tolerance_deg%s",
            frames, math.degrees(self.config.nominal_tolerance_rad), setup_joint_advice(len(self._arm_psms)),
        )  # fmt: skip

    def _begin(self, frames: list[_PendingFrame], prior_cov: NDArray[np.float64]) -> None:
        """Start the graph at ``self._T`` under ``prior_cov (6, 6)`` on the initialisation's last frames."""
        self._stats["init_method"] = self.config.init
        self._stats["init_frame"] = frames[-1].index
        self._buffer.clear()
        self._start(frames, self._T, prior_cov, axis_prior_allowed=True)
        self._change.reset()

    def _try_joint_start(self, arms: ArmCorrectionFilter, frames: list[_PendingFrame]) -> bool:
        """The arm correction's joint fit from the nominal rig, when no single pose was within the nominal
        tolerance; it starts the window under the PnP's acceptance (the reference std of its detections
        alone, at the fitted pose and shifts, within 10 px) and its nominal check."""
        detections = _arm_detections(frames)
        fit = self._joint_fit(arms, detections, self._T_nominal)
        if fit is None:
            return False
        points = detections.points_ecm + fit.shifts[detections.arm]
        pixels, sigmas = detections.pixels, detections.sigmas
        distance = residuals(fit.T_cam_ecm, points, pixels, sigmas, self._lean, with_jacobian=False).distance
        inliers = distance < _START_INLIER_SIGMAS  # NaN (behind the camera) is no inlier
        determined = detections_covariance(fit.T_cam_ecm, points[inliers], self.spec.camera, sigmas[inliers])
        if determined is None or not determined[1] <= MAX_START_STD_PX:
            return False
        self._start_arms(arms, fit)
        self._T = fit.T_cam_ecm
        rms_px = float(np.sqrt(np.mean((distance * sigmas)[inliers] ** 2)))
        self._stats.update(init_inliers=int(inliers.sum()), init_rms_px=rms_px, init_joint_fit=True)
        self._begin([_without_detections(frames[-1])], 4.0 * fit.pose_covariance)
        self._start_arm_response(self._as_fitted(frames), 4.0 * fit.pose_covariance)
        return True

    # ------------------------------------------------------------------ change detection
    def _check_for_change(self, frame: _PendingFrame, at_predicted: Residuals | None) -> None:
        """Record the frame's detections and their innovations (``at_predicted``, None without detections);
        on a due check that declares a change, restart the smoother."""
        innovations = at_predicted.distance if at_predicted is not None else np.zeros(0)
        points = self._at_offset(frame.points_ecm, frame.velocities_ecm)
        self._change.add(frame.index, frame.dt, points, frame.pixels, frame.sigmas, frame.arm, innovations)
        if not self._change.due() or self._smoother is None:
            return
        try:
            check, changed = self._change.check(self._T, self._cov, self._g.motion, self._V)
            if changed and check is not None:
                self._restart(frame, check)
        except Exception as exc:  # a failed check must not stop the stream: counted, the window carries on
            self._stats["change_check_errors"] += 1
            logger.warning("change check failed at frame %d: %s", frame.index, exc)

    def _restart(self, frame: _PendingFrame, check: ConsistencyCheck) -> None:
        """A fresh smoother from the recent data's pose: the old state and its marginal prior are dropped.

        The detections of the block's frames after the estimated change time (this frame's included) are
        summarised by their pose and its inflated covariance, the prior of the new first frame, as at
        initialisation (:meth:`ChangeDetector.restart_pose`); the optical-axis prior, already spent on the
        stream's first frame, is not added again. The drift rate restarts from zero under its prior.
        """
        T_before = self._T
        T_restart, cov, onset, block = self._change.restart_pose(self._T, check, self._g.motion)
        self._stats["changes_detected"] += 1
        self._stats["last_change_frame"] = frame.index
        self._stats["last_change_onset_frame"] = onset
        self._change_frames.append(frame.index)
        logger.info(
            "hand-eye change declared at frame %d, estimated from frame %d (distance^2 %.0f, inliers %.0f %% of "
            "the window's estimate, %.0f %% of the recent pose): restarting the smoother", frame.index, onset,
            check.distance2, 100 * check.window_inlier_fraction, 100 * check.recent_inlier_fraction,
        )  # fmt: skip
        fitted = None if block is None else ArmDetections(block.points, block.arm, block.pixels, block.sigmas)
        self._restart_smoother(frame, T_restart, cov, fitted)
        if self._smoother is None:
            self._stats["change_restart_failures"] += 1
        if self._arms is not None:
            self._arms.start(T_restart, cov)  # a knocked camera: the arms' shifts are still what they were
        if self._retest is not None:
            self._test_before_change(frame, onset, T_before)

    def _restart_smoother(
        self, frame: _PendingFrame, T: NDArray[np.float64], cov: NDArray[np.float64], fitted: ArmDetections | None
    ) -> None:
        """A fresh smoother at ``frame`` from ``(T, cov)``, the fit of a pose to the detections ``fitted``
        (points as fitted; a failed start rebuilds from there on the next frame), without the optical-axis
        prior, the drift rate back to zero, the change detector's and the static alternative's past dropped,
        the response to the arms' errors the fit's (:meth:`_start_arm_response`)."""
        self._T, self._cov = T, cov
        if self._V is not None:
            self._V = np.zeros(6)
        self._start([_without_detections(frame)], T, cov, axis_prior_allowed=False)
        self._change.reset()
        self._start_arm_response(fitted, cov)
        self._reset_static()

    # ------------------------------------------------------------------ arm correction
    def _refresh_shifts(self) -> None:
        """Apply the correction's latest shifts once they have moved from those applied by more than their
        uncertainty (squared Mahalanobis distance above its degrees of freedom). Between refreshes every
        frame's points carry the same shifts, so the static alternative's summary stays one of a constant
        point set; on a refresh it restarts from the window's state, as every horizon while drifting."""
        if self._arms.distance2(self._applied_shifts) <= self._arms.degrees_of_freedom:
            return
        self._applied_shifts = self._arms.shifts.copy()
        self._shift_refreshes += 1
        if self._static is not None:
            self._static_from_drift()

    def _joint_fit(
        self, arms: ArmCorrectionFilter, detections: ArmDetections, T_start: NDArray[np.float64]
    ) -> JointFit | None:
        """The buffered frames' joint fit of pose and arm shifts (points still uncorrected) from ``T_start``,
        under the weak first-pose prior and the PnP's nominal-rig check."""
        return arms.joint_fit(
            T_start, self._prior_cov, detections,
            T_nominal=self._T_nominal, max_deviation_rad=self.config.nominal_tolerance_rad,
        )  # fmt: skip

    def _start_test(self, frames: list[_PendingFrame], T_cam_ecm: NDArray[np.float64]) -> TolerantFit | None:
        """The start's test of the arms' disagreement, without the arm correction: the joint fit it would
        start from ``T_cam_ecm`` (the PnP's pose, or the nominal rig's where no PnP pose was within its
        tolerance; under the guesses' arm sigma) on every k-th buffered frame, tolerant of a lag of the
        video; its mm and chi-square are the diagnostics' ``arm_disagreement_*``. None if the fit fails."""
        arms = self._arm_filter(ArmCorrectionConfig(UNCORRECTED_ARM_SIGMA_M, 0.0, 0.0))  # one fit: no walk
        stride = max(1, math.ceil(sum(len(f.sigmas) for f in frames) / DISAGREEMENT_DETECTIONS))
        detections = _arm_detections(frames[::stride])
        joint = self._joint_fit(arms, detections, T_cam_ecm)
        tolerant = None if joint is None else arms.tolerant_fit(joint, T_cam_ecm, self._prior_cov, detections)
        if tolerant is not None:
            self._report_disagreement(tolerant.fit)
            self._stats["arm_disagreement_chi2"] = round(tolerant.chi2, 1)
            self._stats["arm_disagreement_residual_px"] = tolerant.residual_px(self._g.sigma_px)
        return tolerant

    def _check_disagreement(self, frames: list[_PendingFrame], T_cam_ecm: NDArray[np.float64]) -> bool:
        """The start's test (:meth:`_start_test`) from the PnP's pose ``T_cam_ecm``: whether the correction
        turns on (``auto_arm_correction``, and the arms apart beyond chance or more than 10 mm); else a
        warning: with the automatic correction off for the time offset, for arms it would have turned on
        for; without it, beyond 10 mm."""
        test = self._start_test(frames, T_cam_ecm)
        if test is None:
            return False
        difference_mm, chi2_value = largest_difference_mm(test.fit.shifts), test.chi2
        degrees_of_freedom = test.fit.degrees_of_freedom
        if self._auto_arms is not None:
            return disagreement_calls_for_correction(difference_mm, chi2_value, degrees_of_freedom)
        if self.config.auto_arm_correction is not None:  # off only for the time offset: say what the test saw
            warning = offset_disagreement_warning("gtsam-window", difference_mm, chi2_value, degrees_of_freedom)
        else:
            warning = disagreement_warning("gtsam-window", difference_mm)
        if warning is not None:
            logger.warning(warning)
        return False

    def _arm_filter(self, config: ArmCorrectionConfig) -> ArmCorrectionFilter:
        """A fresh arm-correction filter over the session's arms, camera and robust kernel."""
        return ArmCorrectionFilter(len(self._arm_psms), config, self._lean, self._g.robust, self._g.robust_k)

    def _test_run(self, frame: _PendingFrame) -> None:
        """The automatic correction's later test, at ``frame``, once 300 frames with detections are in
        (since the stream's first, the last test, or the last declared change): ``gtsam-batch``'s of one
        run, a joint fit to every k-th of them, tolerant of a drift and a lag; after one that finds the
        arms within chance the next run is sampled (:meth:`_next_run`), as after a run with fewer than two
        arms in 30 of its frames each, which is not tested (nor counted among the 10). The start's test sees
        only the frames buffered before the start (6-30 on the synthetic rig), where arms 3.7 mm apart were
        within chance on 4 of 4 recordings, and a disagreement may show only later (prostatectomy seed 16:
        9.7, 97.5 and 541 on its three runs).

        Arms apart beyond chance, or more than 10 mm, turn the correction on, and the window restarts as at
        the start from the fit: the uncorrected window's pose is the compromise between the arms, hundreds
        of frames of its random walk from the corrected one. The fit's pose is that of the sample's mean
        time, its covariance inflated 4x as at the start and grown by the motion model's process noise
        from then to this frame (carrying it along the fitted velocity was worse on 6 of 9 recordings
        with an arm offset: the velocity takes up part of the disagreement). This frame costs 5-25 ms (the
        fit), once a run.
        """
        tested = self._test_arms_again(frame.index, self._T)
        now_s = self._retest.clock_s
        if tested is None:
            self._next_run()
            return
        drift, fitted = tested
        self._retest = None
        _, Q = self._g.motion.state_transition(max(now_s - drift.mean_time_s, 0.0))
        self._restart_smoother(frame, drift.fit.T_cam_ecm, 4.0 * drift.fit.pose_covariance + Q[:6, :6], fitted)
        self._turn_correction_on(drift, f"over {DISAGREEMENT_FRAMES} frames with detections (at frame {frame.index})")

    def _test_before_change(self, frame: _PendingFrame, onset: int, T_before: NDArray[np.float64]) -> None:
        """On a change declared at ``frame`` (from frame ``onset``; the window's pose was ``T_before``) before
        the run's test: the sample's segment before the onset is closed, to be fitted from ``T_before``,
        and the test runs on the frames before the onset once at least 100 have detections, one pose per
        segment (a sample that restarted at each change never filled where changes came every 40-110
        frames); after a test that finds the arms agree the sample starts afresh. Arms apart (whose
        disagreement is what sets off such early changes) turn the correction on, and the window restarts
        from the frames since the onset with the fitted shifts applied (:meth:`_restart_corrected`); the
        change's restart fitted them uncorrected, and the correction's filter took the difference for
        shifts (8 sigma off on one synthetic recording). Their PnP is taken even where it is too weakly
        determined to start a stream (``accepted``), as the change's own restart is: with one arm in view
        the change's restart, kept instead, contradicted the applied shifts (psm1 3.7 mm off, psm2 out of
        view for frames 200-800: 135 px over the 100 frames after the change, against 52 px from the
        PnP's pose and 68 px with the correction off)."""
        self._retest.close_segment(onset, T_before)
        if self._retest.frames_before(onset) < DISAGREEMENT_MIN_FRAMES:
            self._starved_tests()
            return
        recent = self._retest.split_at(onset)
        tested = self._test_arms_again(frame.index, T_before)
        if tested is None:
            self._next_run()
            return
        drift, _ = tested
        self._retest = None
        if recent is not None:
            self._restart_corrected(frame, recent, drift.fit.shifts)
        self._turn_correction_on(drift, f"before the change declared at frame {frame.index}")

    def _restart_corrected(self, frame: _PendingFrame, recent: ArmDetections, shifts: NDArray[np.float64]) -> None:
        """Restart at ``frame`` from the detections since a change's onset, ``recent``, with the arms' fitted
        ``shifts (A, 3)`` m applied: from a PnP on them, or, where the PnP has no pose within the nominal
        tolerance (on one arm's track it found flipped ones, 70-163 deg from the nominal rig), from the
        change's restart (the window's pose) refined on them; either under 4x its detections' covariance.
        Where neither has a pose the change's restart stays."""
        points_ecm = recent.points_ecm + shifts[recent.arm]
        fitted = replace(recent, points_ecm=points_ecm)
        init = pnp_initialisation(
            points_ecm, recent.pixels, recent.sigmas, self.spec.camera,
            T_nominal=self._T_nominal, max_deviation_rad=self.config.nominal_tolerance_rad,
        )  # fmt: skip
        if init is not None:
            self._restart_smoother(frame, init.T_cam_ecm, 4.0 * init.covariance, fitted)
            return
        refined = refine_pose(points_ecm, recent.pixels, recent.sigmas, self.spec.camera, self._T)
        if refined is None or rotation_error(refined[0], self._T_nominal) > self.config.nominal_tolerance_rad:
            return
        T_refined, inliers, _ = refined
        determined = detections_covariance(T_refined, points_ecm[inliers], self.spec.camera, recent.sigmas[inliers])
        if determined is not None:
            self._restart_smoother(frame, T_refined, 4.0 * determined[0], fitted)

    def _next_run(self) -> None:
        """After a test that found the arms to agree, sample the next run of 300 frames with detections
        afresh, until :data:`~handeye_opt.factorgraph.arm_correction.DISAGREEMENT_RUNS` tests have run."""
        if len(self._arm_tests) < DISAGREEMENT_RUNS:
            self._retest.restart()
        else:
            self._retest = None

    def _starved_tests(self) -> None:
        """Count a declared change that came before a later test's sample had frames enough to test
        (``arm_retests_starved``); at the :data:`_STARVED_TESTS_WARNED`-th, say that the arms may be what
        sets the changes off, or a lag of the video the window does not model (a 100 ms lag with exact arms
        set off 1-9 changes on 29 of 30 synthetic recordings of 600 frames, 3 or more of them before a
        test could run on 17)."""
        self._stats["arm_retests_starved"] += 1
        if self._stats["arm_retests_starved"] == _STARVED_TESTS_WARNED:
            logger.warning(
                "gtsam-window: %d changes of the hand-eye declared by frame %d, each before the arms' next test "
                "had %d frames with detections to test. If the camera did not move, arms whose kinematics "
                "disagree set such changes off (set psm_correction_mm, e.g. 2), or a video that lags the "
                "kinematics by frames (set time_offset=true)",
                _STARVED_TESTS_WARNED, self._stats["last_change_frame"], DISAGREEMENT_MIN_FRAMES,
            )  # fmt: skip

    def _test_arms_again(self, index: int, T_start: NDArray[np.float64]) -> tuple[TolerantFit, ArmDetections] | None:
        """The drift- and lag-tolerant test of the arms' disagreement on the sample, from ``T_start (4, 4)``
        at frame ``index`` (recorded in the diagnostics: the latest test's ``arm_retest_*``, and every test in
        ``arm_retests``); when the arms are apart beyond chance or more than 10 mm, its fit and the
        detections its pose was fitted to (the last segment's, with the fitted shifts), else None. A
        sample with fewer than two arms in 30 of its frames each is not tested, nor recorded (nor counted
        among the 10): one arm's detections cannot tell the arms apart."""
        if self._retest.arms < 2:
            return None
        segments = self._retest.sample(T_start)
        arms = self._arm_filter(ArmCorrectionConfig(UNCORRECTED_ARM_SIGMA_M, 0.0, 0.0))  # one fit: no walk
        drift = arms.segmented_test(
            segments, self._prior_cov, T_nominal=self._T_nominal, max_deviation_rad=self.config.nominal_tolerance_rad
        )
        difference_mm = chi2 = None
        calls = False
        if drift is not None:
            difference_mm, chi2 = largest_difference_mm(drift.fit.shifts), round(drift.chi2, 1)
            calls = disagreement_calls_for_correction(difference_mm, drift.chi2, arms.degrees_of_freedom)
        self._arm_tests.append({
            "frame": index, "frames": self._retest.frames, "segments": len(segments), "chi2": chi2,
            "mm": difference_mm, "correction_on": calls,
            "residual_px": None if drift is None else drift.residual_px(self._g.sigma_px),
        })  # fmt: skip
        if not calls:
            return None
        last = segments[-1].detections
        return drift, replace(last, points_ecm=last.points_ecm + drift.fit.shifts[last.arm])

    def _turn_correction_on(self, drift: TolerantFit, when: str) -> None:
        """The automatic correction from a later test's fit: its shifts, applied from the next frame, the
        window's pose and covariance; said in the log as tested ``when``."""
        self._arms = self._arm_filter(self._auto_arms)
        self._arms.start_from_fit(drift.fit)
        self._arms.start(self._T, self._cov)  # the shifts as fitted, the pose as the window's
        self._applied_shifts = self._arms.shifts.copy()
        self._stats["psm_correction_auto_on"] = True
        difference_mm = largest_difference_mm(drift.fit.shifts)
        log_auto_correction(logger, "gtsam-window", difference_mm, self._arms.config.sigma_m, when)

    def _start_arms(self, arms: ArmCorrectionFilter, fit: JointFit) -> None:
        """Start the arm correction ``arms`` from the start's joint fit; an automatic one (not yet the
        session's) becomes the session's, and a warning says so."""
        self._report_disagreement(fit)
        self._retest = None
        if arms is not self._arms:
            self._arms = arms
            self._stats["psm_correction_auto_on"] = True
            log_auto_correction(logger, "gtsam-window", self._stats["arm_disagreement_mm"], arms.config.sigma_m)
        arms.start_from_fit(fit)

    def _report_disagreement(self, fit: JointFit) -> None:
        """``arm_disagreement_mm`` from the start's joint fit."""
        self._stats["arm_disagreement_mm"] = largest_difference_mm(fit.shifts)

    # ------------------------------------------------------------------ static alternative
    def _predict_static(
        self, frame: _PendingFrame, at_predicted: Residuals | None, error_rows: ErrorRows | None
    ) -> NDArray[np.float64] | None:
        """Score both predictions of this frame (the drift model's residuals ``at_predicted``), then let the
        static filter see it, and its response to the arms' errors the frame's ``error_rows``; its prediction."""
        if self._static is None:
            return None
        static_predicted = self._static.T_cam_ecm
        at_static = self._residuals(frame, static_predicted)
        if at_static is not None:
            static_cost, drift_cost, scored = prediction_costs(at_static, at_predicted, self._g)
            if scored:
                self._choice.add(static_cost, drift_cost)
            before = self._static.information
            self._static.update(at_static)
            if self._static_arm_response is not None and self._static.information is not before:  # a step was taken
                # the drift model's rows: the two poses differ by milliradians, their Jacobians relatively as little
                self._static_arm_response.update(error_rows, np.linalg.inv(self._static.information))
        return static_predicted

    def _follow_drift(self) -> None:
        """While the drift model is output, restart the static filter from it every horizon: a constant
        hand-eye since then, which is what is output again once the drift stops."""
        if self._static is None or not self._choice.drift:
            return
        self._since_static_reset += 1
        if self._since_static_reset >= self._static_reset_every:
            self._static_from_drift()
            self._stats["static_resets"] += 1

    def _reset_static(self) -> None:
        """The static filter from the drift model's current state, the choice back to static."""
        if self._static is None:
            return
        self._static_from_drift()
        self._choice.reset()

    def _static_from_drift(self) -> None:
        """The static filter, and its response to the arms' errors, restarted from the drift model's."""
        self._static.reset(self._T, self._cov)
        if self._static_arm_response is not None:
            self._static_arm_response.reset(self._arm_response)
        self._since_static_reset = 0

    # ------------------------------------------------------------------ graph building
    def _new_smoother(self) -> ChainSmoother | TimestampedLagSmoother:
        persistent = (OFFSET_KEY,) if self._g.estimate_offset else ()
        # Cholesky is the fast path; a stiff chain (smooth drift without jitter) needs QR, switched to on failure
        if self.config.smoother == "batch":
            return TimestampedLagSmoother(self.config.window, persistent, qr=self._use_qr)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(self.config.relinearize_threshold)
        params.relinearizeSkip = 1
        params.findUnusedFactorSlots = True  # pitfall 7: slots grow without bound otherwise
        params.setFactorization("QR" if self._use_qr else "CHOLESKY")
        if persistent:  # a key shared by all frames: GTSAM's smoother re-eliminates before marginalising
            return TimestampedLagSmoother(self.config.window, persistent, params)
        return ChainSmoother(self.config.window, params)

    def _start(
        self,
        frames: list[_PendingFrame],
        T0: NDArray[np.float64],
        cov0: NDArray[np.float64],
        *,
        axis_prior_allowed: bool,
    ) -> None:
        """A fresh smoother whose first frame carries a prior ``(T0, cov0)``; then ``frames`` added."""
        graph, values, frame_keys = gtsam.NonlinearFactorGraph(), gtsam.Values(), []
        self._step += 1
        key = pose_key(self._step)
        values.insert(key, gtsam.Pose3(T0))
        frame_keys.append([key])
        graph.add(pose_prior(key, T0, cov0))
        # the optical-axis prior enters once per stream: its total weight must not grow with the frames
        if axis_prior_allowed and not self._axis_prior_used and self._g.axis_sigma_rad > 0:
            graph.add(axis_prior(key, self.spec.scope_axis_ecm, self._g.axis_sigma_rad))
            self._axis_prior_used = True
        if self._g.motion.has_velocity:
            vkey = velocity_key(self._step)
            values.insert(vkey, np.asarray(self._V if self._V is not None else np.zeros(6), dtype=np.float64))
            frame_keys[-1].append(vkey)
            graph.add(velocity_prior(vkey, self._g.motion.velocity_sigmas))
        if self._g.estimate_offset:  # what the stream has shown of the offset so far (the prior at the start)
            values.insert(OFFSET_KEY, np.array([self._offset[0]]))
            graph.add(offset_prior(OFFSET_KEY, self._offset[1], self._offset[0]))
        self._frames_in_window.clear()
        self._frames_in_window.append((self._step, frames[0].index))
        self._frame_factors(graph, values, frames[0], key, T0)
        for frame in frames[1:]:
            self._step_factors(graph, values, frame_keys, frame, T0)
        if self._smoother is not None:
            self._reeliminations += getattr(self._smoother, "forced_reeliminations", 0)
        self._smoother = self._new_smoother()
        try:
            self._smoother.update(graph, values, frame_keys)
            self._read_state()
        except Exception as exc:  # a failed start leaves no smoother; the next frame retries
            self._fail(exc)
            self._smoother = None

    def _step_factors(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        frame_keys: list[list[int]],
        frame: _PendingFrame,
        T: NDArray,
        at_T: Residuals | None = None,
    ) -> None:
        """The frame's variables at ``T``, its motion factors and its detections' factor (``at_T``: their
        residuals at ``T``, when already computed)."""
        self._step += 1
        key = pose_key(self._step)
        pose = gtsam.Pose3(T)
        values.insert(key, pose)
        frame_keys.append([key])
        linearization = None
        if self._g.motion.has_velocity:
            vkey = velocity_key(self._step)
            values.insert(vkey, np.asarray(self._V, dtype=np.float64))
            frame_keys[-1].append(vkey)
            # the drift prior enters as a linear factor at (last estimate, prediction): no Python callback
            # inside iSAM2, where every callback costs a copy of the whole Values (see the docs)
            linearization = gtsam.Values()
            linearization.insert(pose_key(self._step - 1), gtsam.Pose3(self._T))
            linearization.insert(velocity_key(self._step - 1), np.asarray(self._V, dtype=np.float64))
            linearization.insert(key, pose)
            linearization.insert(vkey, np.asarray(self._V, dtype=np.float64))
        for factor in self._g.motion.step_factors(self._step, frame.dt, self._callbacks, linearization):
            graph.add(factor)
        self._frames_in_window.append((self._step, frame.index))
        while len(self._frames_in_window) > self.config.window:
            self._frames_in_window.popleft()
        self._frame_factors(graph, values, frame, key, T, at_T)

    def _frame_factors(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        frame: _PendingFrame,
        key: int,
        T: NDArray[np.float64],
        at_T: Residuals | None = None,
    ) -> None:
        """The frame's reprojection factors, linearised at its initial value ``T`` (in ``values``).

        iSAM2 would linearise them there too, and relinearises a pose only when its estimate moves more
        than ``relinearize`` (0.1 rad or m by default) from it, which a frame's pose does not within the
        window; one linear factor per frame keeps Python out of iSAM2's update. They stay nonlinear (one
        per detection) below that threshold (:data:`_LINEARISE_FROM`), with the time offset, whose
        variable is shared by all frames and moves, and for the batch smoother, whose
        Levenberg-Marquardt relinearises them on every iteration.
        """
        if not self._linear_reprojection:
            offset_key = OFFSET_KEY if self._g.estimate_offset else None
            for factor in reprojection_factors(
                self._g, self._lean, key, frame.points_ecm, frame.pixels, frame.confidence, self._callbacks,
                offset_key, frame.velocities_ecm,
            ):  # fmt: skip
                graph.add(factor)
            return
        if not len(frame.points_ecm):
            return
        at = at_T if at_T is not None else self._residuals(frame, T)
        rows = weighted_rows(at)
        invalid = np.isnan(at.distance)
        if invalid.any():  # counted as the nonlinear factor's callback counts them
            in_front = frame.points_ecm[invalid] @ T[2, :3] + T[2, 3] > 1e-6
            self._callbacks.non_finite += int(in_front.sum())
            self._callbacks.behind_camera += int((~in_front).sum())
        if rows is not None:
            graph.add(linearised_factor(key, rows[0], rows[1], values))

    def _residuals(self, frame: _PendingFrame, T: NDArray[np.float64]) -> Residuals | None:
        """The frame's detections' residuals and Jacobians at ``T`` (its points at the video's time under the
        offset estimate), weighted by the factors' kernel; None without detections."""
        if not len(frame.points_ecm):
            return None
        return residuals(
            T, self._at_offset(frame.points_ecm, frame.velocities_ecm), frame.pixels, frame.sigmas, self._lean,
            with_jacobian=True, robust=self._g.robust, robust_k=self._g.robust_k,
        )  # fmt: skip

    def _add(
        self, frame: _PendingFrame, predicted: NDArray[np.float64], dt: float, at_predicted: Residuals | None
    ) -> None:
        """Add a frame to the running smoother; on a GTSAM error rebuild from the last good state."""
        if self._smoother is None:
            self._rebuild([frame], predicted, dt)
            return
        graph, values, frame_keys = gtsam.NonlinearFactorGraph(), gtsam.Values(), []
        step_before = self._step
        window_before = list(self._frames_in_window)
        self._step_factors(graph, values, frame_keys, frame, predicted, at_predicted)
        try:
            self._smoother.update(graph, values, frame_keys)
            self._read_state()
        except Exception as exc:
            self._fail(exc)
            self._step = step_before
            self._frames_in_window = deque(window_before)
            self._rebuild([frame], predicted, dt)

    def _rebuild(self, frames: list[_PendingFrame], predicted: NDArray[np.float64], dt: float) -> None:
        """A new smoother from the last good state, its covariance grown by the process noise."""
        self._stats["rebuilds"] += 1
        _, Q = self._g.motion.state_transition(dt)
        cov = 2.0 * (self._cov + Q[:6, :6])  # inflated: the last state's correlations are lost
        logger.info("rebuilding the fixed-lag smoother at frame %d", frames[0].index)
        self._start(frames, predicted, 0.5 * (cov + cov.T), axis_prior_allowed=False)

    def _fail(self, exc: Exception) -> None:
        self._stats["update_errors"] += 1
        if "Indeterminate" in str(exc) and not self._use_qr:  # ill-conditioned for Cholesky: QR from now on
            self._use_qr = True
            self._stats["switched_to_qr"] = True
        lines = [line for line in str(exc).splitlines() if line.strip()]
        self._stats["last_error"] = f"{type(exc).__name__}: {lines[0] if lines else ''}"[:200]
        logger.warning("fixed-lag smoother update failed (%s); rebuilding", self._stats["last_error"])

    # ------------------------------------------------------------------ reading the state
    def _read_state(self) -> None:
        key = pose_key(self._step)
        T = self._smoother.pose(key)
        V = self._smoother.vector(velocity_key(self._step)) if self._g.motion.has_velocity else None
        cov = self._covariance(key)
        if not (np.isfinite(T).all() and (V is None or np.isfinite(V).all())):
            self._stats["non_finite_estimates"] += 1
            raise FloatingPointError("non-finite estimate")
        self._T, self._V = T, V
        if cov is not None:
            self._cov = cov
        if self._g.estimate_offset:
            delta = float(self._smoother.vector(OFFSET_KEY)[0])
            var = self._offset_variance()
            self._offset = (delta, math.sqrt(var) if var is not None else self._offset[1])

    def _covariance(self, key: int) -> NDArray[np.float64] | None:
        try:
            cov = self._smoother.marginal_covariance(key)
        except Exception:
            cov = None
        if cov is None or cov.shape != (6, 6) or not np.isfinite(cov).all():
            self._stats["covariance_fallbacks"] += 1
            return None
        return 0.5 * (cov + cov.T)

    def _at_offset(self, points: NDArray[np.float64], velocities: NDArray[np.float64] | None) -> NDArray[np.float64]:
        """Points ``(K, 3)`` m where the kinematics put them at the video's time under the time offset's
        estimate, ``p + delta v`` as the reprojection factors model them (``velocities (K, 3)`` m/s); the
        points as they are without ``time_offset``.

        For all that scores detections against a pose outside the factors: the innovation gate, the change
        detector's innovations and fits, the arm correction's filter. At the kinematics' own time a lag of
        two frames or more put tips moving at tens of mm/s centimetres from their detections: on the
        synthetic rig (1000 frames, seeds 0-2) lags of 66-150 ms set off 5-17 declared changes a recording
        (0 at 40 ms), and the reference error from frame 300 was 13-56 px against 0.6-0.9 px.
        """
        if not self._g.estimate_offset or velocities is None:
            return points
        return points + self._offset[0] * velocities

    def _offset_variance(self) -> float | None:
        try:
            return float(self._smoother.marginal_covariance(OFFSET_KEY)[0, 0])
        except Exception:
            return None

    def _output(self, predicted: NDArray[np.float64], static_predicted: NDArray[np.float64] | None) -> FrameEstimate:
        if static_predicted is not None and not self._choice.drift:
            return self._static_output(static_predicted)
        smoothed = smoothed_index = None
        if self._smoother is not None and len(self._frames_in_window) >= self.config.window:
            step, index = self._frames_in_window[0]
            try:
                smoothed = self._smoother.pose(pose_key(step))
                smoothed_index = index
            except Exception:
                smoothed = None
            if smoothed is not None and not np.isfinite(smoothed).all():
                smoothed = smoothed_index = None
        covariance = self._arm_covariance(self._T)
        covariance = self._with_arm_errors(self._cov.copy() if covariance is None else covariance, self._arm_response)
        return FrameEstimate(self._T.copy(), np.array(predicted), covariance, smoothed, smoothed_index)

    def _static_output(self, static_predicted: NDArray[np.float64]) -> FrameEstimate:
        """The static estimate; its smoothed estimate of the frame leaving the window is the same pose.

        Its covariance is the drift model's posterior second moment about it, ``P + delta delta^T`` with
        ``delta = Log(T^-1 T_static)``: the static filter's own covariance shrinks as ``1 / frames``
        and is right only if nothing drifts, which the choice has not shown (on a random-walk truth
        that is the window's own model it covered the truth 78 % of the time, this 95 %). With the arm
        correction it is its filter's about the static pose (:meth:`_arm_covariance`).
        """
        self._stats["frames_static_output"] += 1
        T = self._static.T_cam_ecm.copy()
        smoothed = smoothed_index = None
        if len(self._frames_in_window) >= self.config.window:
            smoothed, smoothed_index = T.copy(), self._frames_in_window[0][1]
        covariance = self._arm_covariance(T)  # with the arm correction: its filter's, about the static pose
        covariance = _second_moment(self._cov, self._T, T) if covariance is None else covariance
        covariance = self._with_arm_errors(covariance, self._static_arm_response)
        return FrameEstimate(T, np.array(static_predicted), covariance, smoothed, smoothed_index)

    # ------------------------------------------------------------------ per-frame data handling
    def _velocities(self, points: NDArray[np.float64], dt: float) -> NDArray[np.float64] | None:
        """Backward-difference velocities of the keypoints' ECM points ``(K, 3)`` m/s: for the time offset,
        and for the tests of the arms' disagreement (their lag) until the window starts and while its later
        tests run; else None."""
        testing = self._retest is not None or self._stats["init_frame"] is None
        if not (self._g.estimate_offset or testing):
            return None
        velocities = backward_velocities(points, self._prev_points, dt)
        self._prev_points = points.copy()
        return velocities

    def _gate(
        self,
        use: NDArray[np.bool_],
        points: NDArray[np.float64],
        pixels: NDArray[np.float64],
        confidence: NDArray[np.float64],
        predicted: NDArray[np.float64],
        dt: float,
    ) -> NDArray[np.bool_]:
        """Drop detections whose innovation exceeds ``gate_sigmas`` (Mahalanobis, predicted covariance)."""
        if self.config.gate_sigmas <= 0 or not use.any():
            return use
        _, Q = self._g.motion.state_transition(dt)
        P = self._cov + Q[:6, :6]
        index = np.flatnonzero(use)
        sigmas = detection_sigmas(self._g, confidence[index])
        at = residuals(predicted, points[index], pixels[index], sigmas, self._lean, with_jacobian=True)
        # whitened innovation covariance J P J^T + I: d^2 = r^T S^-1 r as with pixel units
        S = at.jacobian @ P @ np.swapaxes(at.jacobian, 1, 2) + np.eye(2)
        d2 = np.einsum("ki,ki->k", at.whitened, np.linalg.solve(S, at.whitened[..., None])[..., 0])
        d2 = np.where(np.isfinite(at.distance), d2, np.nan)  # a projection that failed is dropped
        in_front = points[index] @ predicted[2, :3] + predicted[2, 3] > 1e-6  # points behind are kept
        out = use.copy()
        out[index[in_front & ~(d2 <= self.config.gate_sigmas**2)]] = False
        gated = int(use.sum() - out.sum())
        if gated and not out.any():
            self._all_gated_run += 1
            if self._all_gated_run > _GATE_PATIENCE:  # persistent disagreement: let the data speak again
                self._all_gated_run = 0
                self._stats["gate_resets"] += 1
                return use
        elif out.any():
            self._all_gated_run = 0
        self._counts.gated += gated
        return out

    def _count_blackout(self, used: int) -> None:
        if used:
            self._blackout = 0
            return
        self._counts.frames_without_detections += 1
        self._blackout += 1
        self._stats["longest_blackout"] = max(self._stats["longest_blackout"], self._blackout)


def _second_moment(
    covariance: NDArray[np.float64], T_a: NDArray[np.float64], T_b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """A tangent ``covariance (6, 6)`` plus ``delta delta^T``, ``delta = Log(T_a^-1 T_b)`` (``[omega, v]``): the
    second moment of a posterior about a pose ``delta`` from its mean."""
    delta = gtsam.Pose3.Logmap(gtsam.Pose3(T_a).between(gtsam.Pose3(T_b)))
    return covariance + np.outer(delta, delta)


def _frame_detections(frame: _PendingFrame) -> ArmDetections:
    """The frame's used detections (uncorrected points, with their velocities if computed), each with its arm."""
    return ArmDetections(frame.points_ecm, frame.arm, frame.pixels, frame.sigmas, frame.velocities_ecm)


def _arm_detections(frames: list[_PendingFrame]) -> ArmDetections:
    """The frames' detections as one set, each with its arm."""
    return ArmDetections.concatenate([_frame_detections(f) for f in frames])


def _without_detections(frame: _PendingFrame) -> _PendingFrame:
    """The frame with its detections removed (already summarised in a prior)."""
    return replace(
        frame,
        points_ecm=frame.points_ecm[:0],
        pixels=frame.pixels[:0],
        confidence=frame.confidence[:0],
        sigmas=frame.sigmas[:0],
        velocities_ecm=None if frame.velocities_ecm is None else frame.velocities_ecm[:0],
        arm=frame.arm[:0],
    )


def _warn_if_not_assumed_rate(dt: float) -> None:
    """Warn of a stream without ``rate_hz`` whose first frame interval ``dt`` (s) is more than 20 % off
    :data:`_ASSUMED_RATE_HZ`'s: the window counts its horizons in frames at that rate, where ``solve`` takes
    the recording's."""
    if abs(dt * _ASSUMED_RATE_HZ - 1.0) > 0.2:
        logger.warning(
            "gtsam-window: the stream's first frames are %.3g ms apart (%.3g fps) but its StreamSpec has no "
            "rate_hz, so the window counts what it sets in seconds (the static alternative's horizon) at %g fps; "
            "give StreamSpec(rate_hz=...) the stream's rate (StreamSpec.from_recording does)",
            1e3 * dt, 1.0 / dt, _ASSUMED_RATE_HZ,
        )  # fmt: skip


def _frame_arrays(
    frame: Frame, keypoint_names: tuple[str, ...]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The frame's points ``(K, 3)``, pixels ``(K, 2)`` and confidences ``(K,)``, checked against the session's
    ``K`` keypoints before anything is changed; NaN stays (a miss or a glitch, dropped and counted), a
    confidence outside [0, 1], another keypoint order or a time or index that is not a number raises."""
    if not isinstance(frame, Frame):
        raise ValidationError(
            f"update takes a handeye_opt.Frame, not {type(frame).__name__}: iterate Recording.frames(), or build "
            "each video frame's with spec.frame(index, time, T_ecm_psm, pixels, confidence)"
        )
    if not isinstance(frame.index, (int, np.integer)) or isinstance(frame.index, bool):
        raise ValidationError(f"frame index {frame.index!r}: expected the video frame's number (an int)")
    if not isinstance(frame.time, (int, float, np.integer, np.floating)) or isinstance(frame.time, bool):
        raise ValidationError(f"frame {frame.index}: time {frame.time!r}, expected seconds (a float)")
    if tuple(frame.keypoint_names) != keypoint_names:
        raise ValidationError(
            f"frame {frame.index}: keypoints {tuple(frame.keypoint_names)}, but the session was opened for "
            f"{keypoint_names}: every frame carries the stream spec's keypoints, in that order (NaN for a miss)"
        )
    k = len(keypoint_names)
    arrays = []
    for name, value, width in (
        ("points_ecm", frame.points_ecm, 3),
        ("pixels", frame.pixels, 2),
        ("confidence", frame.confidence, 1),
    ):
        try:  # complex values would lose their imaginary part with only numpy's warning
            array = None if np.iscomplexobj(value) else np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            array = None
        expected = (k, width) if width > 1 else (k,)
        if array is None or array.shape != expected:
            shape = "not real numbers" if array is None or value is None else f"shape {array.shape}"
            raise ValidationError(
                f"frame {frame.index}: {name} {shape}, expected {expected}: the session was opened for {k} "
                f"keypoints ({', '.join(keypoint_names)}), and every frame carries them in that order (NaN for a miss)"
            )
        arrays.append(array)
    points, pixels, confidence = arrays
    outside = (confidence < 0.0) | (confidence > 1.0)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise ValidationError(
            f"frame {frame.index}: confidence {float(confidence[i])!r} of {keypoint_names[i]} is outside [0, 1]; "
            "normalise the detector's scores (NaN marks an unknown confidence)"
        )
    return points, pixels, confidence
