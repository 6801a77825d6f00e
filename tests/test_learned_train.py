"""Training on consistent synthetic data, the model file, and the methods through the registry."""

import dataclasses
import fractions

import numpy as np
import pytest
import torch
from learned_synthetic import recording_with_images

from comparisons.learned import CheckpointError, TrainConfig, load_model, save_model, train
from comparisons.learned.checkpoint import KIND, VERSION
from comparisons.learned.data import prepare
from comparisons.learned.figures import loss_curve_figure, save_loss_curve
from comparisons.learned.inference import predict_sequence
from handeye_opt import get_method, save_recording, solve
from handeye_opt.errors import MissingStreamError, ParameterError

# Tiny network and a 10x learning rate so a few epochs on 1200 frames converge in seconds; the
# paper's schedule is exercised by the benchmark.
TINY = dict(
    hidden_size=16,
    head_sizes=(32, 16),
    robot_sizes=(32, 32),
    image_size=(16, 9),
    epochs=4,
    lr_handeye=1e-3,
    lr_robot=1e-3,
    sequence_length=16,
    stride=8,
)

# Detection noise in tests/synthetic.py is sigma / sqrt(c), sigma = 2.5 px, c ~ U[0.5, 1]: the mean error
# magnitude of a perfect hand-eye is 2.5 * E[c^-1/2] * sqrt(pi/2) = 3.7 px. The nominal flip is off by about
# 1.3 deg and 8 mm (~95 px); "well below" is a fifth of it.
NOISE_FLOOR_PX = 3.7


@pytest.fixture(scope="module")
def data():
    train_recs = [recording_with_images(600, seed) for seed in (1, 2)]
    return train_recs, [recording_with_images(300, 5)]


@pytest.fixture(scope="module")
def trained(data):
    return train(TrainConfig(method="lstm", **TINY), *data, progress=False)


@pytest.fixture(scope="module")
def model_file(trained, tmp_path_factory):
    return save_model(trained, tmp_path_factory.mktemp("model") / "lstm.pt")


def test_loss_falls_and_validation_ends_well_below_nominal(trained):
    h = trained.history
    assert h["loss"][-1] < 0.5 * h["loss"][0]
    assert h["val_px_nominal"] > 10 * NOISE_FLOOR_PX
    assert h["val_px"][-1] < 0.2 * h["val_px_nominal"]
    assert h["val_px"][-1] > 0.9 * NOISE_FLOOR_PX  # cannot beat the detection noise


def test_lstm_fixed_trains_without_the_robot_network(data):
    model = train(TrainConfig(method="lstm-fixed", **{**TINY, "epochs": 3}), *data, progress=False)
    assert model.network.robot is None and model.config.robot_net is False
    assert model.history["val_px"][-1] < 0.3 * model.history["val_px_nominal"]


def test_training_is_reproducible(data, trained):
    again = train(TrainConfig(method="lstm", **TINY), *data, progress=False)
    for key, value in trained.network.state_dict().items():
        assert torch.equal(value, again.network.state_dict()[key]), key
    assert again.history["loss"] == trained.history["loss"]


def test_saved_model_reproduces_predictions_exactly(trained, model_file, data):
    loaded = load_model(model_file, method="lstm")
    assert loaded.config == trained.config and loaded.history["val_px"] == trained.history["val_px"]
    seq = prepare(data[1][0], trained.config)
    np.testing.assert_array_equal(predict_sequence(loaded, seq), predict_sequence(trained, seq))


def test_solve_through_the_registry_is_online(model_file, trained, data):
    rec = data[1][0]
    est = solve(rec, "lstm", model=str(model_file))
    assert est.online and est.method == "lstm" and est.n_frames == rec.n_frames
    # the prediction for frame t is the estimate after frame t-1; frame 0 gets the nominal hand-eye
    np.testing.assert_array_equal(est.T_cam_ecm_predicted[1:], est.T_cam_ecm[:-1])
    np.testing.assert_allclose(est.T_cam_ecm_predicted[0], np.reshape(trained.config.nominal_T_cam_ecm, (4, 4)))
    # frame-by-frame equals the whole-sequence pass up to float32 rounding (~1e-6 relative over 300 steps)
    batch = predict_sequence(trained, prepare(rec, trained.config))
    np.testing.assert_allclose(est.T_cam_ecm, batch, atol=2e-5)
    assert (est.latency_s > 0).all()
    again = get_method("lstm").solve(rec, model=str(model_file))
    np.testing.assert_array_equal(again.T_cam_ecm, est.T_cam_ecm)


