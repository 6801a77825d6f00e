"""Video files (mp4, avi, ... whatever OpenCV's FFmpeg backend opens) decoded to grayscale frames."""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from ..camera import Camera
from ..errors import ParameterError, RecordingFormatError, ValidationError
from ..recording import Recording
from .summary import ImportReport, finish

FPS_TOLERANCE = 0.05
"""Largest relative difference between a video's frame rate and the frame rate of the recording it joins."""
LONGEST_STEP_FACTOR = 1.5
"""A recording step beyond this many median steps is a missing frame: a video cannot be paired by index."""


@dataclass(frozen=True, eq=False)
class Video:
    """Frames ``(N, H, W)`` uint8 grayscale, their times ``(N,)`` s (frame index / fps) and the source size.

    ``indices (N,)``: each frame's index in the video (``start, start + step, ..``).
    """

    frames: NDArray[np.uint8]
    time: NDArray[np.float64]
    fps: float
    source_size: tuple[int, int]
    source: str
    indices: NDArray[np.intp]

    @property
    def step(self) -> int:
        """Video frames from one decoded frame to the next."""
        return int(self.indices[1] - self.indices[0]) if len(self.indices) > 1 else 1

    @property
    def every_frame(self) -> bool:
        """Whether the frames are the video's from its first, none skipped."""
        return bool(np.array_equal(self.indices, np.arange(len(self.indices))))


def read_video(
    path: str | os.PathLike,
    *,
    size: tuple[int, int] | None = None,
    start: int = 0,
    stop: int | None = None,
    step: int = 1,
    fps: float | None = None,
) -> Video:
    """Decode frames ``start:stop:step`` of a video to grayscale, resized to ``size`` (width, height) px.

    Resizing uses area interpolation (:func:`cv2.resize` ``INTER_AREA``) and keeps pixel centres, so
    a camera calibrated at the source size maps with :meth:`handeye_opt.camera.Camera.resized`. Frame
    times are ``index / fps`` from the container's frame rate (or ``fps``, which overrides it). A ``size``
    of another aspect ratio than the video's (to whole pixels) is refused.
    """
    p = Path(path)
    if not p.exists():
        raise RecordingFormatError(f"{p}: no such video file")
    if step < 1 or start < 0 or (stop is not None and stop <= start):
        raise ParameterError(f"video frames {start}:{stop}:{step}: need start >= 0, stop > start, step >= 1")
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ParameterError(f"fps (--fps) {fps!r}: expected a positive number of frames per second")
    capture = cv2.VideoCapture(str(p))
    if not capture.isOpened():
        raise RecordingFormatError(f"{p}: OpenCV cannot open this video (unknown codec or not a video file)")
    try:
        rate = fps if fps is not None else float(capture.get(cv2.CAP_PROP_FPS))
        if not rate or not np.isfinite(rate) or rate <= 0:
            raise RecordingFormatError(f"{p}: the video has no frame rate; pass fps (--fps)")
        width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        if size is not None:
            _check_keeps_aspect(p, (width, height), (int(size[0]), int(size[1])))
        if start:
            capture.set(cv2.CAP_PROP_POS_FRAMES, start)
        frames, indices = [], []
        index = start
        while stop is None or index < stop:
            ok, image = capture.read()
            if not ok:
                break
            if (index - start) % step == 0:
                gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
                if size is not None and (gray.shape[1], gray.shape[0]) != tuple(size):
                    gray = cv2.resize(gray, tuple(int(v) for v in size), interpolation=cv2.INTER_AREA)
                frames.append(gray)
                indices.append(index)
            index += 1
    finally:
        capture.release()
    if not frames:
        raise RecordingFormatError(f"{p}: no frames decoded from frame {start} (the video is empty or truncated)")
    index_array = np.asarray(indices, dtype=np.intp)
    return Video(np.stack(frames).astype(np.uint8), index_array / rate, rate, (width, height), str(p), index_array)


