"""JIGSAWS kinematics (76-column text at 30 Hz) as PSM poses, with the rotation layout resolved from velocities.

Each line holds 4 x 19 numbers: master-left, master-right, slave-left, slave-right, each ``xyz`` (3, m),
rotation (9), linear velocity (3, m/s), angular velocity (3, rad/s), gripper angle (1, rad). Whether
the 9 rotation numbers are the matrix's rows or its columns is not documented reliably, and loaders
differ. :func:`resolve_rotation_layout` picks the layout whose finite-difference angular velocity
(spatial ``log(R_{k+1} R_k^T) / dt`` or body ``log(R_k^T R_{k+1}) / dt``, whichever fits) matches
the recorded one; or the caller chooses it. The slave poses are taken as ``T_ecm_psm``, i.e. the
frame JIGSAWS expresses them in is treated as the ECM frame (an assumption, not checked here
against the dataset's own documentation).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ..camera import Camera
from ..errors import ParameterError, RecordingFormatError, ValidationError
from ..geometry import make_transform, project_to_so3, so3_log
from ..recording import Recording
from ._text import numeric_rows
from .summary import ImportReport, finish
from .video import Video, fit_camera

logger = logging.getLogger(__name__)

JIGSAWS_COLUMNS = 76
JIGSAWS_RATE_HZ = 30.0
FRAME_RATE_TOL = 0.02
"""A video whose frame rate differs from the kinematics' by more than this fraction is not theirs (29.97 is)."""
ARM_COLUMNS = 19
ARMS = {"master_left": 0, "master_right": 1, "slave_left": 2, "slave_right": 3}
LAYOUTS = ("row", "column")
ORTHONORMAL_TOL = 0.02
"""Largest ``|R^T R - I|`` entry accepted before projecting the text's rounded matrices onto SO(3)."""
AMBIGUITY_RATIO = 1.5
"""The winning layout's velocity residual must be this many times smaller than the other's."""

Layout = Literal["auto", "row", "column"]


@dataclass(frozen=True, eq=False)
class JigsawsArm:
    """One manipulator: ``T (N, 4, 4)``, velocities ``(N, 3)`` (m/s, rad/s) and gripper angle ``(N,)`` rad."""

    T: NDArray[np.float64]
    linear_velocity: NDArray[np.float64]
    angular_velocity: NDArray[np.float64]
    gripper: NDArray[np.float64]
    raw_rotation: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class JigsawsKinematics:
    arms: dict[str, JigsawsArm]
    time: NDArray[np.float64]
    layout: str
    residuals: dict[str, float]
    source: str


def _field_name(offset: int) -> str:
    """What column ``offset`` (0..18) of an arm's block holds."""
    fields = [(3, "position"), (12, "rotation"), (15, "linear velocity"), (18, "angular velocity"), (19, "gripper")]
    return next(name for end, name in fields if offset < end)


def _check_finite(block: NDArray, lines: NDArray, arm: str, first_column: int, path: str | os.PathLike) -> None:
    """Refuse a NaN or infinity in an arm's block ``(N, 19)``, naming its line and 1-based column."""
    bad = np.argwhere(~np.isfinite(block))
    if bad.size:
        i, c = (int(v) for v in bad[0])
        raise RecordingFormatError(
            f"{path}, line {lines[i]}: non-finite value {float(block[i, c])!r} in column {first_column + c + 1} "
            f"({arm} {_field_name(c)})"
        )


def _rotations(raw: NDArray, layout: str) -> NDArray[np.float64]:
    R = raw.reshape(-1, 3, 3)
    return R if layout == "row" else np.swapaxes(R, 1, 2)


def velocity_residual(raw_rotation: NDArray, angular_velocity: NDArray, layout: str, dt: float) -> float:
    """Median ``|omega_fd - omega_recorded|`` rad/s for ``layout`` (the better of spatial and body)."""
    R = project_to_so3(_rotations(raw_rotation, layout))
    spatial = so3_log(np.einsum("nij,nkj->nik", R[1:], R[:-1])) / dt  # log(R_{k+1} R_k^T)
    body = so3_log(np.einsum("nji,njk->nik", R[:-1], R[1:])) / dt  # log(R_k^T R_{k+1})
    recorded = 0.5 * (angular_velocity[1:] + angular_velocity[:-1])
    return float(min(np.median(np.linalg.norm(w - recorded, axis=1)) for w in (spatial, body)))


def resolve_rotation_layout(arms: dict[str, tuple[NDArray, NDArray]], dt: float, source: str) -> tuple[str, dict]:
    """The layout (``"row"`` or ``"column"``) whose finite-difference angular velocity fits the recording.

    ``arms`` maps an arm to ``(raw_rotation (N, 9), angular_velocity (N, 3))``. The residuals are summed
    over arms; if the better layout is not :data:`AMBIGUITY_RATIO` times better (the tools barely
    rotate, or the velocity columns are zero), a :class:`ValidationError` asks for an explicit choice.
    """
    residuals = {layout: sum(velocity_residual(raw, w, layout, dt) for raw, w in arms.values()) for layout in LAYOUTS}
    best, other = sorted(LAYOUTS, key=lambda k: residuals[k])
    if not residuals[other] >= AMBIGUITY_RATIO * residuals[best]:
        raise ValidationError(
            f"{source}: the rotation layout is ambiguous (angular-velocity residual {residuals['row']:.3g} rad/s "
            f"row-major, {residuals['column']:.3g} rad/s column-major); choose it explicitly "
            "(rotation_layout='row' or 'column', --rotation-layout)"
        )
    return best, residuals


