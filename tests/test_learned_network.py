"""Network sizes (the paper's 46x64, 64x64, 64x18), the online step against the torch pass, data windows."""

import numpy as np
import pytest
import torch
from learned_synthetic import recording_with_images

from comparisons.learned.checkpoint import TrainedModel
from comparisons.learned.config import TrainConfig
from comparisons.learned.data import normalisation, prepare, split_recordings, windows
from comparisons.learned.inference import OnlinePredictor, predict_sequence
from comparisons.learned.network import HandEyeNetwork
from comparisons.learned.train import torch_settings
from handeye_opt.errors import ValidationError


@pytest.fixture(scope="module")
def sequence():
    return prepare(recording_with_images(120, 3), TrainConfig(image_size=(16, 9)))


def random_network(config: TrainConfig, seq) -> HandEyeNetwork:
    """A network with every weight random (the zero-initialised output layers too), so outputs vary per frame."""
    torch.manual_seed(0)
    network = HandEyeNetwork(config, normalisation([seq]))
    with torch.no_grad():
        for p in network.parameters():
            p.normal_(0.0, 0.3)
        network.head[-1].bias[:6] += torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    return network.eval()


def test_robot_network_has_the_papers_sizes_for_two_psms_and_two_tips(sequence):
    network = HandEyeNetwork(TrainConfig(image_size=(16, 9)), normalisation([sequence]))
    shapes = [tuple(m.weight.shape[::-1]) for m in network.robot if isinstance(m, torch.nn.Linear)]
    assert shapes == [(46, 64), (64, 64), (64, 18)]
    head = [tuple(m.weight.shape[::-1]) for m in network.head if isinstance(m, torch.nn.Linear)]
    assert head == [(64, 128), (128, 64), (64, 9)]
    assert network.lstm.input_size == 16 * 9 + 24
    assert HandEyeNetwork(TrainConfig(method="lstm-fixed", image_size=(16, 9)), normalisation([sequence])).robot is None


def test_untrained_network_answers_the_nominal_hand_eye(sequence):
    config = TrainConfig(image_size=(16, 9))
    network = HandEyeNetwork(config, normalisation([sequence]))
    T = predict_sequence(TrainedModel(network), sequence)
    nominal = np.reshape(config.nominal_T_cam_ecm, (4, 4))
    np.testing.assert_allclose(T, np.broadcast_to(nominal, T.shape), atol=1e-7)  # float32 rounding of the bias


@pytest.mark.parametrize("layers", [1, 2])
def test_online_step_matches_the_torch_sequence_pass(sequence, layers):
    config = TrainConfig(image_size=(16, 9), hidden_size=12, lstm_layers=layers, head_sizes=(10, 8))
    model = TrainedModel(random_network(config, sequence))
    batch = predict_sequence(model, sequence)
    assert np.ptp(batch[:, :3, 3], axis=0).max() > 1e-3  # the outputs really vary from frame to frame
    rec = recording_with_images(120, 3)
    predictor = OnlinePredictor(model)
    T_ecm_psm = np.stack([rec.T_ecm_psm[p] for p in config.psms], axis=1)
    online = np.stack([predictor.step(rec.images[i], T_ecm_psm[i]) for i in range(rec.n_frames)])
    # float64 numpy against float32 torch over 120 recurrent steps: ~1e-6 relative
    np.testing.assert_allclose(online, batch, atol=2e-5)


def test_network_corrections_are_bounded_and_start_at_identity(sequence):
    config = TrainConfig(image_size=(16, 9))
    network = HandEyeNetwork(config, normalisation([sequence]))
    T_ecm_psm = torch.from_numpy(sequence.T_ecm_psm[None, :8])
    args = (
        torch.eye(4).expand(1, 8, 4, 4),
        torch.from_numpy(sequence.kinematics[None, :8]),
        T_ecm_psm,
        torch.zeros(1, 8, 2, 3),
        torch.zeros(1, 8, 2, 2),
    )
    assert torch.equal(network.correct_kinematics(*args), T_ecm_psm)
    with torch.no_grad():
        for p in network.robot.parameters():
            p.normal_(0.0, 10.0)  # saturate the tanh
    corrected = network.correct_kinematics(*args)
    delta = torch.linalg.inv(T_ecm_psm) @ corrected
    assert delta[..., :3, 3].abs().max() <= config.max_correction_m + 1e-7


def test_windows_and_splits_reject_too_short_recordings(sequence):
    assert windows([sequence], 32, 32).tolist() == [[0, 0], [0, 32], [0, 64]]
    with pytest.raises(ValidationError, match="sequence_length=500"):
        windows([sequence], 500, 1)
    with pytest.raises(ValidationError, match="too few"):
        split_recordings([recording_with_images(3, 1)], 0.2)


def test_torch_settings_are_restored():
    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    with torch_settings(1):
        assert torch.get_num_threads() == 1 and torch.are_deterministic_algorithms_enabled()
    assert torch.get_num_threads() == threads and torch.are_deterministic_algorithms_enabled() == deterministic


def test_image_pixels_that_barely_vary_are_scaled_by_the_floor(sequence):
    """A static camera's background varies by a fraction of a grey level; scaled by its own spread, a
    grey level of brightness on another recording would be tens of sigmas. The floor holds it to 1/4."""
    import dataclasses

    from comparisons.learned.data import IMAGE_STD_FLOOR

    images = sequence.images.copy()
    images[:, :2] = 100
    images[::50, 1] = 101  # a spread of 0.14 grey levels
    stats = normalisation([dataclasses.replace(sequence, images=images)])
    assert stats["image_std"][0] == stats["image_std"][1] == IMAGE_STD_FLOOR == 4.0
    assert (stats["image_std"] >= IMAGE_STD_FLOOR).all()
    spread = np.std(sequence.images[:, 2].astype(np.float64))
    assert spread > IMAGE_STD_FLOOR and np.isclose(stats["image_std"][2], spread)  # a varying pixel keeps its own
