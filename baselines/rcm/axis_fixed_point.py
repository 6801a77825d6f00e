"""The RCM hand-eye as a constrained nonlinear programme (casadi + IPOPT): AX=XB, the RCM fixed point, the axis prior.

Unknowns: the rotation of ``X = T_cam_ecm`` as a unit quaternion ``q`` (equality ``|q|^2 = 1``), its
translation ``t`` and, with the fixed point, ``r``: the remote centre of motion (RCM) in the board
frame. With ``A_k = T_cam_target_i T_cam_target_j^-1`` and ``B_k = T_base_ecm_i^-1 T_base_ecm_j``::

    AX=XB rotation      e_k = R_A R - R R_B                        (3x3, Frobenius)
    AX=XB translation   f_k = (A_k X - X B_k) p = e_k p + (R_A - I) t - R t_B + t_A
    RCM fixed point     h_i = R c_i + t - (R_Ci r + t_Ci)           (the RCM seen two ways, camera frame)

where ``p`` is the working point, the board's mean position in the ECM frame (Park's answer maps it
there): at the ECM origin (``p = 0``, the textbook translation residual) a rotation error has no lever
arm, and the long, nearly unobserved offset along the shaft spoils the translation; at the board,
10 cm in front of the lens, the residual weighs rotation and translation as the views constrain them.
``c_i`` is the RCM in the ECM frame of view i (:func:`baselines.rcm.pivot.pivot_point`, from
kinematics alone) and ``C_i = T_cam_target_i``. The RCM is fixed in the base, so through the
hand-eye it must land on one point ``r`` of the board in every view. Each residual is linear in
``z = [vec R, t, r]``, so the data term is ``|T [z; 1]|^2`` with a small triangular ``T`` built once with numpy (QR of
the stacked system); the programme is quartic in ``q``::

    min  3/2 [ w (sum_k |e_k|^2 / s_e + sum_k |f_k|^2 / s_f) + sum_i |h_i|^2 / s_h ]  (+ soft prior)
    s.t. |q|^2 = 1,  and the axis constraint

``s_e, s_f, s_h`` are the mean squared residuals of a first solve (3 noise dimensions each), so the
weights come from the data; ``w = (N - 1) / K`` stops the ``K = N(N-1)/2`` overlapping pairs from
outweighing the ``N`` views. The optical axis ``R^T e_z`` should be parallel to the scope axis ``a``
(``scope_axis_ecm``; a 30-degree scope has its own ``a``):

- ``cone``: ``e_z . R a >= cos(tol)`` (the angle at most ``tol``; exact whenever the truth lies inside);
- ``hard``: ``(R a)_x = (R a)_y = 0`` (exact only when the true axis is the scope axis);
- ``soft``: ``+ |R a - e_z|^2 / (2 tol^2)``, one Gaussian prior whose weight does not grow with N;
- ``off``: no prior.

IPOPT is started from Park's closed form (moved into the cone) and from the scope axis at several
angles about the optical axis; the lowest objective wins. Degenerate motion (pure translation, one
rotation axis) raises :class:`~handeye_opt.errors.DegenerateMotionError` before solving: the
translation along a lone rotation axis is free whatever the prior. The 1-sigma of the answer comes
from the Gauss-Newton information at the solution.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import casadi
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from baselines.axxb.board_moved import moved_board_warning
from baselines.axxb.diagnostics import (
    INCONSISTENT_RESIDUAL_DEG,
    check_excitation,
    large_residual_warning,
    median_residual_deg,
    motion_residuals,
    translation_residual_warnings,
    unit_warnings,
)
from baselines.axxb.motions import (
    PAIR_SCHEMES,
    Motions,
    PairScheme,
    check_motion_memory,
    gate_motions,
    relative_motions,
    whole_number,
)
from baselines.axxb.solvers import solve_park, solve_translation
from handeye_opt.errors import ParameterError, SolverError, ValidationError
from handeye_opt.geometry import inverse, make_transform, skew, so3_exp, transform_points

from .inputs import POSE_NAMES, check_axis, check_not_inverted, check_poses, rotation_aligning
from .pivot import PivotPoint, pivot_point
from .result import RcmResult, axis_angle_deg

logger = logging.getLogger(__name__)

AXIS_MODES: tuple[str, ...] = ("cone", "soft", "hard", "off")
_E_Z = np.array([0.0, 0.0, 1.0])
# floors of the mean squared residuals (rad^2 and m^2 scale): noise-free data still give finite weights
_FLOOR_ROTATION = 6.0 * (1e-6) ** 2
_FLOOR_LENGTH = 3.0 * (1e-7) ** 2
_HARD_PRIOR_INFORMATION = 1e12
# IPOPT ends an exact fit with a search direction too small to take: that is convergence too
_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level", "Search_Direction_Becomes_Too_Small")
BYTES_PER_MOTION = 6800
"""Peak memory per motion of a solve: the residual blocks ``(K, 12, n_z + 1)``, their whitened copies and
the QR (measured: 6.8 kB at N = 500 and N = 1000, all pairs; 1000 views took 27 s and 3.7 GB), so the
motion budget admits all pairs of up to 973 views."""


@dataclass(frozen=True)
class _Problem:
    """The data term as ``|T [z; 1]|^2`` with ``T`` ``(n_z + 1, n_z + 1)`` upper triangular.

    ``T`` is the R factor of the stacked whitened system ``[L b]``; the square root form keeps the
    objective exact near zero residual, where the expanded quadratic form would cancel.
    """

    T: NDArray[np.float64]

    def hessian(self) -> NDArray[np.float64]:
        """``2 L^T L`` ``(n_z, n_z)``, the data term's Hessian in ``z``."""
        return 2.0 * self.T[:, :-1].T @ self.T[:, :-1]


