"""The method protocol: what a method declares (name, streams, parameters) and how it is run.

A method subclasses :class:`Method` (batch/static) or :class:`OnlineMethod` (streaming) and is
registered under the entry-point group ``handeye_opt.methods``. Parameters are declared with
:class:`Param`, so the CLI can parse ``--param key=value`` and a notebook can pass ``key=value``.
"""

from __future__ import annotations

import contextlib
import math
import os
import reprlib
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..camera import Camera
from ..errors import HandEyeError, ParameterError, ValidationError
from ..estimate import Estimate
from ..geometry import check_pose, transform_points
from ..recording import PLAUSIBLE_REACH_M, Frame, Recording, check_metres


def parse_bool(text: str | bool) -> bool:
    """``true/false/1/0/yes/no/on/off`` to bool."""
    if isinstance(text, bool):
        return text
    value = str(text).strip().lower()
    if value in ("1", "true", "yes", "on"):
        return True
    if value in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"{text!r} is not a boolean (true/false)")


def file_path(value: str | os.PathLike) -> str:
    """A parameter that names a file: a string or path-like (a comparison file keeps it relative to its own
    folder, as it keeps recordings)."""
    if not isinstance(value, (str, os.PathLike)):
        raise TypeError(f"expected a file path (str or path-like), got a {type(value).__name__}")
    path = os.fspath(value)
    if not path.strip():
        raise ValueError("expected a file path, got an empty string")
    return str(path)


_INT64_LIMIT = 2**63
"""Integer parameters reach numpy and GTSAM, whose integers are 64-bit."""


def _whole_number(name: str, value: Any) -> Any:
    """An integer parameter's value as given, or as an int where it is a whole number written as a float
    (``30.0``, ``"30.0"``, ``"1e3"``); a fraction is an error."""
    if isinstance(value, bool | int | np.integer):
        return value
    if isinstance(value, str):
        with contextlib.suppress(ValueError):
            return int(value)
    try:
        number = float(value)
    except (TypeError, ValueError):
        return value  # int() says why
    if not number.is_integer():
        raise ParameterError(f"parameter {name}={value!r}: must be a whole number")
    return int(number)


@dataclass(frozen=True)
class Param:
    """A method parameter: default, help text, the parser from a string, optional choices/bounds."""

    default: Any
    help: str
    type: Callable[[Any], Any] = float
    choices: tuple[Any, ...] | None = None
    minimum: float | None = None
    maximum: float | None = None

    def parse(self, name: str, value: Any) -> Any:
        """``value`` (a string as ``--param`` gives it, or a value) checked and converted; None, or the strings
        ``none`` and ``""`` (from the command line), give a parameter whose default is None that default."""
        if self.default is None and isinstance(value, str) and value.strip().lower() in ("", "none"):
            return None
        if value is None:
            if self.default is None:
                return None
            raise ParameterError(f"parameter {name}=None: give a value (default {self.default!r})")
        if self.type is int:
            value = _whole_number(name, value)
        try:
            parsed = self.type(value)
        except (TypeError, ValueError, OverflowError) as exc:  # any object: its repr shortened
            raise ParameterError(f"parameter {name}={reprlib.repr(value)}: {exc}") from None
        if self.choices is not None and parsed not in self.choices:
            raise ParameterError(f"parameter {name}={value!r}: choose one of {', '.join(map(str, self.choices))}")
        if isinstance(parsed, (int, float)) and not isinstance(parsed, bool):
            if isinstance(parsed, int) and abs(parsed) >= _INT64_LIMIT:
                raise ParameterError(f"parameter {name}={value!r}: too large (at most {_INT64_LIMIT - 1})")
            if not math.isfinite(parsed):
                raise ParameterError(f"parameter {name}={value!r}: must be finite")
            if self.minimum is not None and parsed < self.minimum:
                raise ParameterError(f"parameter {name}={value!r}: must be >= {self.minimum}")
            if self.maximum is not None and parsed > self.maximum:
                raise ParameterError(f"parameter {name}={value!r}: must be <= {self.maximum}")
        return parsed


_UNIT_TOL = 1e-6
"""How far from 1 a scope axis' norm may be: :meth:`Recording.validate`'s rule for ``rig/scope_axis_ecm``."""


