"""Pose streams from files (ethz-asl CSV, moveit_calibration JSON, Tabb ``robot_cali.txt``) and their time alignment.

Conventions: a :class:`PoseStream` holds ``T_parent_child (N, 4, 4)`` (maps child to parent), metres,
with optional time stamps in seconds. Quaternions exist only at the file boundary, ``qx, qy, qz, qw``.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation, Slerp

from ..atomic import atomic_write
from ..camera import Camera
from ..errors import ParameterError, RecordingFormatError, ValidationError
from ..geometry import check_transforms, interpolate_poses, inverse, make_transform, project_to_so3
from ..recording import Recording, Target
from ._text import is_number, numeric_rows, read_text
from .summary import ImportReport, check_time_offset, finish, unique_increasing

logger = logging.getLogger(__name__)

QUATERNION_NORM_TOL = 1e-3
"""A file's quaternion may differ from unit norm by this much (rounding in text); it is then normalised."""

TEXT_ROTATION_TOL = 1e-4
"""``|R^T R - I|`` allowed in a text file's rotation matrices (6 printed decimals give ~3e-6); such
matrices are projected onto SO(3) after the check."""

LONGEST_POSE_STEP_S = 60.0
"""A stamped pose stream's median step beyond this (s) is no tracker's: its stamps are not in seconds."""
MANY_POSES = 100
MANY_POSES_STEP_S = 10.0
"""More than :data:`MANY_POSES` poses with a median step beyond :data:`MANY_POSES_STEP_S` (s) are over 17
minutes of views at rest: a stream stamped in milliseconds from 0 (a 30 Hz tracker then steps 33 "s")."""
LATEST_STAMP_S = 1e11
"""A stamp beyond this (s; the year 5138 since 1970) is an epoch stamp in ms, us or ns."""
WEAKEST_SYNC_CORRELATION = 0.5
"""An estimated time offset whose angular-speed correlation is below this aligns nothing (real data: 0.98)."""


@dataclass(frozen=True, eq=False)
class PoseStream:
    """Transforms ``T (N, 4, 4)`` = ``T_parent_child`` with stamps ``time (N,)`` s (``None`` if unstamped)."""

    T: NDArray[np.float64]
    time: NDArray[np.float64] | None
    parent: str
    child: str
    report: ImportReport = field(default_factory=lambda: ImportReport("poses", ""))

    def __len__(self) -> int:
        return int(self.T.shape[0])


# --------------------------------------------------------------------------- quaternions at the boundary


def bad_quaternions(quat_xyzw: ArrayLike) -> NDArray[np.bool_]:
    """Which quaternions ``(N, 4)`` are not finite or differ from unit norm by more than the tolerance."""
    norm = np.linalg.norm(np.asarray(quat_xyzw, dtype=np.float64).reshape(-1, 4), axis=1)
    return ~np.isfinite(norm) | (np.abs(norm - 1.0) > QUATERNION_NORM_TOL)


def transforms_from_xyz_quat(
    xyz: ArrayLike, quat_xyzw: ArrayLike, *, name: str = "poses", from_columns: bool = True
) -> NDArray[np.float64]:
    """Transforms ``(N, 4, 4)`` from translations ``(N, 3)`` m and quaternions ``(N, 4)`` ``qx, qy, qz, qw``.

    Quaternions within :data:`QUATERNION_NORM_TOL` of unit norm are normalised; others are an error,
    which for quaternions read from a file's columns (``from_columns``) suggests checking their order.
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(quat_xyzw, dtype=np.float64).reshape(-1, 4)
    norm = np.linalg.norm(q, axis=1)
    bad = bad_quaternions(q)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        hint = "; check the column order (w last) and units" if from_columns else ""
        raise ValidationError(f"{name}: quaternion {i} has norm {norm[i]:.6g}, expected 1 (qx, qy, qz, qw){hint}")
    return make_transform(Rotation.from_quat(q / norm[:, None]).as_matrix(), xyz)


def xyz_quat_from_transforms(T: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Translations ``(N, 3)`` and unit quaternions ``(N, 4)`` ``qx, qy, qz, qw`` with ``qw >= 0``."""
    T = check_transforms(np.asarray(T, dtype=np.float64).reshape(-1, 4, 4), "transforms")
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat(canonical=True)
    return T[:, :3, 3].copy(), q


