"""The training configuration of the learned methods: every size, weight and schedule, with the paper's defaults."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NoReturn

import numpy as np

from handeye_opt.errors import ParameterError, ValidationError
from handeye_opt.geometry import check_transforms
from handeye_opt.methods.base import parse_bool

METHODS = ("lstm", "lstm-fixed")
"""``lstm``: the seed paper (per-frame hand-eye, L_diff, robot calibration network); ``lstm-fixed``: its
predecessor (one hand-eye per sequence, no L_diff, no robot calibration network)."""

ISI_TO_OPENCV = (-1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
"""``T_opencv_isi = diag(-1, -1, 1, 1)`` row by row: the dVRK camera frame (x left, y up) in OpenCV's."""


@dataclass(frozen=True)
class TrainConfig:
    """How a learned hand-eye model is built and trained (defaults: the seed paper, CPU-sized images).

    Parameters
    ----------
    method : {"lstm", "lstm-fixed"}
        The paper's loss (per-frame hand-eye, ``L_diff``) or its predecessor's (one hand-eye per sequence);
        given by name, never as an override (:meth:`with_overrides` refuses it).
    image_size : (int, int)
        (width, height) px the grayscale frames are resized to (INTER_AREA) before flattening; the
        paper uses (640, 360), the CPU default is (32, 18).
    sequence_length, stride : int
        Training windows of ``sequence_length`` frames taken every ``stride`` frames.
    batch_size : int
        Windows per optimiser step.
    hidden_size, lstm_layers : int
        The LSTM's state size and depth.
    head_sizes : (int, int)
        Widths of the hand-eye head's first two fully connected layers (the third outputs 9 numbers:
        6D rotation and translation of ``T_ecm_cam``).
    robot_net : bool or None
        Use the robot calibration network; ``None`` means yes for ``lstm``, no for ``lstm-fixed``.
    robot_sizes : (int, int)
        Widths of the robot calibration network's first two layers (the paper: 64, 64).
    leaky_slope : float
        Negative slope of every LeakyReLU.
    loss_weights : (float, float, float)
        ``(c1, c2, c3)`` of ``c1 L_z + c2 L_proj + c3 L_diff`` (the paper: 100, 1.0, 0.75); >= 0, and not
        all zero among the terms the method's loss uses.
    lr_handeye, lr_robot : float
        Adam learning rates of the hand-eye network (LSTM + head) and the robot calibration network.
    lr_decay, lr_decay_every : float, int
        Both rates are multiplied by ``lr_decay`` (in (0, 1]) every ``lr_decay_every`` epochs.
    epochs : int
    seed, threads : int
        Seed of initialisation and shuffling (one torch takes, :data:`SEEDS`); torch CPU threads (results
        are reproducible for a fixed number of threads).
    max_correction_m, max_correction_6d : float
        Bounds (tanh) of the robot calibration network's per-PSM correction: translation, m, and the
        offset added to the identity's 6D vector.
    nominal_T_cam_ecm : 16 floats
        The hand-eye the network starts from (row-major 4x4); default the dVRK's ISI-to-OpenCV flip.
    min_depth_m : float
        Points nearer than this (m, below :data:`MAX_MIN_DEPTH_M`) to the camera plane are left out of the
        reprojection terms.
    psms : tuple of str
        Instruments whose poses enter the network (the paper: PSM1 and PSM2).
    keypoints : tuple of str
        Keypoints in the reprojection losses; empty means ``<psm>_tip`` for each PSM.
    val_fraction : float
        Fraction at the end of each training recording held out when no validation recordings are given.
    """

    method: str = "lstm"
    image_size: tuple[int, int] = (32, 18)
    sequence_length: int = 32
    stride: int = 32
    batch_size: int = 8
    hidden_size: int = 64
    lstm_layers: int = 1
    head_sizes: tuple[int, int] = (128, 64)
    robot_net: bool | None = None
    robot_sizes: tuple[int, int] = (64, 64)
    leaky_slope: float = 0.01
    loss_weights: tuple[float, float, float] = (100.0, 1.0, 0.75)
    lr_handeye: float = 1e-4
    lr_robot: float = 1e-3
    lr_decay: float = 0.75
    lr_decay_every: int = 10
    epochs: int = 50
    seed: int = 0
    threads: int = 1
    max_correction_m: float = 0.003
    max_correction_6d: float = 0.05
    nominal_T_cam_ecm: tuple[float, ...] = ISI_TO_OPENCV
    min_depth_m: float = 0.005
    psms: tuple[str, ...] = ("psm1", "psm2")
    keypoints: tuple[str, ...] = ()
    val_fraction: float = 0.2

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # numpy numbers and arrays as Python's (a model file holds only those)
            object.__setattr__(self, f.name, _plain(getattr(self, f.name)))
        if not isinstance(self.method, str) or self.method not in METHODS:
            _fail(self, "method", f"choose one of {', '.join(METHODS)}")
        _check_integers(self)
        _check_rates_and_bounds(self)
        _check_loss_weights(self)
        _check_nominal(self)
        _check_names(self)
        if self.robot_net is not None and not isinstance(self.robot_net, bool):
            _fail(self, "robot_net", "must be True, False or None (on for lstm, off for lstm-fixed)")
        if self.robot_net is None:
            object.__setattr__(self, "robot_net", self.method == "lstm")
        if not self.keypoints:
            object.__setattr__(self, "keypoints", tuple(f"{psm}_tip" for psm in self.psms))

    @property
    def per_frame(self) -> bool:
        """Whether the loss lets the hand-eye change within a sequence (``lstm``) or holds it (``lstm-fixed``)."""
        return self.method == "lstm"

    def to_dict(self) -> dict[str, Any]:
        """Plain ``str``/``int``/``float``/``bool``/``list`` values (what a ``weights_only`` checkpoint can hold)."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {key: list(v) if isinstance(v, tuple) else v for key, v in values.items()}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> TrainConfig:
        """The inverse of :meth:`to_dict`; unknown keys are an error naming them."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ParameterError(f"unknown training setting {unknown[0]!r}; settings: {', '.join(sorted(names))}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})

    def with_overrides(self, overrides: Mapping[str, Any], option: str = "--set ") -> TrainConfig:
        """A copy with ``overrides`` applied; strings (``--set key=value``) are parsed by the field's type.

        Pairs are written ``32x18`` or ``32,18``; lists ``psm1,psm2``; booleans ``true/false``. Errors name
        a setting as ``option`` + key (``--set epochs``; compare's ``--train-set lstm.epochs``).
        """
        if "method" in overrides:
            raise ParameterError(
                f"{option}method: the method is not a training setting; choose it with train --method "
                "lstm|lstm-fixed (compare: --methods lstm-fixed, its settings as --train-set lstm-fixed.KEY=VALUE)"
            )
        values = self.to_dict()
        if "psms" in overrides and "keypoints" not in overrides:
            values["keypoints"] = []  # the new instruments' tips
        for key, raw in overrides.items():
            if key not in values:
                raise ParameterError(f"{option}{key}: unknown training setting; settings: {', '.join(sorted(values))}")
            values[key] = _parse(key, raw, getattr(self, key), option)
        return TrainConfig.from_dict(values)


