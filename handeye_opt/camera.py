"""The pinhole camera with OpenCV distortion: projection with Jacobians, undistortion, calibration files.

Convention: points are in the OpenCV optical frame (x right, y down, z forward), metres; pixel (0, 0)
is the centre of the top-left pixel. Distortion coefficients are OpenCV's ``(k1, k2, p1, p2[, k3[, k4,
k5, k6[, s1, s2, s3, s4]]])``; the tilted model (14 coefficients) is not supported.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from .atomic import atomic_write
from .errors import RecordingFormatError, ValidationError
from .filestorage import write_yaml

logger = logging.getLogger(__name__)

_DIST_LENGTHS = (0, 4, 5, 8, 12)


def _fold(dist: NDArray[np.float64]) -> tuple[float, float] | None:
    """Where the radial distortion folds back: the normalised radius of the ray (tan of its angle) and the
    distorted radius at which the distorted radius stops growing; None if it grows out to 76 deg off-axis."""
    k = np.zeros(8)
    k[: min(dist.size, 8)] = dist[:8]
    r = np.linspace(0.0, _FOLD_SEARCH_RADIUS, 4001)
    r2 = r**2
    radial = (1 + r2 * (k[0] + r2 * (k[1] + r2 * k[4]))) / (1 + r2 * (k[5] + r2 * (k[6] + r2 * k[7])))
    distorted = r * radial
    falls = np.flatnonzero((np.diff(distorted) <= 0) | ~np.isfinite(distorted[1:]))
    return (float(r[falls[0]]), float(distorted[falls[0]])) if falls.size else None


def _check_no_fold(K: NDArray[np.float64], dist: NDArray[np.float64], image_size: tuple[int, int]) -> None:
    """Raise if the radial distortion folds back inside the image: the distorted radius of a ray must grow
    with its angle until it reaches the farthest image corner, or two rays meet at one pixel and
    undistortion cannot invert the model (a calibration fitted beyond its data)."""
    fold = _fold(dist)
    if fold is None:
        return
    width, height = image_size
    corners_x = (np.array([0.0, width - 1.0]) - K[0, 2]) / K[0, 0]
    corners_y = (np.array([0.0, height - 1.0]) - K[1, 2]) / K[1, 1]
    corner = float(np.hypot(np.abs(corners_x).max(), np.abs(corners_y).max()))
    reach = fold[1]
    if reach < corner:
        raise ValidationError(
            f"camera/dist: {dist.tolist()} folds back at {reach * K[0, 0]:.0f} px from the principal point, inside "
            f"the {width}x{height} image (its corners are {corner * K[0, 0]:.0f} px away): no undistortion can "
            "invert it there; re-calibrate (fewer coefficients, or views covering the image corners)"
        )


# normalised image radius (tan of the ray's angle) searched for a fold: beyond 76 deg off-axis
_FOLD_SEARCH_RADIUS = 4.0


def _size_px(image_size: Any) -> tuple[int, int]:
    """``image_size`` as ``(width, height)`` whole pixels > 0 (``1920.0`` is whole); else an error."""
    try:
        values = np.asarray(image_size, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        values = np.empty(0)
    if values.size != 2 or not (np.isfinite(values).all() and (values == np.round(values)).all() and values.min() > 0):
        raise ValidationError(f"camera/image_size: {image_size!r}, expected (width, height) in whole pixels > 0")
    return int(values[0]), int(values[1])


@dataclass(frozen=True, eq=False)
class Camera:
    """Intrinsics ``K`` (3, 3), distortion ``dist`` (D,), ``image_size`` (width, height) px."""

    K: NDArray[np.float64]
    dist: NDArray[np.float64]
    image_size: tuple[int, int]

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        dist = np.asarray(self.dist, dtype=np.float64).reshape(-1)
        if K.shape != (3, 3) or not np.isfinite(K).all():
            raise ValidationError(f"camera/K: shape {K.shape} or non-finite values, expected a finite (3, 3) matrix")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValidationError(f"camera/K: focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
        if abs(K[0, 1]) > 1e-12 or np.abs(K[2] - [0.0, 0.0, 1.0]).max() > 1e-12 or abs(K[1, 0]) > 1e-12:
            raise ValidationError(
                "camera/K: expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got " + np.array2string(K)
            )
        if dist.size not in _DIST_LENGTHS:
            raise ValidationError(
                f"camera/dist: {dist.size} coefficients; OpenCV models with {_DIST_LENGTHS[1:]} "
                "coefficients are supported (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4]]])"
            )
        if not np.isfinite(dist).all():
            raise ValidationError(f"camera/dist: {dist.tolist()} is not finite")
        size = _size_px(self.image_size)
        _check_no_fold(K, dist, size)
        K.setflags(write=False)
        dist.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "image_size", size)

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    def _dist12(self) -> NDArray[np.float64]:
        full = np.zeros(12)
        full[: self.dist.size] = self.dist
        return full

    def project(self, points_cam: ArrayLike) -> NDArray[np.float64]:
        """Project camera-frame points ``(N, 3)`` m to pixels ``(N, 2)``; NaN where ``z <= 0``."""
        return self.project_with_jacobian(points_cam)[0]

    def project_with_jacobian(self, points_cam: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Pixels ``(N, 2)`` and their Jacobian ``d(u, v)/d(x, y, z)`` ``(N, 2, 3)`` (px/m).

        Points on or behind the image plane (``z <= 0``) give NaN pixels and a NaN Jacobian.
        """
        P = np.asarray(points_cam, dtype=np.float64)
        if P.ndim != 2 or P.shape[1] != 3:
            raise ValidationError(f"points_cam: shape {P.shape}, expected (N, 3)")
        X, Y, Z = P[:, 0], P[:, 1], P[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            Zs = np.where(Z > 0, Z, np.nan)
            x, y = X / Zs, Y / Zs
        k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = self._dist12()
        r2 = x * x + y * y
        num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        radial = num / den
        d_radial = ((k1 + r2 * (2 * k2 + 3 * k3 * r2)) * den - num * (k4 + r2 * (2 * k5 + 3 * k6 * r2))) / den**2
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + r2 * (s1 + s2 * r2)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + r2 * (s3 + s4 * r2)
        prism_x, prism_y = s1 + 2 * s2 * r2, s3 + 2 * s4 * r2
        dxd_dx = radial + 2 * x * x * d_radial + 2 * p1 * y + 6 * p2 * x + 2 * x * prism_x
        dxd_dy = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y + 2 * y * prism_x
        dyd_dx = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y + 2 * x * prism_y
        dyd_dy = radial + 2 * y * y * d_radial + 6 * p1 * y + 2 * p2 * x + 2 * y * prism_y
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        pixels = np.stack([fx * xd + cx, fy * yd + cy], axis=1)
        # d(x, y)/d(X, Y, Z) = [[1/Z, 0, -x/Z], [0, 1/Z, -y/Z]]
        J = np.empty((P.shape[0], 2, 3))
        J[:, 0, 0] = fx * dxd_dx / Zs
        J[:, 0, 1] = fx * dxd_dy / Zs
        J[:, 0, 2] = -fx * (dxd_dx * x + dxd_dy * y) / Zs
        J[:, 1, 0] = fy * dyd_dx / Zs
        J[:, 1, 1] = fy * dyd_dy / Zs
        J[:, 1, 2] = -fy * (dyd_dx * x + dyd_dy * y) / Zs
        return pixels, J

    def undistort_points(self, pixels: ArrayLike, *, normalized: bool = False) -> NDArray[np.float64]:
        """Remove distortion from pixels ``(N, 2)``: ideal pixels, or normalised ``(x/z, y/z)``."""
        uv = np.asarray(pixels, dtype=np.float64)
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise ValidationError(f"pixels: shape {uv.shape}, expected (N, 2)")
        if uv.shape[0] == 0:
            return uv.copy()
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
        P = None if normalized else self.K
        out = cv2.undistortPoints(uv.reshape(-1, 1, 2), self.K, self.dist, R=None, P=P, criteria=criteria)
        return out.reshape(-1, 2)

    @functools.cached_property
    def model_radius(self) -> float:
        """The normalised radius (tan of a ray's angle off the optical axis) out to which the distortion
        model holds: where it folds back (beyond it the polynomial is extrapolated, and a point projects
        anywhere, 1e24 px away included); inf if it holds out to 76 deg."""
        fold = _fold(self.dist)
        return math.inf if fold is None else fold[0]

    def in_model_range(self, points_cam: ArrayLike) -> NDArray[np.bool_]:
        """Whether camera-frame points ``(N, 3)`` m are in front of the camera and within
        :attr:`model_radius` of its axis: their projections mean something."""
        p = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        with np.errstate(invalid="ignore", divide="ignore"):
            return (p[:, 2] > 0) & (np.hypot(p[:, 0], p[:, 1]) <= self.model_radius * p[:, 2])

    def in_image(self, pixels: ArrayLike, margin_px: float = 0.0) -> NDArray[np.bool_]:
        """Whether pixels ``(N, 2)`` lie inside the image (``margin_px`` in from each edge)."""
        uv = np.asarray(pixels, dtype=np.float64)
        w, h = self.image_size
        with np.errstate(invalid="ignore"):
            return (
                (uv[:, 0] >= -0.5 + margin_px)
                & (uv[:, 0] <= w - 0.5 - margin_px)
                & (uv[:, 1] >= -0.5 + margin_px)
                & (uv[:, 1] <= h - 0.5 - margin_px)
            )

    def resized(self, image_size: tuple[int, int]) -> Camera:
        """The same camera for frames resized to ``image_size`` (width, height), pixel centres kept."""
        w, h = _size_px(image_size)
        sx, sy = w / self.width, h / self.height
        K = self.K.copy()
        K[0, 0] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return Camera(K, self.dist.copy(), (w, h))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Camera):
            return NotImplemented
        return (
            self.image_size == other.image_size
            and np.array_equal(self.K, other.K)
            and np.array_equal(self.dist, other.dist)
        )

    def __repr__(self) -> str:
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        return (
            f"Camera({self.width}x{self.height}, fx={fx:.2f}, fy={fy:.2f}, cx={cx:.2f}, cy={cy:.2f}, "
            f"dist={np.round(self.dist, 5).tolist()})"
        )


