"""The remote centre of motion from ECM poses alone: the point fixed in the base that the ECM pivots about.

Pivot calibration: find ``p_base`` and ``c_ecm`` with ``T_base_ecm_i c_ecm = p_base`` for every view,
the linear least-squares problem ``[I, -R_i] [p_base; c_ecm] = t_i``. Under pure RCM rotations
``c_ecm`` is exactly the RCM in the ECM frame; insertion slides it along the shaft, and the answer is
then the point whose ECM-frame position varies least. Any point fixed in the base frame keeps the
fixed-point equations of :mod:`baselines.rcm.axis_fixed_point` true, so the answer is valid for any
motion (free 6-DoF arms too); the RCM is only the natural, best-observed choice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.axxb.motions import check_pose_stack
from handeye_opt.errors import ValidationError
from handeye_opt.geometry import inverse, transform_points


@dataclass(frozen=True)
class PivotPoint:
    """A point fixed in the base frame and where it lies in each ECM frame.

    Attributes
    ----------
    p_base : ndarray, shape (3,)
        The point in the base frame, metres.
    c_ecm : ndarray, shape (N, 3)
        The same point in the ECM frame of each view, ``T_base_ecm_i^-1 p_base``, metres.
    spread_mm : float
        RMS distance of ``c_ecm`` from its mean, millimetres (0 for pure RCM rotations; about the
        insertion range with insertion).
    """

    p_base: NDArray[np.float64]
    c_ecm: NDArray[np.float64]
    spread_mm: float


def pivot_point(T_base_ecm: ArrayLike) -> PivotPoint:
    """The ECM's pivot (its remote centre of motion) from poses ``(N, 4, 4)``.

    Without rotation the pivot is undetermined and ``lstsq``'s minimum-norm answer is returned; it
    is still fixed in the base frame, which is all the fixed-point equations need.

    Raises
    ------
    ValidationError
        ``T_base_ecm`` is not a stack of rigid transforms ``(N, 4, 4)`` with ``N >= 1``
        (``geometry.check_transforms``).
    """
    T_base_ecm = check_pose_stack(T_base_ecm, "T_base_ecm")
    if T_base_ecm.shape[0] == 0:
        raise ValidationError("T_base_ecm: no poses; the pivot needs poses that rotate about it (at least two)")
    n = T_base_ecm.shape[0]
    design = np.concatenate([np.tile(np.eye(3), (n, 1, 1)), -T_base_ecm[:, :3, :3]], axis=2).reshape(3 * n, 6)
    # centre the translations so the minimum-norm answer is the pivot nearest the ECM tips
    centroid = T_base_ecm[:, :3, 3].mean(axis=0)
    rhs = (T_base_ecm[:, :3, 3] - centroid).reshape(-1)
    solution = np.linalg.lstsq(design, rhs, rcond=1e-10)[0]
    p_base = solution[:3] + centroid
    c_ecm = transform_points(inverse(T_base_ecm), p_base)
    spread = float(np.sqrt(np.mean(np.sum((c_ecm - c_ecm.mean(axis=0)) ** 2, axis=1))))
    return PivotPoint(p_base=p_base, c_ecm=c_ecm, spread_mm=1e3 * spread)
