"""``gtsam-batch``: the window's factors over the whole recording, solved by Levenberg-Marquardt.

Two solvers over the same ``gtsam.NonlinearFactorGraph``:

* ``lm`` (default): Levenberg-Marquardt iterations written over GTSAM's own linearisation, sparse
  elimination and retraction (``graph.linearize``, ``GaussianFactorGraph.optimize``, ``Values.retract``)
  with the damping of ``gtsam.LevenbergMarquardtOptimizer`` (``lambda I`` on every variable);
* ``gtsam-lm``: ``gtsam.LevenbergMarquardtOptimizer`` itself. It gives the same answer but is slow with
  Python factors: inside GTSAM's optimisers pybind11 copies the whole ``Values`` into every callback
  (measured 200 us per call at 2000 frames against 7 us when the ``Values`` belong to Python).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from ..errors import DegenerateMotionError
from ..geometry import require_spread
from ..recording import Recording
from .arm_correction import (
    DISAGREEMENT_WARNED_MM,
    SHIFT_RESIDUAL_SIGMA_M,
    ArmCorrectionConfig,
    ArmCorrectionFilter,
    ArmDetections,
    SampleSegment,
    common_shift_covariance,
    contrast_floor_covariance,
    disagreement_calls_for_correction,
    disagreement_warning,
    largest_difference_mm,
    log_auto_correction,
    millimetres_by_psm,
    offset_disagreement_warning,
    recording_samples,
    setup_joint_advice,
    zero_sum_basis,
)
from .arm_errors import ARM_ROTATION_SIGMA_RAD, arm_error_covariance
from .factors import (
    CallbackCounters,
    LeanCamera,
    axis_prior,
    offset_prior,
    pose_prior,
    robust_covariance_scale,
    velocity_prior,
)
from .graph import (
    FrameCounts,
    GraphConfig,
    detection_sigmas,
    reprojection_factors,
    unusable_data,
    usable_detections,
)
from .initialise import MAX_START_STD_PX, UNCORRECTED_ARM_SIGMA_M, nominal_transform, pnp_initialisation
from .motion_model import RandomWalk, pose_key, velocity_key
from .selection import candidate_configs, choose, heldout_cost, poses
from .serial import correlation_lags, long_run_variance_ratio, track_residuals
from .time_offset import OFFSET_KEY, central_velocities, shifted_points

logger = logging.getLogger(__name__)

SOLVERS = ("lm", "gtsam-lm")
CONTINUATION_Q_ROT = 1e-3
CONTINUATION_Q_TRANS = 1e-4
"""Random-walk noise (rad/sqrt(s), m/sqrt(s)) of the continuation stage that starts the batch solve."""
REL_TOL = 1e-7
"""Levenberg-Marquardt stops when an iteration lowers the error by less than this fraction."""
MAX_RESAMPLES = 5
"""At most this many re-solves of the time offset's first-order model about its estimate, each while the
estimate moved by more than ``RESAMPLE_FRACTION`` of the median frame interval."""
RESAMPLE_FRACTION = 0.1
"""A tenth of a frame: the first-order model's error, quadratic in the move, is then ~1 % of a frame's."""
ZERO_SUM_SCALE = 1e-3
"""The arms' zero-sum constraint's sigma as a fraction of their prior's: a constraint in effect."""
_HELD_SIGMA_M, _HELD_STEP_M = 1e-9, 1e-3
"""The shifts held for the poses' regression on the contrasts: the prior's sigma, and the step (m)."""


@dataclass(frozen=True)
class BatchConfig:
    """The factors (``graph``), the solver, its iteration limit, covariances, drift-noise selection.

    ``select_drift``: choose the smooth model's acceleration noise among
    :data:`~handeye_opt.factorgraph.selection.SCALES` times the configured one by held-out cost.
    ``nominal_roll_rad``, ``nominal_tolerance_rad``: the nominal rig the PnP initialisation is checked
    against (see :func:`~handeye_opt.factorgraph.initialise.pnp_initialisation`).
    ``psm_correction_sigma_m``: when positive, each arm's kinematic points are shifted by a constant
    3-vector in the ECM frame, estimated with this zero-mean prior (m); 0 leaves the kinematics as given,
    unless ``psm_correction_auto`` turns the correction on (2 mm) for arms apart beyond chance or more
    than 10 mm (:func:`~handeye_opt.factorgraph.arm_correction.disagreement_calls_for_correction`); not
    with the graph's time offset. ``serial_correlation``: scale the detections' share of the covariances
    by the residuals' long-run variance ratio (:mod:`.serial`).
    """

    graph: GraphConfig
    solver: str = "lm"
    max_iterations: int = 100
    covariance: bool = True
    select_drift: bool = True
    nominal_roll_rad: float = math.pi
    nominal_tolerance_rad: float = math.radians(30.0)
    psm_correction_sigma_m: float = 0.0
    psm_correction_auto: bool = False
    serial_correlation: bool = True


