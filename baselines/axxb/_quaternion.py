"""Batched unit and dual quaternions for the quaternion-based solvers (private; APIs use matrices).

Convention: quaternions are ``(..., 4)`` arrays ordered ``[w, x, y, z]`` (scalar first) and always
*canonical*: built from the rotation vector, so ``w = cos(theta / 2) >= 0`` with ``theta`` in
``[0, pi]``. Horaud and Daniilidis need the quaternions of A and B with the same sign of the real part
(``q`` and ``-q`` are the same rotation, but ``L(q_A) - R(q_B)`` is not sign-invariant); the canonical
sign gives that for every motion whose angle is below pi, which is the fix OpenCV made for issue 24871.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray


def _half_angle(rotvec: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Half angles ``(..., 1)`` and ``sin(theta / 2) / theta`` ``(..., 1)`` (1/2 at 0) of rotation vectors."""
    theta = np.sqrt((rotvec * rotvec).sum(axis=-1, keepdims=True))
    half = 0.5 * theta
    rotating = theta > 0.0
    return half, np.where(rotating, np.sin(half) / np.where(rotating, theta, 1.0), 0.5)


def half_angle_sine_vector(rotvec: NDArray[np.float64]) -> NDArray[np.float64]:
    """``sin(theta / 2) n`` ``(..., 3)``, the canonical quaternions' vector parts, of rotation vectors ``(..., 3)``."""
    return _half_angle(rotvec)[1] * rotvec


def quat_from_rotvec(rotvec: NDArray[np.float64]) -> NDArray[np.float64]:
    """Canonical unit quaternions ``(..., 4)`` of rotation vectors ``(..., 3)`` (rad, angle in ``[0, pi]``)."""
    half, half_sinc = _half_angle(rotvec)
    return np.concatenate([np.cos(half), half_sinc * rotvec], axis=-1)


def matrix_from_quat(q: Sequence[float] | NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation matrix ``(3, 3)`` of a quaternion ``(4,)`` ``[w, x, y, z]`` (normalised first).

    One quaternion, so in Python floats.
    """
    w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else q
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


_NEXT = np.array([1, 2, 0])
_PREVIOUS = np.array([2, 0, 1])


def cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross products ``a x b`` of vectors ``(..., 3)`` (``np.cross``'s formula, in four gathers)."""
    return a[..., _NEXT] * b[..., _PREVIOUS] - a[..., _PREVIOUS] * b[..., _NEXT]


# L(p) - R(q) = [[d_w, -d_v^T], [d_v, d_w I + skew(s_v)]] with d = p - q, s = p + q, row-major, as
# signed picks from [d_w, d_x, d_y, d_z, s_w, s_x, s_y, s_z].
_LMR_PICK = np.array([0, 1, 2, 3, 1, 0, 7, 6, 2, 7, 0, 5, 3, 6, 5, 0])
_LMR_SIGN = np.array([1, -1, -1, -1, 1, 1, -1, 1, 1, 1, 1, -1, 1, -1, 1, 1], dtype=np.float64)
# The six Daniilidis rows of one motion, row-major (6, 8), as signed picks from
# [d_x, d_y, d_z, s_x, s_y, s_z, d'_x, d'_y, d'_z, s'_x, s'_y, s'_z, 0] with d = a - b, s = a + b and
# d', s' the same of the dual parts: [[d | skew(s) | 0 | 0], [d' | skew(s') | d | skew(s)]].
_DANIILIDIS_PICK = np.array(
    [
        [0, 12, 5, 4, 12, 12, 12, 12],
        [1, 5, 12, 3, 12, 12, 12, 12],
        [2, 4, 3, 12, 12, 12, 12, 12],
        [6, 12, 11, 10, 0, 12, 5, 4],
        [7, 11, 12, 9, 1, 5, 12, 3],
        [8, 10, 9, 12, 2, 4, 3, 12],
    ]
).ravel()
_DANIILIDIS_SIGN = np.array(
    [
        [1, 1, -1, 1, 1, 1, 1, 1],
        [1, 1, 1, -1, 1, 1, 1, 1],
        [1, -1, 1, 1, 1, 1, 1, 1],
        [1, 1, -1, 1, 1, 1, -1, 1],
        [1, 1, 1, -1, 1, 1, 1, -1],
        [1, -1, 1, 1, 1, -1, 1, 1],
    ],
    dtype=np.float64,
).ravel()


def left_minus_right_matrix(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Matrices ``(K, 4, 4)`` ``L(p) - R(q)`` of quaternions ``(K, 4)``, with ``L(p) u = p u``, ``R(q) u = u q``.

    With ``d = p - q`` and ``s = p + q`` this is ``[[d_w, -d_v^T], [d_v, d_w I + skew(s_v)]]``.
    """
    ds = np.concatenate([p - q, p + q], axis=-1)
    return (ds[:, _LMR_PICK] * _LMR_SIGN).reshape(-1, 4, 4)


def daniilidis_rows(
    a: NDArray[np.float64], b: NDArray[np.float64], a_dual: NDArray[np.float64], b_dual: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Daniilidis' six equations ``(K, 6, 8)`` per motion, in one gather.

    ``a``, ``b`` ``(K, 3)`` are the vector parts of A's and B's quaternions, ``a_dual``, ``b_dual``
    those of their dual parts. ``[p - q | skew(p + q)] [w, v]`` is the vector part of
    ``(0, p) (w, v) - (w, v) (0, q)``, so the rows ``[[a - b, skew(a + b), 0, 0], [a' - b',
    skew(a' + b'), a - b, skew(a + b)]]`` applied to ``(q, q')`` are the vector parts of ``A X - X B``
    in dual quaternions.
    """
    parts = np.concatenate([a - b, a + b, a_dual - b_dual, a_dual + b_dual, np.zeros((a.shape[0], 1))], axis=-1)
    return (parts[:, _DANIILIDIS_PICK] * _DANIILIDIS_SIGN).reshape(-1, 6, 8)


def dual_vector_part(t: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Vector parts ``(..., 3)`` of the dual quaternions ``q' = (1/2) [0, t] q`` of transforms ``(q, t)``.

    ``q`` (..., 4) are the rotations' canonical quaternions and ``t`` (..., 3) the translations;
    ``([0, t] q)_v = q_w t + t x q_v``.
    """
    return 0.5 * (q[..., :1] * t + cross(t, q[..., 1:]))


def transform_from_dual_quat(q: NDArray[np.float64], q_dual: NDArray[np.float64]) -> NDArray[np.float64]:
    """The transform ``(4, 4)`` of a unit dual quaternion ``(4,)``: ``R(q)`` and ``t = 2 (q' q*)_v``.

    ``(q' q*)_v = q_w q'_v - q'_w q_v - q'_v x q_v``; one quaternion, so in Python floats.
    """
    w, x, y, z = q.tolist()
    dw, dx, dy, dz = q_dual.tolist()
    t = (
        2.0 * (w * dx - dw * x - (dy * z - dz * y)),
        2.0 * (w * dy - dw * y - (dz * x - dx * z)),
        2.0 * (w * dz - dw * z - (dx * y - dy * x)),
    )
    T = np.eye(4)
    T[:3, :3] = matrix_from_quat(q)
    T[:3, 3] = t
    return T
