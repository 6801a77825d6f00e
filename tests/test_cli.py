"""The command line: core commands, and user errors as one line on stderr with exit status 2."""

import argparse
import dataclasses
import json
import re
import subprocess
import sys

import numpy as np
import pytest
from synthetic import synthetic_recording

from handeye_opt import load_estimate, save_recording
from handeye_opt.cli.main import main


@pytest.fixture()
def rec_path(tmp_path):
    return save_recording(synthetic_recording(120, seed=1, miss_rate=0.1), tmp_path / "rec.h5")


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_info_validate_methods(capsys, rec_path):
    code, out, _ = run(capsys, "info", str(rec_path))
    assert code == 0 and "frames     120" in out and "psm1_tip on psm1" in out
    code, out, _ = run(capsys, "info", str(rec_path), "--json")
    info = json.loads(out)
    assert code == 0 and info["frames"] == 120 and info["streams"] == ["kinematics", "keypoints", "truth"]
    assert info["valid"] and "not valid" not in run(capsys, "info", str(rec_path))[1]
    code, out, _ = run(capsys, "validate", str(rec_path))
    assert code == 0 and "valid (120 frames" in out
    code, out, _ = run(capsys, "methods", "--json")
    methods = json.loads(out)
    assert code == 0 and methods["pnp"]["requires"] == ["kinematics", "keypoints"]


def test_info_describes_a_recording_that_is_not_valid_and_says_why(capsys, monkeypatch):
    rec = synthetic_recording(20, seed=1)
    broken = dataclasses.replace(rec, T_ecm_psm={**rec.T_ecm_psm, "psm1": rec.T_ecm_psm["psm1"][:15]})
    monkeypatch.setattr("handeye_opt.cli.main.load_recording", lambda path, validate: broken)
    code, out, _ = run(capsys, "info", "broken.h5")
    assert code == 0 and "frames     20" in out
    assert out.splitlines()[-1].startswith("not valid: kinematics/T_ecm_psm/psm1: shape (15, 4, 4)")
    assert "(handeye-opt validate broken.h5 checks it)" in out
    code, out, _ = run(capsys, "info", "broken.h5", "--json")
    info = json.loads(out)
    assert not info["valid"] and info["problem"].startswith("kinematics/T_ecm_psm/psm1: shape (15, 4, 4)")


def test_solve_writes_estimate_and_json_score(capsys, rec_path, tmp_path):
    est_path = tmp_path / "est.h5"
    code, out, _ = run(
        capsys, "solve", str(rec_path), "--method", "pnp", "--param", "sigma_px=2.5", "-o", str(est_path), "--json"
    )
    assert code == 0
    result = json.loads(out)
    assert result["estimate"]["method"] == "pnp" and result["estimate"]["params"]["sigma_px"] == 2.5
    assert result["score"]["overall"]["tip_error_mm"]["mean"] < 0.5
    est = load_estimate(est_path)
    assert est.T_cam_ecm.shape == (120, 4, 4)
    code, out, _ = run(capsys, "score", str(est_path), str(rec_path))
    assert code == 0 and "3-D tip error" in out and "non-causal" in out
    assert "arm correction" not in out


def test_a_score_with_the_arms_corrected_says_so(capsys, rec_path, tmp_path):
    code, out, _ = run(
        capsys, "solve", str(rec_path), "-m", "gtsam-batch", "--param", "psm_correction_mm=2", "-o",
        str(tmp_path / "est.h5"),
    )  # fmt: skip
    assert code == 0 and "keypoints placed with the method's arm correction" in out
    assert set(load_estimate(tmp_path / "est.h5").psm_correction_m) == {"psm1", "psm2"}
    code, out, _ = run(capsys, "score", str(tmp_path / "est.h5"), str(rec_path), "--json")
    assert code == 0 and json.loads(out)["psm_corrected"]
    code, out, _ = run(capsys, "score", str(tmp_path / "est.h5"), str(rec_path), "--kinematics-as-recorded")
    assert code == 0 and "arm correction" not in out


