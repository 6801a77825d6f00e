"""The learned mode's QA findings (s15): resume digest, per-recording refusals, settings, outputs, model files."""

import dataclasses
import sys

import numpy as np
import pytest
import torch
from learned_synthetic import TINY_SETS, recording_with_images

from comparisons.learned import CheckpointError, TrainConfig, load_model, save_model, train
from comparisons.learned.checkpoint import _digest
from comparisons.learned.data import prepare, windows
from handeye_opt import save_recording, solve
from handeye_opt.cli.main import main
from handeye_opt.errors import DegenerateMotionError, ParameterError, ValidationError

TINY = dict(hidden_size=8, head_sizes=(16, 8), robot_sizes=(16, 16), image_size=(8, 6), sequence_length=8, stride=8)
Z_FLIPPED = (1.0, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1)
"""A hand-eye convention that puts every point of the scene behind the camera."""


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def without_detections(rec):
    return dataclasses.replace(
        rec,
        keypoints={
            k: dataclasses.replace(kp, confidence=np.zeros_like(kp.confidence)) for k, kp in rec.keypoints.items()
        },
    )


@pytest.fixture(scope="module")
def recs():
    return recording_with_images(80, 1), recording_with_images(60, 5)


@pytest.fixture(scope="module")
def paths(recs, tmp_path_factory):
    folder = tmp_path_factory.mktemp("qa")
    return {
        "good": str(save_recording(recs[0], folder / "good.h5")),
        "val": str(save_recording(recs[1], folder / "val.h5")),
        "short": str(save_recording(recs[0][:6], folder / "short.h5")),
        "nodet": str(save_recording(without_detections(recs[1]), folder / "nodet.h5")),
    }


@pytest.fixture(scope="module")
def model_file(recs, tmp_path_factory):
    model = train(TrainConfig(method="lstm", epochs=1, **TINY), [recs[0]], [recs[1]], progress=False)
    return save_model(model, tmp_path_factory.mktemp("model") / "lstm.pt")


def _camera_scaled(rec):
    K = rec.camera.K.copy()
    K[0, 0] *= 1.3
    K[1, 1] *= 1.3
    return dataclasses.replace(rec, camera=dataclasses.replace(rec.camera, K=K))


def _distorted(rec):
    return dataclasses.replace(rec, camera=dataclasses.replace(rec.camera, dist=rec.camera.dist + 0.01))


def _tips_moved(rec):
    moved = {k: dataclasses.replace(kp, offset=kp.offset + 0.01) for k, kp in rec.keypoints.items()}
    return dataclasses.replace(rec, keypoints=moved)


def _tips_swapped(rec):
    other = {"psm1": "psm2", "psm2": "psm1"}
    swapped = {k: dataclasses.replace(kp, psm=other[kp.psm]) for k, kp in rec.keypoints.items()}
    return dataclasses.replace(rec, keypoints=swapped)


def _scope_tilted(rec):
    return dataclasses.replace(rec, scope_axis_ecm=np.array([0.0, np.sin(0.5), np.cos(0.5)]))


# A: the resume digest covers everything the training reads of a recording


@pytest.mark.parametrize("change", [_camera_scaled, _distorted, _tips_moved, _tips_swapped, _scope_tilted])
def test_resume_refuses_recordings_whose_camera_keypoints_or_scope_changed(recs, tmp_path, change):
    state = tmp_path / "m.pt.state"
    config = TrainConfig(method="lstm", epochs=2, **TINY)
    train(dataclasses.replace(config, epochs=1), [recs[0]], [recs[1]], progress=False, state=state)
    with pytest.raises(CheckpointError, match="made on other recordings"):
        train(config, [change(recs[0])], [recs[1]], progress=False, state=state, resume=True)
    assert len(train(config, [recs[0]], [recs[1]], progress=False, state=state, resume=True).history["loss"]) == 2


# B: each recording is refused on its own, naming the file, before any frame is read


@pytest.fixture()
def no_frame_read(monkeypatch):
    def refuse(*_):
        raise AssertionError("a frame was read before the recordings were checked")

    monkeypatch.setattr(sys.modules["comparisons.learned.train"], "prepare", refuse)


