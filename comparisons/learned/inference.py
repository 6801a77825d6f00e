"""Running a trained network: frame by frame with the LSTM state carried (online), or over a whole sequence."""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import NDArray

from handeye_opt.geometry import inverse, matrix_from_rot6d, rot6d_from_matrix

from .camera_torch import project
from .checkpoint import TrainedModel
from .data import SequenceData, image_features, kinematic_features, sequence_tensors
from .geometry_torch import transform_points


def _as_T_cam_ecm(T_ecm_cam: torch.Tensor) -> NDArray[np.float64]:
    """float32 ``T_ecm_cam (..., 4, 4)`` to an exactly orthonormal float64 ``T_cam_ecm``."""
    T = T_ecm_cam.detach().to(torch.float64).numpy().copy()
    T[..., :3, :3] = matrix_from_rot6d(rot6d_from_matrix(T[..., :3, :3]))
    return inverse(T)


def _sigmoid(x: NDArray[np.float64]) -> NDArray[np.float64]:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def _T_cam_ecm_from_output(out: NDArray[np.float64]) -> NDArray[np.float64]:
    """The head's 9 outputs (6D rotation, translation of ``T_ecm_cam``) to ``T_cam_ecm (4, 4)``.

    Gram-Schmidt as :func:`handeye_opt.geometry.matrix_from_rot6d`, written for one vector (its batched
    version costs more than the network on a single frame).
    """
    a1, a2, t = out[:3], out[3:6], out[6:9]
    b1 = a1 / np.sqrt(a1 @ a1)
    u2 = a2 - (b1 @ a2) * b1
    b2 = u2 / np.sqrt(u2 @ u2)
    b3 = np.array([b1[1] * b2[2] - b1[2] * b2[1], b1[2] * b2[0] - b1[0] * b2[2], b1[0] * b2[1] - b1[1] * b2[0]])
    T_cam_ecm = np.eye(4)
    T_cam_ecm[:3, :3] = R_cam_ecm = np.stack([b1, b2, b3])  # rows of R_cam_ecm = columns of R_ecm_cam
    T_cam_ecm[:3, 3] = -R_cam_ecm @ t
    return T_cam_ecm


OUTLYING_SIGMAS = 10.0
"""An input this many training standard deviations from the training mean is outside what the network saw."""


