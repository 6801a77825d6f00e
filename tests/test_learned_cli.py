"""``handeye-opt train`` and ``solve --method lstm`` end to end, and the training settings' parsing."""

import pytest
from learned_synthetic import TINY_SETS, recording_with_images

from comparisons.learned import load_model, train
from comparisons.learned.config import TrainConfig, parse_settings
from handeye_opt import load_recording, save_recording
from handeye_opt.cli.main import main
from handeye_opt.errors import ParameterError


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def rec_paths(tmp_path_factory):
    folder = tmp_path_factory.mktemp("recs")
    return [save_recording(recording_with_images(240, seed), folder / f"rec{seed}.h5") for seed in (1, 5)]


def test_train_then_solve(capsys, rec_paths, tmp_path):
    model = tmp_path / "m.pt"
    code, out, err = run(
        capsys,
        "train",
        "--method",
        "lstm-fixed",
        "--train",
        str(rec_paths[0]),
        "--val",
        str(rec_paths[1]),
        "-o",
        str(model),
        "--epochs",
        "2",
        "--no-progress",
        *TINY_SETS,
    )
    assert code == 0, err
    assert "validation reprojection" in out and "nominal hand-eye" in out
    assert model.is_file() and (tmp_path / "m-loss.png").is_file() and (tmp_path / "m-loss.pdf").is_file()
    assert str(tmp_path / "m-loss.png") in out
    code, out, err = run(capsys, "solve", str(rec_paths[1]), "--method", "lstm-fixed", "--param", f"model={model}")
    assert code == 0, err
    assert "lstm-fixed on" in out and "latency median" in out


def test_train_bad_setting_is_one_line(capsys, rec_paths, tmp_path):
    code, _, err = run(
        capsys,
        "train",
        "--method",
        "lstm",
        "--train",
        str(rec_paths[0]),
        "-o",
        str(tmp_path / "m.pt"),
        "--set",
        "epochs=-1",
    )
    assert code == 2 and "epochs" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "m.pt").exists()


def test_train_checks_its_output_and_every_recording_before_training(capsys, rec_paths, tmp_path):
    """An unwritable output, or a validation file without images, is refused before any epoch runs; the
    error names the file (both recordings here are called 'synthetic')."""
    (tmp_path / "a_file").write_text("")
    code, out, err = run(
        capsys, "train", "-m", "lstm", "--train", str(rec_paths[0]), "-o", str(tmp_path / "a_file" / "m.pt")
    )
    assert code == 2 and "a_file' is a file, not a folder" in err and "epochs" not in out
    import dataclasses

    from handeye_opt import load_recording

    no_images = save_recording(dataclasses.replace(load_recording(rec_paths[1]), images=None), tmp_path / "noimg.h5")
    args = ["train", "-m", "lstm", "--train", str(rec_paths[0]), "--val", str(no_images), "-o", str(tmp_path / "m.pt")]
    code, out, err = run(capsys, *args)
    assert code == 2 and err.startswith(f"handeye-opt train: error: {no_images}: ") and "images" in err
    assert not (tmp_path / "m.pt").exists()


def test_train_resumes_from_the_state_it_keeps_while_training(capsys, rec_paths, tmp_path):
    """The state file lives beside the model while it trains, continues a run with --resume, and is
    removed once the model is written."""
    model = tmp_path / "m.pt"
    args = ["train", "-m", "lstm-fixed", "--train", str(rec_paths[0]), "--val", str(rec_paths[1]), "-o", str(model)]
    tiny = ["--no-progress", "--set", "hidden_size=8", "--set", "head_sizes=16x8", "--set", "image_size=8x6"]
    code, _, err = run(capsys, *args, *tiny, "--resume", "--epochs", "2")
    assert code == 2 and "m.pt.state: no training state to resume" in err
    assert run(capsys, *args, *tiny, "--epochs", "1")[0] == 0
    assert model.is_file() and not (tmp_path / "m.pt.state").exists()
    one = load_model(model)
    recordings = [load_recording(rec_paths[0])], [load_recording(rec_paths[1])]
    train(one.config, *recordings, progress=False, state=tmp_path / "m.pt.state")  # as if stopped after epoch 1
    code, out, err = run(capsys, *args, *tiny, "--resume", "--epochs", "2")
    assert code == 0, err
    resumed = load_model(model).history["val_px"]
    assert len(resumed) == 2 and resumed[0] == one.history["val_px"][0]
    assert not (tmp_path / "m.pt.state").exists()