@pytest.mark.parametrize(
    ("role", "bad", "message"),
    [
        ("--train", "short", "6 frames, fewer than one training window (sequence_length=8)"),
        ("--train", "nodet", "0 detected keypoints (psm1_tip, psm2_tip), fewer than 10: nothing to learn from"),
        ("--val", "nodet", "0 detected keypoints (psm1_tip, psm2_tip), fewer than 10: nothing to validate on"),
    ],
)
def test_a_recording_that_adds_nothing_is_refused_beside_good_ones(
    capsys, paths, tmp_path, no_frame_read, role, bad, message
):
    recordings = {"--train": [paths["good"]], "--val": [paths["val"]]}
    recordings[role].append(paths[bad])
    model = tmp_path / "m.pt"
    args = ["train", "-m", "lstm", "--train", *recordings["--train"], "--val", *recordings["--val"], "-o", str(model)]
    code, out, err = run(capsys, *args, *TINY_SETS, "--epochs", "1", "--no-progress")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert f"error: {paths[bad]}: {message}" in err and "leave the recording out" in err
    assert "epochs" not in out and not model.exists()


def test_train_refuses_each_short_recording_and_windows_name_it(recs):
    short = recs[0][:6]
    with pytest.raises(ValidationError, match=r"training recording 2 \('synthetic-1'\): 6 frames, fewer than one"):
        train(TrainConfig(method="lstm", epochs=1, **TINY), [recs[0], short], [recs[1]], progress=False)
    config = TrainConfig(**TINY)
    with pytest.raises(ValidationError, match=r"recording 'synthetic-1': 6 frames, fewer than one training window"):
        windows([prepare(recs[0], config), prepare(short, config)], 8, 8)


# C: the method is chosen by --method, never by a setting


def test_method_is_not_a_setting(capsys, paths, tmp_path):
    with pytest.raises(ParameterError, match=r"^--train-set lstm.method: the method is not a training setting"):
        TrainConfig(method="lstm").with_overrides({"method": "lstm-fixed"}, option="--train-set lstm.")
    model = tmp_path / "m.pt"
    args = ["train", "-m", "lstm", "--train", paths["good"], "--val", paths["val"], "-o", str(model)]
    code, _, err = run(capsys, *args, "--set", "method=lstm-fixed", "--epochs", "1", "--no-progress")
    assert code == 2 and "--set method: the method is not a training setting" in err and "--method" in err
    assert not model.exists()


# D: settings that leave nothing to train on


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"min_depth_m": 5}, r"min_depth_m=5: must be in \(0, 1\) m"),
        ({"loss_weights": (0, 0, 0)}, "loss_weights=.*weigh no term"),
        ({"method": "lstm-fixed", "loss_weights": (0, 0, 1)}, "loss_weights=.*weigh no term of lstm-fixed"),
        ({"lr_decay": 5}, r"lr_decay=5: must be in \(0, 1\]"),
    ],
)
def test_settings_that_leave_nothing_to_train_are_refused(settings, message):
    with pytest.raises(ParameterError, match=message):
        TrainConfig(**settings)


def test_a_nominal_hand_eye_with_every_detection_behind_the_camera_is_named(recs, no_frame_read):
    """Every point behind the camera gives no reprojection term (and a NaN validation error, not divergence)."""
    flipped = TrainConfig(method="lstm", epochs=1, nominal_T_cam_ecm=Z_FLIPPED, **TINY)
    with pytest.raises(DegenerateMotionError, match="no training detection lies in front of the camera .*convention"):
        train(flipped, [recs[0]], [recs[1]], progress=False)
    behind = {psm: T.copy() for psm, T in recs[1].T_ecm_psm.items()}
    for T in behind.values():
        T[:, 2, 3] = -0.1
    val_behind = dataclasses.replace(recs[1], T_ecm_psm=behind)
    with pytest.raises(DegenerateMotionError, match="no validation detection lies in front of the camera"):
        train(dataclasses.replace(flipped, nominal_T_cam_ecm=TrainConfig().nominal_T_cam_ecm), [recs[0]], [val_behind])


# E: every file the training writes is checked before it starts