# --------------------------------------------------------------------------- readers


ETHZ_COLUMNS = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")
_TIME_NAMES = ("t", "time", "stamp", "timestamp")


def _ethz_header(text: str, path: str | os.PathLike) -> tuple[int, list[int]]:
    """An optional header line naming the columns: (its line number or 0, each of ``ETHZ_COLUMNS``' column)."""
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip().lstrip("#").strip()
        if not line:
            continue
        names = [token.strip().lower() for token in line.split(",")]
        if all(is_number(name) for name in names):
            return 0, list(range(len(ETHZ_COLUMNS)))
        names = ["t" if name in _TIME_NAMES else name for name in names]
        if sorted(names) != sorted(ETHZ_COLUMNS):
            if raw.strip().startswith("#"):
                continue  # a comment
            separator = _other_separator(line)
            if separator:
                raise RecordingFormatError(
                    f"{path}, line {number}: columns separated by {separator}; an ethz-asl CSV separates them by "
                    "commas: t, x, y, z, qx, qy, qz, qw"
                )
            raise RecordingFormatError(
                f"{path}, line {number}: header {line!r}: expected the columns t (or time, stamp), x, y, z, qx, qy, "
                "qz, qw in any order"
            )
        return number, [names.index(column) for column in ETHZ_COLUMNS]
    return 0, list(range(len(ETHZ_COLUMNS)))


def _other_separator(line: str) -> str | None:
    """``"semicolons"``, ``"tabs"`` or ``"spaces"`` if ``line`` is eight numbers separated by them, else None."""
    for name, sep in (("semicolons", ";"), ("tabs", "\t"), ("spaces", None)):
        tokens = [token for token in line.split(sep) if token.strip()]
        if len(tokens) == len(ETHZ_COLUMNS) and all(is_number(token) for token in tokens):
            return name
    return None


def load_ethz_csv(path: str | os.PathLike, *, parent: str = "parent", child: str = "child") -> PoseStream:
    """Read an ethz-asl hand_eye_calibration CSV: one ``t, x, y, z, qx, qy, qz, qw`` per line.

    Time in seconds, translation in metres, unit quaternion (w last). A header line naming the
    columns (``t,x,y,z,qw,qx,qy,qz``) maps them by name, e.g. for a file with w first. Stamps are
    sorted and duplicate stamps dropped (the first kept); the report counts them. Malformed lines
    raise :class:`RecordingFormatError` naming the line; stamps in ms, us or ns a
    :class:`ValidationError`.
    """
    text = read_text(path, "ethz-asl pose CSV")
    header_line, order = _ethz_header(text, path)
    rows, lines = numeric_rows(
        path, "ethz-asl pose CSV (t, x, y, z, qx, qy, qz, qw)", 8, sep=",", skip=header_line, text=text
    )
    rows = rows[:, order]
    report = ImportReport("poses", str(path), frames_read=rows.shape[0])
    if header_line:
        report.note(f"columns by the header on line {header_line}")
    bad = bad_quaternions(rows[:, 4:8])
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise RecordingFormatError(
            f"{path}, line {lines[i]}: quaternion has norm {np.linalg.norm(rows[i, 4:8]):.6g}, expected 1 "
            "(columns t, x, y, z, qx, qy, qz, qw)"
        )
    T = transforms_from_xyz_quat(rows[:, 1:4], rows[:, 4:8], name=str(path))
    keep, duplicates = unique_increasing(rows[:, 0], str(path))
    if (np.diff(rows[:, 0]) < 0).any():
        report.note("stamps were out of order and have been sorted")
    report.drop("duplicate stamps", duplicates)
    report.frames_kept = int(keep.size)
    if keep.size < 0.5 * rows.shape[0]:
        raise ValidationError(
            f"{path}: {rows.shape[0] - keep.size} of {rows.shape[0]} lines repeat an earlier stamp; the time column "
            "has too few digits: write the stamps in seconds at full precision"
        )
    step_s = float(np.median(np.diff(rows[keep, 0]))) if keep.size > 1 else 0.0
    latest_s = float(np.abs(rows[keep, 0]).max())
    many_slow = keep.size > MANY_POSES and step_s > MANY_POSES_STEP_S
    if step_s > LONGEST_POSE_STEP_S or latest_s > LATEST_STAMP_S or many_slow:
        raise ValidationError(
            f"{path}: {keep.size} stamps up to {latest_s:.6g} s, median step {step_s:.4g} s: the stamps look like "
            "milliseconds, microseconds or nanoseconds (seconds since 1970 are below 1e10): convert them to seconds"
        )
    return PoseStream(T[keep], rows[keep, 0], parent, child, report)


