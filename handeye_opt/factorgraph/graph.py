"""Per-frame factors of the hand-eye graph: which detections enter, with what noise, and the counts.

Shared by the streaming window and the whole-recording batch so both build the same graph.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from .factors import CallbackCounters, LeanCamera, detection_model, reprojection_factor
from .motion_model import MotionModel


@dataclass(frozen=True)
class GraphConfig:
    """Everything that defines the factors (units: px, rad, m, s).

    ``axis_sigma_rad`` 0 disables the optical-axis prior; ``prior_sigmas`` (6,) is the weak prior on the
    first pose; ``offset_sigma_s`` the prior on the time offset when it is estimated.
    """

    sigma_px: float
    robust: str
    robust_k: float | None
    min_confidence: float
    axis_sigma_rad: float
    motion: MotionModel
    prior_sigmas: NDArray[np.float64]
    estimate_offset: bool = False
    offset_sigma_s: float = 0.1


@dataclass
class FrameCounts:
    """Detections seen, used and dropped (by reason), accumulated over frames."""

    detections: int = 0
    used: int = 0
    missed: int = 0
    low_confidence: int = 0
    non_finite_kinematics: int = 0
    gated: int = 0
    frames_without_detections: int = 0

    def as_dict(self) -> dict[str, Any]:
        out = {
            "detections": self.detections,
            "detections_used": self.used,
            "detections_missed": self.missed,
            "dropped_low_confidence": self.low_confidence,
            "dropped_non_finite_kinematics": self.non_finite_kinematics,
            "dropped_gated": self.gated,
            "frames_without_detections": self.frames_without_detections,
        }
        return out


def usable_detections(
    points_ecm: NDArray[np.float64],
    pixels: NDArray[np.float64],
    confidence: NDArray[np.float64],
    min_confidence: float,
    counts: FrameCounts,
) -> NDArray[np.bool_]:
    """Mask ``(K,)`` of detections to use: pixel and point finite, confidence finite and >= threshold."""
    detected = np.isfinite(pixels).all(axis=1)
    conf_ok = np.isfinite(confidence) & (confidence >= min_confidence)
    kin_ok = np.isfinite(points_ecm).all(axis=1)
    counts.missed += int((~detected).sum())
    counts.low_confidence += int((detected & ~conf_ok).sum())
    counts.non_finite_kinematics += int((detected & conf_ok & ~kin_ok).sum())
    return detected & conf_ok & kin_ok


def reprojection_factors(
    config: GraphConfig,
    camera: LeanCamera,
    key: int,
    points_ecm: NDArray[np.float64],
    pixels: NDArray[np.float64],
    confidence: NDArray[np.float64],
    counters: CallbackCounters,
    offset_key: int | None = None,
    velocities_ecm: NDArray[np.float64] | None = None,
    correction_keys: list[int] | None = None,
) -> list[gtsam.CustomFactor]:
    """One robust reprojection factor per selected detection (rows already filtered); ``correction_keys``
    gives each detection's arm-correction variable (``(K,)``, see :func:`.factors.reprojection_factor`)."""
    factors = []
    for i in range(points_ecm.shape[0]):
        model = detection_model(config.sigma_px, float(confidence[i]), config.robust, config.robust_k)
        velocity = None
        if offset_key is not None and velocities_ecm is not None:
            velocity = velocities_ecm[i] if np.isfinite(velocities_ecm[i]).all() else np.zeros(3)
        correction = None if correction_keys is None else correction_keys[i]
        factors.append(
            reprojection_factor(
                key, points_ecm[i], pixels[i], camera, model, counters, offset_key, velocity, correction
            )
        )
    return factors


def detection_sigmas(config: GraphConfig, confidence: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-detection pixel sigma ``sigma_px / sqrt(confidence)`` ``(K,)``."""
    return config.sigma_px / np.sqrt(np.maximum(confidence, 1e-6))


def safe_dt(dt: float, nominal_dt: float) -> tuple[float, bool]:
    """``dt`` if finite and positive, else ``nominal_dt``; the flag says whether it was replaced."""
    if math.isfinite(dt) and dt > 0:
        return dt, False
    return nominal_dt, True