def keeps_aspect(size: tuple[int, int], target: tuple[int, int]) -> bool:
    """Whether ``target`` (width, height) px is ``size`` scaled by one factor, rounded to whole pixels."""
    (w, h), (tw, th) = size, target
    return max((tw - 0.5) / w, (th - 0.5) / h) <= min((tw + 0.5) / w, (th + 0.5) / h)


def same_aspect_size(source: tuple[int, int], width: int) -> str:
    """``"WxH"``: the size of ``width`` px that keeps the aspect ratio of ``source`` (width, height) px."""
    return f"{width}x{round(width * source[1] / source[0])}"


def _check_keeps_aspect(path: Path, source: tuple[int, int], size: tuple[int, int]) -> None:
    """Refuse decoding a ``source`` (width, height) px video at a ``size`` of another aspect ratio."""
    if not keeps_aspect(source, size):
        raise ParameterError(
            f"{path}: size (--size) {size[0]}x{size[1]} changes the aspect ratio of the {source[0]}x{source[1]} "
            f"video; pass a size of the same aspect ratio, e.g. {same_aspect_size(source, size[0])}"
        )


def fit_camera(camera: Camera, video: Video, source: str) -> Camera:
    """The camera for the decoded frames: resized when the frames were resized from the calibrated size."""
    size = (video.frames.shape[2], video.frames.shape[1])
    if camera.image_size == size:
        return camera
    if camera.image_size == video.source_size:
        return camera.resized(size)
    raise ValidationError(
        f"{source}: video frames are {video.source_size[0]}x{video.source_size[1]} but the camera is calibrated at "
        f"{camera.width}x{camera.height}; use the calibration of this video"
    )


def recording_from_video(video: Video, camera: Camera, *, name: str = "") -> tuple[Recording, ImportReport]:
    """A recording of the video alone: frame times, the (resized) camera and the grayscale frames."""
    report = ImportReport("video", video.source, frames_read=len(video.time), frames_kept=len(video.time))
    report.note(f"{video.fps:g} fps, {video.frames.shape[2]}x{video.frames.shape[1]} grayscale")
    rec = Recording(
        time=video.time,
        camera=fit_camera(camera, video, video.source),
        images=video.frames,
        name=name or Path(video.source).stem,
        meta={"source": video.source, "video": video_placement(video, len(video.time))},
    )
    return finish(rec, [report]), report


def video_placement(video: Video, n_frames: int) -> dict[str, object]:
    """For ``meta["video"]``: recording frame k is video frame ``first_frame + k * step``, for the
    ``n_frames`` recording frames the video was placed on (a recording cut later no longer matches)."""
    return {
        "source": video.source,
        "fps": video.fps,
        "first_frame": int(video.indices[0]),
        "step": video.step,
        "n_frames": int(n_frames),
    }


def add_video(
    recording: Recording, video: Video, *, truncate: bool = False, replace: bool = False
) -> tuple[Recording, ImportReport]:
    """Put the video's frames into ``recording``: video frame i is recording frame i.

    A video decoded from a ``start`` or at a ``step`` keeps the recording's frames it has
    (``recording[start::step]``); frames one has and the other lacks need ``truncate``. The video's
    frame rate must be the recording's (within :data:`FPS_TOLERANCE`), and images the recording has
    are replaced only with ``replace``. The recording's camera and pixels are kept: the frames are
    stored at its image size or at a working size below it (``meta["video"]`` records which video
    frame each recording frame is, see :func:`video_placement`).
    """
    _check_replace(recording, video, replace)
    rate = _check_frame_rate(recording, video)
    working_size = _check_frame_size(recording, video)
    report = ImportReport("video", video.source, frames_read=len(video.time))
    report.note(f"{video.fps:g} fps" + (f" (the recording's {rate:.4g} Hz)" if rate else ""))
    if working_size:
        width, height = recording.camera.image_size
        report.note(
            f"images stored at a working size of {working_size}; the camera and the pixels stay at {width}x{height}"
        )
    n, m = recording.n_frames, video.frames.shape[0]
    start, step = int(video.indices[0]), video.step
    selected = len(range(start, n, step))
    if selected != m and not truncate:
        chosen = "" if video.every_frame else f" (video frames {start}::{step}: {selected} of the recording's)"
        raise ValidationError(
            f"{video.source}: {m} frames but recording {recording.name!r} has {n}{chosen}; pass truncate "
            "(--truncate) to keep the frames both have"
        )
    keep = min(selected, m)
    if keep == 0:
        raise ValidationError(
            f"{video.source}: starts at frame {start}, past recording {recording.name!r}'s {n} frames"
        )
    report.drop("video frames beyond the recording", m - keep)
    report.drop("recording frames beyond the video", selected - keep)
    if not video.every_frame:
        report.drop("recording frames between the video's (start, step)", n - selected)
    report.frames_kept = keep
    rec = recording[start : start + step * keep : step]
    meta = {**rec.meta, "video": video_placement(video, keep)}
    rec = dataclasses.replace(rec, images=video.frames[:keep], meta=meta)
    return finish(rec, [report]), report