def _names(value: Any, field: str, *, unique: bool = True) -> tuple[str, ...]:
    """``value`` as a tuple of strings (``unique``: each once); a lone string is an error naming ``field``."""
    if isinstance(value, str):
        raise ValidationError(f"{field}: a string ({value!r}), expected a sequence of names, e.g. ({value!r},)")
    try:
        names = tuple(value)
    except TypeError:
        raise ValidationError(f"{field}: {type(value).__name__}, expected a sequence of names") from None
    for name in names:
        if not isinstance(name, str):
            raise ValidationError(f"{field}: {name!r} ({type(name).__name__}) is not a string; give names as str")
    for i, name in enumerate(names):
        if unique and name in names[:i]:
            raise ValidationError(f"{field}: {name!r} appears twice; each name once")
    return names


def _float_array(value: Any, field: str) -> NDArray[np.float64]:
    """``value`` as a read-only float64 copy; a value numpy cannot read as numbers is an error naming ``field``."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValidationError(f"{field}: not numeric ({type(value).__name__}), expected an array of numbers") from None
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class StreamSpec:
    """What an online session knows before the first frame: camera, keypoints and rig.

    Checked and normalised once, when built (:class:`~handeye_opt.errors.ValidationError` names the
    field and the fix); :meth:`from_recording` builds one for a recording's stream.

    Parameters
    ----------
    camera : Camera
        The calibrated camera the frames' pixels refer to.
    keypoint_names : sequence of str, length K >= 1
        The keypoints every frame carries, in this order (unique); stored as a tuple.
    keypoint_psms : sequence of str, length K
        The PSM each keypoint is on; each one of ``psms``.
    keypoint_offsets : array-like, shape (K, 3)
        Each keypoint's offset in its PSM's frame, m (finite; a millimetre offset is refused).
    psms : sequence of str
        The PSMs whose kinematics the frames carry (unique).
    scope_axis_ecm : array-like, shape (3,)
        The optical axis' nominal direction in the ECM frame, a unit vector (``+z`` for a straight scope).
    image_size : (int, int), optional
        ``(width, height)`` px of the frames' images, if the stream has images.
    rate_hz : float, optional
        The nominal frame rate, Hz (finite, > 0), if known.
    """

    camera: Camera
    keypoint_names: tuple[str, ...]
    keypoint_psms: tuple[str, ...]
    keypoint_offsets: NDArray[np.float64]
    psms: tuple[str, ...]
    scope_axis_ecm: NDArray[np.float64]
    image_size: tuple[int, int] | None = None
    rate_hz: float | None = None

    def __post_init__(self) -> None:
        def store(field: str, value: Any) -> None:
            object.__setattr__(self, field, value)

        if not isinstance(self.camera, Camera):
            raise ValidationError(
                f"camera: {type(self.camera).__name__}, expected a handeye_opt.Camera; build one with "
                "Camera(K, dist, (width, height)) or load it with handeye_opt.camera.load_camera(PATH)"
            )
        names = _names(self.keypoint_names, "keypoint_names")
        if not names:
            raise ValidationError(
                "keypoint_names: empty; a session needs at least one keypoint the frames carry detections of"
            )
        psms = _names(self.psms, "psms")
        keypoint_psms = _names(self.keypoint_psms, "keypoint_psms", unique=False)  # a PSM may carry several
        if len(keypoint_psms) != len(names):
            raise ValidationError(
                f"keypoint_psms: {len(keypoint_psms)} PSMs for {len(names)} keypoint_names; give each keypoint's PSM"
            )
        for name, psm in zip(names, keypoint_psms, strict=True):
            if psm not in psms:
                raise ValidationError(
                    f"keypoint_psms: {psm!r} (of {name}) is not among psms {', '.join(psms) or 'none'}; "
                    "list every PSM that carries a keypoint in psms"
                )
        offsets = _float_array(self.keypoint_offsets, "keypoint_offsets")
        if offsets.shape != (len(names), 3):
            raise ValidationError(
                f"keypoint_offsets: shape {offsets.shape}, expected ({len(names)}, 3): one offset (m, PSM frame) "
                "per keypoint, in keypoint_names' order"
            )
        if not np.isfinite(offsets).all():
            i = int(np.flatnonzero(~np.isfinite(offsets).all(axis=1))[0])
            raise ValidationError(
                f"keypoint_offsets: {names[i]}'s {offsets[i].tolist()} is not finite; give every keypoint's "
                "offset (m) in its PSM's frame"
            )
        for name, offset in zip(names, offsets, strict=True):
            check_metres(offset[None], f"keypoint_offsets/{name}", PLAUSIBLE_REACH_M["offset"])
        axis = _float_array(self.scope_axis_ecm, "scope_axis_ecm")
        if axis.shape != (3,) or not np.isfinite(axis).all() or abs(np.linalg.norm(axis) - 1.0) > _UNIT_TOL:
            fix = "; divide it by its norm" if axis.shape == (3,) and np.isfinite(axis).all() and axis.any() else ""
            raise ValidationError(
                f"scope_axis_ecm: {axis.tolist()}, expected a unit vector (3,) in the ECM frame "
                f"((0, 0, 1) for a straight scope){fix}"
            )
        store("keypoint_names", names)
        store("keypoint_psms", keypoint_psms)
        store("psms", psms)
        store("keypoint_offsets", offsets)
        store("scope_axis_ecm", axis)
        store("image_size", _image_size(self.image_size))
        store("rate_hz", _rate_hz(self.rate_hz))

    @classmethod
    def from_recording(cls, recording: Recording) -> StreamSpec:
        """The spec of ``recording``'s stream: its camera, keypoints, PSMs, scope axis, image size and mean rate."""
        names = tuple(recording.keypoints)
        return cls(
            camera=recording.camera,
            keypoint_names=names,
            keypoint_psms=tuple(recording.keypoints[n].psm for n in names),
            keypoint_offsets=np.array([recording.keypoints[n].offset for n in names]).reshape(-1, 3),
            psms=recording.psms,
            scope_axis_ecm=recording.scope_axis_ecm,
            image_size=None if recording.images is None else tuple(recording.images.shape[:0:-1]),
            rate_hz=(recording.n_frames - 1) / recording.duration_s if recording.duration_s > 0 else None,
        )

    def frame(
        self,
        index: int,
        time: float,
        T_ecm_psm: Mapping[str, ArrayLike],
        pixels: ArrayLike,
        confidence: ArrayLike,
        *,
        image: NDArray[np.uint8] | None = None,
        T_base_ecm: ArrayLike | None = None,
    ) -> Frame:
        """A live frame of this stream, its keypoints' ``points_ecm`` computed as ``T_ecm_psm @ offset``.

        ``T_ecm_psm`` ``{psm: (4, 4)}`` m for every PSM of :attr:`psms`; ``pixels (K, 2)`` px (NaN for a
        miss) and ``confidence (K,)`` in :attr:`keypoint_names`' order; ``index`` the video frame's number,
        ``time`` its stamp (s). A finite pose must be a rigid transform (:func:`geometry.check_pose`); the
        pixels' and confidences' shapes and values are checked by the session's ``update``.
        """
        if not isinstance(T_ecm_psm, Mapping):
            raise ValidationError(
                f"frame {index}: T_ecm_psm is {type(T_ecm_psm).__name__}, expected a mapping "
                f"{{psm: (4, 4) pose (m)}} for the stream's PSMs ({', '.join(self.psms)})"
            )
        missing = [psm for psm in self.psms if psm not in T_ecm_psm]
        if missing:
            raise ValidationError(
                f"frame {index}: no T_ecm_psm for {missing[0]!r}; give every PSM of the stream "
                f"({', '.join(self.psms)}) its (4, 4) pose, NaN for a missed reading"
            )
        poses = {}
        for psm in self.psms:
            try:
                poses[psm] = np.asarray(T_ecm_psm[psm], dtype=np.float64)
            except (TypeError, ValueError):
                poses[psm] = None
            if poses[psm] is None or poses[psm].shape != (4, 4):
                shape = "not numeric" if poses[psm] is None else f"shape {poses[psm].shape}"
                raise ValidationError(f"frame {index}: T_ecm_psm[{psm!r}] {shape}, expected a (4, 4) pose (m)")
            if np.isfinite(poses[psm]).all():  # NaN or inf: a missed reading, dropped and counted by the session
                check_pose(poses[psm], f"frame {index}: T_ecm_psm[{psm!r}]")
        keypoints = zip(self.keypoint_psms, self.keypoint_offsets, strict=True)
        points = np.array([transform_points(poses[psm], offset) for psm, offset in keypoints]).reshape(-1, 3)
        return Frame(
            index=index,
            time=time,
            T_ecm_psm=poses,
            keypoint_names=self.keypoint_names,
            points_ecm=points,
            pixels=pixels,  # converted and checked by the session, as any frame's
            confidence=confidence,
            T_base_ecm=T_base_ecm,
            image=image,
        )


