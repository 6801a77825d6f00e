"""The comparison file: TOML round trip, command line to the same config, re-running it reproduces the results."""

from __future__ import annotations

import pytest
from compare_helpers import without_latency, write_recordings

from comparisons import CompareConfig, compare, from_toml, load_config, save_config, to_toml
from comparisons.cases import Case, RecordingSpec
from comparisons.cli import config_from_args, register_compare
from comparisons.config import CONFIG_NAME, parse_param_overrides
from handeye_opt.errors import ParameterError, UnknownMethodError, ValidationError


def _parse(argv):
    import argparse

    parser = argparse.ArgumentParser()
    register_compare(parser.add_subparsers())
    return parser.parse_args(["compare", *argv])


def _full_config():
    return CompareConfig(
        cases=(
            Case(
                "glove-s0",
                RecordingSpec(preset="glove-suturing", seed=0, frames=600),
                dataset="glove",
                calibration=RecordingSpec(path="/data/calib.h5"),
                training=(RecordingSpec(preset="glove-suturing", seed=1, frames=900, stop=700),),
            ),
            Case("file", RecordingSpec(path="/data/scene one.h5", start=10, stop=90)),
        ),
        methods=("pnp", "gtsam-window"),
        params={"gtsam-window": {"window": 30, "robust": "huber"}},
        training={"lstm": {"epochs": 5}},
        variants={"gtsam-w10": "gtsam-window"},
        min_confidence=0.4,
        figures=False,
        workers=3,
    )


def test_toml_round_trip_is_exact():
    config = _full_config()
    assert from_toml(to_toml(config)) == config


def test_command_line_gives_the_config_its_file_reproduces(tmp_path):
    args = _parse(
        [
            "--preset",
            "glove-suturing",
            "--preset",
            "prostatectomy",
            "--seed",
            "0",
            "--seed",
            "4",
            "--frames",
            "300",
            "--methods",
            "pnp,gtsam-batch",
            "--param",
            "pnp.sigma_px=3",
            "--workers",
            "2",
            "--out",
            str(tmp_path),
        ]
    )
    config = config_from_args(args)
    assert [c.name for c in config.cases] == [
        "glove-suturing-s0",
        "glove-suturing-s4",
        "prostatectomy-s0",
        "prostatectomy-s4",
    ]
    assert config.params == {"pnp": {"sigma_px": "3"}} and config.workers == 2
    save_config(config, tmp_path / CONFIG_NAME)
    assert load_config(tmp_path / CONFIG_NAME) == config
    assert config_from_args(_parse(["--config", str(tmp_path / CONFIG_NAME), "--out", str(tmp_path)])) == config


def test_relative_recording_paths_are_relative_to_the_file(tmp_path):
    (tmp_path / "cmp.toml").write_text('[[cases]]\nname = "x"\nscene = { path = "rec.h5" }\n')
    config = load_config(tmp_path / "cmp.toml")
    assert config.cases[0].scene.path == str(tmp_path / "rec.h5")


def test_model_paths_are_saved_absolute_and_read_relative_to_the_file(tmp_path, monkeypatch):
    # the model stayed as given ("lstm.pt"): the file's own header (cd OUT; compare --config) could not read
    # it, and from another folder it scored another lstm.pt silently
    monkeypatch.chdir(tmp_path)
    args = _parse(["a.h5", "--methods", "lstm", "--param", "lstm.model=lstm.pt", "--out", "out"])
    config = config_from_args(args)
    save_config(config, tmp_path / "out" / CONFIG_NAME)
    saved = load_config(tmp_path / "out" / CONFIG_NAME)
    assert saved.params["lstm"]["model"] == str(tmp_path / "lstm.pt")
    assert saved.cases[0].scene.path == str(tmp_path / "a.h5")
    # a variant of lstm takes its model the same way; other parameters are left as they are
    (tmp_path / "cmp.toml").write_text(
        'methods = ["lstm-b", "pnp"]\n[variants]\nlstm-b = "lstm"\n[params.lstm-b]\nmodel = "models/b.pt"\n'
        '[params.pnp]\nsigma_px = "3"\n[[cases]]\nname = "x"\nscene = { path = "rec.h5" }\n'
    )
    config = load_config(tmp_path / "cmp.toml")
    assert config.params == {"lstm-b": {"model": str(tmp_path / "models" / "b.pt")}, "pnp": {"sigma_px": "3"}}