def _check_replace(recording: Recording, video: Video, replace: bool) -> None:
    """Refuse to overwrite the recording's images unless ``replace``."""
    if recording.images is not None and not replace:
        shape = recording.images.shape
        raise ValidationError(
            f"recording {recording.name!r} already has images ({shape[0]} frames, {shape[2]}x{shape[1]}); pass "
            f"replace (--replace) to replace them with {video.source}'s"
        )


def _check_frame_rate(recording: Recording, video: Video) -> float | None:
    """The recording's frame rate, Hz (None for one frame); refused when the video's differs by more than
    :data:`FPS_TOLERANCE`, or when the recording lacks frames (a step beyond :data:`LONGEST_STEP_FACTOR`
    median steps), since video frame i is paired with recording frame i."""
    if recording.n_frames < 2:
        return None
    steps = np.diff(recording.time)
    rate = 1.0 / float(np.median(steps))
    gap = int(np.argmax(steps))
    if steps[gap] > LONGEST_STEP_FACTOR / rate:  # video frames are evenly spaced; from here on i is not i
        raise ValidationError(
            f"{video.source}: recording {recording.name!r} steps {steps[gap]:.4g} s after frame {gap} (median "
            f"{1.0 / rate:.4g} s): it lacks frames there (an import dropped them), so video frame i would not be "
            "recording frame i after it; import the images with the recording (e.g. from the bag), or add the "
            "video to the part before the gap"
        )
    if abs(video.fps - rate) > FPS_TOLERANCE * rate:
        raise ValidationError(
            f"{video.source}: the video is {video.fps:g} fps but recording {recording.name!r} has frames at "
            f"{rate:.4g} Hz; video frame i would go with recording frame i, {video.fps / rate:.3g} times as far "
            f"apart in time. Add a video recorded at {rate:.4g} fps, or pass fps (--fps {rate:.4g}) if the "
            "video's own frame rate is wrong"
        )
    return rate


def _check_frame_size(recording: Recording, video: Video) -> str:
    """The working size ``"WxH"`` the frames are stored at below the camera's image size ("" at its size).

    The frames must show the camera's image scaled by one factor (video and frames of the camera's aspect
    ratio) and not be larger than it; otherwise the error names the ``--size`` to decode at.
    """
    camera = recording.camera
    decoded = (video.frames.shape[2], video.frames.shape[1])
    if decoded == camera.image_size:
        return ""
    fits = (
        keeps_aspect(camera.image_size, video.source_size)
        and keeps_aspect(camera.image_size, decoded)
        and decoded[0] < camera.width
    )
    if fits:
        return f"{decoded[0]}x{decoded[1]}"
    source = f"{video.source_size[0]}x{video.source_size[1]}"
    frames = source if decoded == video.source_size else f"{decoded[0]}x{decoded[1]} (from a {source} video)"
    if not keeps_aspect(camera.image_size, video.source_size):
        fix = "another aspect ratio: add the video this camera recorded"
    else:
        fix = f"decode them at the recording's size (--size {camera.width}x{camera.height}) or below it"
    raise ValidationError(
        f"{video.source}: frames are {frames} but the camera of recording {recording.name!r} is calibrated at "
        f"{camera.width}x{camera.height}; {fix}"
    )
