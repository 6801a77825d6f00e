"""The window's per-arm kinematic correction: the arms' relative shift, filtered beside the smoother.

Each arm's kinematics err on their own (cable stretch, joint offsets, deflection), mostly rigidly over
a recording, and a single hand-eye explains the resulting change in the instruments' apparent
separation by moving the camera along its axis: the 3-D tips come out millimetres too near or too far
(``docs/methods/gtsam.md``). ``gtsam-batch`` estimates a constant shift per arm as graph variables;
in the fixed-lag smoother such persistent variables cost 3-5x the per-frame time. Here the shifts are
estimated recursively instead, jointly with a random-walk hand-eye, and the window applies them as fixed
shifts of each new frame's kinematic points.

Only the arms' differences are estimated (zero-sum contrasts of the shifts): a shift common to all arms
is a translation of the hand-eye, and is left to it and to its covariance, at the shifts' prior
(:func:`common_shift_covariance`). With one arm there is nothing to estimate.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import gtsam
import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2
from threadpoolctl import ThreadpoolController

from ..geometry import rotation_error
from .factors import LeanCamera
from .prequential import Residuals, residuals, weighted_rows
from .selection import robust_loss
from .spd import solve_spd, whiten

_MAX_HALVINGS = 10
"""A joint-fit step is halved at most this many times (to 1/1024) in search of a lower cost."""

_POSE_DIAGONAL = (np.arange(6), np.arange(6))
"""Index of the pose block's diagonal in the filter's covariance, where the random walk adds."""


@dataclass(frozen=True)
class ArmCorrectionConfig:
    """``sigma_m``: zero-mean prior sigma of each arm's shift (m), as ``gtsam-batch``'s (the arms'
    difference then has sigma ``sqrt(2) sigma_m``); ``q_rot`` (rad/sqrt(s)), ``q_trans`` (m/sqrt(s)): the
    random walk of the hand-eye the filter estimates beside the shifts."""

    sigma_m: float
    q_rot: float
    q_trans: float


@dataclass(frozen=True)
class ArmDetections:
    """Used detections for the arm correction: their uncorrected kinematic points ``(K, 3)`` m in the ECM
    frame, each one's arm ``(K,)`` (index into the filter's arms), pixels ``(K, 2)`` and sigmas ``(K,)`` px;
    for the tests of the arms' disagreement the points' velocities ``(K, 3)`` m/s in the ECM frame, through
    which a lag of the video behind the kinematics acts (None: not known, no lag allowed for)."""

    points_ecm: NDArray[np.float64]
    arm: NDArray[np.intp]
    pixels: NDArray[np.float64]
    sigmas: NDArray[np.float64]
    velocities_ecm: NDArray[np.float64] | None = None

    @classmethod
    def concatenate(cls, parts: list[ArmDetections]) -> ArmDetections:
        """Several frames' detections as one set (velocities only if every part has them)."""

        def joined(name: str) -> NDArray[np.float64] | None:
            values = [getattr(part, name) for part in parts]
            return None if any(value is None for value in values) else np.concatenate(values)

        return cls(*(joined(f.name) for f in fields(cls)))

    def take(self, indices: NDArray[np.intp]) -> ArmDetections:
        """The detections at ``indices``."""
        return ArmDetections(*(None if (v := getattr(self, f.name)) is None else v[indices] for f in fields(self)))


@dataclass(frozen=True)
class JointFit:
    """A joint fit of the hand-eye ``T_cam_ecm (4, 4)`` and the arms' shifts (``contrasts (3 (A - 1),)``,
    ``shifts (A, 3)`` m in the ECM frame) to several frames' detections, and its posterior ``covariance``
    ``(6 + 3 (A - 1), 6 + 3 (A - 1))`` (pose tangent first)."""

    T_cam_ecm: NDArray[np.float64]
    contrasts: NDArray[np.float64]
    shifts: NDArray[np.float64]
    covariance: NDArray[np.float64]

    @property
    def pose_covariance(self) -> NDArray[np.float64]:
        """Marginal tangent covariance ``(6, 6)`` of the pose."""
        return self.covariance[:6, :6]

    @property
    def degrees_of_freedom(self) -> int:
        """Number of contrasts fitted, ``3 (A - 1)``: :attr:`disagreement_chi2`'s degrees of freedom."""
        return len(self.contrasts)

    @property
    def disagreement_chi2(self) -> float:
        """How far beyond chance the arms are apart: the contrasts' squared Mahalanobis distance from zero
        in their posterior covariance, chi-square with ``3 (A - 1)`` degrees of freedom (or less, under the
        prior) where the arms agree and the hand-eye stood still over the detections; NaN if it fails."""
        try:
            return float(self.contrasts @ np.linalg.solve(self.covariance[6:, 6:], self.contrasts))
        except np.linalg.LinAlgError:
            return math.nan


@dataclass(frozen=True)
class TolerantFit:
    """A joint fit of the hand-eye and the arms' shifts to several frames' detections with the test's
    nuisances allowed for (:meth:`ArmCorrectionFilter.tolerant_fit`): ``fit``, the pose and shifts (at the
    detections' mean time ``mean_time_s`` with a drift, else NaN), its covariance the marginal of pose and
    contrasts (the nuisances integrated out); ``residual_scale``, the robust scale of its whitened
    residuals (1 where the detections' sigmas are right; NaN where they are too few to tell); ``chi2``, the
    test's statistic, :attr:`JointFit.disagreement_chi2` of the same fit with the sigmas scaled by
    ``residual_scale`` (at the sigmas where it is NaN)."""

    fit: JointFit
    mean_time_s: float
    residual_scale: float
    chi2: float

    def residual_px(self, sigma_px: float) -> float | None:
        """The residual scale in px at confidence 1, for detections of ``sigma_px`` there, as the diagnostics
        report it (to 0.01 px); None where it was not measured."""
        return round(self.residual_scale * sigma_px, 2) if math.isfinite(self.residual_scale) else None


