"""AX=XB input checks: degenerate motion, malformed arrays, inverted inputs, bad parameters."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.axxb import calibrate_hand_eye
from baselines.axxb.synthetic import synthetic_scene
from handeye_opt.errors import DegenerateMotionError, ParameterError, ValidationError
from handeye_opt.geometry import inverse, make_transform, se3_exp, so3_exp


def _scene_from_hand(T_base_hand: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Eye-in-hand board poses consistent with given hand poses."""
    rng = np.random.default_rng(seed)
    X = se3_exp(np.r_[rng.standard_normal(3), 0.05 * rng.standard_normal(3)])
    T_base_target = se3_exp(np.r_[0.3 * rng.standard_normal(3), 0.5 * rng.standard_normal(3)])
    return T_base_hand, X @ inverse(T_base_hand) @ T_base_target


def test_one_rotation_axis() -> None:
    rng = np.random.default_rng(1)
    angles = rng.uniform(-0.8, 0.8, 8)
    T_base_hand = make_transform(so3_exp(angles[:, None] * [0.0, 0.0, 1.0]), rng.uniform(-0.3, 0.3, (8, 3)))
    with pytest.raises(DegenerateMotionError, match="one rotation axis"):
        calibrate_hand_eye(*_scene_from_hand(T_base_hand))


def test_nearly_one_rotation_axis_warns() -> None:
    rng = np.random.default_rng(2)
    axes = np.c_[0.04 * rng.standard_normal((8, 2)), np.ones(8)]
    rotvec = axes / np.linalg.norm(axes, axis=1, keepdims=True) * rng.uniform(-0.8, 0.8, (8, 1))
    T_base_hand = make_transform(so3_exp(rotvec), rng.uniform(-0.3, 0.3, (8, 3)))
    result = calibrate_hand_eye(*_scene_from_hand(T_base_hand))
    assert any("nearly one rotation axis" in w for w in result.warnings)


def test_pure_translation() -> None:
    rng = np.random.default_rng(3)
    T_base_hand = make_transform(np.broadcast_to(so3_exp([0.2, 0.1, 0.3]), (6, 3, 3)), rng.uniform(-0.3, 0.3, (6, 3)))
    with pytest.raises(DegenerateMotionError, match="pure translation"):
        calibrate_hand_eye(*_scene_from_hand(T_base_hand))


@pytest.mark.parametrize("pairs", ["all", "consecutive"])
def test_fewer_than_two_informative_motions(pairs: str) -> None:
    scene = synthetic_scene(2, seed=4)
    with pytest.raises(DegenerateMotionError, match="fewer than two informative motions"):
        calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, pairs=pairs)


def test_no_poses() -> None:
    scene = synthetic_scene(3, seed=4)
    with pytest.raises(DegenerateMotionError, match="^no poses: AX=XB needs at least three poses"):
        calibrate_hand_eye(scene.T_base_hand[:0], scene.T_cam_target[:0])


def test_one_informative_motion_among_small_ones() -> None:
    rng = np.random.default_rng(5)
    rotvec = 0.002 * rng.standard_normal((6, 3))
    rotvec[5] = [0.0, 0.7, 0.0]
    T_base_hand = make_transform(so3_exp(rotvec), rng.uniform(-0.3, 0.3, (6, 3)))
    with pytest.raises(DegenerateMotionError, match="fewer than two informative motions"):
        calibrate_hand_eye(*_scene_from_hand(T_base_hand), pairs="consecutive")


@pytest.mark.parametrize(
    "corrupt, match",
    [
        (lambda T: T[:, :3, :], "shape"),
        (lambda T: T[0], "shape"),
        (lambda T: np.where(np.arange(T.size).reshape(T.shape) == 5, np.nan, T), "NaN"),
        (lambda T: T * np.r_[1.1, 1, 1, 1][None, :, None], "orthonormal"),
    ],
)
def test_malformed_arrays(corrupt, match: str) -> None:
    scene = synthetic_scene(6, seed=6)
    with pytest.raises(ValidationError, match=match):
        calibrate_hand_eye(corrupt(scene.T_base_hand), scene.T_cam_target)
    with pytest.raises(ValidationError, match=match):
        calibrate_hand_eye(scene.T_base_hand, corrupt(scene.T_cam_target))


def test_length_mismatch() -> None:
    scene = synthetic_scene(6, seed=7)
    with pytest.raises(ValidationError, match="paired"):
        calibrate_hand_eye(scene.T_base_hand[:5], scene.T_cam_target)


@pytest.mark.parametrize(
    "kwargs",
    [{"method": "nope"}, {"setup": "eye-on-hand"}, {"pairs": "some"}, {"min_rotation_deg": 10, "max_rotation_deg": 5}],
)
def test_bad_parameters(kwargs: dict) -> None:
    scene = synthetic_scene(6, seed=8)
    with pytest.raises(ParameterError):
        calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, **kwargs)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
@pytest.mark.parametrize("which", ["hand", "target"])
def test_inverted_inputs_are_caught(setup: str, which: str) -> None:
    scene = synthetic_scene(12, setup, seed=9, noise_rot_deg=0.1, noise_trans_m=5e-4)
    T_base_hand, T_cam_target = scene.inputs(inverted=which)
    with pytest.raises(ValidationError, match="looks inverted"):
        calibrate_hand_eye(T_base_hand, T_cam_target, "park", setup)


def test_wrong_setup_is_caught() -> None:
    scene = synthetic_scene(12, "eye-to-hand", seed=10)
    with pytest.raises(ValidationError, match="check setup"):
        calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, "tsai", "eye-in-hand")


@pytest.mark.parametrize("seed", range(5))
def test_noisy_correct_inputs_pass_the_inversion_check(seed: int) -> None:
    scene = synthetic_scene(8, seed=seed, noise_rot_deg=0.5, noise_trans_m=3e-3, hand_noise_rot_deg=0.1)
    calibrate_hand_eye(scene.T_base_hand, scene.T_cam_target, pairs="consecutive")


def test_millimetres_warn() -> None:
    scene = synthetic_scene(8, seed=12)
    T_base_hand, T_cam_target = scene.T_base_hand.copy(), scene.T_cam_target.copy()
    T_base_hand[:, :3, 3] *= 1e3
    T_cam_target[:, :3, 3] *= 1e3
    result = calibrate_hand_eye(T_base_hand, T_cam_target)
    assert any("millimetres" in w for w in result.warnings)
