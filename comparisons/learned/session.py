"""A stream through a trained network: the session the learned methods open (it loads torch)."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

import numpy as np

from handeye_opt.camera import Camera
from handeye_opt.errors import MissingStreamError, ValidationError
from handeye_opt.geometry import ORTHONORMAL_TOL, check_transforms
from handeye_opt.methods.base import FrameEstimate, StreamSpec
from handeye_opt.recording import PLAUSIBLE_REACH_M, Frame, check_metres

from .checkpoint import TrainedModel, camera_signature
from .data import check_image
from .inference import OUTLYING_SIGMAS, OnlinePredictor

logger = logging.getLogger(__name__)

OUTLYING_WARNED = 0.05
"""A share of inputs beyond 10 training sigmas above this is warned of: the recording is unlike the training data."""
CAMERA_TOLERANCE = 0.05
"""Focal lengths (relative) and principal point (fraction of the image) within which a camera is the training rig's."""


def trained_on(camera: Camera, cameras: list[list[float]]) -> bool | None:
    """Whether ``camera`` is one of a model's training cameras (:func:`camera_signature` s); None: unknown."""
    if not cameras:
        return None
    w, h, fx, fy, cx, cy = camera_signature(camera)
    for tw, th, tfx, tfy, tcx, tcy in cameras:
        if (tw, th) == (w, h) and abs(fx / tfx - 1) <= CAMERA_TOLERANCE and abs(fy / tfy - 1) <= CAMERA_TOLERANCE:
            if abs(cx - tcx) <= CAMERA_TOLERANCE * w and abs(cy - tcy) <= CAMERA_TOLERANCE * h:
                return True
    return False