# --------------------------------------------------------------------------- calibration files


UTF8_BOM = "\ufeff"
OPENCV_HEADERS = ("%YAML", "<?xml", "<opencv_storage>")
"""How an OpenCV FileStorage file (YAML or XML) begins."""


def _read_text(path: str | os.PathLike) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RecordingFormatError(f"{path}: no such camera file") from None
    except UnicodeDecodeError:
        raise RecordingFormatError(f"{path}: not UTF-8 text (expected a camera file); re-save it as UTF-8") from None
    except OSError as exc:
        raise RecordingFormatError(f"{path}: cannot read camera file ({exc})") from None


def load_camera(path: str | os.PathLike) -> Camera:
    """Load a camera from an OpenCV FileStorage YAML or XML, or a ROS CameraInfo YAML (detected by content)."""
    text = _read_text(path)
    if Path(path).suffix.lower() == ".xml" or text.lstrip(UTF8_BOM).lstrip().startswith(OPENCV_HEADERS):
        return load_opencv_yaml(path)
    tag = _headerless_opencv_tag(text)
    if tag is not None:
        raise RecordingFormatError(
            f"{path}: an OpenCV camera file ({tag} fields) that lacks the %YAML:1.0 first line marking it as "
            "OpenCV FileStorage (OpenCV 4 cannot read it without one); add %YAML:1.0 as its first line"
        )
    return load_ros_yaml(path)


