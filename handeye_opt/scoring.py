"""The one scorer: every method's estimate is measured against the same recording in the same way.

Metrics per keypoint: reprojection error against the detections (px); with truth, against the clean
pixels (px) and the 3-D tip error in the camera frame (mm). With truth, the hand-eye's own rotation
(deg) and translation (mm) errors and the reprojection of reference points fixed in the camera frame
(px RMS; the metric of the Cramer-Rao limits, in which rotation and translation errors combine).

Causal scoring: an online estimate scores frame t with what it knew before frame t, its one-step-ahead
prediction ``T_cam_ecm_predicted[t]`` (or ``T_cam_ecm[t - 1]`` when it has none, frame 0 then unscored).

Keypoints are placed where the method places them: a method that also estimates the arms' kinematic
errors (``Estimate.psm_correction_m``) has its shifts added to the kinematic points before the
keypoint metrics; ``use_psm_correction=False`` scores its hand-eye with the kinematics as recorded. The
hand-eye's own metrics never depend on it.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ValidationError
from .estimate import Estimate
from .geometry import inverse, rotation_error, transform_points, translation_error
from .recording import Recording

logger = logging.getLogger(__name__)

DEFAULT_MIN_CONFIDENCE = 0.5
_REFERENCE_GRID = (0.2, 0.5, 0.8)


@dataclass(frozen=True)
class Stats:
    """Summary of a sample of errors (NaN-free): count, mean, std, median, p95, max, RMS."""

    n: int
    mean: float
    std: float
    median: float
    p95: float
    max: float
    rms: float

    @classmethod
    def of(cls, values: NDArray[np.float64]) -> Stats:
        v = np.asarray(values, dtype=np.float64)
        v = v[np.isfinite(v)]
        if v.size == 0:
            nan = float("nan")
            return cls(0, nan, nan, nan, nan, nan, nan)
        return cls(
            int(v.size),
            float(v.mean()),
            float(v.std()),
            float(np.median(v)),
            float(np.percentile(v, 95)),
            float(v.max()),
            float(np.sqrt(np.mean(v**2))),
        )


@dataclass(frozen=True)
class Score:
    """The scorer's result; ``to_dict()`` is what results files hold."""

    method: str
    recording: str
    causal: bool
    min_confidence: float
    frames_scored: int
    keypoints: dict[str, dict[str, Any]]
    overall: dict[str, Stats]
    handeye: dict[str, Stats] = field(default_factory=dict)
    latency_ms: Stats | None = None
    psm_corrected: bool = False
    unprojected: dict[str, int] = field(default_factory=dict)
    """Points the pixel metrics leave out, in scored frames, because the estimate puts them behind the
    camera or beyond the distortion model's range (:attr:`~handeye_opt.camera.Camera.model_radius`):
    ``keypoint_points`` (an instrument drawn back or far out of view may really be there) and
    ``reference_frames`` (frames with such a reference point: the reference points lie at the tips' depth
    in the true view, so the hand-eye is grossly wrong in those frames)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def scoring_transforms(estimate: Estimate, *, causal: bool | None = None) -> tuple[NDArray[np.float64], bool]:
    """The transform that scores each frame ``(N, 4, 4)`` (NaN rows unscored) and whether it is causal."""
    causal = estimate.online if causal is None else causal
    if not causal:
        return np.array(estimate.T_cam_ecm), False
    if estimate.T_cam_ecm_predicted is not None:
        return np.array(estimate.T_cam_ecm_predicted), True
    T = np.full_like(estimate.T_cam_ecm, np.nan)
    T[1:] = estimate.T_cam_ecm[:-1]
    return T, True


def reference_points_cam(recording: Recording) -> NDArray[np.float64]:
    """Nine reference points ``(9, 3)`` m fixed in the camera frame: a 3x3 pixel grid at the tips' depth."""
    depth = 0.12
    if recording.truth is not None and recording.truth.T_cam_ecm is not None and recording.keypoints:
        depths = [
            transform_points(recording.truth.T_cam_ecm, recording.points_ecm(name, truth=True))[:, 2]
            for name in recording.keypoints
            if recording.keypoints[name].psm in recording.truth.T_ecm_psm
        ]
        if depths:
            d = np.concatenate(depths)
            d = d[np.isfinite(d) & (d > 0)]
            if d.size:
                depth = float(np.median(d))
    w, h = recording.camera.image_size
    grid = np.array([[fx * (w - 1), fy * (h - 1)] for fy in _REFERENCE_GRID for fx in _REFERENCE_GRID])
    rays = recording.camera.undistort_points(grid, normalized=True)
    return np.column_stack([rays * depth, np.full(len(rays), depth)])


