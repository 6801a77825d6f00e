"""The exceptions a user can cause; the CLI prints them as one line and exits with status 2."""

from __future__ import annotations


class HandEyeError(Exception):
    """Base class of every error handeye-opt raises on bad input or bad use."""


class ValidationError(HandEyeError, ValueError):
    """An array or a recording field is malformed (shape, units, NaN, non-orthonormal, order)."""


class RecordingFormatError(HandEyeError):
    """A file is not a handeye-opt file, is truncated, or has an unknown schema version."""


class MissingStreamError(HandEyeError):
    """A method needs a stream (keypoints, T_base_ecm, target, images, truth) that the recording lacks."""


class UnknownMethodError(HandEyeError, KeyError):
    """No method of that name is registered."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class ParameterError(HandEyeError, ValueError):
    """A method parameter has an unknown name or an invalid value."""


class DegenerateMotionError(HandEyeError):
    """The data do not excite the unknown enough to determine it (e.g. one rotation axis only)."""


class SolverError(HandEyeError):
    """A solver failed on data that passed validation (it says why and what to try)."""


class OutputError(HandEyeError, OSError):
    """An output path cannot be written (a folder, under a file, no permission, disk full)."""


def with_article(noun: str) -> str:
    """``noun`` after its indefinite article, for messages: "an estimate", "a recording"."""
    return f"{'an' if noun[:1].lower() in 'aeiou' else 'a'} {noun}"