def save_ethz_csv(stream: PoseStream, path: str | os.PathLike) -> Path:
    """Write a stamped stream as ethz-asl CSV (``repr`` precision, so it reads back bit-exactly)."""
    if stream.time is None:
        raise ValidationError("an ethz-asl CSV needs time stamps; this stream has none")
    xyz, q = xyz_quat_from_transforms(stream.T)
    with atomic_write(path, suffix=".csv") as tmp:
        with open(tmp, "w") as fh:
            for t, p, r in zip(stream.time, xyz, q, strict=True):
                fh.write(", ".join(repr(float(v)) for v in (t, *p, *r)) + "\n")
    return Path(path)


def load_moveit_samples(path: str | os.PathLike) -> tuple[PoseStream, PoseStream]:
    """Read moveit_calibration ``pose_samples.json``: ``[[effector_wrt_world, object_wrt_sensor], ...]``.

    Each entry is two row-major 4x4 matrices in metres. Returns ``T_base_hand`` (effector in world)
    and ``T_cam_target`` (object in sensor), unstamped, one per sample.
    """
    text = read_text(path, "moveit_calibration pose samples JSON")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RecordingFormatError(f"{path}, line {exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(doc, list) or not doc:
        raise RecordingFormatError(f"{path}: expected a JSON list of [effector_wrt_world, object_wrt_sensor] samples")
    hands, targets = [], []
    for i, sample in enumerate(doc):
        try:
            pair = np.asarray(sample, dtype=np.float64)
        except (TypeError, ValueError):
            raise RecordingFormatError(f"{path}: sample {i} is not two 4x4 matrices of numbers") from None
        if pair.shape != (2, 4, 4):
            raise RecordingFormatError(f"{path}: sample {i} has shape {pair.shape}, expected (2, 4, 4)")
        hands.append(pair[0])
        targets.append(pair[1])
    T_base_hand, T_cam_target = np.stack(hands), np.stack(targets)
    for name, T in (("effector_wrt_world", T_base_hand), ("object_wrt_sensor", T_cam_target)):
        try:
            check_transforms(T, f"{path}: {name}", tol=TEXT_ROTATION_TOL)
        except ValidationError as exc:
            raise RecordingFormatError(str(exc)) from None
        T[:, :3, :3] = project_to_so3(T[:, :3, :3])
    report = ImportReport("poses", str(path), frames_read=len(doc), frames_kept=len(doc))
    return (
        PoseStream(T_base_hand, None, "base", "hand", report),
        PoseStream(T_cam_target, None, "cam", "target", report),
    )


def load_tabb_robot_cali(path: str | os.PathLike) -> PoseStream:
    """Read Tabb's ``robot_cali.txt``: a pose count, then that many 4x4 base-to-hand matrices in mm.

    The file's ``B_i`` maps base coordinates to hand coordinates (OpenCV's ``base2gripper``), so the
    stream is ``T_hand_base`` with translations converted to metres. Invert it
    (:func:`handeye_opt.geometry.inverse`) for ``T_base_hand`` (OpenCV's ``gripper2base``).
    """
    text = read_text(path, "Tabb robot_cali.txt")
    content = [(n, line.split()) for n, line in enumerate(text.splitlines(), start=1) if line.strip()]
    if not content:
        raise RecordingFormatError(f"{path}: empty file (expected a pose count, then 4x4 matrices)")
    first_line, first = content[0]
    if len(first) != 1 or not first[0].isdigit() or int(first[0]) < 1:
        raise RecordingFormatError(f"{path}, line {first_line}: expected the pose count alone on the first line")
    matrix_rows = content[1:]
    bad = next(((n, toks) for n, toks in matrix_rows if len(toks) != 4), None)
    if bad is not None:
        raise RecordingFormatError(f"{path}, line {bad[0]}: {len(bad[1])} columns, expected 4 (a matrix row)")
    n = int(first[0])
    if len(matrix_rows) != 4 * n:
        last = matrix_rows[-1][0] if matrix_rows else first_line
        raise RecordingFormatError(
            f"{path}, line {last}: {len(matrix_rows)} matrix rows for {n} poses (expected {4 * n}); "
            "the file is truncated or the count is wrong"
        )
    try:
        values = np.array([[float(t) for t in toks] for _, toks in matrix_rows])
    except ValueError:
        raise RecordingFormatError(f"{path}: a matrix entry is not a number") from None
    T = values.reshape(n, 4, 4).copy()
    T[:, :3, 3] *= 1e-3  # mm -> m
    for i in range(n):
        try:
            check_transforms(T[i : i + 1], "pose", tol=TEXT_ROTATION_TOL)
        except ValidationError as exc:
            line = matrix_rows[4 * i][0]
            raise RecordingFormatError(f"{path}, line {line}: pose {i} is not a rigid transform ({exc})") from None
    T[:, :3, :3] = project_to_so3(T[:, :3, :3])
    report = ImportReport("poses", str(path), frames_read=n, frames_kept=n)
    report.note("base-to-hand in mm read as T_hand_base in m")
    return PoseStream(T, None, "hand", "base", report)


# --------------------------------------------------------------------------- time alignment


@dataclass(frozen=True)
class TimeOffset:
    """Result of :func:`estimate_time_offset`: ``t_reference = t_other + offset_s``.

    ``correlation`` is the normalised cross-correlation of the two angular-speed signals at the peak
    (1 = identical shape), ``grid_s`` the sample spacing the signals were compared on, ``overlap_s``
    the duration of valid samples both signals had at the peak.
    """

    offset_s: float
    correlation: float
    grid_s: float
    overlap_s: float


def angular_speed(
    stream: PoseStream, query: ArrayLike, *, window_s: float, max_gap_s: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Rotation speed ``(M,)`` rad/s of a stamped stream at times ``query (M,)`` s, and a validity mask.

    The speed at t is the central difference ``|log(R(t - h)^T R(t + h))| / 2h`` with ``h = window_s``
    of SLERP-interpolated orientations. It does not depend on the frame the rotation is expressed in,
    so a hand and a camera rigidly fixed to it (or a target seen by a fixed camera) share it; the
    window suppresses the frame-to-frame jitter of vision poses. Query times whose window leaves the
    stream, or falls in a gap between stamps longer than ``max_gap_s``, are invalid.
    """
    if stream.time is None:
        raise ValidationError(f"{stream.report.source or 'pose stream'}: time alignment needs time stamps")
    t = stream.time
    query = np.asarray(query, dtype=np.float64)
    slerp = Slerp(t, Rotation.from_matrix(stream.T[:, :3, :3]))
    before = slerp(np.clip(query - window_s, t[0], t[-1]))
    after = slerp(np.clip(query + window_s, t[0], t[-1]))
    speed = (before.inv() * after).magnitude() / (2.0 * window_s)
    valid = (query - window_s >= t[0]) & (query + window_s <= t[-1])
    gaps = np.flatnonzero(np.diff(t) > max_gap_s)
    for g in gaps:  # a window touching a gap sees interpolated, not measured, rotation
        valid &= ~((query + window_s > t[g]) & (query - window_s < t[g + 1]))
    return speed, valid


def _correlation(x: NDArray, vx: NDArray, y: NDArray, vy: NDArray) -> tuple[float, int]:
    valid = vx & vy
    count = int(valid.sum())
    if count < 10:
        return -np.inf, count
    a, b = x[valid] - x[valid].mean(), y[valid] - y[valid].mean()
    denom = np.sqrt((a @ a) * (b @ b))
    return (float(a @ b / denom) if denom > 0 else -np.inf), count


SPEED_WINDOW_S = 0.2
"""Half-width (s) of the central difference of the rotation speeds :func:`estimate_time_offset` compares."""


def _check_max_offset(max_offset_s: float, *times: NDArray[np.float64]) -> None:
    """``max_offset_s`` (--max-offset) a positive number of seconds no longer than the streams' span."""
    span_s = max(float(t[-1] - t[0]) for t in times)
    if not (math.isfinite(max_offset_s) and 0.0 < max_offset_s <= span_s):
        raise ParameterError(
            f"max_offset_s (--max-offset) is {max_offset_s!r}; expected seconds above 0 and at most the streams' "
            f"span ({span_s:.4g} s)"
        )


def estimate_time_offset(
    reference: PoseStream,
    other: PoseStream,
    *,
    max_offset_s: float = 1.0,
    window_s: float = SPEED_WINDOW_S,
    step_s: float | None = None,
    max_gap_s: float | None = None,
) -> TimeOffset:
    """Estimate the clock offset between two rigidly coupled pose streams from their rotation speeds.

    As in Furrer et al. (FSR 2017), the angular-speed norms of the two streams are compared (see
    :func:`angular_speed`; ``window_s`` is the half-width of its central difference). The reference's
    speed is sampled every ``step_s`` s (default: half the finer stream's median step); the other's is
    evaluated at the same instants moved by each candidate offset on that grid in
    ``[-max_offset_s, max_offset_s]``, and the offset with the largest normalised cross-correlation is
    refined to sub-sample precision by a bounded scalar search between its two grid neighbours.

    Returns :class:`TimeOffset` with ``t_reference = t_other + offset_s``.
    """
    for s in (reference, other):
        if s.time is None or len(s) < 3:
            raise ValidationError(f"{s.report.source or 'pose stream'}: time alignment needs >= 3 stamped poses")
    _check_max_offset(max_offset_s, reference.time, other.time)
    ref_step = float(np.median(np.diff(reference.time)))  # type: ignore[arg-type]
    other_step = float(np.median(np.diff(other.time)))  # type: ignore[arg-type]
    if _sparse(reference.time, window_s) or _sparse(other.time, window_s):
        # the speed between samples is then that of the interpolation: on synchronised 1 Hz streams it
        # found -0.068 s at correlation 0.999 and cost the hand-eye 0.35 mm
        raise ValidationError(
            f"{reference.report.source or 'the reference stream'} and {other.report.source or 'the other stream'}: "
            f"poses every {max(ref_step, other_step):.3g} s "
            f"(median) are too sparse to estimate a time offset from their rotation speeds (it needs poses at least "
            f"every {2.0 * window_s:g} s); give the offset (--time-offset; 0 for views taken at rest), or, if the "
            "stamps are milliseconds, convert them to seconds"
        )
    step = step_s if step_s is not None else 0.5 * min(ref_step, other_step)
    gap = max_gap_s if max_gap_s is not None else 5.0 * max(ref_step, other_step)
    t = reference.time
    grid = np.arange(t[0] + window_s, t[-1] - window_s, step)  # type: ignore[index]
    x, vx = angular_speed(reference, grid, window_s=window_s, max_gap_s=gap)
    # the other stream's speed on a grid four times finer, linearly interpolated at each shifted instant
    fine = np.arange(other.time[0] - step, other.time[-1] + step, step / 4.0)  # type: ignore[index]
    y_fine, v_fine = angular_speed(other, fine, window_s=window_s, max_gap_s=gap)

    def score(offset: float) -> tuple[float, int]:
        shifted = grid - offset
        y = np.interp(shifted, fine, y_fine)
        vy = np.interp(shifted, fine, v_fine.astype(float), left=0.0, right=0.0) > 1.0 - 1e-9
        return _correlation(x, vx, y, vy)

    candidates = step * np.arange(-int(np.ceil(max_offset_s / step)), int(np.ceil(max_offset_s / step)) + 1)
    scores = np.array([score(o)[0] for o in candidates])
    if not np.isfinite(scores).any():
        raise ValidationError(
            f"{reference.report.source} and {other.report.source}: the streams do not overlap within "
            f"+-{max_offset_s} s (or do not rotate); increase max_offset_s or check the stamps"
        )
    best = int(np.argmax(scores))
    if best in (0, candidates.size - 1):
        logger.warning("time offset %.4f s is at the edge of the search range; increase max_offset_s", candidates[best])
    lo = candidates[max(best - 1, 0)]
    hi = candidates[min(best + 1, candidates.size - 1)]
    refined = minimize_scalar(lambda o: -score(o)[0], bounds=(lo, hi), method="bounded", options={"xatol": 1e-5})
    offset = float(refined.x) if -refined.fun >= scores[best] else float(candidates[best])
    correlation, count = score(offset)
    return TimeOffset(offset, correlation, float(step), count * float(step))


def _sparse(time: NDArray[np.float64], window_s: float = SPEED_WINDOW_S) -> bool:
    """Whether stamps ``(N,)`` s are too far apart (median) for rotation speeds over ``window_s``."""
    return float(np.median(np.diff(time))) > 2.0 * window_s


def _same_stamps(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    """Whether two streams' stamps ``(N,)`` are the same instants (to 1 us): paired already, offset 0."""
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= 1e-6))


def synchronise(
    reference: PoseStream, other: PoseStream, offset_s: float, *, max_gap_s: float | None = None, note: str = ""
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], ImportReport]:
    """Pair each pose of ``other`` with ``reference`` interpolated at ``t_other + offset_s``.

    Samples outside the reference's span, or in a gap of it longer than ``max_gap_s`` (default five
    median steps), are dropped and counted; ``note`` replaces the report's note on the offset.
    Returns ``time (M,)`` s on the reference clock, ``T_reference (M, 4, 4)``, ``T_other (M, 4, 4)``
    and the report.
    """
    if reference.time is None or other.time is None:
        raise ValidationError("synchronise needs two stamped pose streams")
    t_ref = reference.time
    if max_gap_s is None:
        max_gap_s = 5.0 * float(np.median(np.diff(t_ref)))
    query = other.time + offset_s
    inside = (query >= t_ref[0]) & (query <= t_ref[-1])
    after = np.clip(np.searchsorted(t_ref, query), 1, t_ref.size - 1)
    in_gap = (t_ref[after] - t_ref[after - 1]) > max_gap_s
    keep = inside & ~in_gap
    if not keep.any():
        raise ValidationError(
            f"{reference.report.source} spans {t_ref[0]:.6g}..{t_ref[-1]:.6g} s but {other.report.source} shifted by "
            f"{offset_s:+.4g} s spans {query[0]:.6g}..{query[-1]:.6g} s: no sample pairs up; check the stamps' units "
            "and clocks, and the time offset"
        )
    report = ImportReport("poses", f"{reference.report.source} + {other.report.source}", frames_read=len(other))
    report.drop("samples outside the reference stream", int((~inside).sum()))
    report.drop("samples in a gap of the reference stream", int((inside & in_gap).sum()))
    report.frames_kept = int(keep.sum())
    report.note(note or f"time offset {offset_s:+.4f} s applied")
    T_ref = interpolate_poses(t_ref, reference.T, query[keep], name=reference.report.source or "reference")
    return query[keep], T_ref, other.T[keep], report


