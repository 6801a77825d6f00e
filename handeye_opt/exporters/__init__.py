"""Exporters: a hand-eye estimate in the files robots and viewers read (dVRK JSON, ROS, OpenCV, CSV)."""

from .formats import (
    CONVENTIONS,
    FORMATS,
    STATISTICS,
    camera_convention,
    export_estimate,
    rotation_geodesic_median,
    static_transform,
    write_csv,
    write_dvrk_json,
    write_opencv_yaml,
    write_ros_static_yaml,
)
from .readers import read_csv, read_dvrk_json, read_opencv_yaml, read_psm_base, read_ros_static_yaml

__all__ = [
    "CONVENTIONS",
    "FORMATS",
    "STATISTICS",
    "camera_convention",
    "export_estimate",
    "read_csv",
    "read_dvrk_json",
    "read_opencv_yaml",
    "read_psm_base",
    "read_ros_static_yaml",
    "rotation_geodesic_median",
    "static_transform",
    "write_csv",
    "write_dvrk_json",
    "write_opencv_yaml",
    "write_ros_static_yaml",
]