@pytest.mark.parametrize(
    "argv_tail, message",
    [
        (["solve", "{missing}", "-m", "pnp"], "no such file"),
        (["solve", "{text}", "-m", "pnp"], "not a readable HDF5"),
        (["solve", "{rec}", "-m", "nonsense"], "unknown method 'nonsense'; available methods:"),
        (["solve", "{rec}", "-m", "pnp", "--param", "windowless"], "expected key=value"),
        (["solve", "{rec}", "-m", "pnp", "--param", "sigma_px=abc"], "sigma_px='abc'"),
        (["solve", "{nokp}", "-m", "pnp"], "needs stream 'keypoints'"),
        (["validate", "{invalid}"], "confidence at frame 3"),
        (["info", "{dir}"], "is a folder"),
    ],
)
def test_user_errors_are_one_line_exit_2(capsys, tmp_path, rec_path, argv_tail, message):
    (tmp_path / "text.h5").write_text("hello")
    rec = synthetic_recording(30, seed=2)
    save_recording(dataclasses.replace(rec, keypoints={}), tmp_path / "nokp.h5")
    kp = rec.keypoints["psm1_tip"]
    conf = kp.confidence.copy()
    conf[3] = 7.0
    bad = dataclasses.replace(rec, keypoints={**rec.keypoints, "psm1_tip": dataclasses.replace(kp, confidence=conf)})
    save_recording(bad, tmp_path / "invalid.h5", validate=False)
    paths = {
        "missing": tmp_path / "missing.h5",
        "text": tmp_path / "text.h5",
        "rec": rec_path,
        "nokp": tmp_path / "nokp.h5",
        "invalid": tmp_path / "invalid.h5",
        "dir": tmp_path,
    }
    argv = [a.format(**paths) for a in argv_tail]
    code, out, err = run(capsys, *argv)
    lines = [line for line in err.splitlines() if not line.startswith("WARNING")]
    assert code == 2
    assert len(lines) == 1 and message in lines[0], err
    assert "Traceback" not in err


def test_console_script_prints_no_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "handeye_opt.cli.main", "solve", str(tmp_path / "nope.h5"), "-m", "pnp"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "no such file" in proc.stderr


