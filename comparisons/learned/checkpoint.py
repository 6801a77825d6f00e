"""Trained models and their files: configuration, normalisation statistics, weights, history, a kind/version tag."""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from handeye_opt.atomic import atomic_write
from handeye_opt.camera import Camera
from handeye_opt.errors import ParameterError, RecordingFormatError

from .config import TrainConfig
from .network import HandEyeNetwork

KIND = "handeye-opt learned hand-eye model"
VERSION = 1


class CheckpointError(RecordingFormatError):
    """A model file is missing, not a handeye-opt model, of another version, or trained for another method."""


@dataclass(eq=False)
class TrainedModel:
    """A trained network with its configuration and training history.

    ``history`` holds per-epoch lists (``loss``, ``z``, ``proj``, ``diff``, ``val_px``, ``lr_handeye``),
    ``val_px_nominal`` the validation reprojection error of the nominal hand-eye, ``train_s`` the time.
    ``cameras`` are the training recordings' cameras (:func:`camera_signature` each): a learned hand-eye
    belongs to the rig it was trained on.
    """

    network: HandEyeNetwork
    history: dict[str, Any] = field(default_factory=dict)
    cameras: list[list[float]] = field(default_factory=list)

    @property
    def config(self) -> TrainConfig:
        return self.network.config

    def save(self, path: str | os.PathLike) -> Path:
        """Write the model file atomically (see :func:`save_model`)."""
        return save_model(self, path)


def camera_signature(camera: Camera) -> list[float]:
    """What a model records of a training camera: ``[width, height, fx, fy, cx, cy]`` (px)."""
    K = camera.K
    return [float(v) for v in (*camera.image_size, K[0, 0], K[1, 1], K[0, 2], K[1, 2])]


def save_model(model: TrainedModel, path: str | os.PathLike) -> Path:
    """Write ``model`` to ``path`` (``.pt``) atomically; it loads with ``torch.load(weights_only=True)``."""
    stats = {name: model.network.get_buffer(name).clone() for name in _STATS}
    payload = {
        "kind": KIND,
        "version": VERSION,
        "method": model.config.method,
        "config": model.config.to_dict(),
        "stats": stats,
        "state_dict": {k: v.clone() for k, v in model.network.state_dict().items()},
        "history": model.history,
        "cameras": model.cameras,
    }
    payload["digest"] = _digest(payload)
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    try:  # what cannot be read back is not written
        torch.load(io.BytesIO(buffer.getvalue()), weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"{path}: the model holds a value a model file cannot ({_first_line(exc)})") from None
    target = Path(path)
    with atomic_write(target, suffix=".pt") as tmp:
        tmp.write_bytes(buffer.getvalue())
    return target


def _first_line(exc: Exception) -> str:
    """An exception's first line without terminal colour codes, at most 200 characters."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc)).strip()
    return (text.splitlines()[0] if text else type(exc).__name__)[:200]


_STATS = ("image_mean", "image_std", "kinematics_mean", "kinematics_std", "tips_mean", "tips_std")


def _digest(payload: dict[str, Any]) -> str:
    """SHA-256 of the configuration and every tensor: a damaged file is refused, never silently used."""
    h = hashlib.sha256(json.dumps(payload["config"], sort_keys=True).encode())
    for group in ("stats", "state_dict"):
        for name in sorted(payload[group]):
            tensor = payload[group][name]
            h.update(f"{group}/{name}/{tuple(tensor.shape)}/{tensor.dtype}".encode())
            h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _is_hdf5(path: Path) -> bool:
    """Whether the file has an HDF5 superblock where HDF5 looks: at 0, 512, 1024, 2048, ... (after a userblock)."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        offset = 0
        while offset + len(HDF5_SIGNATURE) <= size:
            fh.seek(offset)
            if fh.read(len(HDF5_SIGNATURE)) == HDF5_SIGNATURE:
                return True
            offset = max(512, 2 * offset)
    return False


