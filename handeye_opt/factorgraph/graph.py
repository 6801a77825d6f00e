"""Per-frame factors of the hand-eye graph: which detections enter, with what noise, and the counts.

Shared by the streaming window and the whole-recording batch so both build the same graph.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from ..recording import PLAUSIBLE_REACH_M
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


PLAUSIBLE_POINT_DISTANCE_M = PLAUSIBLE_REACH_M["T_ecm_psm"]
"""A kinematic point further than this from the ECM (m) is not an instrument the endoscope sees (a
glitch, or millimetres): the recordings' bound on ``T_ecm_psm`` translations."""

IMAGE_MARGIN_FRACTION = 0.02
"""A detection more than this fraction of the image diagonal outside the image is not one of this camera
(a glitch, another resolution, normalised coordinates)."""

LONGEST_FRAME_INTERVAL_S = 86400.0
"""A frame interval beyond a day is a broken stamp, replaced by the nominal interval."""


@dataclass
class FrameCounts:
    """Detections seen, used and dropped (by reason), accumulated over frames."""

    detections: int = 0
    used: int = 0
    missed: int = 0
    low_confidence: int = 0
    non_finite_kinematics: int = 0
    outside_image: int = 0
    implausible_kinematics: int = 0
    gated: int = 0
    frames_without_detections: int = 0

    def as_dict(self) -> dict[str, Any]:
        out = {
            "detections": self.detections,
            "detections_used": self.used,
            "detections_missed": self.missed,
            "dropped_low_confidence": self.low_confidence,
            "dropped_non_finite_kinematics": self.non_finite_kinematics,
            "dropped_outside_image": self.outside_image,
            "dropped_implausible_kinematics": self.implausible_kinematics,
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
    image_size: tuple[int, int],
) -> NDArray[np.bool_]:
    """Mask ``(K,)`` of detections to use: the pixel finite and within the ``(width, height)`` image (to
    :data:`IMAGE_MARGIN_FRACTION`), the confidence finite and >= threshold, the point finite and within
    :data:`PLAUSIBLE_POINT_DISTANCE_M` of the ECM. Each dropped detection is counted by its first reason."""
    centre, reach = _image_bounds(image_size)
    inside = (np.abs(pixels - centre) <= reach).all(axis=1)  # False for NaN, as the comparisons below
    conf_ok = confidence >= min_confidence
    near = (points_ecm * points_ecm).sum(axis=1) <= PLAUSIBLE_POINT_DISTANCE_M**2
    use = inside & conf_ok & near
    for i in np.flatnonzero(~use).tolist():  # a drop (a miss, most often): its first reason, per detection
        u, v = pixels[i].tolist()
        if not (math.isfinite(u) and math.isfinite(v)):
            counts.missed += 1
        elif not inside[i]:
            counts.outside_image += 1
        elif not conf_ok[i]:
            counts.low_confidence += 1
        elif not all(map(math.isfinite, points_ecm[i].tolist())):
            counts.non_finite_kinematics += 1
        else:
            counts.implausible_kinematics += 1
    return use


@functools.lru_cache(maxsize=8)
def _image_bounds(image_size: tuple[int, int]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The image's centre ``(2,)`` px and the half-extents ``(2,)`` px a detection may lie within."""
    width, height = image_size
    margin = IMAGE_MARGIN_FRACTION * math.hypot(width, height)
    return np.array([width / 2.0, height / 2.0]), np.array([width / 2.0 + margin, height / 2.0 + margin])


def unusable_data(counts: dict[str, Any], image_size: tuple[int, int]) -> list[str]:
    """What dropped more detections than were used (``counts``: :meth:`FrameCounts.as_dict`, or diagnostics
    holding it), with its likely cause: pixels outside the image, or kinematic points out of reach."""
    used = counts["detections_used"]
    problems = []
    outside = counts["dropped_outside_image"]
    if outside > used:
        problems.append(
            f"{outside} detections lie outside the camera's {image_size[0]}x{image_size[1]} image ({used} used): "
            "are they pixels of another resolution? Give the camera the detector ran on"
        )
    far = counts["dropped_implausible_kinematics"]
    if far > used:
        problems.append(
            f"{far} kinematic points lie beyond {PLAUSIBLE_POINT_DISTANCE_M:g} m of the ECM ({used} used): are they "
            "in millimetres? points_ecm and T_ecm_psm are in metres"
        )
    return problems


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
    """``dt`` if positive and at most :data:`LONGEST_FRAME_INTERVAL_S`, else ``nominal_dt``; the flag
    says whether it was replaced."""
    if 0 < dt <= LONGEST_FRAME_INTERVAL_S:
        return dt, False
    return nominal_dt, True