_NAME_LISTS = ("psms", "keypoints")
_COUNTS = (
    "sequence_length",
    "stride",
    "batch_size",
    "hidden_size",
    "lstm_layers",
    "epochs",
    "lr_decay_every",
    "threads",
)
_PAIRS = ("image_size", "head_sizes", "robot_sizes")
_POSITIVE = ("lr_handeye", "lr_robot", "max_correction_m", "max_correction_6d")
SEEDS = (-(2**63), 2**64)
"""The seeds torch takes: ``SEEDS[0] <= seed < SEEDS[1]``."""
MAX_MIN_DEPTH_M = 1.0
"""``min_depth_m`` must be below this: a surgical scene lies well within a metre of the camera."""


def _fail(config: TrainConfig, name: str, message: str) -> NoReturn:
    raise ParameterError(f"training setting {name}={getattr(config, name)!r}: {message}")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    """A finite real number (``True`` is not one)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _are_numbers(value: Any, count: int) -> bool:
    """``value`` is a tuple of ``count`` finite real numbers."""
    return isinstance(value, tuple) and len(value) == count and all(_is_number(v) for v in value)


def _check_integers(config: TrainConfig) -> None:
    """Counts and sizes are integers >= 1, the seed one torch takes."""
    for name in _COUNTS:
        value = getattr(config, name)
        if not _is_int(value) or value < 1:
            _fail(config, name, "must be an integer >= 1")
    if config.sequence_length < 2:
        _fail(config, "sequence_length", "must be >= 2 (L_diff needs consecutive frames)")
    for name in _PAIRS:
        value = getattr(config, name)
        if not _are_numbers(value, 2) or any(not _is_int(v) or v < 1 for v in value):
            _fail(config, name, "must be two integers >= 1")
    if not _is_int(config.seed) or not SEEDS[0] <= config.seed < SEEDS[1]:
        _fail(config, "seed", "must be an integer from -2**63 to 2**64 - 1 (the seeds torch takes), e.g. 0")


def _check_rates_and_bounds(config: TrainConfig) -> None:
    """Learning rates, their decay, the correction bounds, depth, slope and split: numbers in their ranges."""
    for name in (*_POSITIVE, "lr_decay", "min_depth_m", "leaky_slope", "val_fraction"):
        if not _is_number(getattr(config, name)):
            _fail(config, name, "must be a finite number")
    for name in _POSITIVE:
        if getattr(config, name) <= 0:
            _fail(config, name, "must be > 0")
    if not 0 < config.lr_decay <= 1:
        _fail(
            config,
            "lr_decay",
            "must be in (0, 1]: both rates are multiplied by it every lr_decay_every epochs, "
            "so above 1 they grow (the paper: 0.75; 1 keeps them)",
        )
    if not 0 < config.min_depth_m < MAX_MIN_DEPTH_M:
        _fail(
            config,
            "min_depth_m",
            f"must be in (0, {MAX_MIN_DEPTH_M:g}) m: points nearer the camera than this "
            "are left out of the loss (default 0.005 m = 5 mm; a value in millimetres?)",
        )
    if not 0 <= config.leaky_slope < 1:
        _fail(config, "leaky_slope", "must be in [0, 1)")
    if not 0 < config.val_fraction < 1:
        _fail(config, "val_fraction", "must be in (0, 1)")


def _check_loss_weights(config: TrainConfig) -> None:
    """Three finite weights >= 0, of which the method's loss uses at least one."""
    if not _are_numbers(config.loss_weights, 3) or min(config.loss_weights) < 0:
        _fail(config, "loss_weights", "must be three finite numbers >= 0 (c1, c2, c3)")
    c1, c2, c3 = config.loss_weights
    if config.method == "lstm" and c1 == c2 == c3 == 0:
        _fail(
            config,
            "loss_weights",
            "weigh no term of c1 L_z + c2 L_proj + c3 L_diff: nothing would train; "
            "give one a weight > 0 (the paper: 100,1,0.75)",
        )
    if config.method == "lstm-fixed" and c1 == c2 == 0:
        _fail(
            config,
            "loss_weights",
            "weigh no term of lstm-fixed's c1 L_z + c2 L_proj (it has no L_diff): "
            "nothing would train; give c1 or c2 a weight > 0 (the paper: 100,1)",
        )


