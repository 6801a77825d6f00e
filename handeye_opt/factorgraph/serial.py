"""The reprojection residuals' serial correlation: by how much a recording's detections are worth less
than independent ones.

The graph takes each detection's error as independent of the next frame's. Kinematic errors that no
factor models (backlash, the shaft's sag, what joint offsets leave after the shifts and turns) move
slowly with the arms, so each keypoint's residuals stay correlated over seconds: on the presets the
lag-1 autocorrelation is 0.6-0.7 and still 0.1-0.4 at one second, against 0.00 +- 0.02 for the
synthetic rig's independent noise. An estimate that averages many frames then has the variance of
independent detections times the long-run variance ratio

    tau = 1 + 2 sum_{k=1..L} (1 - k / (L + 1)) rho_k

(Newey and West's Bartlett-weighted estimator; ``rho_k`` the residuals' autocorrelation at lag ``k``,
pooled over keypoints and image axes, each track's mean removed). ``gtsam-batch`` scales the
detections' share of its covariance by it (``docs/methods/gtsam.md``, *Serial correlation*).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..recording import Recording
from .graph import GraphConfig, detection_sigmas
from .time_offset import shifted_points

CORRELATION_WINDOW_S = 3.0
"""The longest lag (s) of the long-run variance ratio: the arms' errors decorrelate within 1-3 s on the
presets (their autocorrelation crosses zero between 1 and 2 s)."""

OUTLIER_SCALES = 4.0
"""Residuals beyond this many robust scales (the residual norms' median over that of a 2-D standard
normal, ``sqrt(2 ln 2)``) are left out as outliers."""


def track_residuals(
    recording: Recording,
    config: GraphConfig,
    T_cam_ecm: NDArray[np.float64],
    rows: list[tuple[int, int, int]],
    corrections: dict[str, NDArray[np.float64]] | None = None,
    time_offset_s: float = 0.0,
) -> NDArray[np.float64]:
    """Each keypoint track's whitened residuals ``(K, N, 2)`` at the poses ``T_cam_ecm (N, 4, 4)`` for the
    graph's reprojection factors ``rows`` (``(index, frame, keypoint)``, from
    :func:`~handeye_opt.factorgraph.batch.build_graph`), with the arms' ``corrections`` ``{psm: (3,)}`` m and
    the video's ``time_offset_s`` applied as the factors apply them; NaN where the graph has no factor,
    behind the camera, or an outlier (:data:`OUTLIER_SCALES`)."""
    names = tuple(recording.keypoints)
    points = np.stack([recording.points_ecm(name) for name in names], axis=1)  # (N, K, 3)
    if config.estimate_offset:
        points, _ = shifted_points(points, recording.time, time_offset_s)
    if corrections is not None:
        points = points + np.stack([corrections[recording.keypoints[name].psm] for name in names])
    frames, keypoints = (np.array([row[i] for row in rows], dtype=np.intp) for i in (1, 2))
    tracks = np.full((len(names), recording.n_frames, 2), np.nan)
    if not len(frames):
        return tracks
    T = T_cam_ecm[frames]
    p_cam = np.einsum("nij,nj->ni", T[:, :3, :3], points[frames, keypoints]) + T[:, :3, 3]
    pixels = np.stack([recording.keypoints[name].pixels for name in names], axis=1)[frames, keypoints]
    confidence = np.stack([recording.keypoints[name].confidence for name in names], axis=1)[frames, keypoints]
    front = p_cam[:, 2] > 0.0
    whitened = (recording.camera.project(p_cam[front]) - pixels[front]) / detection_sigmas(config, confidence[front])[
        :, None
    ]
    tracks[keypoints[front], frames[front]] = whitened
    norms = np.linalg.norm(tracks, axis=2)
    if np.isfinite(norms).any():
        scale = float(np.nanmedian(norms)) / math.sqrt(2.0 * math.log(2.0))
        tracks[norms > OUTLIER_SCALES * scale] = np.nan
    return tracks


def long_run_variance_ratio(tracks: NDArray[np.float64], max_lag: int) -> float:
    """``tau`` (at least 1) of residual tracks ``(K, N, 2)`` (NaN where absent) over lags 1 to ``max_lag``
    frames: 1 for independent residuals, ``(1 + rho) / (1 - rho)`` for a long AR(1) track as ``max_lag``
    grows. 1 where no track has two residuals ``max_lag`` apart to correlate."""
    centred = tracks - np.nanmean(tracks, axis=1, keepdims=True) if np.isfinite(tracks).any() else tracks
    present = np.isfinite(centred)
    values = np.where(present, centred, 0.0)
    variance = float((values * values).sum())
    lags = min(max_lag, tracks.shape[1] - 1)
    if lags < 1 or variance <= 0.0:
        return 1.0
    ratio = 1.0
    for lag in range(1, lags + 1):
        pairs = present[:, :-lag] & present[:, lag:]
        products = float((values[:, :-lag] * values[:, lag:] * pairs).sum())
        # each pair's variance share, so that a lag with fewer pairs is not read as weaker correlation
        paired = float((0.5 * (values[:, :-lag] ** 2 + values[:, lag:] ** 2) * pairs).sum())
        if paired > 0.0:
            ratio += 2.0 * (1.0 - lag / (lags + 1)) * products / paired
    return max(ratio, 1.0)


def correlation_lags(recording: Recording) -> int:
    """:data:`CORRELATION_WINDOW_S` in frames of ``recording`` (its median frame interval)."""
    if recording.n_frames < 2:
        return 0
    return max(1, round(CORRELATION_WINDOW_S / float(np.median(np.diff(recording.time)))))
