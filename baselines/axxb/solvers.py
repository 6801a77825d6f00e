"""The five classical closed-form AX=XB solvers, as pure functions of motion stacks.

Every solver takes motions ``A`` (K, 4, 4) and ``B`` (K, 4, 4) with ``A_k X = X B_k`` (see
:mod:`baselines.axxb.motions` for A and B in both setups), optionally their rotation logs (computed
once by the caller and shared with the gates and checks), and returns ``X`` (4, 4). Split into rotation
and translation::

    R_A R_X = R_X R_B                   (rotation)
    R_A t_X + t_A = R_X t_B + t_X       (translation)

Tsai-Lenz, Park-Martin and Horaud-Dornaika solve the rotation, then the translation by linear least
squares; Andreff and Daniilidis solve a linear system in both. Each builds its whole system with batched
numpy products (no Python loop over motions) and reduces it to a small normal matrix.

Degenerate configurations (all solvers): fewer than two motions with non-parallel rotation axes leave
X undetermined (one-axis motion leaves a rotation about that axis and a translation along it free);
motions near 180 degrees have an ambiguous axis sign. :func:`baselines.axxb.api.calibrate_hand_eye`
gates and diagnoses these before calling a solver; the solvers themselves do not check, except that
Tsai-Lenz and Daniilidis give each near-half-turn motion the quaternion sign their solution agrees with
(see :func:`solve_tsai` and :func:`solve_daniilidis`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from handeye_opt.geometry import make_transform, project_to_so3, skew, so3_log

from ._quaternion import (
    daniilidis_rows,
    dual_vector_part,
    half_angle_sine_vector,
    left_minus_right_matrix,
    matrix_from_quat,
    quat_from_rotvec,
    transform_from_dual_quat,
)

_IDENTITY_3 = np.eye(3)
_IDENTITY_3.setflags(write=False)

Solver = Callable[..., NDArray[np.float64]]
"""``solver(A, B, logs=None) -> X``: motions ``(K, 4, 4)`` and optionally ``rotation_logs(A, B)``."""


def rotation_logs(A: NDArray[np.float64], B: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vectors ``(2, K, 3)`` rad: ``log R_A`` then ``log R_B``, from one batched log."""
    return so3_log(np.stack([A[:, :3, :3], B[:, :3, :3]]))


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
    # Rows are vectors: (R^T t)^T = t^T R, so "v @ R_X" is R_X^T v.
    d_forward = t_B - t_A @ R_X
    d_backward = np.einsum("kji,kj->ki", R_A, t_A) @ R_X - np.einsum("kji,kj->ki", R_B, t_B)
    R_B_sum = R_B.sum(axis=0)
    M = (4.0 * len(B)) * _IDENTITY_3 - 2.0 * (R_B_sum + R_B_sum.T)
    # sum_k (R_B - I)^T d_forward + (R_B^T - I)^T d_backward
    v = (
        d_forward.reshape(-1) @ R_B.reshape(-1, 3)
        + np.einsum("kij,kj->i", R_B, d_backward)
        - (d_forward + d_backward).sum(axis=0)
    )
    return R_X @ np.linalg.solve(M, v)


def _det3(M: NDArray[np.float64]) -> float:
    """Determinant of a 3x3 matrix, expanded along the first row (in Python floats: one small matrix)."""
    (a, b, c), (d, e, f), (g, h, i) = M.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def _norm(v: NDArray[np.float64]) -> float:
    """Euclidean norm of a small vector (``np.linalg.norm`` without its dispatch overhead)."""
    return float(np.sqrt(v @ v))


def _smallest_eigenvectors(S: NDArray[np.float64], count: int) -> NDArray[np.float64]:
    """The ``count`` eigenvectors (columns) of symmetric ``S`` with the smallest eigenvalues."""
    return np.linalg.eigh(S)[1][:, :count]


