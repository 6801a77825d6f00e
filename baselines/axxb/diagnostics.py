"""What the motions excite and how well X fits them: residuals, axis spread, degeneracy and inversion checks.

Degenerate motion (each raises :class:`~handeye_opt.errors.DegenerateMotionError` naming what to add):

- *pure translation*: no motion rotates the hand by ``min_rotation_deg`` or more, so ``R_X`` is free;
- *fewer than two informative motions*: one motion leaves a rotation about its axis free;
- *one rotation axis*: every axis is parallel (the second singular value of the stacked unit axes is
  below ``sin(1 deg)``), which leaves a rotation about that axis and a translation along it free.
  Below ``sin(5 deg)`` the answer is returned with a warning.

Inverted inputs: a hand pose given as base-to-hand (``T_hand_base``) where hand-to-base is expected
(``T_base_hand``), or the board pose given as ``T_target_cam``, keeps every motion pair screw
congruent (``B'_ij = G_i B_ij^-1 G_i^-1`` is a conjugate of ``B_ij^-1``, so it has the same angle and
the same translation along its axis) but the conjugating ``G_i`` changes with ``i``, so no single X
fits all motions. :func:`inversion_check` compares the fit of the inputs as given with the fit after
inverting the hand poses and raises if that is much better (the inverted motions and their rotation
logs come from the same batched product as the given ones, see
:func:`baselines.axxb.motions.motions_with_inverted_hand`, and the fit as given reuses the residuals
the diagnostics report). The data cannot say *which* stream is inverted: inverting both is
self-consistent (it solves for ``T_target_base`` instead of ``T_cam_hand``), so inverting the board
poses repairs the same inconsistency; and inverting the hand poses is the same as swapping
eye-in-hand and eye-to-hand. The message names all three causes, the
hand poses first (OpenCV's ``gripper2base`` / ``base2gripper`` is the usual mix-up).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from handeye_opt.errors import DegenerateMotionError, ValidationError
from handeye_opt.geometry import make_transform, rotation_angle, skew

from .motions import GateResult, Motions, Setup
from .solvers import park_rotation, rotation_logs, solve_translation

AXIS_SPREAD_ERROR = float(np.sin(np.deg2rad(1.0)))
AXIS_SPREAD_WARNING = float(np.sin(np.deg2rad(5.0)))
INVERSION_RATIO = 0.2
INCONSISTENT_RESIDUAL_DEG = 10.0
"""A median rotation residual of AX=XB beyond this (deg): the poses fit no X (board-pose noise gives tenths)."""
MILLIMETRE_HINT_M = 20.0
"""A median pose translation beyond this (m) looks like millimetres: no calibration rig is 20 m across."""
IMPLAUSIBLE_TRANSLATION_RESIDUAL_MM = 100.0
"""A median translation residual of AX=XB beyond this (mm) is no hand-eye calibration's noise: a unit mistake.

