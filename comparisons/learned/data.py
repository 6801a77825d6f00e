"""Training data from Recordings: per-frame features, normalisation statistics, windows, batches, splits."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import torch
from numpy.typing import NDArray
from tqdm import tqdm

from handeye_opt.errors import DegenerateMotionError, MissingStreamError, ValidationError
from handeye_opt.recording import Keypoint, Recording

from .camera_torch import camera_tensors
from .config import TrainConfig

KINEMATIC_ROWS = 3
"""Rows of each ``T_ecm_psm`` fed to the network: the top 3x4 (rotation and translation), 12 numbers."""


IMAGE_FIX = "convert it with np.clip(image * 255, 0, 255).round().astype(np.uint8) if it holds grey levels in [0, 1]"
"""How to turn a float image into the uint8 grey levels images are (docs/recording-format.md)."""


def check_image(image: Any, where: str, image_size: tuple[int, int] | None = None) -> NDArray[np.uint8]:
    """``image`` as an array, checked: uint8 grey levels, ``(H, W)`` (or colour ``(H, W, 3)``), and
    ``image_size`` (width, height) px if given. Raises :class:`ValidationError` prefixed by ``where``.

    Costs well under a microsecond on an array (no copy, no pass over the pixels).
    """
    frame = np.asarray(image)
    if frame.dtype != np.uint8:
        raise ValidationError(f"{where} dtype {frame.dtype}, expected uint8 grey levels 0-255; {IMAGE_FIX}")
    if not (frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] == 3)) or min(frame.shape[:2]) == 0:
        raise ValidationError(f"{where} shape {frame.shape}, expected (H, W) grayscale (or (H, W, 3) colour)")
    if image_size is not None and (frame.shape[1], frame.shape[0]) != tuple(image_size):
        width, height = image_size
        raise ValidationError(
            f"{where} {frame.shape[1]}x{frame.shape[0]} px, but the stream's images are {width}x{height} px; "
            "feed every frame at the stream's size (open the session with a StreamSpec whose image_size is "
            "the frames')"
        )
    return frame


def image_features(image: NDArray, image_size: tuple[int, int]) -> NDArray[np.uint8]:
    """A grayscale frame ``(H, W)`` (or colour ``(H, W, 3)``) uint8 resized (INTER_AREA) to ``image_size``
    (width, height) and flattened ``(h*w,)``; another dtype is refused, never cast."""
    frame = check_image(image, "image")
    if frame.ndim == 3:
        frame = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
    small = cv2.resize(frame, tuple(image_size), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(small).reshape(-1)


def kinematic_features(T_ecm_psm: NDArray) -> NDArray[np.float32]:
    """The top 3x4 rows of each PSM pose, ``(..., P, 4, 4)`` -> ``(..., 12 P)`` (row-major, m for translation)."""
    T = np.asarray(T_ecm_psm)
    return T[..., :KINEMATIC_ROWS, :].reshape(T.shape[:-3] + (-1,)).astype(np.float32)


@dataclass(frozen=True, eq=False)
class SequenceData:
    """One recording prepared for the network (float32 except images).

    ``images (N, h*w)`` uint8, ``kinematics (N, 12 P)``, ``T_ecm_psm (N, P, 4, 4)``, ``pixels (N, K, 2)``
    px (0 where missed), ``weights (N, K)`` detector confidence (0 where missed), ``offsets (K, 3)`` m,
    ``keypoint_psm (K,)`` index into the PSMs, ``intrinsics (4,)``, ``dist (12,)``, ``camera_size (2,)``
    px (width, height), ``scope_axis (3,)`` unit, in the ECM frame.
    """

    name: str
    images: NDArray[np.uint8]
    kinematics: NDArray[np.float32]
    T_ecm_psm: NDArray[np.float32]
    pixels: NDArray[np.float32]
    weights: NDArray[np.float32]
    offsets: NDArray[np.float32]
    keypoint_psm: NDArray[np.int64]
    intrinsics: NDArray[np.float32]
    dist: NDArray[np.float32]
    camera_size: NDArray[np.float32]
    scope_axis: NDArray[np.float32]

    @property
    def n_frames(self) -> int:
        return int(self.images.shape[0])


def check_recording(recording: Recording, config: TrainConfig) -> None:
    """Raise if ``recording`` lacks a stream, instrument or keypoint the configuration uses."""
    recording.require("kinematics", "keypoints", "images", by=f"method {config.method}")
    where = f"recording {recording.name!r}" if recording.name else "the recording"
    for psm in config.psms:
        if psm not in recording.T_ecm_psm:
            raise MissingStreamError(
                f"{where} has no kinematics for {psm!r} (it has {', '.join(recording.psms)}); "
                "train with --set psms=... naming the instruments it has"
            )
    for name in config.keypoints:
        if name not in recording.keypoints:
            raise MissingStreamError(
                f"{where} has no keypoint {name!r} (it has {', '.join(recording.keypoints)}); "
                "train with --set keypoints=... naming the keypoints it has"
            )
        if recording.keypoints[name].psm not in config.psms:
            raise ValidationError(
                f"keypoint {name!r} is on {recording.keypoints[name].psm!r}, which is not among psms "
                f"{', '.join(config.psms)}"
            )


MIN_DETECTIONS = 10
"""Fewest detected keypoints (confidence > 0) each training, and each validation, recording must hold."""


def _detected(keypoint: Keypoint) -> NDArray[np.bool_]:
    """``(N,)`` whether each frame holds a detection of ``keypoint`` (finite pixels, confidence > 0)."""
    return np.isfinite(keypoint.pixels).all(axis=-1) & (keypoint.confidence > 0)


def detection_count(recording: Recording, config: TrainConfig) -> int:
    """Detections (finite pixels, confidence > 0) of ``config.keypoints`` in ``recording``: what training uses."""
    return sum(int(_detected(recording.keypoints[name]).sum()) for name in config.keypoints)


def detections_in_front(recording: Recording, config: TrainConfig) -> int:
    """Detections whose keypoint from kinematics lies ``min_depth_m`` or more in front of the camera under
    ``nominal_T_cam_ecm``: those the reprojection terms of the untrained network use."""
    T_cam_ecm = np.reshape(config.nominal_T_cam_ecm, (4, 4))
    count = 0
    for name in config.keypoints:
        kp = recording.keypoints[name]
        T_cam_psm = T_cam_ecm @ recording.T_ecm_psm[kp.psm]
        depth = T_cam_psm[:, 2, :3] @ kp.offset + T_cam_psm[:, 2, 3]
        count += int((_detected(kp) & (depth >= config.min_depth_m)).sum())
    return count


def check_trainable(recording: Recording, config: TrainConfig, role: str) -> None:
    """Refuse a ``role`` ("training" or "validation") recording that gives the training nothing: fewer than
    :data:`MIN_DETECTIONS` detections, or (training) fewer frames than one window. Reads no frame; the
    message does not name the recording (the caller does)."""
    detections = detection_count(recording, config)
    if detections < MIN_DETECTIONS:
        raise DegenerateMotionError(
            f"{detections} detected keypoints ({', '.join(config.keypoints)}), fewer than {MIN_DETECTIONS}: "
            f"nothing to {'learn from' if role == 'training' else 'validate on'}; add detections "
            "(handeye-opt import dlc) or leave the recording out"
        )
    if role == "training" and recording.n_frames < config.sequence_length:
        raise ValidationError(
            f"{recording.n_frames} frames, fewer than one training window (sequence_length="
            f"{config.sequence_length}); leave the recording out, or --set sequence_length=N"
        )


def prepare(recording: Recording, config: TrainConfig, progress: bool = False) -> SequenceData:
    """Features, poses and detections of ``recording`` for ``config`` (reads and resizes every frame).

    ``progress`` shows a tqdm bar on stderr while the frames are read.
    """
    check_recording(recording, config)
    n = recording.n_frames
    size = tuple(config.image_size)
    images = np.empty((n, size[0] * size[1]), np.uint8)
    name = recording.name or "recording"
    for i in tqdm(range(n), desc=f"read {name}", unit="frame", disable=not progress, file=sys.stderr, leave=False):
        images[i] = image_features(check_image(recording.images[i], f"recording {name!r} frame {i}: image"), size)
    T_ecm_psm = np.stack([recording.T_ecm_psm[p] for p in config.psms], axis=1)
    kps = [recording.keypoints[name] for name in config.keypoints]
    pixels = np.stack([kp.pixels for kp in kps], axis=1)
    detected = np.isfinite(pixels).all(axis=-1)
    weights = np.where(detected, np.stack([kp.confidence for kp in kps], axis=1), 0.0)
    intrinsics, dist = camera_tensors(recording.camera)
    axis = np.asarray(recording.scope_axis_ecm, dtype=np.float64)
    return SequenceData(
        name=recording.name,
        images=images,
        kinematics=kinematic_features(T_ecm_psm),
        T_ecm_psm=T_ecm_psm.astype(np.float32),
        pixels=np.where(detected[..., None], pixels, 0.0).astype(np.float32),
        weights=np.clip(weights, 0.0, 1.0).astype(np.float32),
        offsets=np.stack([kp.offset for kp in kps]).astype(np.float32),
        keypoint_psm=np.array([config.psms.index(kp.psm) for kp in kps], dtype=np.int64),
        intrinsics=intrinsics.numpy(),
        dist=dist.numpy(),
        camera_size=np.array(recording.camera.image_size, dtype=np.float32),
        scope_axis=(axis / np.linalg.norm(axis)).astype(np.float32),
    )


def tip_points(T_ecm_psm: NDArray, offsets: NDArray, keypoint_psm: NDArray) -> NDArray[np.float32]:
    """Keypoints in the ECM frame from kinematics, ``(..., P, 4, 4)`` -> ``(..., K, 3)`` m."""
    T = np.asarray(T_ecm_psm)[..., keypoint_psm, :, :]
    return (np.einsum("...kij,kj->...ki", T[..., :3, :3], offsets) + T[..., :3, 3]).astype(np.float32)


IMAGE_STD_FLOOR = 4.0
"""Least std of an image feature, grey levels: a pixel that barely varies in training (a static camera's
background) is scaled as if it varied by a sensor's noise, not blown up by its own tiny spread."""