def test_the_saved_config_reproduces_the_same_results(tmp_path):
    files = write_recordings(tmp_path)
    args = _parse([files["a"], files["b"], "--methods", "pnp", "--no-figures", "--out", str(tmp_path / "first")])
    first = compare(config_from_args(args), tmp_path / "first", progress=False)
    again = compare(load_config(tmp_path / "first" / CONFIG_NAME), tmp_path / "second", progress=False)
    assert again.summary.executed == 2
    for a, b in zip(first.summary.records, again.summary.records, strict=True):
        assert a["key"] == b["key"] and without_latency(a["score"]) == without_latency(b["score"])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("colour = 1\n", "unknown key 'colour'"),
        ("schema_version = 9\n", "schema_version 9"),
        ('[[cases]]\nname = "x"\n', "missing \\[scene\\]"),
        ('[[cases]]\nscene = { preset = "glove-suturing", frames = 0 }\n', "frames = 0"),
        ('[[cases]]\nscene = { path = "a.h5", images = true }\n', "apply to presets only"),
        ('[[cases]]\nscene = { preset = "p", overrides = [1] }\n', "overrides"),
        ('[[cases]]\nscene = { path = "a.h5", preset = "p", frames = 3 }\n', "exactly one of path"),
        ('[[cases]]\nscene = { path = "a.h5", seed = "zero" }\n', "seed = 'zero': expected int"),
        ('[[cases]]\nname = "a b"\nscene = { path = "a.h5" }\n', "case name 'a b'"),
        ("min_confidence = 2.0\n", "min_confidence = 2.0"),
        ("methods = [", "not valid TOML"),
        ("", "no cases"),
        ('variants = { "a b" = "pnp" }\n[[cases]]\nscene = { path = "a.h5" }\n', "variant name 'a b'"),
        ("variants = { x = 3 }\n", "LABEL"),
    ],
)
def test_bad_comparison_files_name_the_problem(text, message):
    with pytest.raises(ValidationError, match=message):
        from_toml(text)


def test_bad_command_lines_name_the_problem(tmp_path):
    with pytest.raises(ParameterError, match="METHOD.KEY=VALUE"):
        parse_param_overrides(["sigma_px=3"])
    with pytest.raises(ValidationError, match="not both"):
        config_from_args(_parse(["a.h5", "--preset", "glove-suturing", "--out", "x"]))
    with pytest.raises(ValidationError, match="--preset cases only"):
        config_from_args(_parse(["a.h5", "--seed", "3", "--out", "x"]))
    files = write_recordings(tmp_path)
    config = config_from_args(_parse([files["a"], "--methods", "no-such-method", "--out", "x"]))
    with pytest.raises(UnknownMethodError, match="no-such-method"):
        compare(config, tmp_path / "out", progress=False)


def test_a_bad_training_setting_is_an_error_before_anything_runs(tmp_path):
    pytest.importorskip("comparisons.learned")
    files = write_recordings(tmp_path)
    config = CompareConfig(
        cases=(Case("a", RecordingSpec(path=files["a"]), training=(RecordingSpec(path=files["b"]),)),),
        methods=("lstm",),
        training={"lstm": {"epochs": 0}},
    )
    with pytest.raises(ParameterError, match="epochs"):
        compare(config, tmp_path / "out", progress=False)
    assert not (tmp_path / "out" / "runs").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--paper", "--calibration", "board.h5"], "--paper trains on its own simulated splits .*; drop --calibration"),
        (["--paper", "--train", "t.h5"], "--paper .*; drop --train"),
        (["--paper", "--seed", "0", "--seed", "5"], "--paper takes one --seed"),
        (["--config", "{toml}", "--calibration", "board.h5"], "--calibration describes cases, which --config"),
        (["--config", "{toml}", "--train", "t.h5"], "--train describes cases"),
        (["--config", "{toml}", "--frames", "10"], "--frames describes cases"),
        (["--config", "{toml}", "--seed", "1"], "--seed describes cases"),
        (["--config", "{toml}", "--images"], "--images describes cases"),
    ],
)
def test_options_a_comparison_would_ignore_are_refused(tmp_path, argv, message):
    """--paper makes its own cases, and --config holds them: a case option beside either is an error, not dropped."""
    toml = tmp_path / CONFIG_NAME
    save_config(_full_config(), toml)
    with pytest.raises(ValidationError, match=message):
        config_from_args(_parse([a.format(toml=toml) for a in argv] + ["--out", str(tmp_path)]))


def test_the_paper_protocol_keeps_the_options_it_honours():
    config = config_from_args(_parse(["--paper", "--seed", "3", "--frames", "130", "--images", "--out", "x"]))
    assert config.paper and all(c.scene.seed == 3 and c.scene.images for c in config.cases)
    assert all(c.calibration is None for c in config.cases)  # why AX=XB methods are n/a under --paper
