"""Tsai-Lenz near a half turn: the conjugate solutions decide by fit, and near-half-turn motions keep their sign.

Two QA defects. (1) The dVRK camera is rolled about 180 degrees from the ECM, where Tsai's
``P' = tan(theta_X / 2) n_X`` is unbounded; a flip about the roll axis came back from
``pairs="consecutive"`` on noisy RCM sessions (155-179 deg off, no warning) because the conjugate
solutions that fix it were only looked at when the system's singular-value ratio was below 0.1, and there
it was 0.10-0.14. (2) With ``max_rotation_deg=180`` a motion whose camera rotation noise took past 180
deg has the opposite canonical quaternion sign to its hand motion, and Tsai's equation for it is wrong:
0.8-2.6 deg off silently, or refused as "no hand-eye explains these poses".

Tolerances come from the noise the data show: Park-Martin, which neither defect touches, is the
reference, and Tsai may be worse than Park by at most three standard errors of a mean over the ``K``
motions, ``3 r / sqrt(K)`` with ``r`` Park's RMS rotation residual (the per-motion noise the data
measure): 0.13-0.18 deg on the 190-motion scenes, 0.5-0.7 deg on the 39-motion RCM sessions. The
failures are degrees to a half turn; Tsai's excess over Park is at most 0.015 deg and 0.21 deg there
(over 20 and 40 seeds).
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines.axxb import calibrate_hand_eye
from baselines.axxb.motions import relative_motions
from baselines.axxb.solvers import _tsai_rotation, half_angle_sine_vector, solve_tsai
from baselines.axxb.synthetic import synthetic_scene
from handeye_opt.geometry import inverse, make_transform, rotation_error, se3_exp, so3_exp
from handeye_opt.sim import simulate


def _rcm_session(
    seed: int, n_views: int = 40, noise_rot_deg: float = 0.5, noise_trans_m: float = 2e-4
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``T_base_hand``, ``T_cam_target`` (N, 4, 4) and the true ``X = T_cam_hand`` of an RCM-like session.

    Like the simulator's ``calibration-rcm`` preset: the ECM pivots about its remote centre (yaw 8,
    pitch 6, roll 40 deg half-ranges, smooth in time, so consecutive motions are 1-10 deg and mostly
    roll), the camera is rolled 179 deg from the ECM (tilted by a few degrees), the board 0.1 m away.
    Board-pose noise 0.5 deg per axis is what PnP gave on the QA's noisy sessions (image_noise=16,
    blur_px=1.5: 0.7-0.85 deg RMS angle).
    """
    rng = np.random.default_rng(seed)
    time = np.linspace(0.0, 1.0, n_views)[:, None]
    yaw, pitch, roll = (
        np.deg2rad([8.0, 6.0, 40.0])
        * np.sin(2 * np.pi * rng.uniform(0.5, 1.5, 3) * time + rng.uniform(0, 2 * np.pi, 3))
    ).T
    R = so3_exp(yaw[:, None] * [0, 1, 0]) @ so3_exp(pitch[:, None] * [1, 0, 0]) @ so3_exp(roll[:, None] * [0, 0, 1])
    insertion = 0.08 + 0.02 * np.sin(2 * np.pi * rng.uniform(0.5, 1.5) * time[:, 0] + rng.uniform(0, 2 * np.pi))
    T_base_hand = make_transform(R, R @ np.array([0.0, 0.0, 1.0]) * insertion[:, None])
    R_X = so3_exp(np.deg2rad([0.0, 0.0, 179.0])) @ so3_exp(np.deg2rad(2.0) * np.r_[rng.standard_normal(2), 0.0])
    X = make_transform(R_X, 3e-3 * rng.standard_normal(3))
    board = make_transform(so3_exp(np.deg2rad(15.0) * np.r_[rng.standard_normal(2) / np.sqrt(2), 0.0]), [0, 0, 0.1])
    T_base_target = T_base_hand[n_views // 2] @ inverse(X) @ board
    noise = se3_exp(
        rng.standard_normal((n_views, 6)) * np.r_[np.full(3, np.deg2rad(noise_rot_deg)), np.full(3, noise_trans_m)]
    )
    return T_base_hand, X @ inverse(T_base_hand) @ T_base_target @ noise, X


def _errors_deg(T_base_hand, T_cam_target, X_true, **kwargs) -> tuple[float, float, float]:
    """Rotation errors (deg) of Tsai and Park against ``X_true``, and the allowed excess of Tsai's."""
    park = calibrate_hand_eye(T_base_hand, T_cam_target, "park", **kwargs)
    tsai = calibrate_hand_eye(T_base_hand, T_cam_target, "tsai", **kwargs)
    tolerance = 3.0 * park.diagnostics.residual_rotation_deg_rms / np.sqrt(park.diagnostics.n_used)
    return (
        float(np.degrees(rotation_error(tsai.X, X_true))),
        float(np.degrees(rotation_error(park.X, X_true))),
        tolerance,
    )


@pytest.mark.parametrize("seed", range(12))
def test_consecutive_pairs_of_a_noisy_rcm_session_are_not_flipped(seed: int) -> None:
    # before: 5 of these 12 seeds (0, 1, 5, 6, 8) came back 174-178 deg off, conditioning 0.10-0.21
    T_base_hand, T_cam_target, X = _rcm_session(seed)
    tsai, park, tolerance = _errors_deg(T_base_hand, T_cam_target, X, pairs="consecutive")
    assert tsai <= park + tolerance, (tsai, park, tolerance)


def test_the_qa_noisy_calibration_rcm_session() -> None:
    # the QA's high0.h5 (seed 0, image_noise=16, blur_px=1.5): tsai 179.4 deg off, park 1.68 deg
    session = simulate("calibration-rcm", seed=0, overrides={"calibration.image_noise": 16, "calibration.blur_px": 1.5})
    valid = session.target.valid
    tsai, park, tolerance = _errors_deg(
        session.T_base_ecm[valid], session.target.T_cam_target[valid], session.truth.T_cam_ecm[0], pairs="consecutive"
    )
    assert tsai <= park + tolerance, (tsai, park, tolerance)


@pytest.mark.parametrize("seed", range(10))
def test_motions_near_a_half_turn_are_solved_with_max_rotation_180(seed: int) -> None:
    # before: seed 1 raised "no hand-eye explains these poses" (median residual 26 deg), seeds 0, 5, 6,
    # 8 were 0.8-2.6 deg off where Park is 0.02-0.15 deg; each has 1-2 motions whose camera rotation
    # noise took past 180 deg (0.3 deg per axis of board-pose noise, hand motions up to 179.99 deg)
    scene = synthetic_scene(20, seed=seed, tilt_deg=100, noise_rot_deg=0.3, noise_trans_m=0.001)
    tsai, park, tolerance = _errors_deg(scene.T_base_hand, scene.T_cam_target, scene.X, max_rotation_deg=180.0)
    assert tsai <= park + tolerance, (tsai, park, tolerance)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
@pytest.mark.parametrize("pairs", ["all", "consecutive"])
def test_well_conditioned_data_keep_tsai_lenz_own_solution(setup: str, pairs: str) -> None:
    # the conjugates are always evaluated now; where none fits clearly better, the answer is Tsai-Lenz's
    # own least-squares solution (what OpenCV's Tsai computes), to rounding
    for seed in range(10):
        scene = synthetic_scene(15, setup, seed=seed, noise_rot_deg=0.2, noise_trans_m=1e-3, hand_noise_rot_deg=0.05)
        motions = relative_motions(scene.T_base_hand, scene.T_cam_target, setup, pairs)
        P_A, P_B = 2.0 * half_angle_sine_vector(motions.logs)
        own = _tsai_rotation(P_A, P_B)
        np.testing.assert_allclose(solve_tsai(motions.A, motions.B, motions.logs)[:3, :3], own, rtol=0, atol=1e-12)