def _headerless_opencv_tag(text: str) -> str | None:
    """The OpenCV tag (``!!opencv-matrix``) that stops PyYAML reading ``text``, an OpenCV FileStorage YAML without
    its ``%YAML`` header; ``None`` for any other text (a ROS YAML, or one PyYAML rejects for another reason)."""
    if "!!opencv-" not in text:
        return None
    try:
        yaml.safe_load(text)
    except yaml.constructor.ConstructorError as exc:
        match = re.search(r"'tag:yaml\.org,2002:(opencv-[\w-]+)'", str(exc.problem))
        return f"!!{match.group(1)}" if match else None
    except yaml.YAMLError:
        return None
    return None


def load_opencv_yaml(path: str | os.PathLike) -> Camera:
    """Read ``camera_matrix``, ``distortion_coefficients``, ``image_width``/``image_height`` (FileStorage
    YAML or XML)."""
    text = _read_text(path)
    try:
        K, dist, size = _read_opencv_yaml(text, path)
    except (cv2.error, SystemError, ValueError, TypeError, OverflowError) as exc:
        if text.startswith(UTF8_BOM):
            raise RecordingFormatError(
                f"{path}: starts with a UTF-8 byte-order mark, which OpenCV cannot read; remove it "
                "(re-save as UTF-8 without BOM)"
            ) from None
        detail = getattr(exc, "err", None) or (str(exc).splitlines() or [type(exc).__name__])[0]
        raise RecordingFormatError(f"{path}: not a readable OpenCV FileStorage camera file ({detail})") from None
    return camera_from_file(path, K, dist, size)


