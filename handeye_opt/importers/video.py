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
    times are ``index / fps`` from the container's frame rate (or ``fps`` if the container lacks one).
    """
    p = Path(path)
    if not p.exists():
        raise RecordingFormatError(f"{p}: no such video file")
    if step < 1 or start < 0 or (stop is not None and stop <= start):
        raise ParameterError(f"video frames {start}:{stop}:{step}: need start >= 0, stop > start, step >= 1")
    capture = cv2.VideoCapture(str(p))
    if not capture.isOpened():
        raise RecordingFormatError(f"{p}: OpenCV cannot open this video (unknown codec or not a video file)")
    try:
        rate = fps if fps is not None else float(capture.get(cv2.CAP_PROP_FPS))
        if not rate or not np.isfinite(rate) or rate <= 0:
            raise RecordingFormatError(f"{p}: the video has no frame rate; pass fps")
        width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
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
        meta={"source": video.source},
    )
    return finish(rec, [report]), report


def add_video(recording: Recording, video: Video, *, truncate: bool = False) -> tuple[Recording, ImportReport]:
    """Put the video's frames into ``recording``: video frame i is recording frame i.

    A video decoded from a ``start`` or at a ``step`` keeps the recording's frames it has
    (``recording[start::step]``); frames one has and the other lacks need ``truncate``.
    """
    report = ImportReport("video", video.source, frames_read=len(video.time))
    n, m = recording.n_frames, video.frames.shape[0]
    start = int(video.indices[0])
    step = int(video.indices[1] - video.indices[0]) if m > 1 else 1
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
    rec = dataclasses.replace(rec, images=video.frames[:keep], camera=fit_camera(recording.camera, video, video.source))
    return finish(rec, [report]), report