def normalisation(sequences: Sequence[SequenceData]) -> dict[str, torch.Tensor]:
    """Per-feature mean and std over the training frames: images, kinematics, keypoints in the ECM frame.

    A kinematic feature that never varies gets std 1 (it is centred only); image features get at least
    :data:`IMAGE_STD_FLOOR`.
    """
    if not sequences:
        raise ValidationError("no training recordings: pass at least one with --train")

    def stats(arrays: list[NDArray], floor: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
        stacked = np.concatenate([a.reshape(a.shape[0], -1).astype(np.float64) for a in arrays])
        mean, std = stacked.mean(axis=0), stacked.std(axis=0)
        std = np.where(std > 1e-6 * max(1.0, float(np.abs(mean).max(initial=0.0))), std, 1.0)
        std = np.maximum(std, floor)
        return torch.tensor(mean, dtype=torch.float32), torch.tensor(std, dtype=torch.float32)

    image_mean, image_std = stats([s.images for s in sequences], IMAGE_STD_FLOOR)
    kin_mean, kin_std = stats([s.kinematics for s in sequences])
    tip_mean, tip_std = stats([tip_points(s.T_ecm_psm, s.offsets, s.keypoint_psm) for s in sequences])
    return {
        "image_mean": image_mean,
        "image_std": image_std,
        "kinematics_mean": kin_mean,
        "kinematics_std": kin_std,
        "tips_mean": tip_mean,
        "tips_std": tip_std,
    }


def windows(sequences: Sequence[SequenceData], length: int, stride: int) -> NDArray[np.int64]:
    """``(W, 2)`` rows ``(sequence index, first frame)`` of every full window of ``length`` frames.

    A sequence shorter than one window is refused, naming it: it would add nothing to train on.
    """
    if not sequences:
        raise ValidationError("no training recordings: pass at least one with --train")
    for seq in sequences:
        if seq.n_frames < length:
            raise ValidationError(
                f"recording {seq.name!r}: {seq.n_frames} frames, fewer than one training window "
                f"(sequence_length={length}); leave it out, or --set sequence_length=N"
            )
    rows = [(i, start) for i, s in enumerate(sequences) for start in range(0, s.n_frames - length + 1, stride)]
    return np.array(rows, dtype=np.int64)


def sequence_tensors(seq: SequenceData) -> dict[str, torch.Tensor]:
    """A whole sequence as a batch of one (``(1, N, ...)``), as :func:`batch` lays it out."""
    return batch([seq], np.array([[0, 0]]), seq.n_frames)


def batch(sequences: Sequence[SequenceData], rows: NDArray[np.int64], length: int) -> dict[str, torch.Tensor]:
    """Stack windows ``rows`` (from :func:`windows`) into tensors with a leading batch dimension B.

    Keys: ``images (B, S, h*w)`` (grey levels as float), ``kinematics (B, S, 12 P)``, ``T_ecm_psm
    (B, S, P, 4, 4)``, ``pixels (B, S, K, 2)``, ``weights (B, S, K)``, ``offsets (B, K, 3)``,
    ``keypoint_psm (K,)``, ``intrinsics (B, 4)``, ``dist (B, 12)``, ``camera_size (B, 2)``, ``scope_axis (B, 3)``.
    """

    def stack(field: str) -> torch.Tensor:
        arrays = [getattr(sequences[i], field)[s : s + length] for i, s in rows]
        return torch.from_numpy(np.stack(arrays))

    def per_window(field: str) -> torch.Tensor:
        return torch.from_numpy(np.stack([getattr(sequences[i], field) for i, _ in rows]))

    psm_index = {tuple(sequences[i].keypoint_psm) for i, _ in rows}
    if len(psm_index) != 1:
        raise ValidationError("recordings disagree on which instrument carries each keypoint")
    return {
        "images": stack("images").to(torch.float32),
        "kinematics": stack("kinematics"),
        "T_ecm_psm": stack("T_ecm_psm"),
        "pixels": stack("pixels"),
        "weights": stack("weights"),
        "offsets": per_window("offsets"),
        "keypoint_psm": torch.from_numpy(sequences[rows[0][0]].keypoint_psm),
        "intrinsics": per_window("intrinsics"),
        "dist": per_window("dist"),
        "camera_size": per_window("camera_size"),
        "scope_axis": per_window("scope_axis"),
    }


def split_recordings(recordings: Sequence[Recording], val_fraction: float) -> tuple[list[Recording], list[Recording]]:
    """Hold out the last ``val_fraction`` of every recording: ``(train parts, validation parts)``."""
    train, val = [], []
    for rec in recordings:
        cut = int(round(rec.n_frames * (1.0 - val_fraction)))
        if cut < 2 or rec.n_frames - cut < 2:
            raise ValidationError(
                f"recording {rec.name!r} has {rec.n_frames} frames, too few to hold out {val_fraction:.0%} "
                "for validation; pass --val recordings instead"
            )
        train.append(rec[:cut])
        val.append(rec[cut:])
    return train, val
