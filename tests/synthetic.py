"""Seeded synthetic recordings with a known hand-eye, for tests that must not depend on the simulator."""

from __future__ import annotations

import numpy as np

from handeye_opt import Camera, Keypoint, Recording, Truth
from handeye_opt.geometry import compose, inverse, make_transform, se3_exp, so3_exp
from handeye_opt.sim.cameras import CAMERA_MODELS

DVRK_HD = CAMERA_MODELS["dvrk-hd"]
TIP_OFFSET = np.array([0.0, 0.0, 0.0102])
T_CAM_ECM = make_transform(so3_exp([0.02, -0.015, 3.12]), [0.004, -0.003, 0.006])


def smooth_walk(rng: np.random.Generator, n: int, scale: float, smooth: int = 40) -> np.ndarray:
    """A band-limited random curve ``(n, 3)`` with per-axis std about ``scale``."""
    raw = rng.normal(size=(n + 4 * smooth, 3))
    kernel = np.hanning(2 * smooth + 1)
    curve = np.stack([np.convolve(raw[:, k], kernel, mode="same") for k in range(3)], axis=1)[
        2 * smooth : 2 * smooth + n
    ]
    return curve / curve.std(axis=0) * scale


def synthetic_recording(
    n: int = 300,
    seed: int = 0,
    *,
    sigma_px: float = 2.5,
    outlier_rate: float = 0.0,
    miss_rate: float = 0.0,
    T_cam_ecm: np.ndarray = T_CAM_ECM,
    drift: np.ndarray | None = None,
    camera: Camera = DVRK_HD,
) -> Recording:
    """Two instruments whose tips sweep the view of a camera at a known ``T_cam_ecm``.

    Detection noise is ``sigma_px / sqrt(confidence)`` (confidence uniform in [0.5, 1]); outliers are
    uniform in the image; misses are NaN with confidence 0. ``drift`` (n, 6) twists perturb the truth
    per frame (``T_cam_ecm(t) = T_cam_ecm @ exp(drift[t])``).
    """
    rng = np.random.default_rng(seed)
    T_true = np.broadcast_to(T_cam_ecm, (n, 4, 4)).copy()
    if drift is not None:
        T_true = compose(T_true, se3_exp(drift))
    T_ecm_psm, keypoints, clean = {}, {}, {}
    for k, side in ((1, 1.0), (2, -1.0)):
        centre = np.array([side * 0.025, 0.0, 0.12]) + smooth_walk(rng, n, 0.012)
        rotvec = np.array([0.0, side * 0.6, 0.0]) + smooth_walk(rng, n, 0.4)
        # tip position in the camera frame -> the PSM frame in the ECM frame (nominal hand-eye)
        R_cam_psm = so3_exp(rotvec)
        p_tip_cam = centre
        t_cam_psm = p_tip_cam - np.einsum("nij,j->ni", R_cam_psm, TIP_OFFSET)
        T_cam_psm = make_transform(R_cam_psm, t_cam_psm)
        T = compose(inverse(T_true), T_cam_psm)
        name = f"psm{k}"
        T_ecm_psm[name] = T
        uv = camera.project(p_tip_cam)
        conf = rng.uniform(0.5, 1.0, n)
        noisy = uv + rng.normal(size=(n, 2)) * (sigma_px / np.sqrt(conf))[:, None]
        outlier = rng.uniform(size=n) < outlier_rate
        noisy[outlier] = rng.uniform([0, 0], camera.image_size, size=(int(outlier.sum()), 2))
        miss = (rng.uniform(size=n) < miss_rate) | ~camera.in_image(uv)
        noisy[miss] = np.nan
        conf[miss] = 0.0
        keypoints[f"{name}_tip"] = Keypoint(noisy, conf, name, TIP_OFFSET)
        clean[f"{name}_tip"] = uv
    return Recording(
        time=np.arange(n) / 30.0,
        camera=camera,
        T_ecm_psm=T_ecm_psm,
        keypoints=keypoints,
        truth=Truth(T_true, T_ecm_psm, clean),
        name=f"synthetic-{seed}",
        meta={"generator": "tests/synthetic.py", "seed": seed},
    )
