"""SE(3) and SO(3) on batches of 4x4 transforms: compose, invert, exp/log, errors, interpolation, 6D.

Convention: ``T_a_b`` maps points from frame b to frame a, ``p_a = T_a_b @ p_b``; arrays are float64
with the batch first, ``(N, 4, 4)`` transforms and ``(N, 3, 3)`` rotations (a single one is allowed
wherever a batch is). Twists are ordered ``[omega, v]`` (rotation first), as GTSAM's ``Pose3.Logmap``.
The 6D rotation representation is the first two *columns* of R (Zhou et al. 2019), flattened column
by column: ``[R00, R10, R20, R01, R11, R21]``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

from .errors import DegenerateMotionError, ValidationError

ORTHONORMAL_TOL = 1e-6
T_CAM_ISI = np.diag([-1.0, -1.0, 1.0, 1.0])
"""The OpenCV optical frame from the dVRK/ISI camera frame (x left, y up, z forward): 180 deg about z.

It is its own inverse, so it also maps the optical frame to the ISI frame."""
T_CAM_ISI.setflags(write=False)
_SMALL_ANGLE = 1e-8


def make_transform(R: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """Stack rotations ``(..., 3, 3)`` and translations ``(..., 3)`` into transforms ``(..., 4, 4)``."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def inverse(T: ArrayLike) -> NDArray[np.float64]:
    """Invert rigid transforms ``(..., 4, 4)`` exactly (``R^T``, ``-R^T t``)."""
    T = np.asarray(T, dtype=np.float64)
    R_inv = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_transform(R_inv, -np.einsum("...ij,...j->...i", R_inv, T[..., :3, 3]))


def compose(*transforms: ArrayLike) -> NDArray[np.float64]:
    """Compose left to right: ``compose(T_a_b, T_b_c) = T_a_c``; batches broadcast."""
    if not transforms:
        raise ValueError("compose needs at least one transform")
    out = np.asarray(transforms[0], dtype=np.float64)
    for T in transforms[1:]:
        out = out @ np.asarray(T, dtype=np.float64)
    return out


def transform_points(T_a_b: ArrayLike, p_b: ArrayLike) -> NDArray[np.float64]:
    """Map points ``(..., 3)`` from frame b to frame a with ``T_a_b`` ``(..., 4, 4)`` (broadcasting)."""
    T_a_b = np.asarray(T_a_b, dtype=np.float64)
    p_b = np.asarray(p_b, dtype=np.float64)
    return np.einsum("...ij,...j->...i", T_a_b[..., :3, :3], p_b) + T_a_b[..., :3, 3]