@pytest.mark.parametrize("folder", ["m-loss.png", "m-loss.pdf", "m.pt.state"])
def test_figure_and_state_paths_are_checked_before_training(capsys, paths, tmp_path, no_frame_read, folder):
    (tmp_path / folder).mkdir()
    model = tmp_path / "m.pt"
    args = ["train", "-m", "lstm", "--train", paths["good"], "--val", paths["val"], "-o", str(model), "--no-progress"]
    code, out, err = run(capsys, *args)
    assert code == 2 and f"{folder}': is a folder" in err and not model.exists()


# F: the model file's cameras, history and method are checked on load


@pytest.mark.parametrize(
    "cameras",
    [[[1920, 1080]], [[1920, 1080, 0.0, 1000.0, 960.0, 540.0]], [1920.0], "abc", [[1920, 1080, "a", 1, 1, 1]]],
    ids=["short", "zero-focal", "flat", "string", "text"],
)
def test_damaged_cameras_in_a_model_file_are_refused(model_file, tmp_path, cameras):
    payload = torch.load(model_file, weights_only=True)
    payload["cameras"] = cameras
    torch.save(payload, tmp_path / "cam.pt")
    with pytest.raises(CheckpointError, match=r"cam.pt: damaged model file \(cameras .*expected \[\[width, height"):
        load_model(tmp_path / "cam.pt")


@pytest.mark.parametrize(("key", "value"), [("history", "abc"), ("method", "lstm-fixed")])
def test_damaged_history_or_method_in_a_model_file_is_refused(model_file, tmp_path, key, value):
    payload = torch.load(model_file, weights_only=True)
    payload[key] = value
    payload["digest"] = _digest(payload)  # the checksum does not cover them: current files must keep loading
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match=rf"bad.pt: damaged model file \({key} "):
        load_model(tmp_path / "bad.pt")


def test_a_model_file_written_before_cameras_loads_with_the_camera_unknown(model_file, tmp_path):
    payload = torch.load(model_file, weights_only=True)
    del payload["cameras"]
    torch.save(payload, tmp_path / "old.pt")
    assert load_model(tmp_path / "old.pt").cameras == []
    assert load_model(model_file).cameras == [[1920.0, 1080.0, *load_model(model_file).cameras[0][2:]]]


# G: model= takes a path (the check is handeye_opt.methods.base.file_path, the parameter's type)


def test_solve_with_a_model_object_says_to_pass_its_path(model_file, recs):
    with pytest.raises(ParameterError, match="parameter model=.*expected a file path .*got a TrainedModel"):
        solve(recs[1], "lstm", model=load_model(model_file))
    assert solve(recs[1], "lstm", model=model_file).T_cam_ecm.shape == (recs[1].n_frames, 4, 4)


# H: seed range and setting types


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        ({"seed": 2**64}, "seed=18446744073709551616: must be an integer from -2\\*\\*63 to 2\\*\\*64 - 1"),
        ({"seed": 1.5}, "seed=1.5: must be an integer"),
        ({"psms": "psm1"}, r"psms='psm1': must be a list of names \(strings\)"),
        ({"keypoints": "psm1_tip"}, "keypoints='psm1_tip': must be a list of names"),
        ({"lr_handeye": "1e-3"}, "lr_handeye='1e-3': must be a finite number"),
        ({"loss_weights": (1, 1, "a")}, "loss_weights=.*must be three finite numbers"),
        ({"image_size": 32}, "image_size=32: must be two integers"),
        ({"robot_net": "yes"}, "robot_net='yes': must be True, False or None"),
    ],
)
def test_settings_of_the_wrong_kind_or_range_are_named(settings, message):
    with pytest.raises(ParameterError, match=message):
        TrainConfig(**settings)


def test_a_seed_out_of_range_is_refused_before_reading(capsys, paths, tmp_path):
    args = ["train", "-m", "lstm", "--train", paths["good"], "-o", str(tmp_path / "m.pt"), "--no-progress"]
    code, _, err = run(capsys, *args, "--set", f"seed={2**70}")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "training setting seed=" in err
    assert TrainConfig(seed=2**64 - 1).seed == 2**64 - 1
