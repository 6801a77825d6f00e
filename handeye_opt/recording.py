"""The in-memory recording: per-frame time, camera, kinematics, keypoint tracks, optional streams.

A :class:`Recording` holds one row per video frame. Every array is float64 (images uint8) and
read-only; transforms follow ``T_a_b`` (maps b to a), metres, seconds, pixels. Streams other than
``time`` and ``camera`` are optional; a method states which it needs (:data:`STREAMS`) and
:meth:`Recording.require` turns a missing one into a :class:`~handeye_opt.errors.MissingStreamError`.
"""

from __future__ import annotations

import dataclasses
import json
import types
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .camera import Camera
from .errors import MissingStreamError, ValidationError
from .geometry import ORTHONORMAL_TOL, check_transforms, transform_points

STREAMS = ("kinematics", "T_base_ecm", "keypoints", "images", "target", "truth")
"""Optional stream names a method may require (``time`` and ``camera`` are always present)."""

SCOPE_AXES = {"straight": (0.0, 0.0, 1.0)}
"""Known optical-axis directions in the ECM frame; 30-degree scopes store their own axis."""

# Median frame intervals beyond these (s) are no video's (keypoints) or calibration session's: not seconds.
_LONGEST_FRAME_INTERVAL_S = {"video": 10.0, "views": 3600.0}
# Median translations beyond these (m) are no robot's or board's at hand: such a stream is in millimetres.
PLAUSIBLE_REACH_M = {"T_ecm_psm": 2.0, "T_base_ecm": 10.0, "T_cam_target": 5.0, "offset": 1.0, "T_cam_ecm": 1.0}


class ImageSource(Protocol):
    """What a recording's ``images`` must offer: ``(N, H, W)`` uint8 frames, read on demand."""

    shape: tuple[int, int, int]
    dtype: np.dtype

    def __len__(self) -> int: ...

    def __getitem__(self, index: Any) -> Any: ...


def _frozen(array: ArrayLike, dtype: type = np.float64) -> NDArray:
    out = np.array(array, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Keypoint:
    """One keypoint track: detections ``pixels (N, 2)`` px (NaN where not detected), ``confidence
    (N,)`` in [0, 1], on instrument ``psm`` at ``offset (3,)`` m in that PSM's frame."""

    pixels: NDArray[np.float64]
    confidence: NDArray[np.float64]
    psm: str
    offset: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "pixels", _frozen(self.pixels))
        object.__setattr__(self, "confidence", _frozen(self.confidence))
        object.__setattr__(self, "offset", _frozen(self.offset))

    @property
    def detected(self) -> NDArray[np.bool_]:
        """Frames with a detection, ``(N,)``."""
        return np.isfinite(self.pixels).all(axis=1)


@dataclass(frozen=True, eq=False)
class Target:
    """Calibration-target poses ``T_cam_target (N, 4, 4)`` where ``valid (N,)``; other rows are NaN."""

    T_cam_target: NDArray[np.float64]
    valid: NDArray[np.bool_]

    def __post_init__(self) -> None:
        T = np.array(self.T_cam_target, dtype=np.float64, copy=True)
        valid = np.asarray(self.valid, dtype=bool)
        if valid.shape == T.shape[:1]:
            T[~valid] = np.nan
        T.setflags(write=False)
        object.__setattr__(self, "T_cam_target", T)
        object.__setattr__(self, "valid", _frozen(valid, bool))