def camera_from_file(path: str | os.PathLike, K: ArrayLike, dist: ArrayLike | None, size: tuple[int, int]) -> Camera:
    """The camera a calibration file describes; a :class:`ValidationError` names the file. A principal point
    outside the image is warned of: the file is likely of another resolution."""
    try:
        camera = Camera(np.asarray(K, dtype=np.float64).reshape(3, 3), np.zeros(0) if dist is None else dist, size)
    except ValidationError as exc:
        raise ValidationError(f"{path}: {' '.join(str(exc).split())}") from None
    cx, cy = camera.K[0, 2], camera.K[1, 2]
    if not (0.0 <= cx <= camera.width and 0.0 <= cy <= camera.height):
        logger.warning(
            "%s: principal point (%.1f, %.1f) px lies outside its %dx%d image: the intrinsics are likely of another "
            "resolution (Camera.resized scales them to the frames' size)", path, cx, cy, camera.width, camera.height,
        )  # fmt: skip
    return camera


def _read_opencv_yaml(text: str, path: str | os.PathLike) -> tuple[NDArray, NDArray | None, tuple[int, int]]:
    fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    if not fs.isOpened():
        raise RecordingFormatError(f"{path}: OpenCV cannot open it as FileStorage")
    try:

        def mat(*names: str) -> NDArray | None:
            for name in names:
                node = fs.getNode(name)
                if not node.empty():
                    value = node.mat()
                    if value is None:
                        raise RecordingFormatError(f"{path}: field {name} is not a matrix")
                    return np.asarray(value, dtype=np.float64)
            return None

        def scalar(*names: str) -> int | None:
            for name in names:
                node = fs.getNode(name)
                if not node.empty():
                    return _whole_pixels(node.real(), name, path)  # a double: int() cut 1920.5 to 1920
            return None

        K = mat("camera_matrix", "cameraMatrix", "K")
        dist = mat("distortion_coefficients", "dist_coeffs", "distCoeffs", "D")
        width, height = scalar("image_width", "width"), scalar("image_height", "height")
        if width is None or height is None:
            size = mat("image_size", "imageSize")
            if size is not None and size.size == 2:
                width, height = (_whole_pixels(v, "image_size", path) for v in size.reshape(-1).tolist())
    finally:
        fs.release()
    missing = [n for n, v in [("camera_matrix", K), ("image_width/image_height", width)] if v is None]
    if missing:
        raise RecordingFormatError(f"{path}: OpenCV camera file lacks {', '.join(missing)}")
    if K.size != 9:
        raise RecordingFormatError(f"{path}: camera_matrix has {K.size} numbers, expected 9 (3 x 3)")
    return K, dist, (width, height)


