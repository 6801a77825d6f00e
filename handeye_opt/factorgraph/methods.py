"""The registered methods ``gtsam-window`` (online fixed-lag smoother) and ``gtsam-batch`` (LM, whole recording)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from ..errors import DegenerateMotionError, ParameterError
from ..estimate import Estimate
from ..methods.base import Method, OnlineMethod, Param, StreamSpec, parse_bool
from ..recording import Recording
from .arm_correction import DISAGREEMENT_ARM_FRAMES, ArmCorrectionConfig, setup_joint_advice
from .batch import SOLVERS, BatchConfig, solve_batch
from .change import ChangeConfig
from .factors import ROBUST_KERNELS
from .graph import GraphConfig, unusable_data
from .initialise import UNCORRECTED_ARM_SIGMA_M
from .motion_model import MOTION_MODELS, RandomWalk, SmoothDrift
from .prequential import StaticChoiceConfig
from .window import FACTORIZATIONS, INITIALISERS, SMOOTHERS, WindowConfig, WindowSession

MAX_PSM_CORRECTION_SIGMA_MM = 100.0
"""The largest prior sigma of the arm correction (mm): setup-joint errors are centimetres; beyond this the
prior no longer holds the shifts to a kinematic error (1e6 mm gave shifts of 45 mm and a hand-eye 52 mm off)."""

COMMON_PARAMS: dict[str, Param] = {
    "sigma_px": Param(20.0, "residual scale at confidence 1, px (sigma_px / sqrt(confidence) per detection): "
                      "detector noise plus kinematic errors at the tips; 2.5 for exact kinematics", float,
                      minimum=1e-3),
    "robust": Param("cauchy", "robust kernel of the reprojection factors", str, choices=ROBUST_KERNELS),
    "robust_k": Param(0.0, "kernel width in sigmas; 0 = 95 % efficiency (cauchy 2.3849, huber 1.345)", float,
                      minimum=0.0),
    "min_confidence": Param(0.1, "detections below this confidence are dropped (and counted)", float,
                            minimum=0.0, maximum=1.0),
    "z_sigma_deg": Param(5.0, "optical-axis prior sigma, deg, applied once (total weight fixed); 0 = off", float,
                         minimum=0.0),
    "motion_model": Param("smooth", "hand-eye motion: random-walk, or smooth (velocity state)", str,
                          choices=MOTION_MODELS),
    "q_rot": Param(2e-4, "random-walk rotation noise, rad/sqrt(s)", float, minimum=0.0),
    "q_trans": Param(2e-5, "random-walk translation noise, m/sqrt(s)", float, minimum=0.0),
    "a_rot": Param(1e-5, "smooth-drift rotation acceleration noise, rad/s^1.5", float, minimum=0.0),
    "a_trans": Param(5e-6, "smooth-drift translation acceleration noise, m/s^1.5", float, minimum=0.0),
    "j_rot": Param(3e-5, "smooth-drift pose jitter (random-walk part), rad/sqrt(s)", float, minimum=0.0),
    "j_trans": Param(3e-6, "smooth-drift pose jitter (random-walk part), m/sqrt(s)", float, minimum=0.0),
    "v_rot": Param(1e-3, "smooth-drift prior on the initial rotation rate, rad/s", float, minimum=1e-9),
    "v_trans": Param(1e-3, "smooth-drift prior on the initial translation rate, m/s", float, minimum=1e-9),
    "prior_deg": Param(10.0, "weak prior on the first pose: rotation sigma, deg", float, minimum=1e-6),
    "prior_mm": Param(50.0, "weak prior on the first pose: translation sigma, mm", float, minimum=1e-6),
    "nominal_roll_deg": Param(180.0, "nominal rig's roll about the optical axis, deg (180: dVRK ISI camera)", float,
                              minimum=-360.0, maximum=360.0),
    "nominal_tolerance_deg": Param(30.0, "a PnP initialisation further than this from the nominal rig's rotation is "
                                   "rejected (a flipped solution), deg; 180 = no check", float, minimum=0.0,
                                   maximum=180.0),
    "time_offset": Param(False, "estimate a constant video-to-kinematics time offset", parse_bool),
    "offset_sigma_ms": Param(100.0, "prior sigma of the time offset, ms", float, minimum=1e-3),
    "psm_correction_auto": Param(True, "with psm_correction_mm=0: turn the arm correction on (2 mm) when a test "
                                 "of the arms (the window's at its start, then on each of up to 10 runs of 300 "
                                 "frames with detections; the batch's over its recording in such runs) puts them "
                                 "apart beyond chance (false alarm 1e-3) or more than 10 mm; the covariance "
                                 "carries the arms' turns about their centres at 1 deg and their shifts at 2 mm per "
                                 "arm (with the correction on, their common shift, which no test sees); false "
                                 "declares the arms exact; not with time_offset (the test allows for a lag of about "
                                 "a frame only)", parse_bool),
}  # fmt: skip

WINDOW_PARAMS: dict[str, Param] = {
    "window": Param(
        30, "window length L, frames: the lag of the smoothed output; with isam2, relinearize >= 0.1 and no "
        "time_offset the causal estimate does not depend on it (linear factors marginalise exactly)", int, minimum=2,
    ),  # fmt: skip
    "smoother": Param("isam2", "fixed-lag smoother: isam2 (incremental) or batch (LM over the window)", str,
                      choices=SMOOTHERS),
    "init": Param("pnp", "initialisation: pnp over the first frames, or the nominal rig", str, choices=INITIALISERS),
    "gate_sigmas": Param(0.0, "drop detections whose innovation exceeds this many sigmas; 0 = off", float,
                         minimum=0.0),
    "change_check_frames": Param(10, "change detection: check the estimate against the recent frames' detections "
                                 "every this many frames; 0 = off", int, minimum=0),
    "change_window_frames": Param(30, "change detection: frames of recent detections a check fits one pose to", int,
                                  minimum=2),
    "change_checks": Param(2, "change detection: failed checks in a row that declare a change and restart the "
                           "smoother from the recent pose", int, minimum=1),
    "change_false_alarm": Param(1e-6, "change detection: probability that a check's Mahalanobis distance exceeds "
                                "its chi-square(6) threshold with no change", float, minimum=1e-15, maximum=0.5),
    "change_inlier_fraction": Param(0.25, "change detection: a check fails only when fewer than this fraction of "
                                    "the recent detections were inliers (4 sigma) of the window's prediction", float,
                                    minimum=0.0, maximum=1.0),
    "static_choice": Param(True, "run a static hand-eye beside the motion model and output it while it predicts "
                           "each incoming frame's detections as well (3 standard errors); off with time_offset",
                           parse_bool),
    "static_horizon_s": Param(5.0, "static choice: time constant of the prediction scores' weighting, s", float,
                              minimum=1e-3),
    "psm_correction_mm": Param(0.0, "estimate the arms' relative kinematic shift (ECM frame) online under a "
                               "zero-mean prior of this sigma per arm, mm, and correct each frame's points by it; "
                               "0 = off; needs two arms (see the docs: the keypoints, placed with the shifts, and "
                               "the hand-eye come closer; needed when the arms' poses come through the setup "
                               "joints, 2-15 all work there)",
                               float, minimum=0.0, maximum=MAX_PSM_CORRECTION_SIGMA_MM),
    "relinearize": Param(0.1, "iSAM2 relinearisation threshold (tangent units: rad, m); from 0.1 up the "
                         "reprojection factors enter linearised at the prediction (iSAM2 never relinearised them "
                         "there), below it they stay nonlinear", float, minimum=0.0),
    "factorization": Param("auto", "iSAM2 elimination: auto (qr for the smooth model, cholesky for the random "
                           "walk), cholesky (faster; qr is used after it reports an indeterminate system), qr",
                           str, choices=FACTORIZATIONS),
    **COMMON_PARAMS,
    # on recordings with kinematic errors the apparent hand-eye moves with the instruments, not smoothly:
    # the random walk follows it better (presets, see the docs); smooth is the model of a true slow drift
    "motion_model": Param("random-walk", "hand-eye motion: random-walk, or smooth (velocity state)", str,
                          choices=MOTION_MODELS),
}  # fmt: skip

BATCH_PARAMS: dict[str, Param] = {
    "solver": Param("lm", "lm (Levenberg-Marquardt over GTSAM's linear algebra) or gtsam-lm (GTSAM's optimizer; "
                    "same answer, slow with Python factors)", str, choices=SOLVERS),
    "max_iterations": Param(100, "Levenberg-Marquardt iteration limit", int, minimum=1),
    "covariance": Param(True, "compute per-frame marginal covariances", parse_bool),
    "psm_correction_mm": Param(0.0, "estimate a constant 3-D shift of each arm's kinematic points (ECM frame) "
                               "under a zero-mean prior of this sigma, mm; 0 = off; needs two arms (see the docs: "
                               "the keypoints, placed with the shifts, and the hand-eye come closer)", float,
                               minimum=0.0, maximum=MAX_PSM_CORRECTION_SIGMA_MM),
    "select_drift": Param(True, "choose the smooth model's acceleration noise among 0.2, 1, 5 times a_rot/a_trans "
                          "by held-out (odd frames) robust reprojection cost", parse_bool),
    "serial_correlation": Param(True, "scale the detections' share of the covariance by the residuals' long-run "
                                "variance ratio over 3 s (serially correlated kinematic errors: 15-42 on the "
                                "presets, 1 for independent noise); false takes the detections as independent",
                                parse_bool),
    **COMMON_PARAMS,
    # the offline solve sees every frame, so its drift model can be as stiff as the drift is smooth
    # (a constant truth then reaches the Cramer-Rao bound); no jitter is needed with QR elimination
    "a_rot": Param(3e-6, "smooth-drift rotation acceleration noise, rad/s^1.5", float, minimum=0.0),
    "a_trans": Param(1e-6, "smooth-drift translation acceleration noise, m/s^1.5", float, minimum=0.0),
    "j_rot": Param(0.0, "smooth-drift pose jitter (random-walk part), rad/sqrt(s)", float, minimum=0.0),
    "j_trans": Param(0.0, "smooth-drift pose jitter (random-walk part), m/sqrt(s)", float, minimum=0.0),
}  # fmt: skip


def graph_config(params: Mapping[str, Any]) -> GraphConfig:
    """The factors' settings from resolved method parameters (SI units)."""
    if params["motion_model"] == "smooth":
        motion = SmoothDrift(
            params["a_rot"], params["a_trans"], params["v_rot"], params["v_trans"], params["j_rot"], params["j_trans"]
        )
        if params["a_rot"] <= 0 or params["a_trans"] <= 0:
            raise ParameterError("motion_model=smooth needs a_rot > 0 and a_trans > 0 (acceleration noise)")
    else:
        motion = RandomWalk(params["q_rot"], params["q_trans"])
        if params["q_rot"] <= 0 or params["q_trans"] <= 0:
            raise ParameterError("motion_model=random-walk needs q_rot > 0 and q_trans > 0 (process noise)")
    return GraphConfig(
        sigma_px=params["sigma_px"],
        robust=params["robust"],
        robust_k=params["robust_k"] or None,
        min_confidence=params["min_confidence"],
        axis_sigma_rad=math.radians(params["z_sigma_deg"]),
        motion=motion,
        prior_sigmas=np.array([math.radians(params["prior_deg"])] * 3 + [params["prior_mm"] * 1e-3] * 3),
        estimate_offset=params["time_offset"],
        offset_sigma_s=params["offset_sigma_ms"] * 1e-3,
    )


