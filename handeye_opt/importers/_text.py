"""Reading text files line by line with errors that name the file and the line."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import RecordingFormatError, with_article


def read_text(path: str | os.PathLike, kind: str) -> str:
    """The whole file as UTF-8 text; a missing, unreadable or non-UTF-8 file is a :class:`RecordingFormatError`."""
    p = Path(path)
    if not p.exists():
        raise RecordingFormatError(f"{p}: no such {kind} file")
    if p.is_dir():
        raise RecordingFormatError(f"{p}: is a folder, expected {with_article(kind)} file")
    try:
        return p.read_text(encoding="utf-8-sig")  # a byte-order mark (as Excel saves CSV) is dropped
    except UnicodeDecodeError:
        raise RecordingFormatError(
            f"{p}: not UTF-8 text (expected {with_article(kind)} file); if it is text in another encoding "
            "(Latin-1, UTF-16), re-save it as UTF-8"
        ) from None
    except OSError as exc:
        raise RecordingFormatError(f"{p}: cannot read {kind} file ({exc.strerror})") from None


def numeric_rows(
    path: str | os.PathLike,
    kind: str,
    columns: int | tuple[int, ...],
    *,
    sep: str | None = None,
    skip: int = 0,
    text: str | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """Parse a table of numbers: rows ``(N, C)`` and their 1-based line numbers ``(N,)``.

    Blank lines and lines starting with ``#`` are skipped, and so are the first ``skip`` lines;
    ``sep=None`` splits on whitespace. A row with another column count (``columns`` may list the
    accepted counts; the first row fixes it) or a token that is not a number raises
    :class:`RecordingFormatError` naming the file and the line. ``text``: the file's contents, when the
    caller has read them already (:func:`read_text`).
    """
    if text is None:
        text = read_text(path, kind)
    accepted = (columns,) if isinstance(columns, int) else tuple(columns)
    rows: list[list[float]] = []
    lines: list[int] = []
    width: int | None = None
    for number, raw in enumerate(text.splitlines(), start=1):
        if number <= skip:
            continue
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        tokens = [t for t in (line.split(sep) if sep else line.split()) if sep is None or t.strip() != ""]
        if len(tokens) not in accepted or (width is not None and len(tokens) != width):
            expected = width if width is not None else " or ".join(str(c) for c in accepted)
            raise RecordingFormatError(
                f"{path}, line {number}: {len(tokens)} columns, expected {expected} ({kind}); "
                "the file is truncated or not this format"
            )
        width = len(tokens)
        try:
            rows.append([float(t) for t in tokens])
        except ValueError:
            bad = next(t for t in tokens if not is_number(t))
            raise RecordingFormatError(f"{path}, line {number}: {bad.strip()!r} is not a number ({kind})") from None
        lines.append(number)
    if not rows:
        raise RecordingFormatError(f"{path}: no data rows ({kind})")
    return np.asarray(rows, dtype=np.float64), np.asarray(lines, dtype=np.intp)


def is_number(token: str) -> bool:
    """Whether ``float`` reads ``token``."""
    try:
        float(token)
    except ValueError:
        return False
    return True