def _image_size(value: Any) -> tuple[int, int] | None:
    """``(width, height)`` as two positive Python ints, or None."""
    if value is None:
        return None
    try:
        size = (value,) if isinstance(value, str) else tuple(value)
    except TypeError:
        size = (value,)
    whole = all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in size)
    if len(size) != 2 or not whole or min(size) <= 0:
        shown = tuple(v.item() if isinstance(v, np.generic) else v for v in size)
        raise ValidationError(
            f"image_size: {shown}, expected (width, height) in whole pixels > 0 of the frames' images, "
            "or None for a stream without images"
        )
    return int(size[0]), int(size[1])


def _rate_hz(value: Any) -> float | None:
    """The frame rate as a finite positive Python float, or None."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValidationError(
            f"rate_hz: {value!r} ({type(value).__name__}), expected a number of frames per second (e.g. 30.0), "
            "or None if unknown"
        )
    rate = float(value)
    if not (math.isfinite(rate) and rate > 0):
        raise ValidationError(f"rate_hz: {rate!r}, expected a finite frame rate > 0 (Hz), or None if unknown")
    return rate


@dataclass(frozen=True)
class FrameEstimate:
    """An online session's output for one frame.

    ``T_cam_ecm`` after the update with this frame; ``T_cam_ecm_predicted`` the prediction for this
    frame from earlier frames only; ``covariance`` (6, 6) of ``T_cam_ecm`` if known;
    ``smoothed`` the smoothed estimate of frame ``smoothed_index`` (the frame leaving the window);
    ``psm_correction_m`` per PSM the shift ``(3,)`` m (ECM frame) applied to this frame's kinematic
    points, from earlier frames, if the session corrects the arms' kinematics.
    """

    T_cam_ecm: NDArray[np.float64]
    T_cam_ecm_predicted: NDArray[np.float64]
    covariance: NDArray[np.float64] | None = None
    smoothed: NDArray[np.float64] | None = None
    smoothed_index: int | None = None
    psm_correction_m: dict[str, NDArray[np.float64]] | None = None


class Session(Protocol):
    """A streaming estimator: feed frames in time order, get a :class:`FrameEstimate` per frame.

    A session that smooths may also have ``finish() -> {frame index: T_cam_ecm (4, 4)}``: after the last
    frame, the smoothed estimates of the frames it still holds (see :meth:`OnlineMethod.fit`).
    """

    def update(self, frame: Frame) -> FrameEstimate: ...

    def diagnostics(self) -> dict[str, Any]: ...


class Method:
    """Base of every method. Subclasses set the class attributes and implement :meth:`fit`."""

    name: ClassVar[str]
    family: ClassVar[str]
    summary: ClassVar[str]
    requires: ClassVar[tuple[str, ...]] = ()
    online: ClassVar[bool] = False
    needs_training: ClassVar[bool] = False
    params: ClassVar[Mapping[str, Param]] = {}

    def resolve_params(self, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Defaults updated by ``overrides`` (strings are parsed); unknown names are an error."""
        overrides = dict(overrides or {})
        unknown = sorted(set(overrides) - set(self.params))
        if unknown:
            known = ", ".join(self.params) or "none"
            raise ParameterError(f"method {self.name}: unknown parameter {unknown[0]!r} (parameters: {known})")
        try:
            return {key: p.parse(key, overrides.get(key, p.default)) for key, p in self.params.items()}
        except ParameterError as exc:
            raise ParameterError(f"method {self.name}: {exc}") from None

    def check(self, recording: Recording, params: Mapping[str, Any]) -> None:
        """Raise if the recording cannot be used (missing streams by default); extend for more."""
        recording.require(*self.requires, by=f"method {self.name}")

    def solve(self, recording: Recording, **overrides: Any) -> Estimate:
        """Run the method on a recording (validated first) and return its :class:`Estimate`."""
        if not isinstance(recording, Recording):
            raise ValidationError(
                f"method {self.name}: expected a Recording, got {type(recording).__name__}; "
                "load a file with handeye_opt.load_recording"
            )
        params = self.resolve_params(overrides)
        recording.validate()
        self.check(recording, params)
        return self.fit(recording, params)

    def fit(self, recording: Recording, params: dict[str, Any]) -> Estimate:
        raise NotImplementedError(f"method {self.name} does not implement fit()")

    def open_session(self, spec: StreamSpec, **overrides: Any) -> Session:
        """Only an :class:`OnlineMethod` streams; this one is refused, naming what to call instead."""
        raise HandEyeError(
            f"method {self.name} is not an online method: it has no live session; use solve(recording) "
            "(`handeye-opt methods` lists which methods are online)"
        )

    @classmethod
    def describe(cls) -> dict[str, Any]:
        """Name, family, streams, online flag and parameters, JSON-serialisable."""
        return {
            "name": cls.name,
            "family": cls.family,
            "summary": cls.summary,
            "requires": list(cls.requires),
            "online": cls.online,
            "needs_training": cls.needs_training,
            "params": {k: {"default": p.default, "help": p.help, "choices": p.choices} for k, p in cls.params.items()},
        }