def _vec(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Column-major ``vec`` of ``(..., 3, 3)``, so ``vec(A R B) = (B^T kron A) vec(R)``."""
    return np.swapaxes(R, -1, -2).reshape(*R.shape[:-2], 9)


def _residual_blocks(
    motions: Motions, pivot: PivotPoint | None, T_cam_target: NDArray[np.float64], p_work: NDArray[np.float64]
) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """The linear residual maps ``(L, b)``, residual ``= L z + b``, of each group, batched ``(K, m, n)``.

    The translation group is ``(A_k X - X B_k)`` applied to the working point ``p_work`` (3,) of the
    ECM frame: ``e_k p_work + f_k``.
    """
    n_z = 15 if pivot is not None else 12
    K = len(motions)
    eye3 = np.eye(3)
    R_A, t_A = motions.A[:, :3, :3], motions.A[:, :3, 3]
    R_B, t_B = motions.B[:, :3, :3], motions.B[:, :3, 3]
    L_rot = np.zeros((K, 9, n_z))
    L_rot[:, :, :9] = np.einsum("ab,kij->kaibj", eye3, R_A).reshape(K, 9, 9) - np.einsum(
        "kji,ab->kiajb", R_B, eye3
    ).reshape(K, 9, 9)
    L_trans = np.zeros((K, 3, n_z))
    L_trans[:, :, :9] = np.einsum("j,kab->kajb", p_work, R_A).reshape(K, 3, 9) - np.einsum(
        "kj,ab->kajb", R_B @ p_work + t_B, eye3
    ).reshape(K, 3, 9)
    L_trans[:, :, 9:12] = R_A - eye3
    blocks = {"rotation": (L_rot, np.zeros((K, 9))), "translation": (L_trans, t_A)}
    if pivot is not None:
        n = T_cam_target.shape[0]
        L_fp = np.zeros((n, 3, n_z))
        L_fp[:, :, :9] = np.einsum("kj,ab->kajb", pivot.c_ecm, eye3).reshape(n, 3, 9)
        L_fp[:, :, 9:12] = eye3
        L_fp[:, :, 12:15] = -T_cam_target[:, :3, :3]
        blocks["fixed_point"] = (L_fp, -T_cam_target[:, :3, 3])
    return blocks


def _mean_squares(blocks: dict, z: NDArray[np.float64]) -> dict[str, float]:
    out = {}
    for name, (L, b) in blocks.items():
        residual = np.einsum("kmn,n->km", L, z) + b
        out[name] = float(np.mean(np.sum(residual**2, axis=1)))
    return out


def _quadratic(blocks: dict, scales: dict[str, float], pair_weight: float) -> _Problem:
    """The weighted sum of squares as a square-root form; each group is a 3-dimensional Gaussian term."""
    rows = []
    for name, (L, b) in blocks.items():
        weight = 1.5 / scales[name] * (pair_weight if name != "fixed_point" else 1.0)
        stacked = np.concatenate([L, b[:, :, None]], axis=2).reshape(-1, L.shape[2] + 1)
        rows.append(np.sqrt(weight) * stacked)
    return _Problem(T=np.linalg.qr(np.concatenate(rows), mode="r"))


def _quaternion_from_matrix(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(w, x, y, z)`` of a rotation ``(3, 3)``."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def _matrix_from_quaternion_sx(q: casadi.SX) -> casadi.SX:
    w, x, y, z = q[0], q[1], q[2], q[3]
    return casadi.vertcat(
        casadi.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        casadi.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        casadi.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


class _Programme:
    """The casadi NLP, built once per call; the data term ``T`` and the soft-prior weight are parameters."""

    def __init__(self, n_z: int, axis: NDArray[np.float64], mode: str, tol_rad: float, max_iter: int) -> None:
        q = casadi.SX.sym("q", 4)
        rest = casadi.SX.sym("rest", n_z - 9)
        T = casadi.SX.sym("T", n_z + 1, n_z + 1)
        prior_weight = casadi.SX.sym("prior_weight")
        R = _matrix_from_quaternion_sx(q)
        z = casadi.vertcat(casadi.reshape(R, 9, 1), rest)  # casadi reshapes column-major, as _vec
        Ra = casadi.mtimes(R, casadi.DM(axis))
        objective = casadi.sumsqr(casadi.mtimes(T, casadi.vertcat(z, 1.0)))
        constraints = [casadi.dot(q, q) - 1.0]
        lower, upper = [0.0], [0.0]
        if mode == "cone":
            constraints.append(Ra[2])
            lower.append(float(np.cos(tol_rad)))
            upper.append(np.inf)
        elif mode == "hard":
            constraints += [Ra[0], Ra[1], Ra[2]]
            lower += [0.0, 0.0, 0.0]
            upper += [0.0, 0.0, np.inf]
        elif mode == "soft":
            objective = objective + prior_weight * casadi.sumsqr(Ra - casadi.DM(_E_Z))
        self.lbg, self.ubg = np.array(lower), np.array(upper)
        params = casadi.vertcat(casadi.reshape(T, -1, 1), prior_weight)
        nlp = {"x": casadi.vertcat(q, rest), "f": objective, "g": casadi.vertcat(*constraints), "p": params}
        options = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.tol": 1e-14,
            "ipopt.acceptable_tol": 1e-10,
            "ipopt.constr_viol_tol": 1e-12,
            "ipopt.max_iter": int(max_iter),
        }
        self.solver = casadi.nlpsol("solver", "ipopt", nlp, options)

    def solve(self, problem: _Problem, prior_weight: float, x0: NDArray[np.float64]) -> tuple[NDArray, float, dict]:
        p = np.concatenate([problem.T.reshape(-1, order="F"), [prior_weight]])
        out = self.solver(x0=x0, p=p, lbg=self.lbg, ubg=self.ubg)
        stats = self.solver.stats()
        return np.asarray(out["x"]).ravel(), float(out["f"]), stats


def _state(R: NDArray[np.float64], t: NDArray[np.float64], r: NDArray[np.float64] | None) -> NDArray[np.float64]:
    return np.concatenate([_quaternion_from_matrix(R), t, [] if r is None else r])


def _z(x: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(R, z)`` from the programme's variables ``[q, t, (r)]``."""
    q = x[:4] / np.linalg.norm(x[:4])
    w, a, b, c = q
    R = np.array(
        [
            [1 - 2 * (b * b + c * c), 2 * (a * b - w * c), 2 * (a * c + w * b)],
            [2 * (a * b + w * c), 1 - 2 * (a * a + c * c), 2 * (b * c - w * a)],
            [2 * (a * c - w * b), 2 * (b * c + w * a), 1 - 2 * (a * a + b * b)],
        ]
    )
    return R, np.concatenate([_vec(R), x[4:]])


def _board_rcm(R: NDArray, t: NDArray, pivot: PivotPoint, T_cam_target: NDArray) -> NDArray[np.float64]:
    """Least-squares ``r``: the RCM in the board frame given ``X = (R, t)``."""
    p_cam = pivot.c_ecm @ R.T + t
    return np.mean(np.einsum("kji,kj->ki", T_cam_target[:, :3, :3], p_cam - T_cam_target[:, :3, 3]), axis=0)


def _starts(
    motions: Motions,
    informative: NDArray[np.bool_],
    axis: NDArray[np.float64],
    mode: str,
    tol_rad: float,
    n_starts: int,
) -> list[NDArray[np.float64]]:
    """Start rotations: Park's closed form on the ``informative`` motions (moved into the cone) and the
    scope axis at ``n_starts`` angles about the optical axis."""
    rotations = []
    if informative.sum() >= 2:
        R_park = solve_park(motions.A[informative], motions.B[informative])[:3, :3]
        if mode != "off" and (R_park @ axis)[2] < np.cos(tol_rad):
            R_park = rotation_aligning(R_park @ axis, _E_Z) @ R_park
        rotations.append(R_park)
    if mode != "off":
        aligned = rotation_aligning(axis, _E_Z)
        for k in range(n_starts):
            rotations.append(so3_exp(np.array([0.0, 0.0, 2 * np.pi * k / n_starts])) @ aligned)
    return rotations


def _information(
    R: NDArray[np.float64],
    problem: _Problem,
    axis: NDArray[np.float64],
    mode: str,
    tol_rad: float,
    n_z: int,
) -> NDArray[np.float64]:
    """Gauss-Newton information ``(6, 6)`` of ``X`` in ``[dtheta (ECM frame), dt (camera frame)]``, r marginalised."""
    D = np.stack([_vec(R @ skew(e)) for e in np.eye(3)], axis=1)  # d vec(R) / d theta for R exp([theta]x)
    Z = np.zeros((n_z, n_z - 6))
    Z[:9, :3] = D
    Z[9:, 3:] = np.eye(n_z - 9)
    info = Z.T @ problem.hessian() @ Z
    J_axis = -R @ skew(axis)  # d (R a) / d theta
    if mode in ("soft", "cone"):
        info[:3, :3] += J_axis.T @ J_axis / tol_rad**2
    elif mode == "hard":
        info[:3, :3] += _HARD_PRIOR_INFORMATION * J_axis[:2].T @ J_axis[:2]
    if n_z == 15:
        info = info[:6, :6] - info[:6, 6:] @ np.linalg.solve(info[6:, 6:], info[6:, :6])
    return info


def solve_rcm_axis(
    T_base_ecm: ArrayLike,
    T_cam_target: ArrayLike,
    scope_axis_ecm: ArrayLike = (0.0, 0.0, 1.0),
    *,
    axis_mode: str = "cone",
    axis_tol_deg: float = 3.0,
    fixed_point: bool = False,
    pairs: PairScheme = "all",
    min_rotation_deg: float = 0.5,
    n_starts: int = 4,
    max_iter: int = 200,
    check_inversion: bool = True,
) -> RcmResult:
    """The hand-eye ``T_cam_ecm`` of an ECM moving about its RCM, by constrained least squares (IPOPT).

    Parameters
    ----------
    T_base_ecm : array-like, shape (N, 4, 4)
        ECM tip poses in the base frame, metres.
    T_cam_target : array-like, shape (N, 4, 4)
        Board poses in the camera, metres, paired with ``T_base_ecm`` row by row.
    scope_axis_ecm : array-like, shape (3,)
        The nominal optical axis in the ECM frame (``+z`` straight; a 30-degree scope's own axis).
    axis_mode : {"cone", "soft", "hard", "off"}
        How the optical axis is tied to the scope axis (see the module docstring).
    axis_tol_deg : float
        The cone's half-angle, or the soft prior's standard deviation, degrees.
    fixed_point : bool
        Add the RCM fixed-point residuals (unknown RCM in the board frame).
    pairs : {"all", "consecutive"}
        Motions between all pairs of views or consecutive ones.
    min_rotation_deg : float
        Motions whose ECM rotation is smaller do not count as rotation for the degeneracy check and
        Park's start (the programme still uses them: their translations constrain the rotation).
    n_starts : int
        Starts at the scope axis, spread over the rotation about the optical axis (at least 1).
    max_iter : int
        IPOPT iterations per solve (at least 1).
    check_inversion : bool
        Raise if the ECM poses inverted fit AX=XB far better (base-to-ECM given for ECM-to-base).

    Returns
    -------
    RcmResult
        ``X``; diagnostics ``n_poses``, ``n_motions``, ``axis_mode``, ``axis_tol_deg``,
        ``axis_angle_deg``, ``axis_constraint_active``, ``fixed_point``, ``rcm_base_m``,
        ``rcm_spread_mm``, ``residual_rotation_deg_rms``, ``residual_translation_mm_rms``,
        ``fixed_point_residual_mm_rms``, ``std_rotation_deg``, ``std_translation_mm`` (from the
        Gauss-Newton information), ``ipopt_status``, ``converged``, ``iterations``, ``objective``, ``starts``.

    Raises
    ------
    ValidationError
        Bad poses or scope axis, inputs that look inverted, or poses no X with the axis constraint fits
        (median rotation residual above ``INCONSISTENT_RESIDUAL_DEG``: a wrong scope axis).
    ParameterError
        Unknown ``axis_mode`` or ``pairs``, a tolerance outside (0, 90) degrees, ``min_rotation_deg``
        outside [0, 180), ``n_starts`` or ``max_iter`` not a whole number of at least 1, or all pairs of
        more views than fit in memory.
    DegenerateMotionError
        Pure translation, fewer than two rotating motions, or one rotation axis.
    SolverError
        IPOPT failed from every start.

    Notes
    -----
    ``warnings`` include the AX=XB solvers' unit hints: a median translation above 20 m (millimetres),
    or a median translation residual above ``IMPLAUSIBLE_TRANSLATION_RESIDUAL_MM`` (e.g. board poses in
    centimetres); with either, the 1-sigma warning (in the wrong unit) is left out.
    """
    T_base_ecm, T_cam_target = check_poses(T_base_ecm, T_cam_target)
    axis = check_axis(scope_axis_ecm)
    if axis_mode not in AXIS_MODES:
        raise ParameterError(f"axis_mode={axis_mode!r}: expected one of {', '.join(AXIS_MODES)}")
    if pairs not in PAIR_SCHEMES:
        raise ParameterError(f"pairs={pairs!r}: expected one of {', '.join(PAIR_SCHEMES)}")
    if not 0.0 < axis_tol_deg < 90.0:
        raise ParameterError(f"axis_tol_deg={axis_tol_deg}: expected an angle in (0, 90) degrees")
    if not 0.0 <= min_rotation_deg < 180.0:
        raise ParameterError(f"min_rotation_deg={min_rotation_deg}: expected 0 <= min_rotation_deg < 180")
    n_starts = whole_number("n_starts", n_starts, 1)
    max_iter = whole_number("max_iter", max_iter, 1)
    tol_rad = float(np.deg2rad(axis_tol_deg))
    check_motion_memory(T_base_ecm.shape[0], pairs, bytes_per_motion=BYTES_PER_MOTION, who="rcm-axis")
    units = unit_warnings(T_base_ecm, T_cam_target, POSE_NAMES)

    motions = relative_motions(T_base_ecm, T_cam_target, "eye-in-hand", pairs)
    gates = gate_motions(motions, min_rotation_deg=min_rotation_deg, max_rotation_deg=180.0)
    warnings = units + check_excitation(motions, gates, min_rotation_deg=min_rotation_deg)
    pivot = pivot_point(T_base_ecm) if fixed_point else None
    # the working point: where the board is, in the ECM frame of Park's answer (informative motions exist)
    X_park = solve_park(motions.A[gates.keep], motions.B[gates.keep])
    p_work = transform_points(inverse(X_park), T_cam_target[:, :3, 3].mean(axis=0))
    blocks = _residual_blocks(motions, pivot, T_cam_target, p_work)
    n_z = 15 if fixed_point else 12
    pair_weight = (T_base_ecm.shape[0] - 1) / len(motions)
    programme = _Programme(n_z, axis, axis_mode, tol_rad, max_iter)
    prior_weight = 0.5 / tol_rad**2

    def start_state(R: NDArray[np.float64]) -> NDArray[np.float64]:
        t = solve_translation(motions.A, motions.B, R)
        r = _board_rcm(R, t, pivot, T_cam_target) if pivot is not None else None
        return _state(R, t, r)

    def scales_at(x: NDArray[np.float64]) -> dict[str, float]:
        squares = _mean_squares(blocks, _z(x)[1])
        floors = {"rotation": _FLOOR_ROTATION, "translation": _FLOOR_LENGTH, "fixed_point": _FLOOR_LENGTH}
        return {name: max(value, floors[name]) for name, value in squares.items()}

    starts = [start_state(R) for R in _starts(motions, gates.keep, axis, axis_mode, tol_rad, n_starts)]
    # pass 1: weights from the residuals of the start that fits the rotations best; the lowest objective wins
    best_start = min(starts, key=lambda x: _mean_squares(blocks, _z(x)[1])["rotation"])
    problem = _quadratic(blocks, scales_at(best_start), pair_weight)
    solutions = []
    for x0 in starts:
        x, f, stats = programme.solve(problem, prior_weight, x0)
        if stats["return_status"] in _CONVERGED:
            solutions.append((f, x, stats))
    if not solutions:
        raise SolverError(
            f"rcm-axis: IPOPT failed from all {len(starts)} starts; try axis_mode='soft', a larger axis_tol_deg, "
            "or more varied motion"
        )
    _, x, stats = min(solutions, key=lambda s: s[0])
    iterations = int(stats["iter_count"])
    # pass 2: weights re-estimated from the residuals at the pass-1 answer
    problem = _quadratic(blocks, scales_at(x), pair_weight)
    x2, f, stats = programme.solve(problem, prior_weight, x)
    if stats["return_status"] in _CONVERGED:
        x = x2
    iterations += int(stats["iter_count"])
    R, z = _z(x)
    X = make_transform(R, z[9:12])
    if check_inversion:
        check_not_inverted(T_base_ecm, T_cam_target, pairs, motions, gates.keep, X)

    info = _information(R, problem, axis, axis_mode, tol_rad, n_z)
    eigval, eigvec = np.linalg.eigh(info)
    # the excitation check above leaves the information regular; the floor only guards round-off
    eigval = np.maximum(eigval, 1e-12 * eigval[-1])
    covariance = (eigvec / eigval) @ eigvec.T
    std_rotation_deg = float(np.degrees(np.sqrt(np.linalg.eigvalsh(covariance[:3, :3])[-1])))
    std_translation_mm = float(1e3 * np.sqrt(np.linalg.eigvalsh(covariance[3:, 3:])[-1]))
    rot, trans = motion_residuals(motions.A, motions.B, X)
    angle = axis_angle_deg(X, axis)
    median_deg = median_residual_deg(rot)
    if median_deg > INCONSISTENT_RESIDUAL_DEG:
        raise ValidationError(
            f"rcm-axis: no hand-eye with the optical axis within {axis_tol_deg:g} deg of the scope axis "
            f"{np.round(axis, 3).tolist()} fits these poses (median rotation residual {median_deg:.3g} deg; "
            "board-pose noise gives tenths): check the recording's scope axis (rig/scope_axis_ecm; a 30-degree "
            "scope's tilt) or use rcm-adjoint, which does not assume it"
        )
    diagnostics: dict[str, Any] = {
        "n_poses": int(T_base_ecm.shape[0]),
        "n_motions": len(motions),
        "n_rotating": int(gates.keep.sum()),
        "axis_mode": axis_mode,
        "axis_tol_deg": float(axis_tol_deg),
        "axis_angle_deg": angle,
        "axis_constraint_active": bool(axis_mode == "hard" or (axis_mode == "cone" and angle > 0.999 * axis_tol_deg)),
        "fixed_point": bool(fixed_point),
        "working_point_ecm_m": p_work.tolist(),
        "residual_rotation_deg_rms": float(np.degrees(np.sqrt(np.mean(rot**2)))),
        "residual_translation_mm_rms": float(1e3 * np.sqrt(np.mean(trans**2))),
        "std_rotation_deg": std_rotation_deg,
        "std_translation_mm": std_translation_mm,
        "ipopt_status": str(stats["return_status"]),
        "converged": str(stats["return_status"]) in _CONVERGED,
        "iterations": iterations,
        "objective": float(f),
        "starts": len(starts),
    }
    if pivot is not None:
        L_fp, b_fp = blocks["fixed_point"]
        fp = np.einsum("kmn,n->km", L_fp, z) + b_fp
        diagnostics["rcm_base_m"] = pivot.p_base.tolist()
        diagnostics["rcm_spread_mm"] = pivot.spread_mm
        diagnostics["fixed_point_residual_mm_rms"] = float(1e3 * np.sqrt(np.mean(np.sum(fp**2, axis=1))))
    large = large_residual_warning(median_deg, "rcm-axis: ")
    moved = None if large or units else moved_board_warning(T_base_ecm, T_cam_target, "eye-in-hand", "rcm-axis: ")
    warnings += [message for message in (large, moved) if message]
    if not units:  # the millimetre hint explains a large residual already
        units = translation_residual_warnings(trans, POSE_NAMES)
        warnings += units
    # in a wrong unit the 1-sigma is too: widening the motion would not help
    if not units and large is None and (std_rotation_deg > 5.0 or std_translation_mm > 10.0):
        warnings.append(
            f"rcm-axis: X is poorly determined (1-sigma {std_rotation_deg:.2g} deg, {std_translation_mm:.2g} mm); "
            "widen the ECM yaw/pitch range or add views"
        )
    for message in warnings:
        logger.warning(message)
    logger.info(
        "rcm-axis (%s): %d motions, axis %.3g deg from the scope axis, residual %.3g deg / %.3g mm rms",
        axis_mode,
        len(motions),
        angle,
        diagnostics["residual_rotation_deg_rms"],
        diagnostics["residual_translation_mm_rms"],
    )
    return RcmResult(X=X, method="rcm-axis", diagnostics=diagnostics, warnings=tuple(warnings))