def test_ctrl_c_while_the_commands_load_is_one_line_not_a_traceback(capsys, monkeypatch):
    from handeye_opt.cli import main as cli

    def interrupted(command=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    code, _, err = run(capsys, "info", "rec.h5")
    assert (code, err) == (130, "handeye-opt: interrupted\n")


def test_no_command_prints_help(capsys):
    code, _, err = run(capsys)
    assert code == 2 and "usage: handeye-opt" in err


def test_solve_on_recording_without_truth(capsys, tmp_path):
    rec = dataclasses.replace(synthetic_recording(100, seed=5), truth=None)
    path = save_recording(rec, tmp_path / "r.h5")
    code, out, _ = run(capsys, "solve", str(path), "-m", "pnp", "--json")
    score = json.loads(out)["score"]
    assert code == 0 and set(score["overall"]) == {"reproj_px"}
    assert np.isfinite(score["overall"]["reproj_px"]["mean"])


def test_an_output_naming_an_input_is_refused_and_the_input_kept(capsys, rec_path, tmp_path):
    # `-o` pointing at what the command reads replaced it: a recording became an estimate, an estimate a CSV
    before = rec_path.read_bytes()
    code, _, err = run(capsys, "solve", str(rec_path), "-m", "pnp", "-o", str(rec_path))
    assert code == 2 and f"output '{rec_path}' is the input '{rec_path}'" in err and rec_path.read_bytes() == before
    est_path = tmp_path / "est.h5"
    assert run(capsys, "solve", str(rec_path), "-m", "pnp", "-o", str(est_path))[0] == 0
    estimate = est_path.read_bytes()
    code, _, err = run(capsys, "export", str(est_path), "-f", "csv", "-o", str(est_path))
    assert code == 2 and "is the input" in err and est_path.read_bytes() == estimate
    code, _, err = run(capsys, "export", str(est_path), "-f", "csv", "--recording", str(rec_path), "-o", str(rec_path))
    assert code == 2 and "is the input" in err and rec_path.read_bytes() == before


def test_an_empty_output_path_is_refused_not_skipped(capsys, rec_path):
    # `solve -o ''` took the empty path for no output: it solved, exited 0 and wrote nothing
    code, out, err = run(capsys, "solve", str(rec_path), "-m", "pnp", "-o", "")
    assert code == 2 and "output '': is a folder, not a file; name the file to write" in err and out == ""


def test_an_output_that_cannot_be_written_is_refused_before_the_work(capsys, rec_path, tmp_path, monkeypatch):
    import handeye_opt.sim.cli

    def no_work(*args, **kwargs):
        raise AssertionError("the work ran before the output was checked")

    (tmp_path / "afile").write_text("")
    monkeypatch.setattr(handeye_opt.sim.cli, "simulate", no_work)
    code, _, err = run(capsys, "simulate", "--preset", "glove-suturing", "-o", str(tmp_path / "afile" / "r.h5"))
    assert code == 2 and "'afile' is a file, not a folder" in err.replace(str(tmp_path) + "/", "")
    monkeypatch.setattr("handeye_opt.cli.main.load_recording", no_work)
    code, _, err = run(capsys, "solve", str(rec_path), "-m", "pnp", "-o", str(tmp_path / "afile" / "e.h5"))
    assert code == 2 and "is a file, not a folder" in err


def test_solve_scores_a_calibration_recording_against_its_truth(capsys, tmp_path):
    # no keypoints: solve used to print no score, where `score` gives the hand-eye error from the truth
    from baselines.rcm import synthetic_rcm_scene

    recording = synthetic_rcm_scene(15, seed=7, range_deg=15.0).recording()
    assert recording.has("truth") and not recording.has("keypoints")
    path = save_recording(recording, tmp_path / "calibration.h5")
    code, out, _ = run(capsys, "solve", str(path), "-m", "tsai", "--json")
    handeye = json.loads(out)["score"]["handeye"]
    assert code == 0 and handeye["rotation_deg"]["mean"] < 1e-6 and handeye["translation_mm"]["mean"] < 1e-6


def test_a_calibration_solve_prints_its_fit_and_a_score_without_truth_says_there_is_nothing(capsys, tmp_path):
    from handeye_opt.sim.calibration import CalibrationConfig, simulate_calibration

    rec = simulate_calibration(CalibrationConfig(motion="free", n_views=12), seed=0, images=False)
    save_recording(rec, tmp_path / "cal.h5")
    code, out, _ = run(capsys, "solve", str(tmp_path / "cal.h5"), "-m", "park", "-o", str(tmp_path / "est.h5"))
    assert code == 0 and re.search(r"AX=XB residual [0-9.]+ deg / [0-9.]+ mm RMS over 66 motions", out), out
    save_recording(dataclasses.replace(rec, truth=None), tmp_path / "real.h5")
    code, out, _ = run(capsys, "score", str(tmp_path / "est.h5"), str(tmp_path / "real.h5"))
    assert code == 0 and "nothing to score against" in out and "detections with confidence" not in out


def _commands(parser) -> set[str]:
    (subparsers,) = (action for action in parser._actions if isinstance(action, argparse._SubParsersAction))
    return set(subparsers.choices)


def test_a_command_loads_its_own_entry_point_only():
    # an entry point's module can be slow to import (compare's loads matplotlib and every method):
    # a core command loads none, a plugin command its own, no command (help) or an unknown one all of them
    from handeye_opt.cli.main import _command_word, build_parser

    core = {"info", "validate", "methods", "solve", "score"}
    assert _commands(build_parser("info")) == core
    assert _commands(build_parser("export")) == core | {"export"}
    everything = _commands(build_parser())
    assert everything >= core | {"simulate", "import", "export", "train", "compare", "bench"}
    assert _commands(build_parser("no-such-command")) == everything
    assert _command_word(["-v", "-v", "solve", "rec.h5", "-m", "pnp"]) == "solve"
    assert _command_word(["--version"]) is None


def test_core_commands_start_without_torch_or_matplotlib(tmp_path):
    code = (
        "import sys\n"
        "from handeye_opt.cli.main import main\n"
        "assert main(['validate', sys.argv[1]]) == 0\n"
        "print(sorted(m for m in ('torch', 'matplotlib') if m in sys.modules))\n"
    )
    path = tmp_path / "rec.h5"
    save_recording(synthetic_recording(20, seed=1), path)
    proc = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize(
    ("argv", "printed"),
    [
        (["methods"], "lstm-fixed"),
        (["--help"], "simulate"),
        (["simulate", "--help"], "--preset"),
        (["train", "--help"], "--resume"),
        (["compare", "--help"], "--retabulate"),
    ],
)
def test_listing_the_methods_and_the_help_load_neither_torch_nor_matplotlib(argv, printed):
    # the registry lists the learned methods without their network, the simulator's configuration loads
    # without its forward kinematics, train and compare register without their trainer and harness: torch
    # alone took ~2 s of each, and the help of every command 4.6 s
    code = (
        "import sys\n"
        "from handeye_opt.cli.main import main\n"
        "try:\n"
        f"    assert main({argv!r}) == 0\n"
        "except SystemExit as exc:\n"
        "    assert exc.code == 0\n"
        "print(sorted(m for m in ('torch', 'matplotlib') if m in sys.modules))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert printed in proc.stdout
    assert proc.stdout.strip().splitlines()[-1] == "[]"
