"""Writers for a hand-eye estimate: dVRK registration JSON, ROS static transform YAML, OpenCV YAML, per-frame CSV.

Every writer takes ``T_cam_ecm`` (OpenCV optical camera frame <- ECM tip frame, metres). The YAML and CSV
files state which transform and which camera convention they hold; the dVRK's JSON has no field for it,
and holds the ISI convention unless written with ``convention="opencv"``. The dVRK's camera frame is the
ISI one (x left, y up, z forward); ``T_isi_opencv = diag(-1, -1, 1, 1)`` converts (it is its own inverse).
"""

from __future__ import annotations

import json
import os
import shlex
from collections.abc import Mapping
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from ..atomic import atomic_write
from ..errors import ParameterError, ValidationError
from ..estimate import Estimate
from ..filestorage import write_yaml
from ..geometry import T_CAM_ISI, check_transforms, inverse, make_transform, project_to_so3, so3_exp, so3_log
from ..importers.poses import xyz_quat_from_transforms

FORMATS = ("dvrk-json", "ros-yaml", "opencv-yaml", "csv")
STATISTICS = ("last", "median", "mean")
CONVENTIONS = ("isi", "opencv")

Statistic = Literal["last", "median", "mean"]
Convention = Literal["isi", "opencv"]


# --------------------------------------------------------------------------- the static value


def rotation_geodesic_median(R: ArrayLike, *, iterations: int = 100, tol: float = 1e-12) -> NDArray[np.float64]:
    """The geodesic L1 median of rotations ``(N, 3, 3)`` by Weiszfeld's algorithm on SO(3).

    Hartley et al., "L1 rotation averaging using the Weiszfeld algorithm" (CVPR 2011): start at the
    chordal mean and repeatedly step by the distance-weighted mean of the log-residuals.
    """
    R = np.asarray(R, dtype=np.float64)
    current = project_to_so3(R.mean(axis=0))
    for _ in range(iterations):
        residual = so3_log(np.einsum("ji,njk->nik", current, R))  # log(current^T R_n)
        distance = np.linalg.norm(residual, axis=1)
        near = distance < 1e-12
        if near.all():
            break
        weights = 1.0 / np.where(near, np.inf, distance)
        step = (weights[:, None] * residual).sum(axis=0) / weights.sum()
        current = current @ so3_exp(step)
        if np.linalg.norm(step) < tol:
            break
    return current


def static_transform(T_per_frame: ArrayLike, statistic: Statistic = "last") -> NDArray[np.float64]:
    """One transform ``(4, 4)`` from per-frame transforms ``(N, 4, 4)``.

    ``last``: the last frame (an online method's final answer); ``median``: geodesic L1 median of the
    rotations and component-wise median of the translations (robust to a transient); ``mean``: chordal
    L2 mean of the rotations (projected onto SO(3)) and mean of the translations.
    """
    T = check_transforms(np.asarray(T_per_frame, dtype=np.float64), "T_cam_ecm")
    if statistic == "last":
        return T[-1].copy()
    if statistic == "median":
        return make_transform(rotation_geodesic_median(T[:, :3, :3]), np.median(T[:, :3, 3], axis=0))
    if statistic == "mean":
        return make_transform(project_to_so3(T[:, :3, :3].mean(axis=0)), T[:, :3, 3].mean(axis=0))
    raise ParameterError(f"statistic {statistic!r} is not one of {', '.join(STATISTICS)}")


def camera_convention(T_cam_ecm: ArrayLike, convention: Convention) -> NDArray[np.float64]:
    """``T_cam_ecm`` with the camera frame in the given convention (``opencv`` unchanged, ``isi`` rotated)."""
    T = np.asarray(T_cam_ecm, dtype=np.float64)
    if convention == "opencv":
        return T.copy()
    if convention == "isi":
        return T_CAM_ISI @ T
    raise ParameterError(f"camera convention {convention!r} is not one of {', '.join(CONVENTIONS)}")


# --------------------------------------------------------------------------- writers


