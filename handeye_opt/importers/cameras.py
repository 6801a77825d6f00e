"""Camera calibrations from files: OpenCV FileStorage YAML or XML, ROS CameraInfo YAML, SurgPose/StereoMIS INI.

YAML files go through :func:`handeye_opt.camera.load_camera`. The INI files (MATLAB/Bouguet stereo
export used by SurgPose and StereoMIS) have ``[StereoLeft]`` and ``[StereoRight]`` sections with
``res_x, res_y`` (px), ``fc_x, fc_y`` (focal, px), ``cc_x, cc_y`` (principal point, px) and optional
``kc_0 .. kc_4`` (Bouguet's ``kc`` = OpenCV's ``k1, k2, p1, p2, k3``) and ``alpha_c`` (skew, must be 0).
Bouguet's principal point is 1-based (MATLAB pixel centres at 1, 1); ``one_based=True`` subtracts 1
to reach OpenCV's 0-based convention. The files do not say which they use, so it is a choice.
"""

from __future__ import annotations

import configparser
import os
from pathlib import Path

import numpy as np

from ..camera import Camera, camera_from_file, load_camera
from ..errors import ParameterError, RecordingFormatError
from ._text import read_text

INI_SECTIONS = {"left": "StereoLeft", "right": "StereoRight"}


def load_stereo_ini(path: str | os.PathLike, side: str = "left", *, one_based: bool = False) -> Camera:
    """Read one camera (``side`` ``"left"`` or ``"right"``) of a SurgPose/StereoMIS stereo INI file."""
    if side not in INI_SECTIONS:
        raise ParameterError(f"camera side {side!r} is not one of {', '.join(INI_SECTIONS)}")
    text = read_text(path, "stereo calibration INI")
    parser = configparser.ConfigParser()
    try:
        parser.read_string(text, source=str(path))
    except configparser.Error as exc:
        raise RecordingFormatError(f"{path}: not an INI file ({str(exc).splitlines()[0]})") from None
    section = INI_SECTIONS[side]
    if section not in parser:
        raise RecordingFormatError(
            f"{path}: no [{section}] section (sections: {', '.join(parser.sections()) or 'none'})"
        )
    values = parser[section]

    def number(key: str, default: float | None = None) -> float:
        if key not in values:
            if default is None:
                raise RecordingFormatError(f"{path}: [{section}] lacks {key}")
            return default
        try:
            return float(values[key])
        except ValueError:
            raise RecordingFormatError(f"{path}: [{section}] {key} = {values[key]!r} is not a number") from None

    if number("alpha_c", 0.0) != 0.0:
        raise RecordingFormatError(f"{path}: [{section}] alpha_c (skew) is not 0; skewed cameras are not supported")
    width, height = number("res_x"), number("res_y")
    if width != int(width) or height != int(height):
        raise RecordingFormatError(f"{path}: [{section}] res_x, res_y must be whole pixels")
    shift = 1.0 if one_based else 0.0
    K = np.array(
        [[number("fc_x"), 0.0, number("cc_x") - shift], [0.0, number("fc_y"), number("cc_y") - shift], [0, 0, 1.0]]
    )
    present = [k for k in range(5) if f"kc_{k}" in values]
    dist = np.array([number(f"kc_{k}", 0.0) for k in range(5)]) if present else np.zeros(0)
    return camera_from_file(path, K, dist, (int(width), int(height)))


def load_calibration(path: str | os.PathLike, side: str = "left", *, one_based: bool = False) -> Camera:
    """A camera from ``.yaml``/``.yml``/``.json`` (OpenCV FileStorage or ROS CameraInfo, by content), ``.xml``
    (OpenCV FileStorage) or ``.ini``."""
    suffix = Path(path).suffix.lower()
    if suffix == ".ini":
        return load_stereo_ini(path, side, one_based=one_based)
    if suffix in (".yaml", ".yml", ".xml", ".json"):
        return load_camera(path)
    raise RecordingFormatError(
        f"{path}: unknown camera file type {suffix!r}; expected .yaml, .yml, .xml, .json or .ini"
    )