def save_opencv_yaml(camera: Camera, path: str | os.PathLike) -> None:
    """Write the camera as OpenCV FileStorage YAML (the names OpenCV's calibration sample uses)."""
    write_yaml(path, [
        ("image_width", camera.width), ("image_height", camera.height),
        ("camera_matrix", camera.K), ("distortion_coefficients", camera.dist.reshape(1, -1)),
    ])  # fmt: skip


def load_ros_yaml(path: str | os.PathLike) -> Camera:
    """Read a ROS camera calibration YAML (camera_calibration_parsers) or a CameraInfo message dump."""
    text = _read_text(path)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RecordingFormatError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict):
        raise RecordingFormatError(f"{path}: expected a YAML mapping with camera_matrix or K")

    def matrix(*names: str) -> NDArray | None:
        for name in names:
            if name in doc:
                value = doc[name]
                data = value.get("data") if isinstance(value, dict) else value
                try:
                    return np.asarray(data, dtype=np.float64).reshape(-1)
                except (TypeError, ValueError):
                    raise RecordingFormatError(f"{path}: field {name} is not a list of numbers") from None
        return None

    K = matrix("camera_matrix", "K", "k")
    dist = matrix("distortion_coefficients", "D", "d")
    if K is None:
        raise RecordingFormatError(f"{path}: camera_matrix (or K) is missing")
    if K.size != 9:
        raise RecordingFormatError(f"{path}: camera_matrix (or K) has {K.size} numbers, expected 9 (3 x 3)")

    def size(*names: str) -> int:
        name = next((n for n in names if n in doc), None)
        if name is None:
            raise RecordingFormatError(f"{path}: {names[0]} is missing")
        return _whole_pixels(doc[name], name, path)

    width, height = size("image_width", "width"), size("image_height", "height")
    model = doc.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial"):
        raise RecordingFormatError(
            f"{path}: distortion_model {model!r} is not an OpenCV pinhole model (plumb_bob, rational_polynomial)"
        )
    return camera_from_file(path, K, dist, (width, height))


def _whole_pixels(value: Any, name: str, path: str | os.PathLike) -> int:
    """A size ``value`` read from a camera file (``1920`` or ``1920.0``) as whole pixels; else an error
    naming the field ``name``."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    if not isinstance(value, int) or isinstance(value, bool):
        raise RecordingFormatError(f"{path}: {name} is {value!r}, expected a whole number of pixels")
    return value


def save_ros_yaml(camera: Camera, path: str | os.PathLike, camera_name: str = "camera") -> None:
    """Write a ROS camera calibration YAML (as ``camera_calibration_parsers`` writes it)."""
    P = np.hstack([camera.K, np.zeros((3, 1))])
    doc = {
        "image_width": camera.width,
        "image_height": camera.height,
        "camera_name": camera_name,
        "camera_matrix": {"rows": 3, "cols": 3, "data": camera.K.reshape(-1).tolist()},
        "distortion_model": "rational_polynomial" if camera.dist.size > 5 else "plumb_bob",
        "distortion_coefficients": {"rows": 1, "cols": int(camera.dist.size), "data": camera.dist.tolist()},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).reshape(-1).tolist()},
        "projection_matrix": {"rows": 3, "cols": 4, "data": P.reshape(-1).tolist()},
    }
    with atomic_write(path, suffix=".yaml") as tmp:
        Path(tmp).write_text(yaml.safe_dump(doc, sort_keys=False))
