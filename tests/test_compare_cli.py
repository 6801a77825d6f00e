"""handeye-opt compare and bench from the command line: output, re-use, one-line errors."""

from __future__ import annotations

import pytest
from compare_helpers import write_recordings

from comparisons.bench import bench, format_bench
from comparisons.cases import RecordingSpec
from handeye_opt.cli.main import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return write_recordings(tmp_path_factory.mktemp("recordings"))


def test_compare_prints_the_tables_and_reuses_runs(files, tmp_path, capsys):
    argv = [
        "compare",
        files["a"],
        files["b"],
        "--methods",
        "pnp",
        "--no-figures",
        "--no-progress",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "Reprojection error of the instrument tips" in out and "| pnp |" in out
    assert "2 runs: 2 executed, 0 re-scored, 0 re-used, 0 n/a without running, 0 failed" in out
    assert main(argv) == 0
    assert "2 runs: 0 executed, 0 re-scored, 2 re-used" in capsys.readouterr().out
    assert main(["compare", "--retabulate", "--out", str(tmp_path)]) == 0
    assert "| pnp |" in capsys.readouterr().out


LSTM = ["compare", "{a}", "--methods", "lstm", "--out", "{tmp}/sim"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["compare", "missing.h5", "--out", "{tmp}"], "missing.h5"),
        (["compare", "--out", "{tmp}"], "no cases"),
        (["compare", "{a}", "--methods", "nope", "--out", "{tmp}"], "unknown method 'nope'"),
        (["compare", "{a}", "--param", "pnp.sigma_px=-1", "--methods", "pnp", "--out", "{tmp}"], "sigma_px"),
        (["compare", "--retabulate", "--out", "{tmp}/none"], "no compare.toml"),
        (["compare", "--retabulate", "--methods", "pnp", "--out", "{tmp}"], "so --methods would be ignored"),
        (["compare", "--retabulate", "--min-confidence", "0", "--out", "{tmp}"], "so --min-confidence would be"),
        (["compare", "{a}", "--retabulate", "--out", "{tmp}"], "so recordings would be ignored; drop it"),
        (["compare", "{a}", "--config", "{tmp}/missing.toml", "--out", "{tmp}/sim"], "missing.toml: no such file"),
        (["compare", "--preset", "nope", "--out", "{tmp}/sim"], "unknown preset 'nope'; presets: "),
        (["compare", "{a}", "--methods", "", "--out", "{tmp}/sim"], "--methods '' names no method"),
        ([*LSTM, "--param", "lstm.model={tmp}/no.pt"], "lstm model '"),
        ([*LSTM, "--param", "lstm.model={tmp}"], "is a folder"),
        ([*LSTM, "--train", "{b}", "--train-set", "lstm.nosuch=3"], "--train-set lstm.nosuch: unknown training"),
        ([*LSTM, "--train", "{b}", "--train-set", "pnp.epochs=3"], "(--train-set pnp.KEY), which is not a learned"),
        ([*LSTM, "--train", "{b}", "--train-set", "lstm.epochs"], "--train-set 'lstm.epochs': expected METHOD.KEY="),
        # with a model given, training options would be dropped without a word
        ([*LSTM, "--param", "lstm.model={a}", "--train-set", "lstm.epochs=3"], "would be ignored: its model is"),
        ([*LSTM, "--param", "lstm.model={a}", "--train", "{b}"], "training recordings (--train) would be unused"),
        (["bench"], "give a recording or --preset"),
        (["bench", "{a}", "--methods", "nope"], "unknown method 'nope'"),
        (["bench", "{a}", "--methods", ""], "--methods '' names no method"),
        (["bench", "{a}", "--methods", "pnp", "--param", "nosuch.x=10"], "unknown method 'nosuch'"),
        (["bench", "{a}", "--methods", "pnp", "--param", "tsai.x=10"], "'tsai', which is not among the methods bench"),
        (["bench", "{a}", "--methods", "pnp", "--param", "pnp.bogus=1"], "method pnp: unknown parameter 'bogus'"),
        (["bench", "{a}", "--methods", "pnp", "--param", "pnp.sigma_px=-1"], "sigma_px"),
    ],
)
def test_bad_input_is_one_line_on_stderr_with_status_2(files, tmp_path, capsys, argv, message):
    argv = [a.format(tmp=tmp_path, a=files["a"], b=files["b"]) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "sim").exists(), "a bad configuration writes nothing"


