"""Readers for the exported files, so exports can be checked by reading them back and reused as inputs."""

from __future__ import annotations

import json
import os

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from ..errors import RecordingFormatError, ValidationError
from ..filestorage import open_text
from ..geometry import check_transforms, project_to_so3
from ..importers._text import read_text
from ..importers.poses import TEXT_ROTATION_TOL, transforms_from_xyz_quat
from ..recording import PLAUSIBLE_REACH_M, check_metres
from .formats import CSV_COLUMNS, CSV_COVARIANCE_COLUMNS, csv_shift_columns

FULL_PRECISION_TOL = 1e-12
"""``|R^T R - I|`` of a rotation written at full precision (``repr``); beyond it a file's rotation is projected."""


def _rigid(T: NDArray, path: str | os.PathLike, what: str) -> NDArray[np.float64]:
    """A text file's transform ``(4, 4)``; a rotation rounded to a few printed decimals is re-orthonormalised
    (one written at full precision reads back unchanged)."""
    try:
        T = check_transforms(T, f"{path}: {what}", tol=TEXT_ROTATION_TOL, single=True).copy()
    except ValidationError as exc:
        raise RecordingFormatError(str(exc)) from None
    if np.abs(T[:3, :3].T @ T[:3, :3] - np.eye(3)).max() > FULL_PRECISION_TOL:
        T[:3, :3] = project_to_so3(T[:3, :3])
    return T


def read_dvrk_json(path: str | os.PathLike) -> tuple[NDArray[np.float64], str]:
    """The ``transform`` (4, 4) and ``reference-frame`` of a dVRK ``{"base-frame": {...}}`` JSON, as stored.

    Accepts the whole object or the ``"base-frame": {...}`` fragment the dVRK registration script prints.
    """
    text = read_text(path, "dVRK registration JSON").strip()
    if text.startswith('"base-frame"'):
        text = "{" + text + "}"
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise RecordingFormatError(f"{path}, line {exc.lineno}: not valid JSON ({exc.msg})") from None
    except RecursionError:
        raise RecordingFormatError(f"{path}: JSON nested too deeply to be a dVRK registration file") from None
    frame = doc.get("base-frame") if isinstance(doc, dict) else None
    if not isinstance(frame, dict) or "transform" not in frame:
        raise RecordingFormatError(f'{path}: expected {{"base-frame": {{"reference-frame": ..., "transform": 4x4}}}}')
    rows = frame["transform"]
    if not (isinstance(rows, list) and all(isinstance(row, list) and all(map(_is_number, row)) for row in rows)):
        raise RecordingFormatError(f"{path}: base-frame/transform is not a 4x4 matrix of numbers (4 lists of 4)")
    try:
        T = np.asarray(rows, dtype=np.float64)
    except ValueError:  # rows of different lengths
        raise RecordingFormatError(
            f"{path}: base-frame/transform is not a 4x4 matrix (rows of different lengths)"
        ) from None
    if T.shape != (4, 4):
        raise RecordingFormatError(f"{path}: base-frame/transform has shape {T.shape}, expected (4, 4)")
    reference = frame.get("reference-frame", "")
    if not isinstance(reference, str):
        raise RecordingFormatError(f"{path}: base-frame/reference-frame is {reference!r}, expected a frame name")
    return _rigid(T, path, "base-frame/transform"), reference


def read_psm_base(path: str | os.PathLike) -> NDArray[np.float64]:
    """A PSM's base-frame ``T_ecm_base`` (4, 4) m, its RCM in the ECM tip frame, from a dVRK JSON
    (:func:`read_dvrk_json`); a file whose ``reference-frame`` is the camera (a registration's output) or
    whose translation is in millimetres is an error."""
    T, reference = read_dvrk_json(path)
    if "camera" in reference.lower():
        raise ValidationError(
            f"{path}: base-frame/reference-frame is {reference!r}: this base-frame is in the camera (a "
            "registration's output), not in the ECM tip frame; pass the PSM's base-frame file from before the "
            "camera registration (reference-frame ECM)"
        )
    check_metres(T[None, :3, 3], f"{path}: base-frame/transform", PLAUSIBLE_REACH_M["T_ecm_psm"])
    return T