def read_jigsaws_kinematics(
    path: str | os.PathLike,
    *,
    rotation_layout: Layout = "auto",
    arms: tuple[str, ...] = ("slave_left", "slave_right"),
    rate_hz: float = JIGSAWS_RATE_HZ,
) -> JigsawsKinematics:
    """Read a JIGSAWS kinematics file; returns the chosen arms' poses with the rotation layout resolved."""
    if rotation_layout not in ("auto", *LAYOUTS):
        raise ParameterError(f"rotation layout {rotation_layout!r} is not one of auto, row, column")
    unknown = [a for a in arms if a not in ARMS]
    if unknown:
        raise ParameterError(f"JIGSAWS arm {unknown[0]!r} is not one of {', '.join(ARMS)}")
    rows, lines = numeric_rows(path, "JIGSAWS kinematics (76 columns)", JIGSAWS_COLUMNS)
    if rows.shape[0] < 3:
        raise RecordingFormatError(f"{path}: {rows.shape[0]} lines; JIGSAWS kinematics need at least 3")
    blocks = {}
    for arm in arms:
        c = ARMS[arm] * ARM_COLUMNS
        block = rows[:, c : c + ARM_COLUMNS]
        _check_finite(block, lines, arm, c, path)
        raw = block[:, 3:12]
        gram = np.einsum("nji,njk->nik", raw.reshape(-1, 3, 3), raw.reshape(-1, 3, 3)) - np.eye(3)
        worst = np.abs(gram).max(axis=(1, 2))
        if (worst > ORTHONORMAL_TOL).any():
            i = int(np.argmax(worst))
            raise RecordingFormatError(
                f"{path}, line {lines[i]}: {arm} rotation is not orthonormal (|R^T R - I| = {worst[i]:.3g}); "
                "the columns are shifted or this is not a JIGSAWS kinematics file"
            )
        blocks[arm] = block
    dt = 1.0 / rate_hz
    residuals: dict[str, float] = {}
    layout = rotation_layout
    if layout == "auto":
        layout, residuals = resolve_rotation_layout(
            {a: (b[:, 3:12], b[:, 15:18]) for a, b in blocks.items()}, dt, str(path)
        )
        logger.info("%s: rotation layout %s-major (residuals %s)", path, layout, residuals)
    out = {}
    for arm, block in blocks.items():
        R = project_to_so3(_rotations(block[:, 3:12], layout))
        out[arm] = JigsawsArm(
            make_transform(R, block[:, 0:3]), block[:, 12:15], block[:, 15:18], block[:, 18], block[:, 3:12]
        )
    return JigsawsKinematics(out, np.arange(rows.shape[0]) * dt, layout, residuals, str(path))


def jigsaws_recording(
    kinematics: JigsawsKinematics,
    camera: Camera,
    *,
    video: Video | None = None,
    arm_names: Mapping[str, str] | None = None,
    truncate: bool = False,
    name: str = "",
) -> tuple[Recording, ImportReport]:
    """A recording of the slave arms as ``T_ecm_psm`` (default ``slave_left`` -> ``psm1``, ``slave_right`` -> ``psm2``).

    With ``video``, kinematics line i is video frame i; JIGSAWS videos and kinematics often differ by a
    few frames, which needs ``truncate`` (the common frames are kept and the rest counted).
    """
    names = dict(arm_names or {"slave_left": "psm1", "slave_right": "psm2"})
    report = ImportReport("jigsaws", kinematics.source, frames_read=kinematics.time.size)
    fitted = (
        "chosen"
        if not kinematics.residuals
        else (
            f"by angular velocity: residual {kinematics.residuals['row']:.3g} rad/s row-major, "
            f"{kinematics.residuals['column']:.3g} column-major"
        )
    )
    report.note(f"rotation layout {kinematics.layout}-major ({fitted})")
    n = kinematics.time.size
    if video is not None:
        if not video.every_frame:
            raise ValidationError(
                f"{video.source}: decoded from frame {int(video.indices[0])} or with frames skipped, but kinematics "
                "line i is video frame i; decode the whole video (start 0, step 1)"
            )
        if abs(video.fps / JIGSAWS_RATE_HZ - 1.0) > FRAME_RATE_TOL:
            raise ValidationError(
                f"{video.source}: {video.fps:.4g} fps, but JIGSAWS kinematics are {JIGSAWS_RATE_HZ:g} Hz and line i "
                f"is video frame i; use the video recorded with these kinematics ({JIGSAWS_RATE_HZ:g} fps)"
            )
        m = video.frames.shape[0]
        if m != n and not truncate:
            raise ValidationError(
                f"{kinematics.source}: {n} kinematics lines but video {video.source} has {m} frames; "
                "pass truncate (--truncate) to keep the frames both have"
            )
        report.drop("kinematics lines beyond the video", max(0, n - m))
        report.drop("video frames beyond the kinematics", max(0, m - n))
        n = min(n, m)
    T_ecm_psm = {names.get(arm, arm): a.T[:n] for arm, a in kinematics.arms.items() if arm.startswith("slave")}
    rec = Recording(
        time=kinematics.time[:n],
        camera=camera if video is None else fit_camera(camera, video, video.source),
        T_ecm_psm=T_ecm_psm,
        images=None if video is None else video.frames[:n],
        name=name or Path(kinematics.source).stem,
        meta={"source": kinematics.source, "rotation_layout": kinematics.layout},
    )
    report.frames_kept = n
    return finish(rec, [report]), report