def test_train_options_given_twice_a_replaced_state_and_validating_on_training_are_said(
    capsys, rec_paths, tmp_path, monkeypatch
):
    # --set epochs was dropped for --epochs; a state was replaced and --train X --val X passed without a word;
    # --resume without a state was refused only after every frame had been read
    import comparisons.learned._train_command as learned_cli

    model = tmp_path / "m.pt"
    args = ["train", "-m", "lstm-fixed", "--train", str(rec_paths[0]), "-o", str(model), "--no-progress"]
    tiny = ["--set", "hidden_size=8", "--set", "head_sizes=16x8", "--set", "image_size=8x6"]
    code, _, err = run(capsys, *args, *tiny, "--epochs", "2", "--set", "epochs=3")
    assert code == 2 and "--epochs 2 and --set epochs=3: give epochs once" in err
    monkeypatch.setattr(learned_cli, "_checked", lambda *a: pytest.fail("read a recording"))
    code, _, err = run(capsys, *args, *tiny, "--resume")
    assert code == 2 and "m.pt.state: no training state to resume" in err
    monkeypatch.undo()
    (tmp_path / "m.pt.state").write_bytes(b"an earlier training's state")
    code, _, err = run(capsys, *args, *tiny, "--val", str(rec_paths[0]), "--epochs", "1")
    assert code == 0, err
    assert f"replacing the training state {tmp_path / 'm.pt.state'}" in err
    assert f"warning: {rec_paths[0]} is both trained and validated on" in err


def test_resuming_with_fewer_epochs_than_the_state_holds_is_refused(capsys, rec_paths, tmp_path):
    """The model would say epochs=1 but hold 2; the error names both numbers and the state is kept."""
    model, state = tmp_path / "m.pt", tmp_path / "m.pt.state"
    tiny = {"hidden_size": "8", "head_sizes": "16x8", "image_size": "8x6"}
    config = TrainConfig(method="lstm-fixed").with_overrides({**tiny, "epochs": 2})
    train(config, [load_recording(rec_paths[0])], [load_recording(rec_paths[1])], progress=False, state=state)
    args = ["train", "-m", "lstm-fixed", "--train", str(rec_paths[0]), "--val", str(rec_paths[1]), "-o", str(model)]
    sets = [part for key, value in tiny.items() for part in ("--set", f"{key}={value}")]
    code, _, err = run(capsys, *args, *sets, "--no-progress", "--resume", "--epochs", "1")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "holds 2 epochs already, more than epochs=1" in err and "--epochs 2 or more" in err
    assert not model.exists() and state.is_file()


@pytest.mark.parametrize(
    ("frames", "settings", "message"),
    [
        (20, [], "detected keypoints to validate on"),
        (100, ["--set", "sequence_length=90"], "leaves 80 frames to train on, fewer than sequence_length=90"),
    ],
)
def test_a_recording_too_short_for_the_automatic_split_is_named_with_the_split(
    capsys, tmp_path, frames, settings, message
):
    short = save_recording(recording_with_images(frames, 5), tmp_path / "short.h5")
    code, _, err = run(capsys, "train", "-m", "lstm", "--train", str(short), "-o", str(tmp_path / "m.pt"), *settings)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"{short}: holding out the last 20% of each training recording for validation (no --val given)" in err
    assert message in err and "pass --val REC, or change the split with --set val_fraction=F" in err


def test_solve_lstm_without_model_is_one_line(capsys, rec_paths):
    code, _, err = run(capsys, "solve", str(rec_paths[1]), "--method", "lstm")
    assert code == 2 and "--param model=MODEL.pt" in err and "handeye-opt train" in err


def test_settings_parse_by_type():
    cfg = TrainConfig(method="lstm").with_overrides(
        parse_settings(
            ["image_size=640x360", "loss_weights=100,1,0.5", "robot_net=false", "psms=psm2", "lr_robot=0.01"]
        )
    )
    assert cfg.image_size == (640, 360) and cfg.loss_weights == (100.0, 1.0, 0.5)
    assert cfg.robot_net is False and cfg.psms == ("psm2",) and cfg.keypoints == ("psm2_tip",)
    assert cfg.lr_robot == 0.01
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg
    assert TrainConfig(method="lstm-fixed").robot_net is False and TrainConfig().robot_net is True


@pytest.mark.parametrize(
    ("pairs", "message"),
    [
        (["nonsense=1"], "unknown training setting"),
        (["epochs"], "expected key=value"),
        (["image_size=32"], "image_size"),
        (["hidden_size=abc"], "hidden_size"),
        (["method=cnn"], "method"),
        (["loss_weights=1,-1,0"], "loss_weights"),
        (["nominal_T_cam_ecm=" + ",".join(["1"] * 16)], "nominal_T_cam_ecm.*not a rigid transform"),
    ],
)
def test_bad_settings_name_the_setting(pairs, message):
    with pytest.raises(ParameterError, match=message):
        TrainConfig().with_overrides(parse_settings(pairs))