def so3_exp(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Rotation vectors ``(..., 3)`` (rad) to rotation matrices ``(..., 3, 3)``."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    return Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(rotvec.shape[:-1] + (3, 3))


_NEAR_PI_SIN = 0.05  # below this |2 sin(theta)| past 90 deg, the axis comes from the symmetric part


def _vee_and_trace(R: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    return w, R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]


def so3_log(R: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices ``(..., 3, 3)`` to rotation vectors ``(..., 3)`` (rad, angle in [0, pi]).

    The angle is ``atan2(|w|, tr R - 1)`` with ``w = vee(R - R^T) = 2 sin(theta) n``, accurate near 0
    and pi; near pi the axis comes from the symmetric part ``(R + R^T)/2 - cos(theta) I = (1 - cos
    theta) n n^T``, its sign from ``w``. Plain numpy: several times faster than scipy on batches.
    """
    R = np.asarray(R, dtype=np.float64)
    w, trace = _vee_and_trace(R)
    s = np.linalg.norm(w, axis=-1)
    theta = np.arctan2(s, trace - 1.0)
    scale = np.where(s > 1e-300, theta / np.where(s > 1e-300, s, 1.0), 0.5)  # theta / (2 sin theta)
    rotvec = scale[..., None] * w
    near_pi = (trace < 1.0) & (s < _NEAR_PI_SIN)
    if np.any(near_pi):
        Rn, wn, th = R[near_pi], w[near_pi], theta[near_pi]
        S = 0.5 * (Rn + np.swapaxes(Rn, -1, -2)) - np.cos(th)[:, None, None] * np.eye(3)
        k = np.argmax(np.einsum("kii->ki", S), axis=-1)
        col = S[np.arange(len(k)), :, k]
        n = col / np.linalg.norm(col, axis=-1, keepdims=True)
        sign = np.where(np.einsum("ki,ki->k", n, wn) < 0.0, -1.0, 1.0)
        rotvec[near_pi] = (sign * th)[:, None] * n
    return rotvec


def skew(v: ArrayLike) -> NDArray[np.float64]:
    """Skew-symmetric matrices ``(..., 3, 3)`` with ``skew(a) @ b = a x b``."""
    v = np.asarray(v, dtype=np.float64)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def point_jacobian(R: ArrayLike, p: ArrayLike) -> NDArray[np.float64]:
    """``d (T Exp(xi) p) / d xi = [-R [p]_x, R]`` ``(..., 3, 6)`` at ``xi = 0``, GTSAM's ``[omega, v]`` tangent.

    ``R (..., 3, 3)`` is the rotation of ``T``, ``p (..., 3)`` the point in ``T``'s source frame (broadcast).
    """
    R = np.asarray(R, dtype=np.float64)
    rotation_part = -R @ skew(p)
    return np.concatenate([rotation_part, np.broadcast_to(R, rotation_part.shape)], axis=-1)


def _left_jacobian_coeffs(theta: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Coefficients a, b of ``V = I + a W + b W^2`` for ``W = skew(omega)``, ``theta = |omega|``."""
    small = theta < _SMALL_ANGLE
    th = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(th)) / th**2)
    b = np.where(small, 1.0 / 6.0 - theta**2 / 120.0, (th - np.sin(th)) / th**3)
    return a, b


def se3_exp(xi: ArrayLike) -> NDArray[np.float64]:
    """Twists ``(..., 6)`` ordered ``[omega, v]`` to transforms ``(..., 4, 4)``."""
    xi = np.asarray(xi, dtype=np.float64)
    omega, v = xi[..., :3], xi[..., 3:]
    W = skew(omega)
    a, b = _left_jacobian_coeffs(np.linalg.norm(omega, axis=-1))
    V = np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)
    return make_transform(so3_exp(omega), np.einsum("...ij,...j->...i", V, v))


def se3_log(T: ArrayLike) -> NDArray[np.float64]:
    """Transforms ``(..., 4, 4)`` to twists ``(..., 6)`` ordered ``[omega, v]``."""
    T = np.asarray(T, dtype=np.float64)
    omega = so3_log(T[..., :3, :3])
    W = skew(omega)
    a, b = _left_jacobian_coeffs(np.linalg.norm(omega, axis=-1))
    V = np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)
    v = np.linalg.solve(V, T[..., :3, 3][..., None])[..., 0]
    return np.concatenate([omega, v], axis=-1)


def rotation_angle(R: ArrayLike) -> NDArray[np.float64]:
    """Rotation angle (rad, in [0, pi]) of rotations ``(..., 3, 3)``, accurate near 0 and pi."""
    w, trace = _vee_and_trace(np.asarray(R, dtype=np.float64))
    return np.arctan2(np.linalg.norm(w, axis=-1), trace - 1.0)


def rotation_error(T_est: ArrayLike, T_ref: ArrayLike) -> NDArray[np.float64]:
    """Angle (rad) of ``R_est^T R_ref`` per transform, ``(..., 4, 4)`` or ``(..., 3, 3)`` inputs."""
    R_est = np.asarray(T_est, dtype=np.float64)[..., :3, :3]
    R_ref = np.asarray(T_ref, dtype=np.float64)[..., :3, :3]
    return rotation_angle(np.swapaxes(R_est, -1, -2) @ R_ref)