def test_solve_without_model_names_the_parameter_and_train(data):
    with pytest.raises(ParameterError, match=r"--param model=MODEL\.pt.*handeye-opt train"):
        solve(data[1][0], "lstm-fixed")


def test_solve_needs_images(model_file, data):
    rec = dataclasses.replace(data[1][0], images=None)
    with pytest.raises(MissingStreamError, match="images"):
        solve(rec, "lstm", model=str(model_file))


def test_model_of_another_method_is_rejected(model_file, data):
    with pytest.raises(CheckpointError, match="trained for method 'lstm'.*--method lstm"):
        solve(data[1][0], "lstm-fixed", model=str(model_file))


def test_wrong_kind_and_version_are_rejected(model_file, tmp_path):
    payload = torch.load(model_file, weights_only=True)
    other = tmp_path / "other.pt"
    torch.save({**payload, "kind": "someone else's model"}, other)
    with pytest.raises(CheckpointError, match="not a handeye-opt learned model.*someone else's model"):
        load_model(other)
    torch.save({**payload, "version": VERSION + 1}, other)
    with pytest.raises(CheckpointError, match=f"version {VERSION + 1}"):
        load_model(other)
    torch.save(torch.zeros(3), other)
    with pytest.raises(CheckpointError, match="not a handeye-opt learned model"):
        load_model(other)
    assert payload["kind"] == KIND


def test_pickled_objects_and_other_files_are_rejected(tmp_path, data):
    # weights_only=True refuses any class outside torch's allow-list, so a model file cannot run code
    evil = tmp_path / "evil.pt"
    torch.save({"kind": KIND, "version": VERSION, "hook": fractions.Fraction(1, 3)}, evil)
    with pytest.raises(CheckpointError, match="not a handeye-opt model file"):
        load_model(evil)
    with pytest.raises(CheckpointError, match="no such model file"):
        load_model(tmp_path / "absent.pt")
    # a cut-off file said "[Errno 22] Invalid argument", junk bytes a bare number
    good = tmp_path / "good.pt"
    torch.save({"kind": KIND}, good)
    (tmp_path / "cut.pt").write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    (tmp_path / "junk.pt").write_bytes(b"PK\x03\x04 not a zip archive" * 8)
    for name in ("cut.pt", "junk.pt"):
        with pytest.raises(CheckpointError, match=r"not a handeye-opt model file .*: truncated, damaged or another"):
            load_model(tmp_path / name)


def test_a_folder_or_an_hdf5_file_given_as_a_model_is_called_what_it_is(tmp_path, data):
    import h5py

    with pytest.raises(CheckpointError, match="a folder, not a model file"):
        load_model(tmp_path)
    rec_file = save_recording(data[1][0], tmp_path / "rec.h5")  # HDF5 after handeye-opt's 512-byte userblock
    with h5py.File(tmp_path / "plain.h5", "w") as fh:  # HDF5 from offset 0
        fh["x"] = [1.0]
    for path in (rec_file, tmp_path / "plain.h5"):
        with pytest.raises(CheckpointError, match="an HDF5 file .*, not a model"):
            load_model(path)


def test_loss_curve_figure_is_written(trained, tmp_path):
    png, pdf = save_loss_curve(trained, tmp_path / "lstm-loss")
    assert png.read_bytes()[:4] == b"\x89PNG" and pdf.read_bytes()[:4] == b"%PDF"
    assert not list(tmp_path.glob(".*.tmp"))


def test_loss_curve_marks_a_single_epoch_and_names_a_zero_term(trained):
    one_epoch = {"loss": [2.0], "z": [0.0], "proj": [1.5], "diff": [0.2], "val_px": [9.0], "val_px_nominal": 90.0}
    ax_loss = loss_curve_figure(dataclasses.replace(trained, history=one_epoch)).axes[0]
    drawn = [line for line in ax_loss.get_lines() if len(line.get_xdata())]
    assert len(drawn) == 3 and all(line.get_marker() == "o" for line in drawn)  # loss, L_proj, L_diff
    assert "100 L_z = 0 (not drawn)" in [text.get_text() for text in ax_loss.get_legend().get_texts()]