def write_dvrk_json(
    T_cam_ecm: ArrayLike,
    path: str | os.PathLike,
    *,
    reference_frame: str = "camera",
    convention: Convention = "isi",
    T_ecm_base: ArrayLike | None = None,
) -> Path:
    """Write ``{"base-frame": {"reference-frame": ..., "transform": 4x4}}`` as the dVRK reads it.

    The transform is the ECM tip frame expressed in the camera frame, ``T_camera_ecm`` (it maps ECM
    coordinates to camera coordinates), in the dVRK's ISI camera convention by default, as the dVRK
    camera-registration script writes it (``diag(-1, -1, 1, 1) @ T_opencv``); ``convention="opencv"``
    keeps the optical frame. With ``T_ecm_base`` (an arm's base, e.g. a PSM's RCM, in the ECM tip
    frame: its current base-frame) the file holds ``T_camera_ecm @ T_ecm_base``, that arm's base-frame
    in the camera, ready for the dVRK console. Numbers are written with ``repr`` precision, so they
    read back bit-exactly.
    """
    if not reference_frame.strip():
        raise ParameterError("dvrk-json reference frame is empty; name the frame the transform is in (e.g. camera)")
    T = camera_convention(check_transforms(np.asarray(T_cam_ecm, dtype=np.float64)[None], "T_cam_ecm")[0], convention)
    if T_ecm_base is not None:
        T = T @ check_transforms(np.asarray(T_ecm_base, dtype=np.float64)[None], "T_ecm_base")[0]
    doc = {"base-frame": {"reference-frame": reference_frame, "transform": T.tolist()}}
    with atomic_write(path, suffix=".json") as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=4) + "\n")
    return Path(path)


def write_ros_static_yaml(
    T_cam_ecm: ArrayLike,
    path: str | os.PathLike,
    *,
    parent_frame: str = "ECM",
    child_frame: str | None = None,
    convention: Convention = "opencv",
) -> Path:
    """Write a ``geometry_msgs/TransformStamped`` YAML for a tf2 static transform: the camera in the ECM.

    tf2 publishes ``child`` in ``parent``: the file holds ``T_ecm_camera = inverse(T_camera_ecm)`` as
    ``translation {x, y, z}`` m and ``rotation {x, y, z, w}`` (unit quaternion, w >= 0). ROS optical
    frames (``*_optical``) follow the OpenCV convention (x right, y down, z forward), the default, whose
    child frame is ``camera_optical``; ``convention="isi"`` writes the ISI camera frame instead, as
    ``camera`` by default. Comments give the equivalent ``static_transform_publisher`` command lines
    (ROS 2, then ROS 1).
    """
    if child_frame is None:
        child_frame = "camera_optical" if convention == "opencv" else "camera"
    for flag, frame in (("parent", parent_frame), ("child", child_frame)):
        if not frame.strip() or frame != frame.strip() or frame.startswith("/"):
            raise ParameterError(
                f"ros-yaml {flag} frame {frame!r}: a tf2 frame id is a non-empty name without spaces around it "
                "or a leading '/'"
            )
    if parent_frame == child_frame:
        raise ParameterError(f"ros-yaml: parent and child frame are both {parent_frame!r}; name the camera's frame")
    T = camera_convention(check_transforms(np.asarray(T_cam_ecm, dtype=np.float64)[None], "T_cam_ecm")[0], convention)
    xyz, q = xyz_quat_from_transforms(inverse(T)[None])
    x, y, z = (float(v) for v in xyz[0])
    qx, qy, qz, qw = (float(v) for v in q[0])
    doc = {
        "header": {"frame_id": parent_frame},
        "child_frame_id": child_frame,
        "transform": {
            "translation": {"x": x, "y": y, "z": z},
            "rotation": {"x": qx, "y": qy, "z": qz, "w": qw},
        },
    }
    parent, child = shlex.quote(parent_frame), shlex.quote(child_frame)
    command = (
        f"# ros2 run tf2_ros static_transform_publisher --x {x!r} --y {y!r} --z {z!r} --qx {qx!r} --qy {qy!r} "
        f"--qz {qz!r} --qw {qw!r} --frame-id {parent} --child-frame-id {child}\n"
        f"# rosrun tf2_ros static_transform_publisher {x!r} {y!r} {z!r} {qx!r} {qy!r} {qz!r} {qw!r} {parent} {child}\n"
    )
    header = f"# handeye-opt: {child_frame} ({convention} camera convention) in {parent_frame}, metres\n"
    with atomic_write(path, suffix=".yaml") as tmp:
        Path(tmp).write_text(header + command + yaml.safe_dump(doc, sort_keys=False))
    return Path(path)