def translation_error(T_est: ArrayLike, T_ref: ArrayLike) -> NDArray[np.float64]:
    """Distance (m) between the translations of ``(..., 4, 4)`` transforms."""
    T_est = np.asarray(T_est, dtype=np.float64)
    T_ref = np.asarray(T_ref, dtype=np.float64)
    return np.linalg.norm(T_est[..., :3, 3] - T_ref[..., :3, 3], axis=-1)


def project_to_so3(M: ArrayLike) -> NDArray[np.float64]:
    """Nearest rotation (Frobenius norm) to nearly orthonormal matrices ``(..., 3, 3)``, by SVD."""
    M = np.asarray(M, dtype=np.float64)
    U, _, Vt = np.linalg.svd(M)
    D = np.ones(M.shape[:-2] + (3,))
    D[..., 2] = np.sign(np.linalg.det(U @ Vt))
    return (U * D[..., None, :]) @ Vt


def rot6d_from_matrix(R: ArrayLike) -> NDArray[np.float64]:
    """The 6D representation ``(..., 6)``: first column of R then second column."""
    R = np.asarray(R, dtype=np.float64)
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def matrix_from_rot6d(d6: ArrayLike) -> NDArray[np.float64]:
    """Rotations ``(..., 3, 3)`` from 6D vectors ``(..., 6)`` by Gram-Schmidt on the two columns."""
    d6 = np.asarray(d6, dtype=np.float64)
    a1, a2 = d6[..., :3], d6[..., 3:]
    n1 = np.linalg.norm(a1, axis=-1, keepdims=True)
    if np.any(n1 < 1e-12):
        raise ValidationError("6D rotation: the first column is zero; it must be a non-zero vector")
    b1 = a1 / n1
    u2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    n2 = np.linalg.norm(u2, axis=-1, keepdims=True)
    if np.any(n2 < 1e-12):
        raise ValidationError("6D rotation: the two columns are parallel; they must span a plane")
    b2 = u2 / n2
    return np.stack([b1, b2, np.cross(b1, b2)], axis=-1)


def interpolate_poses(
    time: ArrayLike, T: ArrayLike, query_time: ArrayLike, *, name: str = "poses"
) -> NDArray[np.float64]:
    """Interpolate transforms ``(N, 4, 4)`` stamped ``time (N,)`` s at ``query_time (M,)`` s.

    Rotations by SLERP, translations linearly (both between the two bracketing stamps). Query times
    outside ``[time[0], time[-1]]`` are an error: extrapolating a pose stream silently is never right.
    """
    time = np.asarray(time, dtype=np.float64)
    query_time = np.asarray(query_time, dtype=np.float64)
    T = check_transforms(T, name)
    if time.ndim != 1 or time.shape[0] != T.shape[0]:
        raise ValidationError(f"{name}: time has shape {time.shape}, expected ({T.shape[0]},)")
    if time.shape[0] < 2:
        raise ValidationError(f"{name}: interpolation needs at least 2 stamped poses, got {time.shape[0]}")
    bad = np.flatnonzero(np.diff(time) <= 0)
    if bad.size:
        raise ValidationError(
            f"{name}: time stamps are not strictly increasing at index {bad[0] + 1} "
            f"({float(time[bad[0]])!r} then {float(time[bad[0] + 1])!r}); sort and de-duplicate the stream"
        )
    outside = (query_time < time[0]) | (query_time > time[-1])
    if np.any(outside):
        i = int(np.flatnonzero(outside)[0])
        raise ValidationError(
            f"{name}: query time {float(query_time[i])!r} s is outside the stream "
            f"[{float(time[0])!r}, {float(time[-1])!r}] s; "
            "trim the query times to the stream or add a time offset"
        )
    rotations = Slerp(time, Rotation.from_matrix(T[:, :3, :3]))(query_time).as_matrix()
    translations = np.stack([np.interp(query_time, time, T[:, k, 3]) for k in range(3)], axis=-1)
    return make_transform(rotations, translations)


