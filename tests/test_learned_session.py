"""The lstm live session's checks of each frame: PSM poses, images, and time stepping back."""

import dataclasses
import logging
import warnings

import numpy as np
import pytest
import torch
from learned_synthetic import recording_with_images

from comparisons.learned import TrainConfig, save_model
from comparisons.learned.checkpoint import TrainedModel, camera_signature
from comparisons.learned.data import normalisation, prepare
from comparisons.learned.network import HandEyeNetwork
from handeye_opt import get_method
from handeye_opt.errors import ValidationError
from handeye_opt.methods.base import StreamSpec

IMAGE_SIZE = (64, 36)
"""The recordings' frames (width, height) px; the network sees them resized to 16 x 9."""


@pytest.fixture(scope="module")
def rec():
    return recording_with_images(60, 1, image_size=IMAGE_SIZE)


@pytest.fixture(scope="module")
def model_file(rec, tmp_path_factory):
    """An untrained tiny network whose head's last layer is random (not zero), so its output moves with
    every step; built directly, no training: these tests probe the session, not the learning."""
    config = TrainConfig(method="lstm", hidden_size=8, head_sizes=(8, 8), robot_sizes=(8, 8), image_size=(16, 9))
    torch.manual_seed(0)
    network = HandEyeNetwork(config, normalisation([prepare(rec, config)]))
    with torch.no_grad():
        network.head[-1].weight.normal_(0.0, 0.05)
    model = TrainedModel(network, cameras=[camera_signature(rec.camera)])
    return str(save_model(model, tmp_path_factory.mktemp("model") / "lstm.pt"))


@pytest.fixture()
def frames(rec):
    return list(rec.frames(images=True))


def open_session(rec, model_file, **changes):
    spec = dataclasses.replace(StreamSpec.from_recording(rec), **changes)
    return get_method("lstm").open_session(spec, model=model_file)


def test_a_frame_without_a_psm_names_it_and_the_frame(rec, model_file, frames):
    session = open_session(rec, model_file)
    session.update(frames[0])
    frame = dataclasses.replace(frames[1], T_ecm_psm={"psm1": frames[1].T_ecm_psm["psm1"]})
    with pytest.raises(ValidationError, match=r"frame 1: no T_ecm_psm for 'psm2' \(the frame has psm1\)"):
        session.update(frame)
    renamed = dataclasses.replace(frames[1], T_ecm_psm={k.upper(): v for k, v in frames[1].T_ecm_psm.items()})
    with pytest.raises(ValidationError, match=r"frame 1: no T_ecm_psm for 'psm1' \(the frame has PSM1, PSM2\)"):
        session.update(renamed)
    with pytest.raises(ValidationError, match=r"update takes a handeye_opt.Frame, not NoneType"):
        session.update(None)


def test_a_pose_of_another_shape_is_refused(rec, model_file, frames):
    session = open_session(rec, model_file)
    frame = dataclasses.replace(frames[0], T_ecm_psm={k: v[:3] for k, v in frames[0].T_ecm_psm.items()})
    with pytest.raises(ValidationError, match=r"frame 0: T_ecm_psm\['psm1'\] shape \(3, 4\), expected \(4, 4\)"):
        session.update(frame)


def scaled(frame, rotation=1.0, translation=1.0):
    T_ecm_psm = {}
    for psm, T in frame.T_ecm_psm.items():
        T = T.copy()
        T[:3, :3] *= rotation
        T[:3, 3] *= translation
        T_ecm_psm[psm] = T
    return dataclasses.replace(frame, T_ecm_psm=T_ecm_psm)


def test_the_first_poses_in_millimetres_or_not_rigid_are_refused(rec, model_file, frames):
    with pytest.raises(ValidationError, match=r"frame 0: T_ecm_psm\['psm1'\]: median translation .*millimetres"):
        open_session(rec, model_file).update(scaled(frames[0], translation=1e3))
    with pytest.raises(ValidationError, match=r"frame 0: T_ecm_psm\['psm1'\]: rotation is not orthonormal"):
        open_session(rec, model_file).update(scaled(frames[0], rotation=3.0))


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (np.zeros((10, 10), np.uint8), r"frame 3: image 10x10 px, but the stream's images are 64x36 px"),
        (np.zeros((36, 64), np.float64), r"frame 3: image dtype float64, expected uint8 grey levels"),
        (np.full((36, 64), np.nan), r"frame 3: image dtype float64, expected uint8"),
        (np.zeros((36, 64, 4), np.uint8), r"frame 3: image shape \(36, 64, 4\), expected \(H, W\) grayscale"),
    ],
    ids=["10x10", "float", "nan", "4 channels"],
)
def test_an_image_unlike_the_stream_s_is_refused(rec, model_file, frames, image, message):
    session = open_session(rec, model_file)
    for frame in frames[:3]:
        session.update(frame)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a NaN image must not reach a cast
        with pytest.raises(ValidationError, match=message):
            session.update(dataclasses.replace(frames[3], image=image))


def test_without_an_image_size_in_the_spec_the_first_image_sets_it(rec, model_file, frames):
    session = open_session(rec, model_file, image_size=None)
    session.update(frames[0])
    with pytest.raises(ValidationError, match=r"frame 1: image 32x18 px, but the stream's images are 64x36 px"):
        session.update(dataclasses.replace(frames[1], image=frames[1].image[::2, ::2]))


def test_a_float_image_in_the_first_frame_is_refused_before_any_resize(rec, model_file, frames):
    session = open_session(rec, model_file)
    with pytest.raises(ValidationError, match=r"frame 0: image dtype float64, .*astype\(np\.uint8\)"):
        session.update(dataclasses.replace(frames[0], image=frames[0].image / 255.0))


def test_a_clock_stepping_back_is_counted_and_the_stream_continues(rec, model_file, frames, caplog):
    """Time going back (a clock step, a restarted publisher) or repeating does not freeze the estimate: the
    network steps on frame order, so each such frame is used, counted, and warned of once."""
    reference = open_session(rec, model_file)
    expected = [reference.update(frame).T_cam_ecm for frame in frames]
    session = open_session(rec, model_file)
    with caplog.at_level(logging.WARNING):
        outputs = [session.update(frame) for frame in frames[:20]]
        outputs += [session.update(dataclasses.replace(f, time=f.time - 5.0)) for f in frames[20:40]]
        outputs += [session.update(dataclasses.replace(frames[40], time=frames[40].time - 5.0 - 1 / 30))]  # repeat
    diagnostics = session.diagnostics()
    assert diagnostics["times_not_increasing"] == 2 and diagnostics["frames"] == 41
    np.testing.assert_array_equal([o.T_cam_ecm for o in outputs[:40]], expected[:40])
    assert not np.array_equal(outputs[-1].T_cam_ecm, outputs[-2].T_cam_ecm)  # still stepping
    assert caplog.text.count("does not advance") == 1
    assert "frame 20: time" in caplog.text and "times_not_increasing" in caplog.text