@dataclass(frozen=True)
class BatchResult:
    """``T_cam_ecm (N, 4, 4)``, ``covariance (N, 6, 6)`` or None, wall time (s), diagnostics; with the
    arm correction each arm's constant shift ``psm_correction_m`` ``{psm: (3,)}`` m in the ECM frame."""

    T_cam_ecm: NDArray[np.float64]
    covariance: NDArray[np.float64] | None
    elapsed_s: float
    diagnostics: dict[str, Any]
    time_offset_s: float | None = None
    time_offset_sigma_s: float | None = None
    psm_correction_m: dict[str, NDArray[np.float64]] | None = None


def build_graph(
    recording: Recording,
    config: GraphConfig,
    T_init: NDArray[np.float64],
    counts: FrameCounts,
    counters: CallbackCounters,
    heldout: NDArray[np.bool_] | None = None,
    correction_sigma_m: float = 0.0,
    corrections_init: dict[str, NDArray[np.float64]] | None = None,
    time_shift_s: float = 0.0,
    rows: list[tuple[int, int, int]] | None = None,
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The whole-recording graph and its initial values (frame t at ``T_init[t]``, ``(N, 4, 4)``).

    Frames flagged in ``heldout (N,)`` keep their variables and motion factors but not their detections.
    With ``correction_sigma_m > 0`` each arm gets a correction variable (:func:`correction_keys`) under a
    zero-mean isotropic prior of that sigma (m), starting at ``corrections_init[psm] (3,)`` m (else 0), and
    with two arms or more the shifts sum to zero (:func:`zero_sum_factor`). With a time offset its model is
    first order about ``time_shift_s`` (s; :func:`.time_offset.shifted_points`), where the offset starts.
    ``rows``, when given, receives each reprojection factor's ``(index in the graph, frame, keypoint)``.
    """
    n = recording.n_frames
    names = tuple(recording.keypoints)
    points = np.stack([recording.points_ecm(k) for k in names], axis=1)  # (N, K, 3)
    pixels = np.stack([recording.keypoints[k].pixels for k in names], axis=1)
    confidence = np.stack([recording.keypoints[k].confidence for k in names], axis=1)
    velocities = None
    if config.estimate_offset:
        points, velocities = shifted_points(points, recording.time, time_shift_s)
    dts = np.diff(recording.time)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    lean = LeanCamera.from_camera(recording.camera)
    offset_key = OFFSET_KEY if config.estimate_offset else None
    if offset_key is not None:
        values.insert(offset_key, np.array([time_shift_s]))
        graph.add(offset_prior(offset_key, config.offset_sigma_s))
    graph.add(pose_prior(pose_key(0), T_init[0], np.diag(np.asarray(config.prior_sigmas) ** 2)))
    if config.axis_sigma_rad > 0:  # once: its total weight does not grow with the number of frames
        graph.add(axis_prior(pose_key(0), recording.scope_axis_ecm, config.axis_sigma_rad))
    if config.motion.has_velocity:
        graph.add(velocity_prior(velocity_key(0), config.motion.velocity_sigmas))
    keypoint_correction_keys = None
    if correction_sigma_m > 0:
        keys = correction_keys(recording)
        for psm, correction in keys.items():
            start = np.zeros(3) if corrections_init is None else np.asarray(corrections_init[psm], dtype=np.float64)
            values.insert(correction, start)
            graph.add(
                gtsam.PriorFactorVector(
                    correction, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, correction_sigma_m)
                )
            )
        if len(keys) >= 2:
            graph.add(zero_sum_factor(list(keys.values()), ZERO_SUM_SCALE * correction_sigma_m))
        keypoint_correction_keys = np.array([keys[recording.keypoints[k].psm] for k in names])
    for t in range(n):
        key = pose_key(t)
        values.insert(key, gtsam.Pose3(T_init[t]))
        if config.motion.has_velocity:
            values.insert(velocity_key(t), np.zeros(6))
        if t > 0:
            for factor in config.motion.step_factors(t, config.motion.step_dt(float(dts[t - 1])), counters):
                graph.add(factor)
        if heldout is not None and heldout[t]:
            continue
        counts.detections += int(np.isfinite(pixels[t]).all(axis=1).sum())
        use = usable_detections(
            points[t], pixels[t], confidence[t], config.min_confidence, counts, recording.camera.image_size
        )
        counts.used += int(use.sum())
        counts.frames_without_detections += int(not use.any())
        vel = None if velocities is None else velocities[t][use]
        arms = None if keypoint_correction_keys is None else keypoint_correction_keys[use].tolist()
        factors = reprojection_factors(
            config, lean, key, points[t][use], pixels[t][use], confidence[t][use], counters, offset_key, vel, arms
        )
        for k, factor in zip(np.flatnonzero(use), factors, strict=True):
            if rows is not None:
                rows.append((graph.size(), t, int(k)))
            graph.add(factor)
    return graph, values


def zero_sum_factor(keys: list[int], sigma_m: float) -> gtsam.CustomFactor:
    """``sum_i b_i = 0`` over the arms' shifts ``keys`` (Vector3), to ``sigma_m`` (m).

    A shift common to all arms is a translation of the hand-eye, which the data cannot tell apart from it
    (exactly so for a constant rotation); the window's filter leaves it to the hand-eye by estimating
    zero-sum contrasts only. Here the arms' equal priors split it so while they are tight, but at
    ``psm_correction_mm=100`` both arms took ~30 mm along the optical axis and the hand-eye 30 mm the
    other way.
    """

    def error(factor: gtsam.CustomFactor, values: gtsam.Values, jacobians: list | None) -> NDArray[np.float64]:
        if jacobians is not None:
            for i in range(len(jacobians)):
                jacobians[i] = np.eye(3)
        return np.sum([values.atVector(key) for key in factor.keys()], axis=0)

    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(3, sigma_m), keys, error)


def correction_keys(recording: Recording) -> dict[str, int]:
    """The arm-correction variable of each PSM with keypoints, ``{psm: key}`` (GTSAM symbols ``b0, b1, ..``)."""
    psms = sorted({kp.psm for kp in recording.keypoints.values()})
    return {psm: gtsam.symbol("b", i) for i, psm in enumerate(psms)}


def corrections_of(recording: Recording, values: gtsam.Values) -> dict[str, NDArray[np.float64]] | None:
    """The estimated arm corrections ``{psm: (3,)}`` m (ECM frame), or None when not estimated."""
    keys = correction_keys(recording)
    if not all(values.exists(key) for key in keys.values()):
        return None
    return {psm: values.atVector(key) for psm, key in keys.items()}


def levenberg_marquardt(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, max_iterations: int, *, rel_tol: float = REL_TOL
) -> tuple[gtsam.Values, dict[str, Any]]:
    """LM with GTSAM's linearisation and elimination; damping ``lambda I`` as gtsam's LM (diagonal off).

    Returns the solution and ``{"iterations", "initial_error", "final_error", "lambda", "converged"}``
    (``converged``: stopped by the relative-decrease tolerance or at a minimum, not by ``max_iterations``).
    """
    lam, lam_max = 1e-5, 1e10
    error = graph.error(values)
    info = {"initial_error": float(error), "iterations": 0, "converged": False}
    zero = values.zeroVectors()
    dims = {key: zero.at(key).size for key in values.keys()}
    units = {dim: gtsam.noiseModel.Unit.Create(dim) for dim in set(dims.values())}
    ordering = None
    for iteration in range(max_iterations):
        linear = graph.linearize(values)
        if ordering is None:
            ordering = gtsam.Ordering.ColamdGaussianFactorGraph(linear)
        improved = False
        while lam <= lam_max:
            damped = linear.clone()
            for key, dim in dims.items():
                damped.add(gtsam.JacobianFactor(key, np.sqrt(lam) * np.eye(dim), np.zeros(dim), units[dim]))
            try:
                delta = damped.eliminateMultifrontal(ordering, gtsam.EliminateQR).optimize()
            except RuntimeError:
                lam *= 10.0
                continue
            candidate = values.retract(delta)
            new_error = graph.error(candidate)
            if np.isfinite(new_error) and new_error <= error:
                improved = True
                decrease = error - new_error
                values, error = candidate, new_error
                lam = max(lam / 10.0, 1e-12)
                break
            lam *= 10.0
        info["iterations"] = iteration + 1
        if not improved or decrease <= rel_tol * max(error, 1e-300):
            info["converged"] = True
            break
    info.update(final_error=float(error), **{"lambda": float(lam)})
    return values, info


def _arm_prior_m(recording: Recording, config: BatchConfig) -> float:
    """The arm prior (m) the solve allows for with two arms or more: the correction's, set or turned on;
    else the automatic one's, where its test stayed off; 0 where the arms are declared exact
    (``psm_correction_auto=false``), with one arm, or with the time offset."""
    sigma_m = config.psm_correction_sigma_m
    if sigma_m == 0.0 and config.psm_correction_auto and not config.graph.estimate_offset:
        sigma_m = UNCORRECTED_ARM_SIGMA_M
    return sigma_m if len(correction_keys(recording)) >= 2 else 0.0


def solve_batch(recording: Recording, config: BatchConfig) -> BatchResult:
    """Initialise with robust PnP over all detections, build the graph, solve, read poses and covariances.

    Raises
    ------
    DegenerateMotionError
        When the recording's detections cannot fix a hand-eye (too few, or PnP fails).
    """
    start = time.perf_counter()
    g = config.graph
    n = recording.n_frames
    counts, counters = FrameCounts(), CallbackCounters()
    T_initial, corrections, correction_sigma_m, start_info = _initial_pose(recording, config)
    config = replace(config, psm_correction_sigma_m=correction_sigma_m)  # the automatic correction's too
    T_start = np.repeat(T_initial[None], n, axis=0)
    # continuation: a loose random walk first lets every frame follow the data (a stiff drift model
    # started from one constant pose leaves the far frames in the robust kernel's tails for many
    # iterations); its solution starts the solve with the requested model. With the arm correction
    # from a joint start the shifts are in it too (uncorrected, arms centimetres apart pull each frame's
    # pose away; a full-recording LM from there was measured to diverge)
    loose = replace(g, motion=RandomWalk(CONTINUATION_Q_ROT, CONTINUATION_Q_TRANS), axis_sigma_rad=0.0)
    sigma_m = config.psm_correction_sigma_m if corrections is not None else 0.0
    graph, values = build_graph(
        recording, loose, T_start, FrameCounts(), CallbackCounters(), None, sigma_m, corrections
    )
    values, first = _solve(graph, values, config)
    T_start = poses(values, n)
    if corrections is not None:
        corrections = corrections_of(recording, values)
    selection: dict[str, Any] = {}
    if config.select_drift and len(candidate_configs(g)) > 1 and n >= 4:
        g, T_start, selection = _select_drift(recording, g, T_start, config, corrections)
    rows: list[tuple[int, int, int]] = []
    graph, values = build_graph(
        recording, g, T_start, counts, counters, correction_sigma_m=config.psm_correction_sigma_m,
        corrections_init=corrections, rows=rows,
    )  # fmt: skip
    values, solve_info = _solve(graph, values, config)
    resamples = 0
    if g.estimate_offset:  # relinearised about the estimate while it moves by more than a tenth of a frame
        tolerance_s = RESAMPLE_FRACTION * float(np.median(np.diff(recording.time))) if n > 1 else math.inf
        shift = 0.0
        while resamples < MAX_RESAMPLES and abs(values.atVector(OFFSET_KEY)[0] - shift) > tolerance_s:
            shift = float(values.atVector(OFFSET_KEY)[0])
            counts, counters, rows = FrameCounts(), CallbackCounters(), []
            graph, values = build_graph(
                recording, g, poses(values, n), counts, counters, correction_sigma_m=config.psm_correction_sigma_m,
                corrections_init=corrections_of(recording, values), time_shift_s=shift, rows=rows,
            )  # fmt: skip
            values, solve_info = _solve(graph, values, config)
            resamples += 1
        solve_info["time_offset_resamples"] = resamples
    solve_info["continuation_iterations"] = first["iterations"]
    solve_info.update(selection)
    T = poses(values, n)
    corrections = corrections_of(recording, values)
    covariance = None
    offset = float(values.atVector(OFFSET_KEY)[0]) if g.estimate_offset else None
    offset_sigma = correction_sigmas = None
    inflation = 1.0  # the detections' information over independent ones' (:mod:`.serial`)
    if config.covariance or g.estimate_offset:
        if config.serial_correlation:
            tracks = track_residuals(recording, g, T, rows, corrections, offset or 0.0)
            inflation = long_run_variance_ratio(tracks, correlation_lags(recording))
        linear = graph.linearize(values)
        ordering = gtsam.Ordering.ColamdGaussianFactorGraph(linear)
        marginals = linear.eliminateMultifrontal(ordering, gtsam.EliminateQR)
        if config.covariance:
            covariance = np.stack([_marginal_covariance(marginals, pose_key(t)) for t in range(n)])
            covariance = (
                0.5
                * (covariance + np.swapaxes(covariance, 1, 2))
                * robust_covariance_scale(g.robust, g.robust_k)
                * inflation
            )
            arm_prior_m = _arm_prior_m(recording, config)
            if arm_prior_m > 0.0:  # the arms' errors the estimate does not take (:mod:`.arm_errors`)
                if corrections is not None and len(corrections) >= 2:
                    # the shifts estimated: their contrasts no better than their floor, and their mean, a
                    # translation of the hand-eye the zero-sum factor holds at 0, at its prior
                    covariance += _contrast_floor(linear, ordering, marginals, recording, arm_prior_m)
                    covariance += common_shift_covariance(arm_prior_m, len(corrections))
                    arm_prior_m = 0.0
                covariance += _arm_errors(linear, ordering, rows, recording, arm_prior_m)
        if g.estimate_offset:
            offset_sigma = float(np.sqrt(inflation * _marginal_covariance(marginals, OFFSET_KEY)[0, 0]))
        if corrections is not None:
            correction_sigmas = {
                psm: np.sqrt(inflation * np.diag(_marginal_covariance(marginals, key)))
                for psm, key in correction_keys(recording).items()
            }
    elapsed = time.perf_counter() - start
    diagnostics: dict[str, Any] = {
        "solver": config.solver,
        **start_info,
        **solve_info,
        **counts.as_dict(),
        **counters.as_dict(),
        "residual_correlation_factor": inflation,
    }
    if corrections is not None:
        diagnostics["psm_correction_mm"] = millimetres_by_psm(corrections)
        if correction_sigmas is not None:
            diagnostics["psm_correction_sigma_mm"] = millimetres_by_psm(correction_sigmas)
    if offset is not None:
        diagnostics.update(time_offset_s=offset, time_offset_sigma_s=offset_sigma)
    return BatchResult(T, covariance, elapsed, diagnostics, offset, offset_sigma, corrections)


def _select_drift(
    recording: Recording,
    g: GraphConfig,
    T_start: NDArray[np.float64],
    config: BatchConfig,
    corrections: dict[str, NDArray[np.float64]] | None = None,
) -> tuple[GraphConfig, NDArray[np.float64], dict[str, Any]]:
    """The candidate acceleration noise with the least held-out (odd frames) robust reprojection cost."""
    n = recording.n_frames
    heldout = np.arange(n) % 2 == 1
    results = []
    for scale, candidate in candidate_configs(g):
        graph, values = build_graph(
            recording, candidate, T_start, FrameCounts(), CallbackCounters(), heldout, config.psm_correction_sigma_m,
            corrections,
        )  # fmt: skip
        values, _ = _solve(graph, values, config)
        T = poses(values, n)
        cost = heldout_cost(recording, candidate, T, heldout, corrections_of(recording, values))
        results.append((scale, cost, candidate, T))
    index = choose([r[0] for r in results], [r[1] for r in results])
    scale, _, chosen, T = results[index]
    info = {
        "drift_scale": scale,
        "drift_model": "static" if scale == 0 else "smooth",
        "a_rot": getattr(chosen.motion, "a_rot", 0.0),
        "a_trans": getattr(chosen.motion, "a_trans", 0.0),
        "heldout_costs": {f"{r[0]:g}": round(float(r[1].sum()), 3) for r in results},
    }
    return chosen, T, info


def _contrast_floor(
    linear: gtsam.GaussianFactorGraph,
    ordering: gtsam.Ordering,
    tree: gtsam.GaussianBayesTree,
    recording: Recording,
    sigma_m: float,
) -> NDArray[np.float64]:
    """Per frame ``(N, 6, 6)``: what the arms' contrasts, known no better than their floor
    (:data:`~handeye_opt.factorgraph.arm_correction.SHIFT_RESIDUAL_SIGMA_M`, at most the prior ``sigma_m``),
    add to the pose's covariance (:func:`~handeye_opt.factorgraph.arm_correction.contrast_floor_covariance`).

    The poses' regression on the contrasts is read off the linearised graph solved with the shifts held at
    each contrast direction in turn (one elimination each, QR), the contrasts' posterior from the shifts'
    joint marginal.
    """
    keys = list(correction_keys(recording).values())
    basis = zero_sum_basis(len(keys))  # stacked shifts (3 A) = basis @ contrasts (3 (A - 1))
    contrasts = basis.T @ _joint_covariance(tree, keys) @ basis
    held = gtsam.noiseModel.Isotropic.Sigma(3, _HELD_SIGMA_M)  # unary on existing variables: the same ordering

    def poses_with_shifts(shifts: NDArray[np.float64]) -> NDArray[np.float64]:
        graph = linear.clone()
        for key, shift in zip(keys, shifts.reshape(-1, 3), strict=True):
            graph.add(gtsam.JacobianFactor(key, np.eye(3), shift, held))
        solution = graph.eliminateMultifrontal(ordering, gtsam.EliminateQR).optimize()
        return np.stack([solution.at(pose_key(t)) for t in range(recording.n_frames)])

    base = poses_with_shifts(np.zeros(basis.shape[0]))
    regression = np.stack(
        [(poses_with_shifts(_HELD_STEP_M * column) - base) / _HELD_STEP_M for column in basis.T], axis=-1
    )  # (N, 6, 3 (A - 1)): d pose / d contrast
    floor_m = min(SHIFT_RESIDUAL_SIGMA_M, sigma_m)
    return np.stack([contrast_floor_covariance(K @ contrasts, contrasts, floor_m) for K in regression])


def _arm_errors(
    linear: gtsam.GaussianFactorGraph,
    ordering: gtsam.Ordering,
    rows: list[tuple[int, int, int]],
    recording: Recording,
    shift_sigma_m: float,
) -> NDArray[np.float64]:
    """Per frame ``(N, 6, 6)``: what each arm's kinematic points turned about their centroid, by
    :data:`~handeye_opt.factorgraph.arm_errors.ARM_ROTATION_SIGMA_RAD` per axis, and (``shift_sigma_m`` > 0:
    the shifts not estimated) shifted by ``shift_sigma_m`` per axis, add to the pose's covariance
    (:func:`~handeye_opt.factorgraph.arm_errors.arm_error_covariance`).

    The poses' response to a move ``m`` of arm ``a``'s points (``w x (p - c_a)`` for a turn ``w``, ``s`` for
    a shift) is the linearised graph's solution with each of the arm's reprojection rows ``rows`` (from
    :func:`build_graph`) moved by it: a factor's whitened Jacobian in the point is its pose block's
    translation columns (``p`` enters as ``R p + t``), so the move changes its right-hand side by
    ``-A_t m``. One elimination per arm and axis, and per shift.
    """
    n = recording.n_frames
    names = tuple(recording.keypoints)
    psms = sorted({recording.keypoints[name].psm for name in names})
    frames, keypoints = np.array([row[1] for row in rows]), np.array([row[2] for row in rows])
    points = np.stack([recording.points_ecm(name) for name in names], axis=1)[frames, keypoints]  # (M, 3)
    arms = np.array([psms.index(recording.keypoints[name].psm) for name in names])[keypoints]
    factors = [linear.at(row[0]) for row in rows]
    blocks = np.stack([factor.getA()[:, 3:6] for factor in factors])  # (M, 2, 3): rows' d residual / d point
    in_rows = np.zeros(linear.size(), dtype=bool)
    in_rows[[row[0] for row in rows]] = True
    others = gtsam.GaussianFactorGraph()
    for index in np.flatnonzero(~in_rows):
        others.push_back(linear.at(int(index)))
    unit = gtsam.noiseModel.Unit.Create(2)

    def poses_with_moves(moves: NDArray[np.float64]) -> NDArray[np.float64]:
        graph = others.clone()
        rhs = np.stack([factor.getb() for factor in factors]) - np.einsum("mij,mj->mi", blocks, moves)
        for factor, b in zip(factors, rhs, strict=True):
            graph.push_back(_with_rhs(factor, b, unit))
        solution = graph.eliminateMultifrontal(ordering, gtsam.EliminateQR).optimize()
        return np.stack([solution.at(pose_key(t)) for t in range(n)])

    base = poses_with_moves(np.zeros_like(points))
    response = np.zeros((n, 6, 2, len(psms), 3))  # frame, tangent, (turn, shift), arm, axis
    for a in range(len(psms)):
        mine = arms == a
        if not mine.any():
            continue
        lever = np.where(mine[:, None], points - points[mine].mean(axis=0), 0.0)
        for axis in range(3):
            unit_move = np.eye(3)[axis]  # rad or m: the graph is linear, so a unit move is read exactly
            response[:, :, 0, a, axis] = poses_with_moves(np.cross(unit_move, lever)) - base
            if shift_sigma_m > 0.0:
                response[:, :, 1, a, axis] = poses_with_moves(np.where(mine[:, None], unit_move, 0.0)) - base
    return arm_error_covariance(response.reshape(n, 6, -1), ARM_ROTATION_SIGMA_RAD, shift_sigma_m)


def _with_rhs(
    factor: gtsam.JacobianFactor, b: NDArray[np.float64], model: gtsam.noiseModel.Base
) -> gtsam.JacobianFactor:
    """``factor`` with the right-hand side ``b``: the same keys and (whitened) blocks."""
    keys = list(factor.keys())
    A = factor.getA()
    if len(keys) == 1:
        return gtsam.JacobianFactor(keys[0], A, b, model)
    return gtsam.JacobianFactor(keys[0], A[:, :6], keys[1], A[:, 6:], b, model)


def _joint_covariance(tree: gtsam.GaussianBayesTree, keys: list[int]) -> NDArray[np.float64]:
    """Joint marginal covariance of ``keys``, in their order, with QR throughout."""
    ordering = gtsam.Ordering()
    for key in keys:
        ordering.push_back(key)
    A, _ = tree.joint(gtsam.KeyVector(keys), gtsam.EliminateQR).jacobian(ordering)
    R_inv = np.linalg.inv(np.linalg.qr(A, mode="r"))
    return R_inv @ R_inv.T


def _marginal_covariance(tree: gtsam.GaussianBayesTree, key: int) -> NDArray[np.float64]:
    """Marginal covariance of ``key`` with QR throughout (the stiff drift chain defeats Cholesky)."""
    conditional = tree.marginalFactor(key, gtsam.EliminateQR)
    R = conditional.R()
    R_inv = np.linalg.inv(R)
    return R_inv @ R_inv.T


def _solve(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, config: BatchConfig
) -> tuple[gtsam.Values, dict[str, Any]]:
    if config.solver == "gtsam-lm":
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(config.max_iterations)
        params.setRelativeErrorTol(REL_TOL)  # the same stopping rule as ``levenberg_marquardt``
        params.setAbsoluteErrorTol(0.0)
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
        solution = optimizer.optimize()
        iterations = int(optimizer.iterations())
        info = {"iterations": iterations, "final_error": float(optimizer.error())}
        info["converged"] = iterations < config.max_iterations
    else:
        solution, info = levenberg_marquardt(graph, values, config.max_iterations)
    if not info["converged"]:
        logger.warning(
            "gtsam-batch: Levenberg-Marquardt stopped at max_iterations=%d before converging (error %.6g); "
            "raise max_iterations",
            config.max_iterations, info["final_error"],
        )  # fmt: skip
    return solution, info


def poorly_determined_warning(recording: Recording, detections: int, std_px: float) -> str:
    """The batch's word on a recording whose detections leave the hand-eye poorly determined (the window
    waits for more frames there): on 60 frames of glove-suturing a PnP of std 25 px led to a solve 130 px
    off, 3x the nominal rig's error, under a covariance 4x too small (it has no kinematic errors)."""
    return (
        f"gtsam-batch: the {detections} usable detections of recording {recording.name!r} ({recording.n_frames} "
        f"frames) determine the hand-eye poorly: {std_px:.0f} px std on reference points across the image from "
        f"the detector's noise alone, where gtsam-window waits for {MAX_START_STD_PX:g}; the estimate may be "
        "further off than the nominal rig and its covariance too small (kinematic errors come on top). Record "
        "more frames with the instruments moving through the view"
    )


