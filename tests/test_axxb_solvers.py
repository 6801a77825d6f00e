"""AX=XB solvers: exact on noise-free data, exact on OpenCV's regression poses, no worse than OpenCV with noise."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from baselines.axxb import METHODS, calibrate_hand_eye
from baselines.axxb.motions import relative_motions
from baselines.axxb.opencv_adapter import opencv_calibrate_hand_eye
from baselines.axxb.real_data import load_opencv_regression
from baselines.axxb.solvers import SOLVERS
from baselines.axxb.synthetic import synthetic_scene
from handeye_opt.errors import ValidationError
from handeye_opt.geometry import rotation_error, translation_error
from handeye_opt.sim import simulate

SETUPS = ("eye-in-hand", "eye-to-hand")
REAL = Path(__file__).resolve().parents[1].parent / "shared" / "datasets" / "real"
REGRESSION = REAL / "opencv_regression_24871" / "poses.json"


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("pairs", ["all", "consecutive"])
def test_noise_free_recovers_X(method: str, setup: str, pairs: str) -> None:
    scene = synthetic_scene(12, setup, seed=3)
    result = calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, method, setup, pairs=pairs)
    assert rotation_error(result.X, scene.X) < 1e-9
    assert translation_error(result.X, scene.X) < 1e-9
    assert result.diagnostics.residual_translation_mm_max < 1e-6
    assert result.method == method and result.setup == setup and result.warnings == ()


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("method", METHODS)
def test_opencv_adapter_matches_truth(method: str, setup: str) -> None:
    # The adapter is the reference for everything else: it must translate both setups correctly.
    scene = synthetic_scene(10, setup, seed=5)
    X = opencv_calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, method, setup)
    assert rotation_error(X, scene.X) < 1e-8
    assert translation_error(X, scene.X) < 1e-8


@pytest.mark.parametrize("method", METHODS)
def test_solvers_batch_sizes(method: str) -> None:
    scene = synthetic_scene(3, seed=11)
    motions = relative_motions(scene.T_base_hand, scene.T_cam_target)
    X = SOLVERS[method](motions.A[:2], motions.B[:2])
    assert X.shape == (4, 4)
    assert rotation_error(X, scene.X) < 1e-9


@pytest.fixture(scope="module")
def regression():
    if not REGRESSION.exists():
        pytest.skip(f"OpenCV regression poses not found at {REGRESSION} (the shared datasets are not checked out)")
    return load_opencv_regression(REGRESSION)


@pytest.mark.parametrize("max_rotation_deg", [170.0, 180.0])
@pytest.mark.parametrize("method", METHODS)
def test_opencv_regression_24871_exact(regression, method: str, max_rotation_deg: float) -> None:
    # 170: the 175.9-degree motion is gated out (OpenCV's fix); 180: it is kept and the canonical
    # quaternion sign makes it exact as well (the default, 179, keeps it too).
    # OpenCV's own tolerance: ||R - R_true||, ||t - t_true|| < 1e-12.
    result = calibrate_hand_eye(
        regression.T_base_hand, regression.T_cam_target, method, max_rotation_deg=max_rotation_deg
    )
    assert result.diagnostics.n_near_half_turn == (1 if max_rotation_deg < 180 else 0)
    assert np.linalg.norm(result.X[:3, :3] - regression.X_reference[:3, :3]) < 1e-12
    assert np.linalg.norm(result.X[:3, 3] - regression.X_reference[:3, 3]) < 1e-12


@pytest.mark.parametrize("setup", SETUPS)
@pytest.mark.parametrize("method", METHODS)
def test_noisy_no_worse_than_opencv(method: str, setup: str) -> None:
    # Same data for both: 20 seeds of 15 poses, 0.2 deg / 1 mm PnP noise, 0.05 deg / 0.2 mm hand noise.
    # Per seed the two answers share most of their error (same data), so medians over 20 seeds
    # compare the estimators, not the draws. 5 % covers the seed-to-seed spread of a median
    # over 20 draws of nearly identical estimators (Park/Horaud/Daniilidis are the same maths; Tsai and
    # our translation solve differ slightly); 1e-4 deg / 1e-3 mm is far below the noise.
    errors = []
    for seed in range(20):
        scene = synthetic_scene(
            15,
            setup,
            seed=seed,
            noise_rot_deg=0.2,
            noise_trans_m=1e-3,
            hand_noise_rot_deg=0.05,
            hand_noise_trans_m=2e-4,
        )
        ours = calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, method, setup).X
        reference = opencv_calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, method, setup)
        errors.append(
            [
                np.rad2deg(rotation_error(ours, scene.X)),
                np.rad2deg(rotation_error(reference, scene.X)),
                1e3 * translation_error(ours, scene.X),
                1e3 * translation_error(reference, scene.X),
            ]
        )
    rot_ours, rot_cv, trans_ours, trans_cv = np.median(errors, axis=0)
    assert rot_ours <= 1.05 * rot_cv + 1e-4
    assert trans_ours <= 1.05 * trans_cv + 1e-3


def test_result_to_dict_is_json() -> None:
    import json

    scene = synthetic_scene(6, seed=2)
    result = calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target)
    data = json.loads(json.dumps(result.to_dict()))
    assert np.allclose(data["X"], result.X)
    assert data["diagnostics"]["n_used"] == result.diagnostics.n_used
    assert data["diagnostics"]["n_motions"] == 15


@pytest.mark.parametrize("seed", [0, 1])
def test_tsai_near_a_half_turn_hand_eye_matches_park(seed: int) -> None:
    # the dVRK camera is rolled ~180 deg from the ECM, where Tsai's 2 tan(theta / 2) parameter is singular:
    # OpenCV's Tsai is 1-2.4 deg off on these RCM sessions where Park is 0.1 deg (and ours was 116 deg off
    # on consecutive pairs before its half-turn conjugates)
    session = simulate("calibration-rcm", seed=seed)
    valid = session.target.valid
    T_base_ecm, T_cam_target = session.T_base_ecm[valid], session.target.T_cam_target[valid]
    truth = session.truth.T_cam_ecm[0]

    def error_deg(X: np.ndarray) -> float:
        return float(np.degrees(rotation_error(X, truth)))

    park = {}
    for pairs in ("all", "consecutive"):
        park[pairs] = error_deg(calibrate_hand_eye(T_base_ecm, T_cam_target, "park", pairs=pairs).X)
        tsai = error_deg(calibrate_hand_eye(T_base_ecm, T_cam_target, "tsai", pairs=pairs).X)
        assert tsai < 1.5 * park[pairs] + 0.05, (pairs, tsai, park[pairs])
    assert error_deg(opencv_calibrate_hand_eye(T_base_ecm, T_cam_target, "tsai")) > 5 * park["all"]  # all pairs


def test_poses_that_do_not_pair_are_refused_not_solved() -> None:
    # board poses shuffled against the hand poses: every solver returned some X (tsai 179 deg off) with
    # only an INFO line; the median residual says no X is an answer
    scene = synthetic_scene(12, seed=4, noise_rot_deg=0.1, noise_trans_m=5e-4)
    shuffled = scene.T_cam_target[np.random.default_rng(0).permutation(12)]
    for method in METHODS:
        with pytest.raises(ValidationError, match=r"no hand-eye explains these poses: .* residual of AX=XB is"):
            calibrate_hand_eye(scene.T_base_hand, shuffled, method)