class OnlineMethod(Method):
    """A method that runs as a streaming :class:`Session`; :meth:`fit` replays the recording through it."""

    online: ClassVar[bool] = True

    def session(self, spec: StreamSpec, params: dict[str, Any]) -> Session:
        raise NotImplementedError(f"method {self.name} does not implement session()")

    def open_session(self, spec: StreamSpec, **overrides: Any) -> Session:
        """A live session on the stream ``spec`` describes, with parameters resolved from ``overrides``."""
        if not isinstance(spec, StreamSpec):
            raise ValidationError(
                f"method {self.name}: open_session expected a StreamSpec, got {type(spec).__name__}; for a "
                "recording pass StreamSpec.from_recording(recording) (or replay it with solve(recording))"
            )
        return self.session(spec, self.resolve_params(overrides))

    def fit(self, recording: Recording, params: dict[str, Any]) -> Estimate:
        spec = StreamSpec.from_recording(recording)
        session = self.session(spec, params)
        n = recording.n_frames
        T_cam_ecm = np.empty((n, 4, 4))
        predicted = np.empty((n, 4, 4))
        smoothed = np.full((n, 4, 4), np.nan)
        covariance = np.full((n, 6, 6), np.nan)
        correction: dict[str, NDArray[np.float64]] = {}
        latency_s = np.empty(n)
        need_images = "images" in self.requires
        for frame in recording.frames(images=need_images):
            start = time.perf_counter()
            out = session.update(frame)
            latency_s[frame.index] = time.perf_counter() - start
            T_cam_ecm[frame.index] = out.T_cam_ecm
            predicted[frame.index] = out.T_cam_ecm_predicted
            if out.covariance is not None:
                covariance[frame.index] = out.covariance
            if out.smoothed is not None and out.smoothed_index is not None:
                smoothed[out.smoothed_index] = out.smoothed
            for psm, shift in (out.psm_correction_m or {}).items():
                correction.setdefault(psm, np.zeros((n, 3)))[frame.index] = shift
        # frames still in the window at the end: the session's smoothed estimates of them, if it has them,
        # else (and before the session started) their causal estimate
        for index, T in getattr(session, "finish", dict)().items():
            smoothed[index] = T
        if np.isfinite(smoothed).any():
            missing = ~np.isfinite(smoothed).all(axis=(1, 2))
            smoothed[missing] = T_cam_ecm[missing]
        return Estimate(
            method=self.name,
            T_cam_ecm=T_cam_ecm,
            latency_s=latency_s,
            online=True,
            T_cam_ecm_predicted=predicted,
            T_cam_ecm_smoothed=smoothed if np.isfinite(smoothed).all() else None,
            covariance=covariance if np.isfinite(covariance).all() else None,
            psm_correction_m=correction or None,
            recording=recording.name,
            params=params,
            diagnostics=session.diagnostics(),
        )
