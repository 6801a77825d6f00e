"""The ChArUco board: rendering through the distorted camera, OpenCV detection, PnP pose and its covariance."""

from __future__ import annotations

import numpy as np
import pytest

from handeye_opt.errors import ValidationError
from handeye_opt.geometry import make_transform, se3_log, so3_exp
from handeye_opt.sim.cameras import CAMERA_MODELS
from handeye_opt.sim.charuco import CharucoTarget, board_on_ray, pose_covariance

CAMERA = CAMERA_MODELS["dvrk-hd"]
VIEW = CAMERA.resized((640, 360))
TARGET = CharucoTarget((7, 5), 0.008, 0.006, "DICT_4X4_50")


def central_pose(distance_m: float = 0.1, tilt_deg: float = 15.0) -> np.ndarray:
    ray = np.append(VIEW.undistort_points(np.array([[319.5, 179.5]]), normalized=True)[0], 1.0)
    return board_on_ray(TARGET, ray, distance_m, np.radians(tilt_deg))


def poses(n: int, seed: int) -> list[np.ndarray]:
    """Board poses around the central view: turned up to 25 deg about the board centre and rolled."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        T = central_pose(rng.uniform(0.08, 0.12), rng.uniform(-20, 20))
        centre = T[:3, :3] @ TARGET.centre_target + T[:3, 3]
        turn = make_transform(so3_exp(rng.uniform(-0.4, 0.4, 3) * [1, 1, 1.5]), np.zeros(3))
        about = make_transform(np.eye(3), centre)
        out.append(about @ turn @ np.linalg.inv(about) @ T)
    return out


def test_pose_recovered_within_the_error_the_corner_noise_predicts() -> None:
    # The renderer is exact (inverse mapping through the camera's own distortion), so what separates
    # the detected corners from the projected true ones is the detector's localisation error on the
    # blurred, noisy, supersampled image. Measure it per view (sigma = RMS per coordinate), check it
    # is sub-pixel (< 0.3 px: ChArUco's cornerSubPix on sharp corners), then propagate it to the pose
    # with the PnP Jacobian, Sigma = sigma^2 (J^T J)^-1 (pose_covariance). The pose error's rotation and
    # translation parts are 3-D Gaussian to first order; |e| > 4 sqrt(trace) has probability < 1e-3.
    rng = np.random.default_rng(0)
    for T_true in poses(6, seed=1):
        image = TARGET.render(VIEW, T_true, rng=rng, noise=6.0, blur_px=1.0)  # the session defaults
        detection = TARGET.detect(image, VIEW, min_corners=6)
        assert detection.T_cam_target is not None and detection.n_corners >= 6
        true_px = VIEW.project(detection.corners_target @ T_true[:3, :3].T + T_true[:3, 3])
        sigma = float(np.sqrt(np.mean((detection.pixels - true_px) ** 2)))
        assert sigma < 0.3, f"corner localisation {sigma:.3f} px"
        covariance = pose_covariance(VIEW, T_true, detection.corners_target, max(sigma, 0.02))
        error = se3_log(detection.T_cam_target @ np.linalg.inv(T_true))  # left perturbation [omega, v]
        assert np.linalg.norm(error[:3]) < 4 * np.sqrt(np.trace(covariance[:3, :3]))
        # the left twist's v part is the camera-frame translation error up to omega x t, which the
        # covariance's translation block already contains (dp = -[p]x omega + v)
        assert np.linalg.norm(error[3:]) < 4 * np.sqrt(np.trace(covariance[3:, 3:]))
        # and the absolute figures the brief asks of a sub-pixel detector at 80-120 mm
        assert np.degrees(np.linalg.norm(error[:3])) < 0.2
        assert np.linalg.norm(detection.T_cam_target[:3, 3] - T_true[:3, 3]) < 0.5e-3


def test_pose_covariance_matches_monte_carlo_pnp() -> None:
    # the first-order covariance is the PnP estimator's: perturb exact corners by sigma and re-solve
    import cv2

    T_true = central_pose()
    corners = TARGET.corners_target
    sigma = 0.3
    predicted = pose_covariance(VIEW, T_true, corners, sigma)
    rng = np.random.default_rng(5)
    exact = VIEW.project(corners @ T_true[:3, :3].T + T_true[:3, 3])
    errors = []
    for _ in range(300):
        noisy = exact + rng.normal(0.0, sigma, exact.shape)
        _, rvec, tvec = cv2.solvePnP(corners, noisy, VIEW.K, VIEW.dist, flags=cv2.SOLVEPNP_IPPE)
        rvec, tvec = cv2.solvePnPRefineLM(corners, noisy, VIEW.K, VIEW.dist, rvec, tvec)
        T = make_transform(so3_exp(rvec.ravel()), tvec.ravel())
        errors.append(se3_log(T @ np.linalg.inv(T_true)))
    measured = np.cov(np.array(errors).T)
    # 300 samples: a variance is known to ~ sqrt(2/300) = 8 %; allow 25 % on the diagonal
    np.testing.assert_allclose(np.diag(measured), np.diag(predicted), rtol=0.25)


def test_board_out_of_view_gives_no_pose() -> None:
    behind = central_pose()
    behind[:3, 3] *= -1.0  # behind the camera
    aside = central_pose()
    aside[0, 3] += 0.5  # half a metre to the right
    for T in (behind, aside):
        detection = TARGET.detect(TARGET.render(VIEW, T, rng=np.random.default_rng(0)), VIEW)
        assert detection.T_cam_target is None and detection.n_corners == 0


def test_too_few_corners_gives_no_pose() -> None:
    image = TARGET.render(VIEW, central_pose(), rng=np.random.default_rng(0))
    full = TARGET.detect(image, VIEW)
    assert full.n_corners == TARGET.corners_target.shape[0]  # every inner corner of a 7x5 board: 24
    starved = TARGET.detect(image, VIEW, min_corners=full.n_corners + 1)
    assert starved.T_cam_target is None and starved.n_corners == full.n_corners


def test_render_is_deterministic_and_needs_an_rng_for_noise() -> None:
    T = central_pose()
    a = TARGET.render(VIEW, T, rng=np.random.default_rng(3))
    b = TARGET.render(VIEW, T, rng=np.random.default_rng(3))
    assert a.tobytes() == b.tobytes() and a.shape == (360, 640) and a.dtype == np.uint8
    with pytest.raises(ValidationError, match="needs an rng"):
        TARGET.render(VIEW, T)


def test_bad_boards_and_images_are_rejected() -> None:
    with pytest.raises(ValidationError, match="not an OpenCV ArUco dictionary"):
        CharucoTarget((7, 5), 0.01, 0.007, "DICT_NOPE")
    with pytest.raises(ValidationError, match="marker side"):
        CharucoTarget((7, 5), 0.01, 0.012)
    with pytest.raises(ValidationError, match="at least 2x2"):
        CharucoTarget((1, 5), 0.01, 0.007)
    with pytest.raises(ValidationError, match="camera.resized"):
        TARGET.detect(np.zeros((1080, 1920), np.uint8), VIEW)
    with pytest.raises(ValidationError, match=r"\(H, W\) uint8"):
        TARGET.detect(np.zeros((360, 640), np.float32), VIEW)
    with pytest.raises(ValidationError, match="do not determine the pose"):
        pose_covariance(VIEW, central_pose(), TARGET.corners_target[:3], 0.2)