def check_transforms(
    T: ArrayLike, name: str, *, tol: float = ORTHONORMAL_TOL, single: bool = False
) -> NDArray[np.float64]:
    """Validate rigid transforms and return them as float64 ``(N, 4, 4)`` (or ``(4, 4)`` if ``single``).

    Raises ``ValidationError`` naming ``name`` and the first bad frame: wrong shape, NaN or inf, a
    bottom row other than ``[0, 0, 0, 1]``, or a rotation block that is not orthonormal with det +1
    within ``tol``. Reuse :func:`project_to_so3` to repair nearly orthonormal input deliberately.
    """
    arr = np.asarray(T, dtype=np.float64)
    expected = "(4, 4)" if single else "(N, 4, 4)"
    if arr.shape[-2:] != (4, 4) or arr.ndim != (2 if single else 3):
        raise ValidationError(f"{name}: shape {arr.shape}, expected {expected}")
    batch = arr.reshape(-1, 4, 4)

    def fail(index: int, what: str) -> None:
        where = "" if single else f" at frame {index}"
        raise ValidationError(f"{name}{where}: {what}")

    finite = np.isfinite(batch).all(axis=(1, 2))
    if not finite.all():
        fail(int(np.flatnonzero(~finite)[0]), "contains NaN or inf; drop or interpolate such frames")
    bottom_ok = np.abs(batch[:, 3, :] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) <= tol
    if not bottom_ok.all():
        fail(int(np.flatnonzero(~bottom_ok)[0]), _NOT_HOMOGENEOUS)
    R = batch[:, :3, :3]
    ortho_err = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = (ortho_err > tol) | (np.abs(det - 1.0) > tol)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        fail(i, _not_a_rotation(float(ortho_err[i]), float(det[i]), tol))
    return arr


def check_pose(T: NDArray[np.float64], name: str, *, tol: float = ORTHONORMAL_TOL) -> None:
    """:func:`check_transforms` for one finite ``(4, 4)`` pose, in plain floats (~3 us against ~30 us).

    For the live path, where a frame's poses are checked one by one. Raises the same ``ValidationError``.
    """
    (r00, r01, r02, _), (r10, r11, r12, _), (r20, r21, r22, _), (b0, b1, b2, b3) = T.tolist()
    if max(abs(b0), abs(b1), abs(b2), abs(b3 - 1.0)) > tol:
        raise ValidationError(f"{name}: {_NOT_HOMOGENEOUS}")
    columns = ((r00, r10, r20), (r01, r11, r21), (r02, r12, r22))
    ortho_err = max(
        abs(sum(a * b for a, b in zip(columns[i], columns[j], strict=True)) - (i == j))
        for i in range(3)
        for j in range(i, 3)
    )
    det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
    if ortho_err > tol or abs(det - 1.0) > tol:
        raise ValidationError(f"{name}: {_not_a_rotation(ortho_err, det, tol)}")


_NOT_HOMOGENEOUS = "bottom row is not [0, 0, 0, 1]; not a homogeneous transform"


def _not_a_rotation(ortho_err: float, det: float, tol: float) -> str:
    return (
        f"rotation is not orthonormal (|R^T R - I| = {ortho_err:.3g}, det = {det:.6g}, "
        f"tolerance {tol:g}); re-orthonormalise with geometry.project_to_so3 or fix the source"
    )


def require_spread(points_ecm: NDArray[np.float64], who: str) -> None:
    """Raise :class:`DegenerateMotionError` when the points ``(M, 3)`` (M >= 3) span less than a plane:
    instruments that barely move leave the hand-eye unobservable."""
    spread = np.linalg.svd(points_ecm - points_ecm.mean(axis=0), compute_uv=False)
    if spread[1] < 1e-3 * max(spread[0], 1e-12) or spread[0] < 1e-6:
        raise DegenerateMotionError(
            f"{who}: the keypoints barely move (they span less than a plane in the ECM frame); "
            "the hand-eye is not observable: record instrument motion across the view"
        )