def _is_number(value: object) -> bool:
    """A JSON or YAML number (not a boolean, which Python counts as one, nor a string of digits)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def read_ros_static_yaml(path: str | os.PathLike) -> tuple[NDArray[np.float64], str, str]:
    """``T_parent_child`` (4, 4), parent and child frame ids from a TransformStamped YAML."""
    text = read_text(path, "ROS TransformStamped YAML")
    expected = (
        "expected header/frame_id, child_frame_id, transform/translation/{x,y,z} and transform/rotation/{x,y,z,w}"
    )
    try:
        doc = yaml.safe_load(text)
        tr, rot = doc["transform"]["translation"], doc["transform"]["rotation"]
        values = {f"translation/{k}": tr[k] for k in "xyz"} | {f"rotation/{k}": rot[k] for k in "xyzw"}
        parent, child = doc["header"]["frame_id"], doc["child_frame_id"]
    except yaml.YAMLError as exc:
        raise RecordingFormatError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    except (KeyError, TypeError) as exc:
        raise RecordingFormatError(f"{path}: {expected} (missing: {exc})") from None
    for field, value in values.items():
        if not (_is_number(value) and np.isfinite(value)):
            raise RecordingFormatError(f"{path}: transform/{field} is {value!r}, expected a finite number")
    for field, frame in (("header/frame_id", parent), ("child_frame_id", child)):
        if not (isinstance(frame, str) and frame.strip()):
            raise RecordingFormatError(f"{path}: {field} is {frame!r}, expected a frame name")
    xyz = [float(values[f"translation/{k}"]) for k in "xyz"]
    q = [float(values[f"rotation/{k}"]) for k in "xyzw"]
    try:
        T = transforms_from_xyz_quat([xyz], [q], name=str(path))[0]
    except ValidationError as exc:
        raise RecordingFormatError(str(exc)) from None
    return T, parent, child


def read_opencv_yaml(path: str | os.PathLike, name: str = "T_cam_ecm") -> NDArray[np.float64]:
    """The 4x4 matrix ``name`` from an OpenCV FileStorage file, as stored (an export's ``camera_convention``
    says which camera frame it is in)."""
    fs = open_text(read_text(path, "OpenCV FileStorage YAML"), path, "OpenCV FileStorage file")
    try:
        node = fs.getNode(name)
        T = None if node.empty() else node.mat()
    except (cv2.error, SystemError):  # a node that is not a matrix
        T = None
    finally:
        fs.release()
    if T is None or T.shape != (4, 4):
        raise RecordingFormatError(f"{path}: no 4x4 matrix {name!r}")
    return _rigid(np.asarray(T, dtype=np.float64), path, name)


# what read_csv returns: frames, time, T_cam_ecm, the covariance diagonal (and the arms' shifts)
_PoseCsv = tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]
_PoseCsvShifts = tuple[
    NDArray[np.intp], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None,
    dict[str, NDArray[np.float64]] | None,
]  # fmt: skip


def read_csv(path: str | os.PathLike, *, with_psm_correction: bool = False) -> _PoseCsv | _PoseCsvShifts:
    """Read a :func:`~handeye_opt.exporters.formats.write_csv` file.

    Returns frames ``(N,)``, time ``(N,)`` s (NaN where empty), ``T (N, 4, 4)`` and the covariance
    diagonal ``(N, 6)`` (or None); with ``with_psm_correction`` also the arms' shifts ``{psm: (N, 3)}`` m
    (or None when the file has none).
    """
    lines = [(n, line) for n, line in enumerate(read_text(path, "pose CSV").splitlines(), 1) if line.strip()]
    lines = [(n, line) for n, line in lines if not line.startswith("#")]
    if not lines:
        raise RecordingFormatError(f"{path}: empty CSV")
    header = tuple(lines[0][1].strip().split(","))
    with_covariance, psms = _header_layout(header, path, lines[0][0])
    if len(lines) == 1:
        raise RecordingFormatError(f"{path}: no data rows after the header (line {lines[0][0]})")
    frames, times, values = [], [], []
    for n, line in lines[1:]:
        tokens = line.strip().split(",")
        if len(tokens) != len(header):
            raise RecordingFormatError(f"{path}, line {n}: {len(tokens)} columns, expected {len(header)}")
        try:
            frames.append(int(tokens[0]))
            times.append(float(tokens[1]) if tokens[1] else np.nan)
            values.append([float(t) for t in tokens[2:]])
        except ValueError:
            raise RecordingFormatError(f"{path}, line {n}: a value is not a number") from None
    v = np.asarray(values).reshape(len(values), -1)
    line_of = [n for n, _ in lines[1:]]
    _check_rows(path, line_of, np.asarray(frames), np.asarray(times), v[:, 0:3])
    try:
        T = transforms_from_xyz_quat(v[:, 0:3], v[:, 3:7], name=str(path))
    except ValidationError as exc:
        raise RecordingFormatError(str(exc)) from None
    var = v[:, 7:13] if with_covariance else None
    out = np.asarray(frames, dtype=np.intp), np.asarray(times), T, var
    if not with_psm_correction:
        return out
    first = 13 if with_covariance else 7  # the first shift column among the values (frame and time left out)
    shifts = {psm: v[:, first + 3 * i : first + 3 * i + 3] for i, psm in enumerate(psms)}
    return *out, shifts or None


def _check_rows(
    path: str | os.PathLike, lines: list[int], frames: NDArray, times: NDArray, xyz: NDArray[np.float64]
) -> None:
    """A pose CSV's rows: frame numbers ``(N,)`` non-negative and increasing, times ``(N,)`` s increasing
    where given, translations ``(N, 3)`` finite; else an error naming the first bad line."""
    checks = (
        (frames < 0, "frame number is negative"),
        (np.r_[False, np.diff(frames) <= 0], "frame number does not follow the previous row's"),
        (~np.isfinite(xyz).all(axis=1), "translation is not finite"),
    )
    given = np.flatnonzero(np.isfinite(times))
    steps_back = np.zeros(len(times), dtype=bool)
    steps_back[given[1:][np.diff(times[given]) <= 0]] = True
    for bad, problem in (*checks, (steps_back, "time does not follow the previous stamped row's")):
        if bad.any():
            raise RecordingFormatError(f"{path}, line {lines[int(np.flatnonzero(bad)[0])]}: {problem}")


def _header_layout(header: tuple[str, ...], path: str | os.PathLike, line: int) -> tuple[bool, list[str]]:
    """A pose CSV header's layout: whether the covariance diagonal follows the pose, and the arms whose
    shift columns come after it."""
    both = CSV_COLUMNS + CSV_COVARIANCE_COLUMNS
    with_covariance = header[: len(both)] == both
    fixed = both if with_covariance else CSV_COLUMNS
    rest = header[len(fixed) :]
    psms = [name[: -len("_bx")] for name in rest[::3]]
    if header[: len(fixed)] != fixed or rest != tuple(c for psm in psms for c in csv_shift_columns(psm)):
        raise RecordingFormatError(
            f"{path}, line {line}: header {','.join(header)!r} is not {','.join(CSV_COLUMNS)} (then, optional, "
            f"the covariance diagonal {','.join(CSV_COVARIANCE_COLUMNS)} and each arm's shift PSM_bx,PSM_by,PSM_bz)"
        )
    return with_covariance, psms
