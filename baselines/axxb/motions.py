"""Relative motions ``A_k X = X B_k`` built from absolute poses, and the gates that drop uninformative ones.

Equations, in our naming (``T_a_b`` maps points from frame b to frame a):

Eye-in-hand (camera on the hand, board fixed in the base), unknown ``X = T_cam_hand``::

    T_base_target = T_base_hand_i  X^-1  T_cam_target_i          (the same for every i)
    A_ij = T_cam_target_i  T_cam_target_j^-1  = T_cam_i_cam_j     (camera motion)
    B_ij = T_base_hand_i^-1  T_base_hand_j    = T_hand_i_hand_j   (hand motion)
    A_ij X = X B_ij

Eye-to-hand (camera fixed, board on the hand), unknown ``X = T_cam_base``::

    T_cam_target_i = X  T_base_hand_i  T_hand_target              (T_hand_target constant)
    A_ij = T_cam_target_i  T_cam_target_j^-1
    B_ij = T_base_hand_i  T_base_hand_j^-1
    A_ij X = X B_ij

Both are ``A_ij = C_i C_j^-1`` and ``B_ij = G_i G_j^-1`` with ``C = T_cam_target`` and
``G = T_hand_base`` (eye-in-hand) or ``G = T_base_hand`` (eye-to-hand): eye-to-hand is eye-in-hand with
the hand poses inverted, which is also how OpenCV's ``calibrateHandEye`` is told about it.

Gates. A motion is uninformative when its rotation is too small (its axis is noise) or within a few
degrees of 180 (its axis sign is ambiguous: OpenCV's fix for its issue 24871 drops both for Tsai). A
correct motion pair is *screw congruent*: ``A`` and ``B`` are conjugate, so they share the rotation angle
and the translation along the screw axis (``d = t . axis``); pairs that disagree are corrupted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_opt.errors import ParameterError, ValidationError
from handeye_opt.geometry import check_transforms, inverse, so3_log

Setup = Literal["eye-in-hand", "eye-to-hand"]
PairScheme = Literal["all", "consecutive"]
SETUPS: tuple[str, ...] = ("eye-in-hand", "eye-to-hand")
PAIR_SCHEMES: tuple[str, ...] = ("all", "consecutive")

MOTION_MEMORY_LIMIT_BYTES = 3 * 2**30
"""The most memory (bytes) the motions of one solve may take: ``pairs="all"`` beyond it is refused.

3 GiB: N = 1000 views (499,500 motions) took 1 GB and about 3 s with AX=XB, N = 1500 (1.12 M) 2 GB
and 19 s; 10,000 views (50 M motions) asked numpy for one 17.9 GiB array and died with a traceback.
"""
AXXB_BYTES_PER_MOTION = 1450
"""Peak memory per motion of an AX=XB solve with the inversion check (measured: 1.4 kB at N = 500 and
N = 1000, all pairs), so :data:`MOTION_MEMORY_LIMIT_BYTES` admits about 2.2 M motions (N = 2108): the
largest real session here, ethz-asl's 1687 synchronised pairs (1.42 M motions), still runs with all pairs."""


def whole_number(name: str, value: Any, minimum: int) -> int:
    """``value`` as an ``int`` if it is a whole number (an int, a numpy integer or a whole float such as
    ``200.0``, as the methods' ``Param`` reads it) of at least ``minimum``; else :class:`ParameterError`."""
    whole = (
        not isinstance(value, bool | np.bool_)
        and isinstance(value, int | np.integer | float | np.floating)
        and (isinstance(value, int | np.integer) or float(value).is_integer())
    )
    if not whole or value < minimum:
        raise ParameterError(f"{name}={value!r}: expected a whole number, at least {minimum}")
    return int(value)


def bounded_number(name: str, value: Any, minimum: float, what: str, unit: str) -> float:
    """``value`` as a ``float`` if it is a finite real number of at least ``minimum``; else
    :class:`ParameterError` (``what`` and ``unit`` name it in the message: "threshold", "deg")."""
    real = not isinstance(value, bool | np.bool_) and isinstance(value, int | float | np.integer | np.floating)
    if not real or not math.isfinite(value) or value < minimum:
        raise ParameterError(f"{name}={value!r}: expected a finite {what} of at least {minimum:g} {unit}")
    return float(value)


