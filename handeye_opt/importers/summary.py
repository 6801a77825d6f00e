"""What an import kept and dropped, as one summary line and a JSON record for the recording's meta."""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError, ValidationError
from ..recording import Recording

logger = logging.getLogger(__name__)


@dataclass
class ImportReport:
    """Counts of what an importer read, kept and dropped, and notes on choices it made.

    ``dropped`` maps a reason (``"frames without kinematics"``, ``"duplicate stamps"``, ...) to a count;
    ``notes`` are short sentences (``"rotation layout: row-major (chosen by angular velocity)"``).
    """

    kind: str
    source: str
    frames_read: int = 0
    frames_kept: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def drop(self, reason: str, count: int) -> None:
        """Add ``count`` dropped items for ``reason`` (zero counts are not recorded)."""
        if count:
            self.dropped[reason] = self.dropped.get(reason, 0) + int(count)

    def note(self, text: str) -> None:
        self.notes.append(text)

    def line(self) -> str:
        """One line: ``import KIND SOURCE: kept K of N frames; dropped: ...; notes``."""
        text = f"import {self.kind} {self.source}: kept {self.frames_kept} of {self.frames_read} frames"
        if self.dropped:
            text += "; dropped " + ", ".join(f"{n} {reason}" for reason, n in self.dropped.items())
        else:
            text += "; dropped nothing"
        if self.notes:
            text += "; " + "; ".join(self.notes)
        return text

    def as_meta(self) -> dict[str, Any]:
        """A JSON-serialisable record for ``Recording.meta["imports"]``."""
        return {
            "kind": self.kind,
            "source": self.source,
            "frames_read": self.frames_read,
            "frames_kept": self.frames_kept,
            "dropped": dict(self.dropped),
            "notes": list(self.notes),
        }


def check_time_offset(time_offset_s: float) -> None:
    """Refuse a time offset (``--time-offset``, s) that is not a finite number of seconds."""
    if not np.isfinite(time_offset_s):
        raise ParameterError(f"time_offset_s (--time-offset) is {time_offset_s!r}; expected a finite number of seconds")


def unique_increasing(time: ArrayLike, name: str) -> tuple[NDArray[np.intp], int]:
    """Indices that sort ``time (N,)`` s and keep the first of each run of equal stamps.

    Returns the indices and the number of duplicate stamps dropped. Non-finite stamps are an error.
    """
    t = np.asarray(time, dtype=np.float64)
    if t.ndim != 1:
        raise ValidationError(f"{name}: time stamps have shape {t.shape}, expected (N,)")
    if not np.isfinite(t).all():
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise ValidationError(f"{name}: time stamp {i} is {float(t[i])!r}, not a finite number of seconds")
    order = np.argsort(t, kind="stable")
    keep = np.ones(order.size, dtype=bool)
    keep[1:] = np.diff(t[order]) > 0
    return order[keep], int((~keep).sum())


def finish(recording: Recording, reports: Sequence[ImportReport]) -> Recording:
    """Validate ``recording`` and append the reports to ``meta["imports"]``; returns the new recording.

    Raises :class:`~handeye_opt.errors.ValidationError` (prefixed with the import's source) if the
    assembled recording is inconsistent.
    """
    meta = dict(recording.meta)
    meta["imports"] = [*meta.get("imports", []), *(r.as_meta() for r in reports)]
    out = dataclasses.replace(recording, meta=meta)
    try:
        out.validate()
    except ValidationError as exc:
        sources = ", ".join(r.source for r in reports)
        raise ValidationError(f"{sources}: the imported recording is invalid: {exc}") from None
    for report in reports:
        logger.info(report.line())
    return out
