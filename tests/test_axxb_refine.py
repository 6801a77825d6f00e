"""Reprojection refinement of a closed-form hand-eye on a synthetic board scene."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from baselines.axxb import calibrate_hand_eye, refine_hand_eye
from baselines.axxb.real_data import board_poses_from_corners
from baselines.axxb.synthetic import synthetic_scene
from handeye_opt.camera import Camera
from handeye_opt.errors import ValidationError
from handeye_opt.geometry import rotation_error, transform_points, translation_error

CAMERA = Camera(K=np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]]), dist=np.zeros(5), image_size=(640, 480))
SIGMA_PX = 0.3


def _board() -> np.ndarray:
    grid = np.stack(np.meshgrid(np.arange(7) - 3.0, np.arange(5) - 2.0), axis=-1).reshape(-1, 2) * 0.03
    return np.c_[grid, np.zeros(len(grid))]


def _observe(setup: str, seed: int):
    scene = synthetic_scene(12, setup, seed=seed, tilt_deg=20)
    board = _board()
    rng = np.random.default_rng(seed)
    p_cam = transform_points(scene.T_cam_target_true[:, None], board[None])
    corners = CAMERA.project(p_cam.reshape(-1, 3)).reshape(12, -1, 2)
    return scene, board, corners + SIGMA_PX * rng.standard_normal(corners.shape)


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_refinement_reduces_reprojection_error(setup: str) -> None:
    scene, board, corners = _observe(setup, seed=4)
    T_cam_target = board_poses_from_corners(corners, board, CAMERA)
    closed_form = calibrate_hand_eye(scene.T_base_hand, T_cam_target, "park", setup)
    refined = refine_hand_eye(closed_form.X, scene.T_base_hand, T_cam_target, corners, board, CAMERA, setup)

    assert refined.rms_after_px < refined.rms_before_px
    # Exact kinematics and the right model: the residual is the corner noise, sqrt(2) sigma per corner
    # (SIGMA_PX per axis; only 12 of 840 degrees of freedom are fitted), 30 % margin for one draw.
    assert refined.rms_after_px < 1.3 * np.sqrt(2) * SIGMA_PX
    assert rotation_error(refined.X, scene.X) <= rotation_error(closed_form.X, scene.X) + np.deg2rad(0.01)
    assert translation_error(refined.X, scene.X) < 5e-3


def test_refinement_handles_missing_corners() -> None:
    scene, board, corners = _observe("eye-in-hand", seed=5)
    T_cam_target = board_poses_from_corners(corners, board, CAMERA)
    corners[2, :10] = np.nan
    X0 = calibrate_hand_eye(scene.T_base_hand, T_cam_target).X
    refined = refine_hand_eye(X0, scene.T_base_hand, T_cam_target, corners, board, CAMERA)
    assert refined.n_corners == corners.shape[0] * corners.shape[1] - 10


def test_refinement_rejects_bad_corner_shape() -> None:
    scene, board, corners = _observe("eye-in-hand", seed=6)
    with pytest.raises(ValidationError, match="corners_px"):
        refine_hand_eye(scene.X, scene.T_base_hand, scene.T_cam_target, corners[:, :5], board, CAMERA)


def test_numpy_projection_matches_opencv() -> None:
    # The refinement projects with Camera.project; check it against cv2.projectPoints on this scene.
    scene, board, _ = _observe("eye-in-hand", seed=7)
    T = scene.T_cam_target_true[0]
    ours = CAMERA.project(transform_points(T, board))
    theirs = cv2.projectPoints(board, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], CAMERA.K, CAMERA.dist)[0].reshape(-1, 2)
    assert np.abs(ours - theirs).max() < 1e-9


def test_a_camera_for_other_frames_is_warned_of_at_the_start() -> None:
    # corners found in frames half this camera's size: the start is hundreds of px off (737 px on the
    # simulated session, where the refinement came back 23 deg off at a plausible 8.7 px, with no warning)
    scene, board, corners = _observe("eye-in-hand", seed=4)
    T_cam_target = board_poses_from_corners(corners, board, CAMERA)
    X = calibrate_hand_eye(scene.T_base_hand, T_cam_target, "park").X
    doubled = Camera(CAMERA.K * np.array([[2.0], [2.0], [1.0]]), CAMERA.dist, (1280, 960))
    refined = refine_hand_eye(X, scene.T_base_hand, T_cam_target, corners, board, doubled)
    assert refined.rms_before_px > 100
    assert any("check that the camera (1280x960) is that of the images" in w for w in refined.warnings)
    assert refine_hand_eye(X, scene.T_base_hand, T_cam_target, corners, board, CAMERA).warnings == ()
