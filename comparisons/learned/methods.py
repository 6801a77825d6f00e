"""The learned methods as registry entries: ``lstm`` (the seed paper) and ``lstm-fixed`` (its predecessor)."""

from __future__ import annotations

import logging
from typing import Any, ClassVar

import numpy as np

from handeye_opt.camera import Camera
from handeye_opt.errors import MissingStreamError, ParameterError
from handeye_opt.methods.base import FrameEstimate, OnlineMethod, Param, StreamSpec
from handeye_opt.recording import Frame, Recording

from .checkpoint import TrainedModel, camera_signature, load_model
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
            "stale_frames": 0,
            "non_finite_kinematics": 0,
            "non_finite_outputs": 0,
        }
        self._last_time: float | None = None
        self._last_pose: dict[str, np.ndarray] = {}
        self._warned_outlying = False
        self.camera_as_trained = trained_on(spec.camera, model.cameras)
        if self.camera_as_trained is False:
            trained = ", ".join(f"{int(c[0])}x{int(c[1])} fx {c[2]:.0f}" for c in model.cameras)
            logger.warning(
                "method %s: the model was trained on another camera (%s) than this stream's (%dx%d fx %.0f); a "
                "learned hand-eye belongs to the rig it was trained on: train on recordings of this one",
                method, trained, *spec.camera.image_size, spec.camera.K[0, 0],
            )  # fmt: skip
        missing = [psm for psm in self.psms if psm not in spec.psms]
        if missing:
            raise MissingStreamError(
                f"method {method}: the model was trained on {', '.join(self.psms)} but the stream has no "
                f"kinematics for {', '.join(missing)}"
            )

    def update(self, frame: Frame) -> FrameEstimate:
        """Step the network with this frame; faulty frames hold the estimate and are counted, never raise.

        A frame without an image, a frame whose time does not advance (out of order, duplicated), or
        one whose output would not be finite, leaves the state as it was; a non-finite PSM pose is
        replaced by that PSM's last finite pose (the step is skipped if there is none yet).
        """
        predicted = self.predictor.T_cam_ecm
        if frame.image is None:
            self.faults["frames_without_image"] += 1
            return FrameEstimate(T_cam_ecm=predicted, T_cam_ecm_predicted=predicted)
        if self._last_time is not None and not frame.time > self._last_time:
            self.faults["stale_frames"] += 1
            return FrameEstimate(T_cam_ecm=predicted, T_cam_ecm_predicted=predicted)
        poses = []
        for psm in self.psms:
            T = np.asarray(frame.T_ecm_psm[psm], dtype=np.float64)
            if np.isfinite(T).all():
                self._last_pose[psm] = T
            else:
                self.faults["non_finite_kinematics"] += 1
                T = self._last_pose.get(psm)
                if T is None:
                    return FrameEstimate(T_cam_ecm=predicted, T_cam_ecm_predicted=predicted)
            poses.append(T)
        state = self.predictor.state()
        T_cam_ecm = self.predictor.step(frame.image, np.stack(poses))
        if not np.isfinite(T_cam_ecm).all():
            self.faults["non_finite_outputs"] += 1
            self.predictor.restore(state)
            return FrameEstimate(T_cam_ecm=predicted, T_cam_ecm_predicted=predicted)
        self._last_time = frame.time
        return FrameEstimate(T_cam_ecm=T_cam_ecm, T_cam_ecm_predicted=predicted)

    def diagnostics(self) -> dict[str, Any]:
        cfg = self.predictor.config
        outlying = self.predictor.outlying_fraction
        if outlying > OUTLYING_WARNED and not self._warned_outlying:
            self._warned_outlying = True
            logger.warning(
                "method %s: %.0f %% of the inputs lie beyond %g training sigmas: these frames or kinematics are "
                "unlike the training recordings' (another session, scene or lighting); the learned hand-eye "
                "is not to be trusted on them",
                self.method, 100 * outlying, OUTLYING_SIGMAS,
            )  # fmt: skip
        return {
            "outlying_inputs": round(outlying, 4),
            "frames": self.predictor.frames_seen,
            **self.faults,
            "trained_method": cfg.method,
            "image_size": list(cfg.image_size),
            "hidden_size": cfg.hidden_size,
            "robot_net": bool(cfg.robot_net),
            "camera_as_trained": self.camera_as_trained,
        }


class LstmMethod(OnlineMethod):
    """The seed paper's LSTM: a per-frame hand-eye from images and kinematics (needs a trained model)."""

    name: ClassVar[str] = "lstm"
    family: ClassVar[str] = "learned"
    summary: ClassVar[str] = "seed paper's LSTM (images + kinematics -> per-frame hand-eye); needs a trained model"
    requires: ClassVar[tuple[str, ...]] = ("kinematics", "keypoints", "images")
    needs_training: ClassVar[bool] = True
    params: ClassVar[dict[str, Param]] = {
        "model": Param(None, "trained model file (.pt) from `handeye-opt train`", type=str),
    }

    def _model_path(self, params: dict[str, Any]) -> str:
        path = params.get("model")
        if not path:
            raise ParameterError(
                f"method {self.name} needs a trained model: pass --param model=MODEL.pt "
                f"(train one with `handeye-opt train --method {self.name} --train REC.h5 ... -o MODEL.pt`)"
            )
        return str(path)

    def check(self, recording: Recording, params: dict[str, Any]) -> None:
        self._model_path(params)
        super().check(recording, params)

    def session(self, spec: StreamSpec, params: dict[str, Any]) -> LearnedSession:
        return LearnedSession(load_model(self._model_path(params), method=self.name), spec, self.name)


class LstmFixedMethod(LstmMethod):
    """The predecessor's LSTM: the same network trained assuming one hand-eye per sequence (no ``L_diff``)."""

    name: ClassVar[str] = "lstm-fixed"
    summary: ClassVar[str] = "predecessor LSTM trained with a constant hand-eye per sequence; needs a trained model"