def test_training_on_a_recording_without_a_keypoint_names_it(data):
    with pytest.raises(MissingStreamError, match="psm3_tip"):
        train(TrainConfig(keypoints=("psm1_tip", "psm3_tip"), **TINY), data[0], progress=False)


@pytest.mark.slow
def test_simulated_sessions_train_below_the_nominal_hand_eye():
    # The paper's protocol: train and validate on different frames of the same sessions. The simulator's
    # nominal hand-eye is off by 1.5 deg tilt, 1 deg roll and 3 mm; its error must at least halve.
    from comparisons.learned.data import split_recordings
    from handeye_opt.sim.simulate import simulate

    recs = [simulate(p, frames=1500, seed=7, images=True) for p in ("glove-suturing", "prostatectomy")]
    train_recs, val_recs = split_recordings(recs, 0.2)
    model = train(TrainConfig(method="lstm", epochs=10), train_recs, val_recs, progress=False)
    h = model.history
    assert h["loss"][-1] < h["loss"][0]
    assert h["val_px"][-1] < 0.5 * h["val_px_nominal"]


def test_a_diverging_training_raises_and_saves_nothing(data):
    """Rates of 1e3 blow the weights up within the first epoch: an error, never a model of NaNs."""
    from handeye_opt.errors import SolverError

    config = TrainConfig(method="lstm", **{**TINY, "epochs": 2, "lr_handeye": 1e3, "lr_robot": 1e3})
    with pytest.raises(SolverError, match=r"training diverged in epoch 1 .*lower the learning rates"):
        train(config, data[0][:1], data[1], progress=False)


def test_training_without_validation_recordings_gives_a_model_and_still_catches_divergence(data, tmp_path):
    # no validation recordings: the validation error is undefined (NaN), which is not a divergence
    from handeye_opt.errors import SolverError

    model = train(TrainConfig(method="lstm", **{**TINY, "epochs": 1}), data[0][:1], [], progress=False)
    assert np.isnan(model.history["val_px"]).all() and len(model.history["loss"]) == 1
    assert load_model(save_model(model, tmp_path / "m.pt")).history["loss"] == model.history["loss"]
    config = TrainConfig(method="lstm", **{**TINY, "epochs": 2, "lr_handeye": 1e3, "lr_robot": 1e3})
    with pytest.raises(SolverError, match="training diverged"):
        train(config, data[0][:1], [], progress=False)


def test_recordings_without_detections_have_nothing_to_train_on(data):
    from handeye_opt.errors import DegenerateMotionError

    rec = data[0][0]
    blind = {k: dataclasses.replace(kp, pixels=np.full_like(kp.pixels, np.nan)) for k, kp in rec.keypoints.items()}
    blind_rec = dataclasses.replace(rec, keypoints=blind)
    with pytest.raises(DegenerateMotionError, match=r"training recording 1 \('synthetic-1'\): 0 detected keypoints"):
        train(TrainConfig(method="lstm", **TINY), [blind_rec], data[1], progress=False)
    with pytest.raises(DegenerateMotionError, match=r"validation recording 3 \('synthetic-1'\): 0 detected keypoints"):
        train(TrainConfig(method="lstm", **TINY), data[0], [*data[1], *data[0][1:], blind_rec], progress=False)


def test_numpy_settings_are_stored_as_python_numbers_and_unloadable_models_are_not_written(trained, tmp_path):
    """A weights-only model file holds tensors and plain values; numpy numbers in the settings become
    Python's, and anything else that would not load back is refused before the file is written."""
    import io

    config = TrainConfig(lr_handeye=np.float64(1e-3), nominal_T_cam_ecm=np.eye(4).ravel(), image_size=np.array([16, 9]))
    assert type(config.lr_handeye) is float and type(config.nominal_T_cam_ecm[0]) is float
    buffer = io.BytesIO()
    torch.save(config.to_dict(), buffer)
    assert torch.load(io.BytesIO(buffer.getvalue()), weights_only=True) == config.to_dict()
    odd = dataclasses.replace(trained, history={**trained.history, "note": np.float64(1.0)})
    with pytest.raises(CheckpointError, match="holds a value a model file cannot"):
        save_model(odd, tmp_path / "odd.pt")
    assert not (tmp_path / "odd.pt").exists()


