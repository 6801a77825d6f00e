"""dVRK ROS 1 and ROS 2 bags (read with ``rosbags``, no ROS install) as a recording synchronised to the video.

Which kinematics make ``T_ecm_psm`` (``kinematics=``):

- ``measured``: ``/PSMx/measured_cp`` (dVRK 1.x ``/dvrk/PSMx/position_cartesian_current``) is the
  PSM tip already in the ECM tip frame, through the setup joints (SUJ): used as is.
- ``local``: ``/PSMx/local/measured_cp`` is the tip in the PSM's RCM frame; it needs the PSM base in
  the ECM tip frame, either a fixed registration (``psm_base``, e.g. a dVRK ``base-frame`` JSON
  expressed in the ECM tip frame) or the SUJ topics: ``T_ecm_psm = inv(T_cart_ecm) @ T_cart_rcm @
  T_rcm_tip`` with ``/ECM/measured_cp`` (ECM tip in the cart) and ``/SUJ/PSMx/measured_cp`` (RCM in the cart).
- ``joints``: ``/PSMx/measured_js`` (joints found by name, ``yaw`` or ``outer_yaw`` ...) through the PSM's
  forward kinematics (:func:`handeye_opt.sim.kinematics.psm_fk`, = ``local/measured_cp``), then as ``local``.
- ``auto`` (default): the first of these the bag supports.

Poses are ``geometry_msgs/PoseStamped`` (dVRK >= 2.2) or ``TransformStamped`` (2.0-2.1), stamped by
their header (the bag's receive time when the header stamp is zero). Video frame times are the image
topic's stamps; without images to keep (none in the bag, or ``images=False``) they are the ``camera_info``
stamps when the bag has that topic. ``camera_info`` is read only for those times or the calibration.
Kinematics are resampled to the frame times by pose interpolation (SLERP; joints linearly), after
shifting them by ``time_offset_s`` (``t_video = t_kinematics + offset``); frames outside the kinematics,
or in a gap of a stream longer than ``max_gap_s``, are dropped; fewer than half kept is refused when the
stamps' spans point to a unit mistake, else warned about. Without images the first image's size is still
checked against the camera.
Images (``sensor_msgs/Image`` mono8/rgb8/bgr8/rgba8/bgra8, or ``CompressedImage``) become grayscale.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..camera import Camera
from ..errors import MissingStreamError, ParameterError, RecordingFormatError, ValidationError
from ..geometry import check_transforms, interpolate_poses, inverse
from ..recording import Recording
from .poses import transforms_from_xyz_quat
from .summary import ImportReport, check_time_offset, finish, unique_increasing
from .video import keeps_aspect, same_aspect_size

logger = logging.getLogger(__name__)

KINEMATICS_MODES = ("auto", "measured", "local", "joints")
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
JOINT_TYPES = ("sensor_msgs/msg/JointState",)
STREAM_TYPES = {"measured": POSE_TYPES, "local": POSE_TYPES, "joints": JOINT_TYPES, "suj": POSE_TYPES}
"""The message types of each kinematics stream (``--topic ARM/STREAM=TOPIC``)."""


def default_topics(arm: str) -> dict[str, tuple[str, ...]]:
    """Candidate topics per stream for ``arm`` (``PSM1``, ``ECM``), dVRK 2.x names first, then 1.x."""
    return {
        "measured": (f"/{arm}/measured_cp", f"/dvrk/{arm}/position_cartesian_current"),
        "local": (f"/{arm}/local/measured_cp", f"/dvrk/{arm}/position_cartesian_local_current"),
        "joints": (f"/{arm}/measured_js", f"/dvrk/{arm}/state_joint_current"),
        "suj": (f"/SUJ/{arm}/measured_cp", f"/dvrk/SUJ/{arm}/position_cartesian_current"),
    }


@dataclass
class _Stream:
    topic: str
    msgtype: str
    time: list[float] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)
    names: list[str] | None = None


# --------------------------------------------------------------------------- bag access


def _topic_overrides(topics: Mapping[str, str], arms: Sequence[str]) -> dict[str, str]:
    """``topics`` keyed ``ARM/STREAM`` with the arm upper-cased; a key naming no arm read or stream is refused."""
    valid = [f"{arm}/{stream}" for arm in arms for stream in STREAM_TYPES] + ["ECM/measured"]
    out: dict[str, str] = {}
    for key, topic in topics.items():
        arm, _, stream = key.partition("/")
        normal = f"{arm.strip().upper()}/{stream.strip()}"
        if normal not in valid:
            raise ParameterError(
                f"topic override {key!r} (--topic {key}={topic}) is not one of {', '.join(valid)}: ARM is an arm "
                f"read (psms, --arm), STREAM one of {', '.join(STREAM_TYPES)}"
            )
        if out.get(normal, topic) != topic:
            raise ParameterError(f"topic override {normal} is given twice ({out[normal]}, {topic})")
        out[normal] = topic
    return out


def _check_type(path: Path, topic: str, msgtype: str, allowed: tuple[str, ...], role: str) -> None:
    """Refuse ``topic`` for ``role`` unless its ``msgtype`` is one of ``allowed``."""
    if msgtype not in allowed:
        raise RecordingFormatError(
            f"{path}: topic {topic} ({role}) has type {msgtype}, expected {' or '.join(allowed)}"
        )


def _open(path: Path):
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:  # pragma: no cover - rosbags is a dependency
        raise RecordingFormatError("reading ROS bags needs the `rosbags` package: pip install rosbags") from None
    if not path.exists():
        raise RecordingFormatError(f"{path}: no such bag (a ROS 1 .bag file or a ROS 2 bag folder)")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own error types, all meaning "not a readable bag"
        raise RecordingFormatError(f"{path}: not a readable ROS bag ({exc})") from None
    return reader


def _stamp(msg: Any, bag_ns: int) -> float:
    header = getattr(msg, "header", None)
    if header is not None:
        t = float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)
        if t > 0:
            return t
    return bag_ns * 1e-9


def _pose_row(msg: Any) -> list[float]:
    if hasattr(msg, "pose"):
        p, q = msg.pose.position, msg.pose.orientation
    else:
        p, q = msg.transform.translation, msg.transform.rotation
    return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]


def _field(msg: Any, *names: str) -> Any:
    for name in names:
        if hasattr(msg, name):
            return getattr(msg, name)
    raise AttributeError(names[0])


def _gray(msg: Any, topic: str) -> NDArray[np.uint8]:
    if hasattr(msg, "format"):  # CompressedImage
        image = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise RecordingFormatError(f"topic {topic}: a CompressedImage ({msg.format}) cannot be decoded")
        return image
    channels = {"mono8": 1, "8UC1": 1, "rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}
    if msg.encoding not in channels:
        raise RecordingFormatError(
            f"topic {topic}: image encoding {msg.encoding!r} is not supported (mono8, rgb8, bgr8, rgba8, bgra8)"
        )
    c = channels[msg.encoding]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size < h * step or step < w * c:
        raise RecordingFormatError(f"topic {topic}: image data has {data.size} bytes, expected {h} x {step}")
    image = data[: h * step].reshape(h, step)[:, : w * c].reshape(h, w, c)
    if c == 1:
        return image[:, :, 0].copy()
    code = {
        "rgb8": cv2.COLOR_RGB2GRAY,
        "bgr8": cv2.COLOR_BGR2GRAY,
        "rgba8": cv2.COLOR_RGBA2GRAY,
        "bgra8": cv2.COLOR_BGRA2GRAY,
    }[msg.encoding]
    return cv2.cvtColor(image, code)


def _read_streams(reader: Any, wanted: Mapping[str, str], path: Path) -> dict[str, _Stream]:
    """Read the topics in ``wanted`` (topic -> kind) into streams.

    Kinds: pose, joints, camera_info, image (grayscale frames), image_stamps (an image topic's times only).
    """
    connections = [c for c in reader.connections if c.topic in wanted]
    streams = {c.topic: _Stream(c.topic, c.msgtype) for c in connections}
    for c in connections:
        kind = wanted[c.topic]
        allowed = {
            "pose": POSE_TYPES,
            "joints": JOINT_TYPES,
            "camera_info": CAMERA_INFO_TYPES,
            "image": IMAGE_TYPES,
            "image_stamps": IMAGE_TYPES,
        }[kind]
        _check_type(path, c.topic, c.msgtype, allowed, kind)
    try:
        for connection, bag_ns, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            stream = streams[connection.topic]
            kind = wanted[connection.topic]
            stream.time.append(_stamp(msg, bag_ns))
            if kind == "pose":
                stream.values.append(_pose_row(msg))
            elif kind == "joints":
                stream.values.append(np.asarray(msg.position, dtype=np.float64))
                if stream.names is None:
                    stream.names = list(msg.name)
                elif list(msg.name) != stream.names:
                    raise RecordingFormatError(
                        f"{path}: topic {connection.topic} changes its joint names at message {len(stream.time) - 1} "
                        f"({', '.join(stream.names)} -> {', '.join(msg.name)}); record one joint layout per topic"
                    )
            elif kind == "camera_info":
                stream.values.append(msg)
            elif kind == "image":
                stream.values.append(_gray(msg, connection.topic))
    except RecordingFormatError:
        raise
    except Exception as exc:  # a truncated chunk or a bad serialisation inside rosbags
        raise _damaged(path, exc) from None
    return streams


def _damaged(path: Path, exc: Exception) -> RecordingFormatError:
    """The error for a bag that rosbags cannot read through (``exc``)."""
    return RecordingFormatError(f"{path}: cannot read messages ({type(exc).__name__}: {exc}); the bag is damaged")


def _first_image_size(reader: Any, topic: str, path: Path) -> tuple[int, int] | None:
    """(width, height) px of the first message on image ``topic`` (a compressed one is decoded); None if empty."""
    connections = [c for c in reader.connections if c.topic == topic]
    try:
        first = next(reader.messages(connections=connections), None)
        if first is None:
            return None
        msg = reader.deserialize(first[2], first[0].msgtype)
    except Exception as exc:  # as in _read_streams
        raise _damaged(path, exc) from None
    if hasattr(msg, "format"):  # CompressedImage
        height, width = _gray(msg, topic).shape
        return width, height
    return int(msg.width), int(msg.height)


# --------------------------------------------------------------------------- streams to arrays


def _pose_stream(stream: _Stream, report: ImportReport) -> tuple[NDArray, NDArray]:
    rows = np.asarray(stream.values, dtype=np.float64).reshape(-1, 7)
    keep, duplicates = unique_increasing(stream.time, f"topic {stream.topic}")
    report.drop(f"duplicate stamps on {stream.topic}", duplicates)
    try:
        T = transforms_from_xyz_quat(rows[keep, :3], rows[keep, 3:], name=f"topic {stream.topic}", from_columns=False)
    except ValidationError as exc:
        raise RecordingFormatError(str(exc)) from None
    return np.asarray(stream.time)[keep], T


def _joint_columns(stream: _Stream, report: ImportReport) -> list[int]:
    """Column of each PSM joint (``PSM_JOINT_NAMES`` order) in the stream's positions, found by name.

    Names match plain (``yaw``) or as the dVRK publishes them (``outer_yaw``); other joints (``jaw``,
    URDF mimic joints) are ignored. Without names the first six positions are taken, and noted.
    """
    from ..sim.kinematics import PSM_JOINT_NAMES

    if not stream.names:
        report.note(f"{stream.topic} has no joint names: took its first 6 positions as {', '.join(PSM_JOINT_NAMES)}")
        return list(range(len(PSM_JOINT_NAMES)))
    columns: dict[str, int] = {}
    for i, name in enumerate(stream.names):
        joint = name.removeprefix("outer_")
        if joint in PSM_JOINT_NAMES:
            if joint in columns:
                raise RecordingFormatError(
                    f"topic {stream.topic}: joint {joint} is named twice ({stream.names[columns[joint]]}, {name})"
                )
            columns[joint] = i
    missing = [j for j in PSM_JOINT_NAMES if j not in columns]
    if missing:
        raise RecordingFormatError(
            f"topic {stream.topic}: its joint names ({', '.join(stream.names)}) lack the PSM joints "
            f"{', '.join(missing)}; expected {', '.join(PSM_JOINT_NAMES)} (or outer_yaw, ... as the dVRK names them), "
            "or read poses instead (--kinematics measured or local)"
        )
    return [columns[j] for j in PSM_JOINT_NAMES]


def _joint_stream(stream: _Stream, report: ImportReport) -> tuple[NDArray, NDArray]:
    """Stamps and PSM joint positions ``(N, 6)`` in ``PSM_JOINT_NAMES`` order, reordered by name."""
    lengths = {v.size for v in stream.values}
    if len(lengths) != 1 or lengths.pop() < 6:
        raise RecordingFormatError(f"topic {stream.topic}: joint states need 6 PSM joints in every message")
    q = np.stack(stream.values)
    if stream.names and len(stream.names) != q.shape[1]:
        raise RecordingFormatError(
            f"topic {stream.topic}: {len(stream.names)} joint names but {q.shape[1]} positions per message"
        )
    q = q[:, _joint_columns(stream, report)]
    keep, duplicates = unique_increasing(stream.time, f"topic {stream.topic}")
    report.drop(f"duplicate stamps on {stream.topic}", duplicates)
    return np.asarray(stream.time)[keep], q[keep]


def _camera_from_info(msg: Any, topic: str, path: Path) -> Camera:
    model = str(msg.distortion_model or "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial", ""):
        raise RecordingFormatError(f"{path}: topic {topic}: distortion_model {model!r} is not an OpenCV pinhole model")
    K = np.asarray(_field(msg, "k", "K"), dtype=np.float64).reshape(3, 3)
    if K[0, 0] == 0:  # sensor_msgs/CameraInfo: K[0] == 0 marks an uncalibrated camera
        raise MissingStreamError(
            f"{path}: topic {topic} is an uncalibrated camera_info (K is zero); "
            "pass a calibration (--camera CAMERA.yaml)"
        )
    dist = np.asarray(_field(msg, "d", "D"), dtype=np.float64)
    try:
        return Camera(K, dist, (int(msg.width), int(msg.height)))
    except ValidationError as exc:
        raise ValidationError(f"{path}: topic {topic}: {exc}") from None


def _check_timing(time_offset_s: float, max_gap_s: float | None) -> None:
    """Refuse a non-finite time offset and a gap limit that is not a positive number of seconds."""
    check_time_offset(time_offset_s)
    if max_gap_s is not None and not (np.isfinite(max_gap_s) and max_gap_s > 0):
        raise ParameterError(f"max_gap_s (--max-gap) is {max_gap_s!r}; expected a positive number of seconds")


def _coverage(time: NDArray, frames: NDArray, max_gap_s: float | None) -> NDArray[np.bool_]:
    """Frames inside the stream's span and not inside a gap between its stamps longer than ``max_gap_s``."""
    gap = max_gap_s if max_gap_s is not None else 5.0 * float(np.median(np.diff(time))) if time.size > 1 else 0.0
    inside = (frames >= time[0]) & (frames <= time[-1])
    if time.size < 2:
        return inside & (frames == time[0])
    after = np.clip(np.searchsorted(time, frames), 1, time.size - 1)
    return inside & ((time[after] - time[after - 1]) <= gap)


MIN_KEPT_FRACTION = 0.5
"""Fewer frames with kinematics than this fraction are refused (spans ``UNIT_SPAN_RATIO`` apart) or warned about."""
UNIT_SPAN_RATIO = 10.0
"""Stamp spans this many times apart point to stamps in another unit (ms read as s gives 1000x)."""


def _frames_with_kinematics(
    path: Path,
    frame_time: NDArray,
    frame_topic: str,
    kinematics_times: Sequence[NDArray],
    max_gap_s: float | None,
    report: ImportReport,
) -> NDArray[np.bool_]:
    """The frames every kinematics stream covers (``_coverage``); refuses none, or too few for a unit mistake."""
    in_span = np.logical_and.reduce([_coverage(t, frame_time, np.inf) for t in kinematics_times])
    covered = np.logical_and.reduce([_coverage(t, frame_time, max_gap_s) for t in kinematics_times])
    report.drop("frames without kinematics", int((~covered).sum()))
    start, end = max(t[0] for t in kinematics_times), min(t[-1] for t in kinematics_times)
    spans = f"video {frame_time[0]:.3f}..{frame_time[-1]:.3f} s, kinematics {start:.3f}..{end:.3f} s"
    if not in_span.any():
        raise ValidationError(
            f"{path}: no video frame falls inside the kinematics' time span; check the stamps or the time offset "
            f"(--time-offset) ({spans})"
        )
    if not covered.any():
        raise _gap_error(path, int(in_span.sum()), kinematics_times, max_gap_s)
    kept = int(covered.sum())
    if kept < MIN_KEPT_FRACTION * frame_time.size:
        few = f"only {kept} of {frame_time.size} video frames have kinematics ({spans})"
        video_span, kinematics_span = frame_time[-1] - frame_time[0], end - start
        ratio = max(video_span, kinematics_span) / max(min(video_span, kinematics_span), 1e-9)
        if ratio >= UNIT_SPAN_RATIO:
            longer = f"the video's ({frame_topic})" if video_span > kinematics_span else "the kinematics'"
            raise ValidationError(
                f"{path}: {few}: {longer} stamps span {ratio:.0f}x the others', as stamps in another unit do "
                "(ms read as s gives 1000x); fix the stamps of that topic"
            )
        report.note(f"{few}: check the clocks (--time-offset) and the gap limit (--max-gap)")
        logger.warning("%s: %s", path, few)
    return covered


def _gap_error(path: Path, inside: int, times: Sequence[NDArray], max_gap_s: float | None) -> ValidationError:
    """The error for a gap limit that removed every frame inside the kinematics' span."""
    step = max(float(np.median(np.diff(t))) for t in times if t.size > 1)
    if max_gap_s is None:
        limit, fix = "the default five median steps", "pass a --max-gap above it to interpolate across the gaps"
    else:
        limit = f"max_gap_s (--max-gap) {max_gap_s:g} s"
        fix = "pass a --max-gap above it, or none for the default (five median steps)"
    return ValidationError(
        f"{path}: all {inside} video frames inside the kinematics' time span fall in gaps between kinematics "
        f"stamps longer than {limit}; the kinematics' median step is {step:.3g} s: {fix}"
    )


# --------------------------------------------------------------------------- the importer


def import_dvrk_bag(
    path: str | os.PathLike,
    *,
    psms: Sequence[str] = ("PSM1", "PSM2"),
    camera: Camera | None = None,
    kinematics: str = "auto",
    topics: Mapping[str, str] | None = None,
    image_topic: str | None = None,
    camera_info_topic: str | None = None,
    images: bool = True,
    image_size: tuple[int, int] | None = None,
    psm_base: Mapping[str, ArrayLike] | None = None,
    time_offset_s: float = 0.0,
    max_gap_s: float | None = None,
    name: str | None = None,
) -> tuple[Recording, ImportReport]:
    """Build a recording from a dVRK bag (ROS 1 ``.bag`` or ROS 2 bag folder).

    Parameters
    ----------
    path : path
        The bag.
    psms : sequence of str
        Arms to read (``PSM1``...); an arm without any kinematics topic is an error. Recording names are
        lower case (``psm1``).
    camera : Camera, optional
        Calibration; default from the ``camera_info`` topic's first message (an uncalibrated one, K zero,
        is an error).
    kinematics : str
        ``auto``, ``measured``, ``local`` or ``joints`` (see the module docstring).
    topics : mapping, optional
        Overrides ``"<ARM>/<stream>"`` -> topic, streams ``measured``, ``local``, ``joints``, ``suj``
        (e.g. ``{"PSM1/measured": "/psm1/cp"}``), and ``ECM/measured`` for ``T_base_ecm``.
    image_topic, camera_info_topic : str, optional
        Defaults: the one ``sensor_msgs/Image`` (or ``CompressedImage``) topic, the one CameraInfo topic.
    images : bool
        Keep the video frames (grayscale) in the recording.
    image_size : (width, height), optional
        Resize frames (and the camera) to this size, px; it keeps their aspect ratio (to whole pixels).
    psm_base : mapping of str to (4, 4), optional
        ``T_ecm_rcm`` per arm, for ``local``/``joints`` kinematics without SUJ topics.
    time_offset_s : float
        ``t_video = t_kinematics + time_offset_s``.
    max_gap_s : float, optional
        Longest gap between a stream's stamps to interpolate across (default five median steps).
    """
    if kinematics not in KINEMATICS_MODES:
        raise ParameterError(f"kinematics {kinematics!r} is not one of {', '.join(KINEMATICS_MODES)}")
    _check_timing(time_offset_s, max_gap_s)
    p = Path(path)
    arms = [a.upper() for a in psms]
    topics = _topic_overrides(topics or {}, arms)
    psm_base = {k.upper(): np.asarray(v, dtype=np.float64) for k, v in (psm_base or {}).items()}
    report = ImportReport("rosbag", str(p))
    reader = _open(p)
    try:
        available = {c.topic: c.msgtype for c in reader.connections}
        listing = ", ".join(sorted(available)) or "none"

        def resolve(arm: str, stream: str) -> str | None:
            key = f"{arm}/{stream}"
            if key in topics:
                if topics[key] not in available:
                    raise MissingStreamError(f"{p}: topic {topics[key]} ({key}) is not in the bag; topics: {listing}")
                _check_type(p, topics[key], available[topics[key]], STREAM_TYPES[stream], f"--topic {key}")
                return topics[key]
            return next((t for t in default_topics(arm)[stream] if t in available), None)

        def only(types: tuple[str, ...], given: str | None, what: str, option: str) -> str | None:
            if given is not None:
                if given not in available:
                    raise MissingStreamError(f"{p}: {what} topic {given} is not in the bag; topics: {listing}")
                _check_type(p, given, available[given], types, option)
                return given
            found = [t for t, m in available.items() if m in types]
            if len(found) > 1:
                raise ParameterError(
                    f"{p}: several {what} topics ({', '.join(sorted(found))}); choose one with {option}"
                )
            return found[0] if found else None

        image_t = only(IMAGE_TYPES, image_topic, "image", "--image-topic") if images or image_topic else None
        info_t = None
        if camera is None or image_t is None:  # camera_info gives the calibration or the frame times
            info_t = only(CAMERA_INFO_TYPES, camera_info_topic, "camera_info", "--camera-info-topic")
        if image_t is None and info_t is None:  # images not kept: their stamps still give the frame times
            image_t = only(IMAGE_TYPES, None, "image", "--image-topic")
        if image_t is None and info_t is None:
            raise MissingStreamError(
                f"{p}: no image or camera_info topic gives the video frame times; topics: {listing}"
            )
        if camera is None and info_t is None:
            raise MissingStreamError(f"{p}: no camera_info topic; pass a calibration (--camera CAMERA.yaml)")
        image_topics = [t for t, m in available.items() if m in IMAGE_TYPES]
        size_topic = image_t or (image_topics[0] if len(image_topics) == 1 else None)
        if not images and len(image_topics) > 1 and image_t is None:
            report.note("image size not checked against the camera: several image topics; name one (--image-topic)")

        plan: dict[str, dict[str, str]] = {}
        for arm in arms:
            found = {s: resolve(arm, s) for s in ("measured", "local", "joints", "suj")}
            ecm = resolve("ECM", "measured")
            has_base = arm in psm_base or (found["suj"] is not None and ecm is not None)
            modes = [kinematics] if kinematics != "auto" else ["measured", "local", "joints"]
            chosen = None
            for mode in modes:
                if found[mode] is None:
                    continue
                if mode in ("local", "joints") and not has_base:
                    continue
                chosen = mode
                break
            if chosen is None:
                relative = [m for m in ("local", "joints") if found[m] is not None and m in modes]
                if relative:
                    raise MissingStreamError(
                        f"{p}: {arm} has only {relative[0]} kinematics ({found[relative[0]]}), which are relative to "
                        f"its RCM and need the PSM base in the ECM frame: topics /SUJ/{arm}/measured_cp and "
                        f"/ECM/measured_cp, or a registration (--psm-base {arm}=FILE.json)"
                    )
                stream = "measured" if kinematics == "auto" else kinematics
                looked = " or ".join(default_topics(arm)[stream])
                if kinematics == "auto":
                    looked += ", their local/ and measured_js variants"
                in_bag = [a for a in arms if a != arm and any(resolve(a, s) for s in modes)]
                arm_options = " ".join("--arm " + a for a in in_bag)
                fewer_arms = f", or read only the arms in the bag: {arm_options} (psms={in_bag!r})" if in_bag else ""
                raise MissingStreamError(
                    f"{p}: no {'' if kinematics == 'auto' else kinematics + ' '}kinematics topic for {arm} (looked for "
                    f"{looked}); topics: {listing}; "
                    f"override with --topic {arm}/{stream}=TOPIC{fewer_arms}"
                )
            plan[arm] = {"mode": chosen, "topic": found[chosen]}  # type: ignore[dict-item]
            if chosen in ("local", "joints") and arm not in psm_base:
                plan[arm] |= {"suj": found["suj"], "ecm": ecm}  # type: ignore[dict-item]
            report.note(f"{arm.lower()}: {chosen} kinematics from {found[chosen]}")
        if any(entry["mode"] == "measured" or "suj" in entry for entry in plan.values()):
            report.note(
                "poses through the setup joints are centimetres off per arm: solve with --param psm_correction_mm=2"
            )
        ecm_topic = resolve("ECM", "measured")

        wanted: dict[str, str] = {}
        for entry in plan.values():
            wanted[entry["topic"]] = "joints" if entry["mode"] == "joints" else "pose"
            for extra in ("suj", "ecm"):
                if entry.get(extra):
                    wanted[entry[extra]] = "pose"
        if ecm_topic:
            wanted[ecm_topic] = "pose"
        if info_t:
            wanted[info_t] = "camera_info"
        if image_t:
            wanted[image_t] = "image" if images else "image_stamps"
        streams = _read_streams(reader, wanted, p)
        first_size = _first_image_size(reader, size_topic, p) if size_topic and not images else None
    finally:
        reader.close()

    empty = [t for t in wanted if t not in streams or not streams[t].time]
    if empty:
        raise MissingStreamError(f"{p}: topic {empty[0]} has no messages")
    if camera is None:
        camera = _camera_from_info(streams[info_t].values[0], info_t, p)  # type: ignore[index]
    frame_topic = image_t or info_t
    frame_stream = streams[frame_topic]  # type: ignore[index]
    keep, duplicates = unique_increasing(frame_stream.time, f"topic {frame_topic}")
    report.frames_read = len(frame_stream.time)
    report.drop("duplicate frame stamps", duplicates)
    frame_time = np.asarray(frame_stream.time)[keep]

    pose_cache: dict[str, tuple[NDArray, NDArray]] = {}

    def poses(topic: str) -> tuple[NDArray, NDArray]:
        if topic not in pose_cache:
            t, T = _pose_stream(streams[topic], report)
            pose_cache[topic] = (t + time_offset_s, T)
        return pose_cache[topic]

    kinematics_times: list[NDArray] = []
    sources: list[tuple[str, str, NDArray, Any]] = []
    for arm, entry in plan.items():
        if entry["mode"] == "joints":
            t, q = _joint_stream(streams[entry["topic"]], report)
            t = t + time_offset_s
            sources.append((arm, "joints", t, q))
        else:
            t, T = poses(entry["topic"])
            sources.append((arm, "pose", t, T))
        kinematics_times.append(t)
        kinematics_times += [poses(entry[extra])[0] for extra in ("suj", "ecm") if entry.get(extra)]
    if ecm_topic:
        kinematics_times.append(poses(ecm_topic)[0])
    covered = _frames_with_kinematics(p, frame_time, frame_topic, kinematics_times, max_gap_s, report)
    t_frames = frame_time[covered]

    def at_frames(topic: str) -> NDArray:
        t, T = poses(topic)
        return interpolate_poses(t, T, t_frames, name=f"topic {topic}")

    T_ecm_psm: dict[str, NDArray] = {}
    for arm, kind, t, data in sources:
        entry = plan[arm]
        if kind == "joints":
            from ..sim.kinematics import psm_fk

            q = np.stack([np.interp(t_frames, t, data[:, j]) for j in range(data.shape[1])], axis=1)
            T_rcm_tip = psm_fk(q)
        else:
            T_rcm_tip = interpolate_poses(t, data, t_frames, name=f"topic {entry['topic']}")
        if entry["mode"] == "measured":
            T_ecm_psm[arm.lower()] = T_rcm_tip
            continue
        if arm in psm_base:
            base = check_transforms(psm_base[arm][None], f"psm_base {arm}")[0]
            T_ecm_rcm = np.broadcast_to(base, (t_frames.size, 4, 4))
        else:
            T_ecm_rcm = inverse(at_frames(entry["ecm"])) @ at_frames(entry["suj"])
        T_ecm_psm[arm.lower()] = T_ecm_rcm @ T_rcm_tip

    frames = None
    if image_t and images:
        stack = [frame_stream.values[i] for i in np.asarray(keep)[covered]]
        shapes = {f.shape for f in stack}
        if len(shapes) != 1:
            raise RecordingFormatError(f"{p}: topic {image_t} changes image size ({sorted(shapes)})")
        frames = np.stack(stack)
    images_size = (frames.shape[2], frames.shape[1]) if frames is not None else first_size
    size = images_size or camera.image_size
    if size != camera.image_size:
        mismatch = (
            f"{p}: images on {size_topic} are {size[0]}x{size[1]} but the camera is calibrated at "
            f"{camera.width}x{camera.height}"
        )
        if not keeps_aspect(camera.image_size, size):
            raise ValidationError(f"{mismatch}, another aspect ratio; pass their calibration (--camera CAMERA.yaml)")
        if image_size is None:
            raise ValidationError(
                f"{mismatch}; pass image_size (--size {size[0]}x{size[1]}) to scale the camera to them, "
                "or their calibration"
            )
    if image_size is not None:
        target = (int(image_size[0]), int(image_size[1]))
        if not keeps_aspect(size, target):
            subject = f"images on {size_topic}" if frames is not None or size != camera.image_size else "camera"
            raise ValidationError(
                f"{p}: image_size (--size) {target[0]}x{target[1]} changes the aspect ratio of the {size[0]}x{size[1]} "
                f"{subject}; pass a size of the same aspect ratio, e.g. {same_aspect_size(size, target[0])}"
            )
        if frames is not None and size != target:
            frames = np.stack([cv2.resize(f, target, interpolation=cv2.INTER_AREA) for f in frames])
        if camera.image_size != target:
            camera = camera.resized(target)
    recording = Recording(
        time=t_frames,
        camera=camera,
        T_ecm_psm=T_ecm_psm,
        T_base_ecm=at_frames(ecm_topic) if ecm_topic else None,
        images=frames,
        name=name or p.stem,
        meta={"source": str(p), "time_offset_s": float(time_offset_s), "frame_topic": frame_topic},
    )
    report.frames_kept = int(t_frames.size)
    return finish(recording, [report]), report