Measured medians (RMS): simulated sessions 0.16-0.30 mm (0.2-0.4), the high-noise one 1.2 mm (2.2);
real data: moveit's eye-to-hand samples 6.0 mm (6.6), ethz-asl's robot arm 5.0 mm (6.4), Tabb's DS1
(PnP on 88 images) 17 mm (21). The same sessions with the board poses in centimetres: 1.36-2.2 m on
the simulated ones (below the millimetre hint, their boards being 10-60 cm away), 31-38 m on the real
ones; in decimetres 125 mm-3.5 m. 100 mm is 5x the worst real session and 13x below the smallest
centimetre case.
"""


LARGE_RESIDUAL_DEG = 3.0
"""A median rotation residual of AX=XB beyond this (deg), below :data:`INCONSISTENT_RESIDUAL_DEG`, is warned
of: measured medians 0.09-0.14 deg on the simulated sessions, 0.42-1.01 deg with the high-noise sensor,
RMS 0.13-0.87 deg on the real data; rotation blocks transposed (row- against column-major) gave 5.9 deg
RMS and an answer 47 deg off."""
POORLY_DETERMINED_DEG = 1.0
"""A 1-sigma rotation uncertainty of X beyond this (deg) is warned of (:func:`rotation_uncertainty_deg`,
all pairs): on the first 3 views of an RCM session (hand rotations 1.7-3.6 deg) Park's answer was 11 deg
off, with no warning. Measured on calibration-rcm (seeds 0-5, 5, 10 and 40 views, both noise levels),
Park's error over this 1-sigma: median 0.87, 90th percentile 1.6; 40 views give 0.11-0.17 deg (low
noise) and 0.7-0.9 deg (high)."""
POORLY_DETERMINED_MM = 3.0
"""A 1-sigma translation uncertainty of X beyond this (mm) is warned of (:func:`translation_uncertainty_mm`,
all pairs). Measured on calibration-rcm (seeds 0-5, both noise levels): 40 views 0.18-0.26 mm (low noise)
and 1.1-1.6 mm (high); over 5, 10 and 40 views Park's error over it is a median 1.2 (90th percentile
2.1). On the real data 0.99 mm (moveit), 1.0 mm (ethz-asl) and 13 mm (Tabb's DS1, whose solvers land 41
mm apart and 46 mm from Tabb's result); 10 views with 3 mm of board noise give 3-5 mm, 5.6 mm off RMS."""


class InvertedPosesError(ValidationError):
    """The hand poses fit AX=XB far better inverted: base-to-hand given for hand-to-base, or another setup."""


@dataclass(frozen=True)
class MotionDiagnostics:
    """How the motions excite X and how well X fits them (JSON-ready through :meth:`to_dict`).

    Attributes
    ----------
    n_poses, n_motions, n_used : int
        Input poses, candidate motions, motions the solver used.
    n_too_small, n_near_half_turn, n_not_congruent, n_ransac_outliers : int
        Motions dropped by each gate.
    axis_singular_values : tuple of 3 float
        Singular values of the ``(K, 3)`` stack of the used hand rotation axes, divided by
        ``sqrt(K)`` (so between 0 and 1; ``1/sqrt(3)`` each for isotropic axes).
    axis_spread : float
        The smallest of them: 0 when all axes lie in one plane (fine for AX=XB, which needs two
        non-parallel axes; the second singular value tells that, see the module docstring).
    rotation_range_deg : tuple of 2 float
        Smallest and largest hand rotation angle among the used motions, degrees.
    residual_rotation_deg_rms, residual_rotation_deg_max : float
        Angle between ``A_k X`` and ``X B_k`` over the used motions, degrees.
    residual_translation_mm_rms, residual_translation_mm_max : float
        Distance between their translations, millimetres.
    pairs_used : tuple of (int, int)
        The pose index pairs ``(i, j)`` of the used motions.
    """

    n_poses: int
    n_motions: int
    n_used: int
    n_too_small: int
    n_near_half_turn: int
    n_not_congruent: int
    n_ransac_outliers: int
    axis_singular_values: tuple[float, float, float]
    axis_spread: float
    rotation_range_deg: tuple[float, float]
    residual_rotation_deg_rms: float
    residual_rotation_deg_max: float
    residual_translation_mm_rms: float
    residual_translation_mm_max: float
    pairs_used: tuple[tuple[int, int], ...]

    def to_dict(self) -> dict:
        """Plain JSON-serialisable values (tuples become lists)."""
        return asdict(self)


def summarise_motions(
    n_poses: int,
    n_motions: int,
    gates: GateResult,
    used: Motions,
    used_index: NDArray[np.intp] | None,
    n_ransac_outliers: int,
    singular_values: NDArray[np.float64],
    residuals: tuple[NDArray[np.float64], NDArray[np.float64]],
) -> MotionDiagnostics:
    """The diagnostics of a solve.

    Parameters
    ----------
    n_poses : int
        Input poses.
    n_motions : int
        Candidate motions before gating.
    gates : GateResult
        The gates applied to them.
    used : Motions
        The motions the solver used.
    used_index : ndarray of int (K_used,) or None
        Their positions among the candidates (None: all candidates were used).
    n_ransac_outliers : int
        Motions RANSAC dropped after the gates.
    singular_values : ndarray, shape (3,)
        :func:`axis_singular_values` of the used hand rotation axes.
    residuals : tuple of two ndarray (K_used,)
        :func:`motion_residuals` of X on the used motions (rad, m).
    """
    rot, trans = residuals
    n_used = len(used)
    angles = gates.screw_B.angle if used_index is None else gates.screw_B.angle[used_index]
    s0, s1, s2 = singular_values.tolist()
    n_too_small, n_near_half_turn = np.count_nonzero(gates.too_small), np.count_nonzero(gates.near_half_turn)
    n_not_congruent = (
        np.count_nonzero(gates.not_congruent & ~gates.too_small & ~gates.near_half_turn)
        if gates.not_congruent.any()
        else 0
    )
    angle_min, angle_max = angles.min().item(), angles.max().item()
    rot_ms, rot_max, trans_ms, trans_max = (
        (rot @ rot).item() / n_used,
        rot.max().item(),
        (trans @ trans).item() / n_used,
        trans.max().item(),
    )
    return MotionDiagnostics(
        n_poses=n_poses,
        n_motions=n_motions,
        n_used=n_used,
        n_too_small=int(n_too_small),
        n_near_half_turn=int(n_near_half_turn),
        n_not_congruent=int(n_not_congruent),
        n_ransac_outliers=n_ransac_outliers,
        axis_singular_values=(s0, s1, s2),
        axis_spread=s2,
        rotation_range_deg=(math.degrees(angle_min), math.degrees(angle_max)),
        residual_rotation_deg_rms=math.degrees(math.sqrt(rot_ms)),
        residual_rotation_deg_max=math.degrees(rot_max),
        residual_translation_mm_rms=1e3 * math.sqrt(trans_ms),
        residual_translation_mm_max=1e3 * trans_max,
        pairs_used=tuple(zip(used.i.tolist(), used.j.tolist(), strict=True)),
    )


def motion_residuals(
    A: NDArray[np.float64], B: NDArray[np.float64], X: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-motion residuals of ``A_k X = X B_k``: rotation angle (K,) rad and translation (K,) m."""
    return rotation_residuals(A, B, X[:3, :3]), translation_residuals(A, B, X)


def rotation_residuals(A: NDArray[np.float64], B: NDArray[np.float64], R_X: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation residuals (K,) rad of :func:`motion_residuals`, from the rotation ``R_X`` (3, 3) alone.

    The angle between ``R_A R_X`` and ``R_X R_B``: the rotation of X is all it depends on.
    """
    return rotation_angle(np.swapaxes(A[:, :3, :3] @ R_X, 1, 2) @ (R_X @ B[:, :3, :3]))


def translation_residuals(
    A: NDArray[np.float64], B: NDArray[np.float64], X: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The translation residuals (K,) m of :func:`motion_residuals`: ``|R_A t_X + t_A - R_X t_B - t_X|``."""
    R_X, t_X = X[:3, :3], X[:3, 3]
    gap = A[:, :3, :3] @ t_X + A[:, :3, 3] - B[:, :3, 3] @ R_X.T - t_X
    return np.sqrt((gap * gap).sum(axis=-1))


def unit_warnings(T_hand: NDArray[np.float64], T_cam_target: NDArray[np.float64], names: tuple[str, str]) -> list[str]:
    """The millimetre hint: a warning for each pose stack ``(N, 4, 4)`` whose median translation exceeds
    :data:`MILLIMETRE_HINT_M`; ``names`` are the two stacks' argument names."""
    translations = np.concatenate([T_hand[None, :, :3, 3], T_cam_target[None, :, :3, 3]])
    medians_m = median_rows(np.sqrt((translations * translations).sum(axis=-1))).tolist()
    warnings = []
    for name, median_m in zip(names, medians_m, strict=True):
        if median_m > MILLIMETRE_HINT_M:
            warnings.append(
                f"{name}: median translation {median_m:.4g} m looks like millimetres; convert to metres "
                "(residuals and thresholds in metres assume it)"
            )
    return warnings


def translation_residual_warnings(translation_residuals: NDArray[np.float64], names: tuple[str, str]) -> list[str]:
    """A warning if the median translation residual (m) of ``A_k X = X B_k`` over the used motions ``(K,)``
    exceeds :data:`IMPLAUSIBLE_TRANSLATION_RESIDUAL_MM`: one pose stack in another unit than the other
    (centimetres, which the millimetre hint does not catch); ``names`` are the two stacks' argument names."""
    median_mm = 1e3 * float(median_rows(translation_residuals[None])[0])
    if not median_mm > IMPLAUSIBLE_TRANSLATION_RESIDUAL_MM:
        return []
    return [
        f"the median translation residual of AX=XB is {median_mm:.4g} mm, implausible for a hand-eye calibration "
        f"(real sessions give at most tens of mm): check that {names[0]} and {names[1]} are both in metres "
        "(board poses in centimetres give this), and paired row by row"
    ]


def rotation_covariance(X: NDArray[np.float64], motions: Motions) -> NDArray[np.float64]:
    """The covariance ``(3, 3)`` rad^2 of X's rotation ``R_X Exp(delta)``, to first order, from the used
    ``motions``' rotations; infinite when undetermined.

    Their logs ``alpha_k = log R_A``, ``beta_k = log R_B`` satisfy ``alpha_k = R_X beta_k``;
    a perturbation ``R_X Exp(delta)`` changes the residual by ``R_X [beta_k]x delta``, so
    ``Cov(delta) = s^2 (sum_k |beta_k|^2 I - beta_k beta_k^T)^-1`` with ``s^2`` the residual variance per
    component across ``R_X beta_k`` (a residual along it is the angles' noise, which no rotation of X
    changes). Motions ``(i, j)`` that share poses (all pairs) are not independent: the covariance is
    inflated by the motions' count over the independent ones (poses used - 1).
    """
    alpha, beta = rotation_logs(motions.A, motions.B) if motions.logs is None else motions.logs
    K = len(beta)
    if K < 2:
        return np.full((3, 3), math.inf)
    predicted = beta @ X[:3, :3].T
    residual = alpha - predicted
    # only the residual across R_X beta_k tells of delta (along it, the rotation angles' noise): 2 per motion
    along = np.einsum("ki,ki->k", residual, predicted) / np.maximum(np.einsum("ki,ki->k", predicted, predicted), 1e-300)
    across = residual - along[:, None] * predicted
    variance = float((across * across).sum()) / (2 * K - 3)
    information = float((beta * beta).sum()) * np.eye(3) - beta.T @ beta
    if float(np.linalg.eigvalsh(information)[0]) <= 0.0:
        return np.full((3, 3), math.inf)
    return variance * _dependence_inflation(motions) * np.linalg.inv(information)


def rotation_uncertainty_deg(X: NDArray[np.float64], motions: Motions) -> float:
    """The largest 1-sigma (deg) of X's rotation (:func:`rotation_covariance`); inf when undetermined."""
    return _largest_sigma(rotation_covariance(X, motions), math.degrees(1.0))


def translation_uncertainty_mm(
    X: NDArray[np.float64],
    motions: Motions,
    translation_residuals: NDArray[np.float64],
    rotation_cov: NDArray[np.float64],
) -> float:
    """The largest 1-sigma (mm) of X's translation, to first order, as the two-step solvers find it.

    Given ``R_X``, ``t_X`` solves ``(R_A - I) t_X = R_X t_B - t_A`` in the least-squares sense, with the
    design ``C_k = R_A_k - I = R_X (R_B_k - I) R_X^T`` (the hand rotations, as
    :func:`~baselines.axxb.solvers.solve_translation` uses them). Its covariance is the gaps' variance per
    component ``s^2`` (``translation_residuals`` (K,) m, 3 per motion) times ``(sum_k C_k^T C_k)^-1``,
    inflated as the rotation's, plus ``R_X``'s uncertainty ``rotation_cov`` (3, 3) carried through
    ``R_X t_B``: ``G Cov(delta) G^T`` with ``G = -(sum C^T C)^-1 sum_k C_k^T R_X [t_B_k]x``. Inf when
    undetermined (rotations about one axis leave a translation along it free).
    """
    K = len(motions)
    R_X = X[:3, :3]
    if K < 2 or not np.isfinite(rotation_cov).all():
        return math.inf
    hand = motions.B[:, :3, :3] - np.eye(3)  # R_B - I
    normal = np.einsum("kji,kjl->il", hand, hand)  # sum (R_B - I)^T (R_B - I): R_X^T (sum C^T C) R_X
    if float(np.linalg.eigvalsh(normal)[0]) <= 1e-12 * K:
        return math.inf
    normal_inv = np.linalg.inv(normal)
    variance = float(translation_residuals @ translation_residuals) / (3 * K - 3)
    noise = variance * _dependence_inflation(motions) * normal_inv  # in the hand frame: rotate by R_X
    # sum_k C_k^T R_X [t_B]x = R_X sum_k (R_B - I)^T [t_B]x, so G = -R_X normal^-1 sum_k (R_B - I)^T [t_B]x
    G = -R_X @ normal_inv @ np.einsum("kji,kjl->il", hand, skew(motions.B[:, :3, 3]))
    covariance = R_X @ noise @ R_X.T + G @ rotation_cov @ G.T
    return _largest_sigma(covariance, 1e3)


def _dependence_inflation(motions: Motions) -> float:
    """The motions' count over the independent ones (poses used - 1), at least 1: all pairs share poses."""
    independent = max(len(np.union1d(motions.i, motions.j)) - 1, 1)
    return max(len(motions) / independent, 1.0)


def _largest_sigma(covariance: NDArray[np.float64], scale: float) -> float:
    """``scale`` times the square root of the largest eigenvalue of ``covariance``; inf if not finite."""
    if not np.isfinite(covariance).all():
        return math.inf
    return scale * math.sqrt(max(float(np.linalg.eigvalsh(covariance)[-1]), 0.0))


def poorly_determined_warning(
    X: NDArray[np.float64],
    used: Motions,
    translation_residuals: NDArray[np.float64] | None,
    diagnostics: MotionDiagnostics,
    ransac_outliers: int | None = None,
) -> str | None:
    """The warning when X's first-order 1-sigma exceeds :data:`POORLY_DETERMINED_DEG` in rotation or
    :data:`POORLY_DETERMINED_MM` in translation (all pairs), with the likely cause: small rotations, large
    translation residuals, or (with ``ransac_outliers``, the motions RANSAC dropped) the motions RANSAC
    left out. ``translation_residuals`` (K,) m of the ``used`` motions; None leaves the translation out
    (poses in another unit, which the unit hint says)."""
    rotation_cov = rotation_covariance(X, used)
    std_deg = _largest_sigma(rotation_cov, math.degrees(1.0))
    std_mm = 0.0
    if translation_residuals is not None:
        std_mm = translation_uncertainty_mm(X, used, translation_residuals, rotation_cov)
    if not (std_deg > POORLY_DETERMINED_DEG or std_mm > POORLY_DETERMINED_MM):
        return None
    largest_deg, residual_mm = diagnostics.rotation_range_deg[1], diagnostics.residual_translation_mm_rms
    if ransac_outliers is not None and ransac_outliers > len(used):
        # RANSAC keeping a few of many motions: the rest disagree, which more rotation would not mend
        advice = (
            f"RANSAC kept {len(used)} of {ransac_outliers + len(used)} motions: check the others' pairing and that "
            "the board stayed put"
        )
    elif std_deg > POORLY_DETERMINED_DEG:
        advice = "record larger rotations, tens of degrees about at least two axes"
    else:  # the rotation is fine: the translation residuals over the rotations' lever
        advice = (
            f"the motions' translations disagree by {residual_mm:.3g} mm RMS: check the hand's kinematics and "
            "the board poses, record larger rotations or more views, or refine X by the board's reprojection "
            "(refine_hand_eye)"
        )
    translation = f" and its translation's about {std_mm:.2g} mm" if translation_residuals is not None else ""
    return (
        f"X is poorly determined: its rotation's 1-sigma is about {std_deg:.2g} deg{translation} (first order, from "
        f"the {len(used)} motions' residuals and hand rotations of at most {largest_deg:.3g} deg); {advice}"
    )


def median_residual_deg(rotation_residuals: NDArray[np.float64]) -> float:
    """The median rotation residual (deg) of ``A_k X = X B_k`` over motions ``(K,)`` (rad)."""
    return math.degrees(float(median_rows(rotation_residuals[None])[0]))


def refuse_inconsistent(
    rotation_residuals: NDArray[np.float64], names: tuple[str, str], *, who: str = "", advice: str = ""
) -> float:
    """The median rotation residual (deg) of the used motions ``(K,)`` (rad); :class:`ValidationError` if it
    exceeds :data:`INCONSISTENT_RESIDUAL_DEG`, the poses fitting no X. ``names`` are the two pose stacks'
    argument names, ``who`` prefixes the message (``"rcm-adjoint: "``) and ``advice`` ends it."""
    median_deg = median_residual_deg(rotation_residuals)
    if median_deg > INCONSISTENT_RESIDUAL_DEG:
        raise ValidationError(
            f"{who}no hand-eye explains these poses: the median rotation residual of AX=XB is {median_deg:.3g} deg "
            f"over {len(rotation_residuals)} motions (board-pose noise gives tenths of a degree). Check that "
            f"{names[0]}[i] and {names[1]}[i] are from the same instant (pairing, time offset) and that the board "
            f"stayed put{advice}"
        )
    return median_deg


def large_residual_warning(median_deg: float, who: str = "") -> str | None:
    """The warning for a median rotation residual ``median_deg`` beyond :data:`LARGE_RESIDUAL_DEG` (X likely
    wrong, though not refused), prefixed with ``who``; None below it."""
    if not median_deg > LARGE_RESIDUAL_DEG:
        return None
    return (
        f"{who}the median rotation residual of AX=XB is {median_deg:.3g} deg, more than board-pose noise gives "
        "(tenths of a degree; about 1 with a noisy sensor): X is likely wrong. Check that the poses are paired in "
        "time, that the board stayed put, and that the rotation blocks are not transposed (row- against "
        "column-major)"
    )


def median_rows(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Medians ``(M,)`` of the rows of ``values`` ``(M, K)``, as ``np.median(values, axis=1)`` (NaN if ``K = 0``).

    The middle element (odd ``K``) or the mean of the two middle ones (even ``K``) of each sorted row:
    one sort for all rows instead of one ``np.median`` call per row.
    """
    if values.shape[-1] == 0:
        return np.full(values.shape[0], np.nan)
    ordered = np.sort(values, axis=-1)
    middle = values.shape[-1] // 2
    if values.shape[-1] % 2:
        return ordered[:, middle]
    return 0.5 * (ordered[:, middle - 1] + ordered[:, middle])


def axis_singular_values(axes: NDArray[np.float64]) -> NDArray[np.float64]:
    """Singular values (3,) of stacked unit rotation axes ``(K, 3)``, divided by ``sqrt(K)``."""
    if axes.shape[0] == 0:
        return np.zeros(3)
    s = np.linalg.svd(axes, compute_uv=False) / math.sqrt(axes.shape[0])
    return s if s.size == 3 else np.concatenate([s, np.zeros(3 - s.size)])


def check_excitation(
    motions: Motions,
    gates: GateResult,
    *,
    min_rotation_deg: float,
    singular_values: NDArray[np.float64] | None = None,
) -> list[str]:
    """Raise ``DegenerateMotionError`` if the gated motions cannot determine X; return warnings.

    Parameters
    ----------
    motions : Motions
        All candidate motions (before gating).
    gates : GateResult
        The gates applied to them.
    min_rotation_deg : float
        The rotation gate, quoted in messages.
    singular_values : ndarray, shape (3,), optional
        ``axis_singular_values`` of the kept hand axes, if the caller has them already.
    """
    n_used = int(np.count_nonzero(gates.keep))
    if len(motions) > 0 and gates.too_small.all():
        largest = float(np.rad2deg(gates.screw_B.angle.max()))
        raise DegenerateMotionError(
            f"pure translation: no hand motion rotates by {min_rotation_deg:g} deg or more (largest "
            f"{largest:.3g} deg), so the rotation of X is undetermined; add hand rotations about at least "
            "two non-parallel axes (tens of degrees each)"
        )
    if n_used < 2:
        raise DegenerateMotionError(
            f"fewer than two informative motions: {n_used} of {len(motions)} motions pass the gates "
            f"({int(gates.too_small.sum())} rotate less than {min_rotation_deg:g} deg, "
            f"{int(gates.near_half_turn.sum())} are near 180 deg, {int(gates.not_congruent.sum())} "
            "are not screw congruent); record more poses with rotations about at least two non-parallel axes"
        )
    s = axis_singular_values(gates.screw_B.axis[gates.keep]) if singular_values is None else singular_values
    if s[1] < AXIS_SPREAD_ERROR:
        raise DegenerateMotionError(
            f"one rotation axis: all {n_used} informative hand rotations are about parallel axes "
            f"(second axis singular value {s[1]:.2g} < {AXIS_SPREAD_ERROR:.2g}), so a rotation about that axis "
            "and a translation along it are undetermined; add rotations about a second, non-parallel axis"
        )
    warnings = []
    if s[1] < AXIS_SPREAD_WARNING:
        warnings.append(
            f"nearly one rotation axis: the hand rotation axes spread by about {np.rad2deg(np.arcsin(s[1])):.1f} "
            "deg only, so X is poorly determined about and along that axis; add rotations about another axis"
        )
    return warnings


def _fit_score(
    residuals: tuple[NDArray[np.float64], NDArray[np.float64]], length_m: float
) -> tuple[float, float, float]:
    """Median rotation (rad) and translation (m) residual over motions, and their unitless sum.

    ``residuals`` are :func:`motion_residuals` of some X; the translation is scaled by ``length_m``.
    """
    rot, trans = residuals
    rot_med, trans_med = median_rows(np.concatenate([rot[None], trans[None]])).tolist()
    return rot_med, trans_med, rot_med + trans_med / length_m


def _motion_length(*B: NDArray[np.float64]) -> float:
    """The larger median hand translation of the motion sets ``B`` (K, 4, 4), at least 1 mm (m)."""
    t = np.stack([b[:, :3, 3] for b in B])
    return max(float(median_rows(np.sqrt((t * t).sum(axis=-1))).max()), 1e-3)


def inversion_check(
    A: NDArray[np.float64],
    B: NDArray[np.float64],
    X: NDArray[np.float64],
    B_hand_inverted: NDArray[np.float64],
    setup: Setup | None,
    *,
    residuals: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    logs_hand_inverted: NDArray[np.float64] | None = None,
    hand: str = "T_base_hand",
    frame: str = "hand",
) -> None:
    """Raise :class:`InvertedPosesError` if inverting the hand poses fits AX=XB far better than the input.

    Parameters
    ----------
    A, B : ndarray, shape (K, 4, 4)
        The gated motions from the inputs as given.
    X : ndarray, shape (4, 4)
        The solution on them.
    B_hand_inverted : ndarray, shape (K, 4, 4)
        The same motions' ``B`` built with ``T_base_hand`` inverted (``A`` does not change).
    setup : str or None
        The setup, quoted in the message; ``None`` for a caller without a setup choice (the RCM solvers).
    residuals : tuple of two ndarray (K,), optional
        ``motion_residuals(A, B, X)``, if the caller has them already.
    logs_hand_inverted : ndarray, shape (2, K, 3), optional
        Rotation logs of ``A`` and ``B_hand_inverted`` (as ``Motions.logs``), if the caller has them.
    hand, frame : str
        The hand poses' argument name and the frame they place (``"T_base_ecm"``, ``"ECM"`` for the RCM
        solvers), for the message.

    Notes
    -----
    The fit is the median residual (robust to a minority of outlier motions); the inverted input is
    fitted with Park-Martin and wins when its score is below ``INVERSION_RATIO`` times the score of
    the input as given. The score is the median rotation residual plus a non-negative translation
    term, and the rotation residuals of ``A X = X B`` do not depend on the translation of X, so when
    the inverted fit's rotation term alone reaches the bar the inputs pass without solving for its
    translation (correct inputs miss their inverted fit by degrees). Adding a non-negative term to a
    float cannot make it smaller, so this is the full comparison's decision, not an approximation.
    """
    length = _motion_length(B, B_hand_inverted)
    given = _fit_score(motion_residuals(A, B, X) if residuals is None else residuals, length)
    bar = INVERSION_RATIO * given[2]
    logs = rotation_logs(A, B_hand_inverted) if logs_hand_inverted is None else logs_hand_inverted
    R_inverted = park_rotation(logs)
    rot_inverted = rotation_residuals(A, B_hand_inverted, R_inverted)
    if median_rows(rot_inverted[None])[0] >= bar:
        return
    X_inverted = make_transform(R_inverted, solve_translation(A, B_hand_inverted, R_inverted))
    trans_inverted = translation_residuals(A, B_hand_inverted, X_inverted)
    inverted = _fit_score((rot_inverted, trans_inverted), length)
    if inverted[2] < bar:
        opencv = (", OpenCV's gripper2base", " (base2gripper)") if frame == "hand" else ("", "")
        raise InvertedPosesError(
            f"inconsistent inputs, {hand} looks inverted: AX=XB fits with median residual "
            f"{np.rad2deg(given[0]):.3g} deg / {1e3 * given[1]:.3g} mm as given but {np.rad2deg(inverted[0]):.3g} deg"
            f" / {1e3 * inverted[1]:.3g} mm with {hand} inverted. Pass the {frame} pose in the base "
            f"({frame}-to-base{opencv[0]}), not base-to-{frame}{opencv[1]}; "
            + ("" if setup is None else f"or check setup (given {setup!r}); ")
            + f"or, if the {frame} poses are right, T_cam_target is camera-to-target where "
            "target-to-camera (OpenCV's target2cam) is expected"
        )
