"""Did the board move during the session? A change point in the views, found by the translation residuals.

A board that slides between views ``k - 1`` and ``k`` leaves every motion within the views before ``k``,
and every motion within those from ``k`` on, consistent with the true X; only the motions across ``k``
are wrong. AX=XB then absorbs the slide into X (3.2 times the slide in translation on the simulated RCM
sessions), its rotation residual barely moves, and its translation residual is of the order of
kinematic errors elsewhere. So for each split ``k`` X is solved (Park) from the motions within the two
parts alone, and the motions across are scored under it: their RMS translation residual over that of
the motions within is about 1 without a change, and grows with the slide.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .diagnostics import translation_residuals
from .motions import Setup, relative_motions
from .solvers import solve_park

MOVED_RATIO = 3.0
"""Across/within translation-residual ratio beyond which the board is said to have moved. The largest
ratio over the splits: 1.03-1.66 on simulated sessions without a change (calibration-rcm and -free,
seeds 1-3), 1.13-1.48 on the real moveit, ethz-asl and Tabb sessions, 2.6 on views paired one off
(another fault, which the residual warning names without RANSAC); a slide of 1 mm after view 20 of 40
gave 2.7-4.7, 2 mm 5.4-9.3, 5 mm 14-23."""
MAX_VIEWS = 60
"""Sessions of more views are checked on this many, evenly spaced (a split between two of them still
shows); the check solves X once per split, on all pairs of the views."""
MIN_SIDE = 4
"""Views on each side of a split, at least."""


def moved_board_split(
    T_base_hand: NDArray[np.float64], T_cam_target: NDArray[np.float64], setup: Setup = "eye-in-hand"
) -> tuple[int, float] | None:
    """The view ``k`` (index into the poses ``(N, 4, 4)``) before which the board seems to have moved and
    the across/within ratio there, if that ratio exceeds :data:`MOVED_RATIO`; else None (also for fewer
    than ``2 MIN_SIDE`` views)."""
    n = T_base_hand.shape[0]
    views = np.unique(np.linspace(0, n - 1, min(n, MAX_VIEWS)).round().astype(int))
    if len(views) < 2 * MIN_SIDE:
        return None
    motions = relative_motions(T_base_hand[views], T_cam_target[views], setup, "all")
    best_ratio, best_split = 0.0, 0
    for split in range(MIN_SIDE, len(views) - MIN_SIDE + 1):
        across = (motions.i < split) != (motions.j < split)
        within_parts = motions.subset(~across)  # with their rotation logs, taken once for all splits
        try:
            X = solve_park(within_parts.A, within_parts.B, within_parts.logs)
        except (np.linalg.LinAlgError, ValueError):  # a part without two rotation axes: no X from it
            continue
        residual = translation_residuals(motions.A, motions.B, X)
        within = math.sqrt(float(np.mean(residual[~across] ** 2)))
        ratio = math.sqrt(float(np.mean(residual[across] ** 2))) / within if within > 0 else 0.0
        if ratio > best_ratio:
            best_ratio, best_split = ratio, split
    return (int(views[best_split]), best_ratio) if best_ratio > MOVED_RATIO else None


def moved_board_warning(
    T_base_hand: NDArray[np.float64], T_cam_target: NDArray[np.float64], setup: Setup, who: str = ""
) -> str | None:
    """The warning for a board that seems to have moved (:func:`moved_board_split`), prefixed with ``who``."""
    found = moved_board_split(T_base_hand, T_cam_target, setup)
    if found is None:
        return None
    view, ratio = found
    return (
        f"{who}the board seems to have moved before view {view}: the motions across it fit a hand-eye solved from "
        f"the views on either side {ratio:.1f}x worse in translation than the motions within them (about 1x "
        f"when nothing moves), so X is likely off by millimetres. Re-record with the board fixed, or solve the "
        f"views on one side (poses[:{view}] or poses[{view}:])"
    )
