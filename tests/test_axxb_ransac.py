"""RANSAC over motions: outlier poses are rejected and X comes back within the noise."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.axxb import calibrate_hand_eye
from baselines.axxb.synthetic import synthetic_scene
from handeye_opt.errors import ValidationError
from handeye_opt.geometry import rotation_error, se3_exp, translation_error

NOISE = {"noise_rot_deg": 0.05, "noise_trans_m": 3e-4, "hand_noise_rot_deg": 0.02, "hand_noise_trans_m": 1e-4}
OUTLIERS = (3, 8, 14)


def _with_outliers(setup: str, seed: int):
    scene = synthetic_scene(20, setup, seed=seed, **NOISE)
    T_cam_target = scene.T_cam_target.copy()
    rng = np.random.default_rng(seed)
    for k in OUTLIERS:  # a wrong PnP solution: 15-30 deg and 5-10 cm off
        kick = np.r_[rng.uniform(0.26, 0.52) * rng.choice([-1, 1], 3), rng.uniform(0.05, 0.1) * rng.choice([-1, 1], 3)]
        T_cam_target[k] = T_cam_target[k] @ se3_exp(kick)
    return scene, T_cam_target


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
@pytest.mark.parametrize("method", ["park", "tsai", "daniilidis"])
def test_ransac_rejects_outlier_poses(method: str, setup: str) -> None:
    scene, T_cam_target = _with_outliers(setup, seed=1)
    clean = calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, method, setup).X
    robust = calibrate_hand_eye(scene.T_base_hand, T_cam_target, method, setup, ransac=True)

    # Tolerance from the noise: the clean solve's error is the noise floor; RANSAC drops the 54
    # motions touching outlier poses and keeps 136 of 190, so its error may be up to ~sqrt(190/136)
    # times larger; allow 3x plus 0.02 deg / 0.2 mm.
    clean_rot, clean_trans = rotation_error(clean, scene.X), translation_error(clean, scene.X)
    assert rotation_error(robust.X, scene.X) <= 3 * clean_rot + np.deg2rad(0.02)
    assert translation_error(robust.X, scene.X) <= 3 * clean_trans + 2e-4
    # ... where the plain solve does not get there, or (its median residual tens of degrees) refuses
    try:
        plain = calibrate_hand_eye(scene.T_base_hand, T_cam_target, method, setup).X
    except ValidationError as error:
        assert "no hand-eye explains these poses" in str(error) and "ransac=True" in str(error)
    else:
        assert rotation_error(plain, scene.X) > 5 * rotation_error(robust.X, scene.X)

    used = np.array(robust.diagnostics.pairs_used)
    assert not np.isin(used, OUTLIERS).any()
    assert robust.diagnostics.n_ransac_outliers >= 54


def test_ransac_is_seeded() -> None:
    scene, T_cam_target = _with_outliers("eye-in-hand", seed=2)
    a = calibrate_hand_eye(scene.T_base_hand, T_cam_target, ransac=True, seed=7)
    b = calibrate_hand_eye(scene.T_base_hand, T_cam_target, ransac=True, seed=7)
    assert np.array_equal(a.X, b.X)


def test_ransac_keeping_few_motions_names_their_disagreement_not_small_rotations(caplog):
    # views paired one off: RANSAC kept 84 of 780 motions and the warning said "record larger rotations",
    # though the hand rotations reached 80 deg
    from handeye_opt.sim.calibration import CalibrationConfig, simulate_calibration

    rec = simulate_calibration(CalibrationConfig(motion="rcm", n_views=40), seed=1, images=False)
    T_cam_target = rec.target.T_cam_target
    result = calibrate_hand_eye(rec.T_base_ecm[1:], T_cam_target[:-1], "park", ransac=True)
    poorly = [w for w in result.warnings if "poorly determined" in w]
    assert poorly and all("RANSAC kept 84 of 741" in w and "larger rotations" not in w for w in poorly), poorly
