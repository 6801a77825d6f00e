"""The method protocol and the registry of methods (entry-point group ``handeye_opt.methods``)."""

from .base import FrameEstimate, Method, OnlineMethod, Param, Session, StreamSpec, file_path, parse_bool
from .registry import available_methods, broken_methods, get_method

__all__ = [
    "FrameEstimate",
    "Method",
    "OnlineMethod",
    "Param",
    "Session",
    "StreamSpec",
    "available_methods",
    "broken_methods",
    "file_path",
    "get_method",
    "parse_bool",
]
