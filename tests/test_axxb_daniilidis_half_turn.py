"""Daniilidis with motions near a half turn: each motion's dual quaternions keep the sign the solution agrees with.

QA defect: with ``max_rotation_deg=180`` a motion whose camera rotation noise took past 180 deg has the
opposite canonical quaternion sign to its hand motion, its rows ``a - b``, ``[a + b]x`` are built with the
wrong relative sign. Synthetic scenes of 20 poses, 100 deg tilt, 0.3 deg / 1 mm board-pose noise:
seeds 0, 1, 5, 6, 8 of the ten below have 1-2 such motions, and there Daniilidis was 0.07-0.82 deg and
2.2-5.2 mm off where Park is 0.02-0.15 deg and 0.5-1.6 mm (up to 0.67 deg and 3.9 mm worse).

Tolerances come from the noise the data show, as in ``tests/test_axxb_tsai_conjugate.py``: Park-Martin,
whose log rotations have no sign to choose, is the reference, and Daniilidis may be worse than Park by at
most three standard errors of a mean over the ``K`` motions, ``3 r / sqrt(K)`` with ``r`` Park's RMS
rotation (0.13-0.18 deg) or translation (1.2-1.7 mm) residual. Before the fix seeds 0 and 8 exceeded it
in rotation (by 0.18 and 0.54 deg) and all five in translation (by 0.04-2.4 mm, seed 5 the narrow
one); after it Daniilidis is at most 0.004 deg and 0.05 mm worse than Park on all ten.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines.axxb import calibrate_hand_eye
from baselines.axxb._quaternion import dual_vector_part, quat_from_rotvec, transform_from_dual_quat
from baselines.axxb.motions import relative_motions
from baselines.axxb.solvers import _daniilidis_dual_quat, solve_daniilidis
from baselines.axxb.synthetic import synthetic_scene
from handeye_opt.geometry import rotation_error, translation_error


def _canonical_sign_daniilidis(A: np.ndarray, B: np.ndarray, logs: np.ndarray) -> np.ndarray:
    """``X`` (4, 4) from the rows with the canonical sign on both A and B: the solver before the fix."""
    q = quat_from_rotvec(logs)
    dual_A, dual_B = dual_vector_part(np.stack([A[:, :3, 3], B[:, :3, 3]]), q)
    return transform_from_dual_quat(*_daniilidis_dual_quat(q[0, :, 1:], q[1, :, 1:], dual_A, dual_B))


def _opposite_signs(logs: np.ndarray, R_X: np.ndarray) -> np.ndarray:
    """Motions ``(K,)`` whose canonical quaternions of A and B disagree through ``R_X``: ``a . R_X b < 0``."""
    q = quat_from_rotvec(logs)
    return np.einsum("ki,ki->k", q[0, :, 1:], q[1, :, 1:] @ R_X.T) < 0.0


@pytest.mark.parametrize("seed", range(10))
def test_motions_near_a_half_turn_are_solved_with_max_rotation_180(seed: int) -> None:
    scene = synthetic_scene(20, seed=seed, tilt_deg=100, noise_rot_deg=0.3, noise_trans_m=0.001)
    park = calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, "park", max_rotation_deg=180.0)
    daniilidis = calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, "daniilidis", max_rotation_deg=180.0)
    root_k = np.sqrt(park.diagnostics.n_used)
    rotation_deg = [np.degrees(rotation_error(r.X, scene.X)) for r in (daniilidis, park)]
    translation_mm = [1e3 * translation_error(r.X, scene.X) for r in (daniilidis, park)]
    assert rotation_deg[0] <= rotation_deg[1] + 3.0 * park.diagnostics.residual_rotation_deg_rms / root_k, rotation_deg
    assert translation_mm[0] <= translation_mm[1] + 3.0 * park.diagnostics.residual_translation_mm_rms / root_k, (
        translation_mm
    )


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
@pytest.mark.parametrize("pairs", ["all", "consecutive"])
def test_sessions_without_sign_disagreements_are_unchanged(setup: str, pairs: str) -> None:
    # scenes of 30 deg tilt (mostly no motion within 10 deg of a half turn) and of 100 deg (7-17 such
    # motions with all pairs, 0-4 with consecutive ones), leaving out those where a motion's signs
    # disagree: the answer is the canonical-sign one, bit for bit
    compared = {"with": 0, "without": 0}
    for tilt_deg in (30, 100):
        for seed in range(10):
            scene = synthetic_scene(
                15, setup, seed=seed, tilt_deg=tilt_deg, noise_rot_deg=0.2, noise_trans_m=1e-3, hand_noise_rot_deg=0.05
            )
            motions = relative_motions(scene.T_base_hand, scene.T_cam_target, setup, pairs)
            if _opposite_signs(motions.logs, scene.X[:3, :3]).any():
                continue
            near_half_turn = np.linalg.norm(motions.logs, axis=-1).max() > np.radians(170.0)
            compared["with" if near_half_turn else "without"] += 1
            np.testing.assert_array_equal(
                solve_daniilidis(motions.A, motions.B, motions.logs),
                _canonical_sign_daniilidis(motions.A, motions.B, motions.logs),
            )
    assert compared["with"] >= 5 and compared["without"] >= 5, compared