@pytest.mark.parametrize("option", ["--frames", "--workers"])
def test_zero_is_refused_not_replaced_by_the_default(tmp_path, capsys, option):
    with pytest.raises(SystemExit) as exited:
        main(["compare", "--preset", "glove-suturing", option, "0", "--out", str(tmp_path / "sim")])
    assert exited.value.code == 2 and f"argument {option}: '0': expected a whole number >= 1" in capsys.readouterr().err
    assert not (tmp_path / "sim").exists()


def test_bench_times_each_method_in_its_own_process(files):
    result = bench(RecordingSpec(path=files["a"]), methods=["pnp", "gtsam-window", "lstm"], repeat=1)
    rows = {r.method: r for r in result.rows}
    assert rows["pnp"].status == rows["gtsam-window"].status == "ok"
    assert rows["pnp"].kind == "batch" and rows["gtsam-window"].kind == "online"
    # each is the fastest (and only) of its kind
    assert rows["pnp"].ratio == rows["gtsam-window"].ratio == 1.0
    assert 0 < rows["gtsam-window"].seconds < rows["pnp"].seconds * 150  # a per-frame update vs a whole solve
    assert rows["pnp"].peak_rss_mb > 50  # the interpreter with numpy, scipy and OpenCV loaded
    assert rows["lstm"].status == "n/a" and "trained model" in rows["lstm"].reason
    text = format_bench(result)
    assert "pnp" in text and " ms " in text and "150 frames" in text and "n/a" in text


def test_bench_on_a_board_session_calibrates_on_it_and_says_why_when_a_recording_has_none(files):
    # a board session as REC was answered "pass --calibration REC" for every AX=XB method; solve takes it
    rows = {r.method: r for r in bench(RecordingSpec(path=files["board"]), methods=["tsai", "park"]).rows}
    assert rows["tsai"].status == rows["park"].status == "ok", [r.reason for r in rows.values()]
    assert rows["opencv-tsai"].status == "ok" and rows["opencv-tsai"].kind == "opencv"
    (row,) = bench(RecordingSpec(path=files["a"]), methods=["park"]).rows
    assert row.status == "n/a" and "has no board poses; pass --calibration REC" in row.reason


def test_compare_on_simulated_presets(tmp_path, capsys):
    pytest.importorskip("handeye_opt.sim.simulate", reason="the simulator is absent")
    argv = [
        "compare",
        "--preset",
        "glove-suturing",
        "--seed",
        "0",
        "--seed",
        "1",
        "--frames",
        "60",
        "--methods",
        "pnp,tsai",
        "--no-figures",
        "--no-progress",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "| glove-suturing PSM1 |" in out and "Cramer-Rao bound" in out
    # each preset case brings the calibration session of its own simulated rig, where tsai calibrates
    for case in ("glove-suturing-s0", "glove-suturing-s1"):
        assert (tmp_path / "runs" / case / "pnp" / "estimate.h5").exists()
        assert (tmp_path / "runs" / case / "tsai" / "estimate.h5").exists()
    toml = (tmp_path / "compare.toml").read_text()
    assert 'scene = { preset = "glove-suturing", seed = 1, frames = 60 }' in toml
    assert 'calibration = { preset = "calibration-rcm", seed = 1, rig_of = "glove-suturing" }' in toml


def test_both_entry_points_register_their_commands():
    import argparse

    from comparisons.cli import register_bench, register_compare

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    register_compare(sub)
    register_bench(sub)
    assert parser.parse_args(["bench", "x.h5", "--images", "--repeat", "2"]).repeat == 2
    assert parser.parse_args(["compare", "--preset", "p", "--images", "--out", "o"]).images


def test_bench_shows_its_progress_unless_asked_not_to(files, capsys):
    # it printed nothing until the table (26 s on five methods and 300 frames)
    assert main(["bench", files["a"], "--methods", "pnp,lstm"]) == 0
    err = capsys.readouterr().err
    assert "bench: 100%" in err and "2/2" in err and "lstm" in err
    assert main(["bench", files["a"], "--methods", "pnp", "--no-progress"]) == 0
    assert "bench:" not in capsys.readouterr().err


def test_an_interrupted_compare_says_how_to_continue(files, tmp_path, capsys, monkeypatch):
    from comparisons import api

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(api, "compare", interrupted)
    assert main(["compare", files["a"], "--methods", "pnp", "--no-progress", "--out", str(tmp_path)]) == 130
    err = capsys.readouterr().err
    assert f"saved in {tmp_path}; the same command again continues from them" in err
    assert err.rstrip().endswith("handeye-opt compare: interrupted")


def test_methods_named_twice_run_once():
    from comparisons.cli import method_names

    assert method_names("pnp, gtsam-window,pnp") == ("pnp", "gtsam-window")