def write_opencv_yaml(
    T_cam_ecm: ArrayLike, path: str | os.PathLike, *, convention: Convention = "opencv", method: str = ""
) -> Path:
    """Write an OpenCV FileStorage YAML with ``T_cam_ecm`` (4x4), ``R_cam_ecm`` (3x3), ``t_cam_ecm`` (3x1, m).

    Read it with ``cv2.FileStorage(path, cv2.FILE_STORAGE_READ).getNode("T_cam_ecm").mat()``. The
    ``camera_convention`` string says which camera frame (default OpenCV optical).
    """
    T = camera_convention(check_transforms(np.asarray(T_cam_ecm, dtype=np.float64)[None], "T_cam_ecm")[0], convention)
    write_yaml(path, [
        ("camera_convention", convention), ("method", method), ("units", "metres"), ("T_cam_ecm", T),
        ("R_cam_ecm", np.ascontiguousarray(T[:3, :3])), ("t_cam_ecm", np.ascontiguousarray(T[:3, 3:4])),
    ])  # fmt: skip
    return Path(path)


CSV_COLUMNS = ("frame", "time", "x", "y", "z", "qx", "qy", "qz", "qw")
CSV_COVARIANCE_COLUMNS = ("var_rx", "var_ry", "var_rz", "var_tx", "var_ty", "var_tz")


def csv_shift_columns(psm: str) -> tuple[str, str, str]:
    """The CSV columns of arm ``psm``'s correction (m, ECM frame)."""
    return f"{psm}_bx", f"{psm}_by", f"{psm}_bz"


def write_csv(
    T_cam_ecm: ArrayLike,
    path: str | os.PathLike,
    *,
    time: ArrayLike | None = None,
    covariance: ArrayLike | None = None,
    convention: Convention = "opencv",
    frames: ArrayLike | None = None,
    psm_correction_m: Mapping[str, ArrayLike] | None = None,
) -> Path:
    """Write one row per frame: ``frame, time, x, y, z, qx, qy, qz, qw`` (+ covariance diagonal, + arm shifts).

    Rows hold ``T_cam_ecm[t]`` (translation m, unit quaternion; the first row's has w >= 0 and each next
    row's the sign nearer the previous one, so a hand-eye near a half turn does not flip between rows
    for a tiny rotation); ``time`` s is empty when not
    known. With ``covariance (N, 6, 6)`` the diagonal is appended as ``var_rx .. var_tz`` (rad^2, m^2,
    GTSAM Pose3 tangent order: rotation first). With ``psm_correction_m`` (``{psm: (N, 3)}`` m, ECM
    frame: the method's arm shifts) each arm's shift follows as ``{psm}_bx, {psm}_by, {psm}_bz``; a
    keypoint of that arm is then at ``T_cam_ecm @ (p_ecm + b)``. ``frames (N,)`` numbers the rows
    (default 0..N-1). Values use ``repr`` precision (bit-exact on re-read).
    """
    T = check_transforms(np.asarray(T_cam_ecm, dtype=np.float64), "T_cam_ecm")
    T = np.stack([camera_convention(Ti, convention) for Ti in T])
    n = T.shape[0]
    t = None if time is None else np.asarray(time, dtype=np.float64)
    if t is not None and t.shape != (n,):
        raise ValidationError(f"time: shape {t.shape}, expected ({n},) (one stamp per estimate frame)")
    var = None
    if covariance is not None:
        cov = np.asarray(covariance, dtype=np.float64)
        if cov.shape != (n, 6, 6):
            raise ValidationError(f"covariance: shape {cov.shape}, expected ({n}, 6, 6)")
        var = np.diagonal(cov, axis1=1, axis2=2)
    index = np.arange(n) if frames is None else np.asarray(frames, dtype=np.intp)
    if index.shape != (n,):
        raise ValidationError(f"frames: shape {index.shape}, expected ({n},)")
    shifts = {psm: np.asarray(b, dtype=np.float64) for psm, b in (psm_correction_m or {}).items()}
    for psm, b in shifts.items():
        if b.shape != (n, 3):
            raise ValidationError(f"psm_correction_m[{psm!r}]: shape {b.shape}, expected ({n}, 3)")
    xyz, q = xyz_quat_from_transforms(T)
    # each row's quaternion on the side of the previous row's (q and -q are one rotation)
    flipped = np.cumsum(np.einsum("ij,ij->i", q[1:], q[:-1]) < 0.0) % 2 == 1
    q[1:][flipped] *= -1.0
    columns = CSV_COLUMNS + (CSV_COVARIANCE_COLUMNS if var is not None else ())
    columns += tuple(c for psm in shifts for c in csv_shift_columns(psm))
    with atomic_write(path, suffix=".csv") as tmp:
        with open(tmp, "w") as fh:
            fh.write(f"# T_cam_ecm per frame, {convention} camera convention, metres\n")
            if shifts:
                fh.write("# <psm>_bx,by,bz: the method's shift of that arm's kinematic points, m, ECM frame\n")
            fh.write(",".join(columns) + "\n")
            for i in range(n):
                values = [str(int(index[i])), "" if t is None else repr(float(t[i]))]
                values += [repr(float(v)) for v in (*xyz[i], *q[i])]
                if var is not None:
                    values += [repr(float(v)) for v in var[i]]
                values += [repr(float(v)) for b in shifts.values() for v in b[i]]
                fh.write(",".join(values) + "\n")
    return Path(path)


