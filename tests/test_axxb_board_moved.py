"""A board that moved during the session: found by the views' change point in the translation residuals.

QA defect: a board sliding in its plane after view 20 of 40 moved every solver's X by 3.2x the slide (2 mm
gave 6.3 mm) with no warning: the rotation residual does not see a pure slide, and the translation
residual stayed at the size of kinematic errors on real data. The across/within ratio is scale-free:
1.03-1.66 without a change on the simulated sessions, 2.7-4.7 for a 1 mm slide (see MOVED_RATIO).
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines.axxb import calibrate_hand_eye
from baselines.axxb.board_moved import moved_board_split
from baselines.axxb.synthetic import synthetic_scene
from baselines.rcm import solve_rcm_adjoint, synthetic_rcm_scene
from handeye_opt.geometry import make_transform


def _slid(T_cam_target: np.ndarray, after: int, slide_m: np.ndarray) -> np.ndarray:
    """The board slid by ``slide_m`` (its own frame) from view ``after`` on."""
    T = T_cam_target.copy()
    T[after:] = T[after:] @ make_transform(np.eye(3), slide_m)
    return T


@pytest.mark.parametrize("seed", range(3))
def test_a_slid_board_is_named_with_the_view_and_a_still_one_is_not(seed):
    # 0.05 deg of board-pose noise at 0.6 m is 0.5 mm: a still board gives 1.08-1.22, 5 mm after view 20
    # 3.8-5.2 (2 mm 1.8-2.3, within the noise here; on the simulated RCM sessions 2 mm gave 5.4-9.3)
    scene = synthetic_scene(40, seed=seed, tilt_deg=40, noise_rot_deg=0.05, noise_trans_m=2e-4)
    still = calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, "park")
    assert not any("moved" in w for w in still.warnings), still.warnings
    assert moved_board_split(scene.T_base_hand, scene.T_cam_target) is None
    slid = _slid(scene.T_cam_target, 20, np.array([0.005, 0.0, 0.0]))
    result = calibrate_hand_eye(scene.T_base_hand, slid, "park")
    assert any("the board seems to have moved before view 20" in w for w in result.warnings), result.warnings


def test_rcm_sessions_are_checked_too():
    scene = synthetic_rcm_scene(30, seed=1, range_deg=15.0, noise_rot_deg=0.05, noise_trans_mm=0.2)
    assert not any("moved" in w for w in solve_rcm_adjoint(scene.T_base_ecm, scene.T_cam_target).warnings)
    slid = _slid(scene.T_cam_target, 12, np.array([0.0, 0.003, 0.0]))
    result = solve_rcm_adjoint(scene.T_base_ecm, slid)
    assert any("rcm-adjoint: the board seems to have moved before view 12" in w for w in result.warnings)


def test_few_views_are_not_tested():
    scene = synthetic_scene(7, seed=0, tilt_deg=40)
    assert moved_board_split(scene.T_base_hand, _slid(scene.T_cam_target, 3, np.array([0.01, 0, 0]))) is None
