"""The five classical closed-form AX=XB solvers, as pure functions of motion stacks.

Every solver takes motions ``A`` (K, 4, 4) and ``B`` (K, 4, 4) with ``A_k X = X B_k`` (see
:mod:`baselines.axxb.motions` for A and B in both setups) and returns ``X`` (4, 4). Split into rotation
and translation::

    R_A R_X = R_X R_B                   (rotation)
    R_A t_X + t_A = R_X t_B + t_X       (translation)

Tsai-Lenz, Park-Martin and Horaud-Dornaika solve the rotation, then the translation by linear least
squares; Andreff and Daniilidis solve a linear system in both. Each builds its whole system with batched
numpy products (no Python loop over motions) and reduces it to a small normal matrix.

Degenerate configurations (all solvers): fewer than two motions with non-parallel rotation axes leave
X undetermined (one-axis motion leaves a rotation about that axis and a translation along it free);
motions near 180 degrees have an ambiguous axis sign. :func:`baselines.axxb.api.calibrate_hand_eye`
gates and diagnoses these before calling a solver; the solvers themselves do not check.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from handeye_opt.geometry import make_transform, project_to_so3, skew, so3_log

from ._quaternion import (
    dual_quat_from_transform,
    left_minus_right_matrix,
    matrix_from_quat,
    quat_from_rotvec,
    transform_from_dual_quat,
    vector_equation_matrix,
)

Solver = Callable[..., NDArray[np.float64]]
"""``solver(A, B, log_A=None, log_B=None) -> X``: motions ``(K, 4, 4)``, optional rotation logs ``(K, 3)``."""


def rotation_logs(
    A: NDArray[np.float64],
    B: NDArray[np.float64],
    log_A: NDArray[np.float64] | None,
    log_B: NDArray[np.float64] | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The rotation vectors ``(K, 3)`` of ``R_A`` and ``R_B``: the given ones, or both from one batched log."""
    if log_A is not None and log_B is not None:
        return log_A, log_B
    logs = so3_log(np.stack([A[:, :3, :3], B[:, :3, :3]]))
    return logs[0], logs[1]


def solve_translation(A: NDArray[np.float64], B: NDArray[np.float64], R_X: NDArray[np.float64]) -> NDArray[np.float64]:
    """Least-squares ``t_X`` (3,) m from motions ``(K, 4, 4)`` and the rotation ``R_X`` (3, 3).

    ``R_A t_X + t_A = R_X t_B + t_X`` is solved as ``(R_B - I) u = t_B - R_X^T t_A`` with
    ``t_X = R_X u`` (the same equation rotated by ``R_X^T``, using ``R_X^T R_A = R_B R_X^T``): the design
    matrix then holds the hand rotations, which robot kinematics measure far better than PnP measures
    the camera's. Each motion enters in both directions (``A, B`` and ``A^-1, B^-1``, whose equation
    is ``(R_B^T - I) u = -R_B^T t_B + R_X^T R_A^T t_A``); they are equivalent without noise, and with
    noise this makes the answer independent of how pairs are ordered. The 3x3 normal equations are
    accumulated in one batched product.
    """
    R_A, t_A, R_B, t_B = A[:, :3, :3], A[:, :3, 3], B[:, :3, :3], B[:, :3, 3]
    R_Bt = np.swapaxes(R_B, 1, 2)
    d_forward = t_B - t_A @ R_X
    d_backward = np.einsum("ji,kj->ki", R_X, np.einsum("kji,kj->ki", R_A, t_A)) - np.einsum("kij,kj->ki", R_Bt, t_B)
    M = 2.0 * (2.0 * len(B) * np.eye(3) - (R_B + R_Bt).sum(axis=0))
    v = np.einsum("kji,kj->i", R_B - np.eye(3), d_forward) + np.einsum("kji,kj->i", R_Bt - np.eye(3), d_backward)
    return R_X @ np.linalg.solve(M, v)


def _smallest_eigenvectors(S: NDArray[np.float64], count: int) -> NDArray[np.float64]:
    """The ``count`` eigenvectors (columns) of symmetric ``S`` with the smallest eigenvalues."""
    return np.linalg.eigh(S)[1][:, :count]