class GtsamWindowMethod(OnlineMethod):
    """Online fixed-lag smoother (iSAM2 by default) over the last L frames' hand-eye poses."""

    name: ClassVar[str] = "gtsam-window"
    family: ClassVar[str] = "online factor graph"
    summary: ClassVar[str] = "fixed-lag smoother over per-frame Pose3 with robust reprojection and motion factors"
    requires: ClassVar[tuple[str, ...]] = ("keypoints", "kinematics")
    params: ClassVar[Mapping[str, Param]] = WINDOW_PARAMS

    def session(self, spec: StreamSpec, params: dict[str, Any]) -> WindowSession:
        config = WindowConfig(
            graph=graph_config(params),
            window=params["window"],
            smoother=params["smoother"],
            init=params["init"],
            gate_sigmas=params["gate_sigmas"],
            relinearize_threshold=params["relinearize"],
            factorization=params["factorization"],
            nominal_roll_rad=math.radians(params["nominal_roll_deg"]),
            nominal_tolerance_rad=math.radians(params["nominal_tolerance_deg"]),
            change=ChangeConfig(
                check_frames=params["change_check_frames"],
                window_frames=params["change_window_frames"],
                consecutive_checks=params["change_checks"],
                false_alarm=params["change_false_alarm"],
                collapse_fraction=params["change_inlier_fraction"],
            ),
            static_choice=StaticChoiceConfig(params["static_horizon_s"]) if params["static_choice"] else None,
            arm_correction=(
                ArmCorrectionConfig(params["psm_correction_mm"] * 1e-3, params["q_rot"], params["q_trans"])
                if params["psm_correction_mm"] > 0
                else None
            ),
            auto_arm_correction=(
                ArmCorrectionConfig(UNCORRECTED_ARM_SIGMA_M, params["q_rot"], params["q_trans"])
                if params["psm_correction_auto"] and params["psm_correction_mm"] == 0
                else None
            ),
        )
        return WindowSession(spec, config)

    def fit(self, recording: Recording, params: dict[str, Any]) -> Estimate:
        """Replay the recording through a session; a session that never started is an error, not a result."""
        estimate = super().fit(recording, params)
        diagnostics = estimate.diagnostics
        if diagnostics["init_frame"] is None or diagnostics["detections_used"] == 0:
            raise DegenerateMotionError(_never_started(recording, diagnostics, params))
        return estimate