class OnlinePredictor:
    """The network as a stream: :meth:`step` takes one frame, returns ``T_cam_ecm`` from frames up to it.

    The step is the network's forward pass for one frame written out in float64 numpy (LSTM gates
    ``i, f, g, o`` in torch's order, then the head), since torch's per-call overhead on a single frame
    is several times the arithmetic; it agrees with :func:`predict_sequence` (float32 torch) to float32
    rounding.
    """

    def __init__(self, model: TrainedModel) -> None:
        network = model.network.eval()
        self.config = model.config

        def array(tensor: torch.Tensor) -> NDArray[np.float64]:
            return tensor.detach().to(torch.float64).numpy().copy()

        self._mean = np.concatenate([array(network.image_mean), array(network.kinematics_mean)])
        self._inv_std = 1.0 / np.concatenate([array(network.image_std), array(network.kinematics_std)])
        self._lstm = [
            (
                array(getattr(network.lstm, f"weight_ih_l{k}")),
                array(getattr(network.lstm, f"weight_hh_l{k}")),
                array(getattr(network.lstm, f"bias_ih_l{k}")) + array(getattr(network.lstm, f"bias_hh_l{k}")),
            )
            for k in range(network.lstm.num_layers)
        ]
        linear = [m for m in network.head if isinstance(m, torch.nn.Linear)]
        self._head = [(array(m.weight), array(m.bias)) for m in linear]
        self._slope = self.config.leaky_slope
        self._hidden = network.lstm.hidden_size
        self._h = [np.zeros(self._hidden) for _ in self._lstm]
        self._c = [np.zeros(self._hidden) for _ in self._lstm]
        self.T_cam_ecm = np.reshape(np.asarray(self.config.nominal_T_cam_ecm, dtype=np.float64), (4, 4))
        self.frames_seen = 0
        self._outlying = 0.0

    def state(self) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]], NDArray[np.float64], int]:
        """The recurrent state (copies), for :meth:`restore` after a rejected step."""
        return [h.copy() for h in self._h], [c.copy() for c in self._c], self.T_cam_ecm.copy(), self.frames_seen

    def restore(
        self, state: tuple[list[NDArray[np.float64]], list[NDArray[np.float64]], NDArray[np.float64], int]
    ) -> None:
        """Return to a state taken with :meth:`state`."""
        h, c, self.T_cam_ecm, self.frames_seen = state
        self._h, self._c = [x.copy() for x in h], [x.copy() for x in c]

    def step(self, image: NDArray, T_ecm_psm: NDArray) -> NDArray[np.float64]:
        """Update with one frame: grayscale ``image (H, W)``, poses ``T_ecm_psm (P, 4, 4)`` of ``config.psms``.

        Returns the hand-eye ``T_cam_ecm (4, 4)`` after this frame (the previous one stays in
        :attr:`T_cam_ecm` until then, the nominal transform before the first frame).
        """
        features = np.concatenate([image_features(image, self.config.image_size), kinematic_features(T_ecm_psm)])
        x = (features - self._mean) * self._inv_std
        self._outlying += float(np.mean(np.abs(x) > OUTLYING_SIGMAS))
        n = self._hidden
        for k, (W_ih, W_hh, bias) in enumerate(self._lstm):
            gates = W_ih @ x + W_hh @ self._h[k] + bias
            ifo = _sigmoid(gates[np.r_[0 : 2 * n, 3 * n : 4 * n]])
            self._c[k] = ifo[n : 2 * n] * self._c[k] + ifo[:n] * np.tanh(gates[2 * n : 3 * n])
            self._h[k] = x = ifo[2 * n :] * np.tanh(self._c[k])
        for layer, (W, b) in enumerate(self._head):
            x = W @ x + b
            if layer < len(self._head) - 1:
                x = np.where(x > 0, x, self._slope * x)
        self.T_cam_ecm = _T_cam_ecm_from_output(x)
        self.frames_seen += 1
        return self.T_cam_ecm

    @property
    def outlying_fraction(self) -> float:
        """Mean share of a frame's inputs beyond :data:`OUTLYING_SIGMAS` of the training data (0 before a frame)."""
        return self._outlying / self.frames_seen if self.frames_seen else 0.0


def predict_sequence(model: TrainedModel, sequence: SequenceData) -> NDArray[np.float64]:
    """``T_cam_ecm (N, 4, 4)`` for every frame of a prepared sequence, each from the frames up to it."""
    tensors = sequence_tensors(sequence)
    with torch.inference_mode():
        T_ecm_cam, _ = model.network.eval()(tensors["images"], tensors["kinematics"])
    return _as_T_cam_ecm(T_ecm_cam[0])


def reprojection_px(T_cam_ecm: NDArray[np.float64], sequence: SequenceData) -> NDArray[np.float64]:
    """Per-detection reprojection error (px) of ``T_cam_ecm (N, 4, 4)`` on a sequence (raw kinematics).

    Returns a flat array over the detected (frame, keypoint) pairs in front of the camera.
    """
    T_ecm_psm = torch.from_numpy(sequence.T_ecm_psm.astype(np.float64))[:, sequence.keypoint_psm]
    T_cam_psm = torch.tensor(np.asarray(T_cam_ecm, dtype=np.float64))[:, None] @ T_ecm_psm
    points = transform_points(T_cam_psm, torch.from_numpy(sequence.offsets.astype(np.float64)))
    intrinsics = torch.from_numpy(sequence.intrinsics.astype(np.float64))
    pixels = project(points, intrinsics, torch.from_numpy(sequence.dist.astype(np.float64))).numpy()
    use = (sequence.weights > 0) & np.isfinite(pixels).all(axis=-1)
    return np.linalg.norm(pixels - sequence.pixels, axis=-1)[use]