def test_a_model_with_non_finite_weights_is_refused(model_file, tmp_path):
    payload = torch.load(model_file, weights_only=True)
    name = next(k for k, v in payload["state_dict"].items() if v.is_floating_point())
    payload["state_dict"][name] = torch.full_like(payload["state_dict"][name], float("nan"))
    from comparisons.learned.checkpoint import _digest

    payload["digest"] = _digest(payload)
    torch.save(payload, tmp_path / "nan.pt")
    with pytest.raises(CheckpointError, match="weights are not finite .*retrain"):
        load_model(tmp_path / "nan.pt")


def test_a_model_knows_its_training_camera(trained, model_file, data, caplog):
    from comparisons.learned.session import trained_on

    camera = data[0][0].camera
    assert trained.cameras == [[*map(float, camera.image_size), *camera.K[[0, 1, 0, 1], [0, 1, 2, 2]]]]
    assert load_model(model_file).cameras == trained.cameras
    assert trained_on(camera, trained.cameras) is True
    other = camera.resized((camera.width // 2, camera.height // 2))
    assert trained_on(other, trained.cameras) is False and trained_on(camera, []) is None
    rec = dataclasses.replace(data[1][0], camera=other, images=data[1][0].images[:, ::2, ::2])
    with caplog.at_level("WARNING"):
        est = solve(rec, "lstm", model=str(model_file))
    assert est.diagnostics["camera_as_trained"] is False
    assert "trained on another camera" in caplog.text
    # kept with the estimate, for compare's report (it was on stderr only)
    (warning,) = [w for w in est.diagnostics["warnings"] if "another camera" in w]
    assert f"this stream's ({other.width}x{other.height} fx {other.K[0, 0]:.0f})" in warning


def test_a_resumed_training_ends_with_the_weights_of_an_uninterrupted_one(trained, data, tmp_path):
    """Two epochs, then two more from the saved state: the weights, moments, learning rate and shuffling
    continue, so the result is the four-epoch training's to the bit."""
    state = tmp_path / "lstm.pt.state"
    config = trained.config
    train(dataclasses.replace(config, epochs=2), *data, progress=False, state=state)
    resumed = train(config, *data, progress=False, state=state, resume=True)
    whole = trained.network.state_dict()
    assert all(torch.equal(value, whole[name]) for name, value in resumed.network.state_dict().items())
    assert resumed.history["val_px"] == trained.history["val_px"]
    assert resumed.history["lr_handeye"] == trained.history["lr_handeye"]
    with pytest.raises(CheckpointError, match=r"other settings \(lr_handeye=0.001\)"):
        train(dataclasses.replace(config, lr_handeye=2e-3), *data, progress=False, state=state, resume=True)
    with pytest.raises(CheckpointError, match="made on other recordings"):
        train(config, data[0][:1], data[1], progress=False, state=state, resume=True)
    with pytest.raises(CheckpointError, match="no training state to resume"):
        train(config, *data, progress=False, state=tmp_path / "absent.state", resume=True)


def test_a_session_reports_inputs_unlike_the_training_data(model_file, data, caplog, monkeypatch):
    """The share of inputs beyond 10 training sigmas: ~0 on a recording like the training ones; with both
    instruments 0.3 m off (positions the network never saw) it is their 6 translation features' share of
    the 16 x 9 + 24 inputs, and above the warning level it is warned of."""
    from comparisons.learned import session

    rec = data[1][0]
    assert solve(rec, "lstm", model=str(model_file)).diagnostics["outlying_inputs"] < 1e-3
    shifted = {psm: T.copy() for psm, T in rec.T_ecm_psm.items()}
    for T in shifted.values():
        T[:, :3, 3] += 0.3
    monkeypatch.setattr(session, "OUTLYING_WARNED", 0.02)
    with caplog.at_level("WARNING"):
        est = solve(dataclasses.replace(rec, T_ecm_psm=shifted), "lstm", model=str(model_file))
    assert est.diagnostics["outlying_inputs"] == pytest.approx(6 / (16 * 9 + 24), abs=1e-4)
    assert "of the inputs lie beyond 10 training sigmas" in caplog.text
