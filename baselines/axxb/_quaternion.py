"""Batched unit and dual quaternions for the quaternion-based solvers (private; APIs use matrices).

Convention: quaternions are ``(..., 4)`` arrays ordered ``[w, x, y, z]`` (scalar first) and always
*canonical*: built from the rotation vector, so ``w = cos(theta / 2) >= 0`` with ``theta`` in
``[0, pi]``. Horaud and Daniilidis need the quaternions of A and B with the same sign of the real part
(``q`` and ``-q`` are the same rotation, but ``L(q_A) - R(q_B)`` is not sign-invariant); the canonical
sign gives that for every motion whose angle is below pi, which is the fix OpenCV made for issue 24871.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from handeye_opt.geometry import so3_log


def quat_from_matrix(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Canonical unit quaternions ``(..., 4)`` ``[w, x, y, z]`` (``w >= 0``) of rotations ``(..., 3, 3)``."""
    return quat_from_rotvec(so3_log(R))


def quat_from_rotvec(rotvec: NDArray[np.float64]) -> NDArray[np.float64]:
    """Canonical unit quaternions ``(..., 4)`` of rotation vectors ``(..., 3)`` (rad, angle in ``[0, pi]``)."""
    theta = np.sqrt(np.sum(rotvec * rotvec, axis=-1, keepdims=True))
    # sin(theta/2) / theta, which tends to 1/2 at theta = 0.
    half_sinc = np.sin(0.5 * theta) / np.where(theta > 0.0, theta, 1.0)
    vec = np.where(theta > 0.0, half_sinc, 0.5) * rotvec
    return np.concatenate([np.cos(0.5 * theta), vec], axis=-1)


def matrix_from_quat(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation matrix ``(3, 3)`` of a quaternion ``(4,)`` ``[w, x, y, z]`` (normalised first)."""
    w, x, y, z = (q / np.sqrt(q @ q)).tolist()
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_multiply(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Hamilton products ``p q`` of quaternions ``(..., 4)`` ``[w, x, y, z]`` (broadcasting)."""
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
    v = pw * qv + qw * pv + np.cross(pv, qv)
    return np.concatenate([w, v], axis=-1)


# L(p) - R(q) = [[d_w, -d_v^T], [d_v, d_w I + skew(s_v)]] with d = p - q, s = p + q, row-major, as
# signed picks from [d_w, d_x, d_y, d_z, s_w, s_x, s_y, s_z].
_LMR_PICK = np.array([0, 1, 2, 3, 1, 0, 7, 6, 2, 7, 0, 5, 3, 6, 5, 0])
_LMR_SIGN = np.array([1, -1, -1, -1, 1, 1, -1, 1, 1, 1, 1, -1, 1, -1, 1, 1], dtype=np.float64)
# [p - q | skew(p + q)] row-major, as signed picks from [d_x, d_y, d_z, s_x, s_y, s_z, 0].
_VEC_PICK = np.array([0, 6, 5, 4, 1, 5, 6, 3, 2, 4, 3, 6])
_VEC_SIGN = np.array([1, 1, -1, 1, 1, 1, 1, -1, 1, -1, 1, 1], dtype=np.float64)


def left_minus_right_matrix(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Matrices ``(K, 4, 4)`` ``L(p) - R(q)`` of quaternions ``(K, 4)``, with ``L(p) u = p u``, ``R(q) u = u q``.

    With ``d = p - q`` and ``s = p + q`` this is ``[[d_w, -d_v^T], [d_v, d_w I + skew(s_v)]]``.
    """
    ds = np.concatenate([p - q, p + q], axis=-1)
    return (ds[:, _LMR_PICK] * _LMR_SIGN).reshape(-1, 4, 4)


def vector_equation_matrix(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Matrices ``(K, 3, 4)`` ``[p - q | skew(p + q)]`` of vector parts ``p, q`` ``(K, 3)``.

    ``[p - q | skew(p + q)] [w, v]`` is the vector part of ``(0, p) (w, v) - (w, v) (0, q)``.
    """
    ds = np.concatenate([p - q, p + q, np.zeros((p.shape[0], 1))], axis=-1)
    return (ds[:, _VEC_PICK] * _VEC_SIGN).reshape(-1, 3, 4)


def dual_quat_from_transform(
    T: NDArray[np.float64], q: NDArray[np.float64] | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit dual quaternions ``(q, q')`` of transforms ``(..., 4, 4)``: ``q' = (1/2) [0, t] q``, ``w >= 0``.

    ``q`` (..., 4), the canonical quaternions of the rotations, is computed unless given.
    """
    if q is None:
        q = quat_from_matrix(T[..., :3, :3])
    t = np.concatenate([np.zeros(T.shape[:-2] + (1,)), T[..., :3, 3]], axis=-1)
    return q, 0.5 * quat_multiply(t, q)


def transform_from_dual_quat(q: NDArray[np.float64], q_dual: NDArray[np.float64]) -> NDArray[np.float64]:
    """The transform ``(4, 4)`` of a unit dual quaternion: ``R(q)`` and ``t = 2 q' q*``."""
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    t = 2.0 * quat_multiply(q_dual, conj)[1:]
    T = np.eye(4)
    T[:3, :3] = matrix_from_quat(q)
    T[:3, 3] = t
    return T
