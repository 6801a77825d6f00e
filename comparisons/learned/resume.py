"""Resumable training: the state after each epoch (weights, optimiser, schedule, shuffling), to continue from.

A training interrupted after epoch k continues from k with the same weights, optimiser moments, learning
rate and shuffling order it would have had, so a resumed run ends with the weights of an uninterrupted one.
The state names the settings and the data it was made with; resuming with other settings (the number of
epochs aside) or other recordings is refused.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from handeye_opt.atomic import atomic_write

from .checkpoint import CheckpointError
from .config import TrainConfig
from .data import SequenceData

KIND = "handeye-opt learned training state"
VERSION = 2
"""2: the data digest covers the camera, the keypoints' offsets and instruments and the scope axis."""


@dataclass
class TrainingState:
    """Where a training stands after ``epochs_done`` epochs; the torch objects' ``state_dict`` s."""

    epochs_done: int
    network: dict[str, Any]
    optimiser: dict[str, Any]
    schedule: dict[str, Any]
    generator: torch.Tensor
    history: dict[str, Any]
    train_s: float


def state_path(model_path: str | os.PathLike) -> Path:
    """The state file kept beside a model file while it trains: ``MODEL.pt`` -> ``MODEL.pt.state``."""
    return Path(f"{model_path}.state")


_DATA_FIELDS = tuple(f.name for f in dataclasses.fields(SequenceData) if f.name != "name")
"""Every array of a :class:`SequenceData` (its ``name`` is a label, not data)."""


def data_digest(sequences: Sequence[SequenceData]) -> str:
    """SHA-256 of everything the training reads of each sequence: frames, kinematics, detections, the
    keypoints' offsets and instruments, the camera (intrinsics, distortion, image size) and the scope axis."""
    h = hashlib.sha256()
    for seq in sequences:
        for name in _DATA_FIELDS:
            array = np.ascontiguousarray(getattr(seq, name))
            h.update(f"{name}{array.shape}{array.dtype}".encode())
            h.update(array.tobytes())
    return h.hexdigest()


def _settings(config: TrainConfig) -> dict[str, Any]:
    """The settings a resumed training must share (all but the number of epochs)."""
    return {k: v for k, v in config.to_dict().items() if k != "epochs"}


def save_state(path: str | os.PathLike, state: TrainingState, config: TrainConfig, digest: str) -> None:
    """Write ``state`` atomically (``torch.save`` of tensors and plain values)."""
    payload = {
        "kind": KIND,
        "version": VERSION,
        "settings": _settings(config),
        "data": digest,
        "epochs_done": state.epochs_done,
        "network": state.network,
        "optimiser": state.optimiser,
        "schedule": state.schedule,
        "generator": state.generator,
        "history": state.history,
        "train_s": state.train_s,
    }
    with atomic_write(path, suffix=".state") as tmp:
        torch.save(payload, tmp)


def load_state(path: str | os.PathLike, config: TrainConfig, digest: str) -> TrainingState:
    """The state at ``path``, made with ``config``'s settings and data ``digest``; else :class:`CheckpointError`."""
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: no training state to resume (it is written after each epoch of a training)")
    try:
        payload = torch.load(p, map_location="cpu", weights_only=True)
    except Exception:  # torch's unpickler raises anything on foreign bytes
        payload = None
    if not isinstance(payload, dict) or payload.get("kind") != KIND or payload.get("version") != VERSION:
        raise CheckpointError(f"{p}: not a handeye-opt training state of version {VERSION}; train without --resume")
    settings = _settings(config)
    changed = sorted(k for k in settings if payload["settings"].get(k) != settings[k])
    if changed:
        was = ", ".join(f"{k}={payload['settings'].get(k)!r}" for k in changed)
        raise CheckpointError(f"{p}: made with other settings ({was}); resume with those, or train without --resume")
    if payload["data"] != digest:
        raise CheckpointError(
            f"{p}: made on other recordings (their frames, kinematics, detections, keypoints or camera differ); "
            "resume with the same --train and --val files, or train without --resume"
        )
    done = int(payload["epochs_done"])
    if done > config.epochs:
        raise CheckpointError(
            f"{p}: holds {done} epochs already, more than epochs={config.epochs}; resume with --epochs {done} "
            "or more, or train without --resume to start over"
        )
    return TrainingState(
        done,
        payload["network"],
        payload["optimiser"],
        payload["schedule"],
        payload["generator"],
        payload["history"],
        float(payload["train_s"]),
    )