def _check_names(config: TrainConfig) -> None:
    """``psms`` (at least one) and ``keypoints`` are lists of names, never one string read letter by letter."""
    for name, example in (("psms", "['psm1', 'psm2']"), ("keypoints", "['psm1_tip', 'psm2_tip']")):
        names = getattr(config, name)
        if not isinstance(names, tuple) or not all(isinstance(v, str) for v in names):
            _fail(config, name, f"must be a list of names (strings), e.g. {name}={example}")
    if not config.psms:
        _fail(config, "psms", "name at least one instrument, e.g. psm1,psm2")


def _check_nominal(config: TrainConfig) -> None:
    """``nominal_T_cam_ecm`` is 16 finite numbers making a rigid transform."""
    if not _are_numbers(config.nominal_T_cam_ecm, 16):
        _fail(config, "nominal_T_cam_ecm", "must be 16 finite numbers (a 4x4 transform, row by row)")
    try:
        check_transforms(np.reshape(config.nominal_T_cam_ecm, (1, 4, 4)), "nominal_T_cam_ecm")
    except ValidationError as exc:
        _fail(config, "nominal_T_cam_ecm", f"not a rigid transform ({exc})")


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars as Python numbers and sequences (lists, arrays) as tuples of them."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return tuple(_plain(v) for v in value)
    return value.item() if isinstance(value, np.generic) else value


def parse_settings(pairs: Sequence[str]) -> dict[str, str]:
    """``["epochs=5", "image_size=64x36"]`` to a dict; a pair without ``=`` is an error naming it."""
    out: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ParameterError(f"--set {pair!r}: expected key=value, e.g. --set epochs=10")
        out[key.strip()] = value.strip()
    return out


def _parse(key: str, raw: Any, current: Any, option: str = "--set ") -> Any:
    """Parse a ``--set`` string by the type of the setting's current value."""
    if not isinstance(raw, str):
        return raw
    text = raw.strip()
    try:
        if key == "robot_net":
            return None if text.lower() in ("none", "auto") else parse_bool(text)
        if key in _NAME_LISTS:
            return [part.strip() for part in text.split(",") if part.strip()]
        if isinstance(current, tuple):
            kind = int if all(isinstance(v, int) for v in current) else float
            return [kind(part) for part in text.replace("x", ",").split(",") if part.strip()]
        if isinstance(current, bool):
            return parse_bool(text)
        return type(current)(text)
    except ValueError as exc:
        raise ParameterError(f"{option}{key}={raw!r}: {exc}") from None