def reference_errors_px(
    T_cam_ecm: NDArray[np.float64], T_cam_ecm_true: NDArray[np.float64], recording: Recording
) -> NDArray[np.float64]:
    """Per-frame RMS reprojection error ``(N,)`` px of the reference points under ``T_cam_ecm`` vs truth
    (NaN in a frame where one of them cannot be projected: behind the camera or beyond the distortion
    model's range)."""
    return _reference_errors(T_cam_ecm, T_cam_ecm_true, recording)[0]


def _reference_errors(
    T_cam_ecm: NDArray[np.float64], T_cam_ecm_true: NDArray[np.float64], recording: Recording
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`reference_errors_px` ``(N,)`` and the frames ``(N,)`` where ``T_cam_ecm`` puts a reference point
    where it cannot be projected."""
    p_cam = reference_points_cam(recording)
    p_ecm = transform_points(inverse(T_cam_ecm_true)[:, None], p_cam[None])  # (N, R, 3)
    est = transform_points(T_cam_ecm[:, None], p_ecm).reshape(-1, 3)
    cam = recording.camera
    projectable = cam.in_model_range(est)
    est_px = cam.project(np.where(projectable[:, None], est, np.nan)).reshape(len(T_cam_ecm), -1, 2)
    errors = np.sqrt(np.mean(np.sum((est_px - cam.project(p_cam)[None]) ** 2, axis=-1), axis=1))
    return errors, ~projectable.reshape(len(T_cam_ecm), -1).all(axis=1)


def frame_errors(
    estimate: Estimate,
    recording: Recording,
    *,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    causal: bool | None = None,
    use_psm_correction: bool = True,
) -> dict[str, Any]:
    """Per-frame error arrays (NaN where a frame is not scored), the raw material of :func:`score`.

    Returns ``{"causal": bool, "psm_corrected": bool, "keypoints": {name: {"reproj_px", "reproj_clean_px",
    "tip_error_mm", "low_confidence"}}, "handeye": {"rotation_deg", "translation_mm", "reference_px"}}``,
    arrays ``(N,)``; with truth also ``"reference_unprojected" (N,)``. An estimate made on a recording of
    another name is scored with a warning.
    """
    if not isinstance(estimate, Estimate) or not isinstance(recording, Recording):
        raise ValidationError(
            f"score(estimate, recording): got ({type(estimate).__name__}, {type(recording).__name__}); "
            "pass the method's Estimate first and its Recording second"
        )
    if not 0.0 <= min_confidence <= 1.0:
        raise ValidationError(f"min_confidence={min_confidence!r}: a detector confidence, in [0, 1]")
    recording.validate()
    if estimate.n_frames != recording.n_frames:
        raise ValidationError(
            f"estimate {estimate.method!r} has {estimate.n_frames} frames but recording {recording.name!r} has "
            f"{recording.n_frames}; score an estimate on the recording it was computed on"
        )
    if estimate.recording and estimate.recording != recording.name:
        logger.warning(
            "estimate %r was made on recording %r, scored here on %r: score an estimate on the recording it "
            "was computed on", estimate.method, estimate.recording, recording.name,
        )  # fmt: skip
    T, causal = scoring_transforms(estimate, causal=causal)
    correction = psm_correction(estimate, recording) if use_psm_correction else {}
    cam = recording.camera
    truth = recording.truth
    has_truth = truth is not None and truth.T_cam_ecm is not None
    out: dict[str, Any] = {"causal": causal, "psm_corrected": bool(correction), "keypoints": {}, "handeye": {}}
    scored = np.isfinite(T).all(axis=(1, 2))
    for name, kp in recording.keypoints.items():
        p_cam = transform_points(T, placed_points_ecm(recording, name, correction))
        # beyond the distortion model's range a projection means nothing (1e24 px for a tip 100 mm off)
        in_range = scored & cam.in_model_range(p_cam)
        pixels = cam.project(np.where(in_range[:, None], p_cam, np.nan))
        low = kp.detected & (kp.confidence < min_confidence)
        use = kp.detected & ~low & in_range
        err = np.linalg.norm(pixels - kp.pixels, axis=1)
        entry = {
            "reproj_px": np.where(use, err, np.nan),
            "low_confidence": low,
            "behind_camera": scored & (p_cam[:, 2] <= 0),
            "outside_model": scored & (p_cam[:, 2] > 0) & ~in_range,
        }
        p_true = None
        if has_truth and kp.psm in truth.T_ecm_psm:
            p_true = transform_points(truth.T_cam_ecm, recording.points_ecm(name, truth=True))
            entry["tip_error_mm"] = np.where(scored, np.linalg.norm(p_cam - p_true, axis=1) * 1e3, np.nan)
        if has_truth and name in truth.keypoints:
            clean_valid = in_range if p_true is None else in_range & cam.in_model_range(p_true)
            clean = np.linalg.norm(pixels - truth.keypoints[name], axis=1)
            entry["reproj_clean_px"] = np.where(clean_valid, clean, np.nan)
        out["keypoints"][name] = entry
    if has_truth:
        T_safe = np.where(scored[:, None, None], T, np.eye(4))
        reference_px, unprojected = _reference_errors(T_safe, truth.T_cam_ecm, recording)
        out["handeye"] = {
            "rotation_deg": np.where(scored, np.degrees(rotation_error(T_safe, truth.T_cam_ecm)), np.nan),
            "translation_mm": np.where(scored, translation_error(T_safe, truth.T_cam_ecm) * 1e3, np.nan),
            "reference_px": np.where(scored, reference_px, np.nan),
        }
        out["reference_unprojected"] = scored & unprojected
    out["frames_scored"] = int(scored.sum())
    return out


def placed_points_ecm(
    recording: Recording, keypoint: str, correction: dict[str, NDArray[np.float64]]
) -> NDArray[np.float64]:
    """The keypoint's points ``(N, 3)`` m in the ECM frame where a method places them: the kinematics'
    plus its arm's shift in ``correction`` (:func:`psm_correction`), if it has one."""
    points = recording.points_ecm(keypoint)
    psm = recording.keypoints[keypoint].psm
    return points + correction[psm] if psm in correction else points


def psm_correction(estimate: Estimate, recording: Recording) -> dict[str, NDArray[np.float64]]:
    """The estimate's arm shifts ``{psm: (N, 3)}`` m (ECM frame), checked against the recording's arms;
    empty when the method corrects none."""
    correction = estimate.psm_correction_m or {}
    unknown = sorted(set(correction) - set(recording.T_ecm_psm))
    if unknown:
        raise ValidationError(
            f"estimate {estimate.method!r} corrects arms {unknown} that recording {recording.name!r} does not have "
            f"(it has {sorted(recording.T_ecm_psm)}); score an estimate on the recording it was computed on"
        )
    return correction


def score(
    estimate: Estimate,
    recording: Recording,
    *,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    causal: bool | None = None,
    use_psm_correction: bool = True,
) -> Score:
    """Score an estimate on its recording (causally if the estimate is online, unless ``causal`` says).

    Detections with confidence below ``min_confidence`` are excluded from the detection metric and
    counted. Metrics with truth need ``recording.truth``; without it they are absent. The keypoint
    metrics include the method's arm correction unless ``use_psm_correction`` is False. The latency is
    that of the frames from the method's start (:attr:`~handeye_opt.estimate.Estimate.start_frame`): an
    online method's frames before it are buffered, not estimated.
    """
    errors = frame_errors(
        estimate, recording, min_confidence=min_confidence, causal=causal, use_psm_correction=use_psm_correction
    )
    keypoints: dict[str, dict[str, Any]] = {}
    pooled: dict[str, list[NDArray]] = {}
    for name, entry in errors["keypoints"].items():
        kp = recording.keypoints[name]
        summary: dict[str, Any] = {
            "psm": kp.psm,
            "low_confidence_excluded": int(entry["low_confidence"].sum()),
            "not_detected": int((~kp.detected).sum()),
            "behind_camera": int(entry["behind_camera"].sum()),
            "outside_model": int(entry["outside_model"].sum()),
        }
        for metric in ("reproj_px", "reproj_clean_px", "tip_error_mm"):
            if metric in entry:
                summary[metric] = Stats.of(entry[metric])
                pooled.setdefault(metric, []).append(entry[metric])
        keypoints[name] = summary
    overall = {metric: Stats.of(np.concatenate(arrays)) for metric, arrays in pooled.items()}
    handeye = {metric: Stats.of(values) for metric, values in errors["handeye"].items()}
    unprojected = {"keypoint_points": sum(k["behind_camera"] + k["outside_model"] for k in keypoints.values())}
    if "reference_unprojected" in errors:
        unprojected["reference_frames"] = int(errors["reference_unprojected"].sum())
    return Score(
        method=estimate.method,
        recording=recording.name,
        causal=errors["causal"],
        min_confidence=min_confidence,
        frames_scored=errors["frames_scored"],
        keypoints=keypoints,
        overall=overall,
        handeye=handeye,
        latency_ms=Stats.of(estimate.started_latency_s * 1e3),
        psm_corrected=errors["psm_corrected"],
        unprojected=unprojected,
    )