def _initial_pose(
    recording: Recording, config: BatchConfig
) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]] | None, float, dict[str, Any]]:
    """The start: a pose ``(4, 4)``, the arm corrections' initial values (``{psm: (3,)}`` m, None for
    zeros), their prior sigma (m, 0 = no correction) and the start's diagnostics.

    Robust PnP over every usable detection, checked against the nominal rig (no acceptance limit: the
    graph that follows sees the same detections). With two arms or more the pose and the arms' shifts are
    also fitted jointly from it (as the window's arm correction starts), under the correction's sigma or,
    without it, the guesses' 2 mm: how far apart the arms are (``arm_disagreement_mm``; uncorrected, the
    test over the recording's runs of 300 frames, ``arm_disagreement_chi2``:
    :func:`~handeye_opt.factorgraph.arm_correction.recording_samples`). Uncorrected arms apart beyond
    chance or more than 10 mm turn the correction on at 2 mm (``psm_correction_auto``); without that, arms
    more than 10 mm apart are warned of. With the correction the joint fit is the start (``init_joint_fit``),
    from the nominal rig when no single pose is within the nominal check (arms centimetres apart).
    """
    g = config.graph
    names = tuple(recording.keypoints)
    points_by_keypoint = [recording.points_ecm(k) for k in names]
    points = np.concatenate(points_by_keypoint)
    # the test's lag acts through these (central differences, as the time offset's)
    velocities = np.concatenate([central_velocities(p, recording.time) for p in points_by_keypoint])
    pixels = np.concatenate([recording.keypoints[k].pixels for k in names])
    confidence = np.concatenate([recording.keypoints[k].confidence for k in names])
    psms = tuple(dict.fromkeys(recording.keypoints[k].psm for k in names))
    arm = np.concatenate([np.full(recording.n_frames, psms.index(recording.keypoints[k].psm)) for k in names])
    frame = np.tile(np.arange(recording.n_frames), len(names))
    counts = FrameCounts()
    use = usable_detections(points, pixels, confidence, g.min_confidence, counts, recording.camera.image_size)
    counts.used = int(use.sum())
    problems = unusable_data(counts.as_dict(), recording.camera.image_size)
    detected = int(np.isfinite(pixels).all(axis=1).sum())
    points, pixels, sigmas, arm = points[use], pixels[use], detection_sigmas(g, confidence[use]), arm[use]
    velocities = velocities[use]
    frame = frame[use]
    if not len(points):
        raise DegenerateMotionError(
            f"gtsam-batch: recording {recording.name!r} ({recording.n_frames} frames) has no usable detections "
            f"({detected} detected, none within the image with confidence >= min_confidence "
            f"{g.min_confidence:g} and kinematics in reach); nothing to fit the hand-eye to"
            + ("; " + "; ".join(problems) if problems else ": add the detector's output (handeye-opt import dlc) "
               "or lower min_confidence")
        )  # fmt: skip
    if len(points) >= 3:
        require_spread(points, f"gtsam-batch on recording {recording.name!r}")
    T_nominal = nominal_transform(recording.scope_axis_ecm, config.nominal_roll_rad)
    init = pnp_initialisation(
        points, pixels, sigmas, recording.camera, T_nominal=T_nominal, max_deviation_rad=config.nominal_tolerance_rad
    )
    info: dict[str, Any] = {
        "init_joint_fit": False, "arm_disagreement_mm": None, "arm_disagreement_chi2": None,
        "arm_disagreement_residual_px": None,
        "psm_correction_auto_on": False, "init_std_px": None if init is None else round(init.std_px, 2),
    }  # fmt: skip
    if init is not None and not init.accepted:
        logger.warning(poorly_determined_warning(recording, int(use.sum()), init.std_px))
    # with one arm its shift is a translation of the hand-eye: nothing to correct, as in the window
    sigma_m = config.psm_correction_sigma_m if len(psms) >= 2 else 0.0
    corrected = sigma_m > 0.0
    # not with the time offset, as in the window: the test allows for a lag to first order about zero, about a
    # frame (a 150 ms lag turned the window's on for 3 of 10 synthetic recordings, the batch's for 0 of 6)
    auto = not corrected and config.psm_correction_auto and not g.estimate_offset
    fit, difference_mm = None, math.nan
    pose_covariance = np.diag(np.asarray(g.prior_sigmas) ** 2)
    T_start = init.T_cam_ecm if init is not None else T_nominal  # the joint fit's and the test's
    if len(psms) >= 2 and (init is not None or corrected or auto):
        lean = LeanCamera.from_camera(recording.camera)
        fit_sigma_m = sigma_m if corrected else UNCORRECTED_ARM_SIGMA_M
        arms = ArmCorrectionFilter(len(psms), ArmCorrectionConfig(fit_sigma_m, 0.0, 0.0), lean, g.robust, g.robust_k)
        fit = arms.joint_fit(
            T_start, pose_covariance, ArmDetections(points, arm, pixels, sigmas), T_nominal=T_nominal,
            max_deviation_rad=config.nominal_tolerance_rad,
        )  # fmt: skip
    if fit is not None:
        difference_mm = info["arm_disagreement_mm"] = largest_difference_mm(fit.shifts)
        chi2_value = math.nan  # not tested
        if not corrected:
            # over the whole recording in segments of 300 frames, a pose and a drift each (one velocity
            # would not follow a drift that turns over a recording). From the nominal rig where no PnP pose
            # was within its tolerance, as the joint fit: arms centimetres apart keep a PnP from it, but so
            # may a lag of the video, which the test allows for
            segments = [
                SampleSegment(T_start, ArmDetections(points[i], arm[i], pixels[i], sigmas[i], velocities[i]),
                              recording.time[frame[i]])
                for i in recording_samples(frame)
            ]  # fmt: skip
            drift = arms.segmented_test(
                segments, pose_covariance, T_nominal=T_nominal, max_deviation_rad=config.nominal_tolerance_rad
            )
            if drift is None:
                logger.debug("gtsam-batch: the start's test of the arms' disagreement found no fit")
            else:
                chi2_value = drift.chi2
                info["arm_disagreement_chi2"] = round(chi2_value, 1)
                info["arm_disagreement_residual_px"] = drift.residual_px(g.sigma_px)
                # the 10 mm rule too is the test's, with the lag and drift allowed for: on 120 frames of the
                # synthetic rig a 40 ms lag put the arms 10.2 mm apart in the joint fit (chi-square 0.7)
                difference_mm = largest_difference_mm(drift.fit.shifts)
        if (
            not corrected
            and auto
            and disagreement_calls_for_correction(difference_mm, chi2_value, arms.degrees_of_freedom)
        ):
            corrected, sigma_m = True, UNCORRECTED_ARM_SIGMA_M
            info["psm_correction_auto_on"] = True
            log_auto_correction(logger, "gtsam-batch", difference_mm, sigma_m)
        elif not corrected and config.psm_correction_auto and g.estimate_offset:  # off for the time offset
            warning = offset_disagreement_warning("gtsam-batch", difference_mm, chi2_value, arms.degrees_of_freedom)
            if warning is not None:
                logger.warning(warning)
        elif not corrected and difference_mm > DISAGREEMENT_WARNED_MM:
            logger.warning(disagreement_warning("gtsam-batch", difference_mm))
    if corrected and fit is not None:  # the graph's own model, where a PnP on disagreeing arms is biased
        info["init_joint_fit"] = True
        return fit.T_cam_ecm, dict(zip(psms, fit.shifts, strict=True)), sigma_m, info
    if init is not None:
        return init.T_cam_ecm, None, sigma_m, info
    if problems:
        raise DegenerateMotionError(f"gtsam-batch on recording {recording.name!r}: {'; '.join(problems)}")
    tested = ""
    if auto and info["arm_disagreement_chi2"] is not None:  # the automatic correction looked, and stayed off
        tested = (
            f" (the automatic correction's test, from the nominal rig with a lag and a drift allowed for, put the "
            f"arms {difference_mm:.1f} mm apart at chi-square {info['arm_disagreement_chi2']:g}: within chance and "
            f"within {DISAGREEMENT_WARNED_MM:g} mm)"
        )
    raise DegenerateMotionError(  # the test, and so `tested`, runs with two arms or more only
        f"recording {recording.name!r}: no PnP pose of the hand-eye fits its {int(use.sum())} usable "
        f"detections within {np.degrees(config.nominal_tolerance_rad):.0f} deg of the nominal rig; record "
        "more frames with the instruments moving through the view, lower min_confidence, set "
        f"nominal_roll_deg / nominal_tolerance_deg for a camera mounted differently{setup_joint_advice(len(psms))}"
        f"{tested}"
    )
