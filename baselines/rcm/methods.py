"""The RCM-aware solvers as registered methods: ``rcm-axis`` (IPOPT programme) and ``rcm-adjoint``.

Both read ``T_base_ecm`` and ``target/T_cam_target`` on the frames with a board pose and the
recording's ``scope_axis_ecm``, and give one static ``T_cam_ecm`` repeated for every frame, the solve
time spread evenly over the frames as their latency.
"""

from __future__ import annotations

import time
from typing import Any

from baselines.axxb.methods import calibration_poses
from baselines.axxb.motions import PAIR_SCHEMES
from handeye_opt.estimate import Estimate
from handeye_opt.methods import Method, Param
from handeye_opt.methods.base import parse_bool
from handeye_opt.recording import Recording

from .adjoint import solve_rcm_adjoint
from .axis_fixed_point import AXIS_MODES, solve_rcm_axis


class RcmAxisMethod(Method):
    """AX=XB with the optical axis tied to the scope axis (and optionally the RCM fixed point), by IPOPT."""

    name = "rcm-axis"
    family = "RCM-aware"
    summary = (
        "constrained programme (casadi/IPOPT): AX=XB residuals, optical axis parallel to the scope, RCM fixed point"
    )
    requires = ("T_base_ecm", "target")
    params = {
        "axis_mode": Param("cone", "optical axis vs scope axis: cone, soft, hard or off", str, choices=AXIS_MODES),
        "axis_tol_deg": Param(3.0, "cone half-angle or soft-prior sigma (deg)", float, minimum=1e-3, maximum=89.0),
        "fixed_point": Param(False, "add the RCM fixed-point residuals", parse_bool),
        "pairs": Param("all", "motions between all pairs of views or consecutive ones", str, choices=PAIR_SCHEMES),
        "min_rotation_deg": Param(0.5, "motions rotating less do not count as rotation (deg)", float, minimum=0.0),
        "n_starts": Param(4, "IPOPT starts spread about the optical axis", int, minimum=1),
    }

    def fit(self, recording: Recording, params: dict[str, Any]) -> Estimate:
        T_base_ecm, T_cam_target, frames = calibration_poses(recording, by=f"method {self.name}")
        start = time.perf_counter()
        result = solve_rcm_axis(T_base_ecm, T_cam_target, recording.scope_axis_ecm, **params)
        elapsed = time.perf_counter() - start
        diagnostics = {**result.diagnostics, "frames_used": int(frames.size), "warnings": list(result.warnings)}
        return Estimate.static(self.name, recording, result.X, elapsed, params=params, diagnostics=diagnostics)


class RcmAdjointMethod(Method):
    """The adjoint-transformation solver with screw-congruence pair selection and the scope-axis prior."""

    name = "rcm-adjoint"
    family = "RCM-aware"
    summary = "adjoint-transformation AX=XB with screw-congruence pair selection and a scope-axis prior"
    requires = ("T_base_ecm", "target")
    params = {
        "axis_prior": Param(True, "use the scope axis as a prior on the optical axis", parse_bool),
        "axis_tol_deg": Param(3.0, "standard deviation of the axis prior (deg)", float, minimum=1e-3, maximum=89.0),
        "pairs": Param("all", "motions between all pairs of views or consecutive ones", str, choices=PAIR_SCHEMES),
        "min_rotation_deg": Param(0.5, "drop motions rotating the ECM less than this (deg)", float, minimum=0.0),
        "max_rotation_deg": Param(170.0, "drop motions rotating more than this (deg)", float, maximum=180.0),
        "angle_tol_deg": Param(
            None, "screw congruence: rotation-angle tolerance (deg; default from the data)", float, minimum=1e-9
        ),
        "pitch_tol_mm": Param(
            None, "screw congruence: tolerance along the axis (mm; default from the data)", float, minimum=1e-9
        ),
        "congruence_k": Param(
            3.0,
            "automatic tolerances: robust standard deviations (all pairs; consecutive ones are not gated)",
            float,
            minimum=1e-3,
        ),
    }

    def fit(self, recording: Recording, params: dict[str, Any]) -> Estimate:
        T_base_ecm, T_cam_target, frames = calibration_poses(recording, by=f"method {self.name}")
        options = dict(params)
        axis = recording.scope_axis_ecm if options.pop("axis_prior") else None
        start = time.perf_counter()
        result = solve_rcm_adjoint(T_base_ecm, T_cam_target, axis, **options)
        elapsed = time.perf_counter() - start
        diagnostics = {**result.diagnostics, "frames_used": int(frames.size), "warnings": list(result.warnings)}
        return Estimate.static(self.name, recording, result.X, elapsed, params=params, diagnostics=diagnostics)