# --------------------------------------------------------------------------- into a recording

UNSTAMPED_STEP_S = 1.0
"""Frame spacing given to unstamped pose samples (moveit, Tabb): they are poses, not a time series."""
SETUPS = ("eye-in-hand", "eye-to-hand")
"""Where the camera is: on the hand (it plays the ECM) or fixed, looking at a target on the hand."""


def _carry_file_reports(report: ImportReport, file_reports: Sequence[ImportReport]) -> None:
    """Note in the synchronised ``report`` what each file's own report dropped or noted (its summary line
    would otherwise not say that the hand file had duplicate stamps, or was re-sorted)."""
    for file_report in file_reports:
        for reason, count in file_report.dropped.items():
            report.note(f"{file_report.source}: {count} {reason} dropped")
        for text in file_report.notes:
            report.note(f"{file_report.source}: {text}")


def pose_recording(
    hand: PoseStream,
    camera: Camera,
    *,
    target: PoseStream | None = None,
    time_offset_s: float | None = None,
    max_offset_s: float = 1.0,
    name: str = "",
    setup: str = "eye-in-hand",
) -> tuple[Recording, ImportReport]:
    """A recording for AX=XB solvers: ``T_base_ecm`` from the hand stream, ``T_cam_target`` from the target's.

    ``hand`` is ``T_base_hand``; ``target`` ``T_cam_target``. Eye-in-hand (the camera on the hand) the
    hand plays the ECM, and a solve gives ``T_cam_hand``. Eye-to-hand (a fixed camera, the target on the
    hand) the base plays it: ``T_base_ecm`` holds ``inv(T_base_hand)``, the base's pose in the hand
    (AX=XB's usual reduction of eye-to-hand to eye-in-hand), and a solve gives ``T_cam_base``. Stamped streams
    are synchronised on the target's (camera's) frames: the hand is interpolated at
    ``t_target + offset``, the offset given or estimated by :func:`estimate_time_offset` (reported).
    Unstamped streams must have equal lengths and are paired by index, frames
    :data:`UNSTAMPED_STEP_S` apart.
    """
    if hand.parent != "base" or hand.child != "hand":
        raise ValidationError(
            f"{hand.report.source}: expected T_base_hand, got T_{hand.parent}_{hand.child}; invert it"
        )
    if setup not in SETUPS:
        raise ParameterError(f"setup {setup!r}: one of {', '.join(SETUPS)}")

    def ecm_poses(T_base_hand: NDArray[np.float64], report: ImportReport) -> NDArray[np.float64]:
        if setup == "eye-in-hand":
            return T_base_hand
        report.note("eye-to-hand: T_base_ecm holds inv(T_base_hand), so a solve gives T_cam_base")
        return inverse(T_base_hand)  # the base's pose in the hand

    reports = [hand.report]
    if target is None:
        time = hand.time if hand.time is not None else UNSTAMPED_STEP_S * np.arange(len(hand))
        T_base_ecm = ecm_poses(hand.T, hand.report)
        meta = {"source": hand.report.source, "setup": setup}
        rec = Recording(time=time, camera=camera, T_base_ecm=T_base_ecm, name=name, meta=meta)
        return finish(rec, reports), hand.report
    if target.report is not hand.report:  # a moveit file's two streams share one report
        reports.append(target.report)
    if hand.time is None or target.time is None:
        if len(hand) != len(target):
            raise ValidationError(
                f"{hand.report.source}: {len(hand)} unstamped hand poses but {len(target)} target poses; "
                "unstamped samples are paired by index"
            )
        time = UNSTAMPED_STEP_S * np.arange(len(hand))
        T_base_hand, T_cam_target, report = hand.T, target.T, target.report
        report.note("unstamped samples paired by index")
    else:
        if time_offset_s is None and _same_stamps(hand.time, target.time) and _sparse(hand.time):
            # views taken at rest, stamped together: no speed to align by, nothing to align
            time_offset_s, note = 0.0, "time offset 0: both streams have the same stamps, too sparse to estimate one"
        elif time_offset_s is None:
            found = estimate_time_offset(hand, target, max_offset_s=max_offset_s)
            if found.correlation < WEAKEST_SYNC_CORRELATION:
                raise ValidationError(
                    f"{hand.report.source} and {target.report.source}: their rotation speeds do not match at any "
                    f"offset within +-{max_offset_s} s (best correlation {found.correlation:.2f} at "
                    f"{found.offset_s:+.3f} s); check both streams' stamps are seconds on related clocks and record "
                    "the same motion, or give the offset (--time-offset)"
                )
            time_offset_s = found.offset_s
            note = f"time offset {found.offset_s:+.4f} s estimated (angular-speed correlation {found.correlation:.3f})"
        else:
            check_time_offset(time_offset_s)
            note = f"time offset {time_offset_s:+.4f} s given"
        t_hand, T_base_hand, T_cam_target, report = synchronise(hand, target, time_offset_s, note=note)
        time = t_hand - time_offset_s
        _carry_file_reports(report, reports)
        reports = [*reports, report]
    rec = Recording(
        time=time,
        camera=camera,
        T_base_ecm=ecm_poses(T_base_hand, report),
        target=Target(T_cam_target, np.ones(len(time), dtype=bool)),
        name=name,
        meta={
            "source": f"{hand.report.source} + {target.report.source}",
            "time_offset_s": time_offset_s,
            "setup": setup,
        },
    )
    return finish(rec, reports), reports[-1]