def millimetres_by_psm(vectors_m: dict[str, NDArray[np.float64]]) -> dict[str, list[float]]:
    """Per-arm 3-vectors (m) as the diagnostics report them, ``{psm: [x, y, z]}`` in mm to the micrometre."""
    return {psm: np.round(1e3 * np.asarray(v), 3).tolist() for psm, v in vectors_m.items()}


DISAGREEMENT_WARNED_MM = 10.0
"""Uncorrected arms whose kinematics disagree by more than this (mm) at the start turn the correction on
(``psm_correction_auto``) or are warned of, even where the start's few detections leave that within
chance (measured at the window's start 1.0-8.4 mm on the presets, seeds 0-9; 10.7-25.8 mm with
setup-joint errors of 15 mm per arm)."""


DISAGREEMENT_FALSE_ALARM = 1e-3
"""Arms whose start's test puts them apart beyond this chance for kinematics that agree turn the
automatic correction on, however few mm apart: :attr:`TolerantFit.chi2` (on the residuals' own scale),
lag-tolerant in the window's start, drift- and lag-tolerant in the batch and the window's later tests;
the threshold for two arms is chi-square 16.3 on 3 degrees of freedom."""

DRIFT_SIGMA = 1e-2
"""The drift-tolerant tests' zero-mean prior on the hand-eye's velocity over its sample (the batch's and the
window's second; rad/s, m/s per axis): weak, ten times the smooth model's prior on the initial drift rate,
so the data decide it."""


LAG_SIGMA_S = 0.033
"""The tests' zero-mean prior on a constant lag of the video behind the kinematics over their sample (s),
acting through the kinematic points' velocities as ``time_offset``'s: a frame at 30 fps. Where the sample
determines the lag (a 40 ms one over 300 frames of the synthetic rig) it barely matters; on a short
start buffer, where the arms' mean velocities let a lag pass for arms apart, it keeps the test's power
(glove-suturing with 5 mm setup-joint errors, seed 5, 44 frames: chi-square 18.3, 15.9 under 100 ms,
23.9 without the lag)."""


MAD_TO_SIGMA = 1.4826
"""A normal sample's standard deviation over its median absolute deviation."""

MIN_SCALE_DEGREES_OF_FREEDOM = 60
"""A test's fit measures its residuals' scale from at least this many rows beyond its parameters, else
keeps the sigmas (scale NaN). The scale of a fewer rows' fit is low even with the degrees of freedom
allowed for (against the same recording's 300 frames, 20 seeds of the synthetic rig: 0.88 +- 0.04 on 20
detections, 40 rows, 24 beyond a drift- and lag-tolerant fit's 16 parameters; 0.95 +- 0.03 on 40), and
would inflate the statistic; the window's start buffers on the synthetic rig have 12-60 detections."""

MIN_TEST_SIGMA_PX = 0.5
"""The tests scale their detections' sigmas to the residuals' own scale (:attr:`TolerantFit.residual_scale`),
to no less than this (px): on noiseless detections a rounding error would be beyond chance."""


TOLERANT_ITERATIONS = 5
"""Gauss-Newton steps of a test's fit with its nuisances, from the constant pose's joint fit."""


DISAGREEMENT_DETECTIONS = 120
"""The start's test of the arms' disagreement fits about this many detections (every k-th frame's), as does
each segment of the later tests': a few ms a segment, where all of a few hundred frames' cost 20 ms."""

DISAGREEMENT_FRAMES = 300
"""``gtsam-batch`` tests its recording in runs of this many frames with detections (:func:`recording_samples`),
the window each run of this many after its start (since its start, its last test, or its last declared
change); the window's start tests its start buffer (at most 300 frames)."""

DISAGREEMENT_RUNS = 10
"""``gtsam-batch``'s test fits at most this many runs of :data:`DISAGREEMENT_FRAMES` frames, spread evenly
over a longer recording: ten runs' worth of power, where each run adds 12 parameters to a dense fit
(3000 frames: 0.1 s more than the first run's alone). The window tests at most this many runs after its
start's test, each at :data:`DISAGREEMENT_FALSE_ALARM`: a session's false alarm is at most ~1.1 %."""

DISAGREEMENT_ARM_FRAMES = 30
"""The window tests a run of frames only where two arms each have detections in at least this many of them
(a tenth of a run): a run of one arm's detections read chi-square 0.0, and psm2 unseen for 3000 frames
used up every test before it came into view, its arm 3.7 mm off tested at the tenth."""

DISAGREEMENT_MIN_FRAMES = 100
"""A change of the hand-eye declared before the window's next test has the frames before it tested (in
the segments since the last test) when at least this many have detections (arms whose kinematics disagree
set off changes every ~200 frames, so the test would otherwise wait for 300 frames without one); the
batch's last run is a segment of its own with at least this many."""


def start_sample(frame: NDArray[np.intp], detections: int = DISAGREEMENT_DETECTIONS) -> NDArray[np.intp]:
    """Indices of the detections, given each one's frame index ``(K,)``, that the start's test of the arms'
    disagreement fits: those of every k-th of the first :data:`DISAGREEMENT_FRAMES` frames with
    detections, about ``detections`` of them."""
    frames = np.unique(frame)[:DISAGREEMENT_FRAMES]  # sorted
    if not len(frames):
        return np.zeros(0, dtype=np.intp)
    early = np.flatnonzero(frame <= frames[-1])
    return early[_every_kth_frame(frame[early], detections)]


def _every_kth_frame(frame: NDArray[np.intp], detections: int) -> NDArray[np.bool_]:
    """Which of the detections, given each one's frame index ``(K,)``, are of every k-th of their frames,
    about ``detections`` of them (a frame's detections are taken together)."""
    frames = np.unique(frame)
    stride = max(1, math.ceil(len(frame) / detections))
    return np.searchsorted(frames, frame) % stride == 0