class GtsamBatchMethod(Method):
    """Levenberg-Marquardt over the whole recording with the same factors as ``gtsam-window``."""

    name: ClassVar[str] = "gtsam-batch"
    family: ClassVar[str] = "offline factor graph"
    summary: ClassVar[str] = "Levenberg-Marquardt over every frame's Pose3: the smoother's offline reference"
    requires: ClassVar[tuple[str, ...]] = ("keypoints", "kinematics")
    params: ClassVar[Mapping[str, Param]] = BATCH_PARAMS

    def fit(self, recording: Recording, params: dict[str, Any]) -> Estimate:
        config = BatchConfig(
            graph=graph_config(params),
            solver=params["solver"],
            max_iterations=params["max_iterations"],
            covariance=params["covariance"],
            select_drift=params["select_drift"],
            psm_correction_sigma_m=params["psm_correction_mm"] * 1e-3,
            psm_correction_auto=params["psm_correction_auto"],
            serial_correlation=params["serial_correlation"],
            nominal_roll_rad=math.radians(params["nominal_roll_deg"]),
            nominal_tolerance_rad=math.radians(params["nominal_tolerance_deg"]),
        )
        result = solve_batch(recording, config)
        n = recording.n_frames
        return Estimate(
            method=self.name,
            T_cam_ecm=result.T_cam_ecm,
            latency_s=np.full(n, result.elapsed_s / max(n, 1)),
            online=False,
            covariance=result.covariance,
            psm_correction_m=(
                None
                if result.psm_correction_m is None
                else {psm: np.broadcast_to(shift, (n, 3)) for psm, shift in result.psm_correction_m.items()}
            ),
            recording=recording.name,
            params=params,
            diagnostics=result.diagnostics,
        )


