"""Seeded synthetic hand-eye scenes with a known answer, for tests and benchmarks.

Board views are drawn first (the board faces the camera, tilted and rolled by up to a few tens of
degrees, ``distance_m`` away), then the hand poses follow from the true unknowns:

- eye-in-hand: ``T_base_hand_i = T_base_target T_cam_target_i^-1 X`` with ``X = T_cam_hand``;
- eye-to-hand: ``T_base_hand_i = X^-1 T_cam_target_i T_hand_target^-1`` with ``X = T_cam_base``.

Noise is a right-multiplied random twist, ``T exp([sigma_rot n_1, sigma_trans n_2])`` with standard
normal ``n``, on the board poses (PnP noise) and, separately, on the hand poses (kinematics noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from handeye_opt.errors import ParameterError
from handeye_opt.geometry import inverse, make_transform, se3_exp, so3_exp

from .motions import SETUPS, Setup


@dataclass(frozen=True)
class SyntheticScene:
    """Measured poses and the truth they came from.

    Attributes
    ----------
    T_base_hand, T_cam_target : ndarray, shape (N, 4, 4)
        Measured (noisy) hand and board poses, metres.
    T_cam_target_true : ndarray, shape (N, 4, 4)
        Noise-free board poses, metres.
    X : ndarray, shape (4, 4)
        The true ``T_cam_hand`` (eye-in-hand) or ``T_cam_base`` (eye-to-hand).
    Y : ndarray, shape (4, 4)
        The true ``T_base_target`` (eye-in-hand) or ``T_hand_target`` (eye-to-hand).
    """

    T_base_hand: NDArray[np.float64]
    T_cam_target: NDArray[np.float64]
    T_cam_target_true: NDArray[np.float64]
    X: NDArray[np.float64]
    Y: NDArray[np.float64]

    def inputs(self, inverted: str | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(T_base_hand, T_cam_target)``, with the ``"hand"`` or ``"target"`` poses inverted (a user's mix-up)."""
        if inverted not in (None, "hand", "target"):
            raise ParameterError(f"inverted={inverted!r}: expected None, 'hand' or 'target'")
        return (
            inverse(self.T_base_hand) if inverted == "hand" else self.T_base_hand,
            inverse(self.T_cam_target) if inverted == "target" else self.T_cam_target,
        )


def _noise(rng: np.random.Generator, n: int, rot_deg: float, trans_m: float) -> NDArray[np.float64]:
    scale = np.r_[np.full(3, np.deg2rad(rot_deg)), np.full(3, trans_m)]
    return se3_exp(rng.standard_normal((n, 6)) * scale)


def synthetic_scene(
    n_poses: int,
    setup: Setup = "eye-in-hand",
    *,
    seed: int = 0,
    distance_m: float = 0.6,
    tilt_deg: float = 30.0,
    noise_rot_deg: float = 0.0,
    noise_trans_m: float = 0.0,
    hand_noise_rot_deg: float = 0.0,
    hand_noise_trans_m: float = 0.0,
) -> SyntheticScene:
    """A seeded scene of ``n_poses`` board views; the same arguments give the same arrays.

    Parameters
    ----------
    n_poses : int
        Number of poses N.
    setup : {"eye-in-hand", "eye-to-hand"}
    seed : int
    distance_m : float
        Camera-to-board distance, metres.
    tilt_deg : float
        Standard deviation of the board tilt and roll about each camera axis, degrees.
    noise_rot_deg, noise_trans_m : float
        Standard deviation of the board-pose noise per axis (degrees, metres).
    hand_noise_rot_deg, hand_noise_trans_m : float
        Standard deviation of the hand-pose noise per axis (degrees, metres).
    """
    if setup not in SETUPS:
        raise ParameterError(f"setup={setup!r}: expected one of {SETUPS}")
    rng = np.random.default_rng(seed)
    R_view = so3_exp(rng.standard_normal((n_poses, 3)) * np.deg2rad(tilt_deg))
    t_view = np.c_[rng.uniform(-0.1, 0.1, (n_poses, 2)), distance_m + rng.uniform(-0.1, 0.1, n_poses)]
    T_cam_target_true = make_transform(R_view, t_view)
    X = se3_exp(np.r_[rng.standard_normal(3), 0.05 * rng.standard_normal(3)])
    if setup == "eye-in-hand":
        Y = se3_exp(np.r_[0.3 * rng.standard_normal(3), 0.5 * rng.standard_normal(3)])
        T_base_hand_true = Y @ inverse(T_cam_target_true) @ X
    else:
        X = se3_exp(np.r_[rng.standard_normal(3), 1.0 * rng.standard_normal(3)])
        Y = se3_exp(np.r_[rng.standard_normal(3), 0.05 * rng.standard_normal(3)])
        T_base_hand_true = inverse(X) @ T_cam_target_true @ inverse(Y)
    return SyntheticScene(
        T_base_hand=T_base_hand_true @ _noise(rng, n_poses, hand_noise_rot_deg, hand_noise_trans_m),
        T_cam_target=T_cam_target_true @ _noise(rng, n_poses, noise_rot_deg, noise_trans_m),
        T_cam_target_true=T_cam_target_true,
        X=X,
        Y=Y,
    )