def recording_samples(frame: NDArray[np.intp], detections: int = DISAGREEMENT_DETECTIONS) -> list[NDArray[np.intp]]:
    """Indices of the detections, given each one's frame index ``(K,)``, that ``gtsam-batch``'s test of the
    arms' disagreement fits, by segment: the frames with detections in runs of :data:`DISAGREEMENT_FRAMES`
    (a last run of fewer than :data:`DISAGREEMENT_MIN_FRAMES` joins the one before), at most
    :data:`DISAGREEMENT_RUNS` of them spread evenly over the recording, each run's every k-th frame, about
    ``detections``. A recording's test of its segments (:meth:`ArmCorrectionFilter.segmented_test`) grows
    in power with its length, as the window's tests do run by run."""
    frames = np.unique(frame)  # sorted
    if not len(frames):
        return []
    runs = max(1, len(frames) // DISAGREEMENT_FRAMES + (len(frames) % DISAGREEMENT_FRAMES >= DISAGREEMENT_MIN_FRAMES))
    run_of_frame = np.minimum(np.arange(len(frames)) // DISAGREEMENT_FRAMES, runs - 1)
    run = run_of_frame[np.searchsorted(frames, frame)]
    kept = np.unique(np.round(np.linspace(0, runs - 1, min(runs, DISAGREEMENT_RUNS))).astype(np.intp))
    members = [np.flatnonzero(run == r) for r in kept]
    return [indices[_every_kth_frame(frame[indices], detections)] for indices in members]


def disagreement_calls_for_correction(difference_mm: float, chi2_value: float, degrees_of_freedom: int) -> bool:
    """Whether arms ``difference_mm`` apart in a test's joint fit turn the automatic correction on: more than
    :data:`DISAGREEMENT_WARNED_MM` apart, or the test's ``chi2_value`` beyond :data:`DISAGREEMENT_FALSE_ALARM`
    for arms that agree (NaN, a test that could not be evaluated, is not)."""
    beyond_chance = chi2_value > float(chi2.isf(DISAGREEMENT_FALSE_ALARM, degrees_of_freedom))
    return difference_mm > DISAGREEMENT_WARNED_MM or beyond_chance


@dataclass(frozen=True)
class SampleSegment:
    """The detections of a test's sample between two declared changes of the hand-eye, their times ``(K,)`` s
    (None: the fit has no drift term), and the pose ``(4, 4)`` its joint fit starts from
    (:meth:`ArmCorrectionFilter.segmented_test`)."""

    T_start: NDArray[np.float64]
    detections: ArmDetections
    times_s: NDArray[np.float64] | None


class StartSample:
    """A stream's detections over a run of :data:`DISAGREEMENT_FRAMES` frames with detections (uncorrected
    kinematic points), for the window's later tests of the arms' disagreement, each as the batch's of its
    first run (:func:`start_sample` of them, tolerant of a drift), in segments that the window closes at
    each declared change of the hand-eye (:meth:`close_segment`); :meth:`restart` begins the next run."""

    def __init__(self) -> None:
        self._parts: list[ArmDetections] = []
        self._frames: list[int] = []
        self._times: list[float] = []
        self._closed: list[tuple[int, NDArray[np.float64]]] = []  # each closed segment's frames and start pose
        self._clock_s = 0.0

    @property
    def frames(self) -> int:
        """Frames with detections held."""
        return len(self._parts)

    @property
    def full(self) -> bool:
        return self.frames >= DISAGREEMENT_FRAMES

    @property
    def arms(self) -> int:
        """Arms with detections in at least :data:`DISAGREEMENT_ARM_FRAMES` of the frames held: a test needs
        two to tell them apart."""
        if not self._parts:
            return 0
        frames_by_arm = np.bincount(np.concatenate([np.unique(part.arm) for part in self._parts]))
        return int((frames_by_arm >= DISAGREEMENT_ARM_FRAMES).sum())

    @property
    def clock_s(self) -> float:
        """Time of the last frame added (s from the stream's first)."""
        return self._clock_s

    @property
    def segments(self) -> int:
        """Segments held: those closed, and the open one if it has frames."""
        return len(self._closed) + int(self.frames > self._closed_frames)

    @property
    def _closed_frames(self) -> int:
        """Frames held in the closed segments (the first ones: the open segment's follow)."""
        return sum(count for count, _ in self._closed)

    def close_segment(self, index: int, T_cam_ecm: NDArray[np.float64]) -> None:
        """Close the open segment before frame ``index`` (the onset of a declared change of the hand-eye),
        its test's fit to start from ``T_cam_ecm (4, 4)``; the frames from ``index`` on open the next. A
        segment without frames is not kept."""
        count = self.frames_before(index) - self._closed_frames
        if count > 0:
            self._closed.append((count, np.array(T_cam_ecm, dtype=np.float64)))

    def frames_before(self, index: int) -> int:
        """Frames with detections held from before frame ``index``."""
        return sum(1 for frame in self._frames if frame < index)

    def split_at(self, index: int) -> ArmDetections | None:
        """Take out the frames from ``index`` on, those after the onset of a declared change of the hand-eye
        (one pose cannot fit them with those before: the test would read the jump as arms apart); their
        detections, None if there are none. Closed segments keep the frames left of them."""
        kept = self.frames_before(index)  # in time order
        after = self._parts[kept:]
        del self._parts[kept:], self._frames[kept:], self._times[kept:]
        closed, total = [], 0
        for count, T in self._closed:
            if total >= kept:
                break
            closed.append((min(count, kept - total), T))
            total += closed[-1][0]
        self._closed = closed
        return ArmDetections.concatenate(after) if after else None

    def restart(self) -> None:
        """Drop every frame and segment held (a new sample after a declared change), keeping the clock."""
        self.split_at(-1)

    def add(self, index: int, dt: float, detections: ArmDetections) -> None:
        """Frame ``index``'s used detections, ``dt`` s after the last frame (a frame without any, or once
        full, only advances the clock)."""
        self._clock_s += dt
        if len(detections.sigmas) and not self.full:
            self._parts.append(detections)
            self._frames.append(index)
            self._times.append(self._clock_s)

    def sample(self, T_open: NDArray[np.float64]) -> list[SampleSegment]:
        """The test's sample (:func:`start_sample`), about :data:`DISAGREEMENT_DETECTIONS` detections for each
        segment, by segment; the open segment's fit starts from ``T_open (4, 4)``."""
        counts = [len(part.sigmas) for part in self._parts]
        closed = [count for count, _ in self._closed]
        segment_of_frame = np.repeat(np.arange(len(closed) + 1), [*closed, self.frames - self._closed_frames])
        starts = [T for _, T in self._closed] + [np.array(T_open, dtype=np.float64)]
        chosen = start_sample(np.repeat(self._frames, counts), DISAGREEMENT_DETECTIONS * self.segments)
        detections = ArmDetections.concatenate(self._parts).take(chosen)
        times_s = np.repeat(self._times, counts)[chosen]
        segment = np.repeat(segment_of_frame, counts)[chosen]
        return [
            SampleSegment(starts[s], detections.take(np.flatnonzero(segment == s)), times_s[segment == s])
            for s in range(len(starts))
            if (segment == s).any()
        ]


def largest_difference_mm(shifts_m: NDArray[np.float64]) -> float:
    """The largest distance between two arms' shifts ``(A, 3)`` m, in mm: how far apart their kinematics are."""
    differences = shifts_m[:, None, :] - shifts_m[None, :, :]
    return round(1e3 * float(np.linalg.norm(differences, axis=2).max()), 3)


def setup_joint_advice(arms: int) -> str:
    """The last fix in the list of a start that failed: the arm correction, for poses through the setup
    joints; empty with one arm, whose shift is a translation of the hand-eye (nothing to correct)."""
    if arms < 2:
        return ""
    return (
        ", or, for arms whose kinematics disagree by centimetres (poses through the setup joints), "
        "psm_correction_mm (e.g. 2)"
    )


def disagreement_warning(method: str, difference_mm: float) -> str | None:
    """The warning for uncorrected arms ``difference_mm`` apart, or None within :data:`DISAGREEMENT_WARNED_MM`."""
    if not difference_mm > DISAGREEMENT_WARNED_MM:
        return None
    return (
        f"{method}: at the start the arms' kinematics disagree by {difference_mm:.0f} mm (the largest "
        "difference of two arms' shifts in a joint fit); one hand-eye cannot serve them, and the 3-D tips and "
        "the hand-eye will be centimetres off: set psm_correction_mm (e.g. 2) to estimate the shifts"
    )


def offset_disagreement_warning(
    method: str, difference_mm: float, chi2_value: float, degrees_of_freedom: int
) -> str | None:
    """With ``time_offset=true``, where the correction does not turn itself on: the warning for arms that the
    start's test puts apart (:func:`disagreement_calls_for_correction`), or None. Without it the arms went
    unsaid: the batch read chi-square 396 for an arm 3.7 mm off on the synthetic rig, and ended 27.1 px off
    against 24.7 px with the automatic correction."""
    if not disagreement_calls_for_correction(difference_mm, chi2_value, degrees_of_freedom):
        return None
    return (
        f"{method}: the start's test puts the arms' kinematics {difference_mm:.1f} mm apart, beyond chance "
        f"(chi-square {chi2_value:.0f}); with time_offset=true the arm correction does not turn itself on: set "
        "psm_correction_mm (e.g. 2) if the arms' kinematics err; a video lagging them by more than about two "
        "frames reads as arms apart too"
    )


def log_auto_correction(
    logger: logging.Logger, method: str, difference_mm: float, sigma_m: float, when: str = "at the start"
) -> None:
    """Say that the correction turned itself on (prior ``sigma_m`` m per arm) for arms ``difference_mm`` apart
    (``psm_correction_auto``) as tested ``when``: a warning beyond :data:`DISAGREEMENT_WARNED_MM`, where one
    hand-eye would be centimetres off, else information (the kinematics of real arms never agree exactly)."""
    level = logging.WARNING if difference_mm > DISAGREEMENT_WARNED_MM else logging.INFO
    logger.log(
        level,
        f"{method}: {when} the arms' kinematics disagree by {difference_mm:.1f} mm; the arm correction is "
        f"on ({1e3 * sigma_m:.0f} mm per arm; psm_correction_mm sets another, psm_correction_auto=false keeps it off)",
    )


def common_shift_covariance(sigma_m: float, arms: int) -> NDArray[np.float64]:
    """The hand-eye's tangent covariance ``(6, 6)`` from the shift common to ``arms`` arms whose shifts have
    prior sigma ``sigma_m`` (m) per axis: ``sigma_m^2 / arms`` on the translation's diagonal.

    The correction estimates the arms' zero-sum contrasts only. Their mean shift ``c`` moves every kinematic
    point alike, which is the hand-eye's translation ``T_cam_ecm Exp([0, c])``; no detection tells the two
    apart, so the estimate carries ``c`` at its prior (``docs/methods/gtsam.md``, *Coverage*).
    """
    covariance = np.zeros((6, 6))
    covariance[3:, 3:] = np.eye(3) * sigma_m**2 / arms
    return covariance


SHIFT_RESIDUAL_SIGMA_M = 1e-3
"""How far the arms' kinematic errors stay from constant shifts (m, per contrast and axis, on the footing of
the correction's prior): joint offsets and the shaft's sag move with the arm's pose, backlash with its
motion, so the estimated contrasts are known no better than this however many frames the filter has seen.
On glove-suturing (seeds 0-5) the arms' half-difference was 0.03-2.8 mm off per axis, with a posterior
that claimed a fraction of that (``docs/methods/gtsam.md``, *The contrasts' floor*)."""


def contrast_floor_covariance(
    cross: NDArray[np.float64], contrasts: NDArray[np.float64], floor_m: float
) -> NDArray[np.float64]:
    """What contrasts known no better than ``floor_m`` (m, per contrast and axis) add to a pose's covariance
    ``(6, 6)``: ``K (F - P_cc)_+ K^T`` from the pose-contrast block ``cross (6, d)`` and the contrasts'
    posterior ``contrasts (d, d)``.

    ``K = P_xc P_cc^-1`` is the pose's regression on the contrasts, ``F = floor_m^2 I``, and ``(.)_+`` keeps
    the directions of ``P_cc``'s eigenbasis tighter than the floor: what contrasts off by it there move the
    pose by (a consider covariance).
    """
    variances, axes = np.linalg.eigh(contrasts)
    gap = np.maximum(floor_m**2 - variances, 0.0)
    regression = cross @ axes / np.maximum(variances, 1e-300)  # K in the eigenbasis
    return (regression * gap) @ regression.T


def zero_sum_basis(arms: int) -> NDArray[np.float64]:
    """Orthonormal ``(3 A, 3 (A - 1))`` map from contrasts to the arms' stacked shifts, which sum to zero."""
    helmert = np.linalg.svd(np.eye(arms) - 1.0 / arms)[0][:, : arms - 1]  # (A, A - 1), columns sum to 0
    return np.kron(helmert, np.eye(3))


@functools.cache
def _blas() -> ThreadpoolController:
    """The process's BLAS thread pools, found once (~1 ms; a limit on them then costs ~10 us)."""
    return ThreadpoolController()


class ArmCorrectionFilter:
    """The arms' shifts ``(A, 3)`` m in the ECM frame and a hand-eye ``T_cam_ecm``, one robust
    Gauss-Newton step a frame (an extended information filter on ``[xi (6), contrasts (3 (A - 1))]``).

    Parameters
    ----------
    arms : int
        Number of arms, at least 2.
    config : ArmCorrectionConfig
        The shifts' prior and the hand-eye's random walk.
    camera : LeanCamera
        The camera's model, as the reprojection factors'.
    robust, robust_k
        The reprojection factors' kernel (as :class:`~handeye_opt.factorgraph.graph.GraphConfig`).
    """

    def __init__(
        self, arms: int, config: ArmCorrectionConfig, camera: LeanCamera, robust: str, robust_k: float | None
    ) -> None:
        if arms < 2:
            raise ValueError(f"an arm correction needs at least 2 arms, got {arms}")
        self.config = config
        self._camera = camera
        self._robust, self._robust_k = robust, robust_k
        self._basis = zero_sum_basis(arms)
        self._arm_basis = self._basis.reshape(arms, 3, -1)  # (A, 3, 3 (A - 1)): each arm's rows
        self._size = 6 + self._basis.shape[1]
        self._contrasts = np.zeros(self._basis.shape[1])
        self.shifts = np.zeros((arms, 3))
        self.T_cam_ecm: NDArray[np.float64] | None = None
        self._covariance = np.zeros((self._size, self._size))
        self._walk_density = np.array([config.q_rot**2] * 3 + [config.q_trans**2] * 3)  # rad^2/s, m^2/s
        self.failed_updates = 0

    @property
    def started(self) -> bool:
        return self.T_cam_ecm is not None

    def start(self, T_cam_ecm: NDArray[np.float64], covariance: NDArray[np.float64]) -> None:
        """Start from the window's pose ``(4, 4)`` and tangent covariance ``(6, 6)``, the shifts at their
        prior; a later call (a restart after a change of the hand-eye) keeps the shifts it has learnt."""
        if self.T_cam_ecm is None:
            self._covariance[6:, 6:] = np.eye(self._size - 6) * self.config.sigma_m**2
        self._covariance[:6, 6:] = self._covariance[6:, :6] = 0.0
        self._covariance[:6, :6] = covariance
        self.T_cam_ecm = np.array(T_cam_ecm, dtype=np.float64)

    def joint_fit(
        self,
        T_cam_ecm: NDArray[np.float64],
        pose_covariance: NDArray[np.float64],
        detections: ArmDetections,
        *,
        T_nominal: NDArray[np.float64] | None = None,
        max_deviation_rad: float = math.pi,
        iterations: int = 10,
    ) -> JointFit | None:
        """The joint fit of the hand-eye and the shifts to the frames so far, as one constant pose: robust
        Gauss-Newton from ``T_cam_ecm`` under the priors (the pose's ``pose_covariance (6, 6)`` about
        ``T_cam_ecm``, the shifts'). A PnP on arms that disagree is biased beyond its covariance; this is
        not. The filter is untouched (:meth:`start_from_fit` starts it).

        Each step is halved until it lowers the robust cost with every point in front of the camera
        (on two tips an undamped step can leap to a pose behind which half the points vanish). None when
        the fit fails or its rotation is more than ``max_deviation_rad`` from the nominal rig ``T_nominal
        (4, 4)``'s, as for a PnP start.
        """
        prior_information = self._prior_information(pose_covariance)
        if prior_information is None:
            return None
        start = gtsam.Pose3(T_cam_ecm)

        def deviation(T: NDArray[np.float64], contrasts: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.concatenate([start.localCoordinates(gtsam.Pose3(T)), contrasts])

        def cost(T: NDArray[np.float64], contrasts: NDArray[np.float64]) -> float:
            u = self._residuals(T, self._shifts_of(contrasts), detections, with_jacobian=False).distance
            if not np.isfinite(u).all():  # a point behind the camera: not a start
                return math.inf
            d = deviation(T, contrasts)
            return float(robust_loss(u, self._robust, self._robust_k).sum() + 0.5 * d @ prior_information @ d)

        T, contrasts = np.array(T_cam_ecm, dtype=np.float64), np.zeros(self._size - 6)
        current = cost(T, contrasts)
        information = prior_information
        for _ in range(iterations):
            rows = self._rows(T, self._shifts_of(contrasts), detections)
            if rows is None or not math.isfinite(current):
                return None
            J, r, _, _ = rows
            information = prior_information + J.T @ J
            try:
                step = -np.linalg.solve(information, prior_information @ deviation(T, contrasts) + J.T @ r)
            except np.linalg.LinAlgError:
                return None
            for _halving in range(_MAX_HALVINGS):
                T_next = gtsam.Pose3(T).retract(step[:6]).matrix()
                trial = cost(T_next, contrasts + step[6:]) if np.isfinite(T_next).all() else math.inf
                if trial <= current:
                    break
                step = 0.5 * step
            else:
                break  # no descent along the step: as far as Gauss-Newton goes
            T, contrasts, current = T_next, contrasts + step[6:], trial
            if np.abs(step).max() < 1e-7:  # rad, m
                break
        if T_nominal is not None and rotation_error(T, T_nominal) > max_deviation_rad:
            return None
        try:
            covariance = np.linalg.inv(information)
        except np.linalg.LinAlgError:
            return None
        return JointFit(T, contrasts, self._shifts_of(contrasts), 0.5 * (covariance + covariance.T))

    def tolerant_fit(
        self,
        fit: JointFit,
        T_start: NDArray[np.float64],
        pose_covariance: NDArray[np.float64],
        detections: ArmDetections,
        times_s: NDArray[np.float64] | None = None,
        iterations: int = TOLERANT_ITERATIONS,
    ) -> TolerantFit | None:
        """``fit`` (a :meth:`joint_fit` from ``T_start (4, 4)`` under ``pose_covariance (6, 6)`` to
        ``detections``) with a lag of the video behind the kinematics allowed for where the detections
        carry velocities, and a drift of the hand-eye over their span where their times ``times_s (K,)`` s
        are given; its :attr:`~TolerantFit.chi2`; None if it fails. It is up to ``iterations``
        Gauss-Newton steps from ``fit`` with the nuisances added, which enter linearly (to first order).

        The lag ``delta`` moves each point by ``delta v`` (``v`` its velocity) under the zero-mean prior
        :data:`LAG_SIGMA_S`. A constant pose's fit takes a lag for a disagreement: the prostatectomy
        preset's own 20 ms video lag, with exact arms, put the window's tests beyond the false alarm of 1e-3
        on 3 of 40 recordings (chi-square up to 175), and the batch's on 1 of 10; with the lag, on none.

        The drift is a constant velocity ``w`` of the pose (the pose at ``tau`` s from the detections' mean
        time ``T retract(xi + tau w)``, to first order in ``w``) under the zero-mean prior
        :data:`DRIFT_SIGMA`. A constant pose's fit takes a drift for a disagreement too: over the first 300
        frames, chi-square 11-228 on 8 drifting synthetic recordings of 300 frames with exact kinematics,
        0.2-3.4 in the batch's test. A velocity also takes up part of a true disagreement, where the arms'
        kinematic errors make the apparent hand-eye wander: on the window's start buffer of glove-suturing
        seed 0 (181 frames) chi-square 4.7 with it, against 27.2 with the lag only, so the window's start,
        whose buffer on the synthetic rig is 6-30 frames, allows for the lag only.

        The statistic is on the residuals' own scale (:meth:`_rescaled_steps`): the presets' default
        ``sigma_px`` (20 px) is widened for kinematic errors correlated over time, which at the sigmas made
        it 10-60x too small (mean 0.1-0.2 with exact arms, where chance gives ~3), and the correction stayed
        off on 7 of 20 preset recordings whose arms were 2-4 mm apart (900 frames, seeds 10-19, the window's
        and the batch's alike); scaled, on 1 window and 4 batches, and still on none with exact arms.
        """
        segment = SampleSegment(T_start, detections, times_s)
        return self._rescaled_steps([segment], [fit.T_cam_ecm], fit.contrasts, pose_covariance, iterations)

    def segmented_test(
        self,
        segments: Sequence[SampleSegment],
        pose_covariance: NDArray[np.float64],
        *,
        T_nominal: NDArray[np.float64] | None = None,
        max_deviation_rad: float = math.pi,
    ) -> TolerantFit | None:
        """The drift- and lag-tolerant test over ``segments`` of a stream between declared changes of the
        hand-eye: a pose and a drift per segment, each pose from the segment's own :meth:`joint_fit` from its
        start pose (under ``pose_covariance (6, 6)`` and the nominal check), the arms' shifts and the
        video's lag shared, as a knocked camera leaves the arms' kinematics as they were. One pose over
        them all would read the changes as arms apart. The fit returned is the last segment's pose (at its
        detections' mean time) with the shared shifts, its covariance the marginal of the two. None if a
        segment's joint fit or the whole fit fails."""
        fits = [
            self.joint_fit(segment.T_start, pose_covariance, segment.detections, T_nominal=T_nominal,
                           max_deviation_rad=max_deviation_rad)
            for segment in segments
        ]  # fmt: skip
        if not fits or any(fit is None for fit in fits):
            return None
        contrasts = fits[0].contrasts
        if len(fits) > 1:  # the shared shifts start from the segments' own, each weighted by its information
            informations = [np.linalg.inv(fit.covariance[6:, 6:]) for fit in fits]
            weighted = sum(information @ fit.contrasts for information, fit in zip(informations, fits, strict=True))
            contrasts = np.linalg.solve(sum(informations), weighted)
        poses = [fit.T_cam_ecm for fit in fits]
        return self._rescaled_steps(segments, poses, contrasts, pose_covariance, TOLERANT_ITERATIONS)

    def _rescaled_steps(
        self,
        segments: Sequence[SampleSegment],
        poses: list[NDArray[np.float64]],
        contrasts: NDArray[np.float64],
        pose_covariance: NDArray[np.float64],
        iterations: int,
    ) -> TolerantFit | None:
        """:meth:`_tolerant_steps`, its :attr:`~TolerantFit.chi2` that of the same steps with the detections'
        sigmas scaled by the fit's :attr:`~TolerantFit.residual_scale` (to at least :data:`MIN_TEST_SIGMA_PX`):
        the test's statistic as if the sigmas were the residuals' own. The fit returned stays the one at the
        sigmas, the model the correction then runs under; None if either fails."""
        # on one BLAS thread: OpenBLAS threads the batch's fit over ten runs (2400 rows, 124 parameters), and
        # with the other core busy it took 0.4-1.7 s there instead of 0.07 s
        with _blas().limit(limits=1, user_api="blas"):
            fit = self._tolerant_steps(segments, poses, contrasts, pose_covariance, iterations)
            if fit is None or not math.isfinite(fit.residual_scale):  # too few rows to tell
                return fit
            rescaled = [
                replace(segment, detections=replace(segment.detections, sigmas=np.maximum(
                    fit.residual_scale * segment.detections.sigmas, MIN_TEST_SIGMA_PX)))
                for segment in segments
            ]  # fmt: skip
            on_scale = self._tolerant_steps(rescaled, poses, contrasts, pose_covariance, iterations)
        return None if on_scale is None else replace(fit, chi2=on_scale.chi2)

    def _tolerant_steps(
        self,
        segments: Sequence[SampleSegment],
        poses: list[NDArray[np.float64]],
        contrasts: NDArray[np.float64],
        pose_covariance: NDArray[np.float64],
        iterations: int,
    ) -> TolerantFit | None:
        """Gauss-Newton steps of the tests' fit with its nuisances (:meth:`tolerant_fit`) over ``segments``
        from their ``poses (4, 4)`` and the shared ``contrasts``. The
        state is each segment's pose tangent (under ``pose_covariance`` about its start), the contrasts, the
        lag where every segment's detections carry velocities, and each segment's drift where times are
        given; its fit that of the last segment's pose."""
        prior = self._prior_information(pose_covariance)
        if prior is None:
            return None
        count, shared = len(segments), self._size - 6
        lag = all(segment.detections.velocities_ecm is not None for segment in segments)
        drift = all(segment.times_s is not None for segment in segments)
        n = 6 * count + shared  # the poses, then the contrasts; then the nuisances
        nuisance_sigmas = [LAG_SIGMA_S] * lag + [DRIFT_SIGMA] * (6 * count * drift)
        size = n + len(nuisance_sigmas)
        prior_information = np.zeros((size, size))
        for s in range(count):
            prior_information[6 * s : 6 * s + 6, 6 * s : 6 * s + 6] = prior[:6, :6]
        prior_information[6 * count : n, 6 * count : n] = prior[6:, 6:]
        prior_information[n:, n:] = np.diag(np.asarray(nuisance_sigmas, dtype=np.float64) ** -2.0)
        starts = [gtsam.Pose3(segment.T_start) for segment in segments]
        mean_times_s = [math.nan] * count
        for _ in range(iterations):
            shifts = self._shifts_of(contrasts)
            blocks, residual, root_weights = [], [], []
            for s, segment in enumerate(segments):
                detections, times_s = segment.detections, segment.times_s
                rows = self._rows(poses[s], shifts, detections, with_root_weights=True)
                if rows is None:
                    return None
                J, r, valid, root_weight = rows
                root_weights.append(root_weight)
                block = np.zeros((len(r), size))
                block[:, 6 * s : 6 * s + 6] = J[:, :6]
                block[:, 6 * count : n] = J[:, 6:]
                if lag:  # d(pixel)/d(point) is the translation block, as a shift's
                    per_point = J[:, 3:6].reshape(-1, 2, 3)
                    block[:, n] = np.einsum("mij,mj->mi", per_point, detections.velocities_ecm[valid]).reshape(-1)
                if drift:
                    if math.isnan(mean_times_s[s]):
                        mean_times_s[s] = float(times_s[valid].mean())
                    tau = np.repeat(times_s[valid] - mean_times_s[s], 2)  # two rows per detection
                    column = n + lag + 6 * s
                    block[:, column : column + 6] = J[:, :6] * tau[:, None]
                blocks.append(block)
                residual.append(r)
            J, r = np.concatenate(blocks), np.concatenate(residual)
            # the nuisances enter linearly (to first order), so each step solves for them afresh from zero
            deviation = np.concatenate([
                *(start.localCoordinates(gtsam.Pose3(T)) for start, T in zip(starts, poses, strict=True)),
                contrasts, np.zeros(len(nuisance_sigmas)),
            ])  # fmt: skip
            information = prior_information + J.T @ J
            try:
                step = -np.linalg.solve(information, prior_information @ deviation + J.T @ r)
            except np.linalg.LinAlgError:
                return None
            poses = [gtsam.Pose3(T).retract(step[6 * s : 6 * s + 6]).matrix() for s, T in enumerate(poses)]
            contrasts = contrasts + step[6 * count : n]
            if not all(np.isfinite(T).all() for T in poses):
                return None
            if np.abs(step[:n]).max() < 1e-7:  # rad, m
                break
        last = np.r_[6 * count - 6 : 6 * count, 6 * count : n]  # the last pose and the contrasts
        try:  # at the last step's linearisation
            covariance = np.linalg.inv(information)[np.ix_(last, last)]
        except np.linalg.LinAlgError:
            return None
        # the last step's residuals, to first order, without the kernel's weights; a fit of `size` parameters
        # leaves row_count - size degrees of freedom in them
        post_fit = (r + J @ step) / np.concatenate(root_weights)
        fit = JointFit(poses[-1], contrasts, self._shifts_of(contrasts), 0.5 * (covariance + covariance.T))
        row_count, scale = len(post_fit), math.nan
        if row_count - size >= MIN_SCALE_DEGREES_OF_FREEDOM:
            scale = float(MAD_TO_SIGMA * np.median(np.abs(post_fit)) * math.sqrt(row_count / (row_count - size)))
        tolerant = TolerantFit(fit, mean_times_s[-1], scale, fit.disagreement_chi2)
        return tolerant if math.isfinite(tolerant.chi2) else None

    def _prior_information(self, pose_covariance: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """Information ``(6 + 3 (A - 1),) * 2`` of the joint fit's priors: the pose's ``pose_covariance (6, 6)``
        and the contrasts' ``sigma_m``; None if it cannot be inverted."""
        prior = np.zeros((self._size, self._size))
        prior[:6, :6] = pose_covariance
        prior[6:, 6:] = np.eye(self._size - 6) * self.config.sigma_m**2
        try:
            return np.linalg.inv(prior)
        except np.linalg.LinAlgError:
            return None

    def start_from_fit(self, fit: JointFit) -> None:
        """Start from a :meth:`joint_fit`: its pose, shifts and posterior covariance are the filter's state."""
        self.T_cam_ecm = fit.T_cam_ecm
        self._covariance = fit.covariance.copy()
        self._set_contrasts(fit.contrasts)

    @property
    def pose_covariance(self) -> NDArray[np.float64]:
        """Marginal tangent covariance ``(6, 6)`` of :attr:`T_cam_ecm`."""
        return self._covariance[:6, :6].copy()

    @property
    def output_covariance(self) -> NDArray[np.float64]:
        """:attr:`pose_covariance` ``(6, 6)`` with the contrasts known no better than their floor
        (:data:`SHIFT_RESIDUAL_SIGMA_M`, at most the prior; :func:`contrast_floor_covariance`)."""
        P = self._covariance
        floor_m = min(SHIFT_RESIDUAL_SIGMA_M, self.config.sigma_m)
        return P[:6, :6] + contrast_floor_covariance(P[:6, 6:], P[6:, 6:], floor_m)

    @property
    def degrees_of_freedom(self) -> int:
        """Number of contrasts estimated, ``3 (A - 1)``."""
        return self._size - 6

    def distance2(self, shifts: NDArray[np.float64]) -> float:
        """Squared Mahalanobis distance of the estimate from zero-sum ``shifts (A, 3)`` m, in the
        contrasts' covariance (chi-square with :attr:`degrees_of_freedom` if ``shifts`` were right)."""
        difference = self._contrasts - self._basis.T @ np.asarray(shifts, dtype=np.float64).reshape(-1)
        try:
            return float(difference @ solve_spd(self._covariance[6:, 6:], difference))
        except np.linalg.LinAlgError:
            return math.inf

    def shift_sigmas(self) -> NDArray[np.float64]:
        """Standard deviations ``(A, 3)`` m of the shifts."""
        shifts_cov = self._basis @ self._covariance[6:, 6:] @ self._basis.T
        return np.sqrt(np.diag(shifts_cov)).reshape(-1, 3)

    def update(self, detections: ArmDetections, dt: float) -> None:
        """One frame's detections, ``dt`` s after the last frame. A failed step is counted and skipped."""
        if self.T_cam_ecm is None:
            return
        self._covariance[_POSE_DIAGONAL] += self._walk_density * dt
        rows = self._rows(self.T_cam_ecm, self.shifts, detections)
        if rows is None:
            return
        J, r, _, _ = rows
        # the information update (P^-1 + J^T J)^-1 in its Kalman form, for the frame's 2M whitened rows: with
        # S = J P J^T + I = L L^T and W = L^-1 J P, w = L^-1 r it is P - W^T W (exactly symmetric), the step
        # -P J^T S^-1 r = -W^T w
        JP = J @ self._covariance
        innovation_cov = JP @ J.T
        innovation_cov.flat[:: len(r) + 1] += 1.0  # + I: the rows are whitened
        try:
            whitened = whiten(innovation_cov, np.concatenate([JP, r[:, None]], axis=1))
        except np.linalg.LinAlgError:
            self.failed_updates += 1
            return
        W, w = whitened[:, :-1], whitened[:, -1]
        covariance = self._covariance - W.T @ W
        step = -(W.T @ w)
        T = gtsam.Pose3(self.T_cam_ecm).retract(step[:6]).matrix()
        if not math.isfinite(T.sum() + covariance.sum()):  # a sum of finite values of this size is finite
            self.failed_updates += 1
            return
        self.T_cam_ecm = T
        self._covariance = covariance
        self._set_contrasts(self._contrasts + step[6:])

    def _set_contrasts(self, contrasts: NDArray[np.float64]) -> None:
        self._contrasts = contrasts
        self.shifts = self._shifts_of(contrasts)

    def _shifts_of(self, contrasts: NDArray[np.float64]) -> NDArray[np.float64]:
        """The arms' shifts ``(A, 3)`` m of the contrasts ``(3 (A - 1),)``."""
        return (self._basis @ contrasts).reshape(-1, 3)

    def _residuals(
        self,
        T_cam_ecm: NDArray[np.float64],
        shifts: NDArray[np.float64],
        detections: ArmDetections,
        *,
        with_jacobian: bool,
    ) -> Residuals:
        """The detections' residuals at the pose with each point shifted by its arm's shift (``shifts (A, 3)``
        m), weighted by the kernel."""
        d = detections
        points = d.points_ecm + shifts[d.arm]
        return residuals(
            T_cam_ecm, points, d.pixels, d.sigmas, self._camera,
            with_jacobian=with_jacobian, robust=self._robust, robust_k=self._robust_k,
        )  # fmt: skip

    def _rows(
        self,
        T_cam_ecm: NDArray[np.float64],
        shifts: NDArray[np.float64],
        detections: ArmDetections,
        *,
        with_root_weights: bool = False,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64] | None] | None:
        """Robust Gauss-Newton rows ``(2 M, 6 + 3 (A - 1))`` and ``(2 M,)`` at the pose and the arms' ``shifts
        (A, 3)``, the mask ``(K,)`` of the detections they are of (those in front of the camera), and, if
        asked for (the tests' residual scale; not on the per-frame update), the rows' root kernel weights
        ``(2 M,)``; or None."""
        if not len(detections.points_ecm):
            return None
        at = self._residuals(T_cam_ecm, shifts, detections, with_jacobian=True)
        rows = weighted_rows(at)
        if rows is None:
            return None
        J_pose, r, valid = rows
        # d(pixel)/d(shift of the point's arm) is the pose Jacobian's translation block J_pi R; through the
        # basis rows of that arm it is the derivative in the contrasts
        J_contrasts = J_pose[:, :, 3:] @ self._arm_basis[detections.arm[valid]]
        J = np.concatenate([J_pose, J_contrasts], axis=2).reshape(-1, self._size)
        root_weights = None
        if with_root_weights:  # the whitened residual is the distance times the root weight
            distance = at.distance[valid]
            root_weight = np.divide(
                np.hypot(r[:, 0], r[:, 1]), distance, out=np.ones_like(distance), where=distance > 0
            )
            root_weights = np.repeat(root_weight, 2)
        return J, r.reshape(-1), valid, root_weights