def _never_started(recording: Recording, diagnostics: Mapping[str, Any], params: Mapping[str, Any]) -> str:
    """Why ``gtsam-window`` has no estimate of ``recording`` but its start guess, and what to try."""
    used, low = diagnostics["detections_used"], diagnostics["dropped_low_confidence"]
    if diagnostics["detections"] == 0:
        return (
            f"gtsam-window: recording {recording.name!r} ({recording.n_frames} frames) has no detections of its "
            "keypoints, so nothing to fit the hand-eye to; add the detector's output (handeye-opt import dlc)"
        )
    reasons = [
        f"{used} of its {diagnostics['detections']} detections usable ({low} below min_confidence "
        f"{params['min_confidence']:g})",
        *unusable_data(diagnostics, recording.camera.image_size),
        f"{diagnostics['init_attempts']} PnP starts tried, {diagnostics['init_refused_nominal']} of them beyond "
        f"{params['nominal_tolerance_deg']:g} deg of the nominal rig",
    ]
    one_instrument = _one_instrument_in_view(recording, params["min_confidence"])
    if one_instrument is not None:
        reasons.append(one_instrument)
    arms = (
        setup_joint_advice(len({keypoint.psm for keypoint in recording.keypoints.values()}))
        if diagnostics["init_refused_nominal"] and recording.n_frames >= WindowConfig.init_max_frames
        else ""
    )
    return (
        f"gtsam-window never started on recording {recording.name!r} ({recording.n_frames} "
        f"frame{'' if recording.n_frames == 1 else 's'}): "
        f"{'; '.join(reasons)}; its output would be the nominal rig. Record more frames with the instruments "
        "moving through the view, lower min_confidence, set nominal_roll_deg / nominal_tolerance_deg for a "
        f"camera mounted differently{arms}"
    )


def _one_instrument_in_view(recording: Recording, min_confidence: float) -> str | None:
    """Why no PnP start was accepted where only one instrument has detections in ``DISAGREEMENT_ARM_FRAMES``
    or more of the start's buffer (the last ``init_max_frames`` frames): one tip's track leaves the pose to
    15-30 px there (glove-suturing seed 17, psm2 out of view from frame 100 on), where the start wants
    10 px; what to do instead. None where two or more instruments (or none) do."""
    frames_buffered = min(recording.n_frames, WindowConfig.init_max_frames)
    buffered = slice(recording.n_frames - frames_buffered, None)
    in_view: dict[str, NDArray[np.bool_]] = {}
    for keypoint in recording.keypoints.values():
        seen = keypoint.detected[buffered] & (keypoint.confidence[buffered] >= min_confidence)
        in_view[keypoint.psm] = in_view.get(keypoint.psm, np.zeros_like(seen)) | seen
    frames = {psm: int(seen.sum()) for psm, seen in sorted(in_view.items())}
    if sum(count >= DISAGREEMENT_ARM_FRAMES for count in frames.values()) != 1:
        return None
    counts = ", ".join(f"{psm} in {count}" for psm, count in frames.items())
    return (
        f"only one instrument in view in {DISAGREEMENT_ARM_FRAMES} or more of the last {frames_buffered} frames "
        f"({counts}), and one tip's track seldom determines the pose well enough to start: set init=nominal to "
        "start from the nominal rig, or solve it offline with gtsam-batch"
    )
