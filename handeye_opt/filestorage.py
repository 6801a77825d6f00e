"""OpenCV FileStorage through memory: Python reads and writes the file, OpenCV only its text.

OpenCV parses a file name itself: everything after a ``?`` is taken as options, so ``run?2/calib.yaml``
was written to ``run`` (and read from it), and the named file was left empty.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import cv2

from .atomic import atomic_write
from .errors import RecordingFormatError


def open_text(text: str, source: str | os.PathLike, what: str) -> cv2.FileStorage:
    """A FileStorage reading ``text`` (YAML, XML or JSON); a :class:`RecordingFormatError` naming ``source``
    and ``what`` it should be if OpenCV cannot parse it."""
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except cv2.error as exc:
        raise RecordingFormatError(f"{source}: not a readable {what} ({exc.err})") from None
    except SystemError:  # OpenCV 5's binding on text its parser rejects, with no reason given
        raise RecordingFormatError(f"{source}: not a readable {what} (OpenCV cannot parse it)") from None
    if not fs.isOpened():
        raise RecordingFormatError(f"{source}: not a readable {what} (OpenCV cannot open it)")
    return fs


def write_yaml(path: str | os.PathLike, entries: Iterable[tuple[str, Any]]) -> None:
    """Write ``(name, value)`` entries as an OpenCV FileStorage YAML at ``path``, atomically."""
    fs = cv2.FileStorage(".yaml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    for name, value in entries:
        fs.write(name, value)
    text = fs.releaseAndGetString()
    with atomic_write(path, suffix=".yaml") as tmp:
        Path(tmp).write_text(text, encoding="utf-8")