class LearnedSession:
    """One stream through a trained network: the LSTM state is carried from frame to frame.

    The prediction for frame t (``T_cam_ecm_predicted``) is the network's output after frame t-1 (the
    nominal hand-eye for the first frame); ``T_cam_ecm`` is its output after frame t.
    """

    def __init__(self, model: TrainedModel, spec: StreamSpec, method: str) -> None:
        self.predictor = OnlinePredictor(model)
        self.psms = model.config.psms
        self.method = method
        self.faults = {
            "frames_without_image": 0,
            "times_not_increasing": 0,
            "non_finite_kinematics": 0,
            "non_finite_outputs": 0,
        }
        self._last_time: float | None = None
        self._last_pose: dict[str, np.ndarray] = {}
        self._poses_checked: set[str] = set()
        self._image_size = spec.image_size  # (width, height) px; the first image's if the spec has none
        self._warned_outlying = False
        self._warned_time = False
        self.warnings: list[str] = []  # what the diagnostics' "warnings" hold (compare's report shows them)
        self.camera_as_trained = trained_on(spec.camera, model.cameras)
        if self.camera_as_trained is False:
            trained = ", ".join(f"{int(c[0])}x{int(c[1])} fx {c[2]:.0f}" for c in model.cameras)
            width, height = spec.camera.image_size
            self._warn(
                f"method {method}: the model was trained on another camera ({trained}) than this stream's "
                f"({width}x{height} fx {spec.camera.K[0, 0]:.0f}); a learned hand-eye belongs to the rig it was "
                "trained on: train on recordings of this one"
            )
        missing = [psm for psm in self.psms if psm not in spec.psms]
        if missing:
            raise MissingStreamError(
                f"method {method}: the model was trained on {', '.join(self.psms)} but the stream has no "
                f"kinematics for {', '.join(missing)}"
            )

    def update(self, frame: Frame) -> FrameEstimate:
        """Step the network with this frame; a faulty frame is counted, a malformed one raises.

        A frame without an image, or one whose output would not be finite, leaves the state as it was;
        a non-finite PSM pose is replaced by that PSM's last finite pose (the step is skipped if there is
        none yet). A frame whose time does not advance (the clock stepped back, a repeated or NaN stamp) is
        used and counted (``times_not_increasing``, warned of once): the network steps on frame order, not on
        time. A frame that is malformed for this stream raises :class:`ValidationError`: an image that is
        not uint8, not ``(H, W)`` (or ``(H, W, 3)``) or not the stream's size, a PSM pose missing or not
        ``(4, 4)``, and (checked on each PSM's first finite pose only, as these checks cost tens of
        microseconds) a pose that is not rigid or in millimetres.
        """
        if not isinstance(frame, Frame):
            raise ValidationError(
                f"update takes a handeye_opt.Frame, not {type(frame).__name__}: iterate Recording.frames(images=True)"
            )
        predicted = self.predictor.T_cam_ecm
        if frame.image is None:
            self.faults["frames_without_image"] += 1
            return FrameEstimate(T_cam_ecm=predicted, T_cam_ecm_predicted=predicted)
        image = check_image(frame.image, f"frame {frame.index}: image", self._image_size)
        if isinstance(frame.time, bool) or not isinstance(frame.time, float | int | np.floating | np.integer):
            raise ValidationError(f"frame {frame.index}: time {frame.time!r}, expected a number (s)")
        poses = []
        for psm in self.psms:
            T = self._pose(frame, psm)
            if np.isfinite(T).all():
                if psm not in self._poses_checked:
                    self._check_first_pose(frame, psm, T)
                self._last_pose[psm] = T
            else:
                self.faults["non_finite_kinematics"] += 1
                T = self._last_pose.get(psm)
                if T is None:
                    return FrameEstimate(T_cam_ecm=predicted, T_cam_ecm_predicted=predicted)
            poses.append(T)
        if self._image_size is None:
            self._image_size = (image.shape[1], image.shape[0])
        state = self.predictor.state()
        T_cam_ecm = self.predictor.step(image, np.stack(poses))
        if not np.isfinite(T_cam_ecm).all():
            self.faults["non_finite_outputs"] += 1
            self.predictor.restore(state)
            return FrameEstimate(T_cam_ecm=predicted, T_cam_ecm_predicted=predicted)
        self._count_time(frame)
        return FrameEstimate(T_cam_ecm=T_cam_ecm, T_cam_ecm_predicted=predicted)

    def _pose(self, frame: Frame, psm: str) -> np.ndarray:
        """The frame's ``T_ecm_psm (4, 4)`` of ``psm`` as float64; absent or of another shape raises."""
        try:
            T = frame.T_ecm_psm[psm]
        except (KeyError, TypeError):
            has = ", ".join(frame.T_ecm_psm) if isinstance(frame.T_ecm_psm, Mapping) else "none"
            raise ValidationError(
                f"frame {frame.index}: no T_ecm_psm for {psm!r} (the frame has {has or 'none'}); the session was "
                f"opened for {', '.join(self.psms)}, and every frame carries each one's pose (NaN for a missed "
                "reading, which holds that PSM's last pose)"
            ) from None
        try:
            T = np.asarray(T, dtype=np.float64)
        except (TypeError, ValueError):
            T = None
        if T is None or T.shape != (4, 4):
            shape = "not numeric" if T is None else f"shape {T.shape}"
            raise ValidationError(
                f"frame {frame.index}: T_ecm_psm[{psm!r}] {shape}, expected (4, 4): a homogeneous transform, m"
            )
        return T

    def _check_first_pose(self, frame: Frame, psm: str, T: np.ndarray) -> None:
        """Refuse ``psm``'s first finite pose if it is not rigid or in millimetres, as ``Recording.validate``."""
        name = f"frame {frame.index}: T_ecm_psm[{psm!r}]"
        check_transforms(T, name, tol=ORTHONORMAL_TOL, single=True)
        check_metres(T[None, :3, 3], name, PLAUSIBLE_REACH_M["T_ecm_psm"])
        self._poses_checked.add(psm)

    def _count_time(self, frame: Frame) -> None:
        """Count (and warn of, once) a stepped frame whose time does not advance past the last stepped one's."""
        time = frame.time
        if self._last_time is not None and not time > self._last_time:
            self.faults["times_not_increasing"] += 1
            if not self._warned_time:
                self._warned_time = True
                logger.warning(
                    "method %s: frame %d: time %r s does not advance past the previous frame's %r s (the clock "
                    "stepped back, or a repeated or NaN stamp); the network steps on frame order, so the frame is "
                    "used and counted in times_not_increasing",
                    self.method, frame.index, time, self._last_time,
                )  # fmt: skip
        if time == time:  # not NaN: the next frame is compared with this one
            self._last_time = time

    def diagnostics(self) -> dict[str, Any]:
        cfg = self.predictor.config
        outlying = self.predictor.outlying_fraction
        if outlying > OUTLYING_WARNED and not self._warned_outlying:
            self._warned_outlying = True
            self._warn(
                f"method {self.method}: {100 * outlying:.0f} % of the inputs lie beyond {OUTLYING_SIGMAS:g} training "
                "sigmas: these frames or kinematics are unlike the training recordings' (another session, scene or "
                "lighting); the learned hand-eye is not to be trusted on them"
            )
        return {
            "outlying_inputs": round(outlying, 4),
            "frames": self.predictor.frames_seen,
            **self.faults,
            "trained_method": cfg.method,
            "image_size": list(cfg.image_size),
            "hidden_size": cfg.hidden_size,
            "robot_net": bool(cfg.robot_net),
            "camera_as_trained": self.camera_as_trained,
            "warnings": list(self.warnings),
        }

    def _warn(self, message: str) -> None:
        """Log ``message`` once and keep it for the diagnostics."""
        logger.warning(message)
        self.warnings.append(message)