def load_model(path: str | os.PathLike, method: str | None = None) -> TrainedModel:
    """Read a model file written by :func:`save_model` (``weights_only``: tensors and plain values only).

    Raises :class:`CheckpointError` naming the file if it is absent, not a model of this kind and
    version, or (with ``method``) trained for a different method.
    """
    p = Path(path)
    if p.is_dir():
        raise CheckpointError(f"{p}: a folder, not a model file; pass the .pt `handeye-opt train` wrote")
    if not p.is_file():
        raise CheckpointError(f"{p}: no such model file; train one with `handeye-opt train ... -o {p.name}`")
    if _is_hdf5(p):
        raise CheckpointError(
            f"{p}: an HDF5 file (a recording or an estimate?), not a model; pass the .pt `handeye-opt train` wrote"
        )
    try:
        payload = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # on arbitrary bytes torch's unpickler raises anything (UnpicklingError, KeyError, ...)
        if "weights_only" in str(exc):
            reason = "it holds more than tensors and plain values"
        else:  # a bare "[Errno 22] Invalid argument" or a number says nothing on its own
            reason = f"truncated, damaged or another format (torch's reader: {type(exc).__name__}: {_first_line(exc)})"
        raise CheckpointError(
            f"{p}: not a handeye-opt model file (a .pt written by `handeye-opt train`): {reason}"
        ) from None
    if not isinstance(payload, dict) or payload.get("kind") != KIND:
        kind = payload.get("kind") if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"{p}: not a handeye-opt learned model (kind {kind!r}, expected {KIND!r})")
    if payload.get("version") != VERSION:
        raise CheckpointError(
            f"{p}: model file version {payload.get('version')!r}, this handeye-opt reads version {VERSION}; "
            "retrain with `handeye-opt train`"
        )
    try:
        if payload.get("digest") != _digest(payload):
            raise CheckpointError(f"{p}: checksum mismatch: the model file was modified or damaged after it was saved")
        config = TrainConfig.from_dict(payload["config"])
        network = HandEyeNetwork(config, payload["stats"])
        network.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, ParameterError) as exc:
        raise CheckpointError(f"{p}: damaged model file ({type(exc).__name__}: {str(exc)[:200]})") from None
    if payload.get("method") != config.method:
        raise CheckpointError(
            f"{p}: damaged model file (method {payload.get('method')!r} but settings for {config.method!r}); retrain"
        )
    if method is not None and config.method != method:
        raise CheckpointError(
            f"{p}: model was trained for method {config.method!r}, not {method!r}; use --method {config.method}"
        )
    if not all(torch.isfinite(v).all() for v in network.state_dict().values() if v.is_floating_point()):
        raise CheckpointError(f"{p}: the weights are not finite (the training diverged); retrain with lower rates")
    network.eval()
    return TrainedModel(network, _history(payload, p), _cameras(payload, p))


def _history(payload: dict[str, Any], path: Path) -> dict[str, Any]:
    """The file's training history (``{}`` if it has none); another kind of value is a damaged file."""
    history = payload.get("history", {})
    if not isinstance(history, dict):
        raise CheckpointError(f"{path}: damaged model file (history {history!r:.60}, expected a dict); retrain")
    return history


def _cameras(payload: dict[str, Any], path: Path) -> list[list[float]]:
    """The file's training cameras (:func:`camera_signature` each; ``[]`` in a file written before the field).

    Outside the checksum, which covers what files of this version hold, so checked here: a damaged entry is
    a :class:`CheckpointError`, never a wrong or unknown camera.
    """
    cameras = payload.get("cameras", [])
    if not isinstance(cameras, list) or not all(_is_camera(entry) for entry in cameras):
        raise CheckpointError(
            f"{path}: damaged model file (cameras {cameras!r:.100}, expected [[width, height, fx, fy, cx, cy], "
            "...] px); retrain with `handeye-opt train`"
        )
    return [[float(v) for v in entry] for entry in cameras]


def _is_camera(entry: Any) -> bool:
    """``[width, height, fx, fy, cx, cy]``: a whole positive size, positive focal lengths, finite numbers."""
    if not isinstance(entry, list) or len(entry) != 6:
        return False
    if not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in entry):
        return False
    width, height, fx, fy, _, _ = entry
    return min(width, height, fx, fy) > 0 and float(width).is_integer() and float(height).is_integer()