def solve_tsai(
    A: NDArray[np.float64],
    B: NDArray[np.float64],
    log_A: NDArray[np.float64] | None = None,
    log_B: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Tsai-Lenz (1989): rotation from the modified Rodrigues vectors, then translation.

    Notes
    -----
    With ``P = 2 sin(theta / 2) n`` (twice the canonical quaternion's vector part, ``w >= 0``)::

        skew(P_A + P_B) P' = P_B - P_A,    P_X = 2 P' / sqrt(1 + |P'|^2)

    and ``R_X`` from ``P_X``. The canonical sign keeps ``P_A`` and ``P_B`` on the same side for every
    motion under 180 degrees; a sign mismatch there is what broke OpenCV's Tsai (its issue 24871).
    """
    log_A, log_B = rotation_logs(A, B, log_A, log_B)
    P_A = 2.0 * quat_from_rotvec(log_A)[:, 1:]
    P_B = 2.0 * quat_from_rotvec(log_B)[:, 1:]
    M = skew(P_A + P_B).reshape(-1, 3)
    P_prime = np.linalg.lstsq(M, (P_B - P_A).reshape(-1), rcond=None)[0]
    # P_X / 2 is the quaternion's vector part; its real part is 1 / sqrt(1 + |P'|^2) > 0.
    q_X = np.concatenate([[1.0], P_prime]) / np.sqrt(1.0 + P_prime @ P_prime)
    R_X = matrix_from_quat(q_X)
    return make_transform(R_X, solve_translation(A, B, R_X))


def solve_park(
    A: NDArray[np.float64],
    B: NDArray[np.float64],
    log_A: NDArray[np.float64] | None = None,
    log_B: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Park-Martin (1994): rotation by orthogonal Procrustes on the log rotations, then translation.

    Notes
    -----
    ``alpha_k = log R_A``, ``beta_k = log R_B`` satisfy ``alpha_k = R_X beta_k``. With
    ``M = sum_k beta_k alpha_k^T``, Park's ``R_X = (M^T M)^(-1/2) M^T``; we take the same minimiser of
    ``sum_k |alpha_k - R_X beta_k|^2`` by SVD, which stays a proper rotation when ``M`` is rank 2.
    """
    alpha, beta = rotation_logs(A, B, log_A, log_B)
    U, _, Vt = np.linalg.svd(beta.T @ alpha)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R_X = Vt.T @ D @ U.T
    return make_transform(R_X, solve_translation(A, B, R_X))


def solve_horaud(
    A: NDArray[np.float64],
    B: NDArray[np.float64],
    log_A: NDArray[np.float64] | None = None,
    log_B: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Horaud-Dornaika (1995): rotation as the quaternion minimising ``sum |q_A q_X - q_X q_B|^2``.

    Notes
    -----
    ``q_A q_X = q_X q_B`` is linear in ``q_X``: ``(L(q_A) - R(q_B)) q_X = 0`` with the left and right
    multiplication matrices. ``q_X`` is the eigenvector of the smallest eigenvalue of
    ``sum_k (L - R)^T (L - R)``. Both quaternions must carry the same sign convention (``w >= 0``),
    otherwise a motion contributes ``L(q_A) + R(q_B)``, which OpenCV fixed for its issue 24871.
    """
    log_A, log_B = rotation_logs(A, B, log_A, log_B)
    D = left_minus_right_matrix(quat_from_rotvec(log_A), quat_from_rotvec(log_B)).reshape(-1, 4)
    S = D.T @ D
    R_X = matrix_from_quat(_smallest_eigenvectors(S, 1)[:, 0])
    return make_transform(R_X, solve_translation(A, B, R_X))


def solve_andreff(
    A: NDArray[np.float64],
    B: NDArray[np.float64],
    log_A: NDArray[np.float64] | None = None,
    log_B: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Andreff-Horaud-Espiau (1999): the linear Kronecker formulation, rotation then translation.

    Notes
    -----
    With row-major ``vec``, ``R_A R_X R_B^T = R_X`` reads ``(I_9 - R_A (x) R_B) vec(R_X) = 0``.
    ``vec(R_X)`` is the eigenvector of the smallest eigenvalue of ``sum_k M_k^T M_k``; it is
    rescaled to determinant +1 and projected onto SO(3) (Andreff's orthogonalisation), and ``t_X``
    follows from the translation equation with that rotation. Solving the rotation from its own
    equations keeps the result independent of the length unit, which the joint 12-unknown system
    (OpenCV's variant) is not.
    """
    R_A, R_B = A[:, :3, :3], B[:, :3, :3]
    # (R_A (x) R_B)[(i, a), (j, b)] = R_A[i, j] R_B[a, b], one broadcast product.
    M = (np.eye(9) - (R_A[:, :, None, :, None] * R_B[:, None, :, None, :]).reshape(-1, 9, 9)).reshape(-1, 9)
    S = M.T @ M
    R = _smallest_eigenvectors(S, 1)[:, 0].reshape(3, 3)
    det = np.linalg.det(R)
    R_X = project_to_so3(np.sign(det) * R)
    return make_transform(R_X, solve_translation(A, B, R_X))


def _daniilidis_combination(u1, v1, u2, v2) -> NDArray[np.float64]:
    """Weights ``(2,)`` of the null vectors giving a unit dual quaternion (``q . q' = 0``, ``|q| = 1``).

    ``lam^T Q lam = 0`` with ``Q`` the symmetric form of ``(l1 u1 + l2 u2) . (l1 v1 + l2 v2)``. Its two
    real solutions are ``W (sqrt(e2), +-sqrt(-e1))`` for eigen-pairs ``(e1 <= 0 <= e2, W)``; the one
    with the larger rotation part ``|l1 u1 + l2 u2| / |lam|`` is the motion (the other one is the pure
    dual direction ``(0, q)``). When noise makes ``Q`` definite, the eigenvector of the eigenvalue
    nearest zero is the least-squares answer.
    """
    b = 0.5 * (u1 @ v2 + u2 @ v1)
    Q = np.array([[u1 @ v1, b], [b, u2 @ v2]])
    e, W = np.linalg.eigh(Q)
    if e[0] <= 0.0 <= e[1]:
        candidates = [W @ np.array([np.sqrt(e[1]), s * np.sqrt(-e[0])]) for s in (1.0, -1.0)]
    else:
        candidates = [W[:, int(np.argmin(np.abs(e)))]]
    return max(candidates, key=lambda lam: np.linalg.norm(lam[0] * u1 + lam[1] * u2) / np.linalg.norm(lam))


def solve_daniilidis(
    A: NDArray[np.float64],
    B: NDArray[np.float64],
    log_A: NDArray[np.float64] | None = None,
    log_B: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Daniilidis (1999): rotation and translation together as a unit dual quaternion.

    Notes
    -----
    With dual quaternions ``a + eps a'`` of A and ``b + eps b'`` of B (vector parts, canonical sign
    ``w >= 0`` on both, as OpenCV fixed for its issue 24871), each motion gives six rows::

        [ a - b    skew(a + b)    0        0           ] [ q  ]
        [ a' - b'  skew(a' + b')  a - b    skew(a + b) ] [ q' ] = 0

    The two smallest right singular vectors span the solutions; the unit dual quaternion in their span
    (``|q| = 1``, ``q . q' = 0``) is ``X``.
    """
    log_A, log_B = rotation_logs(A, B, log_A, log_B)
    q_A, qd_A = dual_quat_from_transform(A, quat_from_rotvec(log_A))
    q_B, qd_B = dual_quat_from_transform(B, quat_from_rotvec(log_B))
    rotation_rows = vector_equation_matrix(q_A[:, 1:], q_B[:, 1:])
    T = np.zeros((A.shape[0], 6, 8))
    T[:, :3, :4] = rotation_rows
    T[:, 3:, :4] = vector_equation_matrix(qd_A[:, 1:], qd_B[:, 1:])
    T[:, 3:, 4:] = rotation_rows
    T = T.reshape(-1, 8)
    S = T.T @ T
    V = _smallest_eigenvectors(S, 2)
    u1, v1, u2, v2 = V[:4, 0], V[4:, 0], V[:4, 1], V[4:, 1]
    lam = _daniilidis_combination(u1, v1, u2, v2)
    q = lam[0] * u1 + lam[1] * u2
    q_dual = lam[0] * v1 + lam[1] * v2
    scale = np.linalg.norm(q)
    q, q_dual = q / scale, q_dual / scale
    q_dual = q_dual - (q @ q_dual) * q
    return transform_from_dual_quat(q, q_dual)


SOLVERS: dict[str, Solver] = {
    "tsai": solve_tsai,
    "park": solve_park,
    "horaud": solve_horaud,
    "andreff": solve_andreff,
    "daniilidis": solve_daniilidis,
}