# --------------------------------------------------------------------------- one call per format


def export_estimate(
    estimate: Estimate,
    path: str | os.PathLike,
    fmt: str,
    *,
    statistic: Statistic = "last",
    convention: Convention | None = None,
    time: ArrayLike | None = None,
    reference_frame: str = "camera",
    parent_frame: str = "ECM",
    child_frame: str | None = None,
    T_ecm_base: ArrayLike | None = None,
    which: str = "estimate",
) -> Path:
    """Write ``estimate`` in format ``fmt`` (one of :data:`FORMATS`).

    ``which`` picks the per-frame series: ``estimate`` (``T_cam_ecm``), ``predicted`` (an online
    method's one-step-ahead ``T_cam_ecm_predicted``) or ``smoothed`` (``T_cam_ecm_smoothed``); frames
    where that series is undefined (NaN, e.g. the first prediction) are left out, and the covariance
    is written with ``estimate`` only. Static formats (all but ``csv``) hold one transform, chosen by
    ``statistic`` over the frames from :attr:`~handeye_opt.estimate.Estimate.start_frame` on (an online
    method's output before it started is its starting guess; the CSV keeps those rows, with its prior
    covariance).
    ``convention`` defaults to each format's own (``isi`` for ``dvrk-json``, ``opencv`` otherwise).
    ``time (N,)`` s (from the recording) fills the CSV's time column; ``T_ecm_base`` composes the
    ``dvrk-json`` transform with an arm's base in the ECM frame (see :func:`write_dvrk_json`).
    """
    if fmt not in FORMATS:
        raise ParameterError(f"export format {fmt!r} is not one of {', '.join(FORMATS)}")
    if convention is not None and convention not in CONVENTIONS:
        raise ParameterError(f"camera convention {convention!r} is not one of {', '.join(CONVENTIONS)}")
    if T_ecm_base is not None and fmt != "dvrk-json":
        raise ParameterError("an arm base (T_ecm_base, --psm-base) can only be composed into dvrk-json exports")
    series = {"estimate": "T_cam_ecm", "predicted": "T_cam_ecm_predicted", "smoothed": "T_cam_ecm_smoothed"}
    if which not in series:
        raise ParameterError(f"series {which!r} is not one of {', '.join(series)}")
    T_all = getattr(estimate, series[which])
    if T_all is None:
        raise ParameterError(
            f"estimate {estimate.method!r} has no {which} series ({series[which]}); use --which estimate"
        )
    rows = np.flatnonzero(np.isfinite(T_all).all(axis=(1, 2)))
    if rows.size == 0:
        raise ValidationError(f"estimate {estimate.method!r}: the {which} series has no defined frame")
    if fmt == "csv":
        cov = estimate.covariance[rows] if estimate.covariance is not None and which == "estimate" else None
        t = None if time is None else np.asarray(time, dtype=np.float64)
        if t is not None and t.shape != (T_all.shape[0],):
            raise ValidationError(f"time: shape {t.shape}, expected ({T_all.shape[0]},) (one stamp per estimate frame)")
        return write_csv(
            T_all[rows],
            path,
            time=None if t is None else t[rows],
            covariance=cov,
            convention=convention or "opencv",
            frames=rows,
            psm_correction_m=(
                None
                if estimate.psm_correction_m is None
                else {psm: b[rows] for psm, b in estimate.psm_correction_m.items()}
            ),
        )
    started = rows[rows >= estimate.start_frame]  # not the starting guess an online method output before it started
    T = static_transform(T_all[started if started.size else rows], statistic)
    if fmt == "dvrk-json":
        return write_dvrk_json(
            T, path, reference_frame=reference_frame, convention=convention or "isi", T_ecm_base=T_ecm_base
        )
    if fmt == "ros-yaml":
        return write_ros_static_yaml(
            T, path, parent_frame=parent_frame, child_frame=child_frame, convention=convention or "opencv"
        )
    return write_opencv_yaml(T, path, convention=convention or "opencv", method=estimate.method)