def choice(name: str, value: Any, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of the strings ``choices``; else :class:`ParameterError` listing them
    (a list or other unhashable value included, which a dict or set lookup would raise on)."""
    if not isinstance(value, str) or value not in choices:
        raise ParameterError(f"{name}={value!r}: expected one of {choices}")
    return value


def as_float_array(value: ArrayLike, name: str, expected: str) -> NDArray[np.float64]:
    """``value`` as a float64 array, or :class:`ValidationError` naming ``name`` when numpy cannot read it
    as numbers (a string, non-numeric entries, rows of different lengths); ``expected`` is the shape."""
    if isinstance(value, str):
        raise ValidationError(f"{name}: a string ({value!r}), expected an array of numbers of shape {expected}")
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValidationError(
            f"{name}: not an array of numbers ({type(value).__name__} with non-numeric entries or rows of "
            f"different lengths), expected shape {expected}"
        ) from None


def check_pose_stack(T: ArrayLike, name: str) -> NDArray[np.float64]:
    """Rigid transforms ``(N, 4, 4)`` as float64, validated by ``geometry.check_transforms``; anything
    numpy cannot read as numbers is a :class:`ValidationError` naming ``name`` too."""
    return check_transforms(as_float_array(T, name, "(N, 4, 4)"), name)


def motion_memory_bytes(n_poses: int, pairs: PairScheme, bytes_per_motion: int = AXXB_BYTES_PER_MOTION) -> int:
    """Estimated peak memory (bytes) of the motions of ``n_poses`` poses under ``pairs``."""
    n_motions = n_poses * (n_poses - 1) // 2 if pairs == "all" else max(n_poses - 1, 0)
    return n_motions * bytes_per_motion


def check_motion_memory(
    n_poses: int, pairs: PairScheme, *, bytes_per_motion: int = AXXB_BYTES_PER_MOTION, who: str = "AX=XB"
) -> None:
    """:class:`ParameterError` if the motions of ``n_poses`` poses under ``pairs`` would take more than
    :data:`MOTION_MEMORY_LIMIT_BYTES` (``bytes_per_motion`` each, for the solver ``who``), before any is built."""
    if motion_memory_bytes(n_poses, pairs, bytes_per_motion) <= MOTION_MEMORY_LIMIT_BYTES:
        return
    n_motions = n_poses * (n_poses - 1) // 2
    max_motions = MOTION_MEMORY_LIMIT_BYTES // bytes_per_motion
    max_poses = int((1 + math.isqrt(1 + 8 * max_motions)) // 2)
    raise ParameterError(
        f"{who}: pairs='all' on {n_poses} poses makes {n_motions:,} motions, about "
        f"{n_motions * bytes_per_motion / 2**30:.3g} GiB, more than the {MOTION_MEMORY_LIMIT_BYTES / 2**30:g} GiB "
        f"one solve may take (at most {max_poses} poses with all pairs); pass pairs='consecutive' "
        f"({n_poses - 1:,} motions) or use fewer views"
    )


@dataclass(frozen=True)
class Motions:
    """Relative motions ``A_k X = X B_k`` with the pose indices they came from.

    Attributes
    ----------
    A : ndarray, shape (K, 4, 4)
        Camera motions ``T_cam_target_i T_cam_target_j^-1``.
    B : ndarray, shape (K, 4, 4)
        Hand motions (see the module docstring for each setup).
    i, j : ndarray of int, shape (K,)
        The poses each motion joins.
    logs : ndarray, shape (2, K, 3), optional
        Rotation vectors (rad) ``log R_A`` and ``log R_B``, when computed with the motions (the gates,
        the solvers and the checks share them instead of taking the logs again).
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    i: NDArray[np.intp]
    j: NDArray[np.intp]
    logs: NDArray[np.float64] | None = None

    def __len__(self) -> int:
        return int(self.A.shape[0])

    def subset(self, mask: NDArray[np.bool_]) -> Motions:
        """The motions selected by ``mask``: a boolean mask (K,) or indices."""
        logs = None if self.logs is None else self.logs[:, mask]
        return Motions(self.A[mask], self.B[mask], self.i[mask], self.j[mask], logs)


@lru_cache(maxsize=32)
def _all_pairs(n_poses: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    i, j = np.triu_indices(n_poses, k=1)
    i, j = i.astype(np.intp), j.astype(np.intp)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


def pair_indices(n_poses: int, pairs: PairScheme) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Index pairs ``(i, j)``, ``i < j``: all ``n(n-1)/2`` pairs, or the ``n-1`` consecutive ones.

    Raises :class:`ParameterError` for all pairs of more poses than :func:`check_motion_memory` admits.
    """
    if pairs == "all":
        check_motion_memory(n_poses, pairs)
        i, j = _all_pairs(n_poses)
        return i.copy(), j.copy()
    if pairs == "consecutive":
        i = np.arange(n_poses - 1, dtype=np.intp)
        return i, i + 1
    raise ParameterError(f"pairs={pairs!r}: expected one of {PAIR_SCHEMES}")


def hand_frames(T_base_hand: NDArray[np.float64], setup: Setup) -> NDArray[np.float64]:
    """The transforms ``G`` (N, 4, 4) whose motions ``G_i G_j^-1`` are the ``B`` of ``setup``."""
    if setup == "eye-in-hand":
        return inverse(T_base_hand)
    if setup == "eye-to-hand":
        return T_base_hand
    raise ParameterError(f"setup={setup!r}: expected one of {SETUPS}")


def relative_motions(
    T_base_hand: NDArray[np.float64],
    T_cam_target: NDArray[np.float64],
    setup: Setup = "eye-in-hand",
    pairs: PairScheme = "all",
) -> Motions:
    """Build the motions ``A_k X = X B_k`` and their rotation logs from validated absolute poses, batched.

    Parameters
    ----------
    T_base_hand : ndarray, shape (N, 4, 4)
        Hand (end-effector) poses in the robot base, metres.
    T_cam_target : ndarray, shape (N, 4, 4)
        Board poses in the camera, metres.
    setup : {"eye-in-hand", "eye-to-hand"}
    pairs : {"all", "consecutive"}

    Returns
    -------
    Motions
        ``K = N(N-1)/2`` (all) or ``N-1`` (consecutive) motions, with ``logs``.
    """
    return _batched_motions(T_base_hand, T_cam_target, setup, pairs, with_inverted_hand=False)[0]


def motions_with_inverted_hand(
    T_base_hand: NDArray[np.float64],
    T_cam_target: NDArray[np.float64],
    setup: Setup = "eye-in-hand",
    pairs: PairScheme = "all",
) -> tuple[Motions, Motions]:
    """The motions of :func:`relative_motions` and those with ``T_base_hand`` inverted, in one batch.

    The second set has the same ``A`` and the ``B`` built from ``T_hand_base`` (what the inversion
    check of :func:`baselines.axxb.diagnostics.inversion_check` compares with), both with ``logs``.
    Inverting the hand poses turns the hand frames ``G`` into ``G^-1``, so its ``B_ij`` is
    ``G_i^-1 G_j``: no second inversion is needed.
    """
    return _batched_motions(T_base_hand, T_cam_target, setup, pairs, with_inverted_hand=True)


# Rows of the stack [C, H, C^-1, H^-1] (C = T_cam_target, H = T_base_hand) on the left and the right
# of the products C_i C_j^-1, G_i G_j^-1 and G_i^-1 G_j, with G = H^-1 (eye-in-hand) or H (eye-to-hand).
_PRODUCT_ROWS: dict[str, tuple[NDArray[np.intp], NDArray[np.intp]]] = {
    "eye-in-hand": (np.array([[0], [3], [1]]), np.array([[2], [1], [3]])),
    "eye-to-hand": (np.array([[0], [1], [3]]), np.array([[2], [3], [1]])),
}


def _batched_motions(
    T_base_hand: NDArray[np.float64],
    T_cam_target: NDArray[np.float64],
    setup: Setup,
    pairs: PairScheme,
    *,
    with_inverted_hand: bool,
) -> tuple[Motions, ...]:
    choice("setup", setup, SETUPS)
    i, j = pair_indices(T_base_hand.shape[0], pairs)
    frames = np.empty((4,) + T_base_hand.shape)
    frames[0], frames[1] = T_cam_target, T_base_hand
    frames[2:] = inverse(frames[:2])
    left, right = _PRODUCT_ROWS[setup]
    count = 3 if with_inverted_hand else 2
    # All motions in one product and their rotation logs in one batched log.
    products = frames[left[:count], i] @ frames[right[:count], j]
    logs = so3_log(products[:, :, :3, :3])
    motions = Motions(A=products[0], B=products[1], i=i, j=j, logs=logs[:2])
    if not with_inverted_hand:
        return (motions,)
    return motions, Motions(A=products[0], B=products[2], i=i, j=j, logs=logs[::2])


@dataclass(frozen=True)
class ScrewParameters:
    """Screw invariants of rigid motions ``(K, 4, 4)``.

    Attributes
    ----------
    angle : ndarray, shape (K,)
        Rotation angle, rad, in ``[0, pi]``.
    axis : ndarray, shape (K, 3)
        Unit rotation axis (zero where the angle is zero).
    d : ndarray, shape (K,)
        Translation along the axis, ``t . axis``, metres (the pitch times the angle).
    """

    angle: NDArray[np.float64]
    axis: NDArray[np.float64]
    d: NDArray[np.float64]


def screw_parameters(T: NDArray[np.float64], rotvec: NDArray[np.float64] | None = None) -> ScrewParameters:
    """Rotation angle, unit axis and translation along the axis of transforms ``(K, 4, 4)``.

    ``rotvec`` (K, 3), the rotation logs of ``T``, is computed unless given.
    """
    if rotvec is None:
        rotvec = so3_log(T[:, :3, :3])
    angle = np.sqrt((rotvec * rotvec).sum(axis=-1))
    axis = rotvec / np.where(angle > 0.0, angle, 1.0)[:, None]
    d = np.einsum("ki,ki->k", T[:, :3, 3], axis)
    return ScrewParameters(angle=angle, axis=axis, d=d)


@dataclass(frozen=True)
class GateResult:
    """Which motions passed the gates, why the others did not (boolean masks, shape (K,)), and the
    hand motions' screw parameters the gates computed (reused by the diagnostics)."""

    screw_B: ScrewParameters
    keep: NDArray[np.bool_]
    too_small: NDArray[np.bool_]
    near_half_turn: NDArray[np.bool_]
    not_congruent: NDArray[np.bool_]


def gate_motions(
    motions: Motions,
    *,
    min_rotation_deg: float,
    max_rotation_deg: float,
    screw_tol_deg: float | None = None,
    screw_tol_m: float | None = None,
) -> GateResult:
    """Mark uninformative and incongruent motions.

    A motion is kept when the hand rotation angle ``theta_B`` lies in
    ``[min_rotation_deg, max_rotation_deg]`` and, if tolerances are given, ``|theta_A - theta_B| <=
    screw_tol_deg`` and ``|d_A - d_B| <= screw_tol_m`` (screw congruence: conjugate motions share both).
    The gate uses the hand motion B for the angle because robot kinematics are the less noisy side.
    A tolerance must be finite and non-negative (the methods' ``screw_tol_deg`` / ``screw_tol_mm``
    bounds); :class:`ParameterError` otherwise.
    """
    if not 0.0 <= min_rotation_deg < max_rotation_deg <= 180.0:
        raise ParameterError(
            f"min_rotation_deg={min_rotation_deg}, max_rotation_deg={max_rotation_deg}: "
            "expected 0 <= min_rotation_deg < max_rotation_deg <= 180"
        )
    if screw_tol_deg is not None:
        bounded_number("screw_tol_deg", screw_tol_deg, 0.0, "tolerance", "deg (None: no congruence gate)")
    if screw_tol_m is not None:
        bounded_number("screw_tol_m", screw_tol_m, 0.0, "tolerance", "m (None: no congruence gate)")
    logs = (None, None) if motions.logs is None else motions.logs
    screw_B = screw_parameters(motions.B, logs[1])
    too_small = screw_B.angle < math.radians(min_rotation_deg)
    near_half_turn = screw_B.angle > math.radians(max_rotation_deg)
    not_congruent = np.zeros(len(motions), dtype=bool)
    if screw_tol_deg is None and screw_tol_m is None:
        return GateResult(
            screw_B=screw_B,
            keep=~(too_small | near_half_turn),
            too_small=too_small,
            near_half_turn=near_half_turn,
            not_congruent=not_congruent,
        )
    # The camera motions' screw parameters are needed only by the congruence gates.
    screw_A = screw_parameters(motions.A, logs[0])
    if screw_tol_deg is not None:
        not_congruent |= np.abs(screw_A.angle - screw_B.angle) > np.deg2rad(screw_tol_deg)
    if screw_tol_m is not None:
        # The axis (and so the sign of d) is undefined without rotation: compare |d| there.
        d_A = np.where(screw_A.angle > 0.0, screw_A.d, np.linalg.norm(motions.A[:, :3, 3], axis=-1))
        d_B = np.where(screw_B.angle > 0.0, screw_B.d, np.linalg.norm(motions.B[:, :3, 3], axis=-1))
        not_congruent |= np.abs(d_A - d_B) > screw_tol_m
    keep = ~(too_small | near_half_turn | not_congruent)
    return GateResult(
        screw_B=screw_B, keep=keep, too_small=too_small, near_half_turn=near_half_turn, not_congruent=not_congruent
    )
