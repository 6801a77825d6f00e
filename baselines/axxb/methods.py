"""The five AX=XB solvers as registered methods: a static ``T_cam_ecm`` from a calibration recording.

The ECM carries the camera (eye-in-hand, hand = ECM), so ``calibrate_hand_eye`` gets ``T_base_ecm``
as the hand poses and ``target/T_cam_target`` as the board poses, on the frames where the board was
found, and its ``X = T_cam_hand`` is ``T_cam_ecm``. The answer is repeated for every frame; the solve
time is spread evenly over the frames as their latency.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from handeye_opt.errors import DegenerateMotionError
from handeye_opt.estimate import Estimate
from handeye_opt.methods import Method, Param
from handeye_opt.methods.base import parse_bool
from handeye_opt.recording import Recording

from .api import calibrate_hand_eye
from .diagnostics import InvertedPosesError
from .motions import PAIR_SCHEMES
from .ransac import MIN_THRESHOLD_DEG, MIN_THRESHOLD_MM

MIN_VALID_VIEWS = 3


def calibration_poses(
    recording: Recording, by: str
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """``T_base_ecm`` and ``T_cam_target`` ``(M, 4, 4)`` on the ``M`` frames with a valid board pose, and those frames.

    Raises
    ------
    MissingStreamError
        The recording has no ``T_base_ecm`` or no ``target`` stream.
    DegenerateMotionError
        Fewer than three frames with a board pose (two motions are the least any solver needs).
    """
    recording.require("T_base_ecm", "target", by=by)
    frames = np.flatnonzero(recording.target.valid)
    if frames.size < MIN_VALID_VIEWS:
        raise DegenerateMotionError(
            f"{by}: the board was found in {frames.size} of {recording.n_frames} frames of recording "
            f"{recording.name!r}; at least {MIN_VALID_VIEWS} views with a board pose are needed (record more views)"
        )
    return recording.T_base_ecm[frames], recording.target.T_cam_target[frames], frames


class _AxxbMethod(Method):
    """Shared by the five solvers: read the calibration streams, call :func:`calibrate_hand_eye`."""

    solver: ClassVar[str]
    family = "AX=XB"
    requires = ("T_base_ecm", "target")
    params = {
        "pairs": Param("all", "motions between all pairs of views or consecutive ones", str, choices=PAIR_SCHEMES),
        "min_rotation_deg": Param(1.0, "drop motions rotating the ECM less than this (deg)", float, minimum=0.0),
        "max_rotation_deg": Param(179.0, "drop motions rotating more than this (deg)", float, maximum=180.0),
        "screw_tol_deg": Param(
            None, "screw congruence: max rotation-angle difference A vs B (deg)", float, minimum=0.0
        ),
        "screw_tol_mm": Param(
            None, "screw congruence: max difference of translation along the axis (mm)", float, minimum=0.0
        ),
        "ransac": Param(False, "select the motions one X explains by RANSAC", parse_bool),
        "ransac_threshold_deg": Param(1.0, "RANSAC rotation inlier threshold (deg)", float, minimum=MIN_THRESHOLD_DEG),
        "ransac_threshold_mm": Param(5.0, "RANSAC translation inlier threshold (mm)", float, minimum=MIN_THRESHOLD_MM),
        "ransac_iterations": Param(200, "RANSAC samples", int, minimum=1),
        "seed": Param(0, "RANSAC seed", int, minimum=0),
    }

    def fit(self, recording: Recording, params: dict[str, Any]) -> Estimate:
        T_base_ecm, T_cam_target, frames = calibration_poses(recording, by=f"method {self.name}")
        start = time.perf_counter()
        try:
            result = calibrate_hand_eye(
                T_base_ecm,
                T_cam_target,
                method=self.solver,
                setup="eye-in-hand",
                pairs=params["pairs"],
                min_rotation_deg=params["min_rotation_deg"],
                max_rotation_deg=params["max_rotation_deg"],
                screw_tol_deg=params["screw_tol_deg"],
                screw_tol_m=None if params["screw_tol_mm"] is None else 1e-3 * params["screw_tol_mm"],
                ransac=params["ransac"],
                ransac_threshold_deg=params["ransac_threshold_deg"],
                ransac_threshold_m=1e-3 * params["ransac_threshold_mm"],
                ransac_iterations=params["ransac_iterations"],
                seed=params["seed"],
            )
        except InvertedPosesError as exc:
            raise InvertedPosesError(
                f"{exc}. Poses of a fixed camera looking at a target on the hand are eye-to-hand: import them "
                "with `handeye-opt import poses --setup eye-to-hand`"
            ) from None
        elapsed = time.perf_counter() - start
        diagnostics = {k: v for k, v in result.diagnostics.to_dict().items() if k != "pairs_used"}
        diagnostics.update(frames_used=int(frames.size), warnings=list(result.warnings))
        return Estimate.static(self.name, recording, result.X, elapsed, params=params, diagnostics=diagnostics)


class TsaiMethod(_AxxbMethod):
    """Tsai-Lenz (1989): modified Rodrigues rotation, then translation."""

    name = "tsai"
    solver = "tsai"
    summary = "AX=XB by Tsai-Lenz on the calibration views: static T_cam_ecm"


class ParkMethod(_AxxbMethod):
    """Park-Martin (1994): Procrustes on the log rotations, then translation."""

    name = "park"
    solver = "park"
    summary = "AX=XB by Park-Martin on the calibration views: static T_cam_ecm"


class HoraudMethod(_AxxbMethod):
    """Horaud-Dornaika (1995): rotation as a quaternion eigenvector, then translation."""

    name = "horaud"
    solver = "horaud"
    summary = "AX=XB by Horaud-Dornaika on the calibration views: static T_cam_ecm"


class AndreffMethod(_AxxbMethod):
    """Andreff-Horaud-Espiau (1999): the linear Kronecker formulation."""

    name = "andreff"
    solver = "andreff"
    summary = "AX=XB by Andreff's linear formulation on the calibration views: static T_cam_ecm"


class DaniilidisMethod(_AxxbMethod):
    """Daniilidis (1999): rotation and translation together as a dual quaternion."""

    name = "daniilidis"
    solver = "daniilidis"
    summary = "AX=XB by Daniilidis' dual quaternions on the calibration views: static T_cam_ecm"