def solve_tsai(
    A: NDArray[np.float64], B: NDArray[np.float64], logs: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Tsai-Lenz (1989): rotation from the modified Rodrigues vectors, then translation.

    Notes
    -----
    With ``P = 2 sin(theta / 2) n`` (twice the canonical quaternion's vector part, ``w >= 0``)::

        skew(P_A + P_B) P' = P_B - P_A,    P_X = 2 P' / sqrt(1 + |P'|^2)

    and ``R_X`` from ``P_X``. The equation is the vector part of ``q_A q_X = q_X q_B`` with
    ``q_X = [1, P']`` (unnormalised, so ``P' = tan(theta_X / 2) n_X``) and the real parts of ``q_A`` and
    ``q_B`` taken equal: both quaternions must carry the same sign. The canonical sign gives that for
    every motion under 180 degrees (a sign mismatch there is what broke OpenCV's Tsai, its issue 24871).

    *Near a half-turn R_X.* ``P'`` is unbounded as ``R_X`` nears 180 degrees (the dVRK camera is rolled
    180 degrees from the ECM): the system is ill-conditioned there and its solution can come back flipped
    by a half turn about the dominant motion axis, which still fits the rotations to a few degrees. So
    the same system is always also solved for ``R_X C^T`` with ``C`` each half turn about x, y and z and
    ``B``'s axes rotated by ``C`` (``A X = X B`` iff ``A (X C^T) = (X C^T) (C B C^T)``), one of which is
    far from 180 degrees, and the conjugated solution with the least rotation misfit
    ``sum |R_A R_X - R_X R_B|_F^2`` replaces Tsai's own when that misfit is below 0.8 of Tsai's (all four
    from one O(K) Gram matrix, so they cost little; see ``docs/methods/axxb.md`` for the measured misfits).

    *Near-half-turn motions.* When noise takes one of ``A``, ``B`` past 180 degrees and not the other,
    their canonical quaternions have opposite signs and that motion's equation is wrong (with
    ``max_rotation_deg=180`` this put Tsai degrees off). For the motions within 10 degrees of 180, where
    both real parts are near zero and so either sign meets the equal-real-parts assumption, ``P_A`` takes
    the sign that agrees with ``R_X P_B`` and the rotation is solved again until no sign changes (one
    pass in every case measured).
    """
    P = 2.0 * half_angle_sine_vector(rotation_logs(A, B) if logs is None else logs)
    P_A, P_B = P
    R_X = _tsai_best_rotation(A, B, P_A, P_B)
    # |P|^2 = 4 sin^2(theta / 2): the motions with theta_A or theta_B within the margin of 180 degrees
    P_squared = np.einsum("skd,skd->sk", P, P)
    if P_squared.max() > _TSAI_SIGN_MARGIN_P2:
        near_half_turn = P_squared.max(axis=0) > _TSAI_SIGN_MARGIN_P2
        for _ in range(_TSAI_SIGN_PASSES):
            opposite = near_half_turn & (np.einsum("ki,ki->k", P_A, P_B @ R_X.T) < 0.0)
            if not opposite.any():
                break
            P_A = np.where(opposite[:, None], -P_A, P_A)
            R_X = _tsai_best_rotation(A, B, P_A, P_B)
    return make_transform(R_X, solve_translation(A, B, R_X))


# Tsai's system and its three conjugates: C = I, then the half turns about x, y and z.
_HALF_TURNS = (np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0]))
_TSAI_SYSTEMS = (_IDENTITY_3, *_HALF_TURNS)
_TSAI_COLUMN_SIGNS = tuple(tuple(np.diag(C).tolist()) for C in _TSAI_SYSTEMS)


def _tsai_normal_map() -> NDArray[np.float64]:
    """The linear map ``(4 * 12, 36)`` from ``G_P``, the Gram matrix (6, 6) of ``[P_A, P_B]``, to the
    normal equations ``[N | r]`` (3, 4) of the four systems of :data:`_TSAI_SYSTEMS`.

    For each ``C``, ``s = P_A + C P_B`` and ``d = C P_B - P_A`` (``C`` is diagonal) are ``L [P_A; P_B]``
    and ``M [P_A; P_B]``; ``skew(s) P' = d`` in least squares is ``N P' = r`` with
    ``N = sum |s|^2 I - sum s s^T = tr(L G_P L^T) I - L G_P L^T`` and ``r = sum d x s``, whose component
    ``i`` is ``eps_ijk (M G_P L^T)_jk``. All linear in ``G_P``: the map is built on its 36 unit matrices.
    """
    levi_civita = np.zeros((3, 3, 3))
    levi_civita[[0, 1, 2], [1, 2, 0], [2, 0, 1]], levi_civita[[0, 1, 2], [2, 0, 1], [1, 2, 0]] = 1.0, -1.0
    L = np.array([np.hstack([_IDENTITY_3, C]) for C in _TSAI_SYSTEMS])
    M = np.array([np.hstack([-_IDENTITY_3, C]) for C in _TSAI_SYSTEMS])
    units = np.eye(36).reshape(36, 1, 6, 6)
    ss, ds = L @ units @ L.transpose(0, 2, 1), M @ units @ L.transpose(0, 2, 1)  # (36, 4, 3, 3)
    N = np.einsum("unii->un", ss)[..., None, None] * _IDENTITY_3 - ss
    r = np.einsum("ijk,unjk->uni", levi_civita, ds)
    return np.concatenate([N, r[..., None]], axis=-1).reshape(36, -1).T.copy()


_TSAI_NORMAL_MAP = _tsai_normal_map()
_TSAI_NORMAL_MAP.setflags(write=False)
# A conjugated solution replaces Tsai's own when its rotation misfit is below this fraction of Tsai's.
# Measured on noisy sessions and random rigs (docs/methods/axxb.md): a Tsai solution 17-179 deg off
# (flipped by a half turn, or noise) fits 3-140 times worse than its best conjugate (ratio 0.007-0.31),
# one 0.5-4.3 deg off on an ill-conditioned system 1.3-5 times worse (0.19-0.75); where the system is
# well conditioned (smallest over largest singular value above 0.1) the best conjugate's ratio is 0.90
# or more, a different estimate within the noise, and Tsai's own (which OpenCV's Tsai computes) is kept.
_TSAI_FALLBACK_RATIO = 0.8
# Misfit differences below this fraction of sum |R_A|^2 + |R_B|^2 (= 6 K) are rounding, not fit: RMS
# residuals of 1e-4 deg. The misfits are that sum minus twice a sum of inner products.
_TSAI_MISFIT_ROUNDING = 1e-12
# Motions whose camera or hand rotation is within this of 180 degrees may have opposite canonical
# quaternion signs (board-pose noise of tenths of a degree takes one of them across 180); their real
# parts cos(theta / 2) are below 0.09 there, so the other sign meets Tsai's equation (and Daniilidis') as well.
_TSAI_SIGN_MARGIN_DEG = 10.0
_TSAI_SIGN_MARGIN_P2 = 4.0 * math.sin(math.radians(180.0 - _TSAI_SIGN_MARGIN_DEG) / 2.0) ** 2
_TSAI_SIGN_PASSES = 3


def _solve3(rows: list[list[float]]) -> tuple[float, float, float] | None:
    """``x`` with ``N x = r`` for ``rows = [N | r]`` (3 rows of 4), by Cramer's rule; None if ``N`` is singular."""
    (a, b, c, r0), (d, e, f, r1), (g, h, i, r2) = rows
    minor_0, minor_1, minor_2 = e * i - f * h, d * i - f * g, d * h - e * g
    det = a * minor_0 - b * minor_1 + c * minor_2
    if det == 0.0:
        return None
    return (
        (r0 * minor_0 - b * (r1 * i - f * r2) + c * (r1 * h - e * r2)) / det,
        (a * (r1 * i - f * r2) - r0 * minor_1 + c * (d * r2 - r1 * g)) / det,
        (a * (e * r2 - r1 * h) - b * (d * r2 - r1 * g) + r0 * minor_2) / det,
    )


def _tsai_candidates(P_prime: list[tuple[float, float, float]]) -> NDArray[np.float64]:
    """The rotations ``R' C`` (4, 3, 3) of the solutions ``P'`` of the four systems of :data:`_TSAI_SYSTEMS`.

    ``R'`` is the rotation of the quaternion ``[1, P']`` normalised (as in :func:`_tsai_rotation` and
    :func:`~baselines.axxb._quaternion.matrix_from_quat`), and ``R' C`` scales its columns by ``C``'s
    diagonal; four small matrices, so in Python floats and one array.
    """
    rows = []
    for (x, y, z), (c0, c1, c2) in zip(P_prime, _TSAI_COLUMN_SIGNS, strict=True):
        s = 2.0 / (1.0 + x * x + y * y + z * z)  # 2 / |q|^2 with w = 1
        rows.append(
            [
                [c0 * (1.0 - s * (y * y + z * z)), c1 * s * (x * y - z), c2 * s * (x * z + y)],
                [c0 * s * (x * y + z), c1 * (1.0 - s * (x * x + z * z)), c2 * s * (y * z - x)],
                [c0 * s * (x * z - y), c1 * s * (y * z + x), c2 * (1.0 - s * (x * x + y * y))],
            ]
        )
    return np.array(rows)


def _tsai_best_rotation(
    A: NDArray[np.float64], B: NDArray[np.float64], P_A: NDArray[np.float64], P_B: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Tsai's ``R_X`` (3, 3), or the half-turn-conjugated one if it fits the rotations clearly better.

    All four systems of :data:`_TSAI_SYSTEMS` are solved on every call, so no conditioning threshold
    decides whether the better answer is looked at, and from one Gram matrix ``G`` of
    ``[P_A, P_B, vec R_A, vec R_B]`` (K, 24): beyond that O(K) product each costs O(1). Its first 6x6
    block gives the normal equations (:func:`_tsai_normal_map`); for rotations
    ``sum |R_A R - R R_B|^2 = sum (|R_A|^2 + |R_B|^2) - 2 sum <R_A R, R R_B>``, the last sum bilinear in
    ``R`` through ``sum R_A (x) R_B``, another block of ``G``. The normal equations square the condition
    number (1/0.003 at worst on RCM sessions: about 1e-11 relative in ``P'``); a singular system falls
    back to the SVD of the stacked one, :func:`_tsai_rotation`.
    """
    K = P_A.shape[0]
    stacked = np.concatenate([P_A, P_B, A[:, :3, :3].reshape(K, 9), B[:, :3, :3].reshape(K, 9)], axis=1)
    G = stacked.T @ stacked
    normal = (_TSAI_NORMAL_MAP @ G[:6, :6].reshape(36)).reshape(4, 3, 4).tolist()
    P_prime = [_solve3(rows) for rows in normal]
    if None in P_prime:  # every s parallel (one motion axis)
        return _tsai_rotation(P_A, P_B)
    R = _tsai_candidates(P_prime)
    inner = np.einsum("ijml,njl,nim->n", G[6:15, 15:24].reshape(3, 3, 3, 3), R, R).tolist()
    norms = G[6:, 6:].trace()
    misfits = [norms - 2.0 * x for x in inner]
    best = min((1, 2, 3), key=misfits.__getitem__)
    # on noise-free motions every misfit is rounding (|misfit| ~ 1e-15 norms): keep Tsai's own there
    clearly_better = misfits[best] < _TSAI_FALLBACK_RATIO * misfits[0] - _TSAI_MISFIT_ROUNDING * norms
    return R[best] if clearly_better else R[0]


def _tsai_rotation(P_A: NDArray[np.float64], P_B: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tsai's ``R_X`` (3, 3) from the modified Rodrigues vectors ``(K, 3)`` of A and B."""
    U, sigma, Vt = np.linalg.svd(skew(P_A + P_B).reshape(-1, 3), full_matrices=False)
    P_prime = Vt.T @ ((U.T @ (P_B - P_A).reshape(-1)) / sigma)
    # P_X / 2 is the quaternion's vector part and its real part 1 / sqrt(1 + |P'|^2): the quaternion
    # is [1, P'] normalised, which matrix_from_quat does.
    return matrix_from_quat([1.0, *P_prime.tolist()])


def park_rotation(logs: NDArray[np.float64]) -> NDArray[np.float64]:
    """Park-Martin's ``R_X`` (3, 3) from the rotation logs ``(2, K, 3)`` of A and B (see :func:`solve_park`)."""
    alpha, beta = logs
    U, _, Vt = np.linalg.svd(beta.T @ alpha)
    V = Vt.T
    # V diag(1, 1, det(V U^T)) U^T: flip V's last column if V U^T is a reflection (det = det V det U).
    if _det3(V) * _det3(U) < 0.0:
        V = V * [1.0, 1.0, -1.0]
    return V @ U.T


def solve_park(
    A: NDArray[np.float64], B: NDArray[np.float64], logs: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Park-Martin (1994): rotation by orthogonal Procrustes on the log rotations, then translation.

    Notes
    -----
    ``alpha_k = log R_A``, ``beta_k = log R_B`` satisfy ``alpha_k = R_X beta_k``. With
    ``M = sum_k beta_k alpha_k^T``, Park's ``R_X = (M^T M)^(-1/2) M^T``; we take the same minimiser of
    ``sum_k |alpha_k - R_X beta_k|^2`` by SVD, which stays a proper rotation when ``M`` is rank 2.
    """
    R_X = park_rotation(rotation_logs(A, B) if logs is None else logs)
    return make_transform(R_X, solve_translation(A, B, R_X))


def solve_horaud(
    A: NDArray[np.float64], B: NDArray[np.float64], logs: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Horaud-Dornaika (1995): rotation as the quaternion minimising ``sum |q_A q_X - q_X q_B|^2``.

    Notes
    -----
    ``q_A q_X = q_X q_B`` is linear in ``q_X``: ``(L(q_A) - R(q_B)) q_X = 0`` with the left and right
    multiplication matrices. ``q_X`` is the eigenvector of the smallest eigenvalue of
    ``sum_k (L - R)^T (L - R)``. Both quaternions must carry the same sign convention (``w >= 0``),
    otherwise a motion contributes ``L(q_A) + R(q_B)``, which OpenCV fixed for its issue 24871.
    """
    q_A, q_B = quat_from_rotvec(rotation_logs(A, B) if logs is None else logs)
    D = left_minus_right_matrix(q_A, q_B).reshape(-1, 4)
    S = D.T @ D
    R_X = matrix_from_quat(_smallest_eigenvectors(S, 1)[:, 0])
    return make_transform(R_X, solve_translation(A, B, R_X))


def solve_andreff(
    A: NDArray[np.float64], B: NDArray[np.float64], logs: NDArray[np.float64] | None = None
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


def _daniilidis_combination(V_real: NDArray[np.float64], V_dual: NDArray[np.float64]) -> NDArray[np.float64]:
    """Weights ``(2,)`` of the null vectors giving a unit dual quaternion (``q . q' = 0``, ``|q| = 1``).

    ``V_real``, ``V_dual`` ``(4, 2)`` hold the real and dual parts ``u_k``, ``v_k`` of the two null
    vectors. ``lam^T Q lam = 0`` with ``Q`` the symmetric form of ``(l1 u1 + l2 u2) . (l1 v1 + l2 v2)``.
    Its two real solutions are ``W (sqrt(e2), +-sqrt(-e1))`` for eigen-pairs ``(e1 <= 0 <= e2, W)``;
    the one with the larger rotation part ``|l1 u1 + l2 u2| / |lam|`` is the motion (the other one is
    the pure dual direction ``(0, q)``). When noise makes ``Q`` definite, the eigenvector of the
    eigenvalue nearest zero is the least-squares answer.
    """
    # Two null vectors of four components: plain Python floats beat numpy's per-call overhead here.
    u, v = V_real.T.tolist(), V_dual.T.tolist()

    def dot(p: list[float], r: list[float]) -> float:
        return p[0] * r[0] + p[1] * r[1] + p[2] * r[2] + p[3] * r[3]

    b = 0.5 * (dot(u[0], v[1]) + dot(u[1], v[0]))
    e, W = np.linalg.eigh(np.array([[dot(u[0], v[0]), b], [b, dot(u[1], v[1])]]))
    (e1, e2), ((w11, w12), (w21, w22)) = e.tolist(), W.tolist()
    if e1 <= 0.0 <= e2:
        root_2, root_1 = math.sqrt(e2), math.sqrt(-e1)
        candidates = [(w11 * root_2 + w12 * s * root_1, w21 * root_2 + w22 * s * root_1) for s in (1.0, -1.0)]
    else:
        candidates = [(w11, w21) if abs(e1) <= abs(e2) else (w12, w22)]

    def rotation_part(lam: tuple[float, float]) -> float:
        rotation = [lam[0] * a + lam[1] * c for a, c in zip(u[0], u[1], strict=True)]
        return math.sqrt(dot(rotation, rotation) / (lam[0] * lam[0] + lam[1] * lam[1]))

    return np.array(max(candidates, key=rotation_part))


# The real part cos(theta / 2) of a rotation at Tsai's sign margin from 180 degrees (cos 85 deg = 0.087).
_DANIILIDIS_SIGN_MARGIN_W = math.cos(math.radians(180.0 - _TSAI_SIGN_MARGIN_DEG) / 2.0)


def solve_daniilidis(
    A: NDArray[np.float64], B: NDArray[np.float64], logs: NDArray[np.float64] | None = None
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

    *Near-half-turn motions.* The rows are the vector part of ``a X = X b`` with the real parts of ``a``
    and ``b`` taken equal, so both must carry the same sign. When noise takes one of ``A``, ``B`` past
    180 degrees and not the other, their canonical signs differ and that motion's rows are wrong (with
    ``max_rotation_deg=180`` this put Daniilidis up to 0.8 deg and 5 mm off). For the motions within 10
    degrees of 180 (real parts below 0.09, so either sign meets the equal-real-parts assumption),
    ``b + eps b'`` takes the sign for which ``a`` agrees with ``R_X b``, and if that changes any sign the
    system is solved once more.
    """
    q = quat_from_rotvec(rotation_logs(A, B) if logs is None else logs)
    a, b = q[0, :, 1:], q[1, :, 1:]
    a_dual, b_dual = dual_vector_part(np.stack([A[:, :3, 3], B[:, :3, 3]]), q)
    q_X, q_X_dual = _daniilidis_dual_quat(a, b, a_dual, b_dual)
    # cos(theta / 2): the motions with theta_A or theta_B within the margin of 180 degrees
    near_half_turn = q[:, :, 0].min(axis=0) < _DANIILIDIS_SIGN_MARGIN_W
    if near_half_turn.any():
        opposite = near_half_turn & (np.einsum("ki,ki->k", a, b @ matrix_from_quat(q_X).T) < 0.0)
        if opposite.any():
            sign = np.where(opposite, -1.0, 1.0)[:, None]
            q_X, q_X_dual = _daniilidis_dual_quat(a, sign * b, a_dual, sign * b_dual)
    return transform_from_dual_quat(q_X, q_X_dual)


def _daniilidis_dual_quat(
    a: NDArray[np.float64], b: NDArray[np.float64], a_dual: NDArray[np.float64], b_dual: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Daniilidis' unit dual quaternion ``(q, q')`` ((4,), (4,); ``|q| = 1``, ``q . q' = 0``) of ``X``.

    ``a``, ``b``, ``a_dual``, ``b_dual`` ``(K, 3)`` are the vector parts of A's and B's quaternions and of
    their dual parts (``q'`` in metres), as in :func:`~baselines.axxb._quaternion.daniilidis_rows`.
    """
    T = daniilidis_rows(a, b, a_dual, b_dual).reshape(-1, 8)
    S = T.T @ T
    V = _smallest_eigenvectors(S, 2)
    lam = _daniilidis_combination(V[:4], V[4:])
    q, q_dual = V[:4] @ lam, V[4:] @ lam
    scale = _norm(q)
    q, q_dual = q / scale, q_dual / scale
    return q, q_dual - (q @ q_dual) * q


SOLVERS: dict[str, Solver] = {
    "tsai": solve_tsai,
    "park": solve_park,
    "horaud": solve_horaud,
    "andreff": solve_andreff,
    "daniilidis": solve_daniilidis,
}