@dataclass(frozen=True, eq=False)
class Truth:
    """Ground truth of simulated data: the hand-eye, the true instrument poses, clean keypoint pixels."""

    T_cam_ecm: NDArray[np.float64] | None = None
    T_ecm_psm: Mapping[str, NDArray[np.float64]] = field(default_factory=dict)
    keypoints: Mapping[str, NDArray[np.float64]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.T_cam_ecm is not None:
            object.__setattr__(self, "T_cam_ecm", _frozen(self.T_cam_ecm))
        object.__setattr__(
            self, "T_ecm_psm", types.MappingProxyType({k: _frozen(v) for k, v in self.T_ecm_psm.items()})
        )
        object.__setattr__(
            self, "keypoints", types.MappingProxyType({k: _frozen(v) for k, v in self.keypoints.items()})
        )


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame as an online method sees it.

    ``points_ecm (K, 3)`` m are the keypoints' points in the ECM frame from kinematics
    (``T_ecm_psm @ offset``), ``pixels (K, 2)`` px their detections (NaN if none), ``confidence (K,)``,
    all ordered as ``keypoint_names``.
    """

    index: int
    time: float
    T_ecm_psm: Mapping[str, NDArray[np.float64]]
    keypoint_names: tuple[str, ...]
    points_ecm: NDArray[np.float64]
    pixels: NDArray[np.float64]
    confidence: NDArray[np.float64]
    T_base_ecm: NDArray[np.float64] | None = None
    T_cam_target: NDArray[np.float64] | None = None
    image: NDArray[np.uint8] | None = None


@dataclass(frozen=True, eq=False)
class Recording:
    """A synchronised recording, one row per video frame (see ``docs/recording-format.md``).

    Parameters
    ----------
    time : array-like, shape (N,)
        Frame time stamps, s, strictly increasing.
    camera : Camera
        The calibrated camera the pixels refer to.
    T_ecm_psm : mapping of str to array-like, shape (N, 4, 4)
        Instrument poses in the ECM frame from kinematics, by PSM name (``psm1``, ``psm2``, ...).
    keypoints : mapping of str to Keypoint
        Keypoint tracks by name (``psm1_tip``, ...).
    T_base_ecm : array-like, shape (N, 4, 4), optional
        ECM tip in the base (cart) frame.
    images : (N, H, W) uint8 array or lazy image source, optional
    target : Target, optional
    truth : Truth, optional
    scope_axis_ecm : array-like, shape (3,)
        The optical axis' nominal direction in the ECM frame (``+z`` for a straight scope).
    name : str
    meta : dict
        JSON-serialisable provenance (simulator configuration, importer summary, ...).
    """

    time: NDArray[np.float64]
    camera: Camera
    T_ecm_psm: Mapping[str, NDArray[np.float64]] = field(default_factory=dict)
    keypoints: Mapping[str, Keypoint] = field(default_factory=dict)
    T_base_ecm: NDArray[np.float64] | None = None
    images: ImageSource | None = None
    target: Target | None = None
    truth: Truth | None = None
    scope_axis_ecm: NDArray[np.float64] = field(default_factory=lambda: np.array(SCOPE_AXES["straight"]))
    name: str = ""
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", _frozen(self.time))
        object.__setattr__(
            self, "T_ecm_psm", types.MappingProxyType({k: _frozen(v) for k, v in self.T_ecm_psm.items()})
        )
        object.__setattr__(self, "keypoints", types.MappingProxyType(dict(self.keypoints)))
        if self.T_base_ecm is not None:
            object.__setattr__(self, "T_base_ecm", _frozen(self.T_base_ecm))
        if isinstance(self.images, np.ndarray) and self.images.dtype == np.uint8:
            object.__setattr__(self, "images", _frozen(self.images, np.uint8))
        object.__setattr__(self, "scope_axis_ecm", _frozen(self.scope_axis_ecm))
        object.__setattr__(self, "meta", types.MappingProxyType(dict(self.meta)))

    # ------------------------------------------------------------------ shape and streams
    @property
    def n_frames(self) -> int:
        return int(self.time.shape[0])

    def __len__(self) -> int:
        return self.n_frames

    @property
    def psms(self) -> tuple[str, ...]:
        return tuple(self.T_ecm_psm)

    @property
    def duration_s(self) -> float:
        return float(self.time[-1] - self.time[0]) if self.n_frames else 0.0

    def has(self, stream: str) -> bool:
        """Whether the optional stream (one of :data:`STREAMS`) is present."""
        if stream not in STREAMS:
            raise ValueError(f"unknown stream {stream!r}; streams are {', '.join(STREAMS)}")
        return {
            "kinematics": bool(self.T_ecm_psm),
            "T_base_ecm": self.T_base_ecm is not None,
            "keypoints": bool(self.keypoints),
            "images": self.images is not None,
            "target": self.target is not None,
            "truth": self.truth is not None and self.truth.T_cam_ecm is not None,
        }[stream]

    def require(self, *streams: str, by: str = "this method") -> None:
        """Raise :class:`MissingStreamError` naming the first absent stream and how to get it."""
        hints = {
            "kinematics": "record PSM kinematics (kinematics/T_ecm_psm/<psm>)",
            "T_base_ecm": "record the ECM pose in the base frame (kinematics/T_base_ecm)",
            "keypoints": "add detections, e.g. `handeye-opt import dlc FILE --into REC`",
            "images": "keep the video frames (simulate with --images, or import the video)",
            "target": "record a calibration session with a board (target/T_cam_target)",
            "truth": "use a simulated recording, which carries truth/T_cam_ecm",
        }
        for stream in streams:
            if not self.has(stream):
                where = f" {self.name!r}" if self.name else ""
                raise MissingStreamError(f"{by} needs stream {stream!r}, which recording{where} lacks; {hints[stream]}")

    # ------------------------------------------------------------------ derived arrays
    def points_ecm(self, keypoint: str, *, truth: bool = False) -> NDArray[np.float64]:
        """The keypoint's point in the ECM frame per frame ``(N, 3)`` m, from kinematics (or truth)."""
        kp = self.keypoints[keypoint]
        source = self.truth.T_ecm_psm if truth and self.truth is not None else self.T_ecm_psm
        if kp.psm not in source:
            raise MissingStreamError(f"keypoint {keypoint!r}: no {'truth ' if truth else ''}kinematics for {kp.psm!r}")
        return transform_points(source[kp.psm], kp.offset)

    def frame(self, index: int, *, images: bool = False) -> Frame:
        """Frame ``index`` as an online method sees it (see :class:`Frame`)."""
        return next(self.frames(images=images, start=index, stop=index + 1))

    def frames(self, *, images: bool = False, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """Iterate frames in time order, for online methods; ``images`` reads each frame lazily."""
        names = tuple(self.keypoints)
        stop = self.n_frames if stop is None else min(stop, self.n_frames)
        points = np.stack([self.points_ecm(n) for n in names], axis=1) if names else np.zeros((self.n_frames, 0, 3))
        pixels = (
            np.stack([self.keypoints[n].pixels for n in names], axis=1) if names else np.zeros((self.n_frames, 0, 2))
        )
        conf = (
            np.stack([self.keypoints[n].confidence for n in names], axis=1) if names else np.zeros((self.n_frames, 0))
        )
        for i in range(start, stop):
            yield Frame(
                index=i,
                time=float(self.time[i]),
                T_ecm_psm={psm: T[i] for psm, T in self.T_ecm_psm.items()},
                keypoint_names=names,
                points_ecm=points[i],
                pixels=pixels[i],
                confidence=conf[i],
                T_base_ecm=None if self.T_base_ecm is None else self.T_base_ecm[i],
                T_cam_target=None if self.target is None or not self.target.valid[i] else self.target.T_cam_target[i],
                image=np.asarray(self.images[i]) if images and self.images is not None else None,
            )

    # ------------------------------------------------------------------ slicing
    def __getitem__(self, frames: slice) -> Recording:
        """Frames ``start:stop:step`` as a new recording (images stay lazy)."""
        if not isinstance(frames, slice):
            raise TypeError("index a recording with a slice of frames, e.g. rec[100:400]; use rec.frame(i) for one")
        return self._select(frames)

    def slice(self, start: int, stop: int | None = None) -> Recording:
        """Frames ``start`` (inclusive) to ``stop`` (exclusive) as a new recording."""
        return self._select(slice(start, stop))

    def _select(self, s: slice) -> Recording:
        truth = None
        if self.truth is not None:
            truth = Truth(
                None if self.truth.T_cam_ecm is None else self.truth.T_cam_ecm[s],
                {k: v[s] for k, v in self.truth.T_ecm_psm.items()},
                {k: v[s] for k, v in self.truth.keypoints.items()},
            )
        return dataclasses.replace(
            self,
            time=self.time[s],
            T_ecm_psm={k: v[s] for k, v in self.T_ecm_psm.items()},
            keypoints={
                k: Keypoint(kp.pixels[s], kp.confidence[s], kp.psm, kp.offset) for k, kp in self.keypoints.items()
            },
            T_base_ecm=None if self.T_base_ecm is None else self.T_base_ecm[s],
            images=None if self.images is None else self.images[s],
            target=None if self.target is None else Target(self.target.T_cam_target[s], self.target.valid[s]),
            truth=truth,
        )

    # ------------------------------------------------------------------ validation
    def validate(self) -> Recording:
        """Check every field; raise :class:`ValidationError` naming the field and frame. Returns self."""
        n = self.n_frames
        if self.time.ndim != 1 or n == 0:
            raise ValidationError(f"time: shape {self.time.shape}, expected (N,) with N >= 1")
        if not np.isfinite(self.time).all():
            i = int(np.flatnonzero(~np.isfinite(self.time))[0])
            raise ValidationError(f"time at frame {i}: {self.time[i]} is not finite")
        steps = np.diff(self.time)
        if (steps <= 0).any():
            i = int(np.flatnonzero(steps <= 0)[0]) + 1
            raise ValidationError(
                f"time at frame {i}: {float(self.time[i])!r} s does not increase "
                f"(previous {float(self.time[i - 1])!r} s); "
                "time must be strictly increasing: sort frames and drop duplicates"
            )
        if n >= 2:
            interval = float(np.median(steps))
            limit = _LONGEST_FRAME_INTERVAL_S["video" if self.keypoints else "views"]
            if interval > limit:
                raise ValidationError(
                    f"time: median frame interval {interval:.4g} s, beyond the {limit:g} s of any "
                    f"{'video' if self.keypoints else 'calibration session'}; the stamps look like milliseconds or "
                    "nanoseconds: convert them to seconds"
                )
        if not isinstance(self.camera, Camera):
            raise ValidationError("camera: expected a handeye_opt.Camera")
        for psm, T in self.T_ecm_psm.items():
            _check_per_frame(T, f"kinematics/T_ecm_psm/{psm}", n)
            check_metres(T[:, :3, 3], f"kinematics/T_ecm_psm/{psm}", PLAUSIBLE_REACH_M["T_ecm_psm"])
        if self.T_base_ecm is not None:
            _check_per_frame(self.T_base_ecm, "kinematics/T_base_ecm", n)
            check_metres(self.T_base_ecm[:, :3, 3], "kinematics/T_base_ecm", PLAUSIBLE_REACH_M["T_base_ecm"])
        for name, kp in self.keypoints.items():
            _check_keypoint(name, kp, n, self.T_ecm_psm)
            check_pixel_scale(f"keypoints/{name}/pixels", kp.pixels, self.camera.image_size)
        if self.images is not None:
            shape = tuple(self.images.shape)
            if len(shape) != 3 or shape[0] != n or np.dtype(self.images.dtype) != np.uint8:
                raise ValidationError(
                    f"images: shape {shape} dtype {self.images.dtype}, expected ({n}, H, W) uint8 grayscale"
                )
        if self.target is not None:
            valid = self.target.valid
            if valid.shape != (n,):
                raise ValidationError(f"target/valid: shape {valid.shape}, expected ({n},)")
            T = self.target.T_cam_target
            if T.shape != (n, 4, 4):
                raise ValidationError(f"target/T_cam_target: shape {T.shape}, expected ({n}, 4, 4)")
            _check_valid_rows(T, valid, "target/T_cam_target")
            check_metres(T[valid, :3, 3], "target/T_cam_target", PLAUSIBLE_REACH_M["T_cam_target"])
        if self.truth is not None:
            self._validate_truth(self.truth)
        axis = self.scope_axis_ecm
        if axis.shape != (3,) or not np.isfinite(axis).all() or abs(np.linalg.norm(axis) - 1.0) > 1e-6:
            raise ValidationError(f"rig/scope_axis_ecm: {axis.tolist()}, expected a unit vector (3,)")
        try:
            json.dumps(dict(self.meta))
        except (TypeError, ValueError) as exc:
            raise ValidationError(f"meta: not JSON-serialisable ({exc})") from None
        return self

    def _validate_truth(self, truth: Truth) -> None:
        """The truth's fields: per-frame shapes, metres, pixels, and truth for every arm and keypoint of the
        recording once it has some (one renamed would drop out of the scores silently; extra ones, of arms
        or keypoints left out of the recording, are kept)."""
        n = self.n_frames
        if truth.T_cam_ecm is not None:
            _check_per_frame(truth.T_cam_ecm, "truth/T_cam_ecm", n)
            check_metres(truth.T_cam_ecm[:, :3, 3], "truth/T_cam_ecm", PLAUSIBLE_REACH_M["T_cam_ecm"])
        _check_truth_names("T_ecm_psm", truth.T_ecm_psm, self.T_ecm_psm, "arm", "the truth's arms as the kinematics'")
        _check_truth_names(
            "keypoints", truth.keypoints, self.keypoints, "keypoint", "the clean pixels as the detections"
        )
        for psm, T in truth.T_ecm_psm.items():
            _check_per_frame(T, f"truth/T_ecm_psm/{psm}", n)
            check_metres(T[:, :3, 3], f"truth/T_ecm_psm/{psm}", PLAUSIBLE_REACH_M["T_ecm_psm"])
        for name, px in truth.keypoints.items():
            if px.shape != (n, 2):
                raise ValidationError(f"truth/keypoints/{name}: shape {px.shape}, expected ({n}, 2)")
            if np.isinf(px).any():
                raise ValidationError(f"truth/keypoints/{name}: contains inf; use NaN where not visible")
            # clean pixels of a tip out of view lie off the image: only those on it tell normalised coordinates
            check_pixel_scale(f"truth/keypoints/{name}", px[self.camera.in_image(px)], self.camera.image_size)

    def summary(self) -> dict[str, Any]:
        """A JSON-serialisable description: frames, duration, rate, streams, detection rates."""
        rate = (self.n_frames - 1) / self.duration_s if self.duration_s > 0 else float("nan")
        out: dict[str, Any] = {
            "name": self.name,
            "frames": self.n_frames,
            "duration_s": self.duration_s,
            "rate_hz": rate,
            "camera": {
                "image_size": list(self.camera.image_size),
                "K": self.camera.K.tolist(),
                "dist": self.camera.dist.tolist(),
            },
            "psms": list(self.psms),
            "streams": [s for s in STREAMS if self.has(s)],
            "keypoints": {
                name: {
                    "psm": kp.psm,
                    "offset_m": kp.offset.tolist(),
                    "detected_fraction": float(kp.detected.mean()),
                    "mean_confidence": float(kp.confidence[kp.detected].mean()) if kp.detected.any() else None,
                }
                for name, kp in self.keypoints.items()
            },
            "scope_axis_ecm": self.scope_axis_ecm.tolist(),
        }
        if self.images is not None:
            out["images"] = list(self.images.shape)
        if self.target is not None:
            out["target_valid_frames"] = int(self.target.valid.sum())
        if self.meta:
            out["meta"] = dict(self.meta)
        return out


def _check_per_frame(T: NDArray, name: str, n: int) -> None:
    if T.shape != (n, 4, 4):
        raise ValidationError(
            f"{name}: shape {T.shape}, expected ({n}, 4, 4) (one transform per frame; `time` has {n} frames)"
        )
    check_transforms(T, name, tol=ORTHONORMAL_TOL)


def _check_truth_names(field: str, truth: Mapping[str, Any], recorded: Mapping[str, Any], what: str, fix: str) -> None:
    """Truth ``field`` names each of the recording's ``recorded`` (arms or keypoints) once it names any."""
    missing = sorted(set(recorded) - set(truth)) if truth else []
    if missing:
        raise ValidationError(
            f"truth/{field}: no truth for {what} {missing[0]!r} of the recording (truth has {sorted(truth)}); "
            f"name {fix}"
        )


CENTIMETRE_SPAN = 20.0
"""A median length within this many ``reach_m`` may be centimetres as well as millimetres (board poses at
30 cm read 30 m, six times a 5 m reach; in millimetres 60 times)."""


def check_metres(translations_m: NDArray, name: str, reach_m: float) -> None:
    """Raise when the median length of ``translations_m (M, 3)`` is beyond ``reach_m``: millimetres (or,
    within :data:`CENTIMETRE_SPAN` of the reach, centimetres)."""
    lengths = np.linalg.norm(translations_m, axis=1)
    lengths = lengths[np.isfinite(lengths)]
    median = float(np.median(lengths)) if lengths.size else 0.0
    if median > reach_m:
        unit = (
            "millimetres or centimetres: convert them to metres (divide by 1000, or by 100)"
            if median < CENTIMETRE_SPAN * reach_m
            else "millimetres: convert them to metres (divide by 1000)"
        )
        raise ValidationError(
            f"{name}: median translation {median:.4g} m, beyond the {reach_m:g} m any robot or board here "
            f"spans; these look like {unit}"
        )


def check_pixel_scale(name: str, pixels: NDArray, image_size: tuple[int, int]) -> None:
    """Raise when detections ``(N, 2)`` are not pixels of a ``(width, height)`` image: normalised
    coordinates (all within 1.5 of the origin) or centred on no part of it (median a frame away)."""
    seen = pixels[np.isfinite(pixels).all(axis=1)]
    if len(seen) < 5:
        return
    width, height = image_size
    if np.abs(seen).max() <= 1.5 and min(width, height) > 16:
        raise ValidationError(
            f"{name}: every detection within 1.5 px of the origin of a {width}x{height} image; these look like "
            "normalised coordinates: multiply by the image size (x by width, y by height)"
        )
    u, v = np.median(seen, axis=0)
    if not (-width <= u <= 2 * width and -height <= v <= 2 * height):
        raise ValidationError(
            f"{name}: median detection at ({u:.4g}, {v:.4g}) px, off a {width}x{height} image by more than its size; "
            "check the camera's image size and the pixels' units"
        )


def _check_valid_rows(T: NDArray, valid: NDArray, name: str) -> None:
    rows = np.flatnonzero(valid)
    if rows.size == 0:
        return
    try:
        check_transforms(T[rows], name)
    except ValidationError as exc:
        # re-index the message from the valid subset to the frame number
        message = str(exc)
        for k, frame in enumerate(rows):
            if f"at frame {k}:" in message:
                message = message.replace(f"at frame {k}:", f"at frame {frame}:")
                break
        raise ValidationError(message) from None


def _check_keypoint(name: str, kp: Keypoint, n: int, T_ecm_psm: Mapping[str, NDArray]) -> None:
    field_ = f"keypoints/{name}"
    if kp.pixels.shape != (n, 2):
        raise ValidationError(f"{field_}/pixels: shape {kp.pixels.shape}, expected ({n}, 2)")
    if kp.confidence.shape != (n,):
        raise ValidationError(f"{field_}/confidence: shape {kp.confidence.shape}, expected ({n},)")
    if kp.offset.shape != (3,) or not np.isfinite(kp.offset).all():
        raise ValidationError(f"{field_}/offset: {kp.offset.tolist()}, expected 3 finite numbers (m, PSM frame)")
    check_metres(kp.offset[None], f"{field_}/offset", PLAUSIBLE_REACH_M["offset"])
    if np.isinf(kp.pixels).any():
        i = int(np.flatnonzero(np.isinf(kp.pixels).any(axis=1))[0])
        raise ValidationError(f"{field_}/pixels at frame {i}: inf; mark a missed detection with NaN")
    half = np.isnan(kp.pixels).sum(axis=1) == 1
    if half.any():
        i = int(np.flatnonzero(half)[0])
        raise ValidationError(f"{field_}/pixels at frame {i}: one coordinate is NaN; a miss is NaN in both")
    c = kp.confidence
    bad = ~np.isfinite(c) | (c < 0) | (c > 1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValidationError(f"{field_}/confidence at frame {i}: {float(c[i])!r} is outside [0, 1]")
    if kp.psm not in T_ecm_psm:
        known = ", ".join(T_ecm_psm) or "none"
        raise ValidationError(f"{field_}: names PSM {kp.psm!r}, which has no kinematics (known: {known})")
